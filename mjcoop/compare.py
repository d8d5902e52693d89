"""``mjcoop compare``: the paper's test (section 4), ABS against cooperative control.

Both controllers brake the same car from the same speed on the same road with the same
demand; by default the paper's HILS case: 100 km/h on the wet road with mu = 0.5, a
demanded deceleration (1.5 g) above what the road allows. The table puts each figure
next to the paper's where it gives one (4.1, 4.2); ``--json`` prints
``{"abs": {...}, "coop": {...}}``; ``--out DIR`` writes the panels of Figures 17 (ABS)
and 18 (cooperative control).

Figures scored here, from the results' traces only (outputs never reach into a loop):

* slip (max and mean, front and rear axles): while the car is faster than 15 km/h after
  braking starts (as ``max_slip`` in the summary);
* mean mu_est (front, rear): the controller's ``mu_est`` signal from 0.5 s after braking
  starts until the car is slower than 15 km/h (``None`` for a controller without one);
* energy recovered: ``integral of max(0, -T_m N w) dt`` summed over the four motors, with
  ``T_m`` the rotor torque and ``N w`` the rotor speed, in kJ (the ABS leaves the motors
  passive: 0).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mjcoop.outputs.figures import (
    BAR,
    KMH,
    WHEEL_COLORS,
    finish_axes,
    legend_beside,
    new_figure,
    save_png,
    set_robust_ylim,
)
from mjcoop.outputs.files import make_out_dir
from mjcoop.sim.result import WHEELS, Result
from mjcoop.sim.summary import SCORING_SPEED_MPS

CONTROLLERS = ("abs", "coop")
MU_WINDOW_DELAY_S = 0.5

PAPER = {
    "abs": {"braking_time_s": 6.8, "slip": "20-30 %, to 90 % late",
            "mu_front": None, "mu_rear": None},
    "coop": {"braking_time_s": 4.9, "slip": "< 15 %",
             "mu_front": "0.5 rising to 0.65", "mu_rear": "~0.5"},
}
"""The paper's figures (4.1, 4.2). Its 4.9 s is faster than an ideal brake on a road
whose peak is 0.5 (5.66 s): compare by ratios and against our own physical limit."""


# ------------------------------------------------------------------ metrics


def _braking_window(res: Result) -> np.ndarray:
    t = res.traces["time_s"]
    return t >= res.scenario.brake_start_s - 1e-9


def energy_recovered_kj(res: Result) -> float:
    """``integral of max(0, -T_m N w) dt`` over the four motors, kJ (trapezoidal)."""
    tr = res.traces
    t = tr["time_s"]
    gear = res.scenario.vehicle.motor.gear_ratio
    power = -tr["motor_torque_nm"] * gear * tr["wheel_speed_rad_s"]
    p = np.clip(power, 0.0, None).sum(axis=1)
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)) / 1e3)


def compare_metrics(res: Result) -> dict:
    """The ``mjcoop brake --json`` summary plus the comparison's own figures."""
    tr = res.traces
    t = tr["time_s"]
    v = tr["ground_speed_mps"]
    braking = _braking_window(res)
    fast = braking & (v > SCORING_SPEED_MPS)
    slip = tr["slip"]
    out = dict(res.summary)
    for axle, cols in (("front", [0, 1]), ("rear", [2, 3])):
        s = slip[fast][:, cols]
        out[f"max_slip_{axle}"] = float(s.max()) if s.size else 0.0
        out[f"mean_slip_{axle}"] = float(s.mean()) if s.size else 0.0
    mu = res.controller_traces.get("mu_est")
    win = fast & (t >= res.scenario.brake_start_s + MU_WINDOW_DELAY_S)
    for axle, cols in (("front", [0, 1]), ("rear", [2, 3])):
        if mu is None or not win.any():
            out[f"mean_mu_est_{axle}"] = None
        else:
            out[f"mean_mu_est_{axle}"] = float(mu[win][:, cols].mean())
    out["energy_recovered_kj"] = energy_recovered_kj(res)
    return out


# ------------------------------------------------------------------ table


