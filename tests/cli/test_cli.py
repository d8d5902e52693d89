"""The CLI contract: JSON keys, CSV traces, scenario files, bad input -> one line, exit 2."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from mjcoop.cli import main
from mjcoop.inputs.scenario import load_toml

KEYS = {"outcome", "valid", "verdict_reason", "final_speed_mps", "demand_g",
        "stopping_time_s", "stopping_distance_m", "mean_decel_g", "road_peak_mu_min",
        "road_peak_mu_max",
        "physical_limit_time_s", "physical_limit_distance_m", "efficiency", "max_slip",
        "wheel_locked", "max_abs_yaw_rate_deg_s", "lateral_offset_m", "sim_time_s", "steps",
        "wall_time_s", "real_time_factor"}


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_brake_json_is_one_object_with_the_contract_keys(capsys):
    code, out, err = run_cli(capsys, "brake", "--speed", "60", "--road", "mu=0.5",
                             "--controller", "none", "--json")
    assert code == 0
    doc = json.loads(out)  # exactly one JSON document
    assert KEYS <= set(doc)
    assert set(doc["max_slip"]) == set(doc["wheel_locked"]) == {"fl", "fr", "rl", "rr"}
    assert doc["efficiency"] == pytest.approx(doc["physical_limit_time_s"] / doc["stopping_time_s"])
    assert doc["steps"] > 0 and doc["real_time_factor"] > 0


def test_readable_summary(capsys):
    code, out, _ = run_cli(capsys, "brake", "--speed", "50", "--road", "snow")
    assert code == 0
    assert "stopping time" in out and "physical limit" in out and "wheel locked" in out


def test_trace_csv_has_units_and_matches_summary(capsys, tmp_path):
    path = tmp_path / "run.csv"
    code, out, _ = run_cli(capsys, "brake", "--speed", "60", "--road", "dry_asphalt",
                           "--trace", str(path), "--json")
    assert code == 0
    names, units = (line.split(",") for line in path.read_text().splitlines()[:2])
    unit = dict(zip(names, units))  # names in the first row, units in the second
    for col, u in (("time_s", "s"), ("vehicle_speed_mps", "m/s"),
                   ("wheel_speed_rad_s_fl", "rad/s"), ("slip_rr", "1"), ("fz_n_fl", "N"),
                   ("fx_n_fl", "N"), ("fy_n_fl", "N"), ("caliper_pressure_pa_fl", "Pa"),
                   ("brake_torque_nm_fl", "N m"), ("motor_torque_nm_fl", "N m")):
        assert unit[col] == u
    data = np.loadtxt(path, delimiter=",", skiprows=2)
    t = data[:, names.index("time_s")]
    assert t[-1] == pytest.approx(json.loads(out)["sim_time_s"], abs=1e-6)


def test_readme_scenario_example_and_examples_parse(root):
    text = (root / "README.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    tmp = root / "tests" / "_readme_example.toml"
    try:
        tmp.write_text(block)
        sc = load_toml(tmp)
    finally:
        tmp.unlink()
    assert sc.name == "split_mu" and sc.speed_kmh == 80.0
    assert len(sc.road.patches) == 2 and sc.vehicle.chassis.mass_kg == 1500.0
    for f in (root / "examples").glob("*.toml"):
        load_toml(f)


def test_scenario_file_runs_split_mu(capsys, root):
    code, out, _ = run_cli(capsys, "brake", "--scenario", str(root / "examples" / "split_mu.toml"),
                           "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["scenario"] == "split_mu" and doc["max_abs_yaw_rate_deg_s"] > 5.0


BAD = [
    (["brake", "--road", "sand"], r"road: unknown surface 'sand'; allowed: dry_asphalt"),
    (["brake", "--speed", "0"], r"speed: must be > 0 and <= 300 km/h"),
    (["brake", "--speed", "-5"], r"speed: must be > 0 and <= 300 km/h"),
    (["brake", "--speed", "301"], r"speed: must be > 0 and <= 300 km/h"),
    (["brake", "--speed", "fast"], r"--speed: invalid float value"),
    (["brake", "--road", "mu=0"], r"road: mu must lie in \(0, 2"),
    (["brake", "--road", "mu=2.5"], r"road: mu must lie in \(0, 2"),
    (["brake", "--road", "mu=abc"], r"road: mu must be a number"),
    (["brake", "--demand", "5"], r"demand: must lie in \[0, 3\] g"),
    (["brake", "--controller", "pid"], r"controller: unknown 'pid'"),
    (["brake", "--trace", "/nonexistent/dir/x.csv"], r"--trace: directory /nonexistent/dir does not exist"),
    (["brake", "--trace", "x.txt"], r"--trace: the file name must end in .csv"),
    (["brake", "--trace", "/proc/x.csv"], r"--trace: cannot write in /proc"),
    (["brake", "--rrd", "/proc/x.rrd"], r"--rrd: cannot write in /proc"),
    (["bode", "--out", "/proc/x"], r"--out: cannot create /proc/x"),
    (["compare", "--out", "/proc/x"], r"--out: cannot create /proc/x"),
    (["brake", "--speed", "nan"], r"speed: must be > 0 and <= 300 km/h"),
    (["table", "--speed", "0"], r"--speed: must be > 0"),
    (["bench", "--steps", "10"], r"--steps: must be an integer in \[1000, "),
]


@pytest.mark.parametrize("argv,message", BAD)
def test_bad_input_one_line_exit_2(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err), err


SCENARIOS = {
    "unknown_key.toml": ("speed_kmh = 100\nspeeed = 3\n", r"scenario.speeed: unknown key"),
    "bad_toml.toml": ("speed_kmh = \n", r"is not valid TOML"),
    "bad_type.toml": ('speed_kmh = "fast"\n', r"speed_kmh: must be a number, got 'fast'"),
    "bad_param.toml": ("[vehicle.chassis]\nmas_kg = 1\n", r"vehicle.chassis.mas_kg: unknown parameter"),
    "neg_param.toml": ("[vehicle.chassis]\nmass_kg = -1\n",
                       r"chassis.mass_kg: must lie in \[200, 20000\] kg"),
    "bad_surface.toml": ('[[road]]\nsurface = "lava"\n', r"road: unknown surface 'lava'"),
    "bad_patch.toml": ('[[road]]\nsurface = "ice"\n[[road]]\nleft = "ice"\n', r"road\[1\]"),
    "bad_brake.toml": ("[brake]\nstart = 1\n", r"brake.start: unknown key"),
    "bad_steer.toml": ("[[steering]]\nt_s = 1\n", r"steering\[0\]: needs both"),
    "bad_from.toml": ('[[road]]\nsurface = "ice"\n[[road]]\nfrom_m = "x"\nsurface = "ice"\n',
                      r"road\[1\].from_m: must be a number, got 'x'"),
    "late_brake.toml": ("[brake]\nstart_s = 200\n", r"brake.start_s: must come before max_time_s"),
    "bad_hil.toml": ("hil = 5\n", r"hil: must be a table"),
    "bad_hil_key.toml": ("[hil]\nmod = 1\n", r"hil.mod: unknown key"),
    "bad_hil_log.toml": ("[hil]\nlog = 5\n", r"hil.log: must be a file name"),
    "bad_hil_faults.toml": ("[hil]\nfaults = 3\n", r"hil.faults: must be a table"),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_bad_scenario_files(capsys, tmp_path, name):
    text, message = SCENARIOS[name]
    f = tmp_path / name
    f.write_text(text)
    code, out, err = run_cli(capsys, "brake", "--scenario", str(f))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err), err


def test_missing_scenario_file(capsys, tmp_path):
    code, _, err = run_cli(capsys, "brake", "--scenario", str(tmp_path / "nope.toml"))
    assert code == 2 and "cannot read" in err


def test_model_file_that_does_not_compile(capsys, tmp_path, root):
    text = (root / "models" / "vehicle.xml").read_text().replace('joint="spin_rr"', 'joint="nope"')
    (tmp_path / "vehicle.xml").write_text(text)
    code, _, err = run_cli(capsys, "brake", "--model", str(tmp_path / "vehicle.xml"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "model:" in err


def test_no_half_written_trace_on_error(capsys, tmp_path):
    path = tmp_path / "run.csv"
    code, _, _ = run_cli(capsys, "brake", "--road", "lava", "--trace", str(path))
    assert code == 2 and not path.exists() and list(tmp_path.iterdir()) == []


def test_failed_writes_leave_no_file(capsys, tmp_path, monkeypatch):
    """The write itself fails: neither the CSV nor the .rrd is left half-written."""
    import mjcoop.outputs.export
    import mjcoop.outputs.rerun.record

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mjcoop.outputs.export.csv, "writer", boom)
    code, _, err = run_cli(capsys, "brake", "--speed", "30", "--road", "snow",
                           "--trace", str(tmp_path / "run.csv"))
    assert code == 2 and "No space left on device" in err
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    # the .rrd
    monkeypatch.setattr(mjcoop.outputs.rerun.record, "_log_all", boom)
    code, _, err = run_cli(capsys, "brake", "--speed", "30", "--road", "snow",
                           "--rrd", str(tmp_path / "run.rrd"))
    assert code == 2 and "No space left on device" in err
    assert list(tmp_path.iterdir()) == []


def test_divergence_names_time_and_quantity(capsys, tmp_path):
    f = tmp_path / "stiff.toml"
    f.write_text("[vehicle.sim]\ntimestep_s = 0.005\n[vehicle.tire]\nvertical_stiffness_npm = 1e8\n")
    code, _, err = run_cli(capsys, "brake", "--scenario", str(f))
    assert code == 3
    assert re.search(r"simulation diverged at t = \d+\.\d+ s: \w", err), err


def test_process_level_exit_status_and_no_traceback(tmp_path):
    """The installed entry point, as a user's script sees it."""
    proc = subprocess.run([sys.executable, "-m", "mjcoop.cli", "brake", "--road", "sand"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_brake_rrd_is_accepted_by_rerun_verify(capsys, tmp_path):
    path = tmp_path / "run.rrd"
    code, _, _ = run_cli(capsys, "brake", "--speed", "40", "--road", "snow", "--rrd", str(path))
    assert code == 0 and path.stat().st_size > 0
    proc = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(path)],
                          capture_output=True, text=True, timeout=120,
                          env={**__import__("os").environ, "CI": "true"})
    assert proc.returncode == 0, proc.stderr


