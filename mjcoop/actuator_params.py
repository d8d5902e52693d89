"""Parameters of the actuator blocks (issue 3): in-wheel drivetrain and electric booster.

Placeholder values; the actuator work refines them. Imported into
``mjcoop.params.VehicleParams`` so that all parameters live behind one object.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DrivetrainParams:
    """Bond-graph parameters of the in-wheel mechanical system (eq 2-4)."""

    rotor_damping_nms: float = 0.001
    axle_stiffness_nm_rad: float = 20000.0
    axle_damping_nms: float = 5.0
    tire_torsional_stiffness_nm_rad: float = 30000.0
    tire_torsional_damping_nms: float = 20.0


@dataclass(frozen=True)
class BoosterParams:
    """Electric booster: pressure command -> output pressure."""

    bandwidth_rad_s: float = 22.6
    max_pressure_pa: float = 160e5
    rate_limit_pa_s: float = 1.0e8
    dead_time_s: float = 0.005
    time_constant_motor_s: float = 0.01
