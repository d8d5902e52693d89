"""The procedures' figures (``mjcoop procedure NAME --out DIR``): the traces the
standard's quantities come from, with the evaluation windows and the thresholds marked.

Drawn with the shared plotting code of :mod:`mjcoop.outputs.figures` (its palette, robust
axis limits, legends beside the axes). A threshold line carries the id of its
requirement as its ``gid`` and is drawn at the requirement's own threshold, a window
(a shaded span) the id of the quantity read in it, so that what a figure marks is what
the report scored. ``draw_*`` build the figures; ``*_figure`` write them, each PNG whole
or not at all.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mjcoop.channels import WHEELS
from mjcoop.inputs.params import GRAVITY_MPS2
from mjcoop.outputs.figures import (
    DEG,
    KMH,
    OKABE_ITO,
    WHEEL_COLORS,
    WHEEL_LINES,
    finish_axes,
    mark_threshold,
    mark_times,
    mark_window,
    new_figure,
    save_png,
    set_robust_ylim,
    time_after_brake,
)
from mjcoop.procedures import measures as ms

G = GRAVITY_MPS2
T_AXIS = "time after brake application [s]"
SURFACE_COLORS = {"high": OKABE_ITO[1], "low": OKABE_ITO[2]}


def _req(reqs, rid: str):
    for r in reqs:
        if r.id == rid:
            return r
    raise KeyError(rid)


def _speeds(ax, res, color: str | None, prefix: str, wheels: bool = True) -> list[np.ndarray]:
    """The car's ground speed and the four wheels' rim speeds [km/h]; wheels by colour
    when ``color`` is None, else in ``color`` by line style (and :func:`_wheel_styles`
    names the styles once)."""
    t = time_after_brake(res)
    v = res.traces["ground_speed_mps"] * KMH
    ax.plot(t, v, color=color or "#000000", lw=1.5, label=f"{prefix}car")
    shown = [v]
    if wheels:
        w = res.traces["wheel_linear_speed_mps"] * KMH
        for i, name in enumerate(WHEELS):
            ax.plot(t, w[:, i], color=color or WHEEL_COLORS[name],
                    ls=WHEEL_LINES[name] if color else "-", lw=0.7,
                    label=None if color else f"wheel {name}")
        shown.append(w)
    return shown


def _wheel_styles(ax) -> None:
    """Legend entries for the wheels' line styles, where colours stand for runs."""
    for name in WHEELS:
        ax.plot([], [], color="#666666", ls=WHEEL_LINES[name], lw=0.9, label=f"wheel {name}")


def _speed_window(ax, res, v_hi_kmh: float, v_lo_kmh: float, gid: str, color: str,
                  label: str):
    """Shade where the car's speed falls from ``v_hi_kmh`` to ``v_lo_kmh``: the crossing
    times of the procedure's evaluation (mjcoop.procedures.measures.crossing_time)."""
    tr = res.traces
    t1 = ms.crossing_time(tr["time_s"], tr["ground_speed_mps"], v_hi_kmh / 3.6)
    t2 = ms.crossing_time(tr["time_s"], tr["ground_speed_mps"], v_lo_kmh / 3.6)
    if math.isfinite(t1) and math.isfinite(t2):
        b = res.scenario.brake_start_s
        mark_window(ax, t1 - b, t2 - b, label, gid=gid, color=color, alpha=0.12)
    return t2 - t1


# --- UN R13-H Annex 6 ----------------------------------------------------------------

