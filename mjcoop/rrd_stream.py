"""Write a run's ``.rrd`` while the run happens, on the other core.

rerun's encoder needs the interpreter lock, and the step loop holds it: written from the
simulating process, a recording costs a sizeable fraction of the run (see the README's
benchmarks). So a *writer process* (:mod:`mjcoop.rrd_writer` in a child Python that
imports this very package, and rerun) does the rerun work. The loop records into arrays that live in a shared file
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
import re
import select
import struct
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RrdWriteError

__all__ = ["RrdFallbackWarning", "RrdStream", "RunSink", "RrdWriteError", "prestart", "sync"]

_HDR = struct.Struct("<I")
_REPLY_TIMEOUT_S = 120.0
_SEND_TIMEOUT_S = 2.0
_NAME_RE = re.compile(r"[^A-Za-z0-9_.-]+")  # as mjcoop.rerun_log cleans result names
_ROOT = str(Path(__file__).resolve().parents[1])
# the writer imports this very package, whatever its own sys.path would find first
_LAUNCH = ("import sys; sys.path.insert(0, sys.argv[1]); "
           "from mjcoop.rrd_writer import main; sys.exit(main())")


class RrdFallbackWarning(UserWarning):
    """The writer process failed; the file was written in the simulating process."""


def _frame(msg: tuple) -> bytes:
    body = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    return _HDR.pack(len(body)) + body


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp's files are 0600


class _Writer:
    """The writer process and its two pipes. Requests that expect an answer carry an
    id, echoed in the answer: an answer to an earlier, abandoned request is skipped."""

    def __init__(self) -> None:
        self.err = tempfile.TemporaryFile()
        env = {**os.environ, "TELEMETRY_ENABLED": "false"}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _LAUNCH, _ROOT],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err, env=env,
            close_fds=True,
        )
        self.fd_out = self.proc.stdin.fileno()
        self.fd_in = self.proc.stdout.fileno()
        os.set_blocking(self.fd_out, False)  # a hung writer must not hang the step loop
        self.busy = False
        self.owner_pid = os.getpid()  # a forked child must not share this process's pipes
        self._ids = 0
        self._buf = bytearray()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        deadline = None
        while view:
            try:
                view = view[os.write(self.fd_out, view):]
            except BlockingIOError:  # the pipe is full: the writer is not reading
                deadline = deadline or time.monotonic() + _SEND_TIMEOUT_S
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([], [self.fd_out], [], left)[1]:
                    raise RrdWriteError("rrd writer process: not reading its input") from None

    def request(self, kind: str) -> int:
        self._ids += 1
        self.send(_frame((kind, self._ids)))
        return self._ids

    def reply(self, want: int, timeout_s: float = _REPLY_TIMEOUT_S) -> tuple:
        deadline = time.monotonic() + timeout_s
        while True:
            while len(self._buf) >= _HDR.size:
                (size,) = _HDR.unpack_from(self._buf)
                if len(self._buf) < _HDR.size + size:
                    break
                msg = pickle.loads(bytes(self._buf[_HDR.size:_HDR.size + size]))
                del self._buf[:_HDR.size + size]
                if msg[1] == want:
                    return msg
            left = deadline - time.monotonic()
            if left <= 0:
                raise RrdWriteError(f"rrd writer process: no answer within {timeout_s:g} s")
            try:
                ready = select.select([self.fd_in], [], [], left)[0]
                chunk = os.read(self.fd_in, 1 << 16) if ready else None
            except OSError as exc:  # e.g. a platform whose select() takes no pipes
                raise RrdWriteError(f"rrd writer process: {exc}") from None
            if chunk is not None:
                if not chunk:
                    raise RrdWriteError(f"rrd writer process exited ({self._why()})")
                self._buf += chunk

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
        """End of input: the writer leaves at once (its files are complete). Not waited
        for beyond a moment: one still importing rerun leaves when it reads the end."""
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=0.2)
        except (OSError, subprocess.TimeoutExpired):
            pass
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
        w.reply(w.request("ping"))
    except BaseException:
        _discard_writer(w)
        raise


def _get_writer() -> _Writer:
    global _writer
    with _writer_lock:
        if _writer is None or _writer.owner_pid != os.getpid() or not _writer.alive():
            _writer = _Writer()
        return _writer


def _discard_writer(w: _Writer | None) -> None:
    """A writer whose conversation broke (no answer in time, a send that failed, an
    interrupted wait) is not reused: the next stream gets a fresh process."""
    global _writer
    if w is None:
        return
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


def _clean(prefix: str) -> str:
    return _NAME_RE.sub("_", str(prefix).strip("/")).strip("_")


def _unlink(names) -> None:
    for name in names:
        try:
            os.unlink(name)
        except OSError:
            pass


def _abandoned(w: _Writer | None, names: list) -> None:
    """A stream dropped without close/abort: free the writer, remove its files."""
    if w is not None:
        w.busy = False
    _unlink(names)


class RrdStream:
    """One ``.rrd`` file, written by the writer process while runs happen.

    ``prefixes``: the runs that will be logged, by name (entity-path prefix ``name/``),
    for the blueprint; the default ``("",)`` is one run at the root. Names are cleaned as
    :func:`mjcoop.rerun_log.save_rrd` cleans them. :meth:`close` waits until the file is
    complete and returns its path; :meth:`abort` discards it. As a context manager: close
    on success, abort on an exception.
    """

    def __init__(self, path: str | os.PathLike[str], prefixes=("",), *, blueprint: bool = True):
        self.path = Path(path)
        names = [_clean(p) for p in prefixes] or [""]
        if len(set(names)) != len(names):
            raise ValueError(f"prefixes collide after cleaning: {list(prefixes)}")
        if "" in names and len(names) > 1:
            raise ValueError("prefixes: the root run ('') cannot share a file with named runs")
        self.prefixes = tuple(names)
        self.blueprint = blueprint
        self.results: dict[str, Any] = {}
        self._w: _Writer | None = None
        self._failed: str | None = None
        self._aborted = False
        self._closed = False
        self._used: set[str] = set()
        self._runs_begun = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # the writer fills a temporary file beside the target and renames it at the end
        fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                         suffix=".tmp")
        os.close(fd)
        os.chmod(self._tmp, _FILE_MODE)
        self._files: list[str] = [self._tmp]  # removed at the end, whatever happens
        self._finalizer = weakref.finalize(self, _abandoned, None, self._files)
        try:
            w = _get_writer()
            with _writer_lock:
                if w.busy:
                    raise RrdWriteError("the rrd writer is in use by another open RrdStream")
                w.busy = True
            self._w = w
            self._finalizer.detach()
            self._finalizer = weakref.finalize(self, _abandoned, w, self._files)
            self._send(("open", self._tmp, str(self.path), self.prefixes, blueprint))
        except (OSError, RrdWriteError) as exc:
            self._fail(f"{exc}")

    # -- plumbing --------------------------------------------------------------------

    def _send(self, msg: tuple) -> None:
        if self._failed is not None or self._w is None:
            return
        try:
            data = _frame(msg)
        except Exception as exc:  # noqa: BLE001 - unpicklable scenario data
            self._fail(f"rrd writer process: cannot send {msg[0]!r}: {exc}")
            self._break()
            return
        self._send_bytes(data)

    def _send_bytes(self, data: bytes) -> None:
        if self._failed is not None or self._w is None:
            return
        try:
            self._w.send(data)
        except (OSError, RrdWriteError) as exc:  # dead (broken pipe) or not reading
            self._fail(str(exc) if isinstance(exc, RrdWriteError)
                       else f"rrd writer process stopped ({exc.strerror or exc})")
            self._break()

    def _fail(self, why: str) -> None:
        if self._failed is None:
            self._failed = why

    def _break(self) -> None:
        """The conversation with the writer is over: it is killed, never reused."""
        _discard_writer(self._w)
        self._release()

    def _release(self) -> None:
        if self._w is not None:
            self._w.busy = False
            self._w = None
        self._finalizer.detach()
        _unlink(self._files)  # the shared files and the temporary .rrd (if not renamed)
        self._files.clear()

    def _ask(self, kind: str) -> tuple | None:
        """Send ``kind`` and wait for its answer; None (and the writer discarded) if the
        conversation broke. An interrupted wait kills the writer before anything else."""
        w = self._w
        try:
            return w.reply(w.request(kind))
        except RrdWriteError as exc:
            self._fail(str(exc))
        except BaseException:
            self._fail("interrupted")
            self._break()
            raise
        self._break()
        return None

    # -- API -------------------------------------------------------------------------

    def sink(self, prefix: str = "") -> RunSink:
        """The hook for one run, to pass as ``RunOptions(rrd=...)``."""
        if self._closed:
            raise RrdWriteError(f"{self.path}: the stream is closed")
        name = _clean(prefix)
        if name not in self.prefixes:
            raise ValueError(f"prefix {prefix!r} is not one of this stream's {self.prefixes}")
        if name in self._used:
            raise ValueError(f"prefix {prefix!r}: a run has already been logged under it")
        self._used.add(name)
        return RunSink(self, name)

    def close(self) -> Path:
        """Wait for the file to be complete; returns its path. Raises RrdWriteError."""
        if self._aborted:
            raise RrdWriteError(f"{self.path}: not written (a run failed)")
        if self._closed:
            return self.path
        self._closed = True
        ans = None
        if self._failed is None and self._w is not None:
            ans = self._ask("close")
            if ans is not None and ans[0] == "ok":
                self._release()
                return self.path
            if ans is not None:
                self._fail(str(ans[2]) if ans[0] == "error" else f"answer {ans[0]!r}")
        self._release()
        return self._fallback()

    def abort(self) -> None:
        """Discard the file (nothing is left at ``path``); later runs are refused."""
        if self._closed:
            return
        self._closed = self._aborted = True
        if self._failed is None and self._w is not None:
            ans = self._ask("abort")
            if ans is not None and ans[0] != "aborted":
                self._break()
        self._fail("aborted")
        self._release()

    def _fallback(self) -> Path:
        if not self.results:
            raise RrdWriteError(f"{self.path}: {self._failed}")
        warnings.warn(f"{self._failed}; writing {self.path} in this process",
                      RrdFallbackWarning, stacklevel=3)
        try:
            from . import rerun_log
        except ImportError as exc:
            raise RrdWriteError(f"{self.path}: {self._failed}; and rerun cannot be imported "
                                f"here ({exc})") from None
        keyed = dict(self.results)
        return rerun_log.save_rrd(keyed[""] if list(keyed) == [""] else keyed, self.path,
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

    def __init__(self, stream: RrdStream, prefix: str, *, owns_stream: bool = False):
        self.stream = stream
        self.prefix = prefix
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
        if self.stream._aborted:
            raise RrdWriteError(f"{self.stream.path}: the stream was aborted")
        self._used = True
        sizes = (n_rows * n_cols, n_ctrl, n_ctrl * n_sig)
        nbytes = 8 * max(sum(sizes), 1)
        if self.stream._failed is None:
            name = None
            try:
                fd, name = tempfile.mkstemp(prefix="mjcoop-rec-", suffix=".bin")
                self.stream._files.append(name)
                try:
                    # reserve the blocks: a full disk is an OSError here, never a SIGBUS
                    # in the step loop
                    if hasattr(os, "posix_fallocate"):
                        os.posix_fallocate(fd, 0, nbytes)
                    else:
                        os.ftruncate(fd, nbytes)
                    self._map = mmap.mmap(fd, nbytes)
                finally:
                    os.close(fd)
                self._file = name
            except OSError as exc:
                self._map = None
                self.stream._fail(f"shared recorder memory: {exc}")
                self.stream._break()
        flat = (np.frombuffer(self._map, dtype=np.float64) if self._map is not None
                else np.zeros(max(sum(sizes), 1)))
        a, b = sizes[0], sizes[0] + sizes[1]
        self._shape = (n_rows, n_cols, n_ctrl, n_sig)
        return (flat[:a].reshape(n_rows, n_cols), flat[a:b],
                flat[b:b + sizes[2]].reshape(n_ctrl, n_sig))

    def begin(self, layout: dict, scenario) -> None:
        """``layout``: column names, controller signal slices, units (see the loop)."""
        self._begun = True
        variant = self.stream._runs_begun  # colours: the order in which runs are logged
        self.stream._runs_begun += 1
        if self._file is None:
            return
        layout = {**layout, "scenario": _plain(scenario),
                  "road_patches": list(scenario.road.to_dicts())}
        self.stream._send(("run", self.prefix, variant, self._file, self._shape, layout))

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
        """The run failed. Once it has begun, the stream's file is discarded (no
        half-written output); a run that failed before it began leaves a shared stream
        to the other runs."""
        if self.owns_stream or self._begun:
            self.stream.abort()


def _plain(scenario) -> Any:
    to_dict = getattr(scenario, "to_dict", None)
    if callable(to_dict):
        try:
            return {"to_dict": to_dict()}
        except Exception:  # noqa: BLE001 - shown as repr instead
            pass
    return {"repr": repr(scenario)}
