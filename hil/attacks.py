"""Attackers on the booster link, for tests and for trying the receiver by hand.

Each one is a second participant on the bus (its own python-can bus on the same channel):

* :class:`Spoofer`: a node that answers every ``VCU_BoosterCmd`` with a correctly
  checksummed ``BST_Status`` claiming ``pressure_pa`` (0 or 160 bar: release the brakes
  or lock them), echoing the command's alive counter and counting its own alive counter
  up by one per frame, as the genuine node does (``mirror=True``: the genuine node's last
  counter + 1, the most plausible counter there is). It has no key: with
  authentication on it cannot make the authentication frame.
* :class:`Duplicator`: resends every status frame it sees (and its authentication
  frame), unchanged (a gateway that forwards the bus back onto itself, a replaying
  node): the duplicated stream.
* :class:`CommandSpoofer`: sends ``VCU_BoosterCmd`` frames of its own (correct CRC, the
  genuine sender's counter + 1) asking for ``pressure_pa``: the other direction.
* :class:`Flooder`: ``frames_per_trigger`` random frames for every command it sees
  (random payload under the status identifier, or random identifiers), from a seeded
  generator.

``service()`` handles what is waiting on its bus (call it after the genuine node's, or
run it in a thread with :meth:`start_thread`). ``main_attack`` is ``python -m hil attack
{spoof,duplicate,flood} ...`` for a second process on a shared bus.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import can
import numpy as np

from . import protocol as P


class _Attacker(P.ThreadedService):
    @property
    def thread_name(self) -> str:
        return type(self).__name__

    def __init__(self, bus, dbc_path: str | None = None):
        self.bus = bus
        self.codec = P.Codec(dbc_path)
        self.sent = 0
        self.active = True
        """False: frames are read and ignored (an attacker that has not started yet)."""
        self._init_thread()

    def handle(self, msg) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _send(self, arbitration_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False,
                                      data=data), timeout=0.05)
            self.sent += 1
        except can.CanError:
            pass

    def service(self, timeout: float | None = 0.0) -> int:
        """Handle every frame waiting on the bus (the first waited for up to ``timeout``)."""
        return P.drain(self.bus, self._maybe_handle, timeout)

    def _maybe_handle(self, msg) -> None:
        if self.active:
            self.handle(msg)

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        stop = stop or self._stop
        t_end = None if duration_s is None else time.perf_counter() + duration_s
        while not stop.is_set() and (t_end is None or time.perf_counter() < t_end):
            self.service(0.05)


class Spoofer(_Attacker):
    """Answers each valid command with a status claiming ``pressure_pa``."""

    def __init__(self, bus, pressure_pa: float, *, mirror: bool = False, alive0: int = 0,
                 dbc_path: str | None = None):
        super().__init__(bus, dbc_path)
        self.pressure_pa = float(pressure_pa)
        self.mirror = bool(mirror)
        self.alive = int(alive0) % P.ALIVE_MOD

    def handle(self, msg) -> None:
        if msg.arbitration_id == self.codec.status_id and not msg.is_extended_id:
            kind, st = self.codec.check_status(msg)
            if kind == "ok" and self.mirror:
                self.alive = (st.alive + 1) % P.ALIVE_MOD
            return
        kind, cmd = self.codec.check_command(msg)
        if kind != "ok":
            return
        self._send(self.codec.status_id,
                   self.codec.encode_status(self.pressure_pa, P.STATE_ACTIVE, self.alive,
                                            cmd.alive))
        self.alive = (self.alive + 1) % P.ALIVE_MOD


class Duplicator(_Attacker):
    """Resends every status frame (and status authentication frame) it receives, byte
    for byte."""

    def handle(self, msg) -> None:
        if msg.arbitration_id in (self.codec.status_id, self.codec.status_auth_id) \
                and not msg.is_extended_id and not msg.is_error_frame:
            self._send(msg.arbitration_id, bytes(msg.data))


class Flooder(_Attacker):
    """``frames_per_trigger`` random frames per command seen: random 8-byte payloads under
    ``frame_id`` (default: the status identifier), or under random 11-bit identifiers
    with ``frame_id=None``."""

    def __init__(self, bus, frames_per_trigger: int = 1000, *, frame_id: int | None = -1,
                 seed: int = 0, dbc_path: str | None = None):
        super().__init__(bus, dbc_path)
        self.n = int(frames_per_trigger)
        self.frame_id = self.codec.status_id if frame_id == -1 else frame_id
        self.rng = np.random.default_rng(seed)

    def handle(self, msg) -> None:
        if msg.arbitration_id != self.codec.cmd_id or msg.is_extended_id:
            return
        self.burst(self.n)

    def burst(self, n: int) -> None:
        data = self.rng.integers(0, 256, size=(n, 8), dtype=np.uint8)
        ids = (np.full(n, self.frame_id) if self.frame_id is not None
               else self.rng.integers(0, 0x800, size=n))
        for i in range(n):
            self._send(int(ids[i]), data[i].tobytes())


class CommandSpoofer(_Attacker):
    """After every genuine command it sees, sends one of its own: PRESSURE_CONTROL at
    ``pressure_pa`` with the next alive counter and a correct CRC (no key)."""

    def __init__(self, bus, pressure_pa: float, dbc_path: str | None = None):
        super().__init__(bus, dbc_path)
        self.pressure_pa = float(pressure_pa)

    def handle(self, msg) -> None:
        kind, cmd = self.codec.check_command(msg)
        if kind != "ok":
            return
        self._send(self.codec.cmd_id,
                   self.codec.encode_command(self.pressure_pa, P.MODE_PRESSURE_CONTROL,
                                             cmd.alive + 1))


def main_attack(argv: list[str] | None = None) -> int:
    """``python -m hil attack {spoof,duplicate,flood} [bus options]``: run an attacker
    until SIGTERM/SIGINT or ``--duration``."""
    ap = argparse.ArgumentParser(prog="python -m hil attack",
                                 description="an attacker on the booster bus (tests, demos)")
    ap.add_argument("kind", choices=("spoof", "duplicate", "flood"))
    ap.add_argument("--interface", default="virtual")
    ap.add_argument("--channel", default="mjcoop-hil")
    ap.add_argument("--bus-arg", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--pressure-bar", type=float, default=0.0, help="spoof: claimed pressure")
    ap.add_argument("--mirror", action="store_true", help="spoof: the genuine counter + 1")
    ap.add_argument("--frames", type=int, default=100, help="flood: frames per command")
    ap.add_argument("--random-ids", action="store_true", help="flood: random identifiers")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args(argv)
    try:
        bus = P.open_bus(args.interface, args.channel, **P.parse_bus_args(args.bus_arg))
    except Exception as exc:  # noqa: BLE001 - one line, exit 2
        sys.stderr.write(f"python -m hil attack: error: cannot open {args.interface} "
                         f"{args.channel}: {exc}\n")
        return 2
    if args.kind == "spoof":
        att = Spoofer(bus, args.pressure_bar * P.PA_PER_BAR, mirror=args.mirror)
    elif args.kind == "duplicate":
        att = Duplicator(bus)
    else:
        att = Flooder(bus, args.frames, frame_id=None if args.random_ids else -1,
                      seed=args.seed)
    stop = P.child_stop_event()
    sys.stdout.write(f"attack ready {args.kind}\n")
    sys.stdout.flush()
    try:
        att.run(stop, duration_s=args.duration)
    finally:
        bus.shutdown()
    return 0
