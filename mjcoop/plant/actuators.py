"""Continuous-time actuator models built with python-control (paper 2.1-2.2).

- :func:`motor_model`: eq 1, ``G_motor = exp(-tau_d s) / (tau s + 1)``.
- :func:`mech_model`: eq 2-4, the bond-graph state model of the in-wheel drivetrain
  (states h_m, theta_a, h_w, theta_t, h_v; derivation in ``docs/actuators.md``).
- :func:`in_wheel_model`: eq 5, ``G_in-wheel = G_motor G_mech``.
- :func:`booster_model`: electric booster, second order times a dead time.

python-control is imported inside the functions that build its systems (start-up time:
about a second with the scipy.signal, scipy.stats and matplotlib it pulls in); the
blocks of :mod:`mjcoop.plant.actuator_blocks` use the plain matrices of
:func:`mech_matrices` and :func:`booster_matrices` and never import it.

Pure delays are not approximated. Each model is a :class:`DelayedLTI`: a rational
python-control system plus a delay applied exactly, as ``exp(-j w T)`` in
:meth:`DelayedLTI.frequency_response` and as a whole-sample shift in the blocks of
:mod:`mjcoop.plant.actuator_blocks`.

Output convention of ``G_mech``: with ``normalised=True`` (the default, used for the
Bode analysis) the output is the tyre torque ``T_w = K_t theta_t`` divided by its
rigid-drivetrain value ``N kappa T_m``, ``kappa = J_v / (N^2 J_m + J_w + J_v)``, so
that the low-frequency gain is exactly 1 (0 dB) and "+3 dB" means 3 dB above what a
rigid drivetrain passes. With ``normalised=False`` the output is ``T_w`` in N m at the
wheel for ``T_m`` in N m at the rotor (low-frequency gain ``N kappa`` = 4.83).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mjcoop.errors import InputError
from mjcoop.inputs.actuator_params import (
    BoosterParams,
    DrivetrainParams,
    MotorDynamicsParams,
    check_fields,
)
from mjcoop.inputs.params import ChassisParams, MotorParams, TireParams

if TYPE_CHECKING:  # python-control is imported where it is used (start-up time)
    import control


@dataclass(frozen=True)
class DelayedLTI:
    """A rational python-control system followed by a pure delay ``exp(-delay_s s)``."""

    system: control.LTI
    delay_s: float = 0.0
    name: str = ""

    def frequency_response(self, omega_rad_s) -> np.ndarray:
        """Complex response at ``omega_rad_s`` (array), delay included exactly."""
        import control

        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        resp = control.frequency_response(self.system, w)
        g = np.asarray(resp.complex).reshape(w.shape)
        if self.delay_s:
            g = g * np.exp(-1j * w * self.delay_s)
        return g

    def magnitude(self, omega_rad_s) -> np.ndarray:
        return np.abs(self.frequency_response(omega_rad_s))

    def phase_deg(self, omega_rad_s) -> np.ndarray:
        """Unwrapped phase in degrees (continuous along an increasing frequency grid)."""
        return np.degrees(np.unwrap(np.angle(self.frequency_response(omega_rad_s))))

    def __mul__(self, other: DelayedLTI) -> DelayedLTI:
        """Series connection ``self * other`` (delays add)."""
        import control

        return DelayedLTI(
            control.series(other.system, self.system),
            self.delay_s + other.delay_s,
            f"{self.name}*{other.name}",
        )


def validate_motor_params(motor: MotorParams, where: str = "motor") -> None:
    """The parameters' ranges (mjcoop.inputs.params: the one check)."""
    check_fields(motor, where)


def _positive(value, name: str) -> None:
    if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0.0):
        raise InputError(f"{name}: must be a finite number > 0, got {value!r}")


def motor_model(dyn: MotorDynamicsParams | None = None) -> DelayedLTI:
    """Eq 1: ``T_m / T_cmd = exp(-tau_d s) / (tau s + 1)``."""
    import control

    dyn = dyn or MotorDynamicsParams()
    dyn.validate()
    sys = control.tf([1.0], [dyn.time_constant_s, 1.0], inputs="T_cmd", outputs="T_m",
                     name="G_motor")
    return DelayedLTI(sys, float(dyn.delay_s), "G_motor")


