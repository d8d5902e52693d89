"""ISO 7975, braking in a turn (open loop): the change of a steady circle's response when the
brakes are applied with the steering wheel held.

The car runs on a steady circle (100 m radius, 5 m/s^2 lateral acceleration, dry road);
the brakes are applied at several deceleration levels, and one second after the brake
application the procedure reads the yaw rate and lateral acceleration against their values
at the application, the yaw angle's departure from the circle's, the path deviation from
the circle and the mean deceleration. The standard measures and reports; it sets no limits:
those rows are INFO. Rows that check the test's own conditions (radius and lateral
acceleration at t0) and the full-pedal run's validity carry mjcoop's tolerances.

The steering angle and the initial speed are found by one calibration run (stage 1,
coasting on the circle): mjcoop's car has no throttle to hold the speed, so it coasts
into the brake application (docs/procedures.md).
"""

from __future__ import annotations

import math

import numpy as np

from mjcoop.procedures import common
from mjcoop.procedures import measures as ms
from mjcoop.procedures.base import Manoeuvre, Procedure, Requirement

ROAD = "dry_asphalt"
RADIUS_M = 100.0
LAT_ACCEL_MPS2 = 5.0
LEVELS_MPS2 = (2.0, 4.0, 6.0, None)
"""Demanded decelerations; None: the full pedal."""
STEER_RAMP_S = 1.0
BRAKE_S = 4.0
EVAL_AFTER_S = 1.0
RADIUS_TOL = 0.05
LAT_TOL_MPS2 = 0.5
AVG_S = 0.1
"""Lateral acceleration and yaw rate are averaged over 0.1 s around each time point
(the tyre and suspension modes ring at 10-20 Hz)."""


def _speed_target_mps() -> float:
    return math.sqrt(LAT_ACCEL_MPS2 * RADIUS_M)


class ISO7975(Procedure):
    name = "iso7975"
    title = "ISO 7975: braking in a turn, open loop (R = 100 m, 5 m/s^2)"
    standard = "ISO 7975 (passenger cars, braking in a turn, open loop)"
    n_stages = 2

    def _run(self, base, name, controller, angle, v_kmh, demand_g, purpose, meta):
        steering = ((0.0, 0.0), (STEER_RAMP_S, angle))
        sc = common.scenario(base, name, speed_kmh=v_kmh, road=ROAD, controller=controller,
                             demand_g=demand_g, brake_start_s=BRAKE_S,
                             max_time_s=BRAKE_S + 10.0, steering=steering)
        return Manoeuvre(name, sc, purpose, group="turn", meta=meta)

    def plan(self, stage, done, base, controller):
        c = base.vehicle.chassis
        v = _speed_target_mps()
        if stage == 0:
            # a neutral-steer first guess (mjcoop's tyres' cornering stiffness is
            # proportional to their load); the calibration run measures the truth
            angle = c.wheelbase_m / RADIUS_M
            v0 = v + 0.3 * BRAKE_S  # the coast loses ~0.25 m/s^2
            return [self._run(base, "calibration", controller, angle, v0 * 3.6, 0.0,
                              "calibration: coast on the circle", {"angle": angle})]
        cal_m, cal = done["calibration"]
        r_meas, v_meas, _ = steady_state(cal.traces, BRAKE_S)
        angle = cal_m.meta["angle"] * r_meas / RADIUS_M
        v0 = cal.scenario.speed_mps + (v - v_meas)
        out = []
        for a in LEVELS_MPS2:
            g = common.FULL_DEMAND_G if a is None else a / 9.81
            name = "full" if a is None else f"ax{a:g}"
            out.append(self._run(base, name, controller, angle, v0 * 3.6, g,
                                 f"braking at {'full pedal' if a is None else f'{a:g} m/s^2'} "
                                 f"in the turn, steering held at {math.degrees(angle):.2f} deg "
                                 f"road wheel", {"angle": angle, "demand_mps2": a}))
        return out

    def evaluate(self, done, base, controller):
        reqs = []
        table = {}
        for mn, r in done.values():
            if mn.name == "calibration":
                continue
            q = turn_quantities(r.traces, BRAKE_S, EVAL_AFTER_S)
            table[mn.name] = q
            reqs.append(Requirement(f"{mn.name}_radius", "ISO 7975 (test condition)",
                                    f"{mn.name}: circle radius at t0 ({RADIUS_M:g} m +- "
                                    f"{RADIUS_TOL:.0%})", "<=", RADIUS_TOL,
                                    abs(q["radius_m"] / RADIUS_M - 1.0), "rel. error",
                                    f"{q['radius_m']:.1f} m; tolerance mjcoop's", mn.name))
            reqs.append(Requirement(f"{mn.name}_ay0", "ISO 7975 (test condition)",
                                    f"{mn.name}: lateral acceleration at t0 "
                                    f"({LAT_ACCEL_MPS2:g} +- {LAT_TOL_MPS2:g} m/s^2)", "<=",
                                    LAT_TOL_MPS2, abs(q["ay0_mps2"] - LAT_ACCEL_MPS2), "m/s^2",
                                    f"{q['ay0_mps2']:.2f} m/s^2; tolerance mjcoop's", mn.name))
            for key, unit, label in (("decel_mps2", "m/s^2", "mean deceleration t0..t0+1 s"),
                                     ("yaw_rate_ratio", "", "yaw rate ratio psi'(t0+1 s) / psi'(t0)"),
                                     ("ay_ratio", "", "lateral acceleration ratio ay(t0+1 s) / ay(t0)"),
                                     ("yaw_dev_deg", "deg", "yaw angle minus the circle's at t0+1 s"),
                                     ("path_dev_m", "m", "path deviation from the circle at t0+1 s, outward +")):
                reqs.append(Requirement(f"{mn.name}_{key}", "ISO 7975", f"{mn.name}: {label}",
                                        "info", None, q[key], unit, "", mn.name))
        full = done["full"][1]
        locked = common.locked_list(full)
        reqs.append(Requirement("full_no_lock", "ISO 7975 (full ABS)",
                                "full pedal: no wheel locked above 15 km/h", "<=", 0, len(locked),
                                "wheels", ", ".join(locked), "full"))
        reqs.append(Requirement("full_not_spun", "ISO 7975 (mjcoop verdict)",
                                "full pedal: a valid run (no spin, roll-over or wheel lift)", "==", True,
                                full.summary["outcome"] in ("stopped", "not_stopped"), "",
                                full.summary["outcome"], "full"))
        return reqs, {"quantities": table, "time_points_s": [0.0, EVAL_AFTER_S],
                      "average_window_s": AVG_S, "lateral_accel_mps2": LAT_ACCEL_MPS2}

    def figures(self, done, reqs, extra, out_dir):
        from mjcoop.procedures.plots import iso7975_figure  # lazy: matplotlib only for figures

        return [iso7975_figure(done, reqs, extra, out_dir / "iso7975.png", self.title)]


