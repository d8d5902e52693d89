"""Log :class:`~mjcoop.sim.result.Result` objects to rerun (``.rrd`` files or a live viewer).

Everything is sent by columns (``send_columns``) on one ``sim_time`` timeline (a rerun
*duration* timeline, nanoseconds, taken from the ``time_s`` trace), never by per-step
``log`` calls. See ``docs/rerun.md`` for the entity-path scheme and the blueprint layout.

Units of the stored scalars: SI, except two conversions done for display, which the
series names say (``[km/h]``, ``[bar]``):

* every trace whose unit is ``m/s`` is stored in km/h (``value * 3.6``);
* every trace whose unit is ``Pa`` is stored in bar (``value / 1e5``).

Everything else (slip, N, N m, m/s^2, rad, rad/s, friction coefficients, integer codes)
is stored as recorded. The 3D scene is in metres, world frame right-handed, z up.

No network: this module sets ``TELEMETRY_ENABLED=false`` (the switch the installed
rerun SDK reads for its OpenTelemetry export) before it imports rerun, writes files
through a ``RecordingStream`` of its own (never the global one), and only
:func:`stream` opens a connection or spawns a viewer, and only when asked to.
"""

from __future__ import annotations

import math
import os
import re
import uuid
import warnings
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from time import perf_counter as _perf_counter
from typing import Any

import numpy as np
import pyarrow as pa

# Must happen before rerun is imported: the SDK's tracing reads it at first use, the
# native side at start-up. rerun 0.41 has no `RERUN_TELEMETRY_ENABLED`; its usage
# analytics live in the viewer/CLI only (config file, `rerun analytics disable`).
TELEMETRY_ENV = {"TELEMETRY_ENABLED": "false"}
os.environ.update(TELEMETRY_ENV)
CLI_NO_ANALYTICS_ENV = {"CI": "true"}
"""Extra environment for a ``rerun`` CLI/viewer subprocess: rerun's analytics pipeline
stays off when ``CI`` is set (any value). Not applied to this process."""

import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk

from mjcoop.channels import CHANNELS
from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.road import BURCKHARDT
from mjcoop.outputs.files import atomic_path
from mjcoop.sim.result import PLANT_CHANNELS, WHEELS

_NAME_RE = re.compile(r"[^A-Za-z0-9_.-]+")


def _clean(prefix: str) -> str:
    """A run name as an entity-path prefix: ``[A-Za-z0-9_.-]`` only."""
    return _NAME_RE.sub("_", str(prefix).strip("/")).strip("_")


__all__ = [
    "APPLICATION_ID",
    "CLI_NO_ANALYTICS_ENV",
    "EYE_DIRECTION",
    "LIVE_RATE_HZ",
    "LiveStream",
    "RATE_3D_HZ",
    "SURFACE_COLORS",
    "TELEMETRY_ENV",
    "TIMELINE",
    "blueprint",
    "entity_paths",
    "expected_extent",
    "path_extent",
    "log_result",
    "save_rrd",
    "stream",
]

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


