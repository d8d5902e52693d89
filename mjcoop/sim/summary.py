"""Scoring a run: the summary figures, the plausibility verdict and the physical limit.

**Motion is scored in the plane.** Stop detection, stopping time, distance and mean
deceleration use the chassis' speed over the road (``ground_speed_mps``, |v| in x-y) and
the distance along the path it travelled, never the speed along the heading (which reads
about 0 for a car sliding sideways).

**Verdict.** Every run gets an ``outcome`` and ``valid``; the thresholds are the
constants below (README, "Summary keys"). An invalid run keeps its traces and raw figures,
but the scores that assume a car that stayed on its wheels and in its lane
(``efficiency``, ``adhesion_utilisation``, ``mean_decel_g``) are ``None``.

**The physical limit** is the stop of an ideal brake on the same road and car, computed
from the parameters alone (independently of the simulation and its controller), for what
the driver asked: at each instant the deceleration is ``min(max(D, f_r g) + drag / m,
ideal(v))``, where D is the demanded deceleration (the tyres' braking force asked of the
brakes is m D, as the pedal calibration asks it; the tyres never take less than the
rolling resistance f_r m g, so a demand below it is a coast) and ``ideal(v)`` is every
wheel at the peak of its own
mu-slip curve, normal loads from eq 14-15 with the load transfer of the deceleration
itself, both sides of a split road averaged per axle, each axle on the patch under it
along the path. Rolling resistance acts in mjcoop as a moment on the wheel that the
tyre's longitudinal force carries to the road, so it adds nothing to the tyres' force
beyond the floor above. The
ideal starts from the simulated speed and position at brake start (the coast before it is
the same for every controller) and ends at the same stop speed.

With constant axle mus both terms are ``A + B v^2``, which integrates in closed form
(``t`` by arctan / artanh, ``x`` by a logarithm); :func:`physical_limit` walks the
stretches between the points where an axle meets a new patch. It is exact, takes
microseconds and has no time horizon.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.sim.result import WHEELS, Result

SCORING_SPEED_MPS = 15.0 / 3.6
"""Slip, lock, lift-off and side slip are scored while the car is faster than 15 km/h (the
one scoring speed: ``compare``, the procedures and the tests use it too)."""
LOCK_WHEEL_SPEED_MPS = 0.5
"""A wheel counts as locked while its circumferential speed is below this (~1.8 km/h)..."""
LOCK_MIN_DURATION_S = 0.1
"""...for longer than this."""
SPIN_YAW_RAD = math.radians(90.0)
"""``spun``: the heading turned more than this against the direction of travel since brake
start (a car that follows a curve turns with it: only the heading's departure from the
path counts), while moving faster than :data:`COURSE_SPEED_MPS`..."""
COURSE_SPEED_MPS = 1.0
"""Below this planar speed the direction of travel is not defined; it is held."""
SPIN_SIDESLIP_RAD = math.radians(45.0)
"""...or the body slid at more than this angle to its heading above 15 km/h."""
ROLLOVER_RAD = math.radians(45.0)
"""``rolled_over``: |pitch| or |roll| beyond this at any time."""
LIFT_MIN_DURATION_S = 0.2
"""``wheel_lift``: a tyre with zero normal load for longer than this above 15 km/h."""


# --- the ideal stop ------------------------------------------------------------------

def _aero_n_per_mps2(c) -> float:
    return 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2


def _ideal_coefficients(mu_front: float, mu_rear: float, p) -> tuple[float, float]:
    """(A, B) of the ideal brake's deceleration ``A + B v^2`` with constant axle mus."""
    c = p.chassis
    m, g, h, L = c.mass_kg, GRAVITY_MPS2, c.cg_height_m, c.wheelbase_m
    k = _aero_n_per_mps2(c)
    den = m * (1.0 - (mu_front - mu_rear) * h / L)
    a = m * g * (mu_front * c.cg_to_rear_m + mu_rear * c.cg_to_front_m) / L / den
    b = k * (1.0 + (mu_rear - mu_front) * h / L) / den
    return a, b


def spin_inertia_kgm2(p) -> float:
    """Spin inertia of one wheel with its motor rotor reflected through the gear."""
    return p.tire.wheel_inertia_kgm2 + p.motor.gear_ratio ** 2 * p.motor.rotor_inertia_kgm2


def _time(a: float, b: float, v0: float, v1: float) -> float:
    """Time to slow from v0 to v1 (v0 >= v1 > 0) at deceleration ``a + b v^2`` (a >= 0)."""
    if a == 0.0:  # drag alone (a coast)
        return (1.0 / v1 - 1.0 / v0) / b
    r = b / a
    if abs(r) * v0 * v0 < 1e-12:
        return (v0 - v1) / a
    q = math.sqrt(abs(r))
    if r > 0.0:
        return (math.atan(q * v0) - math.atan(q * v1)) / (q * a)
    return (math.atanh(q * v0) - math.atanh(q * v1)) / (q * a)


