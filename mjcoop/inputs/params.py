"""Vehicle parameters: the one place where every number of the car lives.

The paper's Table 1 (vehicle specification) is empty in the converted text, so mjcoop
uses a plausible compact four-wheel in-wheel-motor EV built around the paper's
16 kW / 125 Nm in-wheel motors with a reduction gear. The README's parameter table
gives the basis of each value. ``models/vehicle.xml`` carries the same nominal values so
that it opens on its own in MuJoCo's viewer; ``mjcoop.plant.model`` applies these dataclasses
onto it through ``mujoco.MjSpec`` and a test checks that the two agree.

All values are SI (kg, m, s, N, Pa, rad). Instances are frozen; use
:func:`dataclasses.replace` or :func:`override` to vary them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from mjcoop.errors import InputError, Range, non_negative, positive
from mjcoop.inputs.actuator_params import (
    RANGES,
    BoosterParams,
    DrivetrainParams,
    MotorDynamicsParams,
)
from mjcoop.inputs.actuator_params import check_fields as _check_leaves

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class ChassisParams:
    """Mass and geometry of the whole car (sprung plus four unsprung corners)."""

    mass_kg: float = 1400.0
    """Total vehicle mass with driver: compact EV, 4 in-wheel motors add ~80 kg unsprung."""
    unsprung_mass_kg: float = 40.0
    """Per corner: wheel, tyre, hub, disc, caliper and ~20 kg in-wheel motor with gear."""
    wheelbase_m: float = 2.55
    cg_to_front_m: float = 1.12
    """L_f, centre of mass to front axle (56 % of the static load on the front axle)."""
    cg_height_m: float = 0.55
    """h_g of the whole car above the road, used by eq 14-15."""
    track_m: float = 1.50
    yaw_inertia_kgm2: float = 2100.0
    """Sprung-mass yaw inertia, ~ m (a b) as for compact cars."""
    pitch_inertia_kgm2: float = 1900.0
    roll_inertia_kgm2: float = 450.0
    drag_coefficient: float = 0.30
    frontal_area_m2: float = 2.2
    air_density_kgm3: float = 1.2

    @property
    def cg_to_rear_m(self) -> float:
        """L_r, centre of mass to rear axle."""
        return self.wheelbase_m - self.cg_to_front_m

    @property
    def sprung_mass_kg(self) -> float:
        return self.mass_kg - 4.0 * self.unsprung_mass_kg


@dataclass(frozen=True)
class SuspensionParams:
    """Per-corner vertical suspension (a slide joint with a linear spring and damper)."""

    front_stiffness_npm: float = 24000.0
    """~1.3 Hz ride frequency of the ~350 kg front sprung corner."""
    rear_stiffness_npm: float = 24000.0
    """~1.5 Hz ride frequency of the ~270 kg rear sprung corner."""
    front_damping_nspm: float = 1800.0
    """About 0.3 of critical damping."""
    rear_damping_nspm: float = 1600.0
    travel_m: float = 0.10
    """Bump and rebound stop, each way from the static position."""


@dataclass(frozen=True)
class TireParams:
    """Tyre geometry and the parts of the tyre model that are not the mu-slip curve."""

    radius_m: float = 0.31
    """Unloaded radius, 195/65 R15 (0.316 m) rounded."""
    vertical_stiffness_npm: float = 250000.0
    vertical_damping_nspm: float = 400.0
    wheel_inertia_kgm2: float = 0.9
    """Spin inertia of rim, tyre, hub and disc (without the motor rotor, see MotorParams)."""
    relaxation_length_m: float = 0.25
    """Longitudinal and lateral relaxation length sigma of the transient-slip model."""
    cornering_stiffness_per_load: float = 16.0
    """Lateral slip stiffness per unit load, C_alpha / F_z (1/rad); ~60 kN/rad at 3.7 kN."""
    carcass_damping_nspm: float = 4000.0
    """Longitudinal damping of the carcass, in parallel with its spring (slip stiffness /
    relaxation length): 0.65-1.2 of critical for the wheel spinning on that spring."""
    rolling_resistance: float = 0.010
    """Rolling resistance coefficient f_r (rolling resistance force = f_r F_z)."""


@dataclass(frozen=True)
class BrakeAxleParams:
    """Caliper of one axle for eq 6: T_fb = 2 mu_disk P A_cyl r_eff."""

    mu_disk: float
    cylinder_area_m2: float
    effective_radius_m: float

    @property
    def torque_per_pa(self) -> float:
        return 2.0 * self.mu_disk * self.cylinder_area_m2 * self.effective_radius_m


@dataclass(frozen=True)
class BrakeParams:
    """Friction brakes. One booster pressure feeds both axles; the rear sees
    ``rear_pressure_ratio`` times the front pressure (the booster brake line, Fig 13).
    The pressure ceiling is the booster's (``BoosterParams.max_pressure_pa``)."""

    front: BrakeAxleParams = field(
        default_factory=lambda: BrakeAxleParams(0.40, math.pi * 0.057**2 / 4.0, 0.115)
    )
    """57 mm piston, 0.115 m effective radius: 23.5 Nm/bar, typical for a 1.4 t car."""
    rear: BrakeAxleParams = field(
        default_factory=lambda: BrakeAxleParams(0.40, math.pi * 0.038**2 / 4.0, 0.105)
    )
    """38 mm piston, 0.105 m effective radius: 9.5 Nm/bar."""
    rear_pressure_ratio: float = 1.0