def draw_r13h(done, reqs, extra):
    verdicts = ", ".join(f"{r.id} {r.status}" for r in reqs if r.passed is not None)
    fig, ax = new_figure(5, 2, 15.0, 19.0, "UN R13-H Annex 6\n" + _wrap(verdicts, 170))
    for col, surf in enumerate(("high", "low")):
        a = ax[0, col]
        res = done[f"zal_{surf}"][1]
        k = extra["k"][surf]
        shown = _speeds(a, res, None, "")
        _speed_window(a, res, 45.0, 15.0, f"t_45_15_{surf}", SURFACE_COLORS[surf],
                      f"45 -> 15 km/h: {k['t_45_15_s']:.3f} s")
        mark_threshold(a, 45.0, "45 and 15 km/h", color="#666666", ls=":")
        mark_threshold(a, 15.0, None, color="#666666", ls=":")
        set_robust_ylim(a, shown, keep=(45.0, 15.0))
        finish_axes(a, "speed [km/h]", T_AXIS,
                    f"z_AL, {surf} surface: z_AL = 0.849 / t = {k['z_AL']:.3f}, "
                    f"k_M {k['k_M']:.3f}, epsilon {k['epsilon']:.3f} "
                    f"(>= {_req(reqs, f'epsilon_{surf}').threshold:g})")
    _rig(ax[1, 0], extra)
    _locks(ax[1, 1], done, reqs)
    _transition_speeds(ax[2, 0], done, reqs)
    _transition_decel(ax[2, 1], done, reqs, extra)
    sm, sr = done["split"]
    a = ax[3, 0]
    shown = _speeds(a, sr, None, "")
    _speed_window(a, sr, 45.0, 15.0, "split_z_mals", "#000000",
                  f"45 -> 15 km/h: z_MALS {extra['z_MALS']:.3f}")
    mark_threshold(a, 15.0, "15 km/h: locks count above", color="#666666", ls=":")
    set_robust_ylim(a, shown, keep=(15.0,))
    finish_axes(a, "speed [km/h]", T_AXIS,
                f"split-mu 50 km/h (left high, right low): z_MALS {extra['z_MALS']:.3f} >= "
                f"{extra['z_MALS_threshold']:.3f} = 0.75 (4 k_L + k_H) / 5")
    t = time_after_brake(sr)
    a = ax[3, 1]
    hw = sr.traces["handwheel_angle_rad"] * DEG
    a.plot(t, hw, color=OKABE_ITO[1], lw=1.2, label="hand-wheel angle")
    r2, rt = _req(reqs, "split_handwheel_2s"), _req(reqs, "split_handwheel_total")
    mark_threshold(a, r2.threshold, f"+-{r2.threshold:g} deg in the first 2 s",
                   gid=r2.id, span=(0.0, 2.0), color=OKABE_ITO[2])
    mark_threshold(a, -r2.threshold, None, gid=r2.id, span=(0.0, 2.0), color=OKABE_ITO[2])
    mark_threshold(a, rt.threshold, f"+-{rt.threshold:g} deg in all", gid=rt.id,
                   color=OKABE_ITO[2], ls=":")
    mark_threshold(a, -rt.threshold, None, gid=rt.id, color=OKABE_ITO[2], ls=":")
    set_robust_ylim(a, [hw], keep=(rt.threshold, -rt.threshold))
    finish_axes(a, "hand-wheel angle [deg]", T_AXIS,
                f"split-mu: the driver's corrections, {r2.measured:.1f} deg at most")
    a = ax[4, 0]
    yaw = np.unwrap(sr.traces["yaw_rad"])
    k0 = int(np.searchsorted(t, 0.0))
    yaw_deg = (yaw - yaw[min(k0, len(yaw) - 1)]) * DEG
    a.plot(t, yaw_deg, color=OKABE_ITO[1], lw=1.2, label="yaw from the heading at t0")
    ry = _req(reqs, "split_yaw")
    mark_threshold(a, ry.threshold, f"+-{ry.threshold:g} deg (mjcoop's)", gid=ry.id,
                   color=OKABE_ITO[2])
    mark_threshold(a, -ry.threshold, None, gid=ry.id, color=OKABE_ITO[2])
    set_robust_ylim(a, [yaw_deg], keep=(ry.threshold, -ry.threshold))
    finish_axes(a, "yaw angle [deg]", T_AXIS, f"split-mu: yaw, {ry.measured:.2f} deg at most")
    _lane(ax[4, 1], done, reqs)
    return fig