def _distance(a: float, b: float, u0: float, u1: float) -> float:
    """Distance to slow from v^2 = u0 to u1 at deceleration ``a + b v^2``."""
    if a == 0.0:
        return math.log(u0 / u1) / (2.0 * b)
    if abs(b / a) * u0 < 1e-12:
        return (u0 - u1) / (2.0 * a)
    return math.log((a + b * u0) / (a + b * u1)) / (2.0 * b)


def _u_after(a: float, b: float, u0: float, dx: float) -> float:
    """v^2 after ``dx`` metres from v^2 = u0 (may come out negative: stopped before)."""
    if a == 0.0:
        return u0 * math.exp(-2.0 * b * dx)
    if abs(b / a) * u0 < 1e-12:
        return u0 - 2.0 * a * dx
    return (u0 + a / b) * math.exp(-2.0 * b * dx) - a / b


def physical_limit(road, p, v0_mps: float, x0_m: float, v_stop_mps: float,
                   demand_mps2: float = math.inf) -> tuple[float, float]:
    """(time, distance) of the ideal stop from ``v0_mps`` at world x ``x0_m``, for the
    demanded deceleration ``demand_mps2`` (default: full braking)."""
    c = p.chassis
    half = 0.5 * c.track_m
    # below the road's limit: the brakes give the wheels the torque the demand asks
    # (m D r) and the car slows with its spinning wheels, rolling resistance and drag
    m_eff = c.mass_kg + 4.0 * spin_inertia_kgm2(p) / p.tire.radius_m ** 2
    demand_piece = ((demand_mps2 + p.tire.rolling_resistance * GRAVITY_MPS2) * c.mass_kg / m_eff,
                    _aero_n_per_mps2(c) / m_eff)
    # the cg positions where the front or the rear axle meets the start of a patch
    starts = [q.start_m for q in road.patches[1:]]
    marks = sorted({s - c.cg_to_front_m for s in starts} | {s + c.cg_to_rear_m for s in starts})
    marks = [m for m in marks if m > x0_m] + [math.inf]
    u_stop = v_stop_mps * v_stop_mps
    x, u, t = x0_m, v0_mps * v0_mps, 0.0
    if u <= u_stop:
        return 0.0, 0.0

    def axle_mu(xa):
        return 0.5 * (road.surface_at(xa, half).peak_mu + road.surface_at(xa, -half).peak_mu)

    for x_end in marks:
        mid = x + 1e-9 if math.isinf(x_end) else 0.5 * (x + x_end)
        ia, ib = _ideal_coefficients(axle_mu(mid + c.cg_to_front_m),
                                     axle_mu(mid - c.cg_to_rear_m), p)
        pieces = [(ia, ib)]
        if math.isfinite(demand_mps2):
            pieces.append(demand_piece)
        while True:
            # the active law is the lower of the two at this speed; it can change once,
            # where they cross (both are linear in v^2)
            a, b = min(pieces, key=lambda ab: ab[0] + ab[1] * u)
            u_floor = u_stop
            for a2, b2 in pieces:
                if (a2, b2) != (a, b) and b != b2:
                    u_x = (a2 - a) / (b - b2)
                    if u_floor < u_x < u:
                        u_floor = u_x
            dx_floor = _distance(a, b, u, u_floor)
            if x + dx_floor <= x_end:  # reaches u_floor within this stretch
                t += _time(a, b, math.sqrt(u), math.sqrt(u_floor))
                x += dx_floor
                u = u_floor
                if u <= u_stop:
                    return t, x - x0_m
                continue
            u1 = _u_after(a, b, u, x_end - x)
            t += _time(a, b, math.sqrt(u), math.sqrt(max(u1, 0.0)))
            x, u = x_end, u1
            break
    raise AssertionError("unreachable: the last stretch is unbounded")


# --- the summary ---------------------------------------------------------------------

