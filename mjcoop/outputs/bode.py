"""Frequency analysis of the actuator models: the ``mjcoop bode`` command.

:func:`analyse` evaluates the python-control models of :mod:`mjcoop.plant.actuators` on a
dense logarithmic grid (1000 points per decade, 0.1 to 1e5 rad/s) and refines every
feature numerically: -3 dB and +3 dB crossings with :func:`scipy.optimize.brentq`,
resonances (local maxima of |G|) with a bounded scalar maximisation. Nothing is
echoed from the design targets; the paper's values are only printed beside ours.

"3 dB" is the half-power factor sqrt(2) (3.0103 dB): -3 dB means
``|G| = |G(0)| / sqrt(2)``, +3 dB means ``|G| = sqrt(2)`` on the normalised in-wheel
response (whose low-frequency gain is 1, see :mod:`mjcoop.plant.actuators`).

:func:`write_figures` draws the counterparts of the paper's Fig 4 (motor and in-wheel
system), Fig 5 (region A of Fig 4) and Fig 8 (electric booster).
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from mjcoop.outputs.figures import save_png
from mjcoop.outputs.files import make_out_dir
from mjcoop.plant.actuators import DelayedLTI, models

PAPER = {
    "motor_bandwidth_rad_s": 100.0,
    "in_wheel_resonances_rad_s": [88.2, 1530.0],
    "in_wheel_plus3db_rad_s": 60.0,
    "booster_bandwidth_rad_s": 22.6,
}
"""The values the paper quotes (2.1.3, 2.2), for comparison only."""

_SQRT2 = math.sqrt(2.0)
_GRID = np.logspace(-1.0, 5.0, 6001)


def _mag_at(model: DelayedLTI, w: float) -> float:
    return float(model.magnitude(np.array([w]))[0])


def _reference_gain(model: DelayedLTI) -> float:
    """|G(0)| of the rational part (the delay has unit magnitude)."""
    g = float(np.abs(control.dcgain(model.system)))
    if not math.isfinite(g) or g == 0.0:
        g = _mag_at(model, float(_GRID[0]))
    return g


def _first_crossing(model: DelayedLTI, level: float, *, upward: bool,
                    grid: np.ndarray = _GRID) -> float:
    """Lowest frequency where |G| goes above (``upward``) or below ``level``; nan if never."""
    mag = model.magnitude(grid)
    beyond = mag > level if upward else mag < level
    idx = np.flatnonzero(beyond)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(grid[0])

    def f(lw: float) -> float:
        return _mag_at(model, 10.0**lw) - level

    return float(10.0 ** brentq(f, math.log10(grid[i - 1]), math.log10(grid[i]), xtol=1e-12))


def bandwidth_rad_s(model: DelayedLTI, grid: np.ndarray = _GRID) -> float:
    """Lowest frequency where |G| falls below |G(0)| / sqrt(2)."""
    return _first_crossing(model, _reference_gain(model) / _SQRT2, upward=False, grid=grid)


def resonances(model: DelayedLTI, grid: np.ndarray = _GRID) -> list[tuple[float, float]]:
    """Local maxima of |G| inside the grid: ``[(omega_rad_s, magnitude), ...]``."""
    mag = model.magnitude(grid)
    inner = np.flatnonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1
    peaks = []
    for i in inner:
        res = minimize_scalar(
            lambda lw: -_mag_at(model, 10.0**lw),
            bounds=(math.log10(grid[i - 1]), math.log10(grid[i + 1])),
            method="bounded",
            options={"xatol": 1e-10},
        )
        w = float(10.0**res.x)
        peaks.append((w, _mag_at(model, w)))
    return peaks


def _db(x: float) -> float:
    return 20.0 * math.log10(x) if x > 0 else -math.inf


def analyse(params=None) -> dict:
    """Bandwidths, resonances and the +3 dB point of the actuator models.

    ``params``: a ``VehicleParams``-like object or None for the defaults (see
    :func:`mjcoop.plant.actuators.models` for the attributes read). Returns plain floats and
    lists (JSON-serialisable).
    """
    m = models(params)
    motor, in_wheel, booster = m["motor"], m["in_wheel"], m["booster"]
    motor_bw = bandwidth_rad_s(motor)
    peaks = resonances(in_wheel)
    plus3 = _first_crossing(in_wheel, _SQRT2, upward=True)
    booster_bw = bandwidth_rad_s(booster)
    bsys = booster.system
    poles = control.poles(bsys)
    wn = float(np.sqrt(np.prod(np.abs(poles))))
    zeta = float(-np.sum(poles.real) / (2.0 * wn))
    return {
        "motor_bandwidth_rad_s": motor_bw,
        "motor_delay_s": motor.delay_s,
        "motor_phase_at_bandwidth_deg": float(motor.phase_deg(np.array([motor_bw]))[0]),
        "in_wheel_low_frequency_gain_db": _db(_mag_at(in_wheel, 1.0)),
        "in_wheel_resonances_rad_s": [w for w, _ in peaks],
        "in_wheel_resonance_peaks_db": [_db(g) for _, g in peaks],
        "in_wheel_plus3db_rad_s": plus3,
        "in_wheel_gain_at_motor_bandwidth_db": _db(_mag_at(in_wheel, motor_bw)),
        "booster_bandwidth_rad_s": booster_bw,
        "booster_natural_frequency_rad_s": wn,
        "booster_damping_ratio": zeta,
        "booster_dead_time_s": booster.delay_s,
        "booster_phase_at_bandwidth_deg": float(booster.phase_deg(np.array([booster_bw]))[0]),
    }


def format_report(d: dict) -> str:
    """Human-readable summary of :func:`analyse`, with the paper's values beside ours."""
    res = ", ".join(f"{w:.1f}" for w in d["in_wheel_resonances_rad_s"]) or "none"
    peaks = ", ".join(f"{g:+.1f}" for g in d["in_wheel_resonance_peaks_db"]) or "-"
    paper_res = ", ".join(f"{w:g}" for w in PAPER["in_wheel_resonances_rad_s"])
    lines = [
        "Actuator frequency responses (3 dB = factor sqrt(2))",
        (f"  in-wheel motor  G_motor     bandwidth (-3 dB)     {d['motor_bandwidth_rad_s']:8.1f} rad/s"
         f"   paper {PAPER['motor_bandwidth_rad_s']:g} rad/s"),
        (f"                              phase there           {d['motor_phase_at_bandwidth_deg']:8.1f} deg"
         f"   (delay {1000 * d['motor_delay_s']:.0f} ms, exact)"),
        (f"  in-wheel system G_in-wheel  low-frequency gain    {d['in_wheel_low_frequency_gain_db']:8.2f} dB"
         "      (at 1 rad/s)"),
        (f"                              above +3 dB from      {d['in_wheel_plus3db_rad_s']:8.1f} rad/s"
         f"   paper ~{PAPER['in_wheel_plus3db_rad_s']:g} rad/s"),
        (f"                              resonances            {res} rad/s"
         f"   paper {paper_res} rad/s"),
        f"                              peak magnitudes       {peaks} dB",
        f"                              gain at motor bw      {d['in_wheel_gain_at_motor_bandwidth_db']:+8.2f} dB",
        (f"  electric booster            bandwidth (-3 dB)     {d['booster_bandwidth_rad_s']:8.1f} rad/s"
         f"   paper {PAPER['booster_bandwidth_rad_s']:g} rad/s"),
        (f"                              w_n, zeta, dead time  {d['booster_natural_frequency_rad_s']:.2f} rad/s,"
         f" {d['booster_damping_ratio']:.2f}, {1000 * d['booster_dead_time_s']:.0f} ms"),
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _new_figure(title: str):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 6.4), dpi=110, layout="constrained")
    ax_mag, ax_ph = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    fig.suptitle(title)
    for ax in (ax_mag, ax_ph):
        ax.set_xscale("log")
        ax.grid(True, which="major", alpha=0.6)
        ax.grid(True, which="minor", alpha=0.2)
    ax_mag.set_ylabel("magnitude [dB]")
    ax_ph.set_ylabel("phase, the delay included [deg]")
    ax_ph.set_xlabel("frequency [rad/s]")
    return fig, ax_mag, ax_ph