def _f(x, fmt="{:.2f}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return fmt.format(x)


def format_table(metrics: dict, scenario) -> str:
    """The readable comparison; km/h and % at this edge only."""
    cols = [c for c in CONTROLLERS if metrics.get(c) is not None]
    head = (f"mjcoop compare: {scenario.speed_kmh:g} km/h, road {scenario.road.describe()}, "
            f"demand {scenario.demand_g:g} g   (paper 4: HILS, wet road mu = 0.5, 100 km/h, "
            f"demand above the road's limit)")
    rows: list[tuple[str, list[str]]] = []

    def pct(x):
        return _f(None if x is None else 100.0 * x, "{:.1f} %")

    def add(label, fn, paper=None):
        vals = []
        for c in cols:
            vals.append(fn(metrics[c]))
            vals.append(paper(c) if paper else "")
        rows.append((label, vals))

    add("verdict", lambda m: ("" if m["valid"] else "INVALID ") + m["outcome"])
    add("braking time", lambda m: _f(m["stopping_time_s"], "{:.2f} s"),
        lambda c: f"{PAPER[c]['braking_time_s']:g} s")
    add("braking distance", lambda m: _f(m["stopping_distance_m"], "{:.1f} m"))
    add("physical limit", lambda m: _f(m["physical_limit_time_s"], "{:.2f} s"))
    add("efficiency", lambda m: _f(m["efficiency"], "{:.3f}"))
    add("max slip front", lambda m: pct(m["max_slip_front"]), lambda c: PAPER[c]["slip"])
    add("max slip rear", lambda m: pct(m["max_slip_rear"]))
    add("mean slip front", lambda m: pct(m["mean_slip_front"]))
    add("mean slip rear", lambda m: pct(m["mean_slip_rear"]))
    add("mean mu_est front", lambda m: _f(m["mean_mu_est_front"], "{:.3f}"),
        lambda c: PAPER[c]["mu_front"] or "")
    add("mean mu_est rear", lambda m: _f(m["mean_mu_est_rear"], "{:.3f}"),
        lambda c: PAPER[c]["mu_rear"] or "")
    add("energy recovered", lambda m: _f(m["energy_recovered_kj"], "{:.0f} kJ"))
    add("wheel locked", lambda m: ", ".join(w for w in WHEELS if m["wheel_locked"][w]) or "none")
    if _lateral_case(scenario):  # split road or steering: the stability figures too
        add("max |yaw|", lambda m: _f(m["max_abs_yaw_deg"], "{:.1f} deg"))
        add("max |yaw rate|", lambda m: _f(m["max_abs_yaw_rate_deg_s"], "{:.1f} deg/s"))
        add("max |lateral offset|", lambda m: _f(m["max_abs_lateral_offset_m"], "{:.2f} m"))
        add("hand-wheel first 2 s", lambda m: _f(m.get("max_handwheel_deg_first_2s"), "{:.0f} deg"))
        add("hand-wheel max", lambda m: _f(m.get("max_handwheel_deg"), "{:.0f} deg"))
    add("real-time factor", lambda m: _f(m["real_time_factor"], "{:.1f}"))
    widths = [22] + [max(12, max(len(r[1][k]) for r in rows) + 2) for k in range(2 * len(cols))]
    names = []
    for c in cols:
        names += [c, f"paper {c}"]
    lines = [head, "".join(n.ljust(wd) for n, wd in zip([""] + names, widths)).rstrip()]
    for label, vals in rows:
        lines.append("".join(x.ljust(wd) for x, wd in zip([label] + vals, widths)).rstrip())
    if "abs" in cols and "coop" in cols:
        ta, tc = metrics["abs"]["stopping_time_s"], metrics["coop"]["stopping_time_s"]
        if ta and tc and math.isfinite(ta) and math.isfinite(tc):
            lines.append(f"coop / ABS braking time {tc / ta:.3f}   (paper 4.9 / 6.8 = "
                         f"{4.9 / 6.8:.3f}; the paper's 4.9 s beats an ideal stop on mu = 0.5, "
                         f"so compare ratios and efficiencies)")
    return "\n".join(lines)


def _lateral_case(scenario) -> bool:
    """A road whose sides differ somewhere, or a driver who steers."""
    split = any(p.get("side") != "both" for p in scenario.road.to_dicts())
    return split or bool(scenario.steering) or scenario.driver.mode != "open_loop"


# ------------------------------------------------------------------ figures

def _time(res: Result):
    tr = res.traces
    t = tr["time_s"] - res.scenario.brake_start_s
    keep = t >= -0.1
    return t, keep


def _style(i: int) -> dict:
    """The figures' wheel colours (mjcoop.outputs.figures: Okabe-Ito, front blues, rear
    oranges); left wheels solid, right wheels dashed (they coincide on a straight uniform
    road)."""
    return {"color": WHEEL_COLORS[WHEELS[i]], "lw": 1.0,
            "ls": "-" if i % 2 == 0 else (0, (4, 3))}


def _decel(ax, res, title):
    tr = res.traces
    t, k = _time(res)
    v = tr["vehicle_speed_mps"]
    dt = np.gradient(tr["time_s"])
    a = -np.gradient(v) / dt
    n = max(1, int(round(0.02 / float(np.median(dt)))))
    a = np.convolve(a, np.ones(n) / n, mode="same")
    ax.plot(t[k], a[k], color="black", lw=1.0, label="deceleration (20 ms mean)")
    mu = res.traces["road_mu"].mean(axis=1)  # the four wheels' mean: a split road's too
    ax.plot(t[k], mu[k] * 9.81, color="grey", ls=":", lw=1.0, label="mean peak mu x g")
    ax.set_ylabel("deceleration [m/s^2]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title)
    legend_beside(ax)


def _speeds(ax, res, cols, title):
    tr = res.traces
    t, k = _time(res)
    ax.plot(t[k], tr["vehicle_speed_mps"][k] * KMH, color="black", lw=1.6, label="V (vehicle)")
    for i in cols:
        ax.plot(t[k], tr["wheel_linear_speed_mps"][k, i] * KMH, **_style(i),
                label=f"V_w {WHEELS[i]} (r w)")
    if "speed_est_mps" in res.controller_traces:
        ax.plot(t[k], res.controller_traces["speed_est_mps"][k] * KMH, color="#009E73",
                lw=0.9, ls="--", label="V estimated")
    ax.set_ylabel("speed [km/h]")
    ax.set_title(title)
    legend_beside(ax)


def _slip(ax, res, title):
    tr = res.traces
    t, k = _time(res)
    v = tr["vehicle_speed_mps"]
    fast = k & (v > SCORING_SPEED_MPS)
    for i in range(4):
        s = np.where(fast, tr["slip"][:, i], np.nan)
        ax.plot(t[k], 100.0 * s[k], **_style(i), label=f"slip {WHEELS[i]}")
    ax.axhline(15.0, color="grey", ls=":", lw=1.0, label="15 %")
    ax.set_ylabel("slip [%] (above 15 km/h)")
    ax.set_ylim(bottom=min(-2.0, ax.get_ylim()[0]))
    ax.set_title(title)
    legend_beside(ax)


def _pressures(ax, res, title):
    tr = res.traces
    t, k = _time(res)
    ax.plot(t[k], tr["booster_pressure_pa"][k] * BAR, color="black", lw=1.0,
            label="booster (master)")
    if "p_cmd_pa" in res.controller_traces:
        ax.plot(t[k], res.controller_traces["p_cmd_pa"][k] * BAR, color="grey", lw=0.8,
                ls="--", label="command")
    for i in range(4):  # all four: on a split road left and right differ
        ax.plot(t[k], tr["caliper_pressure_pa"][k, i] * BAR, **_style(i),
                label=f"P_fb {WHEELS[i]}")
    shown = [tr["booster_pressure_pa"][k] * BAR, tr["caliper_pressure_pa"][k] * BAR]
    if "p_cmd_pa" in res.controller_traces:  # a command's step is data too
        shown.append(res.controller_traces["p_cmd_pa"][k] * BAR)
    set_robust_ylim(ax, shown)
    ax.set_ylabel("pressure [bar]")
    ax.set_title(title)
    legend_beside(ax)


def _friction_torque(ax, res, title):
    tr = res.traces
    t, k = _time(res)
    for i in range(4):
        ax.plot(t[k], tr["brake_torque_nm"][k, i], **_style(i), label=f"T_fb {WHEELS[i]}")
    set_robust_ylim(ax, [tr["brake_torque_nm"][k]])
    ax.set_ylabel("friction brake torque [N m]")
    ax.set_title(title)
    legend_beside(ax)


def _mu(ax, res, title):
    t, k = _time(res)
    mu = res.controller_traces["mu_est"]
    for i in range(4):
        ax.plot(t[k], mu[k, i], **_style(i), label=f"mu_est {WHEELS[i]}")
    ax.plot(t[k], res.traces["road_mu"][k, 0], color="black", ls=":", lw=1.0,
            label="road peak mu")
    ax.set_ylabel("mu [-]")
    ax.set_ylim(0.0, max(1.0, 1.2 * float(np.nanmax(mu[k])) if k.any() else 1.0))
    ax.set_title(title)
    legend_beside(ax)


def _tlimit(ax, res, title):
    t, k = _time(res)
    tl = res.controller_traces["t_limit_nm"]
    for i in range(4):
        ax.plot(t[k], tl[k, i], **_style(i), label=f"T_limit {WHEELS[i]}")
    set_robust_ylim(ax, [tl[k]])
    ax.set_ylabel("torque limit (wheel) [N m]")
    ax.set_title(title)
    legend_beside(ax)


def _motor(ax, res, title):
    tr = res.traces
    t, k = _time(res)
    gear = res.scenario.vehicle.motor.gear_ratio
    for i in range(4):
        ax.plot(t[k], -gear * tr["motor_torque_nm"][k, i], **_style(i),
                label=f"N T_m {WHEELS[i]} (braking +)")
    if "regen_avail_nm" in res.controller_traces:
        ax.plot(t[k], res.controller_traces["regen_avail_nm"][k, 0], color="grey", lw=0.8,
                ls="--", label="regen limit (16 kW / 125 N m)")
    ax.axhline(0.0, color="black", lw=0.5)
    set_robust_ylim(ax, [-gear * tr["motor_torque_nm"][k]])
    ax.set_ylabel("motor torque at wheel [N m]")
    ax.set_title(title)
    legend_beside(ax)


def figures(results: dict, out_dir) -> list[Path]:
    """Write ``fig17_abs.png`` and ``fig18_coop.png`` (the panels of the paper's Figures
    17 and 18) for the results present, plus ``compare_speeds.png`` when both are.
    Returns the paths written."""
    out = make_out_dir(Path(out_dir))  # its parent was checked before the runs
    written = []
    for key, (name, title, paper_s, grid, panels) in _FIGURES.items():
        res = results.get(key)
        if res is None:
            continue
        rows, cols, size = grid
        s = res.summary
        fig, axs = new_figure(rows, cols, *size, sharex=True,
                              title=f"{title}, {res.scenario.speed_kmh:g} km/h on "
                                    f"{res.scenario.road.describe()}: stop in "
                                    f"{_f(s['stopping_time_s'])} s (paper {paper_s} s)")
        for ax, (draw, label) in zip(axs.flat, panels):
            draw(ax, res, label)
        for ax in axs[-1]:
            ax.set_xlabel("time after brake application [s]")
        written.append(save_png(fig, out / name))
    if results.get("abs") is not None and results.get("coop") is not None:
        fig, axs = new_figure(1, 1, 9.5, 4.5, title="ABS against cooperative control")
        ax = axs[0, 0]
        for name, c in (("abs", "#D55E00"), ("coop", "#0072B2")):
            r = results[name]
            t, k = _time(r)
            ax.plot(t[k], r.traces["vehicle_speed_mps"][k] * KMH, color=c, lw=1.5,
                    label=f"{name}: vehicle, stop in {_f(r.summary['stopping_time_s'])} s")
            ax.plot(t[k], r.traces["wheel_linear_speed_mps"][k, 0] * KMH, color=c, lw=0.6,
                    alpha=0.6, label=f"{name}: wheel fl (r w)")
        finish_axes(ax, "speed [km/h]", "time after brake application [s]")
        written.append(save_png(fig, out / "compare_speeds.png"))
    return written


def _front(ax, res, label):
    _speeds(ax, res, (0, 1), label)


def _rear(ax, res, label):
    _speeds(ax, res, (2, 3), label)


# key -> (file, title, paper's braking time, (rows, cols, figsize), panels in order)
_FIGURES = {
    "abs": ("fig17_abs.png", "Figure 17: ABS braking", "6.8", (3, 2, (12, 10)), (
        (_front, "(a) front wheels"),
        (_rear, "(b) rear wheels"),
        (_slip, "(c) slip ratio"),
        (_pressures, "(d) brake pressures"),
        (_friction_torque, "(e) friction brake torque"),
        (_decel, "vehicle deceleration (the motors stay passive)"),
    )),
    "coop": ("fig18_coop.png", "Figure 18: cooperative control", "4.9", (4, 2, (12, 13)), (
        (_front, "(a) front wheels"),
        (_rear, "(b) rear wheels"),
        (_slip, "(c) slip ratio"),
        (_mu, "(d) estimated road friction coefficient"),
        (_pressures, "(e) friction braking pressure"),
        (_friction_torque, "(f) friction brake torque"),
        (_tlimit, "(g) torque limit T_limit (eq 13)"),
        (_motor, "(h) motor torque"),
    )),
}
