"""CAN traffic logs of a HIL run: BLF and ASC through python-can's writers.

:class:`CanLog` writes every frame the simulation side sends (``is_rx=False``) and
receives (``is_rx=True``), accepted or not, to any number of files; the format follows
the suffix, ``.blf`` (``can.BLFWriter``) or ``.asc`` (``can.ASCWriter``), nothing else
(python-can's ``can.Logger`` would quietly pick its plain-text format for an unknown
one). Each log is written to ``.NAME.partial-PID`` beside its target and renamed onto it
when closed (:mod:`mjcoop.outputs.files`): a log is always a complete file, and a killed run
leaves only the partial file, removed by the next run that writes NAME. The directory
must exist. Timestamps are ``t0 + simulated time`` in lockstep (so a log lines up with
the run's traces) and wall clock in realtime. Read back with :func:`read_log`
(``can.LogReader``) and decode with :func:`decode_log` (the DBC).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import can

from mjcoop.outputs.files import clean_partials, partial_path

from .protocol import PA_PER_BAR, load_db

WRITERS = {".blf": can.BLFWriter, ".asc": can.ASCWriter}


class CanLog:
    """Open log writers for ``paths``; ``write(msg, timestamp, is_rx)``; ``close()``."""

    def __init__(self, paths, channel: int = 0):
        self.paths = [Path(p) for p in (paths or ())]
        self.channel = channel
        self.writers = []
        self._files: list[tuple[Path, Path]] = []  # (partial, target)
        self.frames = 0
        self.errors = 0
        try:
            for p in self.paths:
                writer_cls = WRITERS.get(p.suffix.lower())
                if writer_cls is None:
                    raise ValueError(f"CAN log {p}: the file name must end in .blf or .asc")
                clean_partials(p)
                tmp = partial_path(p)
                self.writers.append(writer_cls(tmp))
                self._files.append((tmp, p))
        except BaseException:
            self.abort()
            raise
        self.t0 = time.time()

    def __bool__(self) -> bool:
        return bool(self.writers)

    def write(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        if not self.writers:
            return
        m = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                        is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=bytes(msg.data),
                        channel=self.channel, is_rx=is_rx)
        self.frames += 1
        for w in self.writers:
            try:
                w.on_message_received(m)
            except Exception:  # noqa: BLE001 - logging must never stop the run
                self.errors += 1

    def close(self) -> None:
        """Finish each file and rename it onto its target (also after a failed or
        interrupted run: the log then holds the frames up to that point, whole)."""
        for w, (tmp, target) in zip(self.writers, self._files):
            try:
                w.stop()
                os.replace(tmp, target)
            except Exception:  # noqa: BLE001 - a log that cannot be finished is dropped
                self.errors += 1
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
        self.writers = []
        self._files = []

    def abort(self) -> None:
        """Drop every file (nothing renamed into place)."""
        for w, (tmp, _target) in zip(self.writers, self._files):
            with contextlib.suppress(Exception):
                w.stop()
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self.writers = []
        self._files = []


def read_log(path) -> list[can.Message]:
    """All frames of a BLF / ASC / ... log, with python-can's LogReader."""
    with can.LogReader(str(path)) as reader:
        return list(reader)


def decode_log(path, dbc_path: str | None = None) -> dict[str, list[tuple[float, bool, dict]]]:
    """Frames of ``path`` decoded with the DBC: ``{message name: [(t_rel_s, is_rx,
    signals), ...]}`` with pressures also given in Pa (``*_pa`` keys). Frames that do not
    decode (foreign IDs, malformed) are listed under ``"undecodable"``."""
    db = load_db(dbc_path)
    msgs = read_log(path)
    out: dict[str, list] = {"undecodable": []}
    t0 = msgs[0].timestamp if msgs else 0.0
    for m in msgs:
        t = m.timestamp - t0
        try:
            d = db.get_message_by_frame_id(m.arbitration_id)
            sig = d.decode(bytes(m.data), decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001
            out["undecodable"].append((t, m.is_rx, {"id": m.arbitration_id, "data": bytes(m.data)}))
            continue
        for k in list(sig):
            if k.endswith(("Pressure", "PressureReq")):
                sig[k + "_pa"] = float(sig[k]) * PA_PER_BAR
        out.setdefault(d.name, []).append((t, m.is_rx, sig))
    return out
