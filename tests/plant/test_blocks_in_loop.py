"""The actuator blocks as the step loop runs them: step responses against python-control's
forced_response of the continuous models (delays included), and the limits under wild
commands, read from the recorded traces."""

from __future__ import annotations

import control
import numpy as np
import pytest

from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.scenario import Scenario
from mjcoop.plant.actuators import booster_model, motor_model
from mjcoop.sim.controller import Controller
from mjcoop.sim.loop import RunOptions, run

P = VehicleParams()
T_STEP = 0.5  # a block instant: 500 physics steps, 100 block periods


class StepCommand(Controller):
    name = "step_command"
    period_s = 0.005

    def __init__(self, torque_nm: float, pressure_pa: float, wild: bool = False):
        super().__init__()
        self.torque_nm = torque_nm
        self.pressure_pa = pressure_pa
        self.wild = wild
        self.rng = np.random.default_rng(1)

    def step(self, t_s, sensors, cmd):
        on = t_s >= T_STEP - 1e-9
        if self.wild and on:
            cmd.motor_torque_cmd_nm[:] = self.rng.choice([-1e6, 1e6, -500.0, 300.0, np.nan], 4)
            cmd.booster_pressure_cmd_pa = float(self.rng.choice([-1e9, 1e9, 5e7, 0.0]))
            return
        cmd.motor_torque_cmd_nm[:] = self.torque_nm if on else 0.0
        cmd.booster_pressure_cmd_pa = self.pressure_pa if on else 0.0


def continuous_step(model, amplitude, t_eval):
    """forced_response of model.system to a step at T_STEP delayed by model.delay_s,
    on a fine grid that starts exactly at the delayed step (so the input is exact)."""
    t0 = T_STEP + model.delay_s
    t = np.linspace(0.0, t_eval[-1] - t0, 20001)
    resp = control.forced_response(model.system, T=t, U=np.full_like(t, amplitude))
    y = np.asarray(resp.outputs).ravel()
    rel = t_eval - t0
    return np.where(rel < -1e-9, 0.0, np.interp(np.clip(rel, 0.0, None), t, y))


@pytest.fixture(scope="module")
def step_run():
    sc = Scenario(speed_kmh=60.0, road="dry_asphalt", demand_g=0.0, max_time_s=0.8)
    return run(sc, RunOptions(controller=StepCommand(torque_nm=-20.0, pressure_pa=20e5)))


def block_instants(res):
    t = res.time_s
    k = np.flatnonzero((np.abs(np.round(t / 0.005) * 0.005 - t) < 1e-9) & (t >= T_STEP))
    return k[t[k] <= T_STEP + 0.25]


def test_motor_block_in_the_loop_matches_forced_response(step_run):
    k = block_instants(step_run)
    t = step_run.time_s[k]
    got = step_run.traces["motor_torque_nm"][k]
    ref = continuous_step(motor_model(P.motor_dynamics), -20.0, t)
    for i in range(4):
        np.testing.assert_allclose(got[:, i], ref, atol=0.01 * 20.0)
    assert np.abs(got - ref[:, None]).max() < 1e-3 * 20.0  # exact ZOH: far inside the 1 %
    assert abs(ref[-1] + 20.0) < 0.01 * 20.0  # settled, so the comparison covers the step


def test_booster_block_in_the_loop_matches_forced_response(step_run):
    k = block_instants(step_run)
    t = step_run.time_s[k]
    got = step_run.traces["booster_pressure_pa"][k]
    ref = continuous_step(booster_model(P.booster), 20e5, t)
    np.testing.assert_allclose(got, ref, atol=0.01 * 20e5)
    # calipers: front at the line pressure, rear at the line ratio, eq 6 torques
    cal = step_run.traces["caliper_pressure_pa"][k]
    np.testing.assert_allclose(cal[:, 0], got)
    np.testing.assert_allclose(cal[:, 2], got * P.brake.rear_pressure_ratio)
    tq = step_run.traces["brake_torque_nm"][k]
    np.testing.assert_allclose(tq[:, 0], 2 * P.brake.front.mu_disk * got
                               * P.brake.front.cylinder_area_m2 * P.brake.front.effective_radius_m)


def test_limits_hold_in_the_loop_for_wild_commands():
    sc = Scenario(speed_kmh=100.0, road="dry_asphalt", demand_g=0.0, max_time_s=2.0)
    res = run(sc, RunOptions(controller=StepCommand(0.0, 0.0, wild=True)))
    tr = res.traces
    tq = tr["motor_torque_nm"]
    rotor = P.motor.gear_ratio * tr["wheel_speed_rad_s"]
    assert np.all(np.abs(tq) <= P.motor.max_torque_nm + 1e-9)
    power = tq * rotor
    # the envelope is set from the wheel speed at the block instant: allow the speed
    # change within one 5 ms period (< 1 %)
    assert np.all(power <= P.motor.max_power_w * 1.01)
    assert np.all(-power <= P.motor.max_regen_power_w * 1.01)
    p = tr["booster_pressure_pa"]
    assert p.min() >= 0.0 and p.max() <= P.booster.max_pressure_pa
    k = np.flatnonzero(np.abs(np.round(res.time_s / 0.005) * 0.005 - res.time_s) < 1e-9)
    rate = np.abs(np.diff(p[k])) / 0.005
    assert rate.max() <= P.booster.rate_limit_pa_s * (1 + 1e-9)
    assert np.all(np.isfinite(tq))
