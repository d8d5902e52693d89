"""Live view on the bench (issue 18, item 5): a realtime HIL run streams to a viewer
while it runs, in the pacer's idle time only.

References: a viewer stand-in (rerun's own gRPC server, ``rerun --serve-grpc --save``,
another process) that stores what it receives; the run's trace file read with pyarrow;
the pacer's schedule ``t0 + i period`` computed here.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from rrd_helpers import _read_series

from hil.can_booster import RealtimePacer

ROOT = Path(__file__).resolve().parents[2]
# the server's file is read while it is written: it has no footer (yet)
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")
ENV = {"TELEMETRY_ENABLED": "false", "CI": "true", "RUST_LOG": "off"}


def _rerun_exe() -> Path | None:
    try:
        import rerun_cli  # the rerun-sdk wheel's viewer/server binary
    except ImportError:
        return None
    exe = Path(rerun_cli.__file__).parent / "rerun"
    return exe if exe.is_file() and os.access(exe, os.X_OK) else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    """A rerun gRPC server on loopback that saves what it receives; skipped where the
    binary is missing or does not start listening."""
    exe = _rerun_exe()
    if exe is None:
        pytest.skip("the rerun binary (rerun-sdk's rerun_cli) is not installed")
    port = _free_port()
    saved = tmp_path / "received.rrd-stream"  # no footer: not a finished .rrd file
    proc = subprocess.Popen([str(exe), "--serve-grpc", "--port", str(port), "--save", str(saved)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ, **ENV})
    try:
        deadline = time.monotonic() + 15.0
        while True:
            if proc.poll() is not None:
                pytest.skip(f"rerun --serve-grpc exited at once (status {proc.returncode})")
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.skip("rerun --serve-grpc did not listen within 15 s")
                time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy", saved
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _received(saved: Path) -> tuple[set[str], int] | None:
    """Entities with data in the server's file so far, and the latest speed sample's
    time (ns; -1: none yet). None: not readable yet."""
    # lazy: rerun's reader, only where a test reads a file
    from rerun.chunk import RrdReader

    if not saved.exists() or saved.stat().st_size == 0:
        return None
    try:
        chunks = [ch for ch in RrdReader(saved).stream() if not ch.is_static]
    except Exception:  # noqa: BLE001 - a file being written may end in a partial message
        return None
    latest = -1
    for ch in chunks:
        if ch.entity_path == "/vehicle/speed":
            t = ch.to_record_batch().column("sim_time").cast("int64").to_numpy()
            latest = max(latest, int(t.max()))
    return {ch.entity_path for ch in chunks}, latest


def test_a_viewer_receives_the_run_before_it_ends(server, tmp_path):
    """``mjcoop brake --hil realtime --connect URL``: while the run is still running,
    the server holds speed samples of its first part only (a run sent after it ended
    arrives whole), and not its summary (sent only once it has ended); at the end it
    holds every physics step's speed, the trace file's samples, and every entity the
    run's ``--rrd`` file (written from the finished Result) holds."""
    url, saved = server
    trace = tmp_path / "run.parquet"
    cmd = [sys.executable, "-c", "import sys; from mjcoop.cli import main; sys.exit(main())",
           "brake", "--speed", "50", "--hil", "realtime", "--connect", url,
           "--trace", str(trace), "--rrd", str(tmp_path / "run.rrd"), "--json"]
    env = {**os.environ, **ENV, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=tmp_path)
    seen = None
    try:
        deadline = time.monotonic() + 120.0
        while proc.poll() is None and time.monotonic() < deadline:
            got = _received(saved)
            if got and got[1] >= 0 and proc.poll() is None:
                seen = got
                break
            time.sleep(0.2)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err.decode()[-2000:]
    assert seen is not None, "no speed sample reached the server while the command ran"
    entities, latest_ns = seen
    assert "/info/summary" not in entities
    t_trace = pq.read_table(trace)
    t_s = t_trace.column("time_s").to_numpy()
    # the first part only: at least half a second of the run was still to come
    assert latest_ns < (t_s[-1] - 0.5) * 1e9, (latest_ns, t_s[-1])
    # the server stores what it has received; give it a moment to write the last of it
    v_kmh = t_trace.column("vehicle_speed_mps").to_numpy() * 3.6  # documented display unit
    for _ in range(50):
        try:
            t_ns, v = _read_series(saved, "/vehicle/speed")
            if len(t_ns) >= len(t_s):
                break
        except (AssertionError, Exception):  # noqa: BLE001 - still being written
            pass
        time.sleep(0.2)
    np.testing.assert_array_equal(t_ns, np.rint(t_s * 1e9).astype(np.int64))
    np.testing.assert_allclose(v, v_kmh, rtol=1e-12, atol=0)

    # lazy: rerun's reader, only where a test reads a file
    from rerun.chunk import RrdReader

    def paths(f):
        return {ch.entity_path for ch in RrdReader(f).stream()}

    assert paths(tmp_path / "run.rrd") <= paths(saved)

def test_the_pacer_offers_idle_time_only_before_a_step_s_start():
    """The idle task is called with ``until`` = the step's scheduled start less the guard
    (t0 + i period, computed here), and never for a step already late."""
    period = 2e-3
    pacer = RealtimePacer(period)
    calls = []

    def idle(until):
        calls.append((len(pacer._jitter), time.perf_counter(), until))

    pacer.idle = idle
    for i in range(100):
        pacer.wait(i)
        if i == 50:  # a step that runs past the next start: no idle time for that one
            t_end = time.perf_counter() + 3 * period
            while time.perf_counter() < t_end:
                pass
    t0 = pacer._t0
    assert calls, "the pacer never offered idle time"
    for i, _now, until in calls:
        sched = t0 + i * period
        assert until == pytest.approx(sched - pacer.idle_guard_s, abs=1e-9)
    assert 51 not in {i for i, _, _ in calls}  # the late step got none
    assert pacer.stats()["hil_idle_calls"] == len(calls)
