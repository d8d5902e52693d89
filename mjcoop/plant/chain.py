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

from mjcoop.channels import INPUT_SLOT
from mjcoop.errors import whole_steps
from mjcoop.plant.actuator_blocks import BoosterBlock, MotorBlock


@numba.njit(cache=True)
def _hydraulics(p_cmd, p_line, caliper_cmd, ratio, torque_per_pa, p_max, motor_cmd, motor_tq,
                caliper, brake_torque, frictionloss, spin, act, slot):  # pragma: no cover - compiled
    # slot: where the chain's channels start in the recorder's input vector (_SLOTS)
    for i in range(4):
        c = caliper_cmd[i]
        p = p_line * ratio[i] if np.isnan(c) else c
        p = min(max(p, 0.0), p_max)
        caliper[i] = p
        brake_torque[i] = p * torque_per_pa[i]
        frictionloss[spin[i]] = brake_torque[i]
        act[slot[2] + i] = p
        act[slot[3] + i] = brake_torque[i]
        act[slot[4] + i] = motor_cmd[i]
        act[slot[5] + i] = motor_tq[i]
    act[slot[0]] = p_cmd
    act[slot[1]] = p_line


_SLOTS = np.array([INPUT_SLOT[n] for n in (
    "booster_pressure_cmd_pa", "booster_pressure_pa", "caliper_pressure_pa", "brake_torque_nm",
    "motor_torque_cmd_nm", "motor_torque_nm")], dtype=np.int64)


class IdealActuator:
    """Output = input, no dynamics (the motor clipped to its torque rating): for the
    benchmark that measures what the real blocks cost, and for what-if studies."""

    period_s = None
    direct = True
    """Its step() returns the output for the coming period (no sample delay)."""
    fault_active = False

    def summary_keys(self) -> dict:
        return {}

    def set_regen_limit_w(self, power_w: float) -> None:
        """No envelope to limit (an ideal motor)."""

    def __init__(self, n: int | None = None, limit: float = np.inf):
        self._n = n
        self._limit = limit
        self._y = np.zeros(n) if n else 0.0

    def reset(self) -> None:
        self._y = np.zeros(self._n) if self._n else 0.0

    def step(self, u, *_):
        # no clipping here: MuJoCo's ctrlrange clamps the motors, the hydraulics clamp
        # the pressure; the benchmark wants the cheapest possible stand-in
        self._y = u
        return u

    @property
    def output(self):
        return self._y


class ActuatorChain:
    """Motor and booster blocks (at ``sim.actuator_period_s``) plus the caliper
    hydraulics (applied whenever a block or the controller has updated).

    ``booster`` replaces the booster model with any object of the same interface
    (``reset()``, ``step(p_cmd_pa) -> p_pa``), e.g. a CAN booster of ``hil/``.
    """

    def __init__(self, car, timestep_s: float, booster=None, motor=None):
        p = car.params
        self.car = car
        self.model = car.model
        self.period_s = p.sim.actuator_period_s
        self.every = whole_steps(self.period_s, timestep_s, "sim.actuator_period_s",
                                 "physics steps")
        self.motor = motor or MotorBlock(p.motor, p.motor_dynamics, self.period_s, n=4)
        self.booster = booster or BoosterBlock(p.booster, self.period_s)
        b = p.brake
        self.ratio = np.array([1.0, 1.0, b.rear_pressure_ratio, b.rear_pressure_ratio])
        self.torque_per_pa = np.array([b.front.torque_per_pa] * 2 + [b.rear.torque_per_pa] * 2)
        self.p_max = p.booster.max_pressure_pa
        self.caliper = np.zeros(4)
        self.brake_torque = np.zeros(4)
        self.motor_torque_nm = np.zeros(4)
        self.booster_pressure_pa = 0.0
        self._p_cmd = 0.0
        self._spin = np.asarray(car.spin_dofs, dtype=np.int64)
        self._motor_act = car.motor_actuators
        self._frictionloss = self.model.dof_frictionloss
        self._motor_direct = bool(getattr(self.motor, "direct", False))
        self._booster_direct = bool(getattr(self.booster, "direct", False))
        self._ctrl = None

    def reset(self) -> None:
        self.motor.reset()
        self.booster.reset()
        self.caliper[:] = 0.0
        self.brake_torque[:] = 0.0
        self.motor_torque_nm[:] = 0.0
        self.booster_pressure_pa = 0.0
        self._frictionloss[self._spin] = 0.0

    def update_blocks(self, cmd, wheel_speed_rad_s, d) -> None:
        """One block period [t_k, t_k + T).

        A block's ``step(u_k)`` returns its output at t_k + T, so the output applied over
        this period is the one the previous step returned, y(t_k): a sample-and-hold of
        the block's exact response, which keeps the delays exact. Blocks marked
        ``direct`` (ideal actuators) apply their new output at once.
        """
        motor, booster = self.motor, self.booster
        self._p_cmd = cmd.booster_pressure_cmd_pa
        if self._motor_direct:
            self.motor_torque_nm[:] = motor.step(cmd.motor_torque_cmd_nm, wheel_speed_rad_s)
        else:
            self.motor_torque_nm[:] = motor.output
            motor.step(cmd.motor_torque_cmd_nm, wheel_speed_rad_s)
        if self._ctrl is None:
            self._ctrl = d.ctrl  # one view of MjData's buffer, kept for the run
        self._ctrl[self._motor_act] = self.motor_torque_nm
        if self._booster_direct:
            self.booster_pressure_pa = float(booster.step(self._p_cmd))
        else:
            self.booster_pressure_pa = float(booster.output)
            booster.step(self._p_cmd)

    def apply(self, cmd, act) -> None:
        """Caliper pressures -> brake torques -> MuJoCo; fill the recorder's vector."""
        _hydraulics(self._p_cmd, self.booster_pressure_pa, cmd.caliper_pressure_pa, self.ratio,
                    self.torque_per_pa, self.p_max, cmd.motor_torque_cmd_nm,
                    self.motor_torque_nm, self.caliper, self.brake_torque, self._frictionloss,
                    self._spin, act, _SLOTS)