class _Channel:
    """One entity's time series: where it goes, how its series are named, and the full
    arrays it reads from. A per-wheel quantity is one entity holding four series (the
    instances fl fr rl rr, in that order), so the four share one time column; so are
    scalar traces that the table puts on one entity path (the car's position x y z, its
    attitude yaw pitch roll), in table order: a row carries a row id, a time stamp and an
    offset (28 bytes) besides its values, and rerun encodes and compresses every byte."""

    __slots__ = ("path", "labels", "unit", "values", "sources", "display", "is_code", "held",
                 "per_wheel")

    def __init__(self, path, labels, unit, values, display, is_code, held, per_wheel=False):
        self.path = path
        self.labels = labels  # one per series
        self.unit = unit  # as stored (after the display conversion)
        self.values = values  # (n,) or (n, 4) float64 array as recorded
        self.sources = None  # several scalar traces: their (n,) arrays, one per label
        self.display = display  # None or the recorded -> stored conversion
        self.is_code = is_code
        self.held = held  # zero-order held by construction: drawn as steps
        self.per_wheel = per_wheel

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Rows ``lo:hi`` as one C-contiguous float64 array, ``(k,)`` or ``(k, series)``."""
        if self.sources is None:
            return self.values[lo:hi]
        return np.stack([a[lo:hi] for a in self.sources], axis=1)


# Recorded but not logged as time series: the wheel spin rate is the wheel speed over
# the rolling radius (logged), the wheel centres are drawn in the 3D view.
_NOT_SERIES = frozenset({"wheel_speed_rad_s", "wheel_x_m", "wheel_y_m"})

# Plant traces that are zero-order-held outputs (the 200 Hz blocks, the controller's
# commands, road and driver inputs): drawn as steps, stored at their changes only.
_HELD_PLANT = frozenset(c.name for c in CHANNELS if c.held)


def _channels(traces: Mapping[str, Any], units: Mapping[str, str], table, root: str, n: int,
              paths: Mapping[str, tuple[str, str]], copy: bool = True) -> list[_Channel]:
    """The time series of one group of traces (``n`` rows each), in trace order.
    ``copy=False``: keep float64 arrays as they are (views a running run still fills)."""
    out: list[_Channel] = []
    by_path: dict[str, _Channel] = {}
    for name, values in traces.items():
        if name == "time_s" or name in _NOT_SERIES:
            continue
        arr = np.asarray(values)
        if arr.shape[:1] != (n,) or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[1] != 4):
            warnings.warn(
                f"rerun_log: skipping trace {name!r} of shape {arr.shape} "
                f"(expected ({n},) or ({n}, 4))",
                stacklevel=4,
            )
            continue
        is_code = arr.dtype.kind in "iub"
        if arr.dtype != np.float64:
            arr = arr.astype(np.float64)
        unit = _unit_of(name, units, table)
        if name in paths:
            path, label_t = paths[name]
        else:
            stem = _stem(name)
            path = f"{root}/{stem}"
            label_t = f"{{w}} {stem}" if arr.ndim == 2 else stem
        if arr.ndim == 2 and "{w}" not in label_t:  # a per-wheel array under a scalar name
            label_t = f"{{w}} {label_t}"
        shown_unit, fn = _DISPLAY_UNITS.get(unit, (unit, None))
        labels = [label_t.format(w=w) for w in WHEELS] if arr.ndim == 2 else [label_t]
        held = is_code or root == "controller" or name in _HELD_PLANT
        arr = np.ascontiguousarray(arr) if copy else arr
        first = by_path.get(path)
        if first is not None:  # a further scalar trace of a shared entity path
            if (arr.ndim, first.values.ndim, shown_unit, held) != (1, 1, first.unit, first.held):
                warnings.warn(f"rerun_log: skipping trace {name!r}: its entity {path!r} holds "
                              f"other traces of another shape, unit or drawing", stacklevel=4)
                continue
            if first.sources is None:
                first.sources = [first.values]
            first.sources.append(arr)
            first.labels.append(label_t)
            continue
        c = by_path[path] = _Channel(path, labels, shown_unit, arr, fn, is_code, held,
                                     per_wheel=arr.ndim == 2)
        out.append(c)
    return out


def _result_channels(result: Any, n: int) -> list[_Channel]:
    units = dict(getattr(result, "units", {}) or {})
    return _channels(result.traces, units, PLANT_CHANNELS, "other", n, _PLANT_PATHS) + _channels(
        getattr(result, "controller_traces", {}) or {}, units, None, "controller", n,
        _CONTROLLER_PATHS)


# --- fast columns --------------------------------------------------------------------
# rerun's `send_columns` takes any object with the TimeColumnLike / ComponentBatchLike
# methods. Building the Arrow arrays here (zero-copy from numpy) skips the SDK's generic
# converters, which cost more per call than the data itself at these sizes.

_SCALARS = rr.Scalars.descriptor_scalars()


class _Index:
    __slots__ = ("array",)

    def __init__(self, ns: np.ndarray):
        # the int64 buffer as a duration array as it is (pa.array converts timedelta64
        # element by element: ~10 times slower)
        ns = np.ascontiguousarray(ns, dtype=np.int64)
        self.array = pa.Array.from_buffers(pa.duration("ns"), len(ns), [None, pa.py_buffer(ns)])

    def timeline_name(self) -> str:
        return TIMELINE

    def as_arrow_array(self) -> pa.Array:
        return self.array


class _ScalarColumn:
    __slots__ = ("array",)

    def __init__(self, values: np.ndarray, offsets: pa.Array):
        flat = values.reshape(-1)  # (k,) or (k, 4) rows: one list of 1 or 4 per row
        self.array = pa.ListArray.from_arrays(offsets, pa.array(flat, type=pa.float64()))

    def component_descriptor(self):
        return _SCALARS

    def as_arrow_array(self) -> pa.Array:
        return self.array


_STATIC_CHUNKS: dict[tuple, Any] = {}
_STEP_AFTER = int(rr.components.InterpolationMode.StepAfter.value)


class _Static:
    """One static component (a one-row column) for ``Chunk.from_columns``."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, values: pa.Array):
        self.descriptor = descriptor
        self.array = pa.ListArray.from_arrays(pa.array([0, len(values)], type=pa.int32()),
                                              values)

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _style_chunk(p: str, c: _Channel, variant: int):
    if c.per_wheel:
        styles = [_series_style(c.path, variant, w) for w in WHEELS]
    elif len(c.labels) > 1:
        styles = [_group_style(lab, i, variant) for i, lab in enumerate(c.labels)]
    else:
        styles = [_series_style(c.path, variant)]
    rgba = [(col[0] << 24) | (col[1] << 16) | (col[2] << 8) | 255 for col, _ in styles]
    SL = rr.SeriesLines
    cols = [
        _Static(SL.descriptor_names(),
                pa.array([_series_name(p, lab, c.unit) for lab in c.labels])),
        _Static(SL.descriptor_colors(), pa.array(rgba, type=pa.uint32())),
        _Static(SL.descriptor_widths(), pa.array([w for _, w in styles], type=pa.float32())),
    ]
    if c.held:
        cols.append(_Static(SL.descriptor_interpolation_mode(),
                            pa.array([_STEP_AFTER], type=pa.uint8())))
    return Chunk.from_columns(p + c.path, [], cols)