def _wrap(text: str, width: int) -> str:
    out, line = [], ""
    for word in text.split(", "):
        if line and len(line) + len(word) + 2 > width:
            out.append(line + ",")
            line = word
        else:
            line = f"{line}, {word}" if line else word
    return "\n".join(out + [line])


def _rig(a, extra):
    """The k rig's runs: the braking rate reached against the one demanded."""
    for i, (key, mk) in enumerate((("high_front", "o"), ("high_rear", "s"),
                                   ("low_front", "^"), ("low_rear", "v"))):
        rig = extra["rig"][key]
        color = OKABE_ITO[i + 1]
        z_d = np.array([p["z_demand"] for p in rig["runs"]])
        z = np.array([p["z"] for p in rig["runs"]])
        bad = np.array([p["locked_above_20kmh"] for p in rig["runs"]], dtype=bool)
        a.plot(z_d[~bad], z[~bad], mk, color=color, ms=4,
               label=f"{key.replace('_', ', ')} axle: k {rig['k']:.3f}")
        a.plot(z_d[bad], z[bad], mk, mfc="none", color=color, ms=4)
        if math.isfinite(rig["z_m"]):
            mark_threshold(a, rig["z_m"], None, gid=f"z_m_{key}", color=color, ls="--")
    a.plot([], [], "o", mfc="none", color="#666666", label="open: a wheel locked above 20 km/h")
    a.plot([], [], "--", color="#666666", label="dashed: z_m of t_m (the best runs)")
    finish_axes(a, "z = 0.566 / t(40 -> 20 km/h) [-]",
                "demanded braking rate, one axle braked [-]",
                "k rig (Appendix 2): constant pressure steps, the ABS off")


def _locks(a, done, reqs):
    """The wheel-lock runs: the car and its slowest wheel (a lock shows as the slowest
    wheel at zero while the car still moves)."""
    runs = [(m, r) for m, r in done.values() if m.group == "lock"]
    shown = []
    for i, (m, r) in enumerate(runs):
        t = time_after_brake(r)
        color = OKABE_ITO[(i % 7) + 1]
        v = r.traces["ground_speed_mps"] * KMH
        w = r.traces["wheel_linear_speed_mps"].min(axis=1) * KMH
        status = _req(reqs, f"lock_{m.name}").status
        label = m.name.replace("lock_", "").replace("_", ", ") + " km/h"
        a.plot(t, v, color=color, lw=1.2, label=f"{label}: car ({status})")
        a.plot(t, w, color=color, lw=0.6, ls=(0, (3, 1.5)), label=f"{label}: slowest wheel")
        shown += [v, w]
    mark_threshold(a, 15.0, "15 km/h: locks count above", color="#666666", ls=":")
    set_robust_ylim(a, shown, keep=(15.0,))
    finish_axes(a, "speed [km/h]", T_AXIS,
                "wheel lock (5.3.1): full pedal at 40 and 120 km/h, no lock above 15 km/h")


def _boundary_s(mn, res) -> float:
    """When the front axle meets the new surface, from the brake application."""
    c = res.scenario.vehicle.chassis
    tr = res.traces
    return (ms.value_at(tr["x_m"] + c.cg_to_front_m, tr["time_s"], mn.meta["boundary_m"])
            - res.scenario.brake_start_s)


def _transition_speeds(a, done, reqs):
    shown = []
    for i, name in enumerate(("high_to_low", "low_to_high")):
        mn, r = done[name]
        color = OKABE_ITO[i + 1]
        shown += _speeds(a, r, color, f"{name.replace('_', '-')}: ")
        a.axvline(_boundary_s(mn, r), color=color, lw=0.8, ls="-.",
                  label=f"{name.replace('_', '-')}: front axle on the new surface")
    _wheel_styles(a)
    mark_threshold(a, 15.0, "15 km/h: locks count above", color="#666666", ls=":")
    set_robust_ylim(a, shown, keep=(15.0,))
    finish_axes(a, "speed [km/h]", T_AXIS,
                f"transitions (5.3.2, 5.3.3): high-to-low {_req(reqs, 'lock_high_to_low').status}")


