"""How a run's series are named, converted for display and coloured in rerun: entity
paths, units, colours, run-name prefixes (shared by the writers of this package)."""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from mjcoop.channels import CHANNELS
from mjcoop.inputs.road import BURCKHARDT

_NAME_RE = re.compile(r"[^A-Za-z0-9_.-]+")


def _clean(prefix: str) -> str:
    """A run name as an entity-path prefix: ``[A-Za-z0-9_.-]`` only."""
    return _NAME_RE.sub("_", str(prefix).strip("/")).strip("_")

APPLICATION_ID = "mjcoop"
TIMELINE = "sim_time"
RATE_3D_HZ = 50.0
"""Rate of the 3D transforms (the time series keep every sample)."""

# --- display units -----------------------------------------------------------------

# unit as recorded -> (unit as stored, function applied). Everything else: unchanged.
_DISPLAY_UNITS: dict[str, tuple[str, Any]] = {
    "m/s": ("km/h", lambda v: v * 3.6),
    "Pa": ("bar", lambda v: v / 1e5),
}
_UNIT_PRETTY = {"m/s^2": "m/s²", "N m": "N·m", "1": "-"}

# --- entity paths ------------------------------------------------------------------

# plant trace -> (path under the prefix, {w} = wheel, label): the channel table's
_PLANT_PATHS: dict[str, tuple[str, str]] = {c.name: (c.entity, c.label) for c in CHANNELS
                                            if c.entity}
_CONTROLLER_PATHS: dict[str, tuple[str, str]] = {
    "mu_est": ("controller/mu_est", "{w} mu est"),
    "t_limit_nm": ("controller/t_limit", "{w} T_limit"),
    "abs_phase": ("controller/abs_phase", "{w} ABS phase"),
    "mode": ("controller/mode", "mode"),
}
_SUFFIX_UNITS = (  # for traces not in the tables, longest first
    ("_mps2", "m/s^2"),
    ("_rad_s", "rad/s"),
    ("_mps", "m/s"),
    ("_rad", "rad"),
    ("_pa", "Pa"),
    ("_nm", "N m"),
    ("_n", "N"),
    ("_m", "m"),
    ("_s", "s"),
)

# --- colours -----------------------------------------------------------------------

_WHEEL_RGB = {"fl": (31, 119, 180), "fr": (214, 39, 40), "rl": (44, 160, 44), "rr": (255, 127, 14)}
_VEHICLE_RGB = (225, 225, 225)  # light: the viewer theme is dark
_SCALAR_RGB = {
    "vehicle/speed": _VEHICLE_RGB,
    "vehicle/accel": _VEHICLE_RGB,
    "vehicle/demand_decel": (140, 140, 140),
    "booster/pressure": (148, 103, 189),
    "booster/pressure_cmd": (190, 170, 215),
    "controller/mode": (140, 86, 75),
}
SURFACE_COLORS: dict[str, tuple[int, int, int]] = {
    "dry_asphalt": (90, 90, 95),
    "wet_asphalt": (45, 75, 125),
    "dry_cobblestone": (130, 100, 80),
    "wet_cobblestone": (85, 80, 110),
    "snow": (235, 240, 250),
    "ice": (160, 220, 245),
}
if set(SURFACE_COLORS) != set(BURCKHARDT):  # one surface list: mjcoop.inputs.road's
    raise ImportError("mjcoop.outputs.rerun: SURFACE_COLORS must name the surfaces of BURCKHARDT")
"""Fixed colour per road surface name; ``mu=X`` gets a colour from X (ice blue to asphalt
grey), any other name a colour hashed from the name."""


def _surface_rgb(surface: str) -> tuple[int, int, int]:
    key = str(surface).strip().lower().replace(" ", "_").replace("-", "_")
    if key in SURFACE_COLORS:
        return SURFACE_COLORS[key]
    if key.startswith("mu="):  # mjcoop's "mu=X" surfaces: ice-blue (0) to asphalt grey (1.2)
        try:
            k = min(max(float(key[3:]) / 1.2, 0.0), 1.0)
        except ValueError:
            k = None
        if k is not None and math.isfinite(k):
            lo, hi = SURFACE_COLORS["ice"], SURFACE_COLORS["dry_asphalt"]
            return tuple(round(a + (b - a) * k) for a, b in zip(lo, hi))  # type: ignore[return-value]
    h = zlib.crc32(key.encode())
    return (64 + (h & 0x7F), 64 + ((h >> 8) & 0x7F), 64 + ((h >> 16) & 0x7F))