class SeriesWriter:
    """Sends time series by columns, in pieces as their rows become final.

    Nothing a viewer shows is lost, but held values are not repeated:

    * a zero-order-held channel (controller outputs, block outputs, road mu, codes) is
      drawn as steps and stored at its first row, at each row where it changes (bit for
      bit) and at its last row: under rerun's latest-at semantics (a value holds until the
      next one) that is the whole trace, sample for sample;
    * any other channel is drawn as lines and also keeps the row before each change, so
      the line between stored points is the one through every sample.

    ``groups``: ``(time_s, channels)`` pairs, one per time base (the physics steps; a
    controller's own period). ``time_s`` and every channel's ``values`` are full-length
    arrays that may still be filling: :meth:`push` is told how many rows are final.
    """

    def __init__(self, rec: rr.RecordingStream, prefix: str, variant: int,
                 groups: list[tuple[np.ndarray, list[_Channel]]]):
        self.rec = rec
        self.prefix = prefix
        self.variant = variant
        self.groups = groups
        self.sent = [0] * len(groups)  # rows decided, per group
        cap = max((len(t) for t, _ in groups), default=0)
        self._offsets = {1: np.arange(cap + 1, dtype=np.int32)}  # by series per row
        self._last_index = (None, 0, 0, None)  # (time array, i0, hi, its _Index): reused

    def names(self) -> dict[str, str]:
        """Entity path -> its series' names (comma-separated for a four-wheel entity)."""
        return {self.prefix + c.path: ", ".join(_series_name(self.prefix, lab, c.unit)
                                                 for lab in c.labels)
                for _, chans in self.groups for c in chans}

    def statics(self) -> None:
        """The series' names, colours, widths and drawing (static, before any data),
        all in one call: each entity's static chunk is built once per process and
        reused by later recordings (a chunk takes the identity of the recording it
        is sent to)."""
        p = self.prefix
        chunks = []
        for _, chans in self.groups:
            for c in chans:
                key = (p, c.path, tuple(c.labels), c.unit, c.held, self.variant)
                chunk = _STATIC_CHUNKS.get(key)
                if chunk is None:
                    chunk = _STATIC_CHUNKS[key] = _style_chunk(p, c, self.variant)
                chunks.append(chunk)
        rr.send_chunks(chunks, recording=self.rec)

    def push(self, group: int, rows: int, *, final: bool = False) -> None:
        """``rows`` rows of ``group`` are final (``final``: and there will be no more).

        A row is decided once the row after it is known, so all but the last are sent."""
        i0 = self.sent[group]
        hi = rows if final else rows - 1
        if hi <= i0:
            return
        t_s, chans = self.groups[group]
        lo, hi2 = max(i0 - 1, 0), min(hi + 1, rows)  # one row of context each side
        ns = _sim_time_ns(t_s[i0:hi])
        n_out = hi - i0
        off = i0 - lo
        keep = np.empty(n_out, dtype=bool)
        nxt = np.empty(n_out, dtype=bool)
        p = self.prefix
        full_index = None  # shared by the channels that keep every row
        for c in chans:
            block = c.rows(lo, hi2)
            seg = block[off:off + n_out]
            bits = block.view(np.int64)
            diff = bits[1:] != bits[:-1]  # diff[m]: row lo+m+1 differs from row lo+m
            if diff.ndim == 2:  # several series: a row is kept where any of them changes
                diff = _any_per_row(diff)
            width = 1 if seg.ndim == 1 else seg.shape[1]
            base = self._offsets.get(width)
            if base is None:
                base = self._offsets[width] = width * self._offsets[1]
            if i0 == 0:
                keep[0] = True
                keep[1:] = diff[: n_out - 1]
            else:
                keep[:] = diff[:n_out]
            if not c.held:
                m = min(n_out, len(diff) - off)
                nxt[:m] = diff[off : off + m]
                nxt[m:] = False
                keep |= nxt
            if final:
                keep[-1] = True
            k = int(np.count_nonzero(keep))
            if k == 0:
                continue
            if k == n_out:
                if full_index is None:
                    last = self._last_index  # a group of the same time base and rows
                    if last[0] is t_s and last[1] == i0 and last[2] == hi:
                        full_index = last[3]
                    else:
                        full_index = _Index(ns)
                        self._last_index = (t_s, i0, hi, full_index)
                index, vals = full_index, seg
            else:
                idx = np.flatnonzero(keep)
                index, vals = _Index(ns[idx]), seg[idx]
            offsets = pa.array(base[: k + 1])
            if c.display is not None:
                vals = c.display(vals)
            self.rec.send_columns(
                p + c.path, indexes=[index], columns=[_ScalarColumn(vals, offsets)], strict=True
            )
        self.sent[group] = hi


def _any_per_row(flags: np.ndarray) -> np.ndarray:
    """``flags.any(axis=1)`` of a C-contiguous ``(n, w)`` bool array, without numpy's
    reduction over a short axis (about 30 times slower here): a row of 2, 4 or 8 flags
    is one unsigned integer, else the columns are OR-ed."""
    w = flags.shape[1]
    if w in (2, 4, 8):
        return flags.view(np.dtype(f"u{w}"))[:, 0] != 0
    out = flags[:, 0].copy()
    for j in range(1, w):
        out |= flags[:, j]
    return out


def entity_paths(result: Any, prefix: str = "") -> dict[str, list[str]]:
    """Entity path -> series names (with unit; four for a per-wheel entity, in the order
    fl fr rl rr) of every time series :func:`log_result` writes."""
    n = len(np.asarray(result.traces["time_s"]))
    p = _norm_prefix(prefix)
    return {p + c.path: [_series_name(p, lab, c.unit) for lab in c.labels]
            for c in _result_channels(result, n)}


def _series_name(prefix: str, label: str, unit: str) -> str:
    tag = f"{prefix[:-1]}: " if prefix else ""
    return f"{tag}{label} [{_UNIT_PRETTY.get(unit, unit)}]"


# --- markdown ----------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.generic):
        return _fmt(v.item())
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float, np.generic)) for x in v):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v).replace("|", "\\|").replace("\n", " ")


