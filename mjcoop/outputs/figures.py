"""Figures of runs: the panels that ``mjcoop plot``, ``brake --out`` and ``compare`` draw.

One style for every figure the project writes: the Okabe-Ito palette (distinguishable
with the common colour-vision deficiencies), wheels by colour within one run and runs by
colour across an overlay (wheels then by line style), legends beside the axes rather than
over the data, all four wheels wherever a quantity is per wheel (a split road is the
point of a left/right difference), and robust axis limits: a spike (an ABS or a
controller hand-back for one step) does not set the scale, and the panel says so.

A run here is anything with ``traces``, ``controller_traces``, ``units`` and ``summary``:
a :class:`~mjcoop.sim.result.Result`, or a trace file read back
(:func:`mjcoop.outputs.export.read_trace`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from mjcoop.channels import WHEELS
from mjcoop.errors import InputError
from mjcoop.outputs.files import atomic_path

OKABE_ITO = ("#000000", "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9",
             "#F0E442")
"""Okabe and Ito's colour-blind-safe palette (black first)."""
WHEEL_COLORS = {"fl": "#0072B2", "fr": "#56B4E9", "rl": "#D55E00", "rr": "#E69F00"}
"""Front blues, rear oranges; left dark, right light."""
WHEEL_LINES = {"fl": "-", "fr": (0, (5, 2)), "rl": (0, (1, 1.5)), "rr": (0, (5, 1.5, 1, 1.5))}
"""Wheels by line style when colours stand for runs."""
SERIES_COLORS = ("#000000", "#009E73", "#CC79A7", "#666666")
"""Colours of a one-run panel's whole-car series (booster, its command, ...): none of the
wheels' colours, so that a command is not read as a wheel."""
KMH, BAR, DEG = 3.6, 1e-5, 180.0 / math.pi
ROBUST_QUANTILE = 0.005
"""Axis limits cover the samples between this quantile and its complement, plus a margin;
a panel with samples beyond them says so."""


def robust_limits(values: list[np.ndarray], pad: float = 0.08,
                  include_zero: bool = False) -> tuple[float, float, bool]:
    """``(lo, hi, clipped)``: limits that hold all but the extreme 0.5 % at each end, unless
    the extremes lie within a quarter of the span (then everything is shown)."""
    data = np.concatenate([np.ravel(v)[np.isfinite(np.ravel(v))] for v in values] or [np.zeros(0)])
    if data.size == 0:
        return -1.0, 1.0, False
    lo_all, hi_all = float(data.min()), float(data.max())
    lo, hi = (float(x) for x in np.quantile(data, [ROBUST_QUANTILE, 1.0 - ROBUST_QUANTILE]))
    span = max(hi - lo, 1e-12)
    clipped = lo_all < lo - 0.25 * span or hi_all > hi + 0.25 * span
    if not clipped:
        lo, hi = lo_all, hi_all
    if include_zero:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    span = hi - lo
    if span <= 1e-9 * max(1.0, abs(hi), abs(lo)):  # a constant: a unit band around it
        return lo - 1.0, hi + 1.0, clipped
    return lo - pad * span, hi + pad * span, clipped


def set_robust_ylim(ax, values: list[np.ndarray], include_zero: bool = True,
                    keep: tuple[float, ...] = ()) -> None:
    """:func:`robust_limits` on ``ax``, widened to show the values of ``keep`` (the
    thresholds drawn in the panel: a limit off the scale says nothing), and a note in the
    panel when a spike is clipped."""
    lo, hi, clipped = robust_limits(values, include_zero=include_zero)
    keep = [float(k) for k in keep if math.isfinite(k)]
    if keep:
        k_lo, k_hi = min(keep), max(keep)
        margin = 0.05 * (max(hi, k_hi) - min(lo, k_lo))
        lo, hi = min(lo, k_lo - margin), max(hi, k_hi + margin)
    ax.set_ylim(lo, hi)
    if clipped:
        # beside the axes, under the legend: a note in the panel would sit on the data
        ax.text(1.01, 0.0, "scale clipped:\nspikes beyond it", transform=ax.transAxes,
                ha="left", va="bottom", fontsize=6, color="#666666")


