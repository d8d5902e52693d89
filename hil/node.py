"""The emulated electric-booster ECU: ``BoosterBlock`` + pressure sensor behind the CAN
interface of ``booster.dbc``.

It receives ``VCU_BoosterCmd`` frames and answers with ``BST_Status`` frames. Two ways
of keeping time:

* ``lockstep``: the node advances its booster model by one cycle for every valid command
  frame it receives and replies at once (status = the pressure measured at the end of
  that cycle). Deterministic; the simulation's clock drives it. For CI.
* ``cyclic``: a real ECU: every ``cycle_s`` of wall clock it steps the model with the
  latest valid command (held) and sends a status frame, whether or not a command came.
  A command timeout (no valid command for 3 cycles, supervised from the first
  PRESSURE_CONTROL command after a reset) sets ``BstSt_FltCmdTimeout``, state DEGRADED,
  and the node releases its request at 100 bar/s (the emulator has no pedal to fall back
  on).

Either runs on any python-can interface. ``main_booster_node(argv)`` is the process
entry point (``mjcoop hil booster-node``, ``python -m hil booster-node``).

The model: :class:`~mjcoop.plant.actuator_blocks.BoosterBlock` at ``model_period_s``
(default 5 ms, the loop's block period, so the dead time is a whole number of periods),
``cycle_s / model_period_s`` sub-steps per cycle with the request held. The sensor adds
Gaussian noise (``noise_std_pa``, seeded generator), quantises to ``resolution_pa`` and
clamps to 0..250 bar (the DBC range).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from pathlib import Path

import can
import numpy as np

from mjcoop.errors import InputError, whole_steps
from mjcoop.inputs.actuator_params import BoosterParams
from mjcoop.outputs.files import atomic_open, check_target
from mjcoop.plant.actuator_blocks import BoosterBlock

from . import protocol as P
from .faults import FaultConfig, FaultSchedule
from .secoc import Authenticator, load_key

CMD_TIMEOUT_CYCLES = 3
RELEASE_RATE_PA_S = 1.0e7


class PressureSensor:
    """Master-cylinder pressure sensor: ``round((p + noise) / resolution) * resolution``,
    clamped to ``[0, max_pa]``. ``noise_std_pa = 0`` and ``resolution_pa = 0`` make it
    ideal."""

    def __init__(self, noise_std_pa: float = 2.0e3, resolution_pa: float = 1.0e3,
                 seed: int = 0, max_pa: float = 250e5):
        for name, v in (("noise_std_pa", noise_std_pa), ("resolution_pa", resolution_pa)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise InputError(f"sensor.{name}: must be a finite number >= 0, got {v!r}")
        self.noise_std_pa = float(noise_std_pa)
        self.resolution_pa = float(resolution_pa)
        self.seed = int(seed)
        self.max_pa = float(max_pa)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def measure(self, p_pa: float) -> float:
        p = float(p_pa)
        if self.noise_std_pa > 0.0:
            p += self.noise_std_pa * float(self._rng.standard_normal())
        if self.resolution_pa > 0.0:
            p = round(p / self.resolution_pa) * self.resolution_pa
        return min(max(p, 0.0), self.max_pa)


class BoosterNode(P.ThreadedService):
    """The booster ECU on ``bus``.

    Parameters
    ----------
    bus : a python-can bus (the node never closes a bus it did not open).
    params : the booster model (the same :class:`BoosterParams` as the simulation's).
    mode : ``"lockstep"`` or ``"cyclic"``.
    cycle_s : status cycle (default: the DBC's, 10 ms); a whole number of model periods.
    model_period_s : period of the booster model inside the node (default 5 ms).
    noise_std_pa, resolution_pa, seed : the pressure sensor.
    faults : :class:`FaultConfig` injected on the status frames.
    key : the authentication key (:mod:`hil.secoc`): commands count only with a valid
        authentication frame, and every status frame is followed by one.
    """

    thread_name = "booster-node"

    def __init__(self, bus, params: BoosterParams | None = None, *, mode: str = "lockstep",
                 cycle_s: float | None = None, model_period_s: float = 0.005,
                 noise_std_pa: float = 2.0e3, resolution_pa: float = 1.0e3, seed: int = 0,
                 faults: FaultConfig | None = None, dbc_path: str | None = None,
                 key: bytes | None = None):
        if mode not in ("lockstep", "cyclic"):
            raise InputError(f"node mode: must be lockstep or cyclic, got {mode!r}")
        self.bus = bus
        self.mode = mode
        self.codec = P.Codec(dbc_path)
        self.cycle_s = float(cycle_s if cycle_s is not None else self.codec.cycle_s)
        self.substeps = whole_steps(self.cycle_s, model_period_s, "hil.cycle_ms",
                                    "model periods")
        self.params = params or BoosterParams()
        self.model = BoosterBlock(self.params, model_period_s)
        # its compiled step loaded now (numba's cache), not in the first cycle's deadline
        self.model.step(0.0)
        self.sensor = PressureSensor(noise_std_pa, resolution_pa, seed,
                                     max_pa=self.codec.status_max_pa)
        self.faults = FaultSchedule(faults or FaultConfig(), self.cycle_s)
        self.auth = Authenticator(key) if key is not None else None
        self._not_mine = frozenset((self.codec.bms_id, self.codec.bms_auth_id))
        self._pending: list[tuple[bytes, P.Command]] = []
        self.rx_counts = {k: 0 for k in ("ok", "foreign_id", "bad_length", "bad_checksum",
                                         "decode_error", "error_frame", "alive_repeat",
                                         "alive_gap", "auth_fail", "stale")}
        self.tx_frames = 0
        self.tx_errors = 0
        self.resets = 0
        self._init_thread()
        self._power_up()

    # -- state ----------------------------------------------------------------
    def _power_up(self) -> None:
        """Power-on / reboot state: model at rest, counters from 0, state INIT."""
        self.model.reset()
        self.n = 0
        self.state = P.STATE_INIT
        self.request_pa = 0.0
        self.cmd_mode = P.MODE_STANDBY
        self.echo = 0
        self.tx_alive = 0
        self.boot_left = 0
        self.cmd_age = 0
        self.flt_crc = False
        self.flt_alive = False
        self.last_cmd_alive = None
        self.last_frame: bytes | None = None
        self.delayed: deque = deque()
        self.p_true = 0.0
        self.p_meas = 0.0

    def reset(self) -> None:
        """RESET command: re-initialise the model, sensor and fault schedule (the alive
        counter goes on, so that a repeated reset looks like ordinary frames)."""
        alive = self.tx_alive
        self._power_up()
        self.tx_alive = alive
        self.sensor.reset()
        self.faults.reset()
        self.state = P.STATE_STANDBY
        self.resets += 1

    # -- receive --------------------------------------------------------------
    def handle(self, msg: can.Message) -> bool:
        """One received frame. Returns True when it was a valid command (and, in
        lockstep, the node ran a cycle or a reset and replied). With a key a command
        counts only when its authentication frame follows."""
        if self.auth is not None and msg.arbitration_id == self.codec.cmd_auth_id \
                and not msg.is_extended_id:
            return self._authenticate(msg)
        if msg.arbitration_id in self._not_mine and not msg.is_extended_id:
            return False  # a frame of the database for another node (a booster filters it)
        kind, cmd = self.codec.check_command(msg)
        if kind != "ok":
            if kind == "bad_checksum":
                self.flt_crc = True
            self.rx_counts[kind] += 1
            return False
        if self.auth is not None:
            if len(self._pending) >= 4:
                del self._pending[0]
                self.rx_counts["auth_fail"] += 1
            self._pending.append((bytes(msg.data), cmd))
            return False
        return self._act(cmd)

    def _authenticate(self, msg: can.Message) -> bool:
        got = self.codec.decode_auth(self.codec.cmd_auth, msg)
        pend = self._pending
        if got is not None:
            fv, mac = got
            for i in range(len(pend) - 1, -1, -1):
                if self.auth.matches(self.codec.cmd_id, pend[i][0], fv, mac):
                    _, cmd = pend.pop(i)
                    # older commands still waiting were never authenticated
                    self.rx_counts["auth_fail"] += i
                    del pend[:i]
                    if not self.auth.fresh(fv):
                        self.rx_counts["stale"] += 1
                        return False
                    self.auth.accept(fv)
                    return self._act(cmd)
        self.rx_counts["auth_fail"] += 1
        return False

    def _act(self, cmd: P.Command) -> bool:
        """A command that passed every check (and its authentication)."""
        if self.last_cmd_alive is not None and cmd.mode != P.MODE_RESET:
            delta = (cmd.alive - self.last_cmd_alive) % P.ALIVE_MOD
            if delta == 0:
                self.rx_counts["alive_repeat"] += 1
                self.flt_alive = True
                return False
            if delta != 1:
                self.rx_counts["alive_gap"] += 1
                self.flt_alive = True
        self.rx_counts["ok"] += 1
        self.last_cmd_alive = cmd.alive
        if cmd.mode == P.MODE_RESET:
            self.reset()
            self.last_cmd_alive = cmd.alive
            self.echo = cmd.alive
            self._send(self._status_frame())
            return True
        if self.boot_left > 0:  # booting: commands are not seen (lockstep: time goes on)
            if self.mode == "lockstep":
                self.cycle()
            return False
        self.request_pa = cmd.pressure_pa if cmd.mode == P.MODE_PRESSURE_CONTROL else 0.0
        self.cmd_mode = cmd.mode
        self.echo = cmd.alive
        self.cmd_age = 0
        if self.mode == "lockstep":
            self.cycle()
        return True

    def service(self, timeout: float | None = 0.0) -> int:
        """Handle every frame waiting on the bus (the first waited for up to
        ``timeout``). Returns the number of frames handled."""
        return P.drain(self.bus, self.handle, timeout)

    # -- one cycle ------------------------------------------------------------
    def cycle(self) -> None:
        """Advance one cycle: model, sensor, status frame (through the faults)."""
        n = self.n
        fs = self.faults
        if fs.restart_now(n):
            fs.mark("restart", n)
            fs.restarted = True
            keep_n = n
            self._power_up()
            self.n = keep_n
            self.boot_left = fs.boot_cycles
        if self.boot_left > 0:
            self.boot_left -= 1
            self.n = n + 1
            return
        if self.mode == "cyclic" and self.cmd_mode == P.MODE_PRESSURE_CONTROL:
            self.cmd_age += 1  # supervised from the first pressure-control command on
        timed_out = self.cmd_age > CMD_TIMEOUT_CYCLES
        if timed_out:
            dp = RELEASE_RATE_PA_S * self.cycle_s
            self.request_pa = max(0.0, self.request_pa - dp)
        ref = self.request_pa
        for _ in range(self.substeps):
            p = self.model.step(ref)
        self.p_true = p
        self.p_meas = self.sensor.measure(p)
        if timed_out:
            new_state = P.STATE_DEGRADED
        elif self.cmd_mode == P.MODE_PRESSURE_CONTROL:
            new_state = P.STATE_ACTIVE
        else:
            new_state = P.STATE_STANDBY
        if self.state != P.STATE_INIT:  # the first frame after power-up says INIT
            self.state = new_state
        bits = (int(timed_out) | (int(self.flt_crc) << 1) | (int(self.flt_alive) << 2))
        self.flt_crc = self.flt_alive = False
        # faults on the way out
        if fs.frozen(n) and self.last_frame is not None:
            fs.mark("alive_frozen", n)
            data = self.last_frame
        else:
            data = self._status_frame(bits)
        self.last_frame = data
        self.state = new_state
        self._flush_delayed(n)
        if fs.silent_now(n):
            fs.mark("silent", n)
        else:
            drop = fs.draw("drop", fs.cfg.drop_rate, n)
            delay = fs.delay_cycles > 0 and fs.draw("delay", fs.cfg.delay_rate, n)
            corrupt = fs.draw("corrupt", fs.cfg.corrupt_rate, n)
            if corrupt and not drop:
                fs.mark("corrupt", n)
                data = self._corrupted(data)
            if drop:
                fs.mark("drop", n)
            elif delay:
                fs.mark("delay", n)
                due = (n + fs.delay_cycles) if self.mode == "lockstep" else (
                    time.perf_counter() + fs.cfg.delay_s)
                self.delayed.append((due, data))
            else:
                self._send(data)
            if fs.draw("babble", fs.cfg.babble_rate, n):
                fs.mark("babble", n)
                self._babble(data)
        self.n = n + 1

    def _status_frame(self, bits: int = 0) -> bytes:
        data = self.codec.encode_status(self.p_meas, self.state, self.tx_alive, self.echo, bits)
        self.tx_alive = (self.tx_alive + 1) % P.ALIVE_MOD
        return data

    def _corrupted(self, data: bytes) -> bytes:
        """The same signals with a wrong checksum (encoded by cantools)."""
        d = self.codec.status.decode(data, decode_choices=False, scaling=False)
        d[P.ST_CRC] = (d[P.ST_CRC] + 0x5A) % 256
        return self.codec.status.encode(d, scaling=False, strict=True)

    def _babble(self, data: bytes) -> None:
        kind = self.faults.next_babble()
        if kind == 0:  # a frame of another ECU that happens to look like ours
            self._send_raw(can.Message(arbitration_id=0x3A5, is_extended_id=False, data=data))
        elif kind == 1:  # our ID, truncated
            self._send_raw(can.Message(arbitration_id=self.codec.status_id,
                                       is_extended_id=False, data=data[:5]))
        else:
            self._send_raw(can.Message(arbitration_id=self.codec.status_id,
                                       is_extended_id=False, data=self._corrupted(data)))

    def _flush_delayed(self, n: int) -> None:
        now = time.perf_counter()
        while self.delayed:
            due, data = self.delayed[0]
            if (self.mode == "lockstep" and due > n) or (self.mode == "cyclic" and due > now):
                break
            self.delayed.popleft()
            self._send(data)

    def _send(self, data: bytes) -> None:
        self._send_raw(can.Message(arbitration_id=self.codec.status_id, is_extended_id=False,
                                   data=data))
        if self.auth is not None:
            fv, mac = self.auth.sign(self.codec.status_id, data)
            self._send_raw(can.Message(arbitration_id=self.codec.status_auth_id,
                                       is_extended_id=False,
                                       data=self.codec.encode_auth(self.codec.status_auth,
                                                                   fv, mac)))

    def _send_raw(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=0.05)
            self.tx_frames += 1
        except can.CanError:
            self.tx_errors += 1

    # -- running --------------------------------------------------------------
    def run(self, stop: threading.Event | None = None, duration_s: float | None = None,
            idle_exit_s: float | None = None) -> None:
        """Serve until ``stop`` is set, ``duration_s`` passed, or (lockstep) no frame came
        for ``idle_exit_s``."""
        stop = stop or self._stop
        t_end = math.inf if duration_s is None else time.perf_counter() + duration_s
        if self.mode == "lockstep":
            last = time.perf_counter()
            while not stop.is_set() and time.perf_counter() < t_end:
                t = time.perf_counter()
                if self.service(timeout=0.05):
                    last = time.perf_counter()
                    continue
                if idle_exit_s is not None and time.perf_counter() - last > idle_exit_s:
                    return
                if time.perf_counter() - t < 0.01:  # recv returned at once: link gone?
                    time.sleep(0.01)
            return
        t0 = time.perf_counter()
        k = 0
        last = t0
        while not stop.is_set():
            k += 1
            due = t0 + k * self.cycle_s
            while True:  # receive commands until the cycle is due
                t = time.perf_counter()
                rem = due - t
                if rem <= 0:
                    break
                if self.service(timeout=rem):
                    last = time.perf_counter()
                elif time.perf_counter() - t < 0.5 * rem:  # recv returned at once
                    time.sleep(min(rem, 0.002))
            now = time.perf_counter()
            if now > t_end or (idle_exit_s is not None and now - last > idle_exit_s):
                return
            if now - due > 10 * self.cycle_s:  # fell far behind (suspended): re-anchor
                t0, k = now, 0
            self.cycle()

    def report(self) -> dict:
        return {
            "mode": self.mode,
            "cycle_s": self.cycle_s,
            "cycles": self.n,
            "tx_frames": self.tx_frames,
            "tx_errors": self.tx_errors,
            "rx": dict(self.rx_counts),
            "resets": self.resets,
            "injected_first_cycle": dict(self.faults.injected),
            "injected_counts": {k: v for k, v in self.faults.counts.items() if v},
        }


# -- process entry point ------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mjcoop hil booster-node",
        description="Emulated electric-booster ECU on a CAN bus (booster.dbc).")
    ap.add_argument("--interface", default="virtual",
                    help="python-can interface: virtual (default), socketcan, socketcand, pcan, "
                         "kvaser, vector, ...")
    ap.add_argument("--channel", default="mjcoop-hil", help="channel (e.g. can0, PCAN_USBBUS1)")
    ap.add_argument("--bitrate", type=int, default=None, help="bit/s (hardware interfaces)")
    ap.add_argument("--bus-arg", action="append", default=[], metavar="KEY=VALUE",
                    help="extra interface argument, e.g. host=127.0.0.1 port=29536 (repeatable)")
    ap.add_argument("--mode", choices=("lockstep", "cyclic"), default="cyclic",
                    help="lockstep: one cycle per command (CI); cyclic: wall-clock ECU (default)")
    ap.add_argument("--cycle-ms", type=float, default=None, help="status cycle (default: DBC, 10)")
    ap.add_argument("--model-period-ms", type=float, default=5.0)
    ap.add_argument("--noise-bar", type=float, default=0.02, help="sensor noise std (bar)")
    ap.add_argument("--resolution-bar", type=float, default=0.01, help="sensor quantum (bar)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--booster-json", default=None,
                    help='BoosterParams fields as JSON, e.g. \'{"bandwidth_rad_s": 22.6}\'')
    ap.add_argument("--faults-json", default=None, help="FaultConfig fields as JSON")
    ap.add_argument("--duration", type=float, default=None, help="exit after S seconds")
    ap.add_argument("--idle-exit", type=float, default=None,
                    help="exit when no frame came for S seconds")
    ap.add_argument("--report", default=None, metavar="PATH.json",
                    help="write the node's report here on exit")
    ap.add_argument("--key-file", default=None, metavar="PATH",
                    help="authenticate commands and status frames with this key "
                         "(hexadecimal, 16-64 bytes; docs/hil.md)")
    return ap


def main_booster_node(argv: list[str] | None = None) -> int:
    """``mjcoop hil booster-node``. Returns the exit status (0; 2 on bad options or a bus
    that cannot be opened). Stops on SIGTERM / SIGINT, when the parent process dies, or
    after ``--duration`` / ``--idle-exit``."""
    args = build_parser().parse_args(argv)
    try:
        params = BoosterParams(**json.loads(args.booster_json)) if args.booster_json else None
        faults = FaultConfig.from_dict(json.loads(args.faults_json)) if args.faults_json else None
        kw = P.parse_bus_args(args.bus_arg)
        key = load_key(args.key_file) if args.key_file else None
        if args.report:
            check_target(Path(args.report), "--report", ".json")
    except (ValueError, TypeError, InputError) as exc:
        sys.stderr.write(f"mjcoop hil booster-node: error: {exc}\n")
        return 2
    try:
        bus = P.open_bus(args.interface, args.channel, args.bitrate, **kw)
    except Exception as exc:  # noqa: BLE001 - any interface error: one line, exit 2
        sys.stderr.write(f"mjcoop hil booster-node: error: cannot open {args.interface} "
                         f"{args.channel}: {exc}\n")
        return 2
    try:
        node = BoosterNode(bus, params, mode=args.mode,
                           cycle_s=None if args.cycle_ms is None else args.cycle_ms / 1e3,
                           model_period_s=args.model_period_ms / 1e3,
                           noise_std_pa=args.noise_bar * P.PA_PER_BAR,
                           resolution_pa=args.resolution_bar * P.PA_PER_BAR,
                           seed=args.seed, faults=faults, key=key)
    except InputError as exc:
        bus.shutdown()
        sys.stderr.write(f"mjcoop hil booster-node: error: {exc}\n")
        return 2
    stop = P.child_stop_event()
    sys.stdout.write(f"booster-node ready {args.interface} {args.channel} {args.mode} "
                     f"cycle {node.cycle_s * 1e3:g} ms\n")
    sys.stdout.flush()
    try:
        node.run(stop, duration_s=args.duration, idle_exit_s=args.idle_exit)
    finally:
        if args.report:  # whole or not at all: a temporary file beside it, renamed
            with atomic_open(args.report, "w") as fh:
                json.dump(node.report(), fh)
        bus.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main_booster_node())
