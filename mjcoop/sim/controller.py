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

import dataclasses
import importlib
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from mjcoop.errors import InputError
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams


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
    regen_power_limit_w : the battery's regenerative power limit per motor now (the BMS's
        signal; it may change during a run: the scenario's ``[battery]``).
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
    regen_power_limit_w: float = 0.0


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
    """What the ECU is calibrated with: the scenario's ``calibration`` (the nominal car
    unless the scenario says otherwise), never the plant's parameters; its rolling radius
    is the calibration car's static loaded radius."""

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

    @classmethod
    def from_options(cls, options: dict) -> Controller:
        """The controller with the tuning ``options`` (a scenario's ``[controller]`` keys,
        ``--controller-option``); a controller with options overrides this and refuses an
        unknown option or a bad value with :class:`InputError` naming it."""
        if options:
            raise InputError(f"controller.{next(iter(options))}: the {cls.name} controller "
                             f"has no options")
        return cls()

    def options(self) -> dict:
        """The tuning this instance runs with, for the summary (none here)."""
        return {}

    @classmethod
    def ablations(cls) -> dict[str, tuple[str, dict]]:
        """The controller's additions that can be switched off, for ``mjcoop table
        --ablation``: ``{name: (what it is, the options that switch it off)}`` (none
        here)."""
        return {}

    @classmethod
    def variants(cls) -> dict[str, tuple[str, dict]]:
        """Other forms of the controller that ``mjcoop table --ablation`` runs after the
        ablations: ``{name: (what it is, the options that select it)}`` (none here)."""
        return {}

    def reset(self, ctx: ControllerContext) -> None:
        """Called once before the run; keep ``ctx`` for calibration data."""
        self.ctx = ctx
        self.signals[:] = 0.0

    @abstractmethod
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        """Read ``sensors``, write ``cmd``; may update ``self.signals`` in place."""

    def native_step(self):
        """The compiled twin of :meth:`step`, for the loop's compiled tick: ``(address,
        context)`` of a ``@cfunc`` (the interface of :mod:`mjcoop.sim.native_step`), or
        None (the default: the loop calls :meth:`step` from Python). Asked once per run,
        after :meth:`reset`. A subclass that overrides :meth:`step` and not this runs its
        own step, in Python."""
        return None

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


