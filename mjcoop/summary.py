"""Scoring a run: the summary figures and the physical limit.

The physical limit is the stop of an ideal brake on the same road and car, computed
here from the parameters alone (independently of the simulation and its controller):
every wheel held at the peak of its own mu-slip curve, normal loads from eq 14-15 with
the load transfer of the deceleration itself, and the same air resistance. Rolling
resistance acts in mjcoop as a moment on the wheel that the tyre's longitudinal force
carries to the road; with that force held at its peak it adds nothing to the ideal
deceleration. The ideal starts from the simulated speed and position at brake start
(the coast before it is the same for every controller) and ends at the same stop speed.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from .params import GRAVITY_MPS2
from .result import WHEELS, Result

LOCK_SPEED_MPS = 15.0 / 3.6
"""Slip and lock are scored while the car is faster than 15 km/h."""
LOCK_WHEEL_SPEED_MPS = 0.5
"""A wheel counts as locked while its circumferential speed is below this (~1.8 km/h)..."""
LOCK_MIN_DURATION_S = 0.1
"""...for longer than this."""


def ideal_decel_mps2(v_mps: float, mu_front: float, mu_rear: float, p) -> float:
    """Deceleration of the ideal brake with axle peak mus, eq 14-15 load transfer."""
    c = p.chassis
    m, g, h, L = c.mass_kg, GRAVITY_MPS2, c.cg_height_m, c.wheelbase_m
    f_aero = 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2 * v_mps * abs(v_mps)
    rhs = (mu_front * (m * g * c.cg_to_rear_m - h * f_aero)
           + mu_rear * (m * g * c.cg_to_front_m + h * f_aero)) / L + f_aero
    return rhs / (m * (1.0 - (mu_front - mu_rear) * h / L))


def physical_limit(road, p, v0_mps: float, x0_m: float, v_stop_mps: float) -> tuple[float, float]:
    """(time, distance) of the ideal stop from ``v0_mps`` at world x ``x0_m``."""
    c = p.chassis
    half = 0.5 * c.track_m

    def axle_mu(x):
        return 0.5 * (road.surface_at(x, half).peak_mu + road.surface_at(x, -half).peak_mu)

    def rhs(_t, y):
        x, v = y
        a = ideal_decel_mps2(v, axle_mu(x + c.cg_to_front_m), axle_mu(x - c.cg_to_rear_m), p)
        return [v, -a]

    def stop(_t, y):
        return y[1] - v_stop_mps

    stop.terminal = True
    stop.direction = -1
    sol = solve_ivp(rhs, (0.0, 600.0), [x0_m, v0_mps], events=stop, max_step=0.01,
                    rtol=1e-9, atol=1e-9)
    t_end = float(sol.t_events[0][0])
    x_end = float(sol.y_events[0][0][0])
    return t_end, x_end - x0_m


def summarize(res: Result, car, *, wall_time_s: float, steps: int, stopped: bool) -> dict:
    """The ``mjcoop brake --json`` object."""
    sc = res.scenario
    tr = res.traces
    t = tr["time_s"]
    v = tr["vehicle_speed_mps"]
    dt = car.timestep_s
    k0 = int(np.searchsorted(t, sc.brake_start_s - 0.5 * dt))
    k0 = min(k0, len(t) - 1)
    t0, x0, v0 = t[k0], tr["x_m"][k0], v[k0]
    t_end, x_end = t[-1], tr["x_m"][-1]
    stop_time = float(t_end - t0) if stopped else math.nan
    stop_dist = float(x_end - x0) if stopped else math.nan
    lim_t, lim_x = physical_limit(sc.road, sc.vehicle, float(v0), float(x0), sc.stop_speed_mps)
    fast = v > LOCK_SPEED_MPS
    fast[:k0] = False
    slip = tr["slip"]
    wl = tr["wheel_linear_speed_mps"]
    max_slip = {}
    locked = {}
    for i, w in enumerate(WHEELS):
        s = slip[fast, i]
        max_slip[w] = float(s.max()) if s.size else 0.0
        cond = fast & (np.abs(wl[:, i]) < LOCK_WHEEL_SPEED_MPS)
        locked[w] = bool(_longest_run(cond) * dt > LOCK_MIN_DURATION_S)
    yaw_rate = tr["yaw_rate_rad_s"][k0:]
    sim_time = float(t_end)
    peak = sc.road.peak_mu
    mean_decel = (v0 - v[-1]) / stop_time / GRAVITY_MPS2 if stopped else math.nan
    fx = tr["fx_n"][k0:]
    return {
        "scenario": sc.name,
        "controller": sc.controller,
        "road": sc.road.describe(),
        "initial_speed_kmh": float(sc.speed_kmh),
        "stopped": bool(stopped),
        "stopping_time_s": stop_time,
        "stopping_distance_m": stop_dist,
        "mean_decel_g": float(mean_decel),
        "road_peak_mu": float(peak),
        "physical_limit_time_s": lim_t,
        "physical_limit_distance_m": lim_x,
        "efficiency": float(lim_t / stop_time) if stopped else math.nan,
        "adhesion_utilisation": float(mean_decel / peak) if stopped else math.nan,
        "max_slip": max_slip,
        "wheel_locked": locked,
        "max_abs_yaw_rate_deg_s": float(np.degrees(np.max(np.abs(yaw_rate)))) if yaw_rate.size else 0.0,
        "lateral_offset_m": float(tr["y_m"][-1] - tr["y_m"][0]),
        "final_yaw_deg": float(np.degrees(tr["yaw_rad"][-1])),
        "max_tyre_force_n": float(np.max(np.abs(fx))) if fx.size else 0.0,
        "sim_time_s": sim_time,
        "steps": int(steps),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": float(sim_time / wall_time_s) if wall_time_s > 0 else math.inf,
    }


def _longest_run(mask: np.ndarray) -> int:
    if not mask.any():
        return 0
    m = np.concatenate(([0], mask.astype(np.int8), [0]))
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return int((ends - starts).max())
