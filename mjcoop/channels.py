"""The one channel table: every plant trace a run records, its unit, shape and source.

The recorder's row layout (:mod:`mjcoop.sim.recorder`), the input vector that the loop and
the actuator chain fill (:mod:`mjcoop.plant.chain`), a :class:`~mjcoop.sim.result.Result`'s
units, the trace files' headers (:mod:`mjcoop.outputs.export`) and rerun's entity paths
(:mod:`mjcoop.outputs.rerun`) are all derived from :data:`CHANNELS`; nothing else lists them.

Sources: the recorder kernel (:mod:`mjcoop.sim.recorder`) writes one row per physics step,
inside MuJoCo's passive callback after the tyre kernel: ``recorder`` channels it reads from
MuJoCo's state, ``tyre`` channels it copies from the tyre kernel's per-wheel outputs
(:mod:`mjcoop.plant.tire`); ``input`` channels are written by the loop (driver, demand) or
the actuator chain (booster, calipers, motors) into the input vector at their own rate and
copied into every row (a held value between updates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WHEELS = ("fl", "fr", "rl", "rr")
"""Per-wheel traces have shape ``(n, 4)`` in this order."""


@dataclass(frozen=True)
class Channel:
    name: str
    """The trace's name (it carries its unit)."""
    unit: str
    per_wheel: bool
    source: str
    """``recorder`` (MuJoCo's state, each step), ``tyre`` (the tyre kernel's outputs, each
    step) or ``input`` (held between updates)."""
    description: str
    entity: str
    """rerun entity path under the run's prefix; scalar channels that share one are the
    series of one entity (in table order)."""
    label: str
    """rerun series name; ``{w}`` is the wheel."""
    held: bool = False
    """Piecewise constant (a block's or the driver's output, the road): drawn as steps and
    stored at its changes only in a rerun recording."""


def _c(name, unit, per_wheel, source, description, entity, label, held=False) -> Channel:
    return Channel(name, unit, per_wheel, source, description, entity, label, held)


CHANNELS: tuple[Channel, ...] = (
    _c("time_s", "s", False, "recorder", "simulation time", "", "time"),
    _c("x_m", "m", False, "recorder", "chassis centre of mass, world x (initial heading)",
       "vehicle/position", "x"),
    _c("y_m", "m", False, "recorder", "chassis centre of mass, world y (left of initial heading)",
       "vehicle/position", "y"),
    _c("z_m", "m", False, "recorder", "chassis centre of mass height", "vehicle/position", "z"),
    _c("yaw_rad", "rad", False, "recorder", "chassis yaw angle", "vehicle/attitude", "yaw"),
    _c("pitch_rad", "rad", False, "recorder", "chassis pitch angle, nose down positive",
       "vehicle/attitude", "pitch"),
    _c("yaw_rate_rad_s", "rad/s", False, "recorder", "chassis yaw rate", "vehicle/yaw_rate",
       "yaw rate"),
    _c("vehicle_speed_mps", "m/s", False, "recorder",
       "true speed of the centre of mass along the heading (what the wheels roll at)",
       "vehicle/speed", "vehicle speed"),
    _c("vehicle_accel_mps2", "m/s^2", False, "recorder",
       "longitudinal accelerometer, < 0 braking (the sensor's value of the previous step: "
       "MuJoCo computes it after the tyre callback)", "vehicle/accel", "vehicle accel"),
    _c("demand_decel_mps2", "m/s^2", False, "input",
       "driver's demanded deceleration (0 before braking)", "vehicle/demand_decel",
       "demanded decel", held=True),
    _c("booster_pressure_cmd_pa", "Pa", False, "input", "booster pressure command",
       "booster/pressure_cmd", "booster pressure cmd", held=True),
    _c("booster_pressure_pa", "Pa", False, "input", "booster output pressure",
       "booster/pressure", "booster pressure", held=True),
    _c("ground_speed_mps", "m/s", False, "recorder",
       "true speed of the centre of mass over the road, |v| in x-y (stop detection and "
       "scoring use this)", "vehicle/ground_speed", "ground speed"),
    _c("roll_rad", "rad", False, "recorder", "chassis roll angle, right side down positive",
       "vehicle/attitude", "roll"),
    _c("regen_limit_w", "W", False, "input",
       "the battery's regenerative power limit per motor (the BMS's signal, [battery])",
       "battery/regen_limit", "regen limit", held=True),
    _c("handwheel_angle_rad", "rad", False, "input",
       "driver's hand-wheel angle, left positive (road-wheel angle times "
       "vehicle.steering.ratio)", "driver/handwheel", "hand-wheel angle", held=True),
    _c("wheel_speed_rad_s", "rad/s", True, "recorder", "wheel spin rate", "wheel/omega",
       "{w} wheel spin"),
    _c("wheel_linear_speed_mps", "m/s", True, "recorder", "wheel spin rate times rolling radius",
       "wheel/speed", "{w} wheel speed"),
    _c("slip", "1", True, "tyre", "longitudinal slip (v - r w) / v, braking positive",
       "wheel/slip", "{w} slip"),
    _c("slip_angle_rad", "rad", True, "tyre", "tyre slip angle", "wheel/slip_angle",
       "{w} slip angle"),
    _c("fz_n", "N", True, "tyre", "tyre normal load", "wheel/fz", "{w} Fz"),
    _c("fx_n", "N", True, "tyre", "tyre longitudinal force, forward positive", "wheel/fx",
       "{w} Fx"),
    _c("fy_n", "N", True, "tyre", "tyre lateral force, left positive", "wheel/fy", "{w} Fy"),
    _c("road_mu", "1", True, "tyre", "peak friction coefficient of the road under the wheel",
       "wheel/road_mu", "{w} road mu", held=True),
    _c("caliper_pressure_pa", "Pa", True, "input", "caliper pressure", "wheel/pressure",
       "{w} caliper pressure"),
    _c("brake_torque_nm", "N m", True, "input", "friction brake torque capacity (eq 6)",
       "wheel/brake_torque", "{w} brake torque"),
    _c("motor_torque_cmd_nm", "N m", True, "input",
       "motor torque command at the rotor, < 0 braking", "wheel/motor_torque_cmd",
       "{w} motor torque cmd", held=True),
    _c("motor_torque_nm", "N m", True, "input", "motor torque at the rotor, < 0 braking",
       "wheel/motor_torque", "{w} motor torque", held=True),
    _c("wheel_x_m", "m", True, "recorder", "wheel centre, world x", "wheel/x", "{w} wheel x"),
    _c("wheel_y_m", "m", True, "recorder", "wheel centre, world y", "wheel/y", "{w} wheel y"),
)
BY_NAME = {c.name: c for c in CHANNELS}

