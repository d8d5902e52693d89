"""Trace files: a :class:`~mjcoop.sim.result.Result`'s traces as CSV, Parquet, MDF4 or MAT.

``--trace FILE`` picks the format by the file's suffix (:data:`FORMATS`). Every format
holds every sample of every trace exactly (float64, nothing rounded), each trace's
unit in the file's own metadata, and the scenario and summary beside the data:

* ``.csv``: one column per series (a per-wheel trace is four columns ``NAME_fl`` ..
  ``NAME_rr``, a controller signal ``controller_NAME``), the names in the first row and
  the units in the second (``pandas.read_csv(f, header=[0, 1])``, MATLAB's
  ``readtable(f, 'VariableNamesLine', 1, 'VariableUnitsLine', 2)``), quoted by the
  :mod:`csv` module where a unit holds a comma; numbers in Python's shortest form that
  reads back to the same double. CSV has no place for the scenario and summary.
* ``.parquet``: the same columns; each field's metadata holds ``unit``, ``description``,
  ``trace`` (the :class:`Result` key) and ``wheel``; the schema's metadata holds
  ``mjcoop.scenario`` and ``mjcoop.summary`` (JSON) and ``mjcoop.version``.
* ``.mf4`` (ASAM MDF 4.10, through asammdf): one channel group per source and rate,
  each with its own time master: the plant at the physics step, the actuator blocks'
  outputs at their period, the controller's signals and commands at the controller's
  period (:func:`rate_groups`; a channel joins a slower group only where that group's
  samples, held, give back every physics-step sample). Channel names as the CSV
  columns, units and descriptions in each channel's unit and comment; the file
  header's comment holds a readable summary and, as common properties, ``scenario``
  and ``summary`` (JSON).
* ``.mat`` (MATLAB 5, through scipy.io): structs ``traces`` and ``controller_traces``
  (the :class:`Result` attributes: n x 1 or n x 4 arrays, wheels fl fr rl rr), the
  structs ``units`` and ``descriptions`` with the same fields, ``summary`` (a struct;
  null values NaN) and ``scenario_json`` (``jsondecode`` it).

Each file is written whole or not at all (:func:`mjcoop.outputs.files.atomic_open`). Read them
with the formats' own libraries (pyarrow, asammdf, scipy.io.loadmat, csv or pandas).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjcoop import package_version
from mjcoop.errors import InputError
from mjcoop.outputs.files import atomic_open, check_target
from mjcoop.outputs.text import dumps, format_summary
from mjcoop.sim.result import PLANT_CHANNELS, WHEELS, Result

FORMATS = {".csv": None, ".parquet": "pyarrow", ".mf4": "asammdf", ".mat": "scipy"}
"""Trace suffix -> the library it needs (None: the standard library)."""

@dataclass(frozen=True)
class Column:
    """One series of a trace file: a scalar trace, or one wheel of a per-wheel one."""

    name: str  # the column / channel name: "slip_fl", "controller_mu_est_fl", "time_s"
    trace: str  # the key in Result.all_traces(): "slip", "controller_mu_est"
    wheel: str | None  # "fl" .. "rr" for a per-wheel trace
    unit: str
    description: str
    values: np.ndarray  # (n,) float64


def columns(res: Result) -> list[Column]:
    """The traces of ``res`` as flat series, plant first (``time_s`` the first of
    all), then the controller's signals."""
    ctrl = res.summary.get("controller", "controller")
    out = []
    for key, arr in res.all_traces().items():
        unit = res.units.get(key, "")
        if key.startswith("controller_") and key not in PLANT_CHANNELS:
            desc = f"signal {key[len('controller_'):]} of the {ctrl} controller"
        else:
            desc = PLANT_CHANNELS.get(key, ("", False, ""))[2]
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim == 1:
            out.append(Column(key, key, None, unit, desc, arr))
        else:
            for i, w in enumerate(WHEELS):
                out.append(Column(f"{key}_{w}", key, w, unit, f"{desc} ({w})" if desc else w,
                                  arr[:, i]))
    return out


