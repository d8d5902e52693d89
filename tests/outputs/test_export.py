"""Trace files (mjcoop/outputs/export.py): each format read back by its own library gives every
trace of the run sample for sample, with its unit, for every controller's traces.

The reference is the run's own in-memory ``Result`` (``traces``, ``controller_traces``,
``units``); the readers are the formats' libraries (csv and pandas, pyarrow, asammdf,
scipy.io), not mjcoop code. Runs are short (40 km/h) to keep the file fast.
"""

from __future__ import annotations

import csv
import io
import json
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mjcoop.cli import dumps, main
from mjcoop.inputs.scenario import Scenario
from mjcoop.outputs import export
from mjcoop.outputs.files import atomic_path
from mjcoop.sim.loop import run
from mjcoop.sim.result import WHEELS

CONTROLLERS = ("none", "abs", "coop")
FORMATS = (".csv", ".parquet", ".mf4", ".mat")


@pytest.fixture(scope="module")
def results():
    return {c: run(Scenario(speed_kmh=40.0, road="mu=0.5", controller=c)) for c in CONTROLLERS}


def assert_same_traces(res, column):
    """``column(name)`` -> the samples stored under a flat name; every trace of ``res``
    (per-wheel ones as NAME_fl .. NAME_rr) must come back exactly."""
    for key, arr in res.all_traces().items():
        if arr.ndim == 1:
            got = column(key)
        else:
            got = np.column_stack([column(f"{key}_{w}") for w in WHEELS])
        assert got.shape == arr.shape, key
        assert np.array_equal(got, arr, equal_nan=True), key


def flat_units(res):
    out = {}
    for key, arr in res.all_traces().items():
        for name in ([key] if arr.ndim == 1 else [f"{key}_{w}" for w in WHEELS]):
            out[name] = res.units[key]
    return out


def summary_doc(res):
    return json.loads(dumps(res.summary))  # the summary as JSON has it (NaN -> null)