def _dict_md(d: Mapping[str, Any], level: int = 2) -> str:
    flat = [(k, v) for k, v in d.items() if not isinstance(v, Mapping)]
    nested = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]
    lines: list[str] = []
    if flat:
        lines += ["| key | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in flat]
        lines.append("")
    for k, v in nested:
        lines += [f"{'#' * min(level, 6)} {k}", "", _dict_md(v, level + 1)]
    return "\n".join(lines)


def _scenario_md(result: Any) -> str:
    scenario = getattr(result, "scenario", None)
    to_dict = getattr(scenario, "to_dict", None)
    if callable(to_dict):
        d = to_dict()
        body = _dict_md(d) if isinstance(d, Mapping) else f"```\n{d!r}\n```"
    else:
        body = f"```\n{scenario!r}\n```"
    return f"# Scenario\n\n{body}\n"


def _summary_md(result: Any) -> str:
    summary = getattr(result, "summary", {}) or {}
    return "# Summary\n\n" + (_dict_md(summary) if summary else "(empty)\n")


def _road_md(patches: list[Mapping[str, Any]]) -> str:
    lines = [
        "# Road",
        "",
        "| start [m] | end [m] | side | surface | peak mu | colour |",
        "|---|---|---|---|---|---|",
    ]
    for p in patches:
        r, g, b = _surface_rgb(p.get("surface", ""))
        lines.append(
            f"| {_fmt(float(p['start_m']))} | {_fmt(float(p['end_m']))} | {p.get('side', 'both')} "
            f"| {p.get('surface', '')} | {_fmt(float(p.get('peak_mu', float('nan'))))} "
            f"| #{r:02x}{g:02x}{b:02x} |"
        )
    return "\n".join(lines) + "\n"


def _channels_md(names: Mapping[str, str]) -> str:
    lines = [
        "# Channels",
        "",
        f"Timeline `{TIMELINE}` (duration). Speeds in km/h, pressures in bar, else SI.",
        "",
        "| entity | series |",
        "|---|---|",
    ]
    lines += [f"| `{k}` | {v} |" for k, v in names.items()]
    return "\n".join(lines) + "\n"


# --- 3D ----------------------------------------------------------------------------


def _quat_zy(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """xyzw of R_z(yaw) R_y(pitch): heading, then nose-down pitch (+y is left)."""
    sz, cz = np.sin(yaw / 2), np.cos(yaw / 2)
    sy, cy = np.sin(pitch / 2), np.cos(pitch / 2)
    return np.stack([-sz * sy, cz * sy, sz * cy, cz * cy], axis=1)


def _subsample(time_s: np.ndarray, rate_hz: float) -> np.ndarray:
    n = len(time_s)
    if n < 2 or rate_hz <= 0:
        return np.arange(n)
    dt = float(np.median(np.diff(time_s)))
    stride = max(1, round((1.0 / rate_hz) / dt)) if dt > 0 else 1
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _vehicle(result: Any) -> VehicleParams:
    """The car that was run (a Result made by hand: the default car)."""
    veh = getattr(getattr(result, "scenario", None), "vehicle", None)
    return veh if isinstance(veh, VehicleParams) else VehicleParams()


def _rolling_radius(tr: Mapping[str, np.ndarray], veh: VehicleParams) -> float:
    if "wheel_linear_speed_mps" in tr and "wheel_speed_rad_s" in tr:
        v = np.asarray(tr["wheel_linear_speed_mps"], dtype=float).ravel()
        w = np.asarray(tr["wheel_speed_rad_s"], dtype=float).ravel()
        ok = np.abs(w) > 1.0
        if ok.any():
            r = float(np.median(v[ok] / w[ok]))
            if 0.05 < r < 2.0:
                return r
    return veh.tire.radius_m


def _static_chunk(path: str, arch: Any) -> Chunk:
    """A static archetype as a chunk, to be sent with others in one ``send_chunks``."""
    return Chunk.from_columns(path, [], [_Static(b.component_descriptor(), b.as_arrow_array())
                                         for b in arch.as_component_batches()])


_F32X3 = pa.list_(pa.field("item", pa.float32(), nullable=False), 3)
_F32X4 = pa.list_(pa.field("item", pa.float32(), nullable=False), 4)
_TRANSLATION = rr.Transform3D.descriptor_translation()
_QUATERNION = rr.Transform3D.descriptor_quaternion()


class _VectorColumn:
    """One fixed-size float32 vector per row (``Transform3D.columns``' layout, built here
    from numpy like :class:`_ScalarColumn`)."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, values: np.ndarray, vtype: pa.DataType):
        inner = pa.FixedSizeListArray.from_arrays(
            pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1)), type=vtype)
        self.descriptor = descriptor
        self.array = pa.ListArray.from_arrays(
            pa.array(np.arange(len(values) + 1, dtype=np.int32)), inner)

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _send_pose(rec, path: str, ns: np.ndarray, translation: np.ndarray,
               quaternion: np.ndarray) -> None:
    rec.send_columns(path, indexes=[_Index(ns)],
                     columns=[_VectorColumn(_TRANSLATION, translation, _F32X3),
                              _VectorColumn(_QUATERNION, quaternion, _F32X4)], strict=True)


_GEOMETRY_CHUNKS: dict[tuple, list] = {}


def _geometry_chunks(world: str, ch, bx: dict, by: dict, variant: int, label: str,
                     radius: float, wheels: bool) -> list:
    """The scene's static parts that depend on the car only (the frame, the chassis, the
    tyres and spokes): built once per process and car and reused by later recordings,
    like the series' styles."""
    key = (world, ch.wheelbase_m, ch.track_m, tuple(bx.values()), tuple(by.values()),
           variant, label, radius, wheels)
    chunks = _GEOMETRY_CHUNKS.get(key)
    if chunks is None:
        chunks = [_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
                  _chassis_chunk(f"{world}/vehicle", ch, bx, by, variant, label)]
        for w in WHEELS if wheels else ():
            ent = f"{world}/wheel_{w}"
            chunks.append(_static_chunk(f"{ent}/tyre", rr.Cylinders3D(
                lengths=[0.2],
                radii=[radius],
                centers=[[0.0, 0.0, 0.0]],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=[1, 0, 0], degrees=90.0)],
                colors=[[40, 40, 40, 255]],
                fill_mode=rr.components.FillMode.Solid,
            )))
            chunks.append(_static_chunk(f"{ent}/spoke", rr.Boxes3D(
                half_sizes=[[radius * 0.95, 0.11, 0.04]],
                colors=[_shade(_WHEEL_RGB[w], 0.0, variant)],
                fill_mode=rr.components.FillMode.Solid,
            )))
        if len(_GEOMETRY_CHUNKS) > 64:  # a long batch of different cars: start over
            _GEOMETRY_CHUNKS.clear()
        _GEOMETRY_CHUNKS[key] = chunks
    return chunks


def _log_3d(
    rec: rr.RecordingStream, result: Any, p: str, ns: np.ndarray, variant: int, rate_hz: float,
    body_from: int = 0,
) -> None:
    """The 3D scene of a finished run. ``body_from``: the vehicle's transforms before this
    row were sent already (a live view)."""
    tr = result.traces
    world = f"{p}world"
    road = _road_chunk(world, getattr(result, "road_patches", []) or [], tr)
    statics = [] if road is None else [road]
    if not all(k in tr for k in ("x_m", "y_m", "yaw_rad")) or len(ns) == 0:
        rec.send_chunks([_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP), *statics])
        return
    t = np.asarray(tr["time_s"], dtype=float)
    idx = _subsample(t, rate_hz)
    x = np.asarray(tr["x_m"], dtype=float)
    y = np.asarray(tr["y_m"], dtype=float)
    yaw = np.asarray(tr["yaw_rad"], dtype=float)
    veh = _vehicle(result)
    ch = veh.chassis
    radius = _rolling_radius(tr, veh)
    z = np.asarray(tr["z_m"], dtype=float) if "z_m" in tr else np.full_like(x, radius + 0.25)
    pitch = np.asarray(tr["pitch_rad"], dtype=float) if "pitch_rad" in tr else np.zeros_like(x)

    body = f"{world}/vehicle"
    bidx = idx[idx >= body_from]
    if len(bidx):
        _send_body(rec, body, ns[bidx], x[bidx], y[bidx], z[bidx], yaw[bidx], pitch[bidx])
    # chassis size from the wheel positions in the body frame at the first sample
    bx, by = _chassis_frame(ch)
    has_wheels = "wheel_x_m" in tr and "wheel_y_m" in tr
    if has_wheels:
        wx = np.asarray(tr["wheel_x_m"], dtype=float)
        wy = np.asarray(tr["wheel_y_m"], dtype=float)
        dx, dy = wx[0] - x[0], wy[0] - y[0]
        c, s = math.cos(yaw[0]), math.sin(yaw[0])
        for i, w in enumerate(WHEELS):
            bx[w], by[w] = c * dx[i] + s * dy[i], -s * dx[i] + c * dy[i]
    path_idx = idx if len(idx) <= 2000 else idx[:: math.ceil(len(idx) / 2000)]
    statics.append(_static_chunk(f"{world}/path", rr.LineStrips3D(
        [np.stack([x[path_idx], y[path_idx], np.full(len(path_idx), 0.01)], axis=1)],
        colors=[_shade((70, 110, 170), 0.0, variant)],
        radii=0.03,
    )))
    rec.send_chunks([*_geometry_chunks(world, ch, bx, by, variant, p[:-1] or "vehicle", radius,
                                       has_wheels), *statics])
    if not has_wheels:
        return
    # wheel spin angle (trapezoidal integral of the spin rate), so locking is visible
    if "wheel_speed_rad_s" in tr:
        omega = np.asarray(tr["wheel_speed_rad_s"], dtype=float)
        spin = np.zeros((len(t), 4))
        if len(t) > 1:
            spin[1:] = np.cumsum(0.5 * (omega[1:] + omega[:-1]) * np.diff(t)[:, None], axis=0)
        spin = np.mod(spin[idx], 2 * math.pi)
    else:
        spin = np.zeros((len(idx), 4))
    tns = ns[idx]
    for i, w in enumerate(WHEELS):
        _send_pose(rec, f"{world}/wheel_{w}", tns,
                   np.stack([wx[idx, i], wy[idx, i], np.full(len(idx), radius)], axis=1),
                   _quat_zy(yaw[idx], spin[:, i]))