def check_trace_target(path: Path, option: str = "--trace") -> None:
    """Before a run: a supported suffix, its library installed, a writable place."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"{option}: the file name must end in .csv, .parquet, .mf4 or .mat, "
                         f"got {path.name}")
    module = FORMATS[suffix]
    if module is not None:
        import importlib.util

        if importlib.util.find_spec(module) is None:
            raise InputError(f"{option}: writing {suffix} needs {module}, which is not "
                             f"installed (pip install \"mjcoop[export]\")")
    check_target(path, option)


def write_trace(res: Result, path: str | Path) -> Path:
    """Write the traces of ``res`` to ``path`` in the format its suffix names
    (:data:`FORMATS`), whole or not at all. Returns the path."""
    path = Path(path)
    writer = {".csv": write_csv, ".parquet": write_parquet, ".mf4": write_mf4,
              ".mat": write_mat}.get(path.suffix.lower())
    if writer is None:
        raise InputError(f"trace: the file name must end in .csv, .parquet, .mf4 or .mat, "
                         f"got {path.name}")
    writer(res, path)
    return path


_json = dumps  # the one JSON of results: NaN and infinity as null
_version = package_version


# ------------------------------------------------------------------ CSV


def write_csv(res: Result, path: str | Path) -> None:
    """CSV: names in the first row, units in the second, then one row per sample."""
    cols = columns(res)
    mat = np.column_stack([c.values for c in cols])
    with atomic_open(Path(path), "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow([c.name for c in cols])
        w.writerow([c.unit for c in cols])
        # Python floats: str() is the shortest text that reads back to the same double
        w.writerows(mat.tolist())


# ------------------------------------------------------------------ Parquet


def write_parquet(res: Result, path: str | Path) -> None:
    """Parquet: one float64 column per series; units in the fields' metadata."""
    import pyarrow as pa  # lazy: start-up time
    import pyarrow.parquet as pq  # lazy: start-up time

    fields, arrays = [], []
    for c in columns(res):
        meta = {"unit": c.unit, "description": c.description, "trace": c.trace,
                "wheel": c.wheel or ""}
        fields.append(pa.field(c.name, pa.float64(), nullable=False, metadata=meta))
        arrays.append(pa.array(c.values, type=pa.float64()))
    schema = pa.schema(fields, metadata={
        "mjcoop.version": _version(),
        "mjcoop.scenario": _json(res.scenario.to_dict()),
        "mjcoop.summary": _json(res.summary),
    })
    table = pa.Table.from_arrays(arrays, schema=schema)
    with atomic_open(Path(path), "wb") as fh:
        pq.write_table(table, fh, compression="zstd")


# ------------------------------------------------------------------ MDF4


@dataclass(frozen=True)
class RateGroup:
    """Channels sampled every ``every`` physics steps (rows ``0, every, 2 every, ..``)."""

    name: str
    period_s: float
    every: int
    columns: tuple[Column, ...]

    def rows(self, n: int) -> np.ndarray:
        return np.arange(0, n, self.every)


# plant traces that are the 200 Hz blocks' outputs, and the controller's commands:
# candidates for the slower groups, each checked against every physics-step sample
_ACTUATOR_TRACES = ("booster_pressure_pa", "motor_torque_nm")
_COMMAND_TRACES = ("booster_pressure_cmd_pa", "motor_torque_cmd_nm", "caliper_pressure_pa")