@dataclass(frozen=True)
class MotorParams:
    """In-wheel motor with reduction gear (paper 2.1: 16 kW, 125 Nm)."""

    max_torque_nm: float = 125.0
    """At the rotor."""
    max_power_w: float = 16000.0
    gear_ratio: float = 5.0
    """N, rotor turns per wheel turn: 625 Nm at the wheel."""
    rotor_inertia_kgm2: float = 0.012
    """Reflected to the wheel as N^2 J_m = 0.30 kg m^2 (a joint armature)."""
    max_regen_power_w: float = 16000.0
    """Battery-side limit on recuperated power per motor; lower it for a full battery."""


@dataclass(frozen=True)
class SteeringParams:
    """Steering gear between the hand-wheel and the front road wheels (both wheels turn
    by the same angle, no Ackermann, no compliance): road-wheel angle = hand-wheel angle
    / ``ratio``."""

    ratio: float = 15.0
    """Overall steering ratio, hand-wheel angle per road-wheel angle: compact cars have
    14-17 (15 at a 34 deg lock is 2.9 hand-wheel turns lock to lock)."""
    max_road_wheel_angle_rad: float = 0.6
    """The steering lock, road-wheel angle (34 deg; 516 deg at the hand-wheel with the
    default ratio). At most the model's steering-joint range and servo range (0.6 rad,
    models/vehicle.xml)."""


@dataclass(frozen=True)
class SimParams:
    """Integration settings."""

    timestep_s: float = 0.001
    """Default physics rate 1 kHz: the tyre's transient-slip mode (~160 rad/s) needs
    omega dt < 0.3 for accuracy; halving it changes stopping distances by < 1 %."""
    actuator_period_s: float = 0.005
    """Period of the motor and booster blocks (200 Hz, exact ZOH discretisation at this
    rate). Must divide the motor delay (10 ms) and the booster dead time (5 ms)."""