def _send_body(rec, body: str, ns, x, y, z, yaw, pitch) -> None:
    _send_pose(rec, body, ns, np.stack([x, y, z], axis=1), _quat_zy(yaw, pitch))


def _chassis_frame(ch) -> tuple[dict, dict]:
    """The wheel centres in the body frame (x forward, y left) from the car's geometry."""
    a, b, half = ch.cg_to_front_m, ch.wheelbase_m - ch.cg_to_front_m, ch.track_m / 2
    return ({"fl": a, "fr": a, "rl": -b, "rr": -b},
            {"fl": half, "fr": -half, "rl": half, "rr": -half})


def _chassis_chunk(body: str, ch, bx: dict, by: dict, variant: int, label: str) -> Chunk:
    wheelbase = abs((bx["fl"] + bx["fr"]) / 2 - (bx["rl"] + bx["rr"]) / 2) or ch.wheelbase_m
    track = abs((by["fl"] + by["rl"]) / 2 - (by["fr"] + by["rr"]) / 2) or ch.track_m
    cx = sum(bx.values()) / 4
    return _static_chunk(
        f"{body}/chassis",
        rr.Boxes3D(
            centers=[[cx, 0.0, 0.05]],
            half_sizes=[[(wheelbase + 1.6) / 2, (track + 0.2) / 2, 0.35]],
            colors=[_shade((70, 110, 170), 0.0, variant)[:3] + [150]],
            fill_mode=rr.components.FillMode.Solid,
            labels=[label],
            show_labels=label != "vehicle",  # a run's name only where several share the view
        ),
    )


def _road_chunk(world: str, patches: list[Mapping[str, Any]], tr: Mapping[str, Any]
                ) -> Chunk | None:
    if not patches:
        return None
    half_w = 2.0
    if "wheel_y_m" in tr and len(tr["wheel_y_m"]):
        half_w = max(
            2.0, float(np.nanmax(np.abs(np.asarray(tr["wheel_y_m"], dtype=float)[0]))) + 1.0
        )
    # patches may be open-ended (start_m=-inf / end_m=inf): draw them over the driven range
    if "x_m" in tr and len(tr["x_m"]) and np.isfinite(tr["x_m"]).any():
        xs = np.asarray(tr["x_m"], dtype=float)
        lo, hi = float(np.nanmin(xs)) - 30.0, float(np.nanmax(xs)) + 30.0
    else:
        lo, hi = -50.0, 250.0
    centers, halves, colors, labels = [], [], [], []
    for p in patches:
        x0 = min(max(float(p["start_m"]), lo), hi)
        x1 = min(max(float(p["end_m"]), lo), hi)
        if not x1 > x0:
            continue
        side = str(p.get("side", "both")).lower()
        y0, y1 = {"left": (0.0, half_w), "right": (-half_w, 0.0)}.get(side, (-half_w, half_w))
        centers.append([(x0 + x1) / 2, (y0 + y1) / 2, -0.01])
        halves.append([abs(x1 - x0) / 2, (y1 - y0) / 2, 0.01])
        colors.append(list(_surface_rgb(p.get("surface", ""))) + [255])
        labels.append(f"{p.get('surface', '?')} mu={_fmt(float(p.get('peak_mu', float('nan'))))}")
    if not centers:
        return None
    return _static_chunk(
        f"{world}/road",
        rr.Boxes3D(
            centers=centers,
            half_sizes=halves,
            colors=colors,
            labels=labels,
            show_labels=False,  # side by side on a split road they overlap; see info/road
            fill_mode=rr.components.FillMode.Solid,
        ),
    )


# --- public API --------------------------------------------------------------------


def log_result(
    result: Any,
    rec: rr.RecordingStream,
    prefix: str = "",
    *,
    variant: int = 0,
    rate_3d_hz: float = RATE_3D_HZ,
) -> dict[str, str]:
    """Log one Result into ``rec`` under ``prefix`` (e.g. ``"coop/"``), by columns.

    ``variant`` picks the colour shade (0: first run, 1: second run of a compare, lighter
    and thinner). Returns entity path -> series name of the time series written.
    """
    if not isinstance(rec, rr.RecordingStream):
        raise TypeError(f"rec must be a rerun.RecordingStream, got {type(rec).__name__}")
    if "time_s" not in result.traces:
        raise ValueError("result.traces has no 'time_s'")
    p = _norm_prefix(prefix)
    t = np.asarray(result.traces["time_s"], dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"time_s must be 1-D, got shape {t.shape}")
    n = len(t)
    ns = _sim_time_ns(t)
    writer = SeriesWriter(rec, p, variant, [(t, _result_channels(result, n))])
    writer.statics()
    writer.push(0, n, final=True)
    written = writer.names()
    _log_3d(rec, result, p, ns, variant, rate_3d_hz)
    _log_texts(rec, p, result, written)
    return written


