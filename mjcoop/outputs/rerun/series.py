"""A run's time series sent to rerun by columns: the channels of a Result, their Arrow
columns, and the change-point writer.

Held values are stored at their changes only, which is lossless under rerun's latest-at
semantics."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk

from mjcoop.channels import CHANNELS
from mjcoop.outputs.rerun.style import (
    _CONTROLLER_PATHS,
    _DISPLAY_UNITS,
    _PLANT_PATHS,
    _UNIT_PRETTY,
    TIMELINE,
    _group_style,
    _norm_prefix,
    _series_style,
    _sim_time_ns,
    _stem,
    _unit_of,
)
from mjcoop.sim.result import PLANT_CHANNELS, WHEELS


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


def _static_chunk(path: str, arch: Any) -> Chunk:
    """A static archetype as a chunk, to be sent with others in one ``send_chunks``."""
    return Chunk.from_columns(path, [], [_Static(b.component_descriptor(), b.as_arrow_array())
                                         for b in arch.as_component_batches()])
