"""The actuator chain of the step loop: commands -> blocks -> MuJoCo.

Motor torque command -> motor block -> rotor torque -> the motor actuators (``ctrl``,
gear N to the wheel). Booster pressure command -> booster block -> line pressure ->
caliper pressures (front, rear at the booster brake line's ratio, or the ABS
modulator's own per-wheel pressures) -> eq 6 brake torque -> the spin joints'
friction loss, which MuJoCo's constraint solver turns into a brake that only opposes
rotation and holds a stopped wheel.
"""

from __future__ import annotations

import numba
import numpy as np

from .errors import InputError


@numba.njit(cache=True)
def _hydraulics(p_cmd, p_line, caliper_cmd, ratio, torque_per_pa, p_max, motor_cmd, motor_tq,
                caliper, brake_torque, frictionloss, spin, act):  # pragma: no cover - compiled
    for i in range(4):
        c = caliper_cmd[i]
        p = p_line * ratio[i] if np.isnan(c) else c
        p = min(max(p, 0.0), p_max)
        caliper[i] = p
        brake_torque[i] = p * torque_per_pa[i]
        frictionloss[spin[i]] = brake_torque[i]
        act[3 + i] = p
        act[7 + i] = brake_torque[i]
        act[11 + i] = motor_cmd[i]
        act[15 + i] = motor_tq[i]
    act[1] = p_cmd
    act[2] = p_line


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
        self._spin = np.asarray(car.spin_dofs, dtype=np.int64)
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
        self.motor_torque_nm[:] = tq
        d.ctrl[self._motor_act] = tq
        p_cmd = cmd.booster_pressure_cmd_pa
        p_line = float(self.booster.step(p_cmd))
        self.booster_pressure_pa = p_line
        _hydraulics(p_cmd, p_line, cmd.caliper_pressure_pa, self.ratio, self.torque_per_pa,
                    self.p_max, cmd.motor_torque_cmd_nm, self.motor_torque_nm, self.caliper,
                    self.brake_torque, self._frictionloss, self._spin, act)
