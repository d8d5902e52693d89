"""The writer process of :mod:`mjcoop.rrd_stream` (its :func:`main` runs in a child Python).

Reads length-prefixed pickled messages on stdin, answers on stdout. One file at a time:

* ``("open", tmp_path, final_path, prefixes, blueprint)``: start a recording into
  ``tmp_path`` (with the default blueprint for ``prefixes``);
* ``("run", prefix, variant, shared_file, shape, layout)``: map the loop's recorder
  arrays and log the series' styles;
* ``("rows", rows, ctrl_rows)``: that many rows are final; send what is new;
* ``("last", rows, ctrl_rows)``: the loop has ended: the last rows, the 3D scene, the
  texts but the summary (which the parent computes meanwhile);
* ``("end", summary)``: the summary text;
* ``("ping", id)``: answer ``("pong", id)`` once everything before it is done;
* ``("close", id)``: finish the file, rename it to ``final_path``, answer
  ``("ok", id, path)`` or ``("error", id, message)``; ``("abort", id)``: discard it,
  answer ``("aborted", id)``. The parent skips answers whose id it no longer waits for.

Rows go to rerun in pieces of at least ``PIECE_ROWS`` (environment
``MJCOOP_RRD_PIECE_ROWS``, default 5000): rerun's cost per piece and entity is fixed,
so few large pieces cost least; the last piece is sent while the parent computes the
run's summary. Consecutive ``rows`` messages are merged, so a writer that falls behind
never works through a backlog. The process runs at the lowest priority (``nice 19``):
it takes only what the simulation leaves idle.

An error stops the file (the rest is ignored) and is answered at ``close``. Work that
does not depend on the next run (the default blueprint, deleting replaced files) is
done while idle. Only the parent talks to this process; it never opens a socket.
"""

from __future__ import annotations

import os

# Lowest priority, set before rerun starts its threads (they inherit it): the writer
# must never take a core from the simulation, only what the simulation leaves idle.
try:
    os.nice(19)
except (AttributeError, OSError):  # not available here: run at normal priority
    pass

import mmap
import pickle
import struct
import sys
import uuid
from types import SimpleNamespace

import numpy as np

from . import rerun_log as L
from .result import PLANT_CHANNELS

rr = L.rr
_HDR = struct.Struct("<I")
PIECE_ROWS = int(os.environ.get("MJCOOP_RRD_PIECE_ROWS", "5000"))


