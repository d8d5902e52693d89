"""A controller that records what it was given, for the tests that replay a run's sensor
sequence into a fresh controller outside the simulator (the controllers see no simulator
truth: their commands are a function of the Sensors sequence and the calibration)."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjcoop.sim.controller import Commands, ControllerContext


def recording(controller_class):
    """A subclass of ``controller_class`` whose ``log`` holds, per step, ``(t_s, a copy of
    the Sensors, the booster command, the motor commands, the signals)``."""

    class Recorder(controller_class):
        def __init__(self, **tuning):
            super().__init__(**tuning)
            self.log = []

        def step(self, t_s, sensors, cmd):
            super().step(t_s, sensors, cmd)
            # every field (the regenerative limit included), the arrays copied
            self.log.append((t_s, dataclasses.replace(
                                 sensors, wheel_speed_rad_s=sensors.wheel_speed_rad_s.copy(),
                                 motor_torque_nm=sensors.motor_torque_nm.copy()),
                             cmd.booster_pressure_cmd_pa, cmd.motor_torque_cmd_nm.copy(),
                             self.signals.copy()))

    return Recorder


def assert_replays(rec, fresh) -> None:
    """Feed ``rec``'s recorded Sensors into ``fresh`` (reset with the same calibration,
    no simulation running) and check that it gives the same commands and signals bit for
    bit, and that the run braked."""
    assert len(rec.log) > 500
    fresh.reset(ControllerContext(vehicle=rec.ctx.vehicle,
                                  rolling_radius_m=rec.ctx.rolling_radius_m,
                                  physics_timestep_s=rec.ctx.physics_timestep_s))
    cmd = Commands()
    braking_seen = False
    for t_s, sensors, p_cmd, m_cmd, sig in rec.log:
        fresh.step(t_s, sensors, cmd)
        assert cmd.booster_pressure_cmd_pa == p_cmd
        np.testing.assert_array_equal(cmd.motor_torque_cmd_nm, m_cmd)
        np.testing.assert_array_equal(fresh.signals, sig)
        braking_seen |= p_cmd > 1e5
    assert braking_seen
