"""`mjcoop sweep` (issue 15): the spec's expansion against hand-written rows, the rows
against direct runs, the same rows from every backend (this process, a process pool, a
Dask LocalCluster), a diverging row, --resume after a kill, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjcoop.cli import main
from mjcoop.errors import InputError
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.loop import run
from mjcoop.sweep import (
    JOURNAL,
    RESULTS,
    TIMING_COLUMNS,
    expand,
    flatten_summary,
    read_results,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[2]
pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

# 12 rows of short runs: 2 speeds x 3 controllers x 2 roads, at most 1.5 s simulated
SPEC12 = """\
[base]
max_time_s = 1.5
[axes]
speed_kmh = [20, 30]
controller = ["none", "abs", "coop"]
road = ["mu=0.5", "mu=0.9"]
"""


def cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def spec_file(tmp_path, text=SPEC12, name="s12.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def steady(df):
    """The table without the two columns that time the machine."""
    return df.drop(columns=list(TIMING_COLUMNS)).reset_index(drop=True)


# -- the spec ------------------------------------------------------------------------


def test_grid_is_nested_loops_in_axis_order():
    sw = expand({"axes": {"speed_kmh": [60, 80], "controller": ["none", "abs", "coop"]}})
    assert sw.axes == ("speed_kmh", "controller")
    assert sw.values == ((60, "none"), (60, "abs"), (60, "coop"),
                         (80, "none"), (80, "abs"), (80, "coop"))
    assert [(sc.speed_kmh, sc.controller) for sc in sw.scenarios] == [
        (60.0, "none"), (60.0, "abs"), (60.0, "coop"), (80.0, "none"), (80.0, "abs"),
        (80.0, "coop")]
    assert len(set(sw.hashes)) == 6


def test_ranges_and_dotted_fields_reach_the_scenario():
    sw = expand({"base": {"max_time_s": 5.0},
                 "axes": {"road": ["snow"],
                          "brake.demand_g": {"start": 0.3, "stop": 0.5, "step": 0.1},
                          "vehicle.chassis.mass_kg": {"start": 1500, "stop": 1900, "num": 3},
                          "sensors.seed": {"start": 2, "stop": 6, "step": 2}}})
    assert sw.values[:4] == (("snow", 0.3, 1500.0, 2), ("snow", 0.3, 1500.0, 4),
                             ("snow", 0.3, 1500.0, 6), ("snow", 0.3, 1700.0, 2))
    assert len(sw) == 1 * 3 * 3 * 3
    last = sw.scenarios[-1]
    assert (last.demand_g, last.vehicle.chassis.mass_kg, last.sensors.seed) == (0.5, 1900.0, 6)
    assert last.road.describe() == "snow" and last.max_time_s == 5.0
    # the base's other fields are kept (defaults of VehicleParams / Scenario)
    assert last.vehicle.chassis.wheelbase_m == 2.55 and last.speed_kmh == 100.0


def test_zip_pairs_the_lists_and_refuses_unequal_lengths():
    sw = expand({"combine": "zip", "axes": {"speed_kmh": [40, 60, 80],
                                            "controller": ["none", "abs", "coop"]}})
    assert sw.values == ((40, "none"), (60, "abs"), (80, "coop"))
    with pytest.raises(InputError, match=r"zip.*speed_kmh: 3, controller: 2"):
        expand({"combine": "zip", "axes": {"speed_kmh": [40, 60, 80],
                                           "controller": ["none", "abs"]}})


def test_sample_draws_from_numpy_seeded_generator_and_crosses_every_grid_row():
    sw = expand({"axes": {"controller": ["abs", "coop"]},
                 "sample": {"count": 4, "seed": 7, "axes": {
                     "vehicle.brake.front.mu_disk": {"uniform": [0.3, 0.45]},
                     "sensors.seed": {"integers": [0, 1000]}}}})
    rng = np.random.default_rng(7)  # the reference: numpy's generator, drawn axis by axis
    mu = rng.uniform(0.3, 0.45, 4)
    seeds = rng.integers(0, 1000, 4, endpoint=True)
    expected = [(c, float(m), int(s)) for c in ("abs", "coop") for m, s in zip(mu, seeds)]
    assert sw.values == tuple(expected)
    assert [sc.vehicle.brake.front.mu_disk for sc in sw.scenarios] == [e[1] for e in expected]
    assert [sc.sensors.seed for sc in sw.scenarios] == [e[2] for e in expected]


@pytest.mark.parametrize("spec, message", [
    ({"axes": {"speed": [50]}}, r"axes\.speed: not a sweepable scenario field"),
    ({"axes": {"vehicle.chassis.bogus_kg": [1.0]}}, r"vehicle\.chassis\.bogus_kg: unknown"),
    ({"axes": {"speed_kmh": [30, 400]}}, r"^axes\.speed_kmh: speed_kmh: must be > 0 and <= 300 km/h, got 400$"),
    ({"axes": {"road": ["sand"]}}, r"road"),
    ({"axes": {"controller": ["pid"]}}, r"controller: unknown 'pid'"),
    ({"axes": {"speed_kmh": []}}, r"axes\.speed_kmh: must list at least one value"),
    ({"axes": {"speed_kmh": {"start": 10, "stop": 50}}}, r"one of step or num"),
    ({"axes": {"speed_kmh": [50]}, "sample": {"count": 3, "axes": {}}}, r"count and seed"),
    ({"axes": {"speed_kmh": [50]}, "workers": 2}, r"sweep\.workers: unknown key"),
    ({"axes": {"speed_kmh": [50, 60, 70, 80], "max_time_s": [10, 20, 30, 40],
               "lane_half_width_m": [1, 2, 3, 4], "lane_offset_m": [0, 1, 2, 3],
               "brake.demand_g": [0.5, 1, 1.5, 2], "brake.start_s": [0, 0.1, 0.2, 0.3],
               "sensors.seed": [0, 1, 2, 3], "vehicle.chassis.mass_kg": [1300, 1400, 1500, 1600],
               "vehicle.tire.radius_m": [0.3, 0.31, 0.32, 0.33],
               "vehicle.brake.front.mu_disk": [0.3, 0.35, 0.4, 0.45]}},
     r"^axes: 1,048,576 rows, more than 1,000,000$"),  # 4^10, refused before expanding
    ({"sample": {"count": 2, "seed": 1, "axes": {"sensors.seed": {"uniform": [0, 9]}}}},
     r"seed: must be an integer"),
])
def test_bad_specs_are_refused_naming_the_field(spec, message):
    with pytest.raises(InputError, match=message):
        expand(spec)


def test_cli_refuses_a_bad_spec_with_one_line_and_writes_nothing(capsys, tmp_path):
    spec = spec_file(tmp_path, SPEC12.replace('"mu=0.9"', '"mu=3"'))
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, "sweep", str(spec), "--out", str(out))
    assert code == 2 and stdout == ""
    assert err == "mjcoop sweep: error: axes.road: road: mu must lie in (0, 2.0], got 3\n"
    assert not out.exists()


# -- the rows --------------------------------------------------------------------------


def test_rows_are_the_direct_runs_and_every_backend_gives_the_same_rows(tmp_path):
    """Serial, a 2-process pool and a Dask LocalCluster of 2 worker processes: the same
    Parquet rows, bit for bit (but the wall-clock columns); each row is what
    mjcoop.sim.loop.run gives for the scenario written out by hand."""
    distributed = pytest.importorskip("distributed")
    spec = spec_file(tmp_path)
    serial = run_sweep(spec, workers=1, out=tmp_path / "serial")
    assert len(serial) == 12 and serial["error"].isna().all()
    for i, (v, c, road) in enumerate((v, c, r) for v in (20, 30) for c in ("none", "abs", "coop")
                                     for r in ("mu=0.5", "mu=0.9")):
        row = serial.iloc[i]
        assert (row["speed_kmh"], row["controller"], row["road"]) == (v, c, road)
        ref = flatten_summary(run(Scenario(speed_kmh=v, controller=c, road=road,
                                           max_time_s=1.5, name="s12")).summary)
        for key, value in ref.items():
            if key not in TIMING_COLUMNS:
                assert row[key] == value or (value != value and row[key] != row[key]), key
    pool = run_sweep(spec, workers=2, out=tmp_path / "pool")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = run_sweep(spec, client=client, out=tmp_path / "dask")
    files = {k: steady(read_results(tmp_path / k)) for k in ("serial", "pool", "dask")}
    for name, df in files.items():
        pd.testing.assert_frame_equal(df, files["serial"], check_exact=True, obj=name)
    for df in (pool, dask):  # the API's DataFrames are the files' rows
        pd.testing.assert_frame_equal(steady(df), files["serial"], check_exact=True)
    csv = pd.read_csv(tmp_path / "pool" / "results.csv")
    assert list(csv.columns) == list(serial.columns)
    assert np.array_equal(csv["stopping_distance_m"], serial["stopping_distance_m"],
                          equal_nan=True)  # the CSV holds the same doubles



def test_a_forked_pool_gives_the_serial_rows_and_forks_only_a_one_thread_process():
    """make_pool forks its workers where the process has one Python thread and has not
    loaded rerun (they start at once) and spawns them otherwise (a fork would copy another
    thread's locks). In a fresh process (this one has loaded rerun and started threads),
    run_scenarios on two workers, through its own forked pool, gives the serial rows, bit
    for bit but the wall-clock columns."""
    import threading

    from mjcoop.sweep import start_method

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert start_method() == "spawn"
    finally:
        stop.set()
        t.join()
    script = """
import math, sys
from mjcoop.sweep import TIMING_COLUMNS, run_scenarios, start_method
from mjcoop.inputs.scenario import Scenario
print(start_method())
sc = [Scenario(speed_kmh=v, controller=c, road="mu=0.5", max_time_s=1.5)
      for v, c in ((20, "abs"), (30, "coop"), (25, "none"))]
serial = run_scenarios(sc, workers=1)
pool = run_scenarios(sc, workers=2)
assert len(serial) == len(pool) == 3, (len(serial), len(pool))
for a, b in zip(serial, pool):
    assert a.keys() == b.keys()
    for k in a.keys() - set(TIMING_COLUMNS):
        same = a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k])
                                and isinstance(b[k], float) and math.isnan(b[k]))
        assert same, (k, a[k], b[k])
