"""Reading .rrd files back with rerun's own reader, for the tests.

References are independent of mjcoop.outputs.rerun: time stamps are computed from
``time_s`` here, and latest-at (a logged value holds until the next one) is written
out with numpy.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

TIMELINE = "sim_time"


def assert_rrd_verifies(path: Path) -> None:
    """`rerun rrd verify` (the CLI bundled with rerun-sdk; `python -m rerun` runs that
    binary) accepts the file. Telemetry and the CLI's analytics stay off."""
    proc = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)], capture_output=True,
        text=True, timeout=60, env={**os.environ, "TELEMETRY_ENABLED": "false", "CI": "true"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verified without error" in proc.stdout + proc.stderr


def _chunks(path: Path, entity: str) -> list:
    return [ch for ch in RrdReader(path).stream() if ch.entity_path == entity]


def _read_series(
    path: Path, entity: str, component: str = "Scalars:scalars", instance: int | None = None,
    width: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time in ns, values) of one entity's temporal component, sorted by time;
    ``instance``: which of the series of an entity of ``width`` series (a four-wheel
    entity: 0..3 = fl fr rl rr; the car's position: 0..2 = x y z)."""
    times, values = [], []
    for ch in _chunks(path, entity):
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        if component not in rb.schema.names:
            continue
        col = rb.column(component)
        lens = np.diff(np.asarray(col.offsets))
        per_row = 1 if instance is None else width
        assert np.all(lens == per_row), f"{entity}: expected {per_row} scalar(s) per row"
        times.append(rb.column(TIMELINE).cast(pa.int64()).to_numpy())
        flat = np.asarray(col.flatten().to_numpy(zero_copy_only=False))
        values.append(flat if instance is None else flat.reshape(-1, width)[:, instance])
    assert times, f"no temporal data for {entity} in {path}"
    t = np.concatenate(times)
    v = np.concatenate(values)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _read_static(path: Path, entity: str, component: str):
    for ch in _chunks(path, entity):
        if ch.is_static:
            rb = ch.to_record_batch()
            if component in rb.schema.names:
                return rb.column(component)[0].as_py()
    raise AssertionError(f"no static {component} on {entity}")


def _expected_ns(t: np.ndarray) -> np.ndarray:
    return np.array([round(float(x) * 1e9) for x in t], dtype=np.int64)


def _latest_at(ns_stored: np.ndarray, vals: np.ndarray, ns_query: np.ndarray) -> np.ndarray:
    """Rerun's latest-at semantics, written out: at each query time, the value logged
    last at or before it."""
    i = np.searchsorted(ns_stored, ns_query, side="right") - 1
    assert np.all(i >= 0), "a query time precedes the first stored sample"
    return vals[i]


def assert_round_trip(path: Path, entity: str, t: np.ndarray, ref: np.ndarray,
                      *, ends_at_last: bool = True, instance: int | None = None,
                      width: int = 4) -> int:
    """The stored samples of ``entity`` are the trace's own (time stamps exact, values
    exact), start at its first row and end at its last (``ends_at_last=False``: a
    controller's signal, logged at its own period, ends at its last period), and read
    back with latest-at give the whole trace sample by sample (``instance``: one series
    of an entity of ``width`` series). Returns the number of stored samples."""
    ns_ref = _expected_ns(t)
    ns, vals = _read_series(path, entity, instance=instance, width=width)
    assert ns[0] == ns_ref[0], entity
    assert ns[-1] == ns_ref[-1] if ends_at_last else ns[-1] <= ns_ref[-1], entity
    pos = np.searchsorted(ns_ref, ns)
    assert np.all(pos < len(ns_ref)), entity
    np.testing.assert_array_equal(ns_ref[pos], ns, err_msg=f"{entity}: foreign time stamps")
    assert np.all(np.diff(ns) > 0), entity
    np.testing.assert_array_equal(vals, ref[pos], err_msg=entity)
    np.testing.assert_array_equal(_latest_at(ns, vals, ns_ref), ref, err_msg=entity)
    return len(ns)