def _transition_decel(a, done, reqs, extra):
    shown = []
    b = done["low_to_high"][1].scenario.brake_start_s
    for i, name in enumerate(("high_to_low", "low_to_high")):
        mn, r = done[name]
        color = OKABE_ITO[i + 1]
        d = ms.smoothed_decel_mps2(r.traces["time_s"], r.traces["ground_speed_mps"],
                                   extra["rise_mean_s"]) / G
        a.plot(time_after_brake(r), d, color=color, lw=1.0,
               label=f"{name.replace('_', '-')}: {1000 * extra['rise_mean_s']:g} ms mean")
        shown.append(d)
    rr = _req(reqs, "low_to_high_rise")
    t_in = extra["rise_from_s"] - b
    mark_threshold(a, extra["rise_target_g"],
                   f"0.75 z_AL(high) = {extra['rise_target_g']:.2f} g", gid="rise_target",
                   color=OKABE_ITO[3])
    if math.isfinite(t_in):
        rise = rr.measured if rr.measured is not None and math.isfinite(rr.measured) else 0.0
        mark_window(a, t_in, t_in + rise, f"rise: {rise:.3f} s from the rear axle's arrival",
                    gid=rr.id, color=OKABE_ITO[2], alpha=0.25)
        line = a.axvline(t_in + rr.threshold, color=OKABE_ITO[2], ls="--", lw=0.9,
                         label=f"rise limit: {rr.threshold:g} s (mjcoop's)")
        line.set_gid(rr.id)
    set_robust_ylim(a, shown, keep=(extra["rise_target_g"],))
    finish_axes(a, "deceleration [g]", T_AXIS,
                f"low-to-high (5.3.3): deceleration rise {rr.status}")


def _lane(a, done, reqs):
    """The wheel centres' lateral offset from the lane centre (the start line)."""
    shown = []
    for i, (name, rid) in enumerate((("split", "split_lane"),
                                     ("low_to_high", "low_to_high_course"))):
        r = done[name][1]
        t = time_after_brake(r)
        off = r.traces["wheel_y_m"] - r.traces["y_m"][0]
        color = OKABE_ITO[i + 1]
        for j, w in enumerate(WHEELS):
            a.plot(t, off[:, j], color=color, ls=WHEEL_LINES[w], lw=0.8,
                   label=name.replace("_", "-") if j == 0 else None)
        shown.append(off)
        rq = _req(reqs, rid)
        mark_threshold(a, rq.threshold, f"lane edge +-{rq.threshold:g} m" if i == 0
                       else None, gid=rid, color=OKABE_ITO[2])
        mark_threshold(a, -rq.threshold, None, gid=rid, color=OKABE_ITO[2])
    _wheel_styles(a)
    lim = _req(reqs, "split_lane").threshold
    set_robust_ylim(a, shown, keep=(lim, -lim))
    finish_axes(a, "wheel centre from the lane centre [m]", T_AXIS,
                "course (5.3.3, 5.3.5): wheel centres in the 3.5 m lane (mjcoop's reading)")


def r13h_figure(done, reqs, extra, path: Path) -> Path:
    return save_png(draw_r13h(done, reqs, extra), path)


# --- ISO 21994 -----------------------------------------------------------------------

