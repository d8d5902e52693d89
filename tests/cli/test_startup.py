"""What a ``mjcoop`` process loads and how it ends (issue 14), checked in child processes
of the real entry point (``python -m mjcoop.cli``), never by timing them.

The references: the CLI contract (README, "Reliability": bad input is one line and exit
status 2, a success prints its result and exits 0), issue 14's rule that bad input is
refused before MuJoCo and numba load (here: before numpy too), and Python's exit
sequence (an exit through ``os._exit`` runs neither the exit handlers nor the
interpreter's finalisation, so the CLI must run the first itself).
"""

from __future__ import annotations

import ast
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHORT = "max_time_s = 0.3\n"

# A wrapper around the entry point: it records, in files beside it, the modules the
# process had loaded when its exit handlers ran, and whether the interpreter's own exit
# sequence (Py_FinalizeEx) began: its first step waits for threads through
# threading._shutdown, which an exit through os._exit never calls.
WRAPPER = """
import atexit, json, runpy, sys, threading
OUT = sys.argv.pop(1)

def _modules():
    with open(OUT + ".modules", "w") as fh:
        json.dump(sorted(sys.modules), fh)

_shutdown = threading._shutdown

def _finalizing():
    with open(OUT + ".teardown", "w") as fh:
        fh.write("ran")
    _shutdown()

atexit.register(_modules)
threading._shutdown = _finalizing
sys.argv[0] = "mjcoop"
runpy.run_module("mjcoop.cli", run_name="__main__")
"""


def _process(tmp_path: Path, *argv) -> tuple[subprocess.CompletedProcess, list[str], bool]:
    """``mjcoop ARGV`` as a process: (the finished process, the modules it had loaded at
    exit, whether the interpreter's exit sequence ran)."""
    wrapper = tmp_path / "wrapper.py"
    wrapper.write_text(WRAPPER)
    out = tmp_path / "probe"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(wrapper), str(out), *map(str, argv)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    modules = json.loads(Path(f"{out}.modules").read_text())
    return proc, modules, Path(f"{out}.teardown").exists()


def _loaded(modules: list[str], package: str) -> bool:
    return any(m == package or m.startswith(package + ".") for m in modules)


@pytest.mark.parametrize("argv,match", [
    (["--speed", "-5"], "--speed"),
    (["--road", "mu=7"], "mu must lie in"),
    (["--scenario", "unknown.toml"], "brake.stop_s: unknown key"),
])
def test_bad_input_is_refused_before_mujoco_and_numba_load(tmp_path, argv, match):
    (tmp_path / "unknown.toml").write_text("[brake]\nstop_s = 1\n")
    proc, modules, teardown = _process(tmp_path, "brake", *argv)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and match in proc.stderr, proc.stderr
    assert proc.stdout == ""
    for heavy in ("numpy", "mujoco", "numba", "llvmlite", "scipy"):
        assert not _loaded(modules, heavy), heavy
    assert teardown  # refused before the run: the ordinary exit


def test_brake_json_process_keeps_its_output_and_status_through_the_fast_exit(tmp_path):
    """A finished ``brake --json --trace``: one JSON object on stdout, "wrote FILE" on
    stderr, the trace whole, status 0; the exit handlers ran and the interpreter's
    teardown was skipped; numba's probes did not load scipy.linalg or cffi (issue 14)."""
    (tmp_path / "short.toml").write_text(SHORT)
    proc, modules, teardown = _process(tmp_path, "brake", "--scenario", "short.toml",
                                       "--json", "--trace", "t.csv")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "wrote t.csv\n"
    lines = proc.stdout.splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["scenario"] == "short" and summary["controller"] == "none"
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    names, units, data = rows[0], rows[1], rows[2:]
    assert len(units) == len(names) and data and all(len(r) == len(names) for r in data)
    t = [float(r[names.index("time_s")]) for r in data]
    assert t[-1] == pytest.approx(0.3, abs=0.01)  # max_time_s: the run recorded to its end
    assert _loaded(modules, "numba") and _loaded(modules, "mujoco")  # it did run
    assert not _loaded(modules, "scipy.linalg") and not _loaded(modules, "cffi")
    assert not teardown


def test_a_diverging_run_keeps_status_3_through_the_fast_exit(tmp_path):
    f = tmp_path / "stiff.toml"  # as tests/cli/test_cli.py's divergence case
    f.write_text("[vehicle.sim]\ntimestep_s = 0.005\n[vehicle.tire]\n"
                 "vertical_stiffness_npm = 1e8\n")
    proc, _modules, teardown = _process(tmp_path, "brake", "--scenario", f, "--json")
    assert proc.returncode == 3, proc.stderr
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and "simulation diverged at t = " in proc.stderr
    assert not teardown


def _numba_modules() -> list[Path]:
    out = []
    for pkg in ("mjcoop", "controllers", "hil"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n == "numba" or n.startswith("numba.") for n in names):
                    out.append(path)
                    break
    return out


def test_no_code_uses_what_numbas_skipped_probes_decide():
    """The CLI refuses numba's probes of scipy.linalg and cffi (mjcoop.cli._NumbaProbes):
    the first decides only how a jitted np.convolve / np.correlate is compiled
    (numba.np.arraymath, _get_inner_prod), the second whether cffi functions can be
    passed to jitted code. No module that uses numba may call the two, and none may use
    cffi."""
    modules = _numba_modules()
    assert ROOT / "mjcoop" / "plant" / "chain.py" in modules  # the scan finds them
    bad = []
    for path in modules:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("convolve", "correlate"):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.attr}")
    for pkg in ("mjcoop", "controllers", "hil"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                bad += [f"{path.relative_to(ROOT)}:{node.lineno}: imports {n}"
                        for n in names if n == "cffi" or n.startswith("cffi.")]
    assert not bad, bad