class _Run:
    def __init__(self, rec, prefix: str, variant: int, shared: str, shape, layout: dict):
        n_rows, n_cols, n_ctrl, n_sig = shape
        size = 8 * max(n_rows * n_cols + n_ctrl + n_ctrl * n_sig, 1)
        with open(shared, "rb") as fh:
            self.map = mmap.mmap(fh.fileno(), size, access=mmap.ACCESS_READ)
        self.shared = shared  # the parent unlinks it after the run (the mapping stays)
        flat = np.frombuffer(self.map, dtype=np.float64)
        a, b = n_rows * n_cols, n_rows * n_cols + n_ctrl
        table = flat[:a].reshape(n_rows, n_cols)
        sig_t = flat[a:b]
        sig = flat[b:b + n_ctrl * n_sig].reshape(n_ctrl, n_sig)
        plant = {name: table[:, i] for i, name in enumerate(layout["scalar_columns"])}
        base = len(layout["scalar_columns"])
        for i, name in enumerate(layout["wheel_columns"]):
            plant[name] = table[:, base + 4 * i: base + 4 * i + 4]
        ctrl = {}
        for name, (start, stop, n) in layout["signals"].items():
            ctrl[name] = sig[:, start] if n == 1 else sig[:, start:stop]
        units = layout["units"]
        self.layout = layout
        self.plant = plant
        self.units = units
        self.prefix = L._norm_prefix(prefix)
        self.variant = variant
        groups = [
            (plant["time_s"], L._channels(plant, units, PLANT_CHANNELS, "other", n_rows,
                                          L._PLANT_PATHS)),
            (sig_t, L._channels(ctrl, units, None, "controller", n_ctrl, L._CONTROLLER_PATHS)),
        ]
        self.series = L.SeriesWriter(rec, self.prefix, variant, groups)
        self.series.statics()

    def rows(self, rows: int, ctrl_rows: int, final: bool = False) -> None:
        # Pieces of PIECE_ROWS rows or more: rerun's cost per piece and entity is fixed,
        # so small pieces would cost more in all than the data.
        if final or rows - self.series.sent[0] >= PIECE_ROWS:
            self.series.push(0, rows, final=final)
            self.series.push(1, ctrl_rows, final=final)
            # hand the pieces to the encoder now (it runs while this process waits for
            # the next message), not at the batcher's next tick or at close
            self.series.rec.flush(timeout_sec=0.0)

    def last(self, rec, rows: int, ctrl_rows: int) -> None:
        """The loop has ended: the last rows, the 3D scene, the texts known so far.
        The parent computes the summary meanwhile."""
        self.rows(rows, ctrl_rows, final=True)
        scen = self.layout["scenario"]
        scenario = (SimpleNamespace(to_dict=lambda: scen["to_dict"]) if "to_dict" in scen
                    else _Repr(scen["repr"]))
        view = SimpleNamespace(
            traces={k: v[:rows] for k, v in self.plant.items()},
            controller_traces={}, units=self.units, summary={},
            road_patches=self.layout["road_patches"], scenario=scenario,
        )
        ns = L._sim_time_ns(view.traces["time_s"])
        L._log_3d(rec, view, self.prefix, ns, self.variant, L.RATE_3D_HZ)
        L._log_texts(rec, self.prefix, view, self.series.names(), summary=False)
        rec.flush(timeout_sec=0.0)

    def end(self, rec, summary: dict) -> None:
        L._log_summary(rec, self.prefix, SimpleNamespace(summary=summary))


class _Repr:
    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _blueprint_storage(prefixes: tuple):
    """The default blueprint, encoded, ready for a file sink. This is what
    ``RecordingStream.save(path, default_blueprint=...)`` does inside; doing it ahead
    (while idle) keeps it out of the next run. None if this rerun version differs."""
    try:
        from rerun.blueprint.api import create_in_memory_blueprint

        return create_in_memory_blueprint(application_id=L.APPLICATION_ID,
                                          blueprint=L.blueprint(list(prefixes))).storage
    except (ImportError, AttributeError, TypeError):
        return None


def _prebuild(state: dict) -> None:
    if state.get("bp") is None:
        state["bp"] = (("",), _blueprint_storage(("",)))


class _File:
    def __init__(self, state: dict, tmp: str, final: str, prefixes, blueprint: bool):
        self.tmp, self.final = tmp, final
        ps = tuple(L._norm_prefix(p) for p in prefixes) or ("",)
        self.rec = rr.RecordingStream(L.APPLICATION_ID, recording_id=uuid.uuid4(),
                                      make_default=False, make_thread_default=False)
        storage = None
        if blueprint:
            ready = state.pop("bp", None)
            storage = ready[1] if ready is not None and ready[0] == ps else None
            if storage is None:
                storage = _blueprint_storage(ps)
        if storage is not None:
            import rerun_bindings

            rerun_bindings.save(path=tmp, default_blueprint=storage,
                                recording=self.rec.to_native())
        else:
            self.rec.save(tmp, default_blueprint=L.blueprint(list(ps)) if blueprint else None)
        L._start(self.rec, list(ps))
        self.run: _Run | None = None


def _replace(tmp: str, final: str, state: dict) -> None:
    """Atomically put ``tmp`` at ``final``. Freeing an old file's blocks takes a few ms,
    so an old file is kept alive by a second link and deleted after the answer."""
    old = None
    if os.path.isfile(final):
        old = f"{tmp}.old"
        try:
            os.link(final, old)
        except OSError:
            old = None
    try:
        os.replace(tmp, final)
    except OSError:
        if old is not None:
            os.unlink(old)
        raise
    if old is not None:
        state.setdefault("trash", []).append(old)


