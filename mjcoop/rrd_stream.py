"""Write a run's ``.rrd`` while the run happens, on the other core.

rerun's encoder needs the interpreter lock, and the step loop holds it: written from the
simulating process, a recording costs a sizeable fraction of the run (see the README's
benchmarks). So a *writer process* (``python -m mjcoop.rrd_writer``, where rerun is
imported) does the rerun work. The loop records into arrays that live in a shared file
mapping; every :attr:`RunSink.every_steps` steps it tells the writer, through a pipe, how
many rows are final, and the writer sends those rows to rerun while the loop goes on.
When the run ends the writer logs the rest (3D, texts) and closes the file, and the run
returns once the file is complete.

The loop-side cost is one small pipe write every ``every_steps`` steps. If the writer
fails (or cannot start), the file is written in this process from the results instead,
with a warning: a user always gets the file or an error, never half a file.

This module does not import rerun. Use it through :class:`mjcoop.loop.RunOptions`::

    run(scenario, RunOptions(rrd="stop.rrd"))             # one run, one file
    with RrdStream("cmp.rrd", prefixes=("abs", "coop")) as s:   # several runs, one file
        run(sc_abs, RunOptions(rrd=s.sink("abs")))
        run(sc_coop, RunOptions(rrd=s.sink("coop")))
"""

from __future__ import annotations

import atexit
import mmap
import os
import pickle
import select
import struct
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RrdWriteError

__all__ = ["RrdStream", "RunSink", "RrdWriteError", "prestart", "sync"]

_HDR = struct.Struct("<I")
_REPLY_TIMEOUT_S = 120.0


def _frame(msg: tuple) -> bytes:
    body = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    return _HDR.pack(len(body)) + body


class _Writer:
    """The writer process and its two pipes."""

    def __init__(self) -> None:
        self.err = tempfile.TemporaryFile()
        env = {**os.environ, "TELEMETRY_ENABLED": "false"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mjcoop.rrd_writer"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err, env=env,
            close_fds=True,
        )
        self.fd_out = self.proc.stdin.fileno()
        self.fd_in = self.proc.stdout.fileno()
        self.busy = False
        self.owner_pid = os.getpid()  # a forked child must not share this process's pipes

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd_out, view)
            view = view[n:]

    def reply(self, timeout_s: float = _REPLY_TIMEOUT_S) -> tuple:
        buf = b""
        deadline = time.monotonic() + timeout_s
        need = _HDR.size
        size = None
        while True:
            while len(buf) >= need:
                if size is None:
                    (size,) = _HDR.unpack(buf[: _HDR.size])
                    need = _HDR.size + size
                    continue
                return pickle.loads(buf[_HDR.size: need])
            left = deadline - time.monotonic()
            if left <= 0:
                raise RrdWriteError(f"rrd writer process: no answer within {timeout_s:g} s")
            ready, _, _ = select.select([self.fd_in], [], [], left)
            if ready:
                chunk = os.read(self.fd_in, 1 << 16)
                if not chunk:
                    raise RrdWriteError(f"rrd writer process exited ({self._why()})")
                buf += chunk

    def _why(self) -> str:
        try:
            code = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            code = None
        self.err.seek(0)
        tail = self.err.read()[-400:].decode("utf-8", "replace").strip().splitlines()
        last = tail[-1] if tail else "no message"
        return f"status {code}: {last}"

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except Exception:  # noqa: BLE001 - best effort at exit
            self.proc.kill()
        self.err.close()


_writer: _Writer | None = None
_writer_lock = threading.Lock()


def prestart() -> None:
    """Start the writer process now, so that its start-up (importing rerun) overlaps
    whatever comes next. Optional: the first :class:`RrdStream` starts it anyway."""
    try:
        _get_writer()
    except OSError:
        pass  # reported, with the fallback, when a stream is opened


def sync() -> None:
    """Wait until the writer process has done all it was asked, idle work included
    (benchmarks call this between timed runs, so one run's writing cannot slow the
    next one's measurement)."""
    w = _writer
    if w is None or w.owner_pid != os.getpid() or not w.alive() or w.busy:
        return
    try:
        w.send(_frame(("ping",)))
        if w.reply()[0] != "pong":
            _discard_writer(w)
    except (OSError, RrdWriteError):
        _discard_writer(w)