class MotorFallback:
    """What the driver gets when the booster is not to be trusted
    (``Sensors.booster_fault``, raised by the CAN link of ``hil/``): the in-wheel motors
    brake the part of the driver's demand that the friction brakes do not deliver.

    Per wheel, at the wheel: ``T = s m a_d r - k p`` with ``a_d`` the demanded
    deceleration, ``s`` the wheel's share on the ideal braking curve at ``a_d`` (eq
    14-15 load transfer: front ``(l_r + h a_d / g) / 2 L``), ``k`` the caliper torque per
    pascal at the booster line's ratio and ``p`` the booster pressure sensor (what the
    friction brakes still get: the simulation's own booster model, or nothing once the
    booster is taken to release). The four are scaled so that they add up to no more
    than the total shortfall ``m a_d r - sum k p`` (a booster that still works leaves
    the motors idle), limited to ``min(N T_max, P_regen / w)`` (the motor's torque and
    its regenerative power at the wheel speed ``w``), and faded out from full at
    ``slip_start`` to nothing at ``slip_release`` (slip against the fastest wheel, whose
    speed may fall no faster than the accelerometer says plus ``ref_margin_mps2`` while
    the fallback lasts), so that the motors alone do not lock a wheel. With the booster
    gone the car decelerates at what the motors give: at 100 km/h about
    ``4 P / (m v)`` = 1.6 m/s^2 for this car, up to ``4 N T_max / (m r)`` = 5.7 m/s^2
    below 29 km/h, never more than the driver asks. Nothing is allocated per call.
    """

    slip_start = 0.08
    slip_release = 0.20
    ref_margin_mps2 = 1.0

    def __init__(self, ctx: ControllerContext, period_s: float):
        v = ctx.vehicle
        c, b, mo = v.chassis, v.brake, v.motor
        self.dt = float(period_s)
        self.mass_kg = c.mass_kg
        self.radius_m = float(ctx.rolling_radius_m)
        self.lr_over_2l = c.cg_to_rear_m / (2.0 * c.wheelbase_m)
        self.h_over_2l = c.cg_height_m / (2.0 * c.wheelbase_m)
        self.gear = mo.gear_ratio
        self.t_wheel_max_nm = mo.gear_ratio * mo.max_torque_nm
        self.regen_w = min(mo.max_power_w, mo.max_regen_power_w)
        self.k_front = b.front.torque_per_pa
        self.k_rear = b.rear.torque_per_pa * b.rear_pressure_ratio
        self.v_ref = 0.0
        self.t_last_s = -1.0

    def step(self, t_s: float, sensors: Sensors, motor_torque_cmd_nm: np.ndarray) -> None:
        """Write the four rotor torque commands (N m, < 0 brakes) for time ``t_s``."""
        w = sensors.wheel_speed_rad_s
        r = self.radius_m
        v_max = max(float(w[0]), float(w[1]), float(w[2]), float(w[3])) * r
        fall = (max(-float(sensors.accel_x_mps2), 0.0) + self.ref_margin_mps2) * self.dt
        v_ref = self.v_ref
        fresh = self.t_last_s < 0.0 or t_s - self.t_last_s > 1.5 * self.dt
        self.t_last_s = t_s
        self.v_ref = v_max if fresh or v_max > v_ref - fall else v_ref - fall
        a_d = float(sensors.demand_decel_mps2)
        if a_d <= 0.0:
            motor_torque_cmd_nm[:] = 0.0
            return
        front = self.lr_over_2l + self.h_over_2l * a_d / GRAVITY_MPS2
        front = min(max(front, 0.0), 0.5)
        t_demand = self.mass_kg * a_d * r
        p = max(float(sensors.booster_pressure_pa), 0.0)
        # the motors make up what the friction brakes miss in all, no more: per wheel
        # towards its share, scaled so that the four add up to the shortfall
        short = t_demand - 2.0 * (self.k_front + self.k_rear) * p
        t_f = max(front * t_demand - self.k_front * p, 0.0)
        t_r = max((0.5 - front) * t_demand - self.k_rear * p, 0.0)
        tot = 2.0 * (t_f + t_r)
        scale = 0.0 if short <= 0.0 or tot <= 0.0 else min(1.0, short / tot)
        den = max(self.v_ref, 0.5)
        span = self.slip_release - self.slip_start
        for i in range(4):
            t = (t_f if i < 2 else t_r) * scale
            wi = abs(float(w[i]))
            lim = self.t_wheel_max_nm
            if wi > 1e-3 and self.regen_w / wi < lim:
                lim = self.regen_w / wi
            t = min(t, lim)
            slip = (self.v_ref - wi * r) / den
            if slip > self.slip_start:
                t *= max(0.0, (self.slip_release - slip) / span)
            motor_torque_cmd_nm[i] = -t / self.gear


class NoController(Controller):
    """``none``: no ABS. The driver's pedal pressure goes to the booster and straight on
    to the calipers; the motors stay passive, so wheels lock where the road cannot take
    the demand. The no-ABS baseline. With ``booster_fault`` (hil) the motors brake what
    the booster does not (:class:`MotorFallback`)."""

    name = "none"
    period_s = 0.01

    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        self.motor_fallback = MotorFallback(ctx, self.period_s)

    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        cmd.caliper_pressure_pa[:] = np.nan
        if sensors.booster_fault:
            self.motor_fallback.step(t_s, sensors, cmd.motor_torque_cmd_nm)
        else:
            cmd.motor_torque_cmd_nm[:] = 0.0

    def native_step(self):
        return _none_native().address, _NO_CONTEXT


_NO_CONTEXT = np.zeros(1, dtype=np.int64)
_none_cfunc: list = [None]


def _none_step(sens, cmd, sig, ctx):  # pragma: no cover - compiled
    # the compiled path never has a booster fault (only a booster other than the
    # model's reports one, and such a run takes the Python path)
    cmd[0] = sens[13]  # K_BOOSTER <- S_PEDAL
    for i in range(4):
        cmd[1 + i] = np.nan  # K_CALIPER: the booster line
        cmd[5 + i] = 0.0  # K_MOTOR