def _text_chunk(path: str, markdown: str) -> Chunk:
    return _static_chunk(path, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))


def _log_texts(rec: rr.RecordingStream, p: str, result: Any, written: Mapping[str, str]) -> None:
    docs = (("scenario", _scenario_md(result)), ("summary", _summary_md(result)),
            ("road", _road_md(getattr(result, "road_patches", []) or [])),
            ("channels", _channels_md(written)))
    rec.send_chunks([_text_chunk(f"{p}info/{name}", md) for name, md in docs])


# panel name -> relative entity paths (a wheel entity holds the four wheels' series)
def _panels() -> tuple[list[tuple[str, list[str]]], list[tuple[str, list[str]]]]:
    main = [
        ("speeds [km/h]", ["vehicle/speed", "wheel/speed"]),
        ("slip [-]", ["wheel/slip"]),
        ("pressure [bar]", ["booster/pressure_cmd", "booster/pressure", "wheel/pressure"]),
        ("brake torque [N·m]", ["wheel/brake_torque"]),
        ("motor torque [N·m]", ["wheel/motor_torque_cmd", "wheel/motor_torque"]),
        ("mu est / road mu [-]", ["controller/mu_est", "wheel/road_mu"]),
        ("T_limit [N·m]", ["controller/t_limit"]),
        ("ABS phase / mode", ["controller/abs_phase", "controller/mode"]),
    ]
    more = [
        ("accel / demand [m/s²]", ["vehicle/accel", "vehicle/demand_decel"]),
        ("Fz [N]", ["wheel/fz"]),
        ("Fx [N]", ["wheel/fx"]),
        ("Fy [N]", ["wheel/fy"]),
        ("yaw rate [rad/s]", ["vehicle/yaw_rate"]),
        ("ground speed [km/h]", ["vehicle/ground_speed"]),
        ("regen limit [W]", ["battery/regen_limit"]),
    ]
    return main, more


LEGEND_CORNERS = {"speeds [km/h]": "RightTop", "ground speed [km/h]": "RightTop"}
"""A panel's legend sits in a corner of its plot (rerun has no legend beside it): where a
stop leaves room. Speeds fall to zero, so their top right is empty; the other panels'
quantities rise to a plateau or cycle, and the bottom right (rerun's default) covers
least of them in the screenshots checked."""


EYE_DIRECTION = (-0.35, -0.8, 0.5)
"""From the framed point toward the 3D view's eye: behind the car (it drives along +x),
to its right and above (about 30 degrees down)."""


