"""Shared fixtures: a few runs are reused by several tests to keep the suite fast."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
os.environ.setdefault("MPLBACKEND", "Agg")


_HYPOTHESIS_HOME: list[str] = []


def pytest_configure(config):
    """Hypothesis keeps a cache (``constants``, filled while tests are collected) in
    ``./.hypothesis``: put it in a temporary directory, removed at the end, so that the
    suite writes nothing into the checkout."""
    try:
        from hypothesis.configuration import set_hypothesis_home_dir
    except ImportError:
        return
    _HYPOTHESIS_HOME.append(tempfile.mkdtemp(prefix="mjcoop-hypothesis-"))
    set_hypothesis_home_dir(_HYPOTHESIS_HOME[-1])


_EXIT_STATUS = [0]


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS[0] = int(exitstatus)


def pytest_unconfigure(config):
    for d in _HYPOTHESIS_HOME:
        shutil.rmtree(d, ignore_errors=True)
    # the FMU tests load FMUs made by pythonfmu, whose Python models run in this
    # interpreter: its teardown then aborted 1-2 of 16 processes (a corrupted heap,
    # status 134 after every test had passed). Leave as the mjcoop command does
    # (controllers.fmu.python_fmu_loaded), with pytest's own status, its report written.
    fmu = sys.modules.get("controllers.fmu")
    if fmu is not None and fmu.python_fmu_loaded():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[0])


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session", autouse=True)
def every_rrd_file_verifies(tmp_path_factory):
    """After the session: `rerun rrd verify` (the CLI bundled with rerun-sdk) accepts every
    .rrd file any test wrote under pytest's temporary directory."""
    yield
    import subprocess

    files = sorted(str(p) for p in tmp_path_factory.getbasetemp().rglob("*.rrd"))
    if not files:
        return
    env = {**os.environ, "TELEMETRY_ENABLED": "false", "CI": "true"}
    proc = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", *files],
                          capture_output=True, text=True, timeout=300, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert f"{len(files)} files verified without error" in out or len(files) == 1, out[-3000:]