def _none_native():
    if _none_cfunc[0] is None:
        from mjcoop.sim.native_step import compile_step  # lazy: numba only for a run
        _none_cfunc[0] = compile_step(_none_step)
    return _none_cfunc[0]


def g_to_mps2(g: float) -> float:
    return g * GRAVITY_MPS2


# -- controllers by name -------------------------------------------------------------
# The core names controllers by import path only, so that controllers/ depends on the core
# and never the reverse; a package of your own adds names with register_controller() or an
# entry point in the group "mjcoop.controllers" (looked up only for an unknown name: the
# scan of installed packages costs ~0.08 s).
_REGISTRY: dict[str, object] = {
    "abs": "controllers.abs:AbsController",
    "coop": "controllers.coop:CoopController",
    "fmu": "controllers.fmu:FmuController",
}
ENTRY_POINT_GROUP = "mjcoop.controllers"


def register_controller(name: str, factory) -> None:
    """Make ``make_controller(name)`` return ``factory()``; ``factory`` is a callable or a
    ``"module:attribute"`` string (imported when first used)."""
    if not isinstance(name, str) or not name or name == "none" or name.lower().endswith(".fmu"):
        raise InputError(f"controller: cannot register the name {name!r}")
    _REGISTRY[name] = factory


def controller_names() -> list[str]:
    """The names ``make_controller`` knows without scanning entry points."""
    return ["none", *sorted(k for k in _REGISTRY if k != "fmu")]


def _resolve(name: str, target):
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise InputError(f"controller: {name!r} is not available in this installation "
                         f"({exc})") from None


def make_controller(name: str, options: dict | None = None) -> Controller:
    """The controller called ``name``: ``none``, a registered name (``abs``, ``coop``, ...),
    an installed entry point, or an FMI co-simulation ``.fmu`` file; with ``options``, its
    tuning (:meth:`Controller.from_options`)."""
    options = dict(options or {})
    if name == "none":
        return NoController.from_options(options)
    if name.lower().endswith(".fmu"):
        if options:
            raise InputError(f"controller.{next(iter(options))}: an FMU controller takes no "
                             f"options (its parameters are the FMU's)")
        return _resolve("fmu", _REGISTRY["fmu"])(name)
    target = _REGISTRY.get(name)
    if target is None:
        from importlib.metadata import entry_points  # lazy: only for a name not built in

        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not found:
            raise InputError(f"controller: unknown {name!r}; allowed: "
                             f"{', '.join(controller_names())}, or a .fmu file")
        target = found[0].value
    factory = _resolve(name, target)
    if isinstance(factory, type) and issubclass(factory, Controller):
        return factory.from_options(options)
    if options:  # a plain factory function: options as keywords
        try:
            return factory(**options)
        except TypeError as exc:
            raise InputError(f"controller: {name} refuses the options "
                             f"{', '.join(options)} ({exc})") from None
    return factory()


def dataclass_options(cls, options: dict, where: str):
    """``cls`` (a dataclass of tuning numbers) with ``options`` over its defaults, each
    checked against the default's type: a bool for a bool, a finite number for a number,
    a string for a string; an unknown key or a bad value is :class:`InputError` naming
    ``where.KEY`` and what is allowed."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    default = cls()
    changes = {}
    for key, value in options.items():
        if key not in fields:
            raise InputError(f"{where}.{key}: unknown option; allowed: {', '.join(sorted(fields))}")
        ref = getattr(default, key)
        if isinstance(ref, bool):
            ok = isinstance(value, bool)
            kind = "true or false"
        elif isinstance(ref, (int, float)):
            ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                  and math.isfinite(value))
            kind = "a finite number"
            if ok and isinstance(ref, float):
                value = float(value)
        elif isinstance(ref, str):
            ok = isinstance(value, str)
            kind = "a string"
        else:
            ok, kind = True, ""
        if not ok:
            raise InputError(f"{where}.{key}: must be {kind}, got {value!r}")
        changes[key] = value
    return dataclasses.replace(default, **changes)


def changed_fields(obj) -> dict:
    """The fields of a dataclass instance that differ from its class's defaults."""
    default = type(obj)()
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
            if getattr(obj, f.name) != getattr(default, f.name)}
