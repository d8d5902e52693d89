"""Discrete actuator blocks (issue 3).

Linear behaviour is checked against ``control.forced_response`` of the continuous
models on a grid 50 times finer than the block period, the input held piecewise
constant and shifted by the pure delay. Limits are checked against the envelopes
computed here from the parameter values, never against earlier output of the code.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from mjcoop.errors import InputError
from mjcoop.inputs.actuator_params import BoosterParams, DrivetrainParams, MotorDynamicsParams
from mjcoop.inputs.params import BrakeParams, MotorParams
from mjcoop.plant.actuator_blocks import (
    BoosterBlock,
    DrivetrainBlock,
    MotorBlock,
    caliper_pressures,
    caliper_torques,
)
from mjcoop.plant.actuators import booster_model, mech_model
from mjcoop.plant.blocks import Block

SUB = 50


def continuous(sys, u_seq, period_s, delay_steps):
    """Continuous response to the ZOH input ``u_seq`` delayed by ``delay_steps``
    periods, sampled at the end of each period (the block's convention)."""
    u_seq = np.asarray(u_seq, dtype=float)
    k = len(u_seq)
    j = np.arange(k * SUB + 1)
    t = j * (period_s / SUB)
    src = j // SUB - delay_steps
    # the sample at the end of period k-1 belongs to period k; its input does not
    # matter for the output at that instant, take the held value
    src = np.minimum(src, k - 1)
    u = np.where(src >= 0, u_seq[np.clip(src, 0, k - 1)], 0.0)
    y = control.forced_response(sys, t, u).outputs
    return y[SUB::SUB]


def run(block, u_seq, **kw):
    return np.array([np.array(block.step(u, **kw), dtype=float) for u in u_seq])


# ----------------------------------------------------------------------------- motor


@pytest.mark.parametrize("period_s, delay_s", [(0.001, 0.01), (0.002, 0.01), (0.005, 0.01),
                                                (0.001, 0.0)])
def test_motor_step_matches_continuous_model(period_s, delay_s):
    dyn = MotorDynamicsParams(time_constant_s=0.01, delay_s=delay_s)
    blk = MotorBlock(MotorParams(), dyn, period_s)
    assert isinstance(blk, Block)
    k = round(0.1 / period_s)
    u = np.full(k, 100.0)
    y = run(blk, u)  # zero speed: envelope is +-125 Nm, inactive
    ref = continuous(control.tf([1.0], [0.01, 1.0]), u, period_s,
                     round(delay_s / period_s))
    for wheel in range(4):
        assert np.max(np.abs(y[:, wheel] - ref)) < 0.01 * 100.0
    assert y[-1, 0] == pytest.approx(100.0, rel=0.01)


def test_motor_random_inputs_match_continuous_model_per_wheel():
    period_s = 0.001
    rng = np.random.default_rng(1)
    blk = MotorBlock(MotorParams(), MotorDynamicsParams(), period_s)
    levels = rng.uniform(-120.0, 120.0, size=(40, 4))
    u = np.repeat(levels, 7, axis=0)  # piecewise constant, 7 periods each
    # 4 rad/s wheel = 20 rad/s rotor: 16 kW / 20 = 800 Nm > 125, envelope inactive
    y = run(blk, u, wheel_speed_rad_s=np.array([4.0, -4.0, 0.0, 2.0]))
    sys = control.tf([1.0], [0.01, 1.0])
    for wheel in range(4):
        ref = continuous(sys, u[:, wheel], period_s, 10)
        assert np.max(np.abs(y[:, wheel] - ref)) < 0.01 * 120.0


def test_motor_limits_hold_for_wild_commands_and_speeds():
    tmax, pmax, pregen, n_gear = 125.0, 16000.0, 6000.0, 5.0
    params = MotorParams(max_torque_nm=tmax, max_power_w=pmax, gear_ratio=n_gear,
                         max_regen_power_w=pregen)
    blk = MotorBlock(params, MotorDynamicsParams(), 0.001)
    rng = np.random.default_rng(7)
    specials = np.array([1e6, -1e6, np.inf, -np.inf, np.nan, 0.0])
    for _ in range(3000):
        cmd = np.where(rng.random(4) < 0.5, rng.choice(specials, 4),
                       rng.normal(0.0, 1e3, 4))
        speed = rng.uniform(-200.0, 200.0, 4)
        speed[rng.random(4) < 0.05] = 0.0
        if rng.random() < 0.02:
            speed[rng.integers(4)] = np.nan
        t = np.array(blk.step(cmd, speed))
        w = n_gear * speed
        assert np.all(np.isfinite(t))
        assert np.all(np.abs(t) <= tmax * (1 + 1e-12))
        p = t * np.nan_to_num(w)
        assert np.all(p <= pmax * (1 + 1e-9))  # driving
        assert np.all(-p <= pregen * (1 + 1e-9))  # regenerating
        assert np.all(t[np.isnan(speed)] == 0.0)
    assert blk.nan_commands > 0


def test_motor_reaches_the_envelope_with_huge_commands():
    params = MotorParams(max_regen_power_w=6000.0)
    blk = MotorBlock(params, MotorDynamicsParams(), 0.001)
    speed = np.array([50.0, 50.0, -50.0, 5.0])  # rotor 250, 250, -250, 25 rad/s
    cmd = np.array([1e6, -1e6, -1e6, -1e6])
    for _ in range(200):
        t = blk.step(cmd, speed)
    np.testing.assert_allclose(t, [16000 / 250, -6000 / 250, -16000 / 250, -125.0], rtol=1e-6)


def test_motor_nan_command_is_zero_torque():
    blk = MotorBlock(MotorParams(), MotorDynamicsParams(), 0.001)
    for _ in range(100):
        blk.step(np.full(4, 100.0))
    for _ in range(200):
        t = blk.step(np.array([np.nan, 100.0, np.nan, 100.0]))
    assert abs(t[0]) < 1e-6 and abs(t[2]) < 1e-6
    assert t[1] == pytest.approx(100.0) and t[3] == pytest.approx(100.0)
    assert blk.nan_commands == 400


def test_motor_reset_and_state():
    blk = MotorBlock(MotorParams(), MotorDynamicsParams(), 0.001)
    for _ in range(30):
        blk.step(50.0)
    assert blk.state.shape == (4 + 10 * 4,)
    assert np.all(blk.output > 0)
    with pytest.raises(ValueError):
        blk.output[0] = 1.0  # read-only view
    blk.reset()
    assert np.all(blk.output == 0.0) and np.all(blk.state == 0.0)


# ------------------------------------------------------------------------ drivetrain


def test_drivetrain_block_matches_continuous_model():
    period_s = 0.001
    blk = DrivetrainBlock(DrivetrainParams(), period_s)
    sys = mech_model(normalised=False)
    rng = np.random.default_rng(3)
    u = np.concatenate([np.full(500, 100.0), np.repeat(rng.uniform(-125, 125, 15), 10)])
    y = run(blk, u)
    ref = continuous(sys, u, period_s, 0)
    final = 100.0 * 4.8278  # the rigid torque split, 5 * 33.635 / 34.835
    assert np.max(np.abs(y[:500] - ref[:500])) < 0.01 * final
    assert np.max(np.abs(y - ref)) < 0.01 * 125.0 * 4.8278
    assert y[499] == pytest.approx(final, rel=0.01)


# --------------------------------------------------------------------------- booster


@pytest.mark.parametrize("period_s, dead_time_s", [(0.001, 0.005), (0.0025, 0.005),
                                                    (0.001, 0.0)])
def test_booster_small_step_matches_continuous_model(period_s, dead_time_s):
    bp = BoosterParams(dead_time_s=dead_time_s)
    blk = BoosterBlock(bp, period_s)
    assert isinstance(blk, Block)
    k = round(0.4 / period_s)
    u = np.full(k, 2e5)  # 2 bar: steepest slope 22 bar/s, far below 1000 bar/s
    y = run(blk, u)
    ref = continuous(booster_model(bp).system, u, period_s, round(dead_time_s / period_s))
    assert np.max(np.abs(y - ref)) < 0.01 * 2e5
    assert y[-1] == pytest.approx(2e5, rel=0.01)


def test_booster_random_linear_range_matches_continuous_model():
    period_s = 0.001
    rng = np.random.default_rng(5)
    blk = BoosterBlock(BoosterParams(), period_s)
    u = np.repeat(rng.uniform(15e5, 25e5, 20), 20)  # 15..25 bar, 20 ms each
    y = run(blk, u)
    ref = continuous(booster_model().system, u, period_s, 5)
    assert np.max(np.abs(y - ref)) < 0.01 * 25e5
    assert np.all(np.abs(np.diff(y)) < 0.9 * 1e8 * period_s)  # rate limit never touched


def test_booster_limits_hold_for_wild_commands():
    bp = BoosterParams(rate_limit_pa_s=1e8, max_pressure_pa=160e5)
    period_s = 0.001
    blk = BoosterBlock(bp, period_s)
    rng = np.random.default_rng(11)
    specials = [1e12, -1e12, math.inf, -math.inf, math.nan, 0.0, 160e5]
    prev = 0.0
    hit_top = hit_rate = False
    for k in range(4000):
        phase = (k // 300) % 3
        if rng.random() < 0.02:
            u = math.nan
        elif phase == 0:  # a different wild value every step
            u = specials[rng.integers(len(specials))] if rng.random() < 0.5 \
                else rng.normal(0.0, 1e8)
        else:  # sustained far above, then far below the range
            u = 1e12 if phase == 1 else -1e12
        p = blk.step(u)
        assert 0.0 <= p <= 160e5
        assert abs(p - prev) <= 1e8 * period_s * (1 + 1e-12)
        hit_top |= p == 160e5
        hit_rate |= abs(abs(p - prev) - 1e8 * period_s) < 1e-6
        prev = p
    assert hit_top and hit_rate  # the limits were exercised, not just avoided
    assert blk.nan_commands > 0


def test_booster_big_step_is_slew_limited_then_settles():
    blk = BoosterBlock(BoosterParams(), 0.001)
    y = run(blk, np.full(600, 150e5))
    assert np.all(y[:5] == 0.0)  # 5 ms dead time
    slope = np.diff(y) / 0.001
    assert slope.max() == pytest.approx(1e8, rel=1e-9)
    assert y[-1] == pytest.approx(150e5, rel=0.01)


def test_booster_nan_releases_and_reset():
    blk = BoosterBlock(BoosterParams(), 0.001)
    for _ in range(300):
        blk.step(20e5)
    for _ in range(400):
        p = blk.step(math.nan)
    assert p < 1e3
    assert blk.nan_commands == 400
    blk.reset()
    assert blk.output == 0.0 and np.all(blk.state == 0.0)
    assert blk.state.shape == (2 + 5,)


def test_caliper_helpers_apply_eq6():
    bp = BrakeParams()
    front, rear = caliper_pressures(50e5, bp)
    assert front == 50e5 and rear == 50e5 * bp.rear_pressure_ratio
    tf, tr = caliper_torques(50e5, bp)
    # 2 mu A r_eff P with 57 mm / 38 mm pistons
    assert tf == pytest.approx(2 * 0.40 * math.pi * 0.057**2 / 4 * 0.115 * 50e5, rel=1e-12)
    assert tr == pytest.approx(2 * 0.40 * math.pi * 0.038**2 / 4 * 0.105 * 50e5
                               * bp.rear_pressure_ratio, rel=1e-12)


# ------------------------------------------------------------------- bad parameters


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(time_constant_s=0.0), 0.001),
         r"motor_dynamics\.time_constant_s"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(time_constant_s=-0.01), 0.001),
         r"motor_dynamics\.time_constant_s"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(), 0.003),
         r"motor_dynamics\.delay_s.*whole number"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(delay_s=-0.001), 0.001),
         r"motor_dynamics\.delay_s"),
        (lambda: MotorBlock(MotorParams(gear_ratio=-5.0), MotorDynamicsParams(), 0.001),
         r"motor\.gear_ratio"),
        (lambda: MotorBlock(MotorParams(max_torque_nm=0.0), MotorDynamicsParams(), 0.001),
         r"motor\.max_torque_nm"),
        (lambda: MotorBlock(MotorParams(max_regen_power_w=-1.0), MotorDynamicsParams(), 0.001),
         r"motor\.max_regen_power_w"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(), 0.0), r"period_s"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(), math.nan), r"period_s"),
        (lambda: MotorBlock(MotorParams(), MotorDynamicsParams(), 0.001, n=0), r"\bn\b"),
        (lambda: BoosterBlock(BoosterParams(bandwidth_rad_s=0.0), 0.001),
         r"booster\.bandwidth_rad_s"),
        (lambda: BoosterBlock(BoosterParams(bandwidth_rad_s=-22.6), 0.001),
         r"booster\.bandwidth_rad_s"),
        (lambda: BoosterBlock(BoosterParams(damping_ratio=0.0), 0.001),
         r"booster\.damping_ratio"),
        (lambda: BoosterBlock(BoosterParams(dead_time_s=0.0045), 0.001),
         r"booster\.dead_time_s.*whole number"),
        (lambda: BoosterBlock(BoosterParams(dead_time_s=-0.005), 0.001), r"booster\.dead_time_s"),
        (lambda: BoosterBlock(BoosterParams(rate_limit_pa_s=0.0), 0.001),
         r"booster\.rate_limit_pa_s"),
        (lambda: BoosterBlock(BoosterParams(max_pressure_pa=-1.0), 0.001),
         r"booster\.max_pressure_pa"),
        (lambda: BoosterBlock(BoosterParams(), -0.001), r"period_s"),
        (lambda: DrivetrainBlock(DrivetrainParams(axle_stiffness_nm_rad=0.0), 0.001),
         r"drivetrain\.axle_stiffness_nm_rad"),
        (lambda: DrivetrainBlock(DrivetrainParams(tire_torsional_damping_nms=-1.0), 0.001),
         r"drivetrain\.tire_torsional_damping_nms"),
        (lambda: DrivetrainBlock(DrivetrainParams(), 0.0), r"period_s"),
    ],
)
def test_bad_parameters_are_refused(build, match):
    with pytest.raises(InputError, match=match):
        build()
