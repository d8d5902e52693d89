"""A controller that records what it was given, for the tests that replay a run's sensor
sequence into a fresh controller outside the simulator (the controllers see no simulator
truth: their commands are a function of the Sensors sequence and the calibration)."""

from __future__ import annotations

import dataclasses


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