# -- the recorder's row: the scalars, then four columns per wheel channel -------------
SCALARS = tuple(c.name for c in CHANNELS if not c.per_wheel)
PER_WHEEL = tuple(c.name for c in CHANNELS if c.per_wheel)
N_COLUMNS = len(SCALARS) + 4 * len(PER_WHEEL)
ROW_BYTES = 8 * N_COLUMNS
"""Bytes of one recorded row (float64)."""


def column(name: str) -> int:
    """The row column of a scalar channel, or the first of a per-wheel one's four."""
    if name in SCALARS:
        return SCALARS.index(name)
    return len(SCALARS) + 4 * PER_WHEEL.index(name)


# -- the input vector: the ``input`` channels, in table order ---------------------------
INPUTS = tuple(c.name for c in CHANNELS if c.source == "input")
_width = [4 if BY_NAME[n].per_wheel else 1 for n in INPUTS]
N_INPUTS = sum(_width)
INPUT_SLOT = {n: int(s) for n, s in zip(INPUTS, np.cumsum([0, *_width[:-1]]))}
"""Where each input channel starts in the input vector."""
# input vector index -> row column, for the recorder's copy
_pairs = [(INPUT_SLOT[n] + i, column(n) + i) for n in INPUTS
          for i in range(4 if BY_NAME[n].per_wheel else 1)]
INPUT_SRC = np.array([src for src, _ in _pairs], dtype=np.int64)
INPUT_DST = np.array([dst for _, dst in _pairs], dtype=np.int64)


def plant_units() -> dict[str, str]:
    return {c.name: c.unit for c in CHANNELS}


def split_rows(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The recorder's rows (``(n, N_COLUMNS)``) as named traces, copied out of them:
    ``(n,)`` for a scalar channel, ``(n, 4)`` for a per-wheel one, each C-contiguous."""
    cols = np.ascontiguousarray(rows.T)  # one transposing copy, then contiguous columns
    out = {}
    for c in CHANNELS:
        k = column(c.name)
        out[c.name] = np.ascontiguousarray(cols[k:k + 4].T) if c.per_wheel else cols[k]
    return out
