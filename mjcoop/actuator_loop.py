"""The actuator chain of the step loop: commands -> blocks -> MuJoCo.

Motor torque command -> motor block -> rotor torque -> the motor actuators (``ctrl``,
gear N to the wheel). Booster pressure command -> booster block -> line pressure ->
caliper pressures (front, rear at the booster brake line's ratio, or the ABS
modulator's own per-wheel pressures) -> eq 6 brake torque -> the spin joints'
friction loss, which MuJoCo's constraint solver turns into a brake that only opposes
rotation and holds a stopped wheel.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError


class _PassThrough:
    """Ideal actuator: output = input (used until a block is configured)."""

    def __init__(self, n=None):
        self._y = 0.0 if n is None else np.zeros(n)

    def reset(self):
        self._y = self._y * 0.0

    def step(self, u, *_):
        self._y = u
        return u

    @property
    def output(self):
        return self._y


class ActuatorChain:
    """Motor and booster blocks plus the caliper hydraulics, run at ``period_s``."""

    def __init__(self, car, timestep_s: float, booster=None, motor=None, period_s: float | None = None):
        p = car.params
        self.car = car
        self.model = car.model
        self.period_s = period_s or timestep_s
        n = self.period_s / timestep_s
        self.every = int(round(n))
        if self.every < 1 or abs(n - self.every) > 1e-9:
            raise InputError("actuator period: must be a whole number of physics steps")
        self.motor = motor or _PassThrough(4)
        self.booster = booster or _PassThrough()
        b = p.brake
        self.ratio = np.array([1.0, 1.0, b.rear_pressure_ratio, b.rear_pressure_ratio])
        self.torque_per_pa = np.array([b.front.torque_per_pa] * 2 + [b.rear.torque_per_pa] * 2)
        self.p_max = b.max_pressure_pa
        self.t_max = p.motor.max_torque_nm
        self.caliper = np.zeros(4)
        self.brake_torque = np.zeros(4)
        self.motor_torque_nm = np.zeros(4)
        self.booster_pressure_pa = 0.0
        self._line = np.zeros(4)
        self._spin = car.spin_dofs
        self._motor_act = car.motor_actuators
        self._frictionloss = self.model.dof_frictionloss

    def reset(self) -> None:
        self.motor.reset()
        self.booster.reset()
        self.caliper[:] = 0.0
        self.brake_torque[:] = 0.0
        self.motor_torque_nm[:] = 0.0
        self.booster_pressure_pa = 0.0
        self._frictionloss[self._spin] = 0.0

    def update(self, cmd, wheel_speed_rad_s, d, act) -> None:
        tq = self.motor.step(cmd.motor_torque_cmd_nm, wheel_speed_rad_s)
        np.clip(tq, -self.t_max, self.t_max, out=self.motor_torque_nm)
        d.ctrl[self._motor_act] = self.motor_torque_nm
        p_line = float(self.booster.step(cmd.booster_pressure_cmd_pa))
        self.booster_pressure_pa = p_line
        np.multiply(self.ratio, p_line, out=self._line)
        c = cmd.caliper_pressure_pa
        np.copyto(self.caliper, np.where(np.isnan(c), self._line, c))
        np.clip(self.caliper, 0.0, self.p_max, out=self.caliper)
        np.multiply(self.caliper, self.torque_per_pa, out=self.brake_torque)
        self._frictionloss[self._spin] = self.brake_torque
        act[1] = cmd.booster_pressure_cmd_pa
        act[2] = p_line
        act[3:7] = self.caliper
        act[7:11] = self.brake_torque
        act[11:15] = cmd.motor_torque_cmd_nm
        act[15:19] = self.motor_torque_nm
