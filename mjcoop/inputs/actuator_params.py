"""Parameters of the actuator models and blocks (issue 3): in-wheel motor torque
dynamics, in-wheel mechanical drivetrain and electric booster.

The paper (Ko, Song & Kim, sections 2.1-2.2) gives only the motor's time constant and
delay (eq 1), the two resonances of the in-wheel system (88.2 and 1,530 rad/s), the
+3 dB point near 60 rad/s (Fig 5) and the booster bandwidth (22.6 rad/s, Fig 8). The
remaining values are ours; each docstring says how it was chosen. ``docs/actuators.md``
has the derivation. The inertias J_m, J_w, the gear ratio N and the vehicle mass behind
J_v are not repeated here: they come from :mod:`mjcoop.inputs.params` (``MotorParams``,
``TireParams``, ``ChassisParams``).

All values are SI (s, rad, N m, Pa). Instances are frozen. :meth:`validate` raises
:class:`~mjcoop.errors.InputError` naming the first meaningless field; the blocks and
models call it. ``where`` is the prefix used in messages (the attribute name under
``VehicleParams``: ``motor_dynamics``, ``drivetrain``, ``booster``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mjcoop.errors import Range, non_negative, positive


def check_fields(obj, where: str, names: list[str] | None = None) -> None:
    """The one check of a parameter dataclass's numeric fields (``names``, default all):
    each must satisfy its :class:`~mjcoop.errors.Range` in :data:`RANGES` (shared with
    mjcoop.inputs.params, whose sections register theirs there too)."""
    ranges = RANGES[type(obj)]
    for field_name in names if names is not None else [f.name for f in dataclasses.fields(obj)]:
        ranges[field_name].check(f"{where}.{field_name}", getattr(obj, field_name))


RANGES: dict[type, dict[str, Range]] = {}
"""dataclass -> field -> allowed values. Lower bounds are physical (> 0, or >= 0 where
the docstring says "may be 0"); upper bounds are generous multiples of any car's value,
there to refuse nonsense (1e308, 2^63) before it reaches a matrix exponential or a
buffer size. The README's parameter table states them."""


@dataclass(frozen=True)
class MotorDynamicsParams:
    """Torque dynamics of the in-wheel motor, eq 1: ``exp(-tau_d s) / (tau s + 1)``."""

    time_constant_s: float = 0.01
    """tau, paper 2.1.1 (validated there against motor tests, Fig 2). Gives the 100 rad/s
    (-3 dB) bandwidth quoted in 2.1.3."""
    delay_s: float = 0.01
    """tau_d, paper 2.1.1. Pure delay: exact phase exp(-j w tau_d) in the frequency
    domain, an exact sample buffer in the time domain (so it must be a whole number of
    block periods). May be 0."""

    def validate(self, where: str = "motor_dynamics") -> None:
        check_fields(self, where)


@dataclass(frozen=True)
class DrivetrainParams:
    """Bond-graph parameters of the in-wheel mechanical system (eq 2-4) that
    ``mjcoop.inputs.params`` does not already hold.

    The rotor inertia J_m (``MotorParams.rotor_inertia_kgm2`` = 0.012), gear ratio N (5),
    wheel inertia J_w (``TireParams.wheel_inertia_kgm2`` = 0.9) and the vehicle inertia
    reflected to one wheel J_v = m r^2 / 4 (1400 kg, 0.31 m: 33.6 kg m^2) are fixed by
    the car. The two stiffnesses and two dampings below were then solved for (and rounded
    to three figures) so that the in-wheel system ``G_motor G_mech`` (eq 5) has its
    magnitude peaks at 88.2 and 1,530 rad/s and crosses +3 dB at 60 rad/s, as in the
    paper's Fig 4-5. Rounding moves those three figures by < 0.01 %.
    """

    rotor_damping_nms: float = 0.001
    """b_m, rotor bearing and windage drag to the stator (at the rotor). Small; it only
    sets a pole at b_m N^2 / J_total ~ 7e-4 rad/s, far below the band of interest.
    May be 0."""
    axle_stiffness_nm_rad: float = 5.39e5
    """K_a, torsional stiffness between gear output and wheel hub (at the wheel side).
    With N^2 J_m = 0.3 and J_w = 0.9 kg m^2 this puts the rotor-against-wheel mode at
    1,530 rad/s. For scale: a solid steel shaft 45 mm across and 0.1 m long is 3.2e5 Nm/rad;
    an in-wheel motor's hub is short and stiff, gear compliance is neglected (paper)."""
    axle_damping_nms: float = 35.0
    """b_a, structural and gear-mesh damping across the axle twist: about 5 % of critical
    damping of the 1,530 rad/s mode, enough to keep a visible but finite peak. May be 0."""
    tire_torsional_stiffness_nm_rad: float = 9730.0
    """K_t, rotational stiffness between rim and road/vehicle (tyre carcass and tread):
    K_t / r^2 = 101 kN/m of longitudinal stiffness at the contact patch, the order of a
    passenger-car tyre's carcass. Puts the wheel-against-vehicle mode at 88.2 rad/s."""
    tire_torsional_damping_nms: float = 33.6
    """b_t, tyre carcass damping: about 16 % of critical damping of the 88.2 rad/s mode.
    It sets how far below the resonance |G_in-wheel| passes +3 dB (60 rad/s, Fig 5).
    May be 0."""

    def validate(self, where: str = "drivetrain") -> None:
        check_fields(self, where)


