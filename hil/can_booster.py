"""The simulation side of the booster HIL: a booster block whose pressure comes over CAN.

:class:`CanBooster` has the interface of :class:`~mjcoop.plant.actuator_blocks.BoosterBlock`
(``period_s``, ``reset()``, ``step(p_cmd_pa) -> p_pa``, ``output``, ``state``), so
``run(scenario, RunOptions(booster=CanBooster(...)))`` runs the loop over CAN: the
pressure commands go out as ``VCU_BoosterCmd`` frames and the pressure returned to the
loop (the line pressure, and the booster pressure sensor the controller sees) comes from
``BST_Status`` frames.

Rates. The loop calls ``step()`` every block period (``sim.actuator_period_s``, 5 ms);
the CAN cycle is 10 ms by default (the DBC's). ``cycle_s`` must be a whole multiple
``r`` of ``period_s``: every ``r``-th call (calls 0, r, 2r, ...) exchanges frames, the
calls in between hold the last pressure (the command given on those calls is not sent;
the node holds the previous request, as a real booster does between frames). With
``cycle_s = period_s`` every call exchanges.

Reception. A :class:`StatusListener` (a python-can ``Listener``) takes every frame off
the bus: fed by a python-can ``Notifier`` thread when the node is elsewhere (thread,
process, machine), or pumped from the bus right after the command when the node is
driven in this process (lockstep, deterministic). Per cycle it keeps a bounded number of
frames (what a CAN bus can carry in a cycle) and counts the rest, so a flood costs the
loop a bounded amount of work and is reported as a fault.

Modes.

* ``lockstep``: each exchange sends the command and waits (``rx_timeout_s``) for the
  status that answers it (``BstSt_CmdAliveEcho`` = the command's alive counter). The node
  must be in lockstep mode: it advances its model one cycle per command. With ``node=``
  (a :class:`~hil.node.BoosterNode` on the same bus, in this process) the node is driven
  directly after each send and nothing waits on a clock: deterministic and as fast as the
  loop. Otherwise the node runs elsewhere and a missing answer costs ``rx_timeout_s`` of
  wall time (two cycles once in fallback). Two answers to one command are a collision
  (an E2E error).
* ``realtime``: ``step()`` paces the loop to the wall clock: call ``k`` starts at
  ``t0 + k period_s`` (sleep, then a short spin). An exchange takes the newest usable
  status that arrived since the last one and sends the command (the node is cyclic, on
  its own clock). Overruns and step-start jitter are measured.

Supervision (both modes): the AUTOSAR-style E2E receiver of :mod:`hil.e2e` (profile
check per frame: identifier, length, CRC with the data ID, alive counter against
``max_delta_counter``; a state machine over a window of cycles). A status is used only
while the state machine is ``INIT`` or ``VALID`` and its cycle had no error, and only if
it is current (lockstep: answers this cycle's command; realtime: one of the last
``max_echo_lag + 1``). With a key (``key=``, :mod:`hil.secoc`) a status counts only with
its authentication frame; frames that fail authentication are dropped and counted.

Fallback: when the state machine goes ``INVALID`` (``timeout``: ``timeout_cycles``
cycles without usable data; ``invalid``: too many errors in the window; a node restart)
the returned pressure moves (at most ``fallback_ramp_pa_s``, 100 bar/s) towards the
fallback target and :attr:`fault_active` is set (the loop passes it to the controller as
``Sensors.booster_fault``). ``fallback="model"`` (default): the target is this side's own
booster model (the same BoosterParams, run on the same commands all along), never above
the command. ``fallback="release"``: 0 (the booster is taken to release; the controller
must stop the car with the motors). Back in ``VALID`` (``recovered``) the returned
pressure ramps (same rate) to the measured one and follows it again.

The returned pressure is always finite and within ``0..max_pressure_pa``; no exception
escapes ``step()``: bus errors are counted as ``tx_error`` / ``rx_error``; anything else
counts ``internal_error`` and falls back at once.

The battery's regenerative limit (``BMS_RegenLimit``). A CanBooster is also the loop's
``RunOptions.battery`` (``run_hil`` passes it; a caller of ``run`` passes
``battery=cb`` itself, or nothing is published nor taken from the bus): the loop calls :meth:`regen_limit_w` at every block tick with the
scenario's limit now, and the plant's motors and ``Sensors.regen_power_limit_w`` take
what it returns. ``regen_limit_source="scenario"`` (default): it returns the scenario's
value and publishes it once per CAN cycle (after the command), so that an ECU on the bus
sees the limit the simulated motors obey. ``"bus"``: the limit comes from the frames of
a real BMS or a test bench, supervised like the status stream (CRC with the data ID,
alive counter, with a key its authentication frame, an E2E state machine of its own with
the same thresholds): before the first valid frame, the scenario's value; then the
last valid frame's, held; once the state machine goes ``INVALID`` (``timeout_cycles``
cycles without a valid frame, or too many errors) 0 W, regeneration off, until
``recover_cycles`` good cycles bring it back: a VCU must not regenerate on a limit it
can no longer trust, and the friction brakes take over. Its events are counted apart
(:attr:`bms_counts`; ``report()["bms"]``), and never touch the booster's fallback.
"""

from __future__ import annotations

import math
import threading
import time

import can
import numpy as np

from mjcoop.errors import InputError
from mjcoop.inputs.actuator_params import BoosterParams
from mjcoop.plant.actuator_blocks import BoosterBlock

from . import e2e as E
from . import protocol as P
from .logs import CanLog
from .secoc import Authenticator

REJECT_KINDS = ("foreign_id", "bad_length", "bad_checksum", "decode_error", "error_frame",
                "alive_frozen", "wrong_sequence", "late", "auth_fail", "stale", "flood",
                "collision")
EVENT_KINDS = REJECT_KINDS + ("missing", "timeout", "invalid", "restart", "alive_gap",
                              "node_fault", "implausible", "tx_error", "rx_error",
                              "internal_error", "nan_command", "recovered", "fallback")
