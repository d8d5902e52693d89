"""ISO 14512, straight-ahead braking on a split-mu surface (open loop): the car's yaw, yaw
rate, lateral deviation and deceleration at time points after the brake application.

The steering is held straight (no driver correction), at braking levels from moderate up to
full ABS. The standard measures and reports; it sets no limits, so every row is INFO, except
that the full-pedal run must be a valid ABS stop (no wheel locked, the car did not spin).
"""

from __future__ import annotations

import math

import numpy as np

from mjcoop.procedures import common
from mjcoop.procedures import measures as ms
from mjcoop.procedures.base import Manoeuvre, Procedure, Requirement

SPEED_KMH = 80.0
HIGH, LOW = "mu=0.8", "mu=0.3"
LEVELS_G = (0.2, 0.3, common.FULL_DEMAND_G)
"""Demanded deceleration of the runs: below the low side's limit, between the sides'
limits, and the full pedal (ABS fully cycling)."""
TIME_POINTS_S = (0.5, 1.0, 2.0)
"""Seconds after the brake application at which the quantities are read."""


class ISO14512(Procedure):
    name = "iso14512"
    title = "ISO 14512: straight-ahead braking on split-mu, open loop"
    standard = "ISO 14512 (passenger cars, straight-ahead braking on split-mu, open loop)"

    def plan(self, stage, done, base, controller):
        road = common.road_patches((0, HIGH, LOW))
        out = []
        for g in LEVELS_G:
            name = "full" if g == common.FULL_DEMAND_G else f"z{g:g}"
            sc = common.scenario(base, name, speed_kmh=SPEED_KMH, road=road, controller=controller,
                                 demand_g=g, brake_start_s=0.2, max_time_s=15.0,
                                 lane_half_width_m=50.0)
            out.append(Manoeuvre(name, sc, f"demand {g:g} g, steering held straight, left "
                                 f"{HIGH}, right {LOW}", group="split", meta={"demand_g": g}))
        return out

    def evaluate(self, done, base, controller):
        reqs = []
        table = {}
        for mn, r in done.values():
            q = split_quantities(r.traces, r.scenario.brake_start_s, TIME_POINTS_S)
            table[mn.name] = q
            for tp, vals in q.items():
                for key, unit, label in (("yaw_deg", "deg", "yaw angle"),
                                         ("yaw_rate_deg_s", "deg/s", "yaw rate"),
                                         ("lateral_m", "m", "lateral deviation"),
                                         ("decel_mps2", "m/s^2", "mean deceleration")):
                    reqs.append(Requirement(f"{mn.name}_{key}_{tp}", "ISO 14512",
                                            f"{mn.name}: {label} at t0 + {tp} s", "info", None,
                                            vals[key], unit, "", mn.name))
        full = done["full"][1]
        locked = common.locked_list(full)
        reqs.append(Requirement("full_no_lock", "ISO 14512 (full ABS)",
                                "full pedal: no wheel locked above 15 km/h (ABS cycling)",
                                "<=", 0, len(locked), "wheels", ", ".join(locked), "full"))
        reqs.append(Requirement("full_not_spun", "ISO 14512 (mjcoop verdict)",
                                "full pedal: |yaw| below the spin limit", "<=", 90.0,
                                common.yaw_max_deg(full), "deg", full.summary["outcome"], "full"))
        return reqs, {"time_points_s": list(TIME_POINTS_S), "quantities": table}

    def figures(self, done, reqs, extra, out_dir):
        from mjcoop.procedures.plots import iso14512_figure  # lazy: matplotlib only for figures

        return [iso14512_figure(done, reqs, extra, out_dir / "iso14512.png", self.title)]


def split_quantities(tr, t0: float, points) -> dict:
    """Yaw angle and lateral deviation from the values at the brake application ``t0``,
    yaw rate, and mean deceleration over [t0, t0 + tp], at each time point tp (s after
    t0). Keys are the time points as strings."""
    t = tr["time_s"]
    yaw = np.unwrap(tr["yaw_rad"])
    psi0 = ms.value_at(t, yaw, t0)
    y0 = ms.value_at(t, tr["y_m"], t0)
    out = {}
    for tp in points:
        tn = t0 + tp
        out[f"{tp:g}"] = {
            "yaw_deg": math.degrees(ms.value_at(t, yaw, tn) - psi0),
            "yaw_rate_deg_s": math.degrees(ms.value_at(t, tr["yaw_rate_rad_s"], tn)),
            "lateral_m": ms.value_at(t, tr["y_m"], tn) - y0,
            "decel_mps2": ms.mean_decel(t, tr["ground_speed_mps"], t0, tn),
        }
    return out


PROCEDURE = ISO14512()
