"""The procedures' figures (``mjcoop procedure NAME --out DIR``): the traces the
standard's quantities come from, with the evaluation windows and the thresholds marked.
Each PNG is written whole or not at all."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mjcoop.outputs.files import atomic_path

KMH = 3.6


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    _plt().close(fig)
    return path


def _t(res):
    return res.traces["time_s"] - res.scenario.brake_start_s


def r13h_figure(done, reqs, extra, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(13, 8.5))
    fig.suptitle("UN R13-H Annex 6 (" + ", ".join(
        f"{r.id} {r.status}" for r in reqs if r.id.startswith(("epsilon", "split_z_mals"))) + ")",
        fontsize=9)
    a = ax[0, 0]
    for surf, color in (("high", "tab:blue"), ("low", "tab:red")):
        res = done[f"zal_{surf}"][1]
        t = _t(res)
        v = res.traces["ground_speed_mps"] * KMH
        a.plot(t, v, color=color, label=f"z_AL run, {surf}: z_AL {extra['k'][surf]['z_AL']:.3f}")
        w = res.traces["wheel_linear_speed_mps"] * KMH
        a.plot(t, w[:, 0], color=color, lw=0.5, alpha=0.6)
        inside = (v <= 45) & (v >= 15)
        if inside.any():
            a.axvspan(t[inside][0], t[inside][-1], color=color, alpha=0.08)
    for lvl in (45, 15):
        a.axhline(lvl, color="k", lw=0.6, ls=":")
    a.set(xlabel="time after brake application (s)", ylabel="km/h",
          title="z_AL = 0.849 / t(45 -> 15 km/h) (window shaded; thin: front-left wheel)")
    a.legend(fontsize=8)
    a = ax[0, 1]
    for key, mk in (("high_front", "o"), ("high_rear", "s"), ("low_front", "^"), ("low_rear", "v")):
        rig = extra["rig"][key]
        z_d = np.array([p["z_demand"] for p in rig["runs"]])
        z = np.array([p["z"] for p in rig["runs"]])
        bad = np.array([p["locked_above_20kmh"] for p in rig["runs"]])
        line = a.plot(z_d[~bad], z[~bad], mk, label=f"{key}: k {rig['k']:.3f}")[0]
        a.plot(z_d[bad], z[bad], mk, mfc="none", color=line.get_color())
        if math.isfinite(rig["z_m"]):
            a.axhline(rig["z_m"], color=line.get_color(), lw=0.6, ls="--")
    a.set(xlabel="demanded braking rate (g), one axle braked", ylabel="z = 0.566 / t(40 -> 20)",
          title="k rig (Appendix 2): open = a wheel locked above 20 km/h; dashed: z_m")
    a.legend(fontsize=8)
    sm, sr = done["split"]
    t = _t(sr)
    a = ax[1, 0]
    hw = np.degrees(sr.traces["handwheel_angle_rad"])
    a.plot(t, hw, label="hand-wheel angle (deg)")
    a.plot(t, np.degrees(np.unwrap(sr.traces["yaw_rad"])), label="yaw angle (deg)")
    a.hlines([120, -120], 0, 2, color="r", ls="--", lw=0.8, label="+-120 deg, first 2 s")
    a.axhline(240, color="r", ls=":", lw=0.8, label="+-240 deg total")
    a.axhline(-240, color="r", ls=":", lw=0.8)
    a.axhline(15, color="tab:orange", ls=":", lw=0.8, label="yaw 15 deg (mjcoop)")
    a.set(xlabel="time after brake application (s)", ylim=(-260, 260),
          title=f"split-mu 50 km/h: z_MALS {extra['z_MALS']:.3f} against "
                f"{extra['z_MALS_threshold']:.3f} = 0.75 (4 k_L + k_H) / 5")
    a.legend(fontsize=8)
    a = ax[1, 1]
    w = sr.traces["wheel_linear_speed_mps"] * KMH
    for i, name in enumerate(("fl", "fr", "rl", "rr")):
        a.plot(t, w[:, i], lw=0.8, label=f"{name} wheel")
    a.plot(t, sr.traces["ground_speed_mps"] * KMH, "k", label="car")
    a.axhline(15, color="k", ls=":", lw=0.6)
    a.set(xlabel="time after brake application (s)", ylabel="km/h",
          title="split-mu: wheel speeds (locks count above 15 km/h)")
    a.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def iso21994_figure(done, reqs, extra, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.8))
    for _, r in done.values():
        path_m = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(r.traces["x_m"]),
                                                           np.diff(r.traces["y_m"])))))
        k0 = int(np.searchsorted(r.traces["time_s"], r.scenario.brake_start_s))
        ax[0].plot(path_m[k0:] - path_m[k0], r.traces["ground_speed_mps"][k0:] * KMH, lw=0.8)
    lim = extra["mean_limit_corrected_m"]
    ax[0].axvline(lim, color="k", ls="--", label=f"physical limit {lim:.2f} m")
    ax[0].axvline(1.10 * lim, color="r", ls=":", label=f"1.10 x limit {1.10 * lim:.2f} m")
    ax[0].set(xlabel="distance from brake application (m)", ylabel="km/h",
              title="ISO 21994 runs: speed over distance")
    ax[0].legend(fontsize=8)
    rows = extra["runs"]
    ax[1].plot([x["v0_kmh"] for x in rows], [x["distance_m"] for x in rows], "o", label="measured")
    ax[1].plot([x["v0_kmh"] for x in rows], [x["corrected_m"] for x in rows], "s",
               label="corrected to 100 km/h")
    ax[1].axhline(extra["mean_corrected_m"], color="tab:orange", lw=0.8,
                  label=f"mean {extra['mean_corrected_m']:.2f} m "
                        f"(sd {extra['std_corrected_m']:.3f} m)")
    ax[1].set(xlabel="speed at brake application (km/h)", ylabel="stopping distance (m)",
              title="distance correction s (100 / v0)^2")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def iso_time_points_figure(done, extra, path: Path, title: str, curved: bool) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(13, 8))
    fig.suptitle(title, fontsize=10)
    pts = [float(p) for p in extra["time_points_s"]]
    for mn, r in done.values():
        if mn.name == "calibration":
            continue
        t = _t(r)
        tr = r.traces
        keep = t >= -0.5
        yaw = np.degrees(np.unwrap(tr["yaw_rad"]))
        k0 = int(np.searchsorted(t, 0.0))
        ax[0, 0].plot(t[keep], np.degrees(tr["yaw_rate_rad_s"])[keep], lw=0.8, label=mn.name)
        ax[0, 1].plot(t[keep], (yaw - yaw[k0])[keep], lw=0.8, label=mn.name)
        if curved:
            ax[1, 0].plot(tr["x_m"][keep], tr["y_m"][keep], lw=0.8, label=mn.name)
        else:
            ax[1, 0].plot(t[keep], (tr["y_m"] - tr["y_m"][k0])[keep], lw=0.8, label=mn.name)
        ax[1, 1].plot(t[keep], tr["ground_speed_mps"][keep] * KMH, lw=0.8, label=mn.name)
    for a in (ax[0, 0], ax[0, 1], ax[1, 1]) + (() if curved else (ax[1, 0],)):
        for p in pts:
            a.axvline(p, color="k", ls=":", lw=0.7)
        a.set_xlabel("time after brake application (s); dotted: the time points")
    ax[0, 0].set(ylabel="deg/s", title="yaw rate")
    ax[0, 1].set(ylabel="deg", title="yaw angle from t0")
    if curved:
        ax[1, 0].set(xlabel="x (m)", ylabel="y (m)", title="path (the circle before t0)")
        ax[1, 0].set_aspect("equal", adjustable="datalim")
    else:
        ax[1, 0].set(ylabel="m", title="lateral deviation from t0")
    ax[1, 1].set(ylabel="km/h", title="speed")
    for a in ax.flat:
        a.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