def _verdict(tr, k0: int, fast: np.ndarray, stopped: bool, lane_half_width_m: float | None,
             dt: float, lane_offset_m: float = 0.0) -> tuple[str, str]:
    """(outcome, reason)."""
    pitch = np.abs(tr["pitch_rad"][k0:])
    roll = np.abs(tr["roll_rad"][k0:])
    if pitch.size and max(pitch.max(), roll.max()) > ROLLOVER_RAD:
        which, arr = ("pitch", pitch) if pitch.max() >= roll.max() else ("roll", roll)
        i = int(np.argmax(arr > ROLLOVER_RAD))
        return "rolled_over", (f"|{which}| {math.degrees(arr.max()):.0f} deg > "
                               f"{math.degrees(ROLLOVER_RAD):.0f} deg, first at "
                               f"{tr['time_s'][k0 + i]:.2f} s")
    course = np.arctan2(np.gradient(tr["y_m"]), np.gradient(tr["x_m"]))
    # the heading against the direction of travel, from brake start, where that
    # direction is defined (held below COURSE_SPEED_MPS: a car at rest has none)
    idx = np.flatnonzero(tr["ground_speed_mps"] > COURSE_SPEED_MPS)
    idx = idx[idx >= k0]
    rel = np.unwrap(np.angle(np.exp(1j * (tr["yaw_rad"][idx] - course[idx]))))
    dyaw = np.abs(rel - rel[0]) if rel.size else rel
    if dyaw.size and dyaw.max() > SPIN_YAW_RAD:
        i = int(idx[np.argmax(dyaw > SPIN_YAW_RAD)]) - k0
        return "spun", (f"heading turned {math.degrees(dyaw.max()):.0f} deg against the "
                        f"direction of travel since brake start > "
                        f"{math.degrees(SPIN_YAW_RAD):.0f} deg, first at "
                        f"{tr['time_s'][k0 + i]:.2f} s")
    beta = np.abs(np.angle(np.exp(1j * (tr["yaw_rad"] - course))))
    beta = np.where(fast, beta, 0.0)
    if beta.max(initial=0.0) > SPIN_SIDESLIP_RAD:
        i = int(np.argmax(beta > SPIN_SIDESLIP_RAD))
        return "spun", (f"side slip {math.degrees(beta.max()):.0f} deg > "
                        f"{math.degrees(SPIN_SIDESLIP_RAD):.0f} deg above {SCORING_SPEED_MPS * 3.6:g} km/h, first at "
                        f"{tr['time_s'][i]:.2f} s")
    fz = tr["fz_n"]
    for i, w in enumerate(WHEELS):
        n = _longest_run(fast & (fz[:, i] <= 0.0))
        if n * dt > LIFT_MIN_DURATION_S:
            return "wheel_lift", (f"{w} tyre without load for {n * dt:.2f} s above {SCORING_SPEED_MPS * 3.6:g} km/h "
                                  f"(> {LIFT_MIN_DURATION_S:g} s)")
    if lane_half_width_m is not None:
        off = np.abs(tr["wheel_y_m"][k0:] - (tr["y_m"][0] + lane_offset_m)).max(initial=0.0)
        if off > lane_half_width_m:
            return "left_lane", (f"a wheel centre {off:.2f} m from the lane centre > lane "
                                 f"half-width {lane_half_width_m:g} m")
    if not stopped:
        return "not_stopped", (f"still at {tr['ground_speed_mps'][-1] * 3.6:.1f} km/h at "
                               f"{tr['time_s'][-1]:.1f} s (max_time_s)")
    return "stopped", ""