def legend_beside(ax) -> None:
    """The legend to the right of the axes, outside the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False,
              ncol=1 if len(ax.get_legend_handles_labels()[0]) <= 10 else 2,
              borderaxespad=0.0)


def finish_axes(ax, ylabel: str, xlabel: str | None = None, title: str | None = None) -> None:
    """The panels' common dress: unit-bearing labels, a light grid, small ticks, the
    legend beside the axes."""
    ax.set_ylabel(ylabel, fontsize=8)
    if xlabel is not None:
        ax.set_xlabel(xlabel, fontsize=8)
    if title is not None:
        ax.set_title(title, fontsize=8, loc="left")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.tick_params(labelsize=7)
    if ax.get_legend_handles_labels()[0]:
        legend_beside(ax)


def mark_threshold(ax, value: float, label: str | None, *, gid: str | None = None,
                   span: tuple[float, float] | None = None, color: str = "#000000",
                   ls="--"):
    """A threshold as a horizontal line at ``value`` (over the x range ``span`` only,
    where the limit holds for a while); ``gid`` names the requirement it belongs to."""
    if span is None:
        line = ax.axhline(value, color=color, ls=ls, lw=0.9, label=label)
    else:
        line = ax.plot(span, (value, value), color=color, ls=ls, lw=0.9, label=label)[0]
    line.set_gid(gid)
    return line


def mark_window(ax, x0: float, x1: float, label: str | None, *, gid: str | None = None,
                color: str = "#000000", alpha: float = 0.1):
    """An evaluation window as a shaded span from ``x0`` to ``x1``."""
    patch = ax.axvspan(x0, x1, color=color, alpha=alpha, lw=0, label=label)
    patch.set_gid(gid)
    return patch


def mark_times(ax, times, label: str | None = "time points", gid: str | None = None) -> list:
    """The instants the quantities are read at, as dotted vertical lines (one legend
    entry)."""
    lines = []
    for i, t in enumerate(times):
        line = ax.axvline(float(t), color="#000000", ls=":", lw=0.8,
                          label=label if i == 0 else None)
        line.set_gid(gid)
        lines.append(line)
    return lines


def new_figure(rows: int, cols: int, width_in: float, height_in: float, title: str = "",
               sharex: bool = False):
    """``(figure, axes[rows, cols])`` with the constrained layout (which makes room for
    the legends beside the axes), not shown (no pyplot: no GUI backend)."""
    from matplotlib.figure import Figure  # lazy: start-up time (matplotlib only for figures)

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axs = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, axs


# -- what each panel shows ---------------------------------------------------------------
# name -> (y label, [(label, getter(run) -> (n,) or (n, 4) array in display units)], zero)

def _tr(name: str, scale: float = 1.0) -> Callable:
    return lambda run: None if name not in run.traces else np.asarray(run.traces[name]) * scale


def _ctr(name: str, scale: float = 1.0) -> Callable:
    return lambda run: (None if name not in run.controller_traces
                        else np.asarray(run.controller_traces[name]) * scale)


def _decel(run):
    tr = run.traces
    t, v = np.asarray(tr["time_s"]), np.asarray(tr["ground_speed_mps"])
    if len(t) < 3:
        return None
    a = -np.gradient(v, t)
    n = max(1, int(round(0.02 / float(np.median(np.diff(t))))))
    return np.convolve(a, np.ones(n) / n, mode="same") / 9.81  # 20 ms mean, in g


def _yaw(run):
    if "yaw_rad" not in run.traces:
        return None
    return np.unwrap(np.asarray(run.traces["yaw_rad"])) * DEG  # a spin reads as turns, not a saw


def _lateral(run):
    tr = run.traces
    if "y_m" not in tr:
        return None
    return np.asarray(tr["y_m"]) - np.asarray(tr["y_m"])[0]  # from where the car started


PANELS: dict[str, tuple[str, list[tuple[str, Callable]], bool]] = {
    "speed": ("speed [km/h]", [("vehicle", _tr("ground_speed_mps", KMH)),
                               ("wheel r w", _tr("wheel_linear_speed_mps", KMH)),
                               ("estimate", _ctr("speed_est_mps", KMH))], True),
    "slip": ("slip [%]", [("slip", _tr("slip", 100.0))], True),
    "pressure": ("pressure [bar]", [("booster", _tr("booster_pressure_pa", BAR)),
                                    ("booster cmd", _tr("booster_pressure_cmd_pa", BAR)),
                                    ("caliper", _tr("caliper_pressure_pa", BAR))], True),
    "brake_torque": ("friction brake torque [N m]", [("T_fb", _tr("brake_torque_nm"))], True),
    "motor_torque": ("motor torque at rotor [N m]", [("T_m", _tr("motor_torque_nm")),
                                                     ("T_m cmd", _tr("motor_torque_cmd_nm"))],
                     True),
    "mu": ("friction coefficient [-]", [("mu_est", _ctr("mu_est")),
                                        ("road peak", _tr("road_mu"))], True),
    "t_limit": ("torque limit [N m]", [("T_limit", _ctr("t_limit_nm"))], True),
    "decel": ("deceleration [g]", [("20 ms mean", _decel),
                                   ("demand", _tr("demand_decel_mps2", 1 / 9.81))], True),
    "yaw": ("yaw [deg]", [("yaw, unwrapped", _yaw)], True),
    "yaw_rate": ("yaw rate [deg/s]", [("yaw rate", _tr("yaw_rate_rad_s", DEG))], True),
    "lateral": ("lateral offset [m]", [("from the start line", _lateral)], True),
    "handwheel": ("hand-wheel [deg]", [("angle", _tr("handwheel_angle_rad", DEG))], True),
    "fz": ("normal load [N]", [("F_z", _tr("fz_n"))], True),
    "regen": ("regen limit per motor [kW]", [("limit", _tr("regen_limit_w", 1e-3))], True),
}


def default_panels(runs: Mapping[str, object]) -> list[str]:
    """The paper-style set (Figs 17, 18), plus yaw, lateral offset and hand-wheel when a
    run steers, yaws or brakes on a split road."""
    names = ["speed", "slip", "pressure", "brake_torque", "motor_torque", "decel"]
    if any("mu_est" in r.controller_traces for r in runs.values()):
        names.insert(5, "mu")
    if any("t_limit_nm" in r.controller_traces for r in runs.values()):
        names.insert(6, "t_limit")

    def lateral_case(r):
        tr = r.traces
        split = "road_mu" in tr and np.ptp(np.asarray(tr["road_mu"]), axis=1).max(initial=0) > 1e-9
        steer = "handwheel_angle_rad" in tr and np.abs(tr["handwheel_angle_rad"]).max(initial=0) > 0
        yawed = "yaw_rad" in tr and np.abs(tr["yaw_rad"]).max(initial=0) > math.radians(1.0)
        return split or steer or yawed

    if any(lateral_case(r) for r in runs.values()):
        names += ["yaw", "lateral", "handwheel"]
    # a panel that would show zero lines only (no motor torque without a motor-using
    # controller, no hand-wheel without steering) says nothing: left out
    return [n for n in names if n not in ("motor_torque", "handwheel") or _any_nonzero(n, runs)]


def _any_nonzero(name: str, runs: Mapping[str, object]) -> bool:
    for run in runs.values():
        for _, get in PANELS[name][1]:
            y = get(run)
            if y is not None and np.nanmax(np.abs(np.asarray(y, dtype=float)), initial=0.0) > 0:
                return True
    return False


def brake_start_s(run) -> float | None:
    """When the driver braked: from the run's scenario (a Result's, or the JSON a trace
    file carries); None when not known (a CSV file)."""
    sc = getattr(run, "scenario", None)
    if isinstance(sc, Mapping):
        value = sc.get("brake_start_s")
    else:
        value = getattr(sc, "brake_start_s", None)
    return float(value) if isinstance(value, (int, float)) else None


def time_after_brake(run) -> np.ndarray:
    """The run's time axis from the brake application (from the start when not known)."""
    t = np.asarray(run.traces["time_s"], dtype=float)
    start = brake_start_s(run)
    return t - start if start is not None else t