def _held(values: np.ndarray, every: int) -> bool:
    """``values`` sampled every ``every`` rows and held gives back every sample."""
    idx = (np.arange(len(values)) // every) * every
    return bool(np.array_equal(values[idx], values, equal_nan=True))


def _steps(period_s: float | None, dt: float) -> int:
    if period_s is None:
        return 1
    k = int(round(period_s / dt))
    return k if k >= 1 and abs(period_s / dt - k) < 1e-6 * k else 1


def rate_groups(res: Result) -> list[RateGroup]:
    """The MDF channel groups of ``res``: ``plant`` at the physics step; ``actuators``
    (the blocks' outputs) at the blocks' period; the controller's signals, with its
    commands, at the controller's period. A command or block output that is not held
    over that period stays in ``plant``; a controller whose signals change between
    its steps (or whose period is not known) gets its group at the physics step.
    ``time_s`` is each group's master, not a channel of it. Empty groups are left out."""
    dt = res.scenario.vehicle.sim.timestep_s
    act_every = _steps(res.scenario.vehicle.sim.actuator_period_s, dt)
    ctl_every = _steps(res.controller_period_s, dt)
    signals = [c for c in columns(res) if c.trace.startswith("controller_")]
    if not all(_held(c.values, ctl_every) for c in signals):
        ctl_every = 1
    plant, act, ctl = [], [], list(signals)
    for c in columns(res):
        if c.name == "time_s" or c.trace.startswith("controller_"):
            continue
        if c.trace in _COMMAND_TRACES and ctl_every > 1 and _held(c.values, ctl_every):
            ctl.append(c)
        elif c.trace in _ACTUATOR_TRACES and act_every > 1 and _held(c.values, act_every):
            act.append(c)
        else:
            plant.append(c)
    groups = [RateGroup("plant", dt, 1, tuple(plant))]
    if act:
        groups.append(RateGroup("actuators", act_every * dt, act_every, tuple(act)))
    if ctl:
        name = f"controller {res.summary.get('controller', '')}".strip()
        groups.append(RateGroup(name, ctl_every * dt, ctl_every, tuple(ctl)))
    return groups


def _header_xml(res: Result) -> str:
    """The MDF header comment: a readable summary (TX) and, as common properties, the
    scenario and summary as JSON."""
    import xml.etree.ElementTree as ET

    root = ET.Element("HDcomment")
    ET.SubElement(root, "TX").text = (f"mjcoop {_version()} run\n" + format_summary(res.summary))
    props = ET.SubElement(root, "common_properties")
    for key, value in (("tool", "mjcoop"), ("version", _version()),
                       ("scenario", _json(res.scenario.to_dict())),
                       ("summary", _json(res.summary))):
        ET.SubElement(props, "e", name=key).text = value
    return ET.tostring(root, encoding="unicode")


def write_mf4(res: Result, path: str | Path) -> None:
    """ASAM MDF 4.10: one channel group per source and rate (:func:`rate_groups`)."""
    from asammdf import MDF, Signal  # lazy: start-up time

    t = res.time_s
    mdf = MDF(version="4.10")
    try:
        mdf.header.comment = _header_xml(res)
        for g in rate_groups(res):
            rows = g.rows(len(t))
            ts = t[rows]
            sigs = [Signal(samples=np.ascontiguousarray(c.values[rows]), timestamps=ts,
                           name=c.name, unit=c.unit, comment=c.description,
                           master_metadata=("time_s", 1))
                    for c in g.columns]
            if sigs:
                mdf.append(sigs, acq_name=g.name, common_timebase=True,
                           comment=f"{g.name}, every {g.period_s * 1e3:g} ms")
        # a file object: asammdf would give a path of another suffix its own ".mf4"
        with atomic_open(Path(path), "w+b") as fh:
            mdf.save(fh, overwrite=True)
    finally:
        mdf.close()


# ------------------------------------------------------------------ MAT


def _mat_value(v):
    """A JSON value for savemat: null -> NaN, objects -> structs, lists -> cells."""
    if v is None:
        return math.nan
    if isinstance(v, dict):
        return {k: _mat_value(x) for k, x in v.items()}
    if isinstance(v, list):
        return np.array([_mat_value(x) for x in v], dtype=object)
    return v


def write_mat(res: Result, path: str | Path) -> None:
    """MATLAB 5 MAT file: structs of the traces, their units and descriptions."""
    import scipy.io  # lazy: start-up time

    def struct(traces: dict, prefix: str = ""):
        data, units, desc = {}, {}, {}
        for k, v in traces.items():
            key = prefix + k
            arr = np.asarray(v, dtype=np.float64)
            data[k] = arr.reshape(-1, 1) if arr.ndim == 1 else arr
            units[k] = res.units.get(key, "")
            desc[k] = (PLANT_CHANNELS.get(key, ("", False, ""))[2] if not prefix else
                       f"signal {k} of the {res.summary.get('controller', '')} controller")
        return data, units, desc

    tr, tu, td = struct(res.traces)
    ct, cu, cd = struct(res.controller_traces, "controller_")
    doc = {
        "traces": tr,
        "controller_traces": ct,
        "units": {"traces": tu, "controller_traces": cu},
        "descriptions": {"traces": td, "controller_traces": cd},
        "wheels": np.array(WHEELS, dtype=object),
        "summary": _mat_value(json.loads(_json(res.summary))),
        "scenario_json": _json(res.scenario.to_dict()),
        "mjcoop_version": _version(),
    }
    with atomic_open(Path(path), "wb") as fh:  # a file object: savemat would add ".mat"
        scipy.io.savemat(fh, doc, long_field_names=True, do_compression=True,
                         oned_as="column")


# ------------------------------------------------------------------ reading back


@dataclass
class TraceFile:
    """A trace file read back: what a figure needs of a run (``traces``, the controller's
    ``controller_traces``, ``units``, and the ``summary`` and ``scenario`` dicts the file
    carries; empty for a CSV file, which holds the series only)."""

    path: Path
    traces: dict
    controller_traces: dict
    units: dict
    summary: dict
    scenario: dict


def _regroup(series: dict[str, np.ndarray], units: dict[str, str]) -> tuple[dict, dict, dict]:
    """Flat series ("slip_fl" .. "slip_rr", "controller_mu_est_fl", ...) back into the
    traces of a Result: per-wheel ones as (n, 4)."""
    plant, ctrl, out_units = {}, {}, {}
    names = list(series)
    done = set()
    for name in names:
        if name in done:
            continue
        stem, _, wheel = name.rpartition("_")
        if wheel in WHEELS and all(f"{stem}_{w}" in series for w in WHEELS):
            arr = np.column_stack([series[f"{stem}_{w}"] for w in WHEELS])
            done.update(f"{stem}_{w}" for w in WHEELS)
            key, unit = stem, units.get(f"{stem}_fl", "")
        else:
            arr, key, unit = series[name], name, units.get(name, "")
            done.add(name)
        out_units[key] = unit
        if key.startswith("controller_") and key not in PLANT_CHANNELS:
            ctrl[key[len("controller_"):]] = arr
        else:
            plant[key] = arr
    return plant, ctrl, out_units


def read_trace(path: str | Path) -> TraceFile:
    """Read a trace file that :func:`write_trace` wrote (by its suffix), or
    :class:`InputError` saying why it cannot be read."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"trace: {path.name}: the file name must end in .csv, .parquet, "
                         f".mf4 or .mat")
    if not path.is_file():
        raise InputError(f"trace: {path} does not exist")
    try:
        series, units, summary, scenario = _READERS[suffix](path)
    except InputError:
        raise
    except Exception as exc:  # the format libraries raise their own kinds on a bad file
        raise InputError(f"trace: cannot read {path} as {suffix[1:]}: {exc}") from None
    if "time_s" not in series:
        raise InputError(f"trace: {path} has no time_s series (not an mjcoop trace file)")
    plant, ctrl, out_units = _regroup(series, units)
    return TraceFile(path, plant, ctrl, out_units, summary, scenario)


def _read_csv(path: Path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 3:
        raise InputError(f"trace: {path} has no samples (names, units, then rows)")
    names, unit_row = rows[0], rows[1]
    data = np.array(rows[2:], dtype=np.float64)
    return ({n: data[:, i] for i, n in enumerate(names)}, dict(zip(names, unit_row)), {}, {})


def _read_parquet(path: Path):
    import pyarrow.parquet as pq  # lazy: start-up time

    table = pq.read_table(path)
    series, units = {}, {}
    for f in table.schema:
        series[f.name] = table.column(f.name).to_numpy()
        units[f.name] = (f.metadata or {}).get(b"unit", b"").decode()
    meta = table.schema.metadata or {}
    summary = json.loads(meta.get(b"mjcoop.summary", b"{}"))
    scenario = json.loads(meta.get(b"mjcoop.scenario", b"{}"))
    return series, units, summary, scenario


def _read_mf4(path: Path):
    from asammdf import MDF  # lazy: start-up time

    series, units = {}, {}
    with MDF(str(path)) as mdf:
        summary, scenario = _header_json(mdf.header.comment)
        time_s = None
        for group_index, group in enumerate(mdf.groups):
            for ch_index, ch in enumerate(group.channels):
                if ch.name == "time_s":
                    continue
                sig = mdf.get(ch.name, group_index, ch_index)
                if time_s is None or len(sig.timestamps) > len(time_s):
                    time_s = np.asarray(sig.timestamps, dtype=np.float64)
                series[ch.name] = (np.asarray(sig.timestamps), np.asarray(sig.samples, float))
                units[ch.name] = sig.unit
    if time_s is None:
        raise InputError(f"trace: {path} holds no channels")
    # the slower groups are held between their samples: back onto the fastest time base
    out = {"time_s": time_s}
    for name, (ts, values) in series.items():
        idx = np.clip(np.searchsorted(ts, time_s + 1e-12, side="right") - 1, 0, len(ts) - 1)
        out[name] = values[idx]
    units["time_s"] = "s"
    return out, units, summary, scenario


def _header_json(comment: str) -> tuple[dict, dict]:
    """The summary and scenario JSON of :func:`_header_xml`'s common properties."""
    import xml.etree.ElementTree as ET  # lazy: start-up time

    try:
        root = ET.fromstring(comment)
    except ET.ParseError:
        return {}, {}
    props = {e.get("name"): e.text or "" for e in root.iter("e")}
    try:
        return json.loads(props.get("summary", "{}")), json.loads(props.get("scenario", "{}"))
    except ValueError:
        return {}, {}


def _read_mat(path: Path):
    import scipy.io  # lazy: start-up time

    doc = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    series, units = {}, {}
    for group, prefix in (("traces", ""), ("controller_traces", "controller_")):
        st = doc.get(group)
        ust = getattr(doc.get("units"), group, None)
        for name in getattr(st, "_fieldnames", []) or []:
            arr = np.asarray(getattr(st, name), dtype=np.float64)
            unit = str(getattr(ust, name, "")) if ust is not None else ""
            if arr.ndim == 2 and arr.shape[1] == 4:
                for i, w in enumerate(WHEELS):
                    series[f"{prefix}{name}_{w}"] = arr[:, i]
                    units[f"{prefix}{name}_{w}"] = unit
            else:
                series[f"{prefix}{name}"] = arr.ravel()
                units[f"{prefix}{name}"] = unit
    scenario = json.loads(str(doc.get("scenario_json", "{}")))
    return series, units, {}, scenario


_READERS = {".csv": _read_csv, ".parquet": _read_parquet, ".mf4": _read_mf4, ".mat": _read_mat}