@dataclass(frozen=True)
class VehicleParams:
    """Everything that defines the car."""

    chassis: ChassisParams = field(default_factory=ChassisParams)
    suspension: SuspensionParams = field(default_factory=SuspensionParams)
    tire: TireParams = field(default_factory=TireParams)
    brake: BrakeParams = field(default_factory=BrakeParams)
    motor: MotorParams = field(default_factory=MotorParams)
    motor_dynamics: MotorDynamicsParams = field(default_factory=MotorDynamicsParams)
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams)
    booster: BoosterParams = field(default_factory=BoosterParams)
    steering: SteeringParams = field(default_factory=SteeringParams)
    sim: SimParams = field(default_factory=SimParams)

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first parameter that makes no sense."""
        for section in dataclasses.fields(self):
            _validate_ranges(getattr(self, section.name), section.name)
        c = self.chassis
        if not 0.0 < c.cg_to_front_m < c.wheelbase_m:
            raise InputError(
                f"chassis.cg_to_front_m: must lie strictly between 0 and wheelbase_m "
                f"({c.wheelbase_m} m), got {c.cg_to_front_m}"
            )
        if c.sprung_mass_kg <= 0.0:
            raise InputError("chassis.unsprung_mass_kg: four corners must weigh less than mass_kg")


RANGES.update({
    ChassisParams: {
        "mass_kg": Range(200.0, 20000.0, "kg"),
        "unsprung_mass_kg": Range(20.0, 1000.0, "kg", lo_open=True),  # > the rotating 20 kg
        "wheelbase_m": Range(0.5, 10.0, "m"),
        "cg_to_front_m": positive(10.0, "m"),
        "cg_height_m": Range(0.05, 3.0, "m"),
        "track_m": Range(0.3, 5.0, "m"),
        "yaw_inertia_kgm2": Range(1.0, 1e6, "kg m^2"),
        "pitch_inertia_kgm2": Range(1.0, 1e6, "kg m^2"),
        "roll_inertia_kgm2": Range(1.0, 1e6, "kg m^2"),
        "drag_coefficient": non_negative(3.0),
        "frontal_area_m2": Range(0.1, 20.0, "m^2"),
        "air_density_kgm3": positive(5.0, "kg/m^3"),
    },
    SuspensionParams: {
        "front_stiffness_npm": Range(1e3, 1e7, "N/m"),
        "rear_stiffness_npm": Range(1e3, 1e7, "N/m"),
        "front_damping_nspm": non_negative(1e6, "N s/m"),
        "rear_damping_nspm": non_negative(1e6, "N s/m"),
        "travel_m": Range(0.01, 1.0, "m"),
    },
    TireParams: {
        "radius_m": Range(0.1, 1.5, "m"),
        "vertical_stiffness_npm": Range(1e4, 1e8, "N/m"),
        "vertical_damping_nspm": non_negative(1e6, "N s/m"),
        "wheel_inertia_kgm2": Range(0.01, 100.0, "kg m^2"),
        "relaxation_length_m": Range(0.01, 5.0, "m"),
        "cornering_stiffness_per_load": positive(100.0, "/rad"),
        "carcass_damping_nspm": non_negative(1e6, "N s/m"),
        "rolling_resistance": non_negative(0.5),
    },
    BrakeAxleParams: {
        "mu_disk": positive(1.0),
        "cylinder_area_m2": positive(0.05, "m^2"),
        "effective_radius_m": positive(1.0, "m"),
    },
    BrakeParams: {
        "rear_pressure_ratio": non_negative(2.0),
    },
    MotorParams: {
        "max_torque_nm": positive(1e4, "N m"),
        "max_power_w": positive(1e6, "W"),
        "gear_ratio": Range(0.1, 100.0),
        "rotor_inertia_kgm2": positive(10.0, "kg m^2"),
        "max_regen_power_w": non_negative(1e6, "W"),
    },
    SteeringParams: {
        "ratio": Range(1.0, 50.0),
        "max_road_wheel_angle_rad": positive(0.6, "rad"),  # the model's steer joint range
    },
    SimParams: {
        "timestep_s": Range(1e-4, 0.005, "s"),
        "actuator_period_s": Range(1e-4, 0.1, "s"),
    },
})


def _validate_ranges(obj: Any, path: str) -> None:
    """Every number inside its range, through nested sections; the check itself is the
    actuator parameters' one."""
    leaves = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            _validate_ranges(value, f"{path}.{f.name}")
        else:
            leaves.append(f.name)
    if leaves:
        _check_leaves(obj, path, leaves)


def override(params: VehicleParams, changes: dict[str, Any], where: str = "vehicle") -> VehicleParams:
    """Return ``params`` with nested ``changes`` applied, e.g.
    ``{"chassis": {"mass_kg": 1500}, "brake": {"front": {"mu_disk": 0.35}}}``.

    Unknown keys raise :class:`InputError` naming the key and the allowed ones.
    """
    return _override(params, changes, where)


def _override(obj: Any, changes: dict[str, Any], path: str) -> Any:
    if not isinstance(changes, dict):
        raise InputError(f"{path}: must be a table of parameters, got {changes!r}")
    names = {f.name: f for f in dataclasses.fields(obj)}
    updates: dict[str, Any] = {}
    for key, value in changes.items():
        if key not in names:
            allowed = ", ".join(sorted(names))
            raise InputError(f"{path}.{key}: unknown parameter; allowed: {allowed}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            updates[key] = _override(current, value, f"{path}.{key}")
        else:
            updates[key] = RANGES[type(obj)][key].check(f"{path}.{key}", value)
    return dataclasses.replace(obj, **updates)
