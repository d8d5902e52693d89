"""The result of a run: full time traces as arrays, plus a summary.

Outputs (CSV, JSON, rerun, plots, pytest) read a :class:`Result`; they never reach back
into the loop. Traces are recorded at every physics step into preallocated arrays.

Trace names carry their unit. Per-wheel traces have shape ``(n, 4)`` in the order
``WHEELS = ("fl", "fr", "rl", "rr")``; scalar traces have shape ``(n,)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

WHEELS = ("fl", "fr", "rl", "rr")

# name -> (unit, per_wheel, description). The loop records every one of these.
PLANT_CHANNELS: dict[str, tuple[str, bool, str]] = {
    "time_s": ("s", False, "simulation time"),
    "x_m": ("m", False, "chassis centre of mass, world x (initial heading)"),
    "y_m": ("m", False, "chassis centre of mass, world y (left of initial heading)"),
    "z_m": ("m", False, "chassis centre of mass height"),
    "yaw_rad": ("rad", False, "chassis yaw angle"),
    "pitch_rad": ("rad", False, "chassis pitch angle, nose down positive"),
    "yaw_rate_rad_s": ("rad/s", False, "chassis yaw rate"),
    "vehicle_speed_mps": ("m/s", False, "true speed of the centre of mass along the heading "
                          "(what the wheels roll at)"),
    "vehicle_accel_mps2": ("m/s^2", False, "longitudinal accelerometer, < 0 braking (the "
                           "sensor's value of the previous step: MuJoCo computes it after the "
                           "tyre callback)"),
    "demand_decel_mps2": ("m/s^2", False, "driver's demanded deceleration (0 before braking)"),
    "booster_pressure_cmd_pa": ("Pa", False, "booster pressure command"),
    "booster_pressure_pa": ("Pa", False, "booster output pressure"),
    "ground_speed_mps": ("m/s", False, "true speed of the centre of mass over the road, |v| in "
                         "x-y (stop detection and scoring use this)"),
    "roll_rad": ("rad", False, "chassis roll angle, right side down positive"),
    "handwheel_angle_rad": ("rad", False, "driver's hand-wheel angle, left positive (road-wheel "
                            "angle times vehicle.steering.ratio)"),
    "wheel_speed_rad_s": ("rad/s", True, "wheel spin rate"),
    "wheel_linear_speed_mps": ("m/s", True, "wheel spin rate times rolling radius"),
    "slip": ("1", True, "longitudinal slip (v - r w) / v, braking positive"),
    "slip_angle_rad": ("rad", True, "tyre slip angle"),
    "fz_n": ("N", True, "tyre normal load"),
    "fx_n": ("N", True, "tyre longitudinal force, forward positive"),
    "fy_n": ("N", True, "tyre lateral force, left positive"),
    "road_mu": ("1", True, "peak friction coefficient of the road under the wheel"),
    "caliper_pressure_pa": ("Pa", True, "caliper pressure"),
    "brake_torque_nm": ("N m", True, "friction brake torque capacity (eq 6)"),
    "motor_torque_cmd_nm": ("N m", True, "motor torque command at the rotor, < 0 braking"),
    "motor_torque_nm": ("N m", True, "motor torque at the rotor, < 0 braking"),
    "wheel_x_m": ("m", True, "wheel centre, world x"),
    "wheel_y_m": ("m", True, "wheel centre, world y"),
}


@dataclass
class Result:
    """What a run returns.

    Attributes
    ----------
    scenario : the :class:`mjcoop.inputs.scenario.Scenario` that was run.
    traces : plant traces, see ``PLANT_CHANNELS``.
    controller_traces : the controller's own signals (e.g. ``mu_est``, ``t_limit_nm``,
        ``abs_phase``), sampled at every physics step (zero-order hold of the
        controller's outputs); shapes as for ``traces``.
    units : unit of every trace, plant and controller.
    summary : the scored figures (the ``mjcoop brake --json`` object).
    road_patches : the road as a list of ``{"start_m", "end_m", "side", "surface",
        "peak_mu"}`` (side is ``"both"``, ``"left"`` or ``"right"``).
    """

    scenario: Any
    traces: dict[str, np.ndarray]
    controller_traces: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    road_patches: list[dict[str, Any]] = field(default_factory=list)

    @property
    def time_s(self) -> np.ndarray:
        return self.traces["time_s"]

    def all_traces(self) -> dict[str, np.ndarray]:
        out = dict(self.traces)
        for k, v in self.controller_traces.items():
            out[f"controller_{k}"] = v
        return out
