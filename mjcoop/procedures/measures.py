"""The standards' quantities, computed from time traces (plain arrays).

Everything here takes numpy arrays (time, speeds, positions, angles) and numbers, and
knows nothing of the simulation: the procedures call these on a run's traces, and the
tests call them on synthetic traces with hand-computed answers. SI units in and out
(speeds in m/s, angles in rad), except where a regulation's formula is written in km/h
and g (the constants below say so).
"""

from __future__ import annotations

import math

import numpy as np

from mjcoop.inputs.params import GRAVITY_MPS2

KMH = 1.0 / 3.6
Z_AL_NUMERATOR_S = 0.849
"""UN R13-H Annex 6, Appendix 2, 1.2.1: z_AL = 0.849 / t_m, t_m in s from 45 to 15 km/h
(30 km/h / 3.6 / 9.81 = 0.8495 s, rounded by the regulation)."""
Z_K_NUMERATOR_S = 0.566
"""Appendix 2, 1.1.3: z = 0.566 / t, t in s from 40 to 20 km/h (20 / 3.6 / 9.81)."""
K_SELECT_BAND = 1.05
"""Appendix 2, 1.1.3.2: the three times within t_min and 1.05 t_min are averaged."""
RR_DRIVEN = 0.015
RR_NON_DRIVEN = 0.010
"""Appendix 2, 1.1.4: rolling resistance of the unbraked axle, as a share of its static
load, for a driven and a non-driven axle."""


# --- times and rates -----------------------------------------------------------------