def draw_panel(ax, name: str, runs: Mapping[str, object]) -> None:
    """Draw one panel of :data:`PANELS` for every run, with its legend beside the axes."""
    ylabel, series, zero = PANELS[name]
    multi = len(runs) > 1
    shown: list[np.ndarray] = []
    for r_i, (label, run) in enumerate(runs.items()):
        t = time_after_brake(run)
        run_color = OKABE_ITO[r_i % len(OKABE_ITO)]
        n_wheel_series = 0
        for s_i, (what, get) in enumerate(series):
            y = get(run)
            if y is None:
                continue
            y = np.asarray(y, dtype=float)
            prefix = f"{label} " if multi else ""
            if y.ndim == 2:
                first = n_wheel_series == 0
                n_wheel_series += 1
                for w_i, w in enumerate(WHEELS):
                    if multi:  # the run's colour, wheels by style; a second series paler
                        style = {"color": run_color, "ls": WHEEL_LINES[w],
                                 "lw": 0.9 if first else 0.6, "alpha": 1.0 if first else 0.5}
                    else:
                        style = {"color": WHEEL_COLORS[w], "lw": 0.9,
                                 "ls": "-" if s_i == 0 else (0, (3, 2))}
                    ax.plot(t, y[:, w_i], label=f"{prefix}{what} {w}", **style)
                shown.append(y)
            else:
                ls = ("-", (0, (4, 2)), (0, (1, 1)))[s_i % 3]
                if multi:  # broad and pale: not one of the run's thin wheel lines
                    style = {"color": run_color, "lw": 2.2, "alpha": 0.45}
                else:
                    style = {"color": SERIES_COLORS[s_i % len(SERIES_COLORS)],
                             "lw": 1.3 if s_i == 0 else 1.0}
                ax.plot(t, y, ls=ls, label=f"{prefix}{what}", **style)
                shown.append(y)
    set_robust_ylim(ax, shown, include_zero=zero)
    ax.ticklabel_format(axis="y", useOffset=False)
    finish_axes(ax, ylabel)