def _db_arr(model: DelayedLTI, w: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(model.magnitude(w))


def _phase_without_delay(model: DelayedLTI, w: np.ndarray) -> np.ndarray:
    """The rational part's unwrapped phase (the response times e^{+j w tau})."""
    h = np.asarray(model.frequency_response(w)) * np.exp(1j * w * model.delay_s)
    return np.degrees(np.unwrap(np.angle(h)))


def write_figures(out_dir, params=None) -> list[Path]:
    """Write ``fig4_in_wheel_bode.png``, ``fig5_region_a.png`` and
    ``fig8_booster_bode.png`` into ``out_dir`` (created if needed; its parent must
    exist), each whole or not at all; return their paths."""
    out = make_out_dir(Path(out_dir))
    m = models(params)
    d = analyse(params)
    motor, in_wheel, booster = m["motor"], m["in_wheel"], m["booster"]
    res = d["in_wheel_resonances_rad_s"]
    res_db = d["in_wheel_resonance_peaks_db"]
    paths = []

    # Fig 4: motor vs in-wheel system, 1 .. 1e4 rad/s.
    w = np.logspace(0.0, 4.0, 4001)
    fig, ax_mag, ax_ph = _new_figure("Frequency response of the in-wheel motor and the in-wheel system")
    ax_mag.plot(w, _db_arr(motor, w), "--", color="#0072B2", lw=1.6, label="In-wheel motor G_motor")
    ax_mag.plot(w, _db_arr(in_wheel, w), "-", color="#D55E00", lw=1.6,
                label="In-wheel system G_in-wheel = G_motor G_mech")
    # the delay's -w tau (-1146 deg at 1e4 rad/s for 2 ms) would dwarf the rest: drawn
    # without it, and labelled so
    ax_ph.plot(w, _phase_without_delay(motor, w), "--", color="#0072B2", lw=1.6,
               label="In-wheel motor")
    ax_ph.plot(w, _phase_without_delay(in_wheel, w), "-", color="#D55E00", lw=1.6,
               label="In-wheel system")
    ax_ph.set_ylabel("phase without the delay [deg]")
    for wr, gr in zip(res, res_db):
        ax_mag.plot([wr], [gr], "o", color="k", ms=4)
        ax_mag.annotate(f"{wr:.1f} rad/s", (wr, gr), textcoords="offset points", xytext=(6, 6))
    ax_mag.axvspan(10.0, 200.0, color="#009E73", alpha=0.08)
    ax_mag.text(13.0, -100.0, "Region A", color="#009E73")
    ax_mag.set_ylim(-140.0, 20.0)
    ax_mag.set_xlim(w[0], w[-1])
    ax_mag.legend(loc="lower left")
    ax_ph.legend(loc="lower left")
    ax_ph.text(1.2, ax_ph.get_ylim()[0] * 0.55,
               f"delay-compensated: the exact {1000 * motor.delay_s:.0f} ms delay adds "
               f"-w x {1000 * motor.delay_s:.0f} ms", fontsize=8)
    p = out / "fig4_in_wheel_bode.png"
    save_png(fig, p)
    paths.append(p)

    # Fig 5: region A, 10 .. 200 rad/s.
    w = np.logspace(1.0, math.log10(200.0), 2001)
    fig, ax_mag, ax_ph = _new_figure("Frequency response in Region A")
    ax_mag.plot(w, _db_arr(motor, w), "--", color="#0072B2", lw=1.6, label="In-wheel motor G_motor")
    ax_mag.plot(w, _db_arr(in_wheel, w), "-", color="#D55E00", lw=1.6, label="In-wheel system G_in-wheel")
    ax_ph.plot(w, motor.phase_deg(w), "--", color="#0072B2", lw=1.6, label="In-wheel motor")
    ax_ph.plot(w, in_wheel.phase_deg(w), "-", color="#D55E00", lw=1.6, label="In-wheel system")
    for level in (3.0, -3.0):
        ax_mag.axhline(level, color="gray", lw=0.9, ls=":")
        ax_mag.text(10.5, level + 0.4, f"{level:+.0f} dB", color="gray", fontsize=8)
    w3 = d["in_wheel_plus3db_rad_s"]
    wb = d["motor_bandwidth_rad_s"]
    ax_mag.plot([w3], [_db(_SQRT2)], "s", color="#D55E00", ms=5)
    ax_mag.annotate(f"+3 dB at {w3:.1f} rad/s", (w3, _db(_SQRT2)), textcoords="offset points",
                    xytext=(-120, 14), arrowprops={"arrowstyle": "->", "lw": 0.8})
    ax_mag.plot([wb], [_db(1 / _SQRT2)], "s", color="#0072B2", ms=5)
    ax_mag.annotate(f"motor bandwidth {wb:.1f} rad/s", (wb, _db(1 / _SQRT2)),
                    textcoords="offset points", xytext=(-150, -22),
                    arrowprops={"arrowstyle": "->", "lw": 0.8})
    for wr, gr in zip(res, res_db):
        if 10.0 <= wr <= 200.0:
            ax_mag.plot([wr], [gr], "o", color="k", ms=4)
            ax_mag.annotate(f"resonance {wr:.1f} rad/s", (wr, gr), textcoords="offset points",
                            xytext=(8, 4))
    for ax in (ax_mag, ax_ph):
        ax.axvline(w3, color="#D55E00", lw=0.8, ls="--", alpha=0.6)
    ax_mag.set_xlim(w[0], w[-1])
    ax_mag.set_ylim(-10.0, 12.0)
    ax_mag.legend(loc="lower left")
    ax_ph.legend(loc="lower left")
    p = out / "fig5_region_a.png"
    save_png(fig, p)
    paths.append(p)

    # Fig 8: electric booster.
    w = np.logspace(0.0, 3.0, 3001)
    fig, ax_mag, ax_ph = _new_figure("Frequency response of the electric booster brake (model)")
    ax_mag.plot(w, _db_arr(booster, w), "-", color="#CC79A7", lw=1.6,
                label=f"G_booster: 2nd order, zeta = {d['booster_damping_ratio']:.2f},"
                      f" dead time {1000 * booster.delay_s:.0f} ms")
    ax_ph.plot(w, booster.phase_deg(w), "-", color="#CC79A7", lw=1.6, label="G_booster")
    ax_mag.axhline(-3.0, color="gray", lw=0.9, ls=":")
    ax_mag.text(1.1, -5.5, "-3 dB", color="gray", fontsize=8)
    bb = d["booster_bandwidth_rad_s"]
    ax_mag.plot([bb], [_db(1 / _SQRT2)], "s", color="k", ms=5)
    ax_mag.annotate(f"bandwidth {bb:.1f} rad/s", (bb, _db(1 / _SQRT2)),
                    textcoords="offset points", xytext=(-140, -24),
                    arrowprops={"arrowstyle": "->", "lw": 0.8})
    for ax in (ax_mag, ax_ph):
        ax.axvline(bb, color="k", lw=0.8, ls="--", alpha=0.5)
    ax_mag.set_xlim(w[0], w[-1])
    ax_mag.set_ylim(-70.0, 10.0)
    ax_mag.legend(loc="lower left")
    ax_ph.legend(loc="lower left")
    p = out / "fig8_booster_bode.png"
    save_png(fig, p)
    paths.append(p)
    return paths