def draw_iso21994(done, reqs, extra):
    rows = extra["runs"]
    rl = _req(reqs, "distance_vs_limit")
    fig, ax = new_figure(2, 2, 15.0, 8.5,
                         f"ISO 21994, 100-0 km/h: mean {extra['mean_corrected_m']:.2f} m against "
                         f"the physical limit's {extra['mean_limit_corrected_m']:.2f} m "
                         f"({rl.measured:.3f} x, limit {rl.threshold:g} x: {rl.status})")
    a = ax[0, 0]
    for i, (_, r) in enumerate(done.values()):
        tr = r.traces
        path_m = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(tr["x_m"]),
                                                           np.diff(tr["y_m"])))))
        k0 = int(np.searchsorted(tr["time_s"], r.scenario.brake_start_s))
        a.plot(path_m[k0:] - path_m[k0], tr["ground_speed_mps"][k0:] * KMH,
               color=OKABE_ITO[1], lw=0.7, label=f"{len(rows)} runs" if i == 0 else None)
    lim = extra["mean_limit_corrected_m"]
    a.axvline(lim, color="#000000", ls="--", lw=0.9, label=f"physical limit {lim:.2f} m")
    a.axvline(extra["mean_corrected_m"], color=OKABE_ITO[3], lw=1.0,
              label=f"mean corrected {extra['mean_corrected_m']:.2f} m")
    line = a.axvline(rl.threshold * lim, color=OKABE_ITO[2], ls="--", lw=0.9,
                     label=f"{rl.threshold:g} x limit {rl.threshold * lim:.2f} m")
    line.set_gid(rl.id)
    a.set_ylim(0.0, 105.0)
    finish_axes(a, "speed [km/h]", "distance from brake application [m]",
                "speed over distance (the limit corrected to 100 km/h like the runs)")
    a = ax[0, 1]
    v0 = [x["v0_kmh"] for x in rows]
    a.plot(v0, [x["distance_m"] for x in rows], "o", color=OKABE_ITO[1], ms=4,
           label="measured")
    a.plot(v0, [x["corrected_m"] for x in rows], "s", color=OKABE_ITO[2], ms=4,
           label="corrected: s (100 / v0)^2")
    m, sd = extra["mean_corrected_m"], extra["std_corrected_m"]
    rs = _req(reqs, "distance_std")
    a.axhline(m, color=OKABE_ITO[3], lw=1.0, label=f"mean {m:.2f} m")
    a.axhspan(m - sd, m + sd, color=OKABE_ITO[3], alpha=0.12, lw=0,
              label=f"+- sd {sd:.3f} m (<= {rs.threshold:g} m: {rs.status})")
    finish_axes(a, "stopping distance [m]", "speed at brake application [km/h]",
                "the distance correction to 100 km/h")
    a = ax[1, 0]
    shown = []
    for i, (_, r) in enumerate(done.values()):
        t = time_after_brake(r)
        d = ms.smoothed_decel_mps2(r.traces["time_s"], r.traces["ground_speed_mps"], 0.02) / G
        keep = t >= -0.2
        a.plot(t[keep], d[keep], color=OKABE_ITO[1], lw=0.6,
               label=f"{len(rows)} runs, 20 ms mean" if i == 0 else None)
        shown.append(d[keep])
    a.axhline(extra["mean_decel_g"], color=OKABE_ITO[3], lw=1.0,
              label=f"v^2 / (2 g mean distance): {extra['mean_decel_g']:.3f} g")
    set_robust_ylim(a, shown)
    finish_axes(a, "deceleration [g]", T_AXIS, "deceleration")
    a = ax[1, 1]
    name, (_, r) = next(iter(done.items()))
    shown = _speeds(a, r, None, "")
    rn = _req(reqs, "no_lock")
    mark_threshold(a, 15.0, "15 km/h: locks count above", color="#666666", ls=":")
    set_robust_ylim(a, shown, keep=(15.0,))
    finish_axes(a, "speed [km/h]", T_AXIS,
                f"{name}: the four wheels (no wheel locked in any run: {rn.status})")
    return fig


def iso21994_figure(done, reqs, extra, path: Path) -> Path:
    return save_png(draw_iso21994(done, reqs, extra), path)


# --- ISO 14512 and ISO 7975: quantities at time points -------------------------------

def _runs(done):
    return [(m, r) for m, r in done.values() if m.name != "calibration"]


def _mean_decel_since_t0(res) -> tuple[np.ndarray, np.ndarray]:
    """(t, mean deceleration over [t0, t]) for t at least 0.1 s after t0: the quantity
    both standards read at their time points, as a curve."""
    tr = res.traces
    t = time_after_brake(res)
    v0 = ms.value_at(t, tr["ground_speed_mps"], 0.0)
    keep = t >= 0.1
    return t[keep], (v0 - tr["ground_speed_mps"][keep]) / t[keep]


