"""The driver (mjcoop.sim.driver): the lane-keeping preview driver against a linear
single-track model solved by python-control, its pure delay and limits, the steering
ratio, the open-loop breakpoints, the summary's hand-wheel keys and the [driver] table."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from mjcoop.errors import InputError
from mjcoop.inputs.driver_params import DriverParams
from mjcoop.inputs.params import GRAVITY_MPS2, SteeringParams, VehicleParams
from mjcoop.inputs.scenario import Scenario, from_dict, load_toml
from mjcoop.sim.driver import LaneKeepDriver
from mjcoop.sim.loop import run
from mjcoop.sim.summary import handwheel_figures

LANE_KEEP = DriverParams(mode="lane_keep")
LINEAR_GAINS = DriverParams(mode="lane_keep", lateral_gain_rad_per_m=0.3, heading_gain=1.0)
"""The law against the linear model is checked at gains low enough for its linear tyres
(no relaxation lag) to hold within 6 % at the 10:1 ratio. With the defaults (0.5 rad/m,
3.0) the road-wheel gain at 10:1 is 0.05 rad/m, and the tyre relaxation lag the model
lacks then makes up to 0.044 m of difference on the 0.5 m offset."""


def _coast(offset_m: float = 0.5, driver: DriverParams = LANE_KEEP, vehicle=None, **kw):
    """50 km/h coasting on dry asphalt, the lane centre ``offset_m`` left of the start."""
    args = dict(speed_kmh=50.0, road="dry_asphalt", demand_g=0.0, brake_start_s=0.0,
                max_time_s=6.0, lane_offset_m=offset_m, driver=driver,
                vehicle=vehicle or VehicleParams())
    args.update(kw)
    return Scenario(**args)


# --- the linear reference ---------------------------------------------------------

def _linear_lateral_error(p: VehicleParams, dp: DriverParams, v_mps: float, e0_m: float,
                          t: np.ndarray) -> np.ndarray:
    """Lateral error of the linear single-track (bicycle) model at constant speed with
    linear tyres (C = cornering_stiffness_per_load x static axle load), the driver's law
    as documented, the reaction delay (plus half the driver's sample period for its
    zero-order hold) as a 6th-order Pade approximant, no limits; python-control solves it."""
    c = p.chassis
    m, a, b, L = c.mass_kg, c.cg_to_front_m, c.cg_to_rear_m, c.wheelbase_m
    cf = p.tire.cornering_stiffness_per_load * m * GRAVITY_MPS2 * b / L
    cr = p.tire.cornering_stiffness_per_load * m * GRAVITY_MPS2 * a / L
    half = 0.5 * c.track_m  # unsprung corners add to the chassis' own yaw inertia
    iz = c.yaw_inertia_kgm2 + 2 * c.unsprung_mass_kg * (a * a + b * b + 2 * half * half)
    v = v_mps
    # states v_y (lateral velocity), r (yaw rate), psi (heading), e (lateral error)
    A = np.array([[-(cf + cr) / (m * v), -(a * cf - b * cr) / (m * v) - v, 0, 0],
                  [-(a * cf - b * cr) / (iz * v), -(a * a * cf + b * b * cr) / (iz * v), 0, 0],
                  [0, 1, 0, 0],
                  [1, 0, v, 0]])
    B = np.array([[cf / m], [a * cf / iz], [0], [0]])
    # road-wheel angle = -(k_lat (e + T_p v psi) + k_head psi) / ratio, delayed
    K = np.array([[0.0, 0.0, dp.lateral_gain_rad_per_m * dp.preview_time_s * v + dp.heading_gain,
                   dp.lateral_gain_rad_per_m]]) / p.steering.ratio
    num, den = control.pade(dp.reaction_delay_s + 0.5 * dp.period_s, 6)
    dl = control.ss(control.tf(num, den))
    nd = dl.nstates
    # car driven by the delay's output; the delay driven by the driver's law
    Acl = np.block([[A, B @ dl.C], [dl.B @ (-K), dl.A]])
    Acl[:4, :4] += B @ (dl.D @ (-K))
    sys = control.ss(Acl, np.zeros((4 + nd, 1)), np.eye(4 + nd)[3:4], np.zeros((1, 1)))
    x0 = np.zeros(4 + nd)
    x0[3] = e0_m
    return control.initial_response(sys, t, x0).outputs


@pytest.mark.parametrize("ratio", [10.0, 15.0])
def test_lane_keep_brings_an_offset_car_back_like_the_linear_single_track(ratio):
    """A car started 0.5 m right of the lane centre, coasting at 50 km/h: the simulated
    lateral error follows python-control's linear single-track model with the driver's
    law (within 0.03 m, 6 % of the offset, at every step), overshoots by no more than
    the linear model's overshoot + 0.01 m and settles inside 0.01 m no later than the
    linear model + 0.3 s. The two ratios check that the road wheels turn by the
    hand-wheel angle over the ratio."""
    vp = dataclasses.replace(VehicleParams(), steering=SteeringParams(ratio=ratio))
    res = run(_coast(0.5, driver=LINEAR_GAINS, vehicle=vp))
    t = res.traces["time_s"]
    e = res.traces["y_m"] - (res.traces["y_m"][0] + 0.5)
    ref = _linear_lateral_error(vp, LINEAR_GAINS, 50.0 / 3.6, -0.5, t)
    assert np.max(np.abs(e - ref)) < 0.03
    assert e.max() <= max(ref.max(), 0.0) + 0.01

    def settle(x):
        outside = np.flatnonzero(np.abs(x) > 0.01)
        return t[outside[-1]] if outside.size else 0.0

    assert settle(ref) < 5.0  # the reference itself settles within the run
    assert settle(e) <= settle(ref) + 0.3
    assert res.summary["outcome"] == "not_stopped"  # coasting; stayed in its lane


def test_reaction_delay_is_a_pure_delay_in_a_run():
    """The car starts off the lane centre, so the driver's command is non-zero from
    t = 0: the hand-wheel stays exactly 0 before the reaction delay and moves at it."""
    res = run(_coast(0.5, max_time_s=0.5))
    t, hw = res.traces["time_s"], res.traces["handwheel_angle_rad"]
    delay = LANE_KEEP.reaction_delay_s
    before = t < delay - 1e-9
    assert np.all(hw[before] == 0.0)
    at = np.searchsorted(t, delay - 1e-9)
    assert abs(t[at] - delay) < 1e-9 and hw[at] > 0.0  # lane to the left: steer left


@pytest.mark.parametrize("delay_s", [0.0, 0.05, 0.2])
def test_reaction_delay_is_a_pure_delay_on_a_step(delay_s):
    """A step in lateral error at driver sample 7 reaches the hand-wheel exactly
    delay / period samples later, and not one sample before."""
    dp = DriverParams(mode="lane_keep", reaction_delay_s=delay_s, heading_gain=0.0,
                      max_handwheel_rate_rad_s=100.0)
    drv = LaneKeepDriver(dp, SteeringParams(), lane_y_m=0.0)
    n = int(round(delay_s / dp.period_s))
    out = np.zeros(40)
    for j in range(40):
        drv.step(0.0 if j < 7 else 0.1, 0.0, 10.0)
        out[j] = drv.handwheel_rad
    assert np.all(out[: 7 + n] == 0.0)
    assert out[7 + n] == pytest.approx(-dp.lateral_gain_rad_per_m * 0.1, rel=1e-12)


def test_handwheel_rate_and_angle_limits_hold_exactly():
    """A car 3 m off the lane centre with a slow hand and a short reach: the hand-wheel
    never moves faster than the rate limit per driver period nor beyond the angle
    limit, and reaches both."""
    rate, reach = math.radians(100.0), math.radians(30.0)
    dp = DriverParams(mode="lane_keep", max_handwheel_rate_rad_s=rate,
                      max_handwheel_angle_rad=reach)
    res = run(_coast(3.0, driver=dp, max_time_s=2.0, lane_half_width_m=10.0))
    t, hw = res.traces["time_s"], res.traces["handwheel_angle_rad"]
    k = np.round(t / dp.period_s, 6)
    samples = hw[k == np.round(k)]  # the value set at each driver instant
    step = np.abs(np.diff(samples))
    assert step.max() <= rate * dp.period_s * (1 + 1e-12)
    assert step.max() == pytest.approx(rate * dp.period_s, rel=1e-12)
    assert np.abs(hw).max() <= reach
    assert np.abs(hw).max() == reach


def test_steering_lock_bounds_the_handwheel_through_the_ratio():
    """With a lock of 0.1 rad and ratio 12 the hand-wheel stops at 1.2 rad even though
    the driver would turn further, and the road wheels at 0.1 rad."""
    st = SteeringParams(ratio=12.0, max_road_wheel_angle_rad=0.1)
    drv = LaneKeepDriver(DriverParams(mode="lane_keep", reaction_delay_s=0.0), st, lane_y_m=0.0)
    for _ in range(100):
        rw = drv.step(-20.0, 0.0, 10.0)
    assert drv.handwheel_rad == pytest.approx(1.2, rel=1e-15)
    assert rw == pytest.approx(0.1, rel=1e-15)


def test_open_loop_steering_is_the_breakpoints_times_the_ratio():
    """examples/brake_in_turn.toml with an explicit [driver] mode = "open_loop": the
    recorded hand-wheel is np.interp of the breakpoints at each actuator block instant
    (held between them) times the steering ratio (to 1e-12 rad: the loop's clock is a
    running sum of steps, the reference's k dt)."""
    sc = load_toml("examples/brake_in_turn.toml")
    doc = {"driver": {"mode": "open_loop"}}
    sc = from_dict(doc, base=sc)
    assert sc.driver.mode == "open_loop" and sc.steering
    res = run(dataclasses.replace(sc, max_time_s=1.5))
    t = res.traces["time_s"]
    block = sc.vehicle.sim.actuator_period_s
    bt = np.array([s[0] for s in sc.steering])
    ba = np.array([s[1] for s in sc.steering])
    # the loop's instants: k * dt for k a multiple of the block steps
    steps = int(round(block / sc.vehicle.sim.timestep_s))
    k = np.floor(np.round(t / sc.vehicle.sim.timestep_s, 6) / steps) * steps
    t_block = k * sc.vehicle.sim.timestep_s
    ref = np.interp(t_block, bt, ba) * sc.vehicle.steering.ratio
    assert np.max(np.abs(res.traces["handwheel_angle_rad"] - ref)) < 1e-12
    assert res.summary["max_handwheel_deg"] == pytest.approx(0.5 * 15.0, rel=1e-9)


def test_handwheel_summary_keys_take_the_stated_windows():
    """Synthetic trace: a 50 deg spike before brake start (ignored), 80 deg at brake
    start + 1.9 s (in the first 2 s), -130 deg at + 2.5 s (after them)."""
    t = np.arange(0.0, 6.0, 0.001)
    hw = np.zeros_like(t)
    t0 = 1.0
    hw[np.searchsorted(t, 0.5)] = math.radians(50.0)
    hw[np.searchsorted(t, t0 + 1.9)] = math.radians(80.0)
    hw[np.searchsorted(t, t0 + 2.5)] = math.radians(-130.0)
    f = handwheel_figures(t, hw, t0)
    assert f["max_handwheel_deg_first_2s"] == pytest.approx(80.0, rel=1e-12)
    assert f["max_handwheel_deg"] == pytest.approx(130.0, rel=1e-12)


def test_lane_is_scored_about_the_offset_centre_for_a_lane_keeping_driver():
    """A lane centred 2 m left of the start with a 1.75 m half-width: the right wheels
    (0.75 m right of the start) are 2.75 m from the centre, so the run leaves the lane;
    with the lane on the start it does not."""
    off = run(_coast(2.0, max_time_s=0.3))
    on = run(_coast(0.0, max_time_s=0.3))
    assert off.summary["outcome"] == "left_lane"
    assert on.summary["outcome"] == "not_stopped"


def test_driver_table_is_parsed_and_checked():
    sc = from_dict({"driver": {"mode": "lane_keep", "preview_time_s": 0.8,
                               "reaction_delay_s": 0.2}, "lane_offset_m": 0.5})
    assert sc.driver.mode == "lane_keep" and sc.driver.preview_time_s == 0.8
    assert sc.driver.delay_samples == 20 and sc.lane_offset_m == 0.5
    bad = [
        ({"driver": {"mode": "sleepy"}}, "driver.mode"),
        ({"driver": {"mode": 1}}, "driver.mode"),
        ({"driver": {"gain": 1.0}}, "driver.gain: unknown key"),
        ({"driver": {"preview_time_s": -1.0}}, "driver.preview_time_s"),
        ({"driver": {"max_handwheel_angle_rad": 0.0}}, "driver.max_handwheel_angle_rad"),
        ({"driver": {"reaction_delay_s": 0.015}},
         "driver.reaction_delay_s: 15 ms is not a whole number of driver periods"),
        ({"driver": "lane_keep"}, "driver: must be a table"),
        ({"driver": {"mode": "lane_keep"}, "steering": [{"t_s": 0.0, "angle_deg": 1.0}]},
         "steering: breakpoints are for"),
        ({"vehicle": {"steering": {"ratio": 0.5}}}, "vehicle.steering.ratio"),
        ({"vehicle": {"steering": {"max_road_wheel_angle_rad": 0.7}}},
         "vehicle.steering.max_road_wheel_angle_rad"),
        ({"vehicle": {"steering": {"max_road_wheel_angle_rad": 0.1}},
          "steering": [{"t_s": 0.0, "angle_deg": 10.0}]}, "within the steering lock"),
        ({"lane_offset_m": 100.0}, "lane_offset_m"),
    ]
    for doc, msg in bad:
        with pytest.raises(InputError, match=msg.replace(".", r"\.")):
            from_dict(doc)


def test_driver_period_must_be_whole_block_periods():
    sc = _coast(driver=DriverParams(mode="lane_keep", period_s=0.003, reaction_delay_s=0.15),
                max_time_s=0.1)
    with pytest.raises(InputError, match=r"driver\.period_s"):
        run(sc)


def test_steering_lock_range_is_the_model_s_steering_range():
    """vehicle.steering.max_road_wheel_angle_rad may not exceed what the model's steering
    joints and servos allow (models/vehicle.xml)."""
    import mujoco

    from mjcoop.inputs.actuator_params import RANGES
    from mjcoop.plant import model as model_mod

    m = model_mod.build(VehicleParams()).model
    hi = RANGES[SteeringParams]["max_road_wheel_angle_rad"].hi
    for w in ("fl", "fr"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"steer_{w}")
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"steer_{w}")
        assert m.jnt_range[j, 1] == hi and m.actuator_ctrlrange[a, 1] == hi
    assert SteeringParams().max_road_wheel_angle_rad <= hi
