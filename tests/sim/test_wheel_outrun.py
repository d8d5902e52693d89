"""A braked wheel does not run ahead of its car (issue 10, item 4).

A braked wheel on a level road can turn faster than the road passes under it only while
its tyre's carcass unwinds: the rim then runs ahead of the contact patch by at most the
deflection the carcass had stored, and that deflection cannot exceed what the curve's
peak force needs, ``F_peak / k_carcass = relaxation_length * mu_peak / (d mu / d s)(0)``
(a few mm; the curve's numbers from the Burckhardt coefficients here, not from mjcoop's
Surface class). So, in every shipped scenario (examples/*.toml) and in the straight stop
from 100 km/h on every surface of the results table, with every controller: the rim's
lead over the road in one stretch of running ahead never exceeds that deflection.

Speeds, as the tyre sees them: the wheel centre's speed over the road along the wheel's
heading (from the recorded path and yaw, steering added for the front wheels), against
the circumferential speed ``h w`` with the loaded radius ``h`` (from the recorded load and
the tyre's vertical stiffness), the radius at which this tyre rolls without force
(checked below). The recorded ``wheel_linear_speed_mps`` uses one fixed rolling radius,
the mean static loaded radius a wheel-speed sensor would be calibrated with; a heavily
loaded front wheel then reads up to 2 % fast while it rolls free, which is not running
ahead. A braked wheel here is one with more brake than motor torque (10 N m margin),
on the ground (some load over the last 0.1 s) and not sliding sideways (slip angle under
0.1 rad over the last 0.1 s: a wheel of a spinning car turns as its heading swings,
whatever its speed along that heading), above 2 m/s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.scenario import Scenario, load_toml
from mjcoop.sim.loop import run
from mjcoop.table import CONTROLLERS, SURFACES

P = VehicleParams()
BURCKHARDT = {
    "dry_asphalt": (1.2801, 23.99, 0.52),
    "wet_asphalt": (0.857, 33.822, 0.347),
    "dry_cobblestone": (1.3713, 6.4565, 0.6691),
    "wet_cobblestone": (0.4004, 33.708, 0.1204),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}
SPEED_MIN_MPS = 2.0
STOP_KMH = 3.6 * SPEED_MIN_MPS  # nothing is scored below 2 m/s: the runs end there
EXAMPLES = ("brake_in_turn", "mu_jump", "split_mu")


def peak_over_slope(name: str) -> float:
    """mu_peak / (d mu / d s)(0) of a surface; ``mu=X`` is the wet-asphalt curve scaled,
    which leaves the ratio as it is."""
    c1, c2, c3 = BURCKHARDT["wet_asphalt" if name.startswith("mu=") else name]
    s_peak = 1.0 if c3 == 0.0 else min(1.0, math.log(c1 * c2 / c3) / c2)
    peak = c1 * (1.0 - math.exp(-c2 * s_peak)) - c3 * s_peak
    return peak / (c1 * c2 - c3)


def scenario(case: str, controller: str) -> Scenario:
    if case in EXAMPLES:
        from pathlib import Path

        path = Path(__file__).resolve().parents[2] / "examples" / f"{case}.toml"
        sc = load_toml(path)
    else:
        sc = Scenario(speed_kmh=100.0, road=case)
    return dataclasses.replace(sc, controller=controller, stop_speed_kmh=STOP_KMH)


def recent(mask: np.ndarray, rows: int) -> np.ndarray:
    """True where ``mask`` held at any of the last ``rows`` rows (per column)."""
    c = np.cumsum(mask, axis=0)
    before = np.vstack([np.zeros((rows, mask.shape[1])), c[:-rows]])
    return (c - before) > 0


def speeds(res):
    """(wheel centre speed along the wheel heading, circumferential speed h w)."""
    sc, tr, t = res.scenario, res.traces, res.time_s
    vx = np.gradient(tr["wheel_x_m"], t, axis=0)
    vy = np.gradient(tr["wheel_y_m"], t, axis=0)
    st, sa = sc.steering_table()
    yaw = tr["yaw_rad"]
    steer = np.interp(t, st, sa)
    heading = np.stack([yaw + steer, yaw + steer, yaw, yaw], axis=1)
    v = vx * np.cos(heading) + vy * np.sin(heading)
    h = P.tire.radius_m - tr["fz_n"] / P.tire.vertical_stiffness_npm
    return v, h * tr["wheel_speed_rad_s"]


def longest_lead_m(res) -> tuple[float, float, float]:
    """The rim's largest lead over the road in one stretch of running ahead, for braked
    wheels as the module docstring defines them: (lead, time, largest (h w - v) / v)."""
    sc, tr, t = res.scenario, res.traces, res.time_s
    v, hw = speeds(res)
    window = max(1, int(round(0.1 / (t[1] - t[0]))))
    braked = tr["brake_torque_nm"] - P.motor.gear_ratio * tr["motor_torque_nm"] > 10.0
    braked &= (t >= sc.brake_start_s)[:, None]
    braked &= ~recent(tr["fz_n"] < 100.0, window)
    braked &= ~recent(np.abs(tr["slip_angle_rad"]) > 0.1, window)
    braked &= v > SPEED_MIN_MPS
    ahead = np.where(braked, hw - v, 0.0)
    step = np.where(ahead > 0.0, ahead, 0.0) * np.gradient(t)[:, None]
    total = np.cumsum(step, axis=0)
    # the running sum since the last row that was not ahead: the lead of this stretch
    since = total - np.maximum.accumulate(np.where(step > 0.0, 0.0, total), axis=0)
    k = np.unravel_index(np.argmax(since), since.shape)
    lead, when = float(since[k]), float(t[k[0]])
    ratio = float(np.max(np.where(braked, ahead, -np.inf) / np.where(braked, v, 1.0)))
    return lead, when, ratio


CASES = [(c, k) for c in EXAMPLES for k in CONTROLLERS] + [(s, k) for s in SURFACES
                                                           for k in CONTROLLERS]


@pytest.mark.parametrize("case,controller", CASES)
def test_a_braked_wheel_runs_ahead_of_the_road_only_by_its_carcass_unwinding(case, controller):
    sc = scenario(case, controller)
    res = run(sc)
    names = {s.name for p in sc.road.patches for s in (p.left, p.right)}
    carcass_m = P.tire.relaxation_length_m * max(peak_over_slope(n) for n in names)
    lead, when, ratio = longest_lead_m(res)
    assert lead <= carcass_m, (
        f"rim {lead * 1e3:.1f} mm ahead of the road at t = {when:.2f} s (carcass holds at "
        f"most {carcass_m * 1e3:.1f} mm; largest excess speed {100 * ratio:.1f} %)")


def test_a_free_rolling_tyre_rolls_at_its_loaded_radius():
    """Coasting (no brake, no motor): h w equals the wheel centre's speed to within the
    rolling-resistance slip (f_r / slip stiffness, 0.03 %); the fixed rolling radius of
    the recorded ``wheel_linear_speed_mps`` reads the front wheels fast and the rear
    wheels slow by their loaded radii's difference from the mean."""
    res = run(Scenario(speed_kmh=100.0, road="dry_asphalt", demand_g=0.0, max_time_s=2.0))
    v, hw = speeds(res)
    k = res.time_s > 0.5
    np.testing.assert_allclose(hw[k], v[k], rtol=1e-3)
    h = P.tire.radius_m - res.traces["fz_n"][k] / P.tire.vertical_stiffness_npm
    r_fixed = res.traces["wheel_linear_speed_mps"][k] / res.traces["wheel_speed_rad_s"][k]
    np.testing.assert_allclose(res.traces["wheel_linear_speed_mps"][k] / v[k], r_fixed / h,
                               rtol=1e-3)
    assert np.all(r_fixed[:, :2] > h[:, :2]) and np.all(r_fixed[:, 2:] < h[:, 2:])
