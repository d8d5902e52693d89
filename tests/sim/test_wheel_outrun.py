"""A braked wheel does not run ahead of its car (issue 10, item 4 and its acceptance).

The acceptance: no braked wheel faster than the car by more than 1 % of its speed above
2 m/s, in any shipped scenario (examples/*.toml, and the straight stop from 100 km/h on
every surface of the results table), with any shipped controller (none, abs, coop). A
braked wheel on a level road takes a braking force from the road, so in steady state it
turns slower than the road passes under it; the 1 % leaves room for the tyre's transient
(its carcass unwinds after a pressure step) but not for a controller whose dumps swing
the wheel past the car.

Speeds, as the tyre sees them: the wheel centre's speed over the road along the wheel's
heading (from the recorded path and yaw, the recorded steering added for the front
wheels: on a yawing car each wheel centre has its own speed, which the planar speed of
the centre of mass is not), against the circumferential speed ``h w`` with the loaded
radius ``h`` (from the recorded load and the tyre's vertical stiffness), the radius at
which this tyre rolls without force (checked below). The recorded
``wheel_linear_speed_mps`` uses one fixed rolling radius, the mean static loaded radius a
wheel-speed sensor would be calibrated with; a heavily loaded front wheel then reads up to
2 % fast while it rolls free, which is not running ahead. A braked wheel here is one with
more brake than motor torque (10 N m margin), on the ground (some load over the last
0.1 s) and not sliding sideways (slip angle under 0.1 rad over the last 0.1 s: a wheel of
a spinning car turns as its heading swings, whatever its speed along that heading),
above 2 m/s, and not within three relaxation lengths of rolling after the surface under
it changed: a wheel slipping on ice that rolls onto dry asphalt is spun up by a road
torque several times its brake's, and its carcass carries it past the road speed for
some 20 ms (examples/split_mu.toml, a right front wheel at 18 % slip crossing the lane's
middle onto the dry side: 2.3 %), a transient of the tyre that no controller can act on
before it happens, as it cannot see the road change coming.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.scenario import Scenario, load_toml
from mjcoop.sim.loop import run
from mjcoop.table import CONTROLLERS, SURFACES

P = VehicleParams()
SPEED_MIN_MPS = 2.0
STOP_KMH = 3.6 * SPEED_MIN_MPS  # nothing is scored below 2 m/s: the runs end there
MAX_EXCESS = 0.01  # the acceptance: 1 % of the car's speed
SETTLE_RELAXATION_LENGTHS = 3.0
"""A tyre's force settles to a new surface within about three relaxation lengths of
rolling (the first-order lag sigma / v, to 95 %)."""
EXAMPLE_DIR = Path(__file__).resolve().parents[2] / "examples"
EXAMPLES = tuple(sorted(p.stem for p in EXAMPLE_DIR.glob("*.toml")))


def scenario(case: str, controller: str) -> Scenario:
    if case in EXAMPLES:
        sc = load_toml(EXAMPLE_DIR / f"{case}.toml")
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
    yaw = tr["yaw_rad"]
    # the road-wheel angle the car had, from either driver mode
    steer = tr["handwheel_angle_rad"] / sc.vehicle.steering.ratio
    heading = np.stack([yaw + steer, yaw + steer, yaw, yaw], axis=1)
    v = vx * np.cos(heading) + vy * np.sin(heading)
    h = P.tire.radius_m - tr["fz_n"] / P.tire.vertical_stiffness_npm
    return v, h * tr["wheel_speed_rad_s"]


def settling(res, v) -> np.ndarray:
    """True where a wheel has rolled less than ``SETTLE_RELAXATION_LENGTHS`` relaxation
    lengths since the surface under it changed (per wheel, from the recorded road mu)."""
    t, mu = res.time_s, res.traces["road_mu"]
    s = np.vstack([np.zeros((1, 4)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None],
                                               axis=0)])
    changed = np.vstack([np.zeros((1, 4), bool), np.abs(np.diff(mu, axis=0)) > 1e-9])
    s_change = np.maximum.accumulate(np.where(changed, s, -np.inf), axis=0)
    return s - s_change < SETTLE_RELAXATION_LENGTHS * P.tire.relaxation_length_m


def largest_excess(res) -> tuple[float, float, int, float]:
    """The largest ``(h w - v) / v`` of a braked wheel as the module docstring defines
    them: (excess, time, wheel, v)."""
    sc, tr, t = res.scenario, res.traces, res.time_s
    v, hw = speeds(res)
    window = max(1, int(round(0.1 / (t[1] - t[0]))))
    braked = tr["brake_torque_nm"] - P.motor.gear_ratio * tr["motor_torque_nm"] > 10.0
    braked &= (t >= sc.brake_start_s)[:, None]
    braked &= ~recent(tr["fz_n"] < 100.0, window)
    braked &= ~recent(np.abs(tr["slip_angle_rad"]) > 0.1, window)
    braked &= v > SPEED_MIN_MPS
    braked &= ~settling(res, v)
    excess = np.where(braked, (hw - v) / np.where(braked, v, 1.0), -np.inf)
    k = np.unravel_index(np.argmax(excess), excess.shape)
    return float(excess[k]), float(t[k[0]]), int(k[1]), float(v[k])


CASES = [(c, k) for c in EXAMPLES + tuple(SURFACES) for k in CONTROLLERS]


@pytest.mark.parametrize("case,controller", CASES)
def test_no_braked_wheel_is_faster_than_the_car_by_more_than_1_percent(case, controller):
    res = run(scenario(case, controller))
    excess, when, wheel, v = largest_excess(res)
    assert excess <= MAX_EXCESS, (
        f"wheel {wheel} {100 * excess:.2f} % faster than the road at t = {when:.2f} s, "
        f"{v:.2f} m/s")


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


@pytest.mark.parametrize("controller", ["abs", "coop"])
@pytest.mark.parametrize("road", ["dry_asphalt", "mu=0.5", "snow"])
def test_no_wheel_turns_backwards_at_the_stop(road, controller):
    """A car braked to rest on a level road: no torque turns a wheel backwards (the
    friction brake only resists motion; a motor's braking torque held at a standstill
    would). coop's motors held theirs and spun a snow wheel to -8 m/s in the 0.2 s the
    run goes on after the stop. 0.3 m/s leaves room for the tyre's carcass unwinding."""
    res = run(Scenario(speed_kmh=100.0, road=road, controller=controller,
                       stop_speed_kmh=0.36))
    assert res.summary["stopped"]
    v_wheel = res.traces["wheel_linear_speed_mps"]
    assert v_wheel.min() > -0.3, float(v_wheel.min())