@pytest.mark.parametrize("ctrl", CONTROLLERS)
def test_csv_reads_back_with_the_csv_module(results, tmp_path, ctrl):
    res = results[ctrl]
    path = tmp_path / "run.csv"
    export.write_trace(res, path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    names, units, data = rows[0], rows[1], rows[2:]
    assert len(names) == len(units) == len(set(names))
    assert all(len(r) == len(names) for r in data)  # a unit with commas no longer shifts columns
    assert dict(zip(names, units)) == flat_units(res)
    assert len(data) == len(res.time_s)
    cols = {n: np.array([float(r[i]) for r in data]) for i, n in enumerate(names)}
    assert_same_traces(res, cols.__getitem__)


def test_csv_reads_back_with_pandas_and_abs_units_keep_their_commas(results, tmp_path):
    pd = pytest.importorskip("pandas")
    res = results["abs"]
    path = tmp_path / "run.csv"
    export.write_trace(res, path)
    df = pd.read_csv(path, header=[0, 1])  # names, then units
    units = dict(df.columns.tolist())
    assert "," in res.units["controller_abs_phase"]
    assert units["controller_abs_phase_fl"] == res.units["controller_abs_phase"]
    assert units == flat_units(res)
    assert_same_traces(res, lambda n: df[(n, units[n])].to_numpy(dtype=np.float64))


@pytest.mark.parametrize("ctrl", CONTROLLERS)
def test_parquet_reads_back_with_pyarrow(results, tmp_path, ctrl):
    pq = pytest.importorskip("pyarrow.parquet")
    res = results[ctrl]
    path = tmp_path / "run.parquet"
    export.write_trace(res, path)
    table = pq.read_table(path)
    assert_same_traces(res, lambda n: table.column(n).to_numpy())
    units = {f.name: f.metadata[b"unit"].decode() for f in table.schema}
    assert units == flat_units(res)
    meta = table.schema.metadata
    assert json.loads(meta[b"mjcoop.summary"]) == summary_doc(res)
    assert json.loads(meta[b"mjcoop.scenario"])["controller"] == ctrl


@pytest.mark.parametrize("ctrl", CONTROLLERS)
def test_mf4_reads_back_with_asammdf(results, tmp_path, ctrl):
    asammdf = pytest.importorskip("asammdf")
    res = results[ctrl]
    path = tmp_path / "run.mf4"
    export.write_trace(res, path)
    mdf = asammdf.MDF(path)
    try:
        v = mdf.get("vehicle_speed_mps")
        assert v.unit == "m/s"
        assert np.array_equal(v.samples, res.traces["vehicle_speed_mps"])
        assert np.array_equal(v.timestamps, res.time_s)
        t = res.time_s
        units = flat_units(res)

        def held(name):
            """The channel as stored, held onto the physics steps (a slower group's
            value holds until its next sample)."""
            sig = mdf.get(name)
            assert sig.unit == units[name], name
            idx = np.searchsorted(sig.timestamps, t, side="right") - 1
            assert idx.min() >= 0, name
            return sig.samples[idx].astype(np.float64)

        assert_same_traces(res, lambda n: t if n == "time_s" else held(n))
        # one channel group per source and rate: the controller's at its own period
        from mjcoop.sim.controller import make_controller

        period = make_controller(ctrl).period_s
        names = [g.channel_group.acq_name for g in mdf.groups]
        assert sorted(names) == sorted(["plant", "actuators", f"controller {ctrl}"])
        for name, every_s in (("plant", 1e-3), ("actuators", 5e-3), (f"controller {ctrl}", period)):
            master = mdf.get_master(names.index(name))
            assert np.allclose(np.diff(master), every_s, rtol=0, atol=1e-9), name
        root = ET.fromstring(mdf.header.comment)
        props = {e.get("name"): e.text for e in root.iter("e")}
        assert json.loads(props["summary"]) == summary_doc(res)
        assert json.loads(props["scenario"])["speed_kmh"] == 40.0
        assert "stopping time" in root.find("TX").text
    finally:
        mdf.close()


@pytest.mark.parametrize("ctrl", CONTROLLERS)
def test_mat_reads_back_with_scipy(results, tmp_path, ctrl):
    import scipy.io

    res = results[ctrl]
    path = tmp_path / "run.mat"
    export.write_trace(res, path)
    m = scipy.io.loadmat(path, simplify_cells=True)
    for group, traces in (("traces", res.traces), ("controller_traces", res.controller_traces)):
        assert set(m[group]) == set(traces)
        for k, arr in traces.items():
            assert np.array_equal(m[group][k], arr, equal_nan=True), k
            prefix = "controller_" if group == "controller_traces" else ""
            assert m["units"][group][k] == res.units[prefix + k], k
    assert list(m["wheels"]) == list(WHEELS)
    s = m["summary"]
    for k, v in summary_doc(res).items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            assert s[k] == pytest.approx(v), k
        elif v is None:
            assert np.isnan(s[k]), k
    assert json.loads(m["scenario_json"])["controller"] == ctrl


class _DiskFull(OSError):
    pass


class _FailingFile(io.FileIO):
    """A file that takes a few writes, then fails as a full disk does."""

    writes = 0

    def write(self, data):
        self.writes += 1
        if self.writes > 3:
            raise _DiskFull(28, "No space left on device")
        return super().write(data)


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_failed_write_leaves_the_old_file_and_nothing_else(results, tmp_path, monkeypatch,
                                                             suffix):
    """The writer fails halfway (after three writes): the target keeps its old content
    and no partial file is left."""
    import contextlib

    target = tmp_path / f"run{suffix}"
    target.write_bytes(b"old")
    wrote = []

    @contextlib.contextmanager
    def failing_open(path, mode="w", **kw):
        with atomic_path(path) as tmp:
            raw = _FailingFile(tmp, "r+b" if "+" in mode else "wb")
            wrote.append(raw)
            # unbuffered binary, or text on top of it (the CSV writer)
            with raw if "b" in mode else io.TextIOWrapper(raw, newline=kw.get("newline")) as fh:
                yield fh

    monkeypatch.setattr(export, "atomic_open", failing_open)
    with pytest.raises(_DiskFull):
        export.write_trace(results["coop"], target)
    assert wrote and wrote[0].writes > 3  # it did fail halfway through
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_gets_the_umask_mode(results, tmp_path, suffix):
    old = os.umask(0o027)
    try:
        path = export.write_trace(results["none"], tmp_path / f"run{suffix}")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640  # open()'s 0666 less the umask
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize("suffix", FORMATS)
def test_cli_trace_writes_the_format_and_says_so(capsys, tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    code = main(["brake", "--speed", "30", "--road", "snow", "--trace", str(path), "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    assert err == f"wrote {path}\n"
    assert json.loads(out)["stopped"] is True
    assert path.stat().st_size > 0
    code = main(["brake", "--speed", "30", "--road", "snow", "--trace", str(path), "--quiet"])
    assert code == 0 and capsys.readouterr().err == ""


def test_cli_refuses_an_unknown_suffix_or_a_missing_library(capsys, tmp_path, monkeypatch):
    code = main(["brake", "--trace", str(tmp_path / "run.xlsx")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--trace: the file name must end in .csv, .parquet, .mf4 or .mat" in err
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "asammdf" else real(name, *a))
    code = main(["brake", "--trace", str(tmp_path / "run.mf4")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "needs asammdf" in err
    assert list(tmp_path.iterdir()) == []