def _flat_changes(obj: Any, ref: Any, prefix: str = "") -> dict[str, Any]:
    """The fields of ``obj`` that differ from ``ref`` (nested dataclasses), as
    ``{"chassis.mass_kg": 1500.0}``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        a, b = getattr(obj, f.name), getattr(ref, f.name)
        if dataclasses.is_dataclass(a):
            out.update(_flat_changes(a, b, f"{prefix}{f.name}."))
        elif a != b:
            out[f"{prefix}{f.name}"] = a
    return out


def summarize(res: Result, car, *, wall_time_s: float, steps: int, stopped: bool,
              controller: str | None = None, controller_options: dict | None = None) -> dict:
    """The ``mjcoop brake --json`` object (keys documented in the README)."""
    sc = res.scenario
    tr = res.traces
    t = tr["time_s"]
    v = tr["ground_speed_mps"]
    dt = car.timestep_s
    k0 = int(np.searchsorted(t, sc.brake_start_s - 0.5 * dt))
    k0 = min(k0, len(t) - 1)
    t0, x0, v0 = t[k0], tr["x_m"][k0], v[k0]
    path = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(tr["x_m"]), np.diff(tr["y_m"])))))
    stop_time = float(t[-1] - t0) if stopped else math.nan
    stop_dist = float(path[-1] - path[k0]) if stopped else math.nan
    lim_t, lim_x = physical_limit(sc.road, sc.vehicle, float(v0), float(x0), sc.stop_speed_mps,
                                  sc.demand_decel_mps2)
    fast = v > SCORING_SPEED_MPS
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
    # the lane is scored where the car is meant to hold it: straight ahead, or a driver who
    # keeps the lane (open-loop steering breakpoints may leave it on purpose)
    lane_keep = sc.driver.mode == "lane_keep"
    lane = sc.lane_half_width_m if (lane_keep or not sc.steering) else None
    outcome, reason = _verdict(tr, k0, fast, stopped, lane, dt, sc.lane_offset_m)
    valid = outcome in ("stopped", "not_stopped")
    scored = stopped and valid
    mus = tr["road_mu"][k0:]
    mu_min = float(mus.min()) if mus.size else math.nan
    mu_max = float(mus.max()) if mus.size else math.nan
    mean_decel = (v0 - v[-1]) / stop_time / GRAVITY_MPS2 if scored else math.nan
    uniform = mu_max - mu_min < 1e-12
    fx = tr["fx_n"][k0:]
    sim_time = float(t[-1])
    yaw = np.unwrap(tr["yaw_rad"])
    return {
        "scenario": sc.name,
        "controller": controller or sc.controller,
        "controller_options": dict(controller_options if controller_options is not None
                                   else sc.controller_options),
        # what the controller believed: its changes from the nominal car, and whether it
        # is the plant as simulated
        "calibration": _flat_changes(sc.calibration, VehicleParams()),
        "calibration_matches_plant": sc.calibration == sc.vehicle,
        "road": sc.road.describe(),
        "initial_speed_kmh": float(sc.speed_kmh),
        "outcome": outcome,
        "valid": bool(valid),
        "verdict_reason": reason,
        "stopped": bool(stopped),
        "final_speed_mps": float(v[-1]),
        "stopping_time_s": stop_time,
        "stopping_distance_m": stop_dist,
        "mean_decel_g": float(mean_decel),
        "demand_g": float(sc.demand_g),
        "road_peak_mu_min": mu_min,
        "road_peak_mu_max": mu_max,
        "physical_limit_time_s": lim_t,
        "physical_limit_distance_m": lim_x,
        "efficiency": float(lim_t / stop_time) if scored else math.nan,
        "adhesion_utilisation": float(mean_decel / mu_min) if scored and uniform else math.nan,
        "max_slip": max_slip,
        "wheel_locked": locked,
        "max_abs_yaw_rate_deg_s": float(np.degrees(np.max(np.abs(yaw_rate)))) if yaw_rate.size else 0.0,
        "lateral_offset_m": float(tr["y_m"][-1] - tr["y_m"][0]),
        "max_abs_lateral_offset_m": float(np.max(np.abs(tr["y_m"][k0:] - tr["y_m"][0]))),
        "final_yaw_deg": float(np.degrees(yaw[-1] - yaw[0])),
        "max_abs_yaw_deg": float(np.degrees(np.max(np.abs(yaw[k0:] - yaw[0])))),
        "max_abs_pitch_deg": float(np.degrees(np.max(np.abs(tr["pitch_rad"][k0:])))),
        "max_abs_roll_deg": float(np.degrees(np.max(np.abs(tr["roll_rad"][k0:])))),
        **handwheel_figures(t, tr.get("handwheel_angle_rad"), t0),
        "max_tyre_force_n": float(np.max(np.abs(fx))) if fx.size else 0.0,
        "sim_time_s": sim_time,
        "steps": int(steps),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": float(sim_time / wall_time_s) if wall_time_s > 0 else math.inf,
    }


HANDWHEEL_FIRST_S = 2.0
"""``max_handwheel_deg_first_2s`` looks at the first 2 s after brake start (UN R13-H
Annex 6, 5.3: the steering correction allowed within the first 2 s of braking)."""


def handwheel_figures(t: np.ndarray, handwheel_rad: np.ndarray | None, t0: float) -> dict:
    """``max_handwheel_deg_first_2s``: max |hand-wheel angle| for brake start <= t <=
    brake start + 2 s; ``max_handwheel_deg``: max |hand-wheel angle| from brake start to
    the end. Degrees. Both 0 without a hand-wheel trace."""
    if handwheel_rad is None or not len(t):
        return {"max_handwheel_deg_first_2s": 0.0, "max_handwheel_deg": 0.0}
    hw = np.abs(np.asarray(handwheel_rad))
    after = t >= t0
    first = after & (t <= t0 + HANDWHEEL_FIRST_S)
    return {
        "max_handwheel_deg_first_2s": float(np.degrees(hw[first].max(initial=0.0))),
        "max_handwheel_deg": float(np.degrees(hw[after].max(initial=0.0))),
    }


def _longest_run(mask: np.ndarray) -> int:
    if not mask.any():
        return 0
    m = np.concatenate(([0], mask.astype(np.int8), [0]))
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return int((ends - starts).max())