def _decel_panel(a, runs, extra, colors, x_max: float, pts) -> None:
    """The mean deceleration since brake application of each run, the reported values
    as markers (``pts``: the time points to mark, or None)."""
    shown = []
    for i, (m, r) in enumerate(runs):
        t, d = _mean_decel_since_t0(r)
        keep = t <= x_max
        a.plot(t[keep], d[keep], color=colors[i], lw=1.0, label=_run_label(m))
        shown.append(d[keep])
    _points(a, runs, extra, "decel_mps2", 1.0, colors)
    if pts is not None:
        mark_times(a, pts)
    set_robust_ylim(a, shown)
    finish_axes(a, "mean deceleration since t0 [m/s^2]", T_AXIS,
                "mean deceleration over [t0, t]")


def _speed_panel(a, runs, colors, pts) -> None:
    """Each run's car speed to standstill, the time points marked."""
    shown = []
    for i, (m, r) in enumerate(runs):
        shown += _speeds(a, r, colors[i], f"{m.name}: ", wheels=False)
    mark_times(a, pts)
    set_robust_ylim(a, shown)
    finish_axes(a, "speed [km/h]", T_AXIS, "the runs to standstill")


def _points(ax, runs, extra, key: str, scale: float, colors, values=None) -> None:
    """The reported values at the time points, as markers on their curves (``gid``:
    the run and the quantity). ``values(q)``: [(time point, value)] where a quantity is
    not read at the time points as it is."""
    for i, (m, _) in enumerate(runs):
        q = extra["quantities"][m.name]
        if values is not None:
            pts = values(q)
        elif key in q:  # ISO 7975: one row per run, read at t0 + 1 s
            pts = [(float(extra["time_points_s"][-1]), q[key])]
        else:  # ISO 14512: a row per time point
            pts = [(float(tp), q[tp][key]) for tp in q]
        ax.plot([p[0] for p in pts], [p[1] * scale for p in pts], "o", color=colors[i],
                ms=4, mfc="white", label="reported" if i == 0 else None, gid=f"{m.name}_{key}")


def draw_iso14512(done, reqs, extra, title: str):
    runs = _runs(done)
    pts = [float(p) for p in extra["time_points_s"]]
    colors = [OKABE_ITO[(i % 7) + 1] for i in range(len(runs))]
    fig, ax = new_figure(3, 2, 15.0, 11.0, title)
    x_max = max(pts) + 1.0
    panels = (
        (ax[0, 0], "yaw rate [deg/s]", "yaw rate", "yaw_rate_deg_s", 1.0,
         lambda r, t, k0: r.traces["yaw_rate_rad_s"] * DEG),
        (ax[0, 1], "yaw angle from t0 [deg]", "yaw angle", "yaw_deg", 1.0,
         lambda r, t, k0: (np.unwrap(r.traces["yaw_rad"])
                           - np.unwrap(r.traces["yaw_rad"])[k0]) * DEG),
        (ax[1, 0], "lateral deviation from t0 [m]", "lateral deviation (left +)", "lateral_m",
         1.0, lambda r, t, k0: r.traces["y_m"] - r.traces["y_m"][k0]),
    )
    for a, ylabel, title_, key, scale, get in panels:
        shown = []
        for i, (m, r) in enumerate(runs):
            t = time_after_brake(r)
            k0 = min(int(np.searchsorted(t, 0.0)), len(t) - 1)
            keep = (t >= -0.5) & (t <= x_max)
            y = get(r, t, k0)
            a.plot(t[keep], y[keep], color=colors[i], lw=1.0, label=_run_label(m))
            shown.append(y[keep])
        _points(a, runs, extra, key, scale, colors)
        mark_times(a, pts)
        set_robust_ylim(a, shown)
        finish_axes(a, ylabel, T_AXIS, title_)
    a = ax[1, 1]
    _decel_panel(a, runs, extra, colors, x_max, pts)
    _speed_panel(ax[2, 0], runs, colors, pts)
    for a in ax[:2].flat:
        a.set_xlim(-0.5, x_max)
    _full_wheels(ax[2, 1], done, reqs, pts)
    return fig