def vehicle_inertia_kgm2(chassis: ChassisParams | None = None,
                         tire: TireParams | None = None) -> float:
    """J_v: the car's mass reflected to one wheel, ``m r^2 / 4``."""
    chassis = chassis or ChassisParams()
    tire = tire or TireParams()
    _positive(chassis.mass_kg, "chassis.mass_kg")
    _positive(tire.radius_m, "tire.radius_m")
    return chassis.mass_kg * tire.radius_m**2 / 4.0


def rigid_torque_ratio(motor: MotorParams | None = None, tire: TireParams | None = None,
                       chassis: ChassisParams | None = None) -> float:
    """``N kappa``: the tyre torque per rotor torque of a rigid drivetrain,
    ``kappa = J_v / (N^2 J_m + J_w + J_v)`` (the share of the torque that accelerates
    the car rather than the rotor and the wheel)."""
    motor = motor or MotorParams()
    tire = tire or TireParams()
    n = motor.gear_ratio
    jv = vehicle_inertia_kgm2(chassis, tire)
    return n * jv / (n * n * motor.rotor_inertia_kgm2 + tire.wheel_inertia_kgm2 + jv)


def mech_matrices(drivetrain: DrivetrainParams | None = None,
                  motor: MotorParams | None = None,
                  tire: TireParams | None = None,
                  chassis: ChassisParams | None = None,
                  *,
                  normalised: bool = False):
    """``(A, B, C)`` of eq 2-3, state order ``[h_m, theta_a, h_w, theta_t, h_v]``,
    inputs ``[T_m, T_L]``, output ``T_w = K_t theta_t`` (``normalised=True``: divided
    by ``N kappa``, see the module docstring). See ``docs/actuators.md`` for the bond
    graph."""
    drivetrain = drivetrain or DrivetrainParams()
    motor = motor or MotorParams()
    tire = tire or TireParams()
    drivetrain.validate()
    validate_motor_params(motor)
    _positive(tire.wheel_inertia_kgm2, "tire.wheel_inertia_kgm2")
    jm, n = motor.rotor_inertia_kgm2, motor.gear_ratio
    jw = tire.wheel_inertia_kgm2
    jv = vehicle_inertia_kgm2(chassis, tire)
    bm = drivetrain.rotor_damping_nms
    ka, ba = drivetrain.axle_stiffness_nm_rad, drivetrain.axle_damping_nms
    kt, bt = drivetrain.tire_torsional_stiffness_nm_rad, drivetrain.tire_torsional_damping_nms
    a = np.array(
        [
            [-(bm + ba / n**2) / jm, -ka / n, ba / (n * jw), 0.0, 0.0],
            [1.0 / (n * jm), 0.0, -1.0 / jw, 0.0, 0.0],
            [ba / (n * jm), ka, -(ba + bt) / jw, -kt, bt / jv],
            [0.0, 0.0, 1.0 / jw, 0.0, -1.0 / jv],
            [0.0, 0.0, bt / jw, kt, -bt / jv],
        ]
    )
    b = np.array(
        [
            [1.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, -1.0],
        ]
    )
    c = np.array([[0.0, 0.0, 0.0, kt, 0.0]])
    if normalised:
        c = c / rigid_torque_ratio(motor, tire, chassis)
    return a, b, c