def _shade(rgb: tuple[int, int, int], toward: float, variant: int) -> list[int]:
    """Blend toward black (toward < 0) or white (> 0); each variant (2nd run ...) lighter."""
    r, g, b = (float(c) for c in rgb)
    if toward < 0:
        r, g, b = (c * (1.0 + toward) for c in (r, g, b))
    elif toward > 0:
        r, g, b = (c + (255.0 - c) * toward for c in (r, g, b))
    k = min(0.6, 0.45 * variant)
    r, g, b = (c + (255.0 - c) * k for c in (r, g, b))
    return [round(r), round(g), round(b), 255]


def _series_style(path: str, variant: int, wheel: str = "") -> tuple[list[int], float]:
    """Colour and width of one series; ``wheel``: the instance of a four-wheel entity."""
    width = max(1.0, 2.0 - 0.7 * variant)
    if wheel:
        leaf = path.split("/")[-1]
        toward = {"motor_torque": -0.45, "motor_torque_cmd": 0.45, "road_mu": -0.45}.get(leaf, 0.0)
        if leaf in ("motor_torque_cmd", "road_mu"):
            width = max(1.0, width - 0.8)
        return _shade(_WHEEL_RGB[wheel], toward, variant), width
    return _shade(_SCALAR_RGB.get(path, (100, 100, 100)), 0.0, variant), width


# the series of an entity of several scalar traces (position x y z, attitude yaw pitch
# roll), by position: the usual axis colours, x (roll) red, y (pitch) green, z (yaw) blue
_AXIS_RGB = {"x": (214, 39, 40), "y": (44, 160, 44), "z": (31, 119, 180),
             "roll": (214, 39, 40), "pitch": (44, 160, 44), "yaw": (31, 119, 180)}
_OTHER_RGB = ((148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127))


def _group_style(label: str, i: int, variant: int) -> tuple[list[int], float]:
    rgb = _AXIS_RGB.get(label, _OTHER_RGB[i % len(_OTHER_RGB)])
    return _shade(rgb, 0.0, variant), max(1.0, 2.0 - 0.7 * variant)


# --- helpers -----------------------------------------------------------------------


def _norm_prefix(prefix: str) -> str:
    p = str(prefix).strip("/")
    return f"{p}/" if p else ""


def _unit_of(name: str, units: Mapping[str, str], table: Mapping[str, Any] | None) -> str:
    if name in units:
        return units[name]
    if table is not None and name in table:
        return table[name][0]
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return "1"


def _stem(name: str) -> str:
    for suffix, _ in _SUFFIX_UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return name


def _display(values: np.ndarray, unit: str) -> tuple[np.ndarray, str]:
    arr = np.asarray(values, dtype=np.float64)
    if unit in _DISPLAY_UNITS:
        shown, fn = _DISPLAY_UNITS[unit]
        return fn(arr), shown
    return arr, unit


def _sim_time_ns(time_s: np.ndarray) -> np.ndarray:
    """Seconds -> integer nanoseconds, rounded (the SDK's own float path truncates)."""
    return np.rint(np.asarray(time_s, dtype=np.float64) * 1e9).astype(np.int64)

def _as_named(results: Any) -> list[tuple[str, Any]]:
    """A Result -> [("", r)]; a mapping name -> Result -> [("name/", r), ...]."""
    if isinstance(results, Mapping):
        if not results:
            raise ValueError("no results to log")
        out = []
        for name, r in results.items():
            clean = _clean(name)
            if not clean:
                raise ValueError(f"result name {name!r} gives an empty entity path prefix")
            out.append((clean + "/", r))
        if len({p for p, _ in out}) != len(out):
            raise ValueError(f"result names collide after cleaning: {list(results)}")
        return out
    if not hasattr(results, "traces"):
        raise TypeError(f"expected a Result or a dict name -> Result, got {type(results).__name__}")
    return [("", results)]