def crossing_time(t: np.ndarray, v: np.ndarray, level: float, start: int = 0) -> float:
    """The first time at or after index ``start`` at which ``v`` falls to ``level``
    (linear interpolation between samples); nan if it never does. ``v`` must be above
    ``level`` somewhere before the crossing (a trace starting below it gives nan)."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    above = v[start:] > level
    if not above.any():
        return math.nan
    i0 = start + int(np.argmax(above))  # first sample above the level
    below = v[i0:] <= level
    if not below.any():
        return math.nan
    i = i0 + int(np.argmax(below))
    v0, v1 = v[i - 1], v[i]
    if v0 == v1:
        return float(t[i])
    return float(t[i - 1] + (v0 - level) / (v0 - v1) * (t[i] - t[i - 1]))


def time_between(t, v, v_high: float, v_low: float, start: int = 0) -> float:
    """Time the speed trace takes to fall from ``v_high`` to ``v_low`` (m/s)."""
    t1 = crossing_time(t, v, v_high, start)
    t2 = crossing_time(t, v, v_low, start)
    return t2 - t1


def z_al(times_s) -> float:
    """z_AL = 0.849 / t_m, t_m the mean of the times from 45 to 15 km/h (Annex 6,
    Appendix 2, 1.2.1)."""
    tm = float(np.mean(np.asarray(times_s, dtype=float)))
    return Z_AL_NUMERATOR_S / tm


def z_k(t_s: float) -> float:
    """The braking rate of one k-rig run: z = 0.566 / t(40 -> 20 km/h)."""
    return Z_K_NUMERATOR_S / t_s


def rig_time(times_s) -> float:
    """t_m of the k rig (Appendix 2, 1.1.3.2): the mean of three times within t_min and
    1.05 t_min (the three shortest such), or t_min where fewer than three lie there.
    ``times_s``: the times of the valid runs (no lock above 20 km/h); nan if none."""
    ts = np.sort(np.asarray([x for x in times_s if math.isfinite(x)], dtype=float))
    if not ts.size:
        return math.nan
    band = ts[ts <= K_SELECT_BAND * ts[0]]
    return float(band[:3].mean()) if band.size >= 3 else float(ts[0])


# --- the coefficient of adhesion k ---------------------------------------------------

def dynamic_axle_loads_n(mass_kg: float, front_static_n: float, rear_static_n: float,
                         cg_height_m: float, wheelbase_m: float, z: float) -> tuple[float, float]:
    """(F_fdyn, F_rdyn) = (F_f + h/E z P g, F_r - h/E z P g) (Appendix 2, 1.1.5)."""
    shift = cg_height_m / wheelbase_m * z * mass_kg * GRAVITY_MPS2
    return front_static_n + shift, rear_static_n - shift


def k_front(z_m: float, mass_kg: float, front_static_n: float, rear_static_n: float,
            cg_height_m: float, wheelbase_m: float, rr_unbraked: float = RR_DRIVEN) -> float:
    """k_f = (z_m P g - rr F_r) / (F_f + h/E z_m P g): front axle braked alone, the rear
    rolling (Appendix 2, 1.1.6)."""
    f_dyn, _ = dynamic_axle_loads_n(mass_kg, front_static_n, rear_static_n, cg_height_m,
                                    wheelbase_m, z_m)
    return (z_m * mass_kg * GRAVITY_MPS2 - rr_unbraked * rear_static_n) / f_dyn


def k_rear(z_m: float, mass_kg: float, front_static_n: float, rear_static_n: float,
           cg_height_m: float, wheelbase_m: float, rr_unbraked: float = RR_DRIVEN) -> float:
    """k_r = (z_m P g - rr F_f) / (F_r - h/E z_m P g): rear axle braked alone."""
    _, r_dyn = dynamic_axle_loads_n(mass_kg, front_static_n, rear_static_n, cg_height_m,
                                    wheelbase_m, z_m)
    return (z_m * mass_kg * GRAVITY_MPS2 - rr_unbraked * front_static_n) / r_dyn


def k_vehicle(k_f: float, k_r: float, mass_kg: float, front_static_n: float,
              rear_static_n: float, cg_height_m: float, wheelbase_m: float,
              z_al_value: float) -> float:
    """k_M = (k_f F_fdyn + k_r F_rdyn) / (P g), the axle loads at z_AL (Appendix 2,
    1.2)."""
    f_dyn, r_dyn = dynamic_axle_loads_n(mass_kg, front_static_n, rear_static_n, cg_height_m,
                                        wheelbase_m, z_al_value)
    return (k_f * f_dyn + k_r * r_dyn) / (mass_kg * GRAVITY_MPS2)


def z_mals_threshold(k_high: float, k_low: float) -> float:
    """The split-mu braking rate the laden vehicle must reach: 0.75 (4 k_L + k_H) / 5
    (Annex 6, Appendix 3, 1.3; it must also reach k_L)."""
    return 0.75 * (4.0 * k_low + k_high) / 5.0


# --- wheel lock ----------------------------------------------------------------------

def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True in ``mask``."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return 0
    m = np.concatenate(([0], mask.astype(np.int8), [0]))
    d = np.diff(m)
    return int((np.flatnonzero(d == -1) - np.flatnonzero(d == 1)).max())


def locked_wheels(t, vehicle_speed_mps, wheel_speed_mps, *, above_mps: float = 15.0 * KMH,
                  wheel_below_mps: float = 0.5, min_duration_s: float = 0.1,
                  after_s: float = -math.inf) -> list[bool]:
    """Per wheel (columns of ``wheel_speed_mps``): locked for longer than
    ``min_duration_s`` while the car is faster than ``above_mps`` and the time is at or
    after ``after_s``. Annex 6, 5.3: brief locking is allowed, and locking below 15 km/h
    (the defaults follow mjcoop's summary: circumferential speed below 0.5 m/s for more
    than 0.1 s)."""
    t = np.asarray(t, dtype=float)
    w = np.asarray(wheel_speed_mps, dtype=float)
    if w.ndim == 1:
        w = w[:, None]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    fast = (np.asarray(vehicle_speed_mps) > above_mps) & (t >= after_s)
    return [bool(longest_run(fast & (np.abs(w[:, i]) < wheel_below_mps)) * dt > min_duration_s)
            for i in range(w.shape[1])]


# --- values at time points -----------------------------------------------------------

def value_at(t, y, t_point: float) -> float:
    """``y`` at ``t_point`` (linear interpolation); nan outside the trace."""
    t = np.asarray(t, dtype=float)
    if not t.size or t_point < t[0] or t_point > t[-1]:
        return math.nan
    return float(np.interp(t_point, t, np.asarray(y, dtype=float)))


def mean_decel(t, v, t0: float, t1: float) -> float:
    """Mean deceleration (m/s^2, braking positive) between two instants."""
    return (value_at(t, v, t0) - value_at(t, v, t1)) / (t1 - t0)


def path_normal_accel(t, x, y) -> np.ndarray:
    """Acceleration normal to the path (m/s^2, left positive) from the plane position:
    (v_x a_y - v_y a_x) / |v|, derivatives by central differences."""
    t = np.asarray(t, dtype=float)
    vx, vy = np.gradient(np.asarray(x, float), t), np.gradient(np.asarray(y, float), t)
    ax, ay = np.gradient(vx, t), np.gradient(vy, t)
    speed = np.hypot(vx, vy)
    return np.where(speed > 1e-6, (vx * ay - vy * ax) / np.maximum(speed, 1e-6), 0.0)


def smooth(y, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (edges: the available samples)."""
    y = np.asarray(y, dtype=float)
    if n <= 1 or y.size == 0:
        return y.copy()
    k = np.ones(n)
    return np.convolve(y, k, mode="same") / np.convolve(np.ones_like(y), k, mode="same")


def smoothed_decel_mps2(t, v, window_s: float) -> np.ndarray:
    """Deceleration (braking positive) of the speed trace ``v``: its derivative by
    central differences, a centred ``window_s`` moving average."""
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    return smooth(-np.gradient(np.asarray(v, dtype=float), t), max(1, int(round(window_s / dt))))


def circle_deviation_m(x0: float, y0: float, heading0_rad: float, radius_m: float,
                       x, y):
    """Distance of (x, y) from the circle the car drove at t0 (through (x0, y0), tangent
    to ``heading0_rad``, signed ``radius_m``: > 0 turning left), positive outward (the
    car ran wide). ISO 7975's path deviation from the steady-state circle. ``x``, ``y``
    may be arrays (a trace: the deviation over time)."""
    cx = x0 - radius_m * math.sin(heading0_rad)
    cy = y0 + radius_m * math.cos(heading0_rad)
    return np.hypot(x - cx, y - cy) - abs(radius_m)


def corrected_distance_m(distance_m: float, initial_speed_mps: float,
                         nominal_speed_mps: float) -> float:
    """ISO 21994's correction of a stopping distance to the nominal initial speed, for a
    constant deceleration: s_corr = s (v_nom / v_i)^2."""
    return distance_m * (nominal_speed_mps / initial_speed_mps) ** 2