def _get_writer() -> _Writer:
    global _writer
    with _writer_lock:
        if _writer is None or _writer.owner_pid != os.getpid() or not _writer.alive():
            _writer = _Writer()
        return _writer


def _discard_writer(w: _Writer) -> None:
    """A writer that broke the protocol (no answer in time, a stray answer) is not
    reused: a late answer must never be read as the next file's."""
    global _writer
    with _writer_lock:
        if _writer is w:
            _writer = None
    try:
        w.proc.kill()
    except OSError:
        pass


@atexit.register
def _close_writer() -> None:
    global _writer
    if _writer is not None and _writer.owner_pid == os.getpid():
        _writer.close()
    _writer = None


class RrdStream:
    """One ``.rrd`` file, written by the writer process while runs happen.

    ``prefixes``: one entity-path prefix per run that will be logged (``""`` for a single
    run at the root), for the blueprint. :meth:`close` waits until the file is complete and
    returns its path; :meth:`abort` discards it. As a context manager: close on success,
    abort on an exception.
    """

    def __init__(self, path: str | os.PathLike[str], prefixes=("",), *, blueprint: bool = True):
        self.path = Path(path)
        self.prefixes = tuple(str(p) for p in prefixes) or ("",)
        self.blueprint = blueprint
        self.results: dict[str, Any] = {}
        self._w: _Writer | None = None
        self._failed: str | None = None
        self._closed = False
        self._files: list[str] = []  # shared recorder files, removed at the end
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # the writer fills a temporary file beside the target and renames it at the end
        fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                         suffix=".tmp")
        os.close(fd)
        try:
            w = _get_writer()
            with _writer_lock:
                if w.busy:
                    raise RrdWriteError("the rrd writer is in use by another open RrdStream")
                w.busy = True
            self._w = w
            self._send(("open", self._tmp, str(self.path), self.prefixes, blueprint))
        except (OSError, RrdWriteError) as exc:
            self._fail(f"{exc}")

    # -- plumbing --------------------------------------------------------------------

    def _send(self, msg: tuple) -> None:
        self._send_bytes(_frame(msg))

    def _send_bytes(self, data: bytes) -> None:
        if self._failed is not None or self._w is None:
            return
        try:
            self._w.send(data)
        except OSError as exc:  # the writer died: its stdin is a broken pipe
            self._fail(f"rrd writer process stopped ({exc.strerror or exc})")

    def _fail(self, why: str) -> None:
        if self._failed is None:
            self._failed = why

    def _release(self, ok: bool = False) -> None:
        if self._w is not None:
            self._w.busy = False
            self._w = None
        # after success the writer removes the shared files itself, once idle
        for name in ([] if ok else self._files) + [self._tmp]:
            try:
                os.unlink(name)  # the temporary file is normally gone already (renamed)
            except OSError:
                pass
        self._files.clear()

    # -- API -------------------------------------------------------------------------

    def sink(self, prefix: str = "") -> RunSink:
        """The hook for one run, to pass as ``RunOptions(rrd=...)``."""
        if self._closed:
            raise RrdWriteError("RrdStream is closed")
        return RunSink(self, str(prefix), variant=len(self.results))

    def close(self) -> Path:
        """Wait for the file to be complete; returns its path. Raises RrdWriteError."""
        if self._closed:
            return self.path
        self._closed = True
        try:
            if self._failed is None:
                self._send(("close",))
            if self._failed is None:
                try:
                    ans = self._w.reply()
                except RrdWriteError as exc:
                    self._fail(str(exc))
                    _discard_writer(self._w)
                    ans = None
                if ans is not None and ans[0] == "ok":
                    self._release(ok=True)
                    return self.path
                if ans is not None and ans[0] == "error":
                    self._fail(str(ans[1]))
                elif ans is not None:
                    self._fail(f"rrd writer process: unexpected answer {ans[0]!r}")
                    _discard_writer(self._w)
        finally:
            self._release()
        return self._fallback()

    def abort(self) -> None:
        """Discard the file (nothing is left at ``path``)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._failed is None:
                self._send(("abort",))
                if self._failed is None:
                    try:
                        if self._w.reply()[0] != "aborted":
                            _discard_writer(self._w)
                    except RrdWriteError:
                        _discard_writer(self._w)
        finally:
            self._release()

    def _fallback(self) -> Path:
        if not self.results:
            raise RrdWriteError(f"{self.path}: {self._failed}")
        warnings.warn(f"{self._failed}; writing {self.path} in this process", stacklevel=3)
        from . import rerun_log

        single = list(self.results.values())
        keyed = {p: r for p, r in self.results.items()}
        return rerun_log.save_rrd(single[0] if list(keyed) == [""] else keyed, self.path,
                                  blueprint=self.blueprint)

    def __enter__(self) -> RrdStream:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class RunSink:
    """What the loop sees of a stream: shared recorder arrays and a row-count hook."""

    every_steps = 500
    """Steps between two row-count messages (at 1 ms, 0.5 s of simulated time; the
    writer sends pieces of thousands of rows, see mjcoop.rrd_writer.PIECE_ROWS)."""

    def __init__(self, stream: RrdStream, prefix: str, variant: int, *, owns_stream=False):
        self.stream = stream
        self.prefix = prefix
        self.variant = variant
        self.owns_stream = owns_stream
        self._file: str | None = None
        self._map: mmap.mmap | None = None
        self._begun = False
        self._used = False

    def allocate(self, n_rows: int, n_cols: int, n_ctrl: int, n_sig: int):
        """The recorder's arrays (zeroed): rows x columns, controller times, controller
        signals. Shared with the writer when it runs; plain arrays otherwise."""
        if self._used:
            raise RrdWriteError("a RunSink serves one run: take another from RrdStream.sink()")
        self._used = True
        sizes = (n_rows * n_cols, n_ctrl, n_ctrl * n_sig)
        if self.stream._failed is None:
            try:
                fd, name = tempfile.mkstemp(prefix="mjcoop-rec-", suffix=".bin",
                                            dir=_shared_dir(8 * max(sum(sizes), 1)))
                try:
                    os.ftruncate(fd, 8 * max(sum(sizes), 1))
                    self._map = mmap.mmap(fd, 8 * max(sum(sizes), 1))
                finally:
                    os.close(fd)
                self._file = name
                self.stream._files.append(name)
                flat = np.frombuffer(self._map, dtype=np.float64)
            except OSError as exc:
                self.stream._fail(f"shared recorder memory: {exc}")
        if self._map is None:
            flat = np.zeros(max(sum(sizes), 1))
        a, b = sizes[0], sizes[0] + sizes[1]
        self._shape = (n_rows, n_cols, n_ctrl, n_sig)
        return (flat[:a].reshape(n_rows, n_cols), flat[a:b],
                flat[b:b + sizes[2]].reshape(n_ctrl, n_sig))

    def begin(self, layout: dict, scenario) -> None:
        """``layout``: column names, controller signal slices, units (see the loop)."""
        if self._file is None:
            return
        layout = {**layout, "scenario": _plain(scenario),
                  "road_patches": list(scenario.road.to_dicts())}
        self._begun = True
        self.stream._send(("run", self.prefix, self.variant, self._file, self._shape, layout))

    def publish(self, rows: int, ctrl_rows: int) -> None:
        self.stream._send_bytes(_frame(("rows", rows, ctrl_rows)))

    def last(self, rows: int, ctrl_rows: int) -> None:
        """The loop has ended with this many rows: the writer finishes the series."""
        self.stream._send(("last", rows, ctrl_rows))

    def end(self, result) -> None:
        """The summary is known; for a one-run stream, wait for the file."""
        self.stream.results[self.prefix] = result
        self.stream._send(("end", dict(result.summary)))
        if self.owns_stream:
            self.stream.close()

    def abort(self) -> None:
        """The run failed. Once it has logged anything, the stream's file is discarded
        (no half-written output); a run that failed before it began leaves a shared
        stream to the other runs."""
        if self.owns_stream or self._begun:
            self.stream.abort()


def _shared_dir(size: int) -> str | None:
    """/dev/shm (memory, no page-cache bookkeeping: page faults cost half) when it has
    room for the whole mapping, so a long run can never hit its limit; else the
    temporary directory."""
    try:
        st = os.statvfs("/dev/shm")
        if st.f_bavail * st.f_frsize > 2 * size:
            return "/dev/shm"
    except OSError:
        pass
    return None


def _plain(scenario) -> Any:
    to_dict = getattr(scenario, "to_dict", None)
    if callable(to_dict):
        try:
            return {"to_dict": to_dict()}
        except Exception:  # noqa: BLE001 - shown as repr instead
            pass
    return {"repr": repr(scenario)}