def test_readme_pytest_example_passes(root, tmp_path):
    """The README's "pytest on stopping time" example, run as a user would."""
    text = (root / "README.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", text, re.S)
                 if "def test_locked_wheel_stop_is_within_budget" in b)
    (tmp_path / "test_my_brakes.py").write_text(block)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(tmp_path / "test_my_brakes.py")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 passed" in proc.stdout


def test_readme_python_examples_run(root, tmp_path, monkeypatch):
    """The README's API and controller examples execute as written."""
    text = (root / "README.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S)
              if "def test_" not in b]
    assert len(blocks) >= 2
    namespace: dict = {}  # the examples build on each other, as in a session
    monkeypatch.chdir(tmp_path)  # they write files (coop.rrd) where they run
    for b in blocks:
        if "save_rrd" in b or "spawn" in b:
            continue
        exec(compile(b, "README.md", "exec"), namespace)
    assert namespace["res"].controller_traces["p_cmd_pa"].max() > 0.0


def test_warm_runs_every_builtin_controller_once(capsys):
    """``mjcoop warm`` (the README's way to fill numba's cache after a fresh clone) runs a
    short stop per built-in controller, each through the compiled tick."""
    import mjcoop.sim.loop as loop_mod

    seen = []
    real = loop_mod.run

    def spy(sc, *a, **k):
        res = real(sc, *a, **k)
        seen.append((sc.controller, res.summary["compiled_tick"]))
        return res

    loop_mod.run = spy
    try:
        code = main(["warm", "--json"])
    finally:
        loop_mod.run = real
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out) == {"none_s", "abs_s", "coop_s"}
    assert seen == [("none", True), ("abs", True), ("coop", True)]
