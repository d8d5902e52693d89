"""The controller interface of the step loop, and the ``none`` controller.

A controller is a discrete block with its own period (an integer number of physics
steps, checked by the loop). Every period the loop hands it a :class:`Sensors` snapshot
holding only what a car measures, and a :class:`Commands` object to fill in. Simulator
truth (road mu, vehicle speed, tyre forces) is never passed; a controller that wants the
vehicle speed must estimate it from the wheels and the accelerometer.

Controllers publish their internal signals (mu estimate, torque limit, ABS phase, ...) in
``signals``, a flat float vector with a fixed layout declared in ``signal_layout``; the
loop copies it once per controller period into a preallocated buffer, so adding a signal
costs nothing per physics step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from .params import GRAVITY_MPS2, VehicleParams


@dataclass
class Sensors:
    """What the car's sensors report, refreshed every controller period.

    Attributes
    ----------
    wheel_speed_rad_s : (4,) wheel-speed sensors, fl fr rl rr.
    motor_torque_nm : (4,) motor torque at the rotor from the inverters' current sensing.
    booster_pressure_pa : booster (master cylinder) pressure sensor.
    accel_x_mps2 : longitudinal accelerometer, chassis frame, < 0 when braking.
    yaw_rate_rad_s : yaw-rate gyro.
    steer_angle_rad : steering-wheel angle sensor, referred to the road wheels.
    demand_decel_mps2 : the driver's demanded deceleration (pedal travel / force
        sensor, calibrated in m/s^2), 0 when the pedal is released.
    pedal_pressure_pa : the pressure the driver's pedal asks of the booster.
    booster_fault : the booster reports a fault or has gone silent (over CAN, hil/); a
        controller may then fall back to motor-only braking.
    """

    wheel_speed_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(4))
    motor_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(4))
    booster_pressure_pa: float = 0.0
    accel_x_mps2: float = 0.0
    yaw_rate_rad_s: float = 0.0
    steer_angle_rad: float = 0.0
    demand_decel_mps2: float = 0.0
    pedal_pressure_pa: float = 0.0
    booster_fault: bool = False


@dataclass
class Commands:
    """What a controller asks of the actuators, held until its next period.

    Attributes
    ----------
    booster_pressure_cmd_pa : pressure command to the electric booster.
    caliper_pressure_pa : (4,) caliper pressures for a controller that models its own
        hydraulic modulator (the ABS); NaN means "the booster line pressure", which the
        loop feeds front and rear at the booster brake line's fixed ratio.
    motor_torque_cmd_nm : (4,) torque command at the rotor, < 0 brakes.
    """

    booster_pressure_cmd_pa: float = 0.0
    caliper_pressure_pa: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    motor_torque_cmd_nm: np.ndarray = field(default_factory=lambda: np.zeros(4))


@dataclass(frozen=True)
class ControllerContext:
    """What the ECU is calibrated with: nominal vehicle data, not the simulator's truth."""

    vehicle: VehicleParams
    rolling_radius_m: float
    physics_timestep_s: float


class Controller(ABC):
    """Base class of braking controllers.

    Subclasses set ``name``, ``period_s`` and ``signal_layout`` (a tuple of
    ``(name, unit, size)`` with size 1 or 4), and implement :meth:`reset` and
    :meth:`step`. ``signals`` is allocated by :meth:`reset` in the base class.
    """

    name: str = "controller"
    period_s: float = 0.001
    signal_layout: tuple[tuple[str, str, int], ...] = ()

    def __init__(self) -> None:
        self.signals = np.zeros(sum(n for _, _, n in self.signal_layout))

    def reset(self, ctx: ControllerContext) -> None:
        """Called once before the run; keep ``ctx`` for calibration data."""
        self.ctx = ctx
        self.signals[:] = 0.0

    @abstractmethod
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        """Read ``sensors``, write ``cmd``; may update ``self.signals`` in place."""

    def signal_slices(self) -> dict[str, tuple[slice, str, int]]:
        out, i = {}, 0
        for name, unit, n in self.signal_layout:
            out[name] = (slice(i, i + n), unit, n)
            i += n
        return out


def pedal_pressure_pa(demand_decel_mps2: float, vehicle: VehicleParams, rolling_radius_m: float) -> float:
    """Pressure the driver's pedal requests for a deceleration, through the car's brake
    gain (all four calipers at the booster brake line's ratio, no load transfer):
    ``P = m a r / (2 T_f' + 2 k_r T_r')`` with ``T'`` the torque per pascal of eq 6."""
    b = vehicle.brake
    gain = 2.0 * b.front.torque_per_pa + 2.0 * b.rear_pressure_ratio * b.rear.torque_per_pa
    p = vehicle.chassis.mass_kg * demand_decel_mps2 * rolling_radius_m / gain
    return min(max(p, 0.0), vehicle.booster.max_pressure_pa)


class NoController(Controller):
    """``none``: no ABS. The driver's pedal pressure goes to the booster and straight on
    to the calipers; the motors stay passive, so wheels lock where the road cannot take
    the demand. The no-ABS baseline."""

    name = "none"
    period_s = 0.01

    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        cmd.caliper_pressure_pa[:] = np.nan
        cmd.motor_torque_cmd_nm[:] = 0.0


def g_to_mps2(g: float) -> float:
    return g * GRAVITY_MPS2