def plot_runs(runs: Mapping[str, object], panels: list[str] | None = None, title: str = ""):
    """A figure of ``panels`` (default :func:`default_panels`) stacked over a shared time
    axis, the runs overlaid. Returns the matplotlib Figure (not shown)."""
    from matplotlib.figure import Figure  # lazy: start-up time (no pyplot: no GUI backend)

    names = panels or default_panels(runs)
    unknown = [p for p in names if p not in PANELS]
    if unknown:
        raise InputError(f"--signals: unknown panel {unknown[0]!r}; allowed: {', '.join(PANELS)}")
    fig = Figure(figsize=(11, 1.9 * len(names) + 0.8))
    axs = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axs, names):
        draw_panel(ax, name, runs)
    starts = {brake_start_s(r) is not None for r in runs.values()}
    axs[-1].set_xlabel("time after brake application [s]" if starts == {True} else "time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.98 if title else 1))
    return fig


def title_of(runs: Mapping[str, object]) -> str:
    parts = []
    for label, run in runs.items():
        s = run.summary or {}
        if "outcome" in s:
            verdict = ("" if s.get("valid") else "INVALID ") + str(s["outcome"])
            t = s.get("stopping_time_s")
            stop = f", {t:.2f} s" if isinstance(t, float) and math.isfinite(t) else ""
            parts.append(f"{label}: {verdict}{stop}")
        else:
            parts.append(label)
    return "; ".join(parts)


def save_png(fig, path: Path, dpi: int = 110) -> Path:
    """Write whole or not at all."""
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)
