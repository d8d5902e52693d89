"""Stability of the cooperative controller (controllers/coop.py, issue 11 item 3) at the
thresholds of UN R13-H Annex 6 section 5.3, the issue's acceptance:

* split-mu from 50 km/h, high side dry asphalt, low side mu = 0.25 and ice, the
  lane-keeping driver of examples/split_mu_lane_keep.toml: no directly controlled wheel
  locks (the summary's lock rule), mean deceleration z (50 km/h to standstill, path speed)
  >= 0.75 (4 k_L + k_H) / 5 and >= k_L (k_H, k_L the sides' peak mu), yaw never above
  15 deg, inside the 3.5 m lane, hand-wheel <= 120 deg in the first 2 s and <= 240 deg;
* the same driver from 100 km/h, dry asphalt / mu = 0.3: |yaw| < 15 deg, in the lane,
  stopped;
* high-to-low at 50 km/h (dry asphalt to mu = 0.25 and to snow), braking from 60-80
  km/h: no directly controlled wheel locks;
* low-to-high at 50 km/h (mu = 0.25 to dry asphalt): 0.75 of the high-mu ideal
  deceleration within 0.5 s of the front axle crossing;
* the yaw control is an option (``CoopTuning.dyc``): with open-loop straight steering
  on split mu the car stays below 15 deg of yaw with it and spins without it.

Every figure is the plant's (summary, traces), judged against the regulation's numbers
and the Burckhardt peaks of mjcoop.inputs.road; none against this controller's earlier output.
Each run is a single short stop.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.coop import CoopController
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.inputs.scenario import load_toml
from mjcoop.sim.loop import RunOptions, run

ROOT = Path(__file__).resolve().parents[2]
LANE_KEEP = load_toml(ROOT / "examples" / "split_mu_lane_keep.toml")
P = VehicleParams()

MAX_YAW_DEG = 15.0
MAX_HANDWHEEL_FIRST_2S_DEG = 120.0
MAX_HANDWHEEL_DEG = 240.0
CROSSING_KMH = 50.0
LOW_TO_HIGH_FRACTION = 0.75
LOW_TO_HIGH_WITHIN_S = 0.5


def _split_road(high: str, low: str) -> Road:
    """Left side ``high``, right side ``low`` over the whole road (the car starts centred
    on the boundary)."""
    return Road((Patch(-math.inf, surface(high), surface(low)),))


def _lane_keep(road: Road, speed_kmh: float, **kw):
    sc = dataclasses.replace(LANE_KEEP, road=road, speed_kmh=speed_kmh, controller="coop", **kw)
    assert sc.driver.mode == "lane_keep" and sc.lane_half_width_m == 1.75
    return run(sc)


def _r13h_z_min(k_high: float, k_low: float) -> float:
    """UN R13-H Annex 6, 5.3.4: z_MALS >= 0.75 (4 k_L + k_H) / 5 and z_MALS >= k_L."""
    return max(0.75 * (4.0 * k_low + k_high) / 5.0, k_low)


@pytest.mark.parametrize("low", ["mu=0.25", "ice"])
def test_split_mu_50_kmh_lane_keep_meets_r13h(low):
    res = _lane_keep(_split_road("dry_asphalt", low), 50.0)
    s = res.summary
    k_high, k_low = surface("dry_asphalt").peak_mu, surface(low).peak_mu
    assert s["road_peak_mu_max"] == pytest.approx(k_high)
    assert s["road_peak_mu_min"] == pytest.approx(k_low)
    assert s["outcome"] == "stopped", s["verdict_reason"]  # also: not left_lane
    assert not any(s["wheel_locked"].values()), s["wheel_locked"]
    assert s["mean_decel_g"] >= _r13h_z_min(k_high, k_low), s["mean_decel_g"]
    # the lane is wider than the low side: a car drifting toward the high side ends its
    # stop with all wheels on dry asphalt. The deceleration while both right wheels are
    # still on the low side meets the threshold too.
    tr = res.traces
    t, v, mu = tr["time_s"], tr["ground_speed_mps"], tr["road_mu"]
    k0 = int(np.searchsorted(t, LANE_KEEP.brake_start_s))
    left_low = np.flatnonzero((mu[k0:, 1] != k_low) | (mu[k0:, 3] != k_low))
    k1 = k0 + left_low[0] if left_low.size else len(t) - 1
    assert t[k1] - t[k0] >= 1.0  # a stretch long enough to judge
    z_split = (v[k0] - v[k1]) / (t[k1] - t[k0]) / GRAVITY_MPS2
    assert z_split >= _r13h_z_min(k_high, k_low), z_split
    assert s["max_abs_yaw_deg"] <= MAX_YAW_DEG
    assert s["max_handwheel_deg_first_2s"] <= MAX_HANDWHEEL_FIRST_2S_DEG
    assert s["max_handwheel_deg"] <= MAX_HANDWHEEL_DEG


def test_split_mu_100_kmh_lane_keep_does_not_spin_and_stops():
    s = _lane_keep(_split_road("dry_asphalt", "mu=0.3"), 100.0, max_time_s=20.0).summary
    assert s["outcome"] == "stopped", s["verdict_reason"]  # in the lane, stopped
    assert s["max_abs_yaw_deg"] < MAX_YAW_DEG


def _front_axle_patch_start_m(v0_kmh: float, mu: float, brake_start_s: float,
                              fraction: float) -> float:
    """World x of a patch that the front axle reaches at about 50 km/h: the car rolls
    until brake start, then slows at ``fraction`` of ``mu g`` (the coop car's stopping
    efficiency band); the test checks the actual crossing speed."""
    v0, v1 = v0_kmh / 3.6, CROSSING_KMH / 3.6
    return (v0 * brake_start_s + (v0 * v0 - v1 * v1) / (2.0 * fraction * mu * GRAVITY_MPS2)
            + P.chassis.cg_to_front_m)


def _transition(first: str, then: str, v0_kmh: float, fraction: float):
    x = _front_axle_patch_start_m(v0_kmh, surface(first).peak_mu, 0.2, fraction)
    road = Road((Patch(-math.inf, surface(first), surface(first)),
                 Patch(x, surface(then), surface(then))))
    sc = dataclasses.replace(LANE_KEEP, road=road, speed_kmh=v0_kmh, controller="coop",
                             max_time_s=20.0)
    res = run(sc)
    tr = res.traces
    front = tr["road_mu"][:, 0]
    k = int(np.argmax(np.abs(front - surface(then).peak_mu) < 1e-12))
    assert k > 0, "the front axle never reached the second patch"
    v_cross_kmh = tr["ground_speed_mps"][k] * 3.6
    assert abs(v_cross_kmh - CROSSING_KMH) <= 5.0, v_cross_kmh
    return res, k


@pytest.mark.parametrize("then", ["mu=0.25", "snow"])
@pytest.mark.parametrize("v0_kmh", [60.0, 70.0, 80.0])
def test_high_to_low_at_50_kmh_no_wheel_locks(v0_kmh, then):
    res, _ = _transition("dry_asphalt", then, v0_kmh, 0.82)
    s = res.summary
    assert s["stopped"]
    assert not any(s["wheel_locked"].values()), s["wheel_locked"]


def test_low_to_high_reaches_three_quarters_of_the_ideal_within_half_a_second():
    res, k = _transition("mu=0.25", "dry_asphalt", 60.0, 0.95)
    tr = res.traces
    t, v = tr["time_s"], tr["ground_speed_mps"]
    c = P.chassis
    # ideal deceleration on the high-mu road at the crossing: every tyre at the peak,
    # plus the air drag (UN R13-H's k times g, the drag a small addition)
    aero = 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2 * v[k] ** 2
    ideal = surface("dry_asphalt").peak_mu * GRAVITY_MPS2 + aero / c.mass_kg
    n = int(round(0.01 / (t[1] - t[0])))  # path-speed difference over 10 ms
    dec = -(v[n:] - v[:-n]) / (t[n:] - t[:-n])
    tm = 0.5 * (t[n:] + t[:-n])
    reached = np.flatnonzero((tm >= t[k]) & (dec >= LOW_TO_HIGH_FRACTION * ideal))
    assert reached.size, "never reached 0.75 of the ideal deceleration"
    assert tm[reached[0]] - t[k] <= LOW_TO_HIGH_WITHIN_S
    assert not any(res.summary["wheel_locked"].values())


def _open_loop_split(dyc: bool):
    sc = dataclasses.replace(LANE_KEEP, road=_split_road("dry_asphalt", "mu=0.25"),
                             speed_kmh=50.0, controller="coop", max_time_s=8.0,
                             driver=dataclasses.replace(LANE_KEEP.driver, mode="open_loop"))
    return run(sc, RunOptions(controller=CoopController(dyc=dyc))).summary


def test_yaw_control_is_what_holds_the_open_loop_split_mu_stop():
    """Straight steering, no driver: with the yaw control the yaw stays below the 15 deg
    of R13-H; switched off (``dyc=False``) the same car yaws past it."""
    on = _open_loop_split(True)
    assert on["max_abs_yaw_deg"] < MAX_YAW_DEG
    assert not any(on["wheel_locked"].values())
    off = _open_loop_split(False)
    assert off["max_abs_yaw_deg"] > MAX_YAW_DEG
