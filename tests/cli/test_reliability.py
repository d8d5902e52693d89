"""Reliability (issue 17): no traceback on any input, nothing left behind by a kill.

Each reproducer of the issue (outside its HIL-link section) is a case here: one line on
stderr and exit status 2, or the documented outcome (README, "Reliability"). The
references are the contract itself: exit statuses 0/2/3 and 128 + the signal's number
(the shell's convention for a process ended by a signal), one line, files whole or
absent, file modes as ``open()`` gives them under the umask (POSIX: 0666 & ~umask).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from scenario_fields import numeric_fields, set_path, to_toml

from mjcoop.cli import main
from mjcoop.errors import InputError, Range

ROOT = Path(__file__).resolve().parents[2]
BIG = 10**400  # a 400-digit integer: too big for a float
SHORT = "max_time_s = 0.3\n"


def cli(*argv, cwd: Path | None = None) -> tuple[int, str, str]:
    """``mjcoop ARGV`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def assert_one_line(code: int, err: str, expected_code: int = 2, match: str | None = None):
    assert code == expected_code, err
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.endswith("\n"), err
    if match is not None:
        assert match in err, err


def scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def mjcoop_process(*argv, cwd: Path, env: dict | None = None, **kw) -> subprocess.Popen:
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.Popen([sys.executable, "-m", "mjcoop.cli", *map(str, argv)], cwd=cwd,
                            env=full_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


# -- the one numeric check ----------------------------------------------------------------


def test_range_is_exact_at_its_bounds_and_refuses_what_is_not_a_number():
    r = Range(0.1, 1.5, "m")
    assert r.check("x", 0.1) == 0.1 and r.check("x", 1.5) == 1.5 and r.check("x", 1) == 1.0
    for bad in (0.0999999, 1.5000001, 5e-324, float("nan"), float("inf"), -float("inf"),
                BIG, -BIG, 2**63, True, "1", None, [1.0]):
        with pytest.raises(InputError, match=r"^x: must "):
            r.check("x", bad)
    opened = Range(0.0, 3.0, lo_open=True)
    with pytest.raises(InputError, match=r"x: must be > 0 and <= 3, got 0"):
        opened.check("x", 0)
    assert opened.check("x", 5e-324) == 5e-324
    seed = Range(0, 2**63 - 1, integer=True)
    assert seed.check("s", 2**63 - 1) == 2**63 - 1
    for bad in (-1, 2**63, 1.0, float("nan")):
        with pytest.raises(InputError, match=r"s: must be an integer"):
            seed.check("s", bad)


# -- scenario files ---------------------------------------------------------------------


NUMERIC_PATHS = sorted(numeric_fields())


def test_every_numeric_field_path_is_covered():
    assert len(NUMERIC_PATHS) > 21  # the issue found an OverflowError in 21 of them


@pytest.mark.parametrize("path", NUMERIC_PATHS)
def test_a_400_digit_integer_is_refused_in_one_line(tmp_path, path):
    doc: dict = {}
    set_path(doc, path, BIG)
    f = scenario(tmp_path, to_toml(doc))
    code, out, err = cli("brake", "--scenario", f)
    assert_one_line(code, err, match=path.rsplit(".", 1)[-1])
    assert out == ""


def test_a_scenario_that_is_not_utf8_is_refused(tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'name="caf\xe9"\n')
    code, _, err = cli("brake", "--scenario", f)
    assert_one_line(code, err, match="is not UTF-8")


NONSENSE = {  # the "accepted nonsense, exit 0" and "tracebacks" cases
    "actuator_period_1e308": ("[vehicle.sim]\nactuator_period_s = 1e308\n", "actuator_period_s"),
    "actuator_period_2_63": (f"[vehicle.sim]\nactuator_period_s = {2**63}\n", "actuator_period_s"),
    "delay_int64": ("[vehicle.motor_dynamics]\ndelay_s = 9223372036854775807\n", "delay_s"),
    "damping_int64": ("[vehicle.booster]\ndamping_ratio = 9223372036854775807\n",
                      "damping_ratio"),
    "radius_denormal": ("[vehicle.tire]\nradius_m = 5e-324\n", "tire.radius_m"),
    "rear_ratio_1e308": ("[vehicle.brake]\nrear_pressure_ratio = 1e308\n", "rear_pressure_ratio"),
    "mu_disk_50": ("[vehicle.brake.front]\nmu_disk = 50\n", "mu_disk"),
    "hil_seed_negative": ("[hil]\nseed = -1\n", "hil.seed"),
    "hil_seed_nan": ("[hil]\nseed = nan\n", "hil.seed"),
    "hil_seed_string": ('[hil]\nseed = "x"\n', "hil.seed"),
    "hil_fault_end_1e308": ("[hil.faults]\nend_s = 1e308\n", "hil.faults.end_s"),
    "hil_channel_list": ("[hil]\nchannel = [1.0]\n", "hil.channel"),
    "hil_log_txt": ('[hil]\nlog = "run.txt"\n', "hil.log"),
    "patches_too_many": ("".join(f'[[road]]\nfrom_m = {i}\nsurface = "ice"\n'
                                 for i in range(1001)), "road: at most 1000 patches"),
    "steer_inf": ("[[steering]]\nt_s = inf\nangle_deg = 1\n", "steering[0].t_s"),
    "deep_nesting": ("x = " + "[" * 2000 + "]" * 2000 + "\n", "scenario"),
}


@pytest.mark.parametrize("case", sorted(NONSENSE))
def test_nonsense_in_a_scenario_is_refused_in_one_line(tmp_path, case):
    text, match = NONSENSE[case]
    code, out, err = cli("brake", "--scenario", scenario(tmp_path, text))
    assert_one_line(code, err, match=match)
    assert out == ""


def test_a_run_too_long_for_memory_is_refused_saying_what_to_change(tmp_path):
    """600 s at 0.1 ms used 3.3 GB: more steps than the stated bound are refused."""
    from mjcoop.inputs.scenario import MAX_STEPS, ROW_BYTES
    from mjcoop.sim.callback import PassiveCallback

    # the bound counts the recorder's real row: the width of the array the kernel fills
    assert ROW_BYTES == PassiveCallback.__init__.__globals__["N_COLUMNS"] * 8
    f = scenario(tmp_path, "max_time_s = 600\n[vehicle.sim]\ntimestep_s = 0.0001\n")
    code, _, err = cli("brake", "--scenario", f)
    assert_one_line(code, err, match="6,000,000 physics steps, more than 600,000")
    assert "lower max_time_s or raise vehicle.sim.timestep_s" in err
    ok = scenario(tmp_path, "max_time_s = 60\n[vehicle.sim]\ntimestep_s = 0.0001\n", "ok.toml")
    from mjcoop.inputs.scenario import load_toml

    assert MAX_STEPS == 600_000 and load_toml(ok).max_time_s == 60  # the finest step, 60 s


# -- command-line flags and the [hil] table ---------------------------------------------


BAD_FLAGS = [
    (["brake", "--hil", "lockstep", "--hil-delay-ms", "inf"], "--hil-delay-ms"),
    (["brake", "--hil", "lockstep", "--hil-restart-at", "1e308"], "--hil-restart-at"),
    (["brake", "--hil", "lockstep", "--hil-seed", "-1"], "--hil-seed"),
    (["brake", "--hil", "lockstep", "--hil-cycle-ms", "nan"], "--hil-cycle-ms"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "nosuch"],
     "hil.interface: unknown 'nosuch'"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "kvaser",
      "--hil-channel", "0"], "cannot open the kvaser bus"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "vector",
      "--hil-channel", "0"], "cannot open the vector bus"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "socketcand",
      "--hil-channel", "can0"], "needs host and port"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "socketcand",
      "--hil-channel", "can0", "--hil-bus-arg", "host=127.0.0.1", "--hil-bus-arg",
      "port=99999"], "hil.bus_kwargs.port"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "socketcan",
      "--hil-channel", "can0"], "cannot open the socketcan bus"),
    (["brake", "--hil", "lockstep", "--hil-node", "external", "--hil-interface", "pcan",
      "--hil-channel", "PCAN_USBBUS1"], "cannot open the pcan bus"),
    (["brake", "--hil", "lockstep", "--hil-log", "run.txt"], "must end in .blf or .asc"),
    (["brake", "--speed", "1e308"], "--speed"),
    (["brake", "--demand", "nan"], "--demand"),
    (["table", "--speed", "inf"], "--speed"),
    (["bench", "--steps", str(BIG)], "--steps"),
    (["bench", "--hil", "realtime", "--duration", "nan"], "--duration"),
    (["hil", "hub", "--port", "-1"], "--port"),
    (["hil", "hub", "--port", "70000"], "--port"),
]


@pytest.mark.parametrize("argv,match", BAD_FLAGS, ids=[" ".join(a[-2:]) for a, _ in BAD_FLAGS])
def test_bad_flags_are_refused_in_one_line(tmp_path, argv, match):
    code, out, err = cli(*argv, cwd=tmp_path)
    assert_one_line(code, err, match=match)
    assert "cannot write" not in err  # a bus that fails to open is not a write error
    assert list(tmp_path.iterdir()) == []


def test_hil_log_in_a_missing_directory_creates_nothing(tmp_path):
    code, _, err = cli("brake", "--hil", "lockstep", "--hil-log", "missingdir/x.blf", cwd=tmp_path)
    assert_one_line(code, err, match="directory missingdir")
    f = scenario(tmp_path, SHORT + '[hil]\nlog = ["sub/deeper/x.blf"]\n')
    code, _, err = cli("brake", "--scenario", f, cwd=tmp_path)
    assert_one_line(code, err, match="does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_a_scenario_log_never_silently_replaces_a_file_but_the_flag_does(tmp_path):
    from hil.logs import read_log

    old = tmp_path / "x.blf"
    old.write_bytes(b"precious")
    f = scenario(tmp_path, SHORT + '[hil]\nlog = "x.blf"\n')
    code, _, err = cli("brake", "--scenario", f, cwd=tmp_path)
    assert_one_line(code, err, match="x.blf exists")
    assert old.read_bytes() == b"precious"
    f = scenario(tmp_path, SHORT + '[hil]\nlog = "x.blf"\nlog_replace = true\n', "r.toml")
    code, _, err = cli("brake", "--scenario", f, cwd=tmp_path)
    assert code == 0, err
    assert len(read_log(old)) > 0
    code, _, err = cli("brake", "--scenario", scenario(tmp_path, SHORT, "p.toml"), "--hil",
                       "lockstep", "--hil-log", "x.blf", "--hil-log", "x.asc", cwd=tmp_path)
    assert code == 0, err
    assert len(read_log(tmp_path / "x.asc")) == len(read_log(old)) > 0
    mode = 0o666 & ~_umask()
    for p in (old, tmp_path / "x.asc"):
        assert p.stat().st_mode & 0o777 == mode
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


# -- output directories and file modes ------------------------------------------------------


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_compare_with_bad_input_leaves_no_out_directory(tmp_path):
    code, _, err = cli("compare", "--out", "newdir", "--speed", "nan", cwd=tmp_path)
    assert_one_line(code, err, match="--speed")
    assert list(tmp_path.iterdir()) == []
    code, _, err = cli("bode", "--out", "a/b", cwd=tmp_path)
    assert_one_line(code, err, match="cannot create a/b")
    assert list(tmp_path.iterdir()) == []


def test_outputs_follow_the_umask_and_leave_no_temporary_file(tmp_path):
    f = scenario(tmp_path, SHORT)
    code, _, err = cli("compare", "--scenario", f, "--speed", "20", "--out", "figs", cwd=tmp_path)
    assert code == 0, err
    code, _, err = cli("brake", "--scenario", f, "--trace", "run.csv", cwd=tmp_path)
    assert code == 0, err
    mode = 0o666 & ~_umask()
    written = [tmp_path / "run.csv", *sorted((tmp_path / "figs").iterdir())]
    assert {p.name for p in written} == {"run.csv", "fig17_abs.png", "fig18_coop.png",
                                         "compare_speeds.png"}
    for p in written:
        assert p.stat().st_mode & 0o777 == mode, p
    assert (tmp_path / "figs" / "fig17_abs.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    hidden = [p for p in tmp_path.rglob(".*") if p.is_file()]
    assert hidden == []


def test_an_output_is_whole_or_absent_and_a_killed_writers_partial_is_cleaned(tmp_path):
    from mjcoop.outputs.files import atomic_open, check_target

    target = tmp_path / "x.json"
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("{")
        raise RuntimeError("disk gone")
    assert list(tmp_path.iterdir()) == []
    # a writer killed (SIGKILL) mid-way leaves its .NAME.partial-PID: the next one cleans it
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = tmp_path / f".run.csv.partial-{int(dead.stdout)}"
    stale.write_bytes(b"\0" * 2_000_000)
    check_target(tmp_path / "run.csv", "--trace", ".csv")
    assert not stale.exists()
    with atomic_open(target) as fh:
        json.dump({"a": 1}, fh)
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_node_report_is_written_whole_in_a_directory_that_exists(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "hil", "booster-node", "--interface", "virtual",
            "--channel", f"rel-{os.getpid()}", "--duration", "0.2"]
    proc = subprocess.run([*base, "--report", "nodir/r.json"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert_one_line(proc.returncode, proc.stderr, match="--report: directory nodir")
    proc = subprocess.run([*base, "--report", "r.json"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert isinstance(json.loads((tmp_path / "r.json").read_text()), dict)
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


# -- viewers -----------------------------------------------------------------------------


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_viewer_is_refused_before_the_run(tmp_path, monkeypatch):
    url = f"rerun+http://127.0.0.1:{_closed_port()}/proxy"
    t0 = time.monotonic()
    code, _, err = cli("brake", "--connect", url, "--trace", "run.csv", cwd=tmp_path)
    assert_one_line(code, err, match="--connect: no rerun viewer answers")
    assert time.monotonic() - t0 < 10.0
    code, _, err = cli("brake", "--spawn", "--connect", url, cwd=tmp_path)
    assert_one_line(code, err, match="give one of them")
    code, _, err = cli("compare", "--connect", "http//nonsense", cwd=tmp_path)
    assert_one_line(code, err, match="not a viewer URL")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    t0 = time.monotonic()
    code, _, err = cli("brake", "--spawn", cwd=tmp_path)
    assert_one_line(code, err, match="--spawn: no display")
    assert time.monotonic() - t0 < 10.0
    assert list(tmp_path.iterdir()) == []  # refused before the run: no trace either


def _port_in_use(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.skipif(__import__("shutil").which("rerun") is None or _port_in_use(9876),
                    reason="needs the rerun viewer binary and a free port 9876")
def test_a_spawned_viewer_without_a_usable_display_is_refused_quickly(tmp_path, monkeypatch):
    """DISPLAY names no X server: the viewer opens its port, then exits."""
    monkeypatch.setenv("DISPLAY", ":97")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    t0 = time.monotonic()
    code, _, err = cli("brake", "--spawn", "--trace", "run.csv", cwd=tmp_path)
    assert_one_line(code, err, match="--spawn: the rerun viewer")
    assert time.monotonic() - t0 < 20.0
    assert list(tmp_path.iterdir()) == []


# -- signals, pipes, divergence -------------------------------------------------------------

LONG = ("max_time_s = 300\nspeed_kmh = 300\n[brake]\ndemand_g = 0.0\n"
        "[vehicle.sim]\ntimestep_s = 0.0005\n")
"""A coast from 300 km/h, 535,000 steps of 0.5 ms until drag and rolling resistance stop
it: long enough to be interrupted. Since the compiled loop its simulation takes only
4-8 s of CPU here after ~1 s of warm start-up, and writing its 562 MB trace ~35 s more.
(0.01 g from 1 ms steps stopped after 176,000 steps: over before a warm-cache start-up
had spent the 7 s of CPU the tests used to wait for.)"""


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _compile_kernels(tmp_path: Path) -> None:
    """A short stop, so that numba's cache holds the kernels a LONG run needs and its
    start-up is ~1 s of CPU, not a cold compilation."""
    warm = mjcoop_process("brake", "--speed", "30", cwd=tmp_path)
    warm.communicate(timeout=300)
    assert warm.returncode == 0


def _wait_until_running(proc: subprocess.Popen, cpu_s: float = 7.0, wall_s: float = 120.0):
    """Until the child has spent ``cpu_s`` of CPU time: past its imports (and, with a
    warm cache, in the step loop from ~1 s of CPU on)."""
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < wall_s:
        if _cpu_s(proc.pid) >= cpu_s:
            return
        time.sleep(0.1)
    raise AssertionError(f"the run ended or never started: {proc.poll()}")


def _large_files(*dirs: Path, limit: int = 1_000_000) -> list[tuple[Path, int]]:
    found = []
    for d in dirs:
        for p in d.rglob("*"):
            if p.is_file() and p.stat().st_size > limit:
                found.append((p, p.stat().st_size))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_says_so_in_one_line_and_writes_nothing(tmp_path, sig, status):
    """Interrupted inside the simulation (the kernels compiled first by a short run, the
    signal 2.5 s of CPU in: see the killed run below)."""
    _compile_kernels(tmp_path)
    f = scenario(tmp_path, LONG)
    out = tmp_path / "out"
    out.mkdir()
    proc = mjcoop_process("brake", "--scenario", f, "--trace", out / "x.csv", cwd=tmp_path)
    _wait_until_running(proc, cpu_s=2.5)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert_one_line(proc.returncode, stderr, status, f"interrupted ({sig.name})")
    assert stdout == "" and list(out.iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_run_killed_mid_way_leaves_no_large_file(tmp_path):
    """Killed inside the simulation (no handler runs), nothing large is left: no
    recorder file, no output. The kill must land in the step loop, not in the trace's
    writing after it (whose ``.partial`` file a SIGKILL necessarily leaves): the kernels
    are compiled first by a short run, then the long one is killed 2.5 s of CPU in
    (about 1 s of start-up, then 4-8 s of simulation)."""
    _compile_kernels(tmp_path)
    f = scenario(tmp_path, LONG)
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    out.mkdir()
    tmp.mkdir()
    proc = mjcoop_process("brake", "--scenario", f, "--trace", out / "x.csv", cwd=tmp_path,
                          env={"TMPDIR": str(tmp)})
    _wait_until_running(proc, cpu_s=2.5)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert _large_files(out, tmp, tmp_path) == []
    # nothing at all in the output folder: the kill came before the trace's writing
    assert list(out.iterdir()) == []


def test_a_closed_pipe_is_a_quiet_exit(tmp_path):
    """``mjcoop brake | head -0``: no "cannot write: Broken pipe", 128 + SIGPIPE."""
    proc = mjcoop_process("brake", "--scenario", scenario(tmp_path, SHORT), "--json",
                          cwd=tmp_path)
    proc.stdout.close()  # the reader is gone before anything is written
    stderr = proc.stderr.read()
    proc.wait(timeout=120)
    assert proc.returncode == 128 + signal.SIGPIPE, stderr
    assert stderr == ""


def test_divergence_is_one_line_and_leaves_no_mujoco_log(tmp_path):
    """A MuJoCo-level blow-up (a 1e12 N/m spring on a 1 mg body in the scene): MuJoCo's
    "WARNING: Nan, Inf or huge value in QACC" must not precede the one line, and
    MUJOCO_LOG.TXT must not appear in the working directory."""
    models = ROOT / "models"
    (tmp_path / "vehicle.xml").write_text((models / "vehicle.xml").read_text())
    spring = ('<body name="spring" pos="0 0 5"><joint name="spring" type="slide" '
              'stiffness="1e12" damping="0"/><geom size=".01" mass="1e-6" contype="0" '
              'conaffinity="0"/></body>\n    <light pos')
    (tmp_path / "scene.xml").write_text((models / "scene.xml").read_text()
                                        .replace("<light pos", spring, 1))
    proc = mjcoop_process("brake", "--model", "scene.xml", cwd=tmp_path)
    stdout, stderr = proc.communicate(timeout=120)
    assert_one_line(proc.returncode, stderr, 3, "simulation diverged at t = ")
    assert "WARNING" not in stderr + stdout
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


# -- roads whose ideal stop takes longer than 600 s ------------------------------------------
# (IndexError in mjcoop/sim/summary.py's physical_limit until its closed-form rewrite lands)


@pytest.mark.parametrize("speed,road", [("20", "mu=0.0001"), ("300", "mu=0.002")])
def test_a_very_slippery_road_is_scored_without_a_traceback(tmp_path, speed, road):
    f = scenario(tmp_path, "max_time_s = 1\n")
    for command in ("brake", "compare"):
        code, out, err = cli(command, "--scenario", f, "--speed", speed, "--road", road,
                             "--json", cwd=tmp_path)
        assert code == 0, err
        doc = json.loads(out, parse_constant=_no_constant)
        runs = [doc] if command == "brake" else list(doc.values())
        for s in runs:
            assert s["stopped"] is False and s["physical_limit_time_s"] > 1.0


def _no_constant(name):
    raise AssertionError(f"{name} in a JSON output")