BMS_REJECT_KINDS = ("bad_length", "bad_checksum", "decode_error", "implausible",
                    "alive_frozen", "wrong_sequence", "auth_fail", "stale", "flood")
BMS_EVENT_KINDS = BMS_REJECT_KINDS + ("alive_gap", "timeout", "invalid", "recovered", "tx_error")
"""Events of the ``BMS_RegenLimit`` stream (:attr:`CanBooster.bms_counts`)."""
REGEN_SOURCES = ("scenario", "bus")
# frames judged per cycle beyond which the pump gives up for this cycle (a flooder that
# outruns the receiver must not keep the loop in the pump)
_PUMP_MAX = 200_000


class HilConnectError(InputError):
    """No booster answered the reset handshake (wrong interface/channel, node not
    running)."""


class RealtimePacer:
    """Wall-clock pacing of a periodic loop: :meth:`wait(i)` returns at
    ``t0 + i period_s`` (``t0``: the first call), sleeping and then spinning the last
    ``spin_s``. A call that arrives after its start time is an overrun (the previous
    period's work ran past this deadline); it does not wait. Step-start jitter = actual
    start - scheduled start. More than 10 periods behind: re-anchor (``resyncs``).

    ``CanBooster`` uses one at its block period; the loop may use one per physics step
    instead (then ``CanBooster(pace=False)``).
    """

    def __init__(self, period_s: float, spin_s: float = 0.0005):
        self.period_s = float(period_s)
        self.spin_s = float(spin_s)
        self.idle = None
        """An idle task: ``idle(until)`` is called in a wait that has more than
        ``idle_guard_s`` to spare, ``until`` the ``time.perf_counter()`` by which it must
        return (the start time less the guard); it does what fits and keeps the rest for
        the next call (e.g. a live viewer's sender)."""
        self.idle_guard_s = 50e-6
        self.reset()

    def reset(self) -> None:
        self._t0 = None
        self.overruns = 0
        self.resyncs = 0
        self._jitter = []
        self._late = []
        self.idle_calls = 0
        self.idle_overshoots = 0

    def wait(self, i: int) -> None:
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now - i * self.period_s
        sched = self._t0 + i * self.period_s
        late = now - sched
        if late > 0.0 and self._jitter:
            self.overruns += 1
            self._late.append(late)
            if late > 10 * self.period_s:
                self._t0 += late
                self.resyncs += 1
                sched = now
        else:
            idle = self.idle
            if idle is not None and sched - now > self.idle_guard_s:
                self.idle_calls += 1
                idle(sched - self.idle_guard_s)
                if time.perf_counter() > sched:  # the task ran past the start time
                    self.idle_overshoots += 1
            spin = self.spin_s
            while True:
                rem = sched - time.perf_counter()
                if rem <= 0.0:
                    break
                if rem > spin:
                    time.sleep(rem - spin)
        self._jitter.append(time.perf_counter() - sched)

    def stats(self) -> dict:
        j = np.asarray(self._jitter) * 1e6
        late = np.asarray(self._late) * 1e6
        return {
            "hil_overruns": int(self.overruns),
            "hil_jitter_p50_us": float(np.percentile(j, 50)) if j.size else 0.0,
            "hil_jitter_p99_us": float(np.percentile(j, 99)) if j.size else 0.0,
            "hil_jitter_max_us": float(j.max()) if j.size else 0.0,
            "hil_overrun_max_us": float(late.max()) if late.size else 0.0,
            "hil_resyncs": int(self.resyncs),
            "hil_paced_steps": len(self._jitter),
            **({"hil_idle_calls": int(self.idle_calls),
                "hil_idle_overshoots": int(self.idle_overshoots)} if self.idle is not None else {}),
        }


class StatusListener(can.Listener):
    """Takes the frames off the bus for :class:`CanBooster` (python-can ``Listener``).

    Runs in a ``Notifier`` thread or is fed by :meth:`CanBooster._pump`; either way it
    does no more per frame than count it and append it to the cycle's buffer while the
    buffer holds fewer than ``max_frames`` frames, so that a flood costs a counter
    increment per frame and the loop at most ``max_frames`` frames per cycle.
    :meth:`take` hands over what came since the last call.
    """

    def __init__(self, stream_ids: tuple[int, ...], max_frames: int):
        self.stream_ids = frozenset(stream_ids)
        self.max_frames = int(max_frames)
        self._cond = threading.Condition()
        self._buf: list = []
        self._total = 0
        self._stream = 0
        self._errors = 0
        self._last_exc = None

    def on_message_received(self, msg) -> None:
        with self._cond:
            self._total += 1
            stream = msg.arbitration_id in self.stream_ids
            if stream:
                self._stream += 1
            if len(self._buf) < self.max_frames:
                self._buf.append(msg)
                if stream:
                    self._cond.notify()

    def on_error(self, exc: Exception) -> None:
        """A receive error in the Notifier thread: counted; a short pause so that a bus
        that fails at once on every call does not spin a core."""
        with self._cond:
            self._errors += 1
            self._last_exc = repr(exc)
        time.sleep(0.02)

    def take(self, wait_s: float = 0.0):
        """``(frames, total, stream, rx_errors, last_exception)`` since the last call,
        waiting up to ``wait_s`` for a status-stream frame if none is there."""
        with self._cond:
            if wait_s > 0.0 and self._stream == 0:
                self._cond.wait(wait_s)
            out = (self._buf, self._total, self._stream, self._errors, self._last_exc)
            self._buf = []
            self._total = self._stream = self._errors = 0
            self._last_exc = None
        return out


class _Pending:
    """A status frame that passed its CRC and waits for its authentication frame."""

    __slots__ = ("age", "data", "status")

    def __init__(self, data, status):
        self.data = data
        self.status = status
        self.age = 0


def _aged(pending: list, event) -> list:
    """``pending`` a cycle older: a frame still waiting for its authentication frame after
    one more cycle counts ``auth_fail`` (through ``event``) and is dropped."""
    keep = []
    for p in pending:
        p.age += 1
        if p.age > 1:
            event("auth_fail")
        else:
            keep.append(p)
    return keep