def _avg(t, y, tc: float) -> float:
    m = (t >= tc - 0.5 * AVG_S) & (t <= tc + 0.5 * AVG_S)
    return float(np.mean(y[m])) if m.any() else math.nan


def steady_state(tr, t0: float) -> tuple[float, float, float]:
    """(radius, speed, lateral acceleration) at ``t0``: R = v / yaw rate."""
    t = tr["time_s"]
    v = _avg(t, tr["ground_speed_mps"], t0)
    r = _avg(t, tr["yaw_rate_rad_s"], t0)
    ay = _avg(t, ms.path_normal_accel(t, tr["x_m"], tr["y_m"]), t0)
    return v / r, v, ay


def turn_quantities(tr, t0: float, after_s: float) -> dict:
    """ISO 7975's quantities at ``t0 + after_s`` against their values at ``t0``."""
    t = tr["time_s"]
    tn = t0 + after_s
    radius, v0, ay0 = steady_state(tr, t0)
    r0, rn = _avg(t, tr["yaw_rate_rad_s"], t0), _avg(t, tr["yaw_rate_rad_s"], tn)
    ayn = _avg(t, ms.path_normal_accel(t, tr["x_m"], tr["y_m"]), tn)
    yaw = np.unwrap(tr["yaw_rad"])
    x0, y0 = ms.value_at(t, tr["x_m"], t0), ms.value_at(t, tr["y_m"], t0)
    vx, vy = np.gradient(tr["x_m"], t), np.gradient(tr["y_m"], t)
    course0 = math.atan2(ms.value_at(t, vy, t0), ms.value_at(t, vx, t0))
    return {
        "radius_m": radius, "v0_mps": v0, "ay0_mps2": ay0, "yaw_rate0_deg_s": math.degrees(r0),
        "x0_m": x0, "y0_m": y0, "course0_rad": course0,
        "decel_mps2": ms.mean_decel(t, tr["ground_speed_mps"], t0, tn),
        "yaw_rate_ratio": rn / r0,
        "ay_ratio": ayn / ay0,
        "yaw_dev_deg": math.degrees(ms.value_at(t, yaw, tn) - ms.value_at(t, yaw, t0)
                                    - r0 * after_s),
        "path_dev_m": float(ms.circle_deviation_m(x0, y0, course0, radius,
                                                  ms.value_at(t, tr["x_m"], tn),
                                                  ms.value_at(t, tr["y_m"], tn))),
    }


PROCEDURE = ISO7975()
