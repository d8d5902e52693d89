"""The ``[driver]`` table of a scenario: who turns the hand-wheel, and how
(the driver model itself is :mod:`mjcoop.sim.driver`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mjcoop.errors import InputError, Range, non_negative, positive, whole_steps
from mjcoop.inputs.actuator_params import RANGES, check_fields

MODES = ("open_loop", "lane_keep")


@dataclass(frozen=True)
class DriverParams:
    """The ``[driver]`` table. SI units (hand-wheel angles in rad at the hand-wheel)."""

    mode: str = "open_loop"
    """``open_loop`` (the ``[[steering]]`` breakpoints) or ``lane_keep``."""
    preview_time_s: float = 1.0
    """T_p: the preview distance is T_p times the speed. Drivers look 0.5-2 s ahead
    (MacAdam 1981; Guo and Guan); 1 s is the middle of that band."""
    lateral_gain_rad_per_m: float = 1.0
    """Hand-wheel angle per metre of lateral error at the preview point (57 deg/m)."""
    heading_gain: float = 1.0
    """Hand-wheel angle per radian of heading error, besides the heading's share of the
    preview error. (0.3 rad/m and 1.0 first: a proportional driver holds a counter-steer
    only against a standing error, and on a split-mu stop those gains let the car leave a
    3.5 m lane; 0.5 rad/m and 3.0 held it with coop but not with the ABS on dry / ice;
    1.0 and 1.0 hold it with both, docs/abs.md 4.2, docs/coop.md 12.)"""
    reaction_delay_s: float = 0.15
    """Pure delay of the driver's response: the effective time delay of a compensatory
    tracking driver, 0.1-0.2 s (McRuer's crossover model). Not the 0.7-1.5 s reaction to
    an unexpected event. A whole number of driver periods; may be 0."""
    period_s: float = 0.01
    """The driver acts every 10 ms (a whole number of actuator block periods)."""
    max_handwheel_rate_rad_s: float = math.radians(720.0)
    """The hand's steering-rate limit: 720 deg/s, the rate of the steering robot of the
    FMVSS 126 sine-with-dwell test, within the 500-1000 deg/s drivers reach in evasive
    manoeuvres."""
    max_handwheel_angle_rad: float = math.radians(360.0)
    """The furthest the driver turns the wheel: one turn each way (beyond it a driver
    must re-grip). The steering lock also bounds it."""

    def validate(self) -> None:
        if not isinstance(self.mode, str) or self.mode not in MODES:
            raise InputError(f"driver.mode: unknown {self.mode!r}; allowed: {', '.join(MODES)}")
        check_fields(self, "driver", [f.name for f in dataclasses.fields(self) if f.name != "mode"])
        whole_steps(self.reaction_delay_s, self.period_s, "driver.reaction_delay_s",
                    "driver periods (driver.period_s)", allow_zero=True)

    @property
    def delay_samples(self) -> int:
        return int(round(self.reaction_delay_s / self.period_s))


RANGES[DriverParams] = {
    "preview_time_s": Range(0.0, 5.0, "s"),
    "lateral_gain_rad_per_m": non_negative(10.0, "rad/m"),
    "heading_gain": non_negative(100.0),
    "reaction_delay_s": non_negative(1.0, "s"),
    "period_s": Range(1e-3, 0.1, "s"),
    "max_handwheel_rate_rad_s": positive(100.0, "rad/s"),
    "max_handwheel_angle_rad": positive(20.0, "rad"),
}