def blueprint(prefixes: Iterable[str] = ("",),
              path_extent_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
              ) -> rrb.Blueprint:
    """Time-series panels like the paper's Figs 17/18 (each overlays every prefix), 3D beside.

    The 3D view frames the path of the first run's car, ``path_extent_m`` = (x min,
    x max, y min, y max): its eye looks at the middle of it from :data:`EYE_DIRECTION`, far
    enough to see the whole path (at least 12 m: a short stop fills the view with the car),
    and tracks the car where the viewer does."""
    ps = [_norm_prefix(p) for p in prefixes] or [""]
    x_lo, x_hi, y_lo, y_hi = (float(v) for v in path_extent_m)
    cx, cy = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
    span = max(x_hi - x_lo, y_hi - y_lo) + 10.0  # the car's length and a margin
    dist = max(12.0, 0.75 * span)  # the path seen within +-34 degrees
    u = np.asarray(EYE_DIRECTION) / np.linalg.norm(EYE_DIRECTION)
    eye_pos = [cx + dist * u[0], cy + dist * u[1], dist * u[2]]
    main, more = _panels()

    def view(name: str, rel: list[str]) -> rrb.TimeSeriesView:
        # a legend property only where it is not the viewer's default (shown, bottom
        # right): each property is one more message in every file
        corner = LEGEND_CORNERS.get(name)
        return rrb.TimeSeriesView(
            name=name,
            origin="/",
            contents=[f"/{p}{r}" for p in ps for r in rel],
            plot_legend=None if corner is None else rrb.PlotLegend(corner=corner, visible=True),
            axis_x=rrb.TimeAxis(link="LinkToGlobal"),
        )

    fig = rrb.Grid(*[view(n, r) for n, r in main], grid_columns=2, name="Fig 17/18")
    extra = rrb.Grid(*[view(n, r) for n, r in more], grid_columns=2, name="more")
    scene = rrb.Spatial3DView(
        name="3D",
        origin="/",
        contents=[f"/{p}world/**" for p in ps],
        # without a position the viewer fits the whole scene (a road strip tens of metres
        # longer than the stop, seen from far away); rerun 0.41's viewer did not move the
        # eye with the tracked entity in a headless screenshot, hence the framing
        eye_controls=rrb.EyeControls3D(
            kind="Orbital",
            position=eye_pos,
            look_target=[cx, cy, 0.0],
            eye_up=[0.0, 0.0, 1.0],
            tracking_entity=f"/{ps[0]}world/vehicle",
        ),
    )
    docs = rrb.Tabs(
        *[
            rrb.TextDocumentView(
                name=f"{(p[:-1] + ' ') if p else ''}{doc}", origin=f"/{p}info/{doc}"
            )
            for doc in ("summary", "scenario", "road", "channels")
            for p in ps
        ],
        name="info",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(fig, extra, name="plots"),
            rrb.Vertical(scene, docs, row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )


_BLUEPRINTS: dict[tuple, rrb.Blueprint] = {}


def _make_blueprint(prefixes: list[str], extent: tuple[float, float, float, float]
                    ) -> rrb.Blueprint:
    """:func:`blueprint`, built once per process for each layout (prefixes and path
    extent; a Blueprint is not changed by writing it) and reused by later files."""
    key = (tuple(prefixes), tuple(float(v) for v in extent))
    bp = _BLUEPRINTS.get(key)
    if bp is None:
        if len(_BLUEPRINTS) > 64:  # a long batch of different stops: start over
            _BLUEPRINTS.clear()
        bp = _BLUEPRINTS[key] = blueprint(prefixes, extent)
    return bp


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


def path_extent(results: Any) -> tuple[float, float, float, float]:
    """(x min, x max, y min, y max) of the first run's path (zeros if its traces lack it)."""
    tr = _as_named(results)[0][1].traces
    try:
        x, y = np.asarray(tr["x_m"], dtype=float), np.asarray(tr["y_m"], dtype=float)
        ext = (float(np.nanmin(x)), float(np.nanmax(x)), float(np.nanmin(y)), float(np.nanmax(y)))
    except (KeyError, IndexError, TypeError, ValueError):
        return 0.0, 0.0, 0.0, 0.0
    return ext if all(math.isfinite(v) for v in ext) else (0.0, 0.0, 0.0, 0.0)


def expected_extent(scenario: Any) -> tuple[float, float, float, float]:
    """The path extent a straight stop of ``scenario`` is expected to have, for a live view
    (made before the run): from the start, ``v0 t_brake + v0^2 / (2 a)`` along x, ``a`` the
    demand or the least road peak mu times g, whichever is less."""
    try:
        v0 = float(scenario.speed_mps)
        a = float(scenario.demand_decel_mps2)
        mus = [float(p["peak_mu"]) for p in scenario.road.to_dicts()]
        a = min([a] + [m * 9.81 for m in mus if m > 0])
        length = v0 * float(scenario.brake_start_s) + v0 * v0 / (2.0 * a)
    except (AttributeError, KeyError, TypeError, ValueError, ZeroDivisionError):
        return 0.0, 0.0, 0.0, 0.0
    return (0.0, length, 0.0, 0.0) if math.isfinite(length) and length > 0 else (0.0,) * 4


def _new_recording(named: list[tuple[str, Any]]) -> rr.RecordingStream:
    # explicit stream, never made the global/thread default, so recordings don't mix
    return rr.RecordingStream(
        APPLICATION_ID, recording_id=uuid.uuid4(), make_default=False, make_thread_default=False
    )


def _start(rec: rr.RecordingStream, prefixes: list[str]) -> None:
    rec.send_recording_name(" vs ".join(p[:-1] for p in prefixes) if prefixes[0] else "mjcoop run")
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def _log_all(rec: rr.RecordingStream, named: list[tuple[str, Any]]) -> None:
    _start(rec, [p for p, _ in named])
    for i, (p, r) in enumerate(named):
        log_result(r, rec, p, variant=i)


def save_rrd(results: Any, path: str | os.PathLike[str], *, blueprint: bool = True) -> Path:
    """Write one Result, or a dict name -> Result (prefix ``name/``), to an .rrd file.

    The default blueprint (:func:`blueprint`) goes into the file unless ``blueprint=False``.
    Nothing is spawned and nothing touches the network.
    """
    named = _as_named(results)
    out = Path(path)
    # written whole or not at all: a temporary file beside the target, renamed at the end
    with atomic_path(out) as tmp:
        rec = _new_recording(named)
        bp = _make_blueprint([p for p, _ in named], path_extent(results)) if blueprint else None
        rec.save(tmp, default_blueprint=bp)
        try:
            _log_all(rec, named)
        finally:
            rec.flush()
            rec.disconnect()  # closes the file sink and writes the footer
    return out


def stream(
    results: Any, *, spawn: bool = False, connect_url: str | None = None,
    flush_timeout_s: float | None = None,
) -> rr.RecordingStream:
    """Send to a live viewer: ``spawn=True`` starts one (``rerun`` on PATH); otherwise
    connect over gRPC to ``connect_url`` (None: the SDK's default,
    ``rerun+http://127.0.0.1:9876/proxy``). Returns the recording stream.
    ``flush_timeout_s``: give up (rerun raises RuntimeError) if the viewer has not taken
    everything by then; None waits as long as it takes.
    """
    if spawn and connect_url is not None:
        raise ValueError("pass spawn=True or connect_url, not both")
    if connect_url is not None and not isinstance(connect_url, str):
        raise TypeError(f"connect_url must be a str, got {type(connect_url).__name__}")
    named = _as_named(results)
    rec = _new_recording(named)
    bp = blueprint([p for p, _ in named], path_extent(results))
    if spawn:
        rec.spawn(default_blueprint=bp)
    else:
        rec.connect_grpc(connect_url, default_blueprint=bp)
    # a viewer keeps the last layout per application id; make this one active
    rec.send_blueprint(bp, make_active=True, make_default=True)
    _log_all(rec, named)
    if flush_timeout_s is None:
        rec.flush()
    else:
        rec.flush(timeout_sec=flush_timeout_s)
    return rec


# --- live view -----------------------------------------------------------------------

LIVE_RATE_HZ = 10.0
"""How often a live view starts sending what a running run recorded since the last time."""


class LiveStream:
    """A viewer that shows runs while they run: one recording, connected before the
    first run, with the layout of :func:`blueprint` for ``names`` (None: one run, no
    prefix; else one prefix per name, as :func:`save_rrd` of a dict).

    :meth:`observer` gives each run its ``RunOptions.observer``; its ``idle(until)`` is
    the realtime pacer's idle task (``hil.runner.run_hil``): it sends the rows recorded
    since its last round, at most ``rate_hz`` rounds a second, in pieces (one entity's
    new rows each) and starts a piece only if the longest piece seen so far fits before
    ``until``. :meth:`finish` sends the rest from the finished :class:`Result` s (the last
    rows, the 3D scene's path and road, the texts), so the viewer ends with the same
    content as :func:`stream` sends, except that a controller's signals are stored on
    their own time base.
    """

    def __init__(self, connect_url: str, names: Iterable[str] | None = None, *,
                 rate_hz: float = LIVE_RATE_HZ,
                 path_extent_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)):
        if not isinstance(connect_url, str):
            raise TypeError(f"connect_url must be a str, got {type(connect_url).__name__}")
        self.prefixes = [""] if names is None else [_clean(n) + "/" for n in names]
        self.rate_hz = float(rate_hz)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(),
                                      make_default=False, make_thread_default=False)
        bp = blueprint(self.prefixes, path_extent_m)  # e.g. expected_extent(scenario)
        self.rec.connect_grpc(connect_url, default_blueprint=bp)
        self.rec.send_blueprint(bp, make_active=True, make_default=True)
        _start(self.rec, self.prefixes)
        self.observers: dict[str, _LiveObserver] = {}

    def observer(self, name: str | None = None) -> _LiveObserver:
        """The observer of the run ``name`` (one of ``names``; None when made without)."""
        p = "" if name is None else _clean(name) + "/"
        if p not in self.prefixes:
            raise ValueError(f"live view: no run {name!r} (made for {self.prefixes})")
        obs = self.observers[p] = _LiveObserver(self.rec, p, self.prefixes.index(p),
                                                self.rate_hz)
        return obs

    def finish(self, results: Any, flush_timeout_s: float | None = None) -> None:
        """The finished runs (a Result, or a dict name -> Result like :meth:`save_rrd`'s):
        what was not sent live, then flush and disconnect."""
        for p, r in _as_named(results):
            obs = self.observers.get(p)
            if obs is None or obs.live is None:  # not run live (e.g. lockstep): all of it
                log_result(r, self.rec, p, variant=self.prefixes.index(p)
                           if p in self.prefixes else 0)
            else:
                obs.finish(r)
        if flush_timeout_s is None:
            self.rec.flush()
        else:
            self.rec.flush(timeout_sec=flush_timeout_s)
        self.rec.disconnect()