def _run_label(m) -> str:
    d = m.meta.get("demand_g", m.meta.get("demand_mps2", "full"))
    if m.name == "full" or d is None:
        return f"{m.name}: full pedal"
    return f"{m.name}: demand {d:g} {'g' if 'demand_g' in m.meta else 'm/s^2'}"


def _full_wheels(a, done, reqs, pts):
    mn, r = done["full"]
    shown = _speeds(a, r, None, "")
    mark_times(a, pts)
    mark_threshold(a, 15.0, "15 km/h: locks count above", color="#666666", ls=":")
    set_robust_ylim(a, shown, keep=(15.0,))
    finish_axes(a, "speed [km/h]", T_AXIS,
                f"full pedal: the four wheels (no lock: {_req(reqs, 'full_no_lock').status})")


def draw_iso7975(done, reqs, extra, title: str):
    runs = _runs(done)
    pts = [float(p) for p in extra["time_points_s"]]
    half = 0.5 * float(extra["average_window_s"])
    colors = [OKABE_ITO[(i % 7) + 1] for i in range(len(runs))]
    q0 = extra["quantities"][runs[0][0].name]
    fig, ax = new_figure(4, 2, 15.0, 14.0,
                         f"{title}: radius at t0 {q0['radius_m']:.1f} m, lateral acceleration "
                         f"{q0['ay0_mps2']:.2f} m/s^2")
    x_min, x_max = -1.0, max(pts) + 1.5

    def windows(a):
        for i, p in enumerate(pts):
            mark_window(a, p - half, p + half,
                        f"{2 * half:g} s means at t0, t0 + {pts[-1]:g} s" if i == 0 else None,
                        gid=f"average_{p:g}", color="#000000", alpha=0.12)

    def curve_panel(a, ylabel, title_, get, key=None, scale=1.0, keep_vals=(), values=None):
        shown = []
        for i, (m, r) in enumerate(runs):
            t = time_after_brake(r)
            keep = (t >= x_min) & (t <= x_max)
            y = get(r, t)
            a.plot(t[keep], y[keep], color=colors[i], lw=1.0, label=_run_label(m))
            shown.append(y[keep])
        if key:
            _points(a, runs, extra, key, scale, colors, values)
        set_robust_ylim(a, shown, keep=keep_vals)
        a.set_xlim(x_min, x_max)
        finish_axes(a, ylabel, T_AXIS, title_)

    def n_avg(r) -> int:  # samples in the averaging window
        return max(1, int(round(2 * half / float(np.median(np.diff(r.traces["time_s"]))))))

    a = ax[0, 0]
    windows(a)
    t1 = pts[-1]
    curve_panel(a, "yaw rate [deg/s]", f"yaw rate ({2 * half:g} s mean), reported: its ratio "
                f"t0 + {t1:g} s to t0", lambda r, t: ms.smooth(r.traces["yaw_rate_rad_s"],
                                                            n_avg(r)) * DEG,
                "yaw_rate_ratio", values=lambda q: [
                    (0.0, q["yaw_rate0_deg_s"]), (t1, q["yaw_rate0_deg_s"] * q["yaw_rate_ratio"])])
    a = ax[0, 1]
    windows(a)
    r_ay = [r for r in reqs if r.id.endswith("_ay0")][0]
    # the test condition at t0: 5 +- 0.5 m/s^2 (the _ay0 rows' tolerance), over the
    # steady state before the brake application
    nominal = float(extra["lateral_accel_mps2"])
    for sign in (1.0, -1.0):
        mark_threshold(a, nominal + sign * r_ay.threshold,
                       f"{nominal:g} +- {r_ay.threshold:g} m/s^2 at t0" if sign > 0 else None,
                       gid="ay0", span=(x_min, half), color=OKABE_ITO[2])
    curve_panel(a, "lateral acceleration [m/s^2]",
                f"lateral acceleration, path normal ({2 * half:g} s mean), reported: its ratio",
                lambda r, t: ms.smooth(ms.path_normal_accel(r.traces["time_s"], r.traces["x_m"],
                                                            r.traces["y_m"]), n_avg(r)),
                "ay_ratio", values=lambda q: [(0.0, q["ay0_mps2"]),
                                              (t1, q["ay0_mps2"] * q["ay_ratio"])],
                keep_vals=(nominal + r_ay.threshold, nominal - r_ay.threshold))
    a = ax[1, 0]
    mark_times(a, pts[1:], label=f"t0 + {pts[-1]:g} s")

    def yaw_dev(r, t):
        q = extra["quantities"][_name_of(done, r)]
        yaw = np.unwrap(r.traces["yaw_rad"])
        y0 = ms.value_at(t, yaw, 0.0)
        return (yaw - y0 - math.radians(q["yaw_rate0_deg_s"]) * t) * DEG

    curve_panel(a, "yaw angle minus the circle's [deg]", "yaw angle departure from the circle",
                yaw_dev, "yaw_dev_deg")
    a = ax[1, 1]
    mark_times(a, pts[1:], label=f"t0 + {pts[-1]:g} s")

    def path_dev(r, t):
        q = extra["quantities"][_name_of(done, r)]
        return ms.circle_deviation_m(q["x0_m"], q["y0_m"], q["course0_rad"], q["radius_m"],
                                     r.traces["x_m"], r.traces["y_m"])

    curve_panel(a, "path deviation, outward + [m]", "distance from the circle at t0",
                path_dev, "path_dev_m")
    a = ax[2, 0]
    mark_times(a, pts[1:], label=f"t0 + {pts[-1]:g} s")
    _decel_panel(a, runs, extra, colors, x_max, None)
    a.set_xlim(x_min, x_max)
    _speed_panel(ax[2, 1], runs, colors, pts)
    a = ax[3, 0]
    for i, (m, r) in enumerate(runs):
        q = extra["quantities"][m.name]
        tr = r.traces
        a.plot(tr["x_m"], tr["y_m"], color=colors[i], lw=1.0, label=_run_label(m))
        xs = [ms.value_at(tr["time_s"], tr["x_m"], r.scenario.brake_start_s + p) for p in pts]
        ys = [ms.value_at(tr["time_s"], tr["y_m"], r.scenario.brake_start_s + p) for p in pts]
        a.plot(xs, ys, "o", color=colors[i], ms=4, mfc="white")
    q = extra["quantities"][runs[0][0].name]
    cx = q["x0_m"] - q["radius_m"] * math.sin(q["course0_rad"])
    cy = q["y0_m"] + q["radius_m"] * math.cos(q["course0_rad"])
    phi = np.linspace(0.0, 2 * math.pi, 721)
    a.plot(cx + abs(q["radius_m"]) * np.cos(phi), cy + abs(q["radius_m"]) * np.sin(phi),
           color="#666666", ls=":", lw=0.9, label=f"the circle at t0, R {q['radius_m']:.1f} m")
    a.plot([], [], "o", color="#666666", ms=4, mfc="white", label="t0 and t0 + 1 s")
    a.set_aspect("equal", adjustable="datalim")
    finish_axes(a, "y [m]", "x [m]", "path")
    _full_wheels(ax[3, 1], done, reqs, pts)
    ax[3, 1].set_xlim(x_min, None)
    return fig


def _name_of(done, res) -> str:
    for name, (_, r) in done.items():
        if r is res:
            return name
    raise KeyError("run")


def iso14512_figure(done, reqs, extra, path: Path, title: str) -> Path:
    return save_png(draw_iso14512(done, reqs, extra, title), path)


def iso7975_figure(done, reqs, extra, path: Path, title: str) -> Path:
    return save_png(draw_iso7975(done, reqs, extra, title), path)