def _empty_trash(state: dict) -> None:
    for name in state.pop("trash", []):
        try:
            os.unlink(name)
        except OSError:
            pass


def _finish(f: _File, keep: bool, state: dict) -> str | None:
    """Close ``f``'s recording; keep: rename it into place. Returns an error or None."""
    err = None
    f.run = None
    try:
        f.rec.flush()
        f.rec.disconnect()  # closes the file sink and writes the footer
    except Exception as exc:  # noqa: BLE001
        err = f"finishing the file: {exc}"
    if keep and err is None:
        try:
            _replace(f.tmp, f.final, state)
            return None
        except OSError as exc:
            err = f"{f.final}: {exc.strerror}"
    try:
        os.unlink(f.tmp)
    except OSError:
        pass
    return err


def _handle(state: dict, msg: tuple):
    """Apply one message; returns the answer to send, if any."""
    kind = msg[0]
    f: _File | None = state.get("file")
    if kind == "ping":
        return ("pong", msg[1])
    if kind == "open":
        if f is not None:  # a stream its parent dropped unclosed
            _finish(f, False, state)
        state["error"] = None
        state["file"] = None
        try:
            state["file"] = _File(state, *msg[1:])
        except Exception as exc:  # noqa: BLE001 - answered at close
            state["error"] = f"cannot start the recording: {exc}"
        return None
    if kind in ("close", "abort"):
        err = state.get("error")
        state["file"] = None
        if f is not None:
            err = _finish(f, kind == "close" and err is None, state) or err
        if kind == "abort":
            return ("aborted", msg[1])
        if err is None and f is not None:
            return ("ok", msg[1], f.final)
        return ("error", msg[1], err or "no recording was open")
    if f is None or state.get("error"):
        return None
    try:
        if kind == "run":
            f.run = _Run(f.rec, *msg[1:])
        elif kind == "rows" and f.run is not None:
            f.run.rows(msg[1], msg[2])
        elif kind == "last" and f.run is not None:
            f.run.last(f.rec, *msg[1:])
        elif kind == "end" and f.run is not None:
            f.run.end(f.rec, *msg[1:])
            f.run = None
    except Exception as exc:  # noqa: BLE001 - answered at close
        state["error"] = f"{type(exc).__name__}: {exc}"
    return None


def _frames(buf: bytearray) -> list[tuple]:
    out = []
    while len(buf) >= _HDR.size:
        (n,) = _HDR.unpack_from(buf)
        if len(buf) < _HDR.size + n:
            break
        out.append(pickle.loads(bytes(buf[_HDR.size:_HDR.size + n])))
        del buf[:_HDR.size + n]
    return out


def main() -> int:
    fd_in, fd_out = sys.stdin.fileno(), sys.stdout.fileno()
    buf = bytearray()
    state: dict = {}
    _prebuild(state)
    while True:
        chunk = os.read(fd_in, 1 << 16)
        if not chunk:  # the parent has gone: drop an unfinished file, leave at once
            f = state.get("file")
            if f is not None:
                for name in (f.tmp, f.run.shared if f.run is not None else None):
                    try:
                        os.unlink(name) if name else None
                    except OSError:
                        pass
            _empty_trash(state)
            # every finished file is complete on disk; skip rerun's slow teardown
            os._exit(0)
        buf += chunk
        msgs = _frames(buf)
        for i, msg in enumerate(msgs):
            if msg[0] == "rows" and i + 1 < len(msgs) and msgs[i + 1][0] == "rows":
                continue  # a later count supersedes this one
            if msg[0] == "ping":
                _empty_trash(state)
                _prebuild(state)
            answer = _handle(state, msg)
            if answer is not None:
                body = pickle.dumps(answer)
                os.write(fd_out, _HDR.pack(len(body)) + body)
                _empty_trash(state)
                _prebuild(state)  # idle now: get the next file's blueprint ready


if __name__ == "__main__":
    sys.exit(main())