class _LiveObserver:
    """One run's live sender (see :class:`LiveStream`)."""

    FIRST_PIECE_S = 300e-6
    """The cost assumed for a piece before one has been timed."""
    MARGIN = 1.25
    """A piece starts only if ``MARGIN`` times its typical cost fits before ``until``."""

    def __init__(self, rec: rr.RecordingStream, prefix: str, variant: int, rate_hz: float):
        self.rec = rec
        self.prefix = prefix
        self.variant = variant
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.live = None
        self.writer: SeriesWriter | None = None
        self._queue: list[tuple[int, int]] = []
        self._next_s = 0.0
        self.piece_s = None
        """Each piece's typical cost so far (s), by group; the last: the vehicle's 3D."""
        self.rounds = 0
        self.pieces = 0
        self.body_sent = 0  # vehicle transforms sent for the rows below this one

    def start(self, live) -> None:
        """Called by the loop before the first step (``live``: a ``LiveRun``): the series'
        styles, the road and the chassis, before the clock starts."""
        self.live = live
        n_p, n_c = len(live.plant_time_s), len(live.controller_time_s)
        plant = _channels(live.plant, live.units, PLANT_CHANNELS, "other", n_p, _PLANT_PATHS,
                          copy=False)
        ctrl = _channels(live.controller, live.units, None, "controller", n_c,
                         _CONTROLLER_PATHS, copy=False)
        # one group per entity: each is a piece of its own, sent up to its own row
        groups = [(live.plant_time_s, [c]) for c in plant]
        self._ctrl0 = len(groups)
        groups += [(live.controller_time_s, [c]) for c in ctrl]
        self.writer = SeriesWriter(self.rec, self.prefix, self.variant, groups)
        self.writer.statics()
        # sent while the run runs: the series of the main panels (Fig 17/18); the rest
        # (the "more" tab, the series no panel shows) waits for finish()
        shown = {r for _, rels in _panels()[0] for r in rels}
        self._live_groups = [g for g, (_, (c,)) in enumerate(groups) if c.path in shown]
        self.piece_s = np.full(len(groups) + 1, self.FIRST_PIECE_S)
        world = f"{self.prefix}world"
        sc = live.scenario
        ch = sc.vehicle.chassis
        bx, by = _chassis_frame(ch)
        road = _road_chunk(world, sc.road.to_dicts(), {})
        self.rec.send_chunks([_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
                              _chassis_chunk(f"{world}/vehicle", ch, bx, by, self.variant,
                                             self.prefix[:-1] or "vehicle"),
                              *([] if road is None else [road])])
        dt = sc.vehicle.sim.timestep_s
        self._body_stride = max(1, round((1.0 / RATE_3D_HZ) / dt))
        self._body = tuple(live.plant[k] for k in ("x_m", "y_m", "z_m", "yaw_rad", "pitch_rad"))

    def idle(self, until: float) -> None:
        """The pacer's idle task: send pieces while the longest one seen fits before
        ``until`` (a ``time.perf_counter()``)."""
        clock = _perf_counter
        now = clock()
        if not self._queue:
            if now < self._next_s or self.live is None:
                return
            self._next_s = now + self.period_s
            n_p, n_c = self.live.plant_rows(), self.live.controller_rows()
            c0 = self._ctrl0
            self._queue = [(g, n_p if g < c0 else n_c) for g in self._live_groups]
            self._queue.append((-1, n_p))
            self._queue.reverse()  # popped from the end: in group order
            self.rounds += 1
        est = self.piece_s
        while self._queue:
            g, rows = self._queue[-1]
            if now + self.MARGIN * est[g] > until:
                return
            self._queue.pop()
            if g < 0:
                self._send_body(rows)
            else:
                self.writer.push(g, rows)
            t = clock()
            # each entity's typical cost (a moving average); a piece the OS preempted
            # counts as two typical ones, so that one preemption does not starve the view
            est[g] = 0.8 * est[g] + 0.2 * min(t - now, 2.0 * est[g])
            self.pieces += 1
            now = t

    def _send_body(self, rows: int) -> None:
        """The vehicle's transforms at the 3D rate (the rows at multiples of the stride,
        as :func:`_log_3d` picks them), up to ``rows`` (the camera follows the car)."""
        s = self._body_stride
        i0 = -(-self.body_sent // s) * s
        if i0 >= rows:
            return
        idx = np.arange(i0, rows, s)
        x, y, z, yaw, pitch = (a[idx] for a in self._body)
        _send_body(self.rec, f"{self.prefix}world/vehicle", _sim_time_ns(self.live.plant_time_s[idx]),
                   x, y, z, yaw, pitch)
        self.body_sent = int(idx[-1]) + 1

    def finish(self, result: Any) -> None:
        """After the run: the last rows, the 3D scene's rest, the texts."""
        live, w = self.live, self.writer
        n_p, n_c = live.plant_rows(), live.controller_rows()
        for g in range(len(w.groups)):
            w.push(g, n_p if g < self._ctrl0 else n_c, final=True)
        ns = _sim_time_ns(np.asarray(result.traces["time_s"], dtype=np.float64))
        _log_3d(self.rec, result, self.prefix, ns, self.variant, RATE_3D_HZ,
                body_from=self.body_sent)
        _log_texts(self.rec, self.prefix, result, w.names())