def mech_model(drivetrain: DrivetrainParams | None = None,
               motor: MotorParams | None = None,
               tire: TireParams | None = None,
               chassis: ChassisParams | None = None,
               *,
               normalised: bool = True,
               with_load: bool = False) -> control.StateSpace:
    """Eq 2-4 as a python-control ``StateSpace``.

    ``normalised=True``: output ``T_w / (N kappa T_m)``-scaled so the low-frequency gain
    is 1 (see the module docstring); ``False``: ``T_w`` in N m at the wheel.
    ``with_load=True`` adds the second input T_L (N m, resisting, on h_v).
    """
    import control

    a, b, c = mech_matrices(drivetrain, motor, tire, chassis, normalised=normalised)
    if not with_load:
        b = b[:, :1]
    inputs = ["T_m", "T_L"][: b.shape[1]]
    return control.ss(a, b, c, np.zeros((1, b.shape[1])),
                      states=["h_m", "theta_a", "h_w", "theta_t", "h_v"],
                      inputs=inputs, outputs="T_w", name="G_mech")


def in_wheel_model(dyn: MotorDynamicsParams | None = None,
                   drivetrain: DrivetrainParams | None = None,
                   motor: MotorParams | None = None,
                   tire: TireParams | None = None,
                   chassis: ChassisParams | None = None,
                   *,
                   normalised: bool = True) -> DelayedLTI:
    """Eq 5: ``G_in-wheel = G_motor G_mech`` (T_cmd -> T_w), built with
    ``control.interconnect`` from the two systems; the motor delay is kept exact."""
    import control

    g_motor = motor_model(dyn)
    g_mech = mech_model(drivetrain, motor, tire, chassis, normalised=normalised)
    motor_ss = control.tf2ss(g_motor.system, inputs="T_cmd", outputs="T_m", name="motor")
    sys = control.interconnect(
        [motor_ss, g_mech], inplist=["T_cmd"], outlist=["T_w"], inputs="T_cmd",
        outputs="T_w", name="G_in_wheel"
    )
    return DelayedLTI(sys, g_motor.delay_s, "G_in_wheel")


def booster_model(booster: BoosterParams | None = None) -> DelayedLTI:
    """``P_out / P_cmd = exp(-T_d s) w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)``."""
    import control

    booster = booster or BoosterParams()
    booster.validate()
    wn, z = booster.natural_frequency_rad_s, booster.damping_ratio
    sys = control.tf([wn * wn], [1.0, 2.0 * z * wn, wn * wn], inputs="P_cmd",
                     outputs="P_out", name="G_booster")
    return DelayedLTI(sys, float(booster.dead_time_s), "G_booster")


def booster_matrices(booster: BoosterParams | None = None):
    """``(A, B, C)`` of the booster's rational part in physical coordinates
    ``x = [P, dP/dt]`` (the time-domain block's, where the rate limit acts on dP/dt)."""
    booster = booster or BoosterParams()
    booster.validate()
    wn, z = booster.natural_frequency_rad_s, booster.damping_ratio
    return (np.array([[0.0, 1.0], [-wn * wn, -2.0 * z * wn]]), np.array([[0.0], [wn * wn]]),
            np.array([[1.0, 0.0]]))


def booster_state_space(booster: BoosterParams | None = None) -> control.StateSpace:
    """:func:`booster_matrices` as a python-control ``StateSpace``."""
    import control

    a, b, c = booster_matrices(booster)
    return control.ss(a, b, c, [[0.0]], states=["P", "dP"], inputs="P_cmd",
                      outputs="P_out", name="G_booster_ss")


def models(params=None) -> dict[str, DelayedLTI]:
    """The three models of Fig 4-8 from a ``VehicleParams``-like object (or defaults).

    Reads ``params.motor``, ``params.tire``, ``params.chassis`` and, where present,
    ``params.motor_dynamics``, ``params.drivetrain`` and ``params.booster``.
    """
    motor = getattr(params, "motor", None) or MotorParams()
    tire = getattr(params, "tire", None) or TireParams()
    chassis = getattr(params, "chassis", None) or ChassisParams()
    dyn = getattr(params, "motor_dynamics", None) or MotorDynamicsParams()
    drivetrain = getattr(params, "drivetrain", None) or DrivetrainParams()
    booster = getattr(params, "booster", None) or BoosterParams()
    return {
        "motor": motor_model(dyn),
        "in_wheel": in_wheel_model(dyn, drivetrain, motor, tire, chassis),
        "booster": booster_model(booster),
    }