class CanBooster:
    """Booster over CAN; see the module docstring.

    Parameters
    ----------
    bus : an open python-can bus; None: open ``interface`` / ``channel`` / ``bitrate`` /
        ``bus_kwargs`` (closed by :meth:`close`).
    period_s : the loop's block period (``vehicle.sim.actuator_period_s``).
    mode : ``"lockstep"`` or ``"realtime"``.
    cycle_s : CAN cycle (default: the DBC's GenMsgCycleTime, 10 ms), a multiple of
        ``period_s``.
    params : booster parameters of the fallback model (and the pressure ceiling).
    node : a :class:`~hil.node.BoosterNode` to drive directly (lockstep, in-process).
    rx_timeout_s : lockstep wait for an answer when the node is not driven directly.
    timeout_cycles, recover_cycles : cycles without usable data that make a timeout, OK
        cycles in a row that end the fallback (:class:`~hil.e2e.E2EConfig`).
    window_cycles, max_errors, max_delta_counter : the E2E window, the errors it may hold
        in VALID, the largest accepted alive-counter step (:class:`~hil.e2e.E2EConfig`).
    max_echo_lag : realtime: how many commands back a status may answer.
    fallback : ``"model"`` or ``"release"``; fallback_ramp_pa_s : its rate.
    key : bytes of the authentication key (:mod:`hil.secoc`); None: no authentication.
    log : paths of CAN logs (``.blf``, ``.asc``, ...) written from each :meth:`reset`.
    reset_timeout_s : how long :meth:`reset` waits for the node's handshake reply.
    require_node : :meth:`reset` raises :class:`HilConnectError` if no node answers
        (else the run starts in fallback).
    pace : realtime only: pace the loop at each ``step()`` (block period). False when the
        loop paces itself per physics step with a :class:`RealtimePacer` of its own.
    regen_limit_source : ``"scenario"`` (publish the scenario's regenerative limit) or
        ``"bus"`` (take it from ``BMS_RegenLimit`` frames); module docstring.
    """

    def __init__(self, bus=None, *, period_s: float = 0.005, mode: str = "lockstep",
                 cycle_s: float | None = None, params: BoosterParams | None = None,
                 node=None, interface: str = "virtual", channel="mjcoop-hil",
                 bitrate: int | None = None, bus_kwargs: dict | None = None,
                 rx_timeout_s: float = 1.0, timeout_cycles: int = 3, recover_cycles: int = 3,
                 window_cycles: int = 10, max_errors: int = 1, max_delta_counter: int = 3,
                 max_echo_lag: int = 2, fallback: str = "model",
                 fallback_ramp_pa_s: float = 1.0e7, key: bytes | None = None, log=None,
                 reset_timeout_s: float = 5.0, require_node: bool = True,
                 spin_s: float = 0.0005, pace: bool = True, dbc_path: str | None = None,
                 regen_limit_source: str = "scenario"):
        if mode not in ("lockstep", "realtime"):
            raise InputError(f"hil.mode: must be lockstep or realtime, got {mode!r}")
        if fallback not in ("model", "release"):
            raise InputError(f"hil.fallback: must be model or release, got {fallback!r}")
        if regen_limit_source not in REGEN_SOURCES:
            raise InputError(f"hil.regen_limit_source: must be scenario or bus, got "
                             f"{regen_limit_source!r}")
        self.e2e_cfg = E.E2EConfig(max_delta_counter=max_delta_counter,
                                   window_cycles=window_cycles, max_errors_valid=max_errors,
                                   timeout_cycles=timeout_cycles,
                                   recover_cycles=recover_cycles)
        self.e2e_cfg.validate()
        self.codec = P.Codec(dbc_path)
        self.period_s = float(period_s)
        self.cycle_s = float(cycle_s if cycle_s is not None else self.codec.cycle_s)
        r = self.cycle_s / self.period_s
        self.ratio = round(r)
        if self.ratio < 1 or abs(r - self.ratio) > 1e-6:
            raise InputError(f"hil.cycle_ms: {self.cycle_s * 1e3:g} ms must be a whole multiple "
                             f"of the block period {self.period_s * 1e3:g} ms")
        self.mode = mode
        self.params = params or BoosterParams()
        self.p_max = float(self.params.max_pressure_pa)
        self._shadow = BoosterBlock(self.params, self.period_s)
        # its compiled step loaded now (numba's cache), not inside the first cycle
        self._shadow.step(0.0)
        self._shadow.reset()
        self.node = node
        self.auth = Authenticator(key) if key is not None else None
        self.regen_limit_source = regen_limit_source
        self._bms_rx = regen_limit_source == "bus"
        # the BMS is a sender of its own: its freshness values are its own (simulated BMS)
        # or checked against a reference of their own (a BMS on the bus)
        self.bms_auth = Authenticator(key) if key is not None else None
        self.bms_sm = E.E2EStateMachine(self.e2e_cfg)
        self._bms_counter = E.CounterCheck(self.e2e_cfg.max_delta_counter)
        self.rx_timeout_s = float(rx_timeout_s)
        self.timeout_cycles = timeout_cycles
        self.recover_cycles = recover_cycles
        self.max_echo_lag = int(max_echo_lag)
        self.fallback = fallback
        self.fallback_ramp_pa_s = float(fallback_ramp_pa_s)
        self.log_paths = list(log or ())
        self.reset_timeout_s = float(reset_timeout_s)
        self.require_node = require_node
        self.pace = bool(pace)
        self.pacer = RealtimePacer(self.period_s, spin_s)
        self.sm = E.E2EStateMachine(self.e2e_cfg)
        self._counter = E.CounterCheck(self.e2e_cfg.max_delta_counter)
        self._bus_budget = E.bus_frames_per_cycle(self.cycle_s)
        stream = (self.codec.status_id, self.codec.status_auth_id)
        self.listener = StatusListener(stream, self._bus_budget)
        self._log = None
        self._cmd_alive = 0
        self._closed = False
        self._closers = []
        self.local_node = None
        """A node this object's owner runs in a thread (realtime, local): reported."""
        self.node_process = None
        self._own_bus = bus is None
        self.bus = bus if bus is not None else P.open_bus(interface, channel, bitrate,
                                                            **(bus_kwargs or {}))
        self.bus_desc = f"{getattr(self.bus, 'channel_info', interface)}"
        self.notifier = None
        if node is None:
            try:
                self.notifier = can.Notifier(self.bus, [self.listener], timeout=0.05)
            except Exception:  # noqa: BLE001 - e.g. no fileno(): pump the bus instead
                self.notifier = None
        self._init_state()

    # -- state ----------------------------------------------------------------
    def _init_state(self) -> None:
        self._clear_counts()
        self.status_ok = 0
        self.calls = 0
        self.cycles = 0
        self.fallback_cycles = 0
        self.max_consecutive_missing = 0
        self.lost_frames = 0
        self.frames_rx = 0
        self.frames_dropped = 0
        self._out = 0.0
        self._p_meas = 0.0
        self._p_cmd = 0.0
        self._recovering = False
        self._node_fault = False
        self._seen_valid = False
        self._since_frame = 0
        self._sent_alive = []
        self._pending: list[_Pending] = []
        self._last_exc = None
        self.sm.reset(E.NODATA)
        self._counter.resync()
        self._begin_cycle(None)
        self.pacer.reset()
        self._t_log0 = time.time()
        self._init_bms()

    def _init_bms(self) -> None:
        self.bms_counts = {k: 0 for k in BMS_EVENT_KINDS}
        self.bms_first_cycle: dict[str, int] = {}
        self.bms_frames_sent = 0
        self.bms_frames_ok = 0
        self._bms_alive = 0
        self._regen_profile_w = None
        """The scenario's limit the loop gave last (published; None: not yet given)."""
        self._regen_bus_w = 0.0
        """The value of the last valid frame (bus)."""
        self._bms_since = 0
        self._bms_pending: list[_Pending] = []
        self.bms_sm.reset(E.NODATA)
        self._bms_counter.resync()
        self._bms_begin_cycle()

    def _clear_counts(self) -> None:
        self.counts = {k: 0 for k in EVENT_KINDS}
        self.first_cycle: dict[str, int] = {}
        self.event_cycles: dict[str, list[int]] = {k: [] for k in EVENT_KINDS}
        self.e2e_status_counts = [0] * len(E.STATUS_NAMES)

    @property
    def _in_fallback(self) -> bool:
        return self.sm.state == E.INVALID

    def reset(self) -> None:
        """New run: clear counters, reset the fallback model, (re)open the logs, and
        reset the node (``BstCmd_Mode = RESET``, wait for its answer)."""
        self._init_state()
        self._shadow.reset()
        if self._log is not None:
            self._log.close()
        self._log = CanLog(self.log_paths) if self.log_paths else None
        if self._log is not None:
            self._t_log0 = self._log.t0
        ok = self._handshake()
        if not ok:
            if self.require_node:
                hint = ", and do both sides have the same key?" if self.auth else "?"
                raise HilConnectError(
                    f"hil: no booster answered on {self.bus_desc} within "
                    f"{self.reset_timeout_s:g} s (is the node running, in {self.mode} "
                    f"timing{hint})")
            self.sm.force_invalid()
            self._event("timeout")
            self._event("fallback")

    def _handshake(self) -> bool:
        deadline = time.perf_counter() + self.reset_timeout_s
        retry = 0.0 if self.node is not None else 0.25
        while True:
            alive = self._next_alive()
            if not self._send(P.MODE_RESET, 0.0, alive, t_sim=0.0):
                return False
            self._begin_cycle(alive)
            if self.node is not None:
                self.node.service(0.0)
                self._pump()
                self._collect(0.0, 0.0)
            else:
                t_try = min(time.perf_counter() + retry, deadline)
                while not any(st.state != P.STATE_INIT for st in self._candidates):
                    rem = t_try - time.perf_counter()
                    if rem <= 0.0:
                        break
                    self._collect(rem, 0.0)
            # the answer says STANDBY: a frame saying INIT is the node's first after
            # power-up, sent before our reset (its echo may match by chance)
            answers = [st for st in self._candidates if st.state != P.STATE_INIT]
            if answers:
                self._p_meas = self._clamp(answers[-1].pressure_pa)
                self._settle()
                # the handshake is not part of the run's counts, nor the frames sent
                # before it: the alive counter starts afresh with the run's first frame
                # (the freshness reference of the authentication stays)
                self._clear_counts()
                self.lost_frames = 0
                self.sm.reset(E.INIT)
                self._counter.resync()
                self._since_frame = 0
                self._node_fault = False
                return True
            if self.node is not None or time.perf_counter() >= deadline:
                return False

    def _settle(self) -> None:
        """After the handshake (remote lockstep node): take the stray answers to repeated
        resets, so that their counters are the reference."""
        if self.node is not None or self.mode == "realtime":
            return
        self._begin_cycle(-1)
        self._collect(0.02, 0.0)
        time.sleep(0.02)
        self._collect(0.0, 0.0)

    # -- bus --------------------------------------------------------------------
    def _next_alive(self) -> int:
        a = self._cmd_alive
        self._cmd_alive = (a + 1) % P.ALIVE_MOD
        return a

    def _send(self, mode: int, p_cmd: float, alive: int, t_sim: float) -> bool:
        try:
            data = self.codec.encode_command(p_cmd, mode, alive)
            msg = can.Message(arbitration_id=self.codec.cmd_id, is_extended_id=False, data=data)
            self.bus.send(msg, timeout=0.05)
            amsg = None
            if self.auth is not None:
                fv, mac = self.auth.sign(self.codec.cmd_id, data)
                amsg = can.Message(arbitration_id=self.codec.cmd_auth_id, is_extended_id=False,
                                   data=self.codec.encode_auth(self.codec.cmd_auth, fv, mac))
                self.bus.send(amsg, timeout=0.05)
        except Exception as exc:  # noqa: BLE001 - any bus failure is counted, not raised
            self._event("tx_error")
            self._last_exc = repr(exc)
            return False
        self._sent_alive.append(alive)
        if len(self._sent_alive) > 16:
            del self._sent_alive[0]
        if self._log is not None:
            t = self._log_time(t_sim)
            self._log.write(msg, t, is_rx=False)
            if amsg is not None:
                self._log.write(amsg, t, is_rx=False)
        return True

    def _pump(self) -> None:
        """Without a Notifier (node driven in this process): move what is waiting on the
        bus into the listener, now."""
        if self.notifier is not None:
            return
        on_msg = self.listener.on_message_received
        for _ in range(_PUMP_MAX):
            try:
                msg = self.bus.recv(timeout=0.0)
            except Exception as exc:  # noqa: BLE001
                self._event("rx_error")
                self._last_exc = repr(exc)
                return
            if msg is None:
                return
            on_msg(msg)

    def _log_time(self, t_sim: float) -> float:
        if self.mode == "lockstep":
            return self._t_log0 + t_sim
        return time.time()

    # -- checks -----------------------------------------------------------------
    def _event(self, kind: str, n: int = 1) -> None:
        self.counts[kind] += n
        self.first_cycle.setdefault(kind, self.cycles)
        cyc = self.event_cycles[kind]
        if len(cyc) < 4096 and (not cyc or cyc[-1] != self.cycles):
            cyc.append(self.cycles)

    def _clamp(self, p: float) -> float:
        if not math.isfinite(p):
            return 0.0
        return min(max(p, 0.0), self.p_max)

    def _begin_cycle(self, expected: int | None) -> None:
        """Start collecting a cycle. ``expected``: the echo a lockstep answer must carry
        (-1: none is current); None: realtime (one of the recent commands)."""
        self._expected = expected
        self._status = E.NONEWDATA
        self._candidates = []
        self._n_total = 0
        self._n_stream = 0
        self._examined = 0
        self._restart_seen = False

    def _worse(self, status: int) -> None:
        if status > self._status:
            self._status = status

    def _collect(self, wait_s: float, t_sim: float) -> None:
        """Take what the listener has (waiting up to ``wait_s`` for a status frame) and
        judge it into the current cycle."""
        frames, total, stream, errors, exc = self.listener.take(wait_s)
        if errors:
            self._event("rx_error", errors)
            self._last_exc = exc
        if not total:
            return
        self.frames_rx += total
        self.frames_dropped += total - len(frames)
        self._n_total += total
        self._n_stream += stream
        log = self._log
        sid, aid = self.codec.status_id, self.codec.status_auth_id
        bid, baid = self.codec.bms_id, self.codec.bms_auth_id
        limit = self.e2e_cfg.max_frames_per_cycle
        for msg in frames:
            if log is not None:
                log.write(msg, self._log_time(t_sim), is_rx=True)
            if msg.is_error_frame or msg.is_remote_frame:
                self._event("error_frame")
                continue
            fid = msg.arbitration_id
            if self._bms_rx and (fid == bid or fid == baid) and not msg.is_extended_id:
                self._bms_n += 1
                if self._bms_n > limit:
                    continue  # a flood: judged at the end of the cycle
                if fid == bid:
                    self._on_bms(msg)
                elif self.bms_auth is not None:
                    self._on_bms_auth(msg)
                else:
                    self._bms_event("auth_fail")  # an authentication frame nobody asked for
                continue
            if msg.is_extended_id or (fid != sid and fid != aid):
                self._event("foreign_id")
                continue
            self._examined += 1
            if self._examined > limit:
                continue  # a flood: judged at the end of the cycle
            if fid == sid:
                self._on_status(msg)
            elif self.auth is not None:
                self._on_status_auth(msg)
            else:
                self._event("foreign_id")

    def _on_status(self, msg) -> None:
        kind, st = self.codec.check_status(msg)
        if kind != "ok":
            self._event(kind)
            if self.auth is None:
                self._worse(E.ERROR)
            return
        if self.auth is None:
            self._judge(st)
            return
        if len(self._pending) >= self.e2e_cfg.max_frames_per_cycle:
            self._event("auth_fail")
            del self._pending[0]
        self._pending.append(_Pending(bytes(msg.data), st))

    def _on_status_auth(self, msg) -> None:
        p = self._authenticated(msg, self.codec.status_auth, self.codec.status_id,
                                self._pending, self.auth, self._event)
        if p is not None:
            self._judge(p.status)

    def _authenticated(self, msg, auth_msg, frame_id, pend, auth, event):
        """The pending frame that the authentication frame ``msg`` vouches for (removed
        from ``pend``), or None after telling ``event`` why not (``auth_fail``: no such
        frame or a bad MAC; ``stale``: a freshness value already used)."""
        got = self.codec.decode_auth(auth_msg, msg)
        if got is None:
            event("auth_fail")
            return None
        fv, mac = got
        for i in range(len(pend) - 1, -1, -1):
            if auth.matches(frame_id, pend[i].data, fv, mac):
                p = pend.pop(i)
                break
        else:
            event("auth_fail")
            return None
        if not auth.fresh(fv):
            event("stale")
            return None
        auth.accept(fv)
        return p

    def _judge(self, st) -> None:
        """The E2E profile check of a status frame that passed its CRC (and, with a key,
        its authentication): alive counter, node state, echo, range."""
        # a restarted node counts from 0 after a boot silence, which the rule below
        # covers; a frame saying INIT within a live stream is judged like any other
        restart = st.state == P.STATE_INIT and self._seen_valid
        if self._since_frame >= self.timeout_cycles:
            # after a silence as long as a timeout the counter starts afresh (the node's
            # counter went on while its frames were lost); not while frames keep coming,
            # so that two interleaved streams keep colliding
            self._counter.resync()
        self._since_frame = 0
        status, lost = self._counter.check(st.alive)
        if status == E.REPEATED:
            self._event("alive_frozen")
            self._worse(status)
            return
        if status == E.WRONGSEQUENCE:
            self._event("wrong_sequence")
            self._worse(status)
            return
        if lost:
            self._event("alive_gap")
            self.lost_frames += lost
        if restart:
            self._restart_seen = True  # counted at the end of the cycle, if it is clean
        self._seen_valid = True
        if st.fault_bits or st.state in (P.STATE_DEGRADED, P.STATE_FAULT):
            self._event("node_fault")
        exp = self._expected
        if exp is not None:
            if st.echo != exp:
                self._event("late")
                return
        elif st.echo not in self._sent_alive[-(self.max_echo_lag + 1):]:
            self._event("late")
            return
        if not 0.0 <= st.pressure_pa <= self.p_max * 1.05:
            self._event("implausible")
        self._worse(E.OK)
        self._candidates.append(st)

    # -- the battery's regenerative limit ------------------------------------------------
    def regen_limit_w(self, t_s: float, profile_w: float) -> float:
        """``RunOptions.battery``: the regenerative limit per motor the plant and the
        controller get now, given the scenario's value ``profile_w`` (module docstring)."""
        if not self._bms_rx:
            self._regen_profile_w = profile_w
            return profile_w
        state = self.bms_sm.state
        if state == E.NODATA:
            return profile_w
        if state == E.INVALID:
            return 0.0
        return self._regen_bus_w

    @property
    def regen_limit_state(self) -> str:
        """The BMS stream's E2E state (``bus``); ``published`` with the scenario's."""
        return E.STATE_NAMES[self.bms_sm.state] if self._bms_rx else "published"

    def _bms_event(self, kind: str, n: int = 1) -> None:
        self.bms_counts[kind] += n
        self.bms_first_cycle.setdefault(kind, self.cycles)

    def _bms_begin_cycle(self) -> None:
        self._bms_status = E.NONEWDATA
        self._bms_value = None
        self._bms_n = 0

    def _on_bms(self, msg) -> None:
        kind, lim = self.codec.check_regen_limit(msg)
        if kind != "ok":
            self._bms_event(kind if kind in self.bms_counts else "decode_error")
            if self.bms_auth is None:
                self._bms_status = max(self._bms_status, E.ERROR)
            return
        if self.bms_auth is None:
            self._judge_bms(lim)
            return
        if len(self._bms_pending) >= self.e2e_cfg.max_frames_per_cycle:
            self._bms_event("auth_fail")
            del self._bms_pending[0]
        self._bms_pending.append(_Pending(bytes(msg.data), lim))

    def _on_bms_auth(self, msg) -> None:
        p = self._authenticated(msg, self.codec.bms_auth, self.codec.bms_id,
                                self._bms_pending, self.bms_auth, self._bms_event)
        if p is not None:
            self._judge_bms(p.status)

    def _judge_bms(self, lim) -> None:
        """The profile check of a limit frame that passed its CRC (and its
        authentication): alive counter, range."""
        if self._bms_since >= self.timeout_cycles:
            self._bms_counter.resync()  # after a silence the counter starts afresh
        self._bms_since = 0
        status, lost = self._bms_counter.check(lim.alive)
        if status == E.REPEATED:
            self._bms_event("alive_frozen")
            self._bms_status = max(self._bms_status, status)
            return
        if status == E.WRONGSEQUENCE:
            self._bms_event("wrong_sequence")
            self._bms_status = max(self._bms_status, status)
            return
        if lost:
            self._bms_event("alive_gap", lost)
        if not 0.0 <= lim.power_w <= self.codec.bms_max_w:
            self._bms_event("implausible")  # the signal has room beyond its range
            self._bms_status = max(self._bms_status, E.ERROR)
            return
        self._bms_status = max(self._bms_status, E.OK)
        self._bms_value = lim.power_w

    def _bms_cycle(self, t_sim: float) -> None:
        """Once per CAN cycle, after the exchange: publish the limit (scenario), or close
        the BMS stream's cycle (bus)."""
        if not self._bms_rx:
            if self._regen_profile_w is not None:
                self._send_bms(self._regen_profile_w, t_sim)
            return
        if self._bms_n > self.e2e_cfg.max_frames_per_cycle:
            self._bms_event("flood")
            self._bms_status = E.ERROR
        if self._bms_pending:  # an authentication frame may come in the next cycle
            self._bms_pending = _aged(self._bms_pending, self._bms_event)
        self._bms_since += 1
        status = self._bms_status
        usable = status == E.OK and self._bms_value is not None
        sm = self.bms_sm
        was = sm.state
        now = sm.update(status, usable)
        if now == E.INVALID and was != E.INVALID:
            self._bms_event("timeout" if sm.last_transition == "timeout" else "invalid")
        elif was == E.INVALID and now != E.INVALID:
            self._bms_event("recovered")
        if usable:
            self._regen_bus_w = self._bms_value
            self.bms_frames_ok += 1
        self._bms_begin_cycle()

    def _send_bms(self, power_w: float, t_sim: float) -> None:
        alive = self._bms_alive
        self._bms_alive = (alive + 1) % P.ALIVE_MOD
        codec = self.codec
        try:
            data = codec.encode_regen_limit(power_w, alive)
            msg = can.Message(arbitration_id=codec.bms_id, is_extended_id=False, data=data)
            self.bus.send(msg, timeout=0.05)
            amsg = None
            if self.bms_auth is not None:
                fv, mac = self.bms_auth.sign(codec.bms_id, data)
                amsg = can.Message(arbitration_id=codec.bms_auth_id, is_extended_id=False,
                                   data=codec.encode_auth(codec.bms_auth, fv, mac))
                self.bus.send(amsg, timeout=0.05)
        except Exception as exc:  # noqa: BLE001 - any bus failure is counted, not raised
            self._bms_event("tx_error")
            self._last_exc = repr(exc)
            return
        self.bms_frames_sent += 1
        if self._log is not None:
            t = self._log_time(t_sim)
            self._log.write(msg, t, is_rx=False)
            if amsg is not None:
                self._log.write(amsg, t, is_rx=False)

    def _end_cycle(self):
        """Close the cycle: flood and collision rules, the state machine, events.
        Returns the status to use, or None."""
        cfg = self.e2e_cfg
        if self._n_total > self._bus_budget or self._n_stream > cfg.max_frames_per_cycle:
            self._event("flood")
            self._worse(E.ERROR)
        if self._expected is not None and len(self._candidates) > 1:
            self._event("collision")
            self._worse(E.ERROR)
        # an authenticated frame's partner may come in the next cycle; not later
        if self._pending:
            self._pending = _aged(self._pending, self._event)
        self._since_frame += 1
        status = self._status
        self.e2e_status_counts[status] += 1
        usable = status == E.OK and bool(self._candidates)
        was = self.sm.state
        self.sm.update(status, usable)
        if self._restart_seen and status == E.OK:
            self._event("restart")
            self.sm.force_invalid()
        now = self.sm.state
        tr = self.sm.last_transition
        if now == E.INVALID and was != E.INVALID:
            self._event("timeout" if tr == "timeout" else "invalid")
            self._event("fallback")
            self._recovering = False
        elif was == E.INVALID and now != E.INVALID:
            self._event("recovered")
            self._recovering = True
        if not usable:
            self._event("missing")
            self.max_consecutive_missing = max(self.max_consecutive_missing,
                                               self.sm.miss_run)
            return None
        self.status_ok += 1
        st = self._candidates[-1]
        self._node_fault = bool(st.fault_bits) or st.state in (P.STATE_DEGRADED, P.STATE_FAULT)
        return st

    # -- exchanges ----------------------------------------------------------------
    def _exchange_lockstep(self, p_cmd: float, t_sim: float):
        alive = self._next_alive()
        self._begin_cycle(alive)
        if not self._send(P.MODE_PRESSURE_CONTROL, p_cmd, alive, t_sim):
            self._collect(0.0, t_sim)
            return self._end_cycle()
        if self.node is not None:
            self.node.service(0.0)
            self._pump()
            self._collect(0.0, t_sim)
            return self._end_cycle()
        # in fallback a remote node is waited for two cycles only, so that a node that
        # died does not cost rx_timeout_s per cycle for the rest of the run
        wait = self.rx_timeout_s if not self._in_fallback else min(self.rx_timeout_s,
                                                                   2 * self.cycle_s)
        deadline = time.perf_counter() + wait
        budget = self.e2e_cfg.max_frames_per_cycle
        while True:
            rem = deadline - time.perf_counter()
            self._collect(max(rem, 0.0), t_sim)
            if self._candidates or rem <= 0.0:
                break
            if self._n_total > self._bus_budget or self._n_stream > budget:
                break  # a flood: this cycle is lost anyway, do not wait it out
        self._collect(0.0, t_sim)  # what else is already there belongs to this cycle
        return self._end_cycle()

    def _exchange_realtime(self, p_cmd: float, t_sim: float):
        self._begin_cycle(None)
        self._pump()
        self._collect(0.0, t_sim)
        st = self._end_cycle()
        self._send(P.MODE_PRESSURE_CONTROL, p_cmd, self._next_alive(), t_sim)
        return st

    # -- the block interface -------------------------------------------------------
    def step(self, p_cmd_pa) -> float:
        """Advance one block period with the command held; return the line pressure."""
        try:
            return self._step(p_cmd_pa)
        except Exception as exc:  # noqa: BLE001 - nothing may escape into the loop
            self._last_exc = repr(exc)
            self._event("internal_error")
            if self.sm.force_invalid():
                self._event("fallback")
            self._recovering = False
            self._out = self._clamp(min(self._out, self._p_cmd))
            return self._out

    def _step(self, p_cmd_pa) -> float:
        i = self.calls
        self.calls = i + 1
        if self.mode == "realtime" and self.pace:
            self.pacer.wait(i)
        try:
            c = float(p_cmd_pa)
        except (TypeError, ValueError):
            c = math.nan
        if math.isnan(c):
            self._event("nan_command")
            c = 0.0
        c = min(max(c, 0.0), self.p_max)
        self._p_cmd = c
        p_model = self._shadow.step(c)
        if i % self.ratio == 0:
            t_sim = i * self.period_s
            st = (self._exchange_lockstep(c, t_sim) if self.mode == "lockstep"
                  else self._exchange_realtime(c, t_sim))
            if st is not None and not self._in_fallback:
                self._p_meas = self._clamp(st.pressure_pa)
            self._bms_cycle(t_sim)
            self.cycles += 1
        dp = self.fallback_ramp_pa_s * self.period_s
        if self._in_fallback:
            self.fallback_cycles += 1 if i % self.ratio == 0 else 0
            target = min(p_model, c) if self.fallback == "model" else 0.0
            out = min(max(target, self._out - dp), self._out + dp)
        elif self._recovering:
            out = min(max(self._p_meas, self._out - dp), self._out + dp)
            if abs(out - self._p_meas) <= 1e-9:
                self._recovering = False
        else:
            out = self._p_meas
        self._out = self._clamp(out)
        return self._out

    @property
    def output(self) -> float:
        return self._out

    @property
    def state(self) -> np.ndarray:
        """``[returned pressure, last measured pressure, fallback model pressure,
        cycles in a row without usable data, in fallback]``."""
        return np.array([self._out, self._p_meas, self._shadow.output,
                         float(self.sm.miss_run), float(self._in_fallback)])

    @property
    def fault_active(self) -> bool:
        """True while the status stream is not trusted (fallback or ramping back) or the
        node reports a fault: a controller should not rely on the booster then."""
        return self._in_fallback or self._recovering or self._node_fault

    @property
    def e2e_state(self) -> str:
        """The E2E state machine's state: NODATA, INIT, VALID or INVALID."""
        return E.STATE_NAMES[self.sm.state]

    # -- results -------------------------------------------------------------------
    def realtime_stats(self) -> dict:
        out = self.pacer.stats()
        out["hil_steps"] = int(self.calls)
        return out

    def summary_keys(self) -> dict:
        """Flat ``hil_*`` figures to merge into ``res.summary``."""
        out = {
            "hil_mode": self.mode,
            "hil_cycle_ms": self.cycle_s * 1e3,
            "hil_cycles": int(self.cycles),
            "hil_status_ok": int(self.status_ok),
            "hil_missing": int(self.counts["missing"]),
            "hil_rejected": int(sum(self.counts[k] for k in REJECT_KINDS)),
            "hil_timeouts": int(self.counts["timeout"]),
            "hil_e2e_invalid": int(self.counts["invalid"]),
            "hil_restarts": int(self.counts["restart"]),
            "hil_floods": int(self.counts["flood"]),
            "hil_auth_rejected": int(self.counts["auth_fail"] + self.counts["stale"]),
            "hil_fallback_cycles": int(self.fallback_cycles),
            "hil_fault_active": bool(self.fault_active),
            "hil_e2e_state": self.e2e_state,
            "hil_authenticated": self.auth is not None,
            "hil_regen_limit_source": self.regen_limit_source,
            "hil_regen_limit_state": self.regen_limit_state,
        }
        if self._bms_rx:
            out.update({
                "hil_bms_frames_ok": int(self.bms_frames_ok),
                "hil_bms_rejected": int(sum(self.bms_counts[k] for k in BMS_REJECT_KINDS)),
                "hil_bms_timeouts": int(self.bms_counts["timeout"]),
            })
        else:
            out["hil_bms_frames_sent"] = int(self.bms_frames_sent)
        if self.mode == "realtime":
            out.update(self.realtime_stats())
        else:
            out.update({"hil_overruns": 0, "hil_jitter_p99_us": 0.0})
        return out

    def report(self) -> dict:
        """What happened: counts per event, first cycle of each, fallback, node side."""
        rep = {
            "mode": self.mode,
            "bus": self.bus_desc,
            "cycle_s": self.cycle_s,
            "period_s": self.period_s,
            "cycles": int(self.cycles),
            "status_ok": int(self.status_ok),
            "counts": {k: v for k, v in self.counts.items() if v},
            "first_detected_cycle": dict(self.first_cycle),
            "max_consecutive_missing": int(self.max_consecutive_missing),
            "lost_frames_by_alive_counter": int(self.lost_frames),
            "frames_received": int(self.frames_rx),
            "frames_dropped_unread": int(self.frames_dropped),
            "e2e": {"state": self.e2e_state,
                    "cycle_status": {n: c for n, c in zip(E.STATUS_NAMES,
                                                           self.e2e_status_counts) if c},
                    "config": dict(vars(self.e2e_cfg))},
            "authenticated": self.auth is not None,
            "fallback": self.fallback,
            "fallback_cycles": int(self.fallback_cycles),
            "fault_active": bool(self.fault_active),
            "timeout_cycles": self.timeout_cycles,
            "recover_cycles": self.recover_cycles,
            "last_exception": self._last_exc,
            "bms": {"regen_limit_source": self.regen_limit_source,
                    "state": self.regen_limit_state,
                    "frames_sent": int(self.bms_frames_sent),
                    "frames_ok": int(self.bms_frames_ok),
                    "counts": {k: v for k, v in self.bms_counts.items() if v},
                    "first_detected_cycle": dict(self.bms_first_cycle)},
        }
        if self.mode == "realtime":
            rep["realtime"] = self.realtime_stats()
        if self.node is not None and hasattr(self.node, "report"):
            nrep = self.node.report()
            rep["node"] = nrep
            rep["detection_latency_cycles"] = detection_latency(self.event_cycles, nrep)
        elif self.local_node is not None:
            rep["node"] = self.local_node.report()
        if self._log is not None:
            rep["log"] = {"paths": [str(p) for p in self.log_paths], "frames": self._log.frames,
                          "errors": self._log.errors}
        return rep

    def close_log(self) -> None:
        """Flush and close the CAN logs (also done by :meth:`close`)."""
        if self._log is not None:
            self._log.close()

    def add_closer(self, *fns) -> None:
        """Callables run (in order) by :meth:`close`: buses, node thread, hub, process."""
        self._closers.extend(fns)

    def close(self) -> None:
        """Stop the Notifier, close the logs, the bus if this object opened it, and
        whatever :meth:`add_closer` registered. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.notifier is not None:
            try:
                self.notifier.stop(timeout=1.0)
            except Exception:  # noqa: BLE001, S110 - closing is best effort
                pass
        self.close_log()
        if self._own_bus:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001, S110 - closing is best effort
                pass
        for fn in self._closers:
            try:
                fn()
            except Exception:  # noqa: BLE001, S110 - closing is best effort
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# injected fault -> the events that detect it, in order of preference
_DETECTED_BY = {
    "drop": ("missing",),
    "delay": ("missing", "late"),
    "corrupt": ("bad_checksum",),
    "alive_frozen": ("alive_frozen",),
    "silent": ("missing", "timeout"),
    "restart": ("missing", "timeout", "restart"),
    "babble": ("foreign_id", "bad_length", "bad_checksum"),
}


def detection_latency(event_cycles: dict, node_report: dict) -> dict:
    """``{fault: {event: cycles}}``: for each injected fault, the first cycle at or after
    its injection on which each detecting event occurred, counted from the first affected
    cycle (1 = in that very cycle). ``event_cycles`` is ``CanBooster.event_cycles``. Node
    cycle n is the simulation's exchange n (lockstep, no command lost)."""
    out = {}
    for fault, n in node_report.get("injected_first_cycle", {}).items():
        lat = {}
        for ev in _DETECTED_BY.get(fault, ()):
            after = [c for c in event_cycles.get(ev, ()) if c >= n]
            if after:
                lat[ev] = after[0] - n + 1
        out[fault] = lat
    return out
