"""The ABS on changing and split roads (issue 11, the ABS parts), at the thresholds of
UN R13-H Annex 6, section 5.3, never at figures the controller happens to reach.

* 5.3.2-style high-to-low transition: full braking from 60-80 km/h on dry asphalt onto a
  low-mu patch (mu = 0.25, snow) reached at 50 km/h: no directly controlled wheel locks,
  by the summary's lock rule (circumferential speed below 0.5 m/s for more than 0.1 s
  while the car is faster than 15 km/h).
* 5.3.3-style low-to-high transition at 50 km/h (mu = 0.25 to dry asphalt): the
  deceleration reaches 0.75 of the high-mu ideal (kH g) within 0.5 s of the front axle's
  crossing.
* 5.3.4-style split-mu stop with the lane-keeping driver of
  ``examples/split_mu_lane_keep.toml`` (3.5 m lane): from 50 km/h, high side dry asphalt,
  low side mu = 0.25 and ice: no directly controlled wheel locks, mean deceleration
  z >= 0.75 (4 kL + kH) / 5 and z >= kL, yaw never above 15 deg, inside the lane,
  hand-wheel within 120 deg in the first 2 s and 240 deg in all. From 100 km/h, dry /
  mu = 0.3: no spin (|yaw| < 15 deg), inside the lane, and the car stops.

kH and kL are the peak mu of the Burckhardt coefficients (Burckhardt 1993, the values
mjcoop.inputs.road cites), computed here from the closed form of the curve's peak, not read
from mjcoop.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.inputs.scenario import Scenario, load_toml
from mjcoop.sim.loop import run

P = VehicleParams()
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "split_mu_lane_keep.toml"
DRY_ASPHALT = (1.2801, 23.99, 0.52)
WET_ASPHALT = (0.857, 33.822, 0.347)  # mu=X scales this curve to the peak X
CROSSING_KMH = 50.0
SCORE_KMH = 15.0  # the lock rule scores wheels only above 15 km/h: the runs may end there


def burckhardt_peak(c1: float, c2: float, c3: float) -> float:
    """Peak of mu(s) = c1 (1 - exp(-c2 s)) - c3 s: at s* = ln(c1 c2 / c3) / c2."""
    s = math.log(c1 * c2 / c3) / c2
    return c1 * (1.0 - math.exp(-c2 * s)) - c3 * s


K_H = burckhardt_peak(*DRY_ASPHALT)


def uniform(name: str) -> Road:
    s = surface(name)
    return Road((Patch(-math.inf, s, s),))


def patch_road(first: str, then: str, start_kmh: float) -> tuple[Road, float]:
    """A road of ``first`` that turns into ``then`` where the front axle is when the ABS,
    braking from ``start_kmh`` on ``first``, has slowed the car to 50 km/h."""
    pre = run(Scenario(speed_kmh=start_kmh, road=uniform(first), controller="abs",
                       stop_speed_kmh=CROSSING_KMH))
    x_m = float(pre.traces["x_m"][-1]) + P.chassis.cg_to_front_m
    a, b = surface(first), surface(then)
    return Road((Patch(-math.inf, a, a), Patch(x_m, b, b))), x_m


def crossing(res, x_m: float) -> int:
    """Row at which the front axle reaches world x ``x_m``."""
    return int(np.searchsorted(res.traces["x_m"] + P.chassis.cg_to_front_m, x_m))


@pytest.mark.parametrize("low", ["mu=0.25", "snow"])
@pytest.mark.parametrize("start_kmh", [60.0, 65.0, 70.0, 75.0, 80.0])
def test_high_to_low_at_50_kmh_locks_no_wheel(low, start_kmh):
    road, x_m = patch_road("dry_asphalt", low, start_kmh)
    res = run(Scenario(speed_kmh=start_kmh, road=road, controller="abs",
                       stop_speed_kmh=SCORE_KMH))
    k = crossing(res, x_m)
    assert 3.6 * res.traces["ground_speed_mps"][k] == pytest.approx(CROSSING_KMH, abs=2.0)
    locked = [w for w, yes in res.summary["wheel_locked"].items() if yes]
    assert not locked, f"{locked} locked after the step to {low} from {start_kmh:g} km/h"


@pytest.mark.parametrize("start_kmh", [60.0, 70.0])
def test_low_to_high_at_50_kmh_regains_the_high_deceleration_within_half_a_second(start_kmh):
    road, x_m = patch_road("mu=0.25", "dry_asphalt", start_kmh)
    res = run(Scenario(speed_kmh=start_kmh, road=road, controller="abs",
                       stop_speed_kmh=SCORE_KMH))
    tr, t = res.traces, res.time_s
    k = crossing(res, x_m)
    assert 3.6 * tr["ground_speed_mps"][k] == pytest.approx(CROSSING_KMH, abs=2.0)
    # the deceleration over 10 ms (the accelerometer's own ring on the suspension aside)
    n = max(1, int(round(0.01 / (t[1] - t[0]))))
    decel = np.convolve(-tr["vehicle_accel_mps2"], np.ones(n) / n, mode="same")
    target = 0.75 * K_H * GRAVITY_MPS2
    reached = np.nonzero(decel[k:] >= target)[0]
    assert reached.size, "never reached 0.75 of the high-mu deceleration"
    delay = t[k + reached[0]] - t[k]
    assert delay <= 0.5, f"0.75 kH g reached {delay:.3f} s after the front axle crossed"


def split_run(speed_kmh: float, low: str):
    sc = load_toml(EXAMPLE)
    assert sc.driver.mode == "lane_keep" and sc.lane_half_width_m == pytest.approx(1.75)
    hi, lo = surface("dry_asphalt"), surface(low)
    return run(dataclasses.replace(sc, speed_kmh=speed_kmh, controller="abs",
                                   road=Road((Patch(-math.inf, hi, lo),))))


@pytest.mark.parametrize("low,k_l", [("mu=0.25", 0.25), ("ice", 0.05)])
def test_split_mu_from_50_kmh_with_a_lane_keeping_driver(low, k_l):
    s = split_run(50.0, low).summary
    locked = [w for w, yes in s["wheel_locked"].items() if yes]
    assert not locked, locked
    assert s["outcome"] == "stopped", s["verdict_reason"]  # not spun, not out of the lane
    z_min = max(0.75 * (4.0 * k_l + K_H) / 5.0, k_l)
    assert s["mean_decel_g"] >= z_min
    assert s["max_abs_yaw_deg"] <= 15.0
    assert s["max_handwheel_deg_first_2s"] <= 120.0
    assert s["max_handwheel_deg"] <= 240.0


def test_split_mu_from_100_kmh_dry_and_mu_0_3_does_not_spin_and_stops_in_the_lane():
    s = split_run(100.0, "mu=0.3").summary
    assert s["max_abs_yaw_deg"] < 15.0
    assert s["outcome"] == "stopped", s["verdict_reason"]


def test_the_peak_mu_here_is_the_road_model_s():
    """The closed-form peaks above describe the curves the simulator runs on."""
    assert surface("dry_asphalt").peak_mu == pytest.approx(K_H, rel=1e-3)
    assert surface("mu=0.25").peak_mu == pytest.approx(0.25, rel=1e-3)
    assert burckhardt_peak(*WET_ASPHALT) == pytest.approx(surface("wet_asphalt").peak_mu,
                                                          rel=1e-3)


@pytest.mark.parametrize("low,speed_kmh", [("mu=0.25", 50.0), ("ice", 50.0), ("mu=0.3", 100.0)])
def test_split_mu_with_the_steering_held_the_heading_hold_keeps_the_lane(low, speed_kmh):
    """No driver correction (the hand-wheel held at 0): the heading hold (docs/abs.md 4.6)
    caps the high side's front wheel from the gyro's yaw rate and its integral, so the
    car stops in its 3.5 m lane, within the 15 deg of yaw the lane-keeping runs above
    are held to; with it off (GMA alone) the same stop leaves the lane, lifts a wheel or
    spins (21 deg and 2.08 m on mu = 0.25, a wheel lift at 44 deg on ice, 195 deg from
    100 km/h)."""
    hi, lo = surface("dry_asphalt"), surface(low)
    road = Road((Patch(-math.inf, hi, lo),))
    on = run(Scenario(speed_kmh=speed_kmh, road=road, controller="abs", max_time_s=40.0)).summary
    assert on["outcome"] == "stopped", on["verdict_reason"]
    assert on["max_abs_yaw_deg"] <= 15.0
    assert not any(on["wheel_locked"].values())
    off = run(Scenario(speed_kmh=speed_kmh, road=road, controller="abs", max_time_s=40.0,
                       controller_options={"yaw_control": False})).summary
    assert off["outcome"] != "stopped" or off["max_abs_yaw_deg"] > 15.0, off["outcome"]