import rerun
print(start_method())
"""
    probe = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                           cwd=ROOT, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert probe.returncode == 0, probe.stderr[-3000:]
    assert probe.stdout.split() == ["fork", "spawn"], probe.stdout + probe.stderr[-2000:]

DIVERGES = """\
combine = "zip"
[base]
max_time_s = 6.0
[axes]
speed_kmh = [30, 30, 40]
"vehicle.sim.timestep_s" = [0.001, 0.005, 0.001]
"vehicle.tire.vertical_stiffness_npm" = [250000.0, 1e8, 250000.0]
"""


def test_a_diverging_run_is_a_row_with_its_error_and_the_others_run(capsys, tmp_path):
    spec = spec_file(tmp_path, DIVERGES, "div.toml")
    code, out, err = cli(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"),
                         "--workers", "2", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert (doc["rows"], doc["ran"], doc["failed"]) == (3, 3, 1)
    df = read_results(tmp_path / "o")
    assert df["error_type"].isna().tolist() == [True, False, True]
    assert df["error_type"][1] == "SimulationDiverged"
    assert df["error"][1].startswith("simulation diverged at t = ")
    assert df["outcome"].isna().tolist() == [False, True, False]
    # the good rows stop at the physical limit's order (v^2 / 2 mu g, mu = 0.5, 1.5 g demand)
    for i, v in ((0, 30), (2, 40)):
        limit_m = (v / 3.6) ** 2 / (2 * 0.5 * 9.81)
        assert 0.9 * limit_m < df["stopping_distance_m"][i] < 2.0 * limit_m


def _process(*argv, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "mjcoop.cli", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _lines(path: Path) -> int:
    try:
        return sum(1 for line in path.read_text().splitlines() if line.endswith("}"))
    except FileNotFoundError:
        return 0


def _wait_rows(path: Path, n: int, proc, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while _lines(path) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout_s
        time.sleep(0.01)


SLOW12 = SPEC12.replace("max_time_s = 1.5", "max_time_s = 3.0").replace("[20, 30]", "[50, 60]")


def test_resume_after_a_killed_sweep_runs_only_the_missing_rows(capsys, tmp_path):
    spec = spec_file(tmp_path, SLOW12)
    out = tmp_path / "o"
    proc = _process("sweep", str(spec), "--out", str(out), "--workers", "1", cwd=tmp_path)
    _wait_rows(out / JOURNAL, 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    finished = _lines(out / JOURNAL)
    assert 3 <= finished < 12 and not (out / RESULTS).exists()
    code, stdout, err = cli(capsys, "sweep", str(spec), "--out", str(out), "--workers", "1",
                            "--resume", "--json")
    assert code == 0, err
    doc = json.loads(stdout)
    assert (doc["ran"], doc["skipped"], doc["rows"]) == (12 - finished, finished, 12)
    resumed = read_results(out)
    assert resumed["index"].tolist() == list(range(12))
    fresh = run_sweep(spec, workers=1, out=tmp_path / "fresh")
    pd.testing.assert_frame_equal(steady(resumed), steady(fresh), check_exact=True)
    # and once more: everything is there, nothing runs
    code, stdout, _ = cli(capsys, "sweep", str(spec), "--out", str(out), "--resume", "--json")
    assert code == 0 and json.loads(stdout)["ran"] == 0


def test_ctrl_c_stops_and_keeps_every_finished_row(tmp_path):
    spec = spec_file(tmp_path, SLOW12)
    out = tmp_path / "o"
    proc = _process("sweep", str(spec), "--out", str(out), "--workers", "2", cwd=tmp_path)
    _wait_rows(out / JOURNAL, 2, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "mjcoop sweep: interrupted (SIGINT)", err
    assert "Traceback" not in err
    df = read_results(out)
    assert 2 <= len(df) < 12 and df["error"].isna().all()
    assert len(df) == _lines(out / JOURNAL)  # every finished row, and only those
    assert not list(out.glob(".*partial*"))


def test_plot_writes_a_labelled_png(capsys, tmp_path):
    spec = spec_file(tmp_path)
    out = tmp_path / "o"
    code, _, err = cli(capsys, "sweep", str(spec), "--out", str(out), "--workers", "1",
                       "--plot", "stopping_time_s")
    assert code == 0, err
    png = out / "stopping_time_s.png"
    assert f"wrote {png}" in err.splitlines()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the PNG signature
    from mjcoop.sweep import label

    assert label("speed_kmh") == "speed_kmh [km/h]" and label("efficiency") == "efficiency [1]"
    assert label("vehicle.chassis.mass_kg") == "vehicle.chassis.mass_kg [kg]"
    code, _, err = cli(capsys, "sweep", str(spec), "--out", str(out), "--resume",
                       "--plot", "outcome")
    assert code == 2 and "--plot: 'outcome' is not a numeric column" in err


def test_progress_bar_on_a_terminal_with_rate_and_nothing_under_json(capsys, monkeypatch,
                                                                     tmp_path):
    from term_helpers import terminal_stderr

    spec = spec_file(tmp_path, SPEC12.replace("[20, 30]", "[20]"))
    argv = ["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"]
    with terminal_stderr(monkeypatch) as shown:
        assert main(argv) == 0
    text = shown.decode("utf-8", "replace")
    assert "sweep, 1 worker" in text and "/6 " in text, text[-500:]
    assert "run/s" in text or "s/run" in text  # the rate; tqdm's ETA is "<" after it
    assert "6 rows in" in capsys.readouterr().out
    with terminal_stderr(monkeypatch) as shown:
        assert main(argv + ["--json"]) == 0
    assert b"%|" not in bytes(shown) and b"run/s" not in bytes(shown)
    json.loads(capsys.readouterr().out)
    with terminal_stderr(monkeypatch) as shown:
        assert main(argv + ["--quiet"]) == 0
    assert bytes(shown) == b""


def test_traces_and_recordings_are_named_by_the_scenario_hash(capsys, tmp_path):
    import pyarrow.parquet as pq

    spec = spec_file(tmp_path, SPEC12.replace('["none", "abs", "coop"]', '["coop"]')
                     .replace('["mu=0.5", "mu=0.9"]', '["mu=0.5"]'))
    out = tmp_path / "o"
    code, _, err = cli(capsys, "sweep", str(spec), "--out", str(out), "--workers", "2",
                       "--traces", "--rrd")
    assert code == 0, err
    df = read_results(out)
    assert len(df) == 2
    for _, row in df.iterrows():
        trace = pq.read_table(out / "traces" / f"{row['scenario_hash']}.parquet")
        summary = json.loads(trace.schema.metadata[b"mjcoop.summary"])
        assert summary["max_tyre_force_n"] == row["max_tyre_force_n"]
        assert summary["steps"] == row["steps"] and summary["sim_time_s"] == row["sim_time_s"]
        assert summary["initial_speed_kmh"] == row["speed_kmh"]
        assert trace.num_rows == row["steps"] or trace.num_rows == row["steps"] + 1
        assert (out / "rrd" / f"{row['scenario_hash']}.rrd").stat().st_size > 0
    # rerun's own verifier checks the .rrd files at the end of the session (conftest)


def test_the_example_spec_expands_to_its_48_rows(root):
    from mjcoop.sweep import load_spec

    sw = load_spec(root / "examples" / "sweeps" / "speed_mu.toml")
    assert len(sw) == 4 * 4 * 3 and sw.axes == ("speed_kmh", "road", "controller")
    assert sw.scenarios[-1].name == "speed_mu" and sw.scenarios[-1].max_time_s == 30.0