def _natural_frequency_for_bandwidth(bandwidth_rad_s: float, damping_ratio: float) -> float:
    """omega_n of ``omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)`` whose -3 dB
    (half-power) frequency is ``bandwidth_rad_s``."""
    z2 = damping_ratio * damping_ratio
    ratio = math.sqrt(1.0 - 2.0 * z2 + math.sqrt(4.0 * z2 * z2 - 4.0 * z2 + 2.0))
    return bandwidth_rad_s / ratio


@dataclass(frozen=True)
class BoosterParams:
    """Electric booster brake: pressure command -> output pressure.

    Linear part: second order ``w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)`` times a dead time
    ``exp(-T_d s)``. The dead time has unit magnitude, so the -3 dB bandwidth is that of
    the second-order part alone; w_n is derived from the bandwidth and zeta
    (:attr:`natural_frequency_rad_s`). The time-domain block adds command saturation,
    an output pressure rate limit and the 0..max_pressure_pa range.
    """

    bandwidth_rad_s: float = 22.6
    """-3 dB bandwidth measured on the bench, paper 2.2 / Fig 8."""
    damping_ratio: float = 0.8
    """zeta of the pressure loop (motor, ball screw, master cylinder, lines and calipers
    under the booster's own pressure controller): well damped, 1.5 % step overshoot.
    Fig 8 is missing from the text, so this is a choice, not a fit."""
    dead_time_s: float = 0.005
    """Transport and computation delay of the booster's controller, 5 ms. Does not change
    the bandwidth (unit magnitude). Must be a whole number of block periods. May be 0."""
    rate_limit_pa_s: float = 1.0e8
    """Largest |dP/dt| the booster motor and screw can deliver, 1000 bar/s: a 0-100 bar
    build in about 0.1 s, the order of current electro-mechanical boosters. The linear
    model's steepest slope is 11 /s times the step, so steps below ~90 bar never reach
    the limit and the small-signal bandwidth is the linear model's."""
    max_pressure_pa: float = 160e5
    """Output pressure ceiling. Keep equal to ``BrakeParams.max_pressure_pa`` (160 bar):
    the booster is the line's only pressure source."""

    def validate(self, where: str = "booster") -> None:
        check_fields(self, where)

    @property
    def natural_frequency_rad_s(self) -> float:
        """w_n giving the -3 dB point at :attr:`bandwidth_rad_s` for :attr:`damping_ratio`
        (25.95 rad/s for the defaults)."""
        return _natural_frequency_for_bandwidth(self.bandwidth_rad_s, self.damping_ratio)


RANGES[MotorDynamicsParams] = {
    "time_constant_s": positive(1.0, "s"),
    "delay_s": non_negative(1.0, "s"),
}
RANGES[DrivetrainParams] = {
    "rotor_damping_nms": non_negative(1e3, "N m s"),
    "axle_stiffness_nm_rad": positive(1e8, "N m/rad"),
    "axle_damping_nms": non_negative(1e5, "N m s"),
    "tire_torsional_stiffness_nm_rad": positive(1e7, "N m/rad"),
    "tire_torsional_damping_nms": non_negative(1e5, "N m s"),
}
RANGES[BoosterParams] = {
    "bandwidth_rad_s": positive(1e4, "rad/s"),
    "damping_ratio": positive(10.0),
    "dead_time_s": non_negative(1.0, "s"),
    "rate_limit_pa_s": positive(1e10, "Pa/s"),
    "max_pressure_pa": positive(5e7, "Pa"),
}
