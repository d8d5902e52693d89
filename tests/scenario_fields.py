"""The numeric fields a scenario file can set, with their allowed ranges, and a small TOML
writer: shared by the reliability tests and the fuzz test."""

from __future__ import annotations

import dataclasses
import json
import math


def numeric_fields() -> dict[str, object]:
    """TOML path -> :class:`mjcoop.errors.Range` of every numeric field of a scenario."""
    from hil import faults, runner
    from mjcoop.inputs import scenario as S
    from mjcoop.inputs.actuator_params import RANGES
    from mjcoop.inputs.driver_params import DriverParams
    from mjcoop.inputs.params import VehicleParams

    out = {"speed_kmh": S._SPEED, "max_time_s": S._MAX_TIME, "stop_speed_kmh": S._STOP_SPEED,
           "brake.start_s": S._BRAKE_START, "brake.demand_g": S._DEMAND,
           "road[1].from_m": S._FROM_M, "steering[0].t_s": S._STEER_T,
           "steering[0].angle_deg": S._STEER_DEG}

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                walk(v, f"{prefix}.{f.name}")
            else:
                out[f"{prefix}.{f.name}"] = RANGES[type(obj)][f.name]

    walk(VehicleParams(), "vehicle")
    for name, rng in RANGES[S.SensorNoise].items():
        out[f"sensors.{name}"] = rng
    for name, rng in RANGES[DriverParams].items():
        out[f"driver.{name}"] = rng
    out["lane_offset_m"] = S._LANE_OFFSET
    for name, rng in runner._RANGES.items():
        out[f"hil.{name}"] = rng
    for name, rng in faults._RANGES.items():
        out[f"hil.faults.{name}"] = rng
    return out


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (same escapes)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(doc: dict, prefix: str = "") -> str:
    """``doc`` as TOML: scalars first, then ``[tables]`` and ``[[arrays of tables]]``."""
    lines, tail = [], []
    for k, v in doc.items():
        key = json.dumps(k)
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(v, dict):
            tail.append(f"[{path}]\n" + to_toml(v, path))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for row in v:
                tail.append(f"[[{path}]]\n" + to_toml(row, path))
        else:
            lines.append(f"{key} = {toml_value(v)}\n")
    return "".join(lines) + "".join(tail)


def set_path(doc: dict, path: str, value) -> None:
    """Put ``value`` at a path such as ``vehicle.tire.radius_m`` or ``road[1].from_m``."""
    if path.startswith("road["):
        doc["road"] = [{"surface": "ice"}, {"from_m": value, "surface": "ice"}]
        return
    if path.startswith("steering["):
        key = path.split(".")[1]
        row = {"t_s": 0.0, "angle_deg": 0.0}
        row[key] = value
        doc["steering"] = [row]
        return
    *tables, key = path.split(".")
    node = doc
    for t in tables:
        node = node.setdefault(t, {})
        if not isinstance(node, dict):
            return
    node[key] = value
