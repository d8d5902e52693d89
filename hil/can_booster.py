"""The simulation side of the booster HIL: a booster block whose pressure comes over CAN.

:class:`CanBooster` has the interface of :class:`~mjcoop.blocks_actuators.BoosterBlock`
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

Modes.

* ``lockstep``: each exchange sends the command and waits (``rx_timeout_s``) for the
  status that answers it (``BstSt_CmdAliveEcho`` = the command's alive counter). The node
  must be in lockstep mode: it advances its model one cycle per command. With ``node=``
  (a :class:`~hil.node.BoosterNode` on the same bus, in this process) the node is driven
  directly after each send and nothing waits on a clock: deterministic and as fast as the
  loop. Otherwise the node runs elsewhere (thread, process, machine) and a missing answer
  costs ``rx_timeout_s`` of wall time (two cycles once in fallback).
* ``realtime``: ``step()`` paces the loop to the wall clock: call ``k`` starts at
  ``t0 + k period_s`` (sleep, then a short spin). An exchange sends the command and takes
  the newest valid status that arrived since (the node is cyclic, on its own clock).
  Overruns (a call that arrives after its start time: the previous period's work ran
  late) and step-start jitter (actual minus scheduled start) are measured.

Detection and fallback (both modes), per exchange cycle:

* a status frame is accepted if its ID, length, checksum and alive counter (not repeated)
  are right and it is current (lockstep: answers this cycle's command; realtime: answers
  one of the last ``max_echo_lag + 1`` commands). Rejections are counted by reason.
* no accepted status in a cycle: ``missing``; the last valid pressure is held.
* ``timeout_cycles`` (3) missing cycles in a row: ``timeout``, fallback: the returned
  pressure moves (at most ``fallback_ramp_pa_s``, 100 bar/s) towards the fallback target
  and :attr:`fault_active` is set so a controller can brake with the motors.
  ``fallback="model"`` (default): the target is this side's own booster model (the same
  BoosterParams, run on the same commands all along), never above the command: the
  brake keeps working as the simulated booster would. ``fallback="release"``: the target
  is 0 (the booster is assumed to release; the controller must stop the car with the
  motors).
* ``recover_cycles`` (3) accepted cycles in a row end the fallback; the returned pressure
  then ramps (same rate) to the measured one and follows it again.

The returned pressure is always finite and within ``0..max_pressure_pa``; no exception
escapes ``step()``: bus errors are counted as ``tx_error`` / ``rx_error`` and leave the
cycle's status missing; anything else counts ``internal_error`` and falls back at once.
"""

from __future__ import annotations

import math
import time

import can
import numpy as np

from mjcoop.actuator_params import BoosterParams
from mjcoop.blocks_actuators import BoosterBlock
from mjcoop.errors import InputError

from . import protocol as P
from .logs import CanLog

REJECT_KINDS = ("foreign_id", "bad_length", "bad_checksum", "decode_error", "error_frame",
                "alive_frozen", "late")
EVENT_KINDS = REJECT_KINDS + ("missing", "timeout", "restart", "alive_gap", "node_fault",
                              "implausible", "tx_error", "rx_error", "internal_error",
                              "nan_command", "recovered")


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
        self.reset()

    def reset(self) -> None:
        self._t0 = None
        self.overruns = 0
        self.resyncs = 0
        self._jitter = []
        self._late = []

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
        }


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
    timeout_cycles, recover_cycles, max_echo_lag : detection thresholds.
    fallback : ``"model"`` or ``"release"``; fallback_ramp_pa_s : its rate.
    log : paths of CAN logs (``.blf``, ``.asc``, ...) written from each :meth:`reset`.
    reset_timeout_s : how long :meth:`reset` waits for the node's handshake reply.
    require_node : :meth:`reset` raises :class:`HilConnectError` if no node answers
        (else the run starts in fallback).
    pace : realtime only: pace the loop at each ``step()`` (block period). False when the
        loop paces itself per physics step with a :class:`RealtimePacer` of its own.
    """

    def __init__(self, bus=None, *, period_s: float = 0.005, mode: str = "lockstep",
                 cycle_s: float | None = None, params: BoosterParams | None = None,
                 node=None, interface: str = "virtual", channel="mjcoop-hil",
                 bitrate: int | None = None, bus_kwargs: dict | None = None,
                 rx_timeout_s: float = 1.0, timeout_cycles: int = 3, recover_cycles: int = 3,
                 max_echo_lag: int = 2, fallback: str = "model",
                 fallback_ramp_pa_s: float = 1.0e7, log=None, reset_timeout_s: float = 5.0,
                 require_node: bool = True, spin_s: float = 0.0005, pace: bool = True,
                 dbc_path: str | None = None):
        if mode not in ("lockstep", "realtime"):
            raise InputError(f"hil.mode: must be lockstep or realtime, got {mode!r}")
        if fallback not in ("model", "release"):
            raise InputError(f"hil.fallback: must be model or release, got {fallback!r}")
        for name, v in (("timeout_cycles", timeout_cycles), ("recover_cycles", recover_cycles)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"hil.{name}: must be an integer >= 1, got {v!r}")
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
        self.node = node
        self._own_bus = bus is None
        self.bus = bus if bus is not None else P.open_bus(interface, channel, bitrate,
                                                            **(bus_kwargs or {}))
        self.bus_desc = f"{getattr(self.bus, 'channel_info', interface)}"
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
        self._log = None
        self._cmd_alive = 0
        self._closed = False
        self._closers = []
        self.local_node = None
        """A node this object's owner runs in a thread (realtime, local): reported."""
        self.node_process = None
        self._init_state()

    # -- state ----------------------------------------------------------------
    def _init_state(self) -> None:
        self.counts = {k: 0 for k in EVENT_KINDS}
        self.first_cycle: dict[str, int] = {}
        self.event_cycles: dict[str, list[int]] = {k: [] for k in EVENT_KINDS}
        self.status_ok = 0
        self.calls = 0
        self.cycles = 0
        self.fallback_cycles = 0
        self.max_consecutive_missing = 0
        self.lost_frames = 0
        self._out = 0.0
        self._p_meas = 0.0
        self._p_cmd = 0.0
        self._miss = 0
        self._good = 0
        self._in_fallback = False
        self._recovering = False
        self._node_fault = False
        self._last_alive = None
        self._seen_valid = False
        self._sent_alive = []
        self._last_exc = None
        self.pacer.reset()
        self._t_log0 = time.time()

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
                raise HilConnectError(
                    f"hil: no booster answered on {self.bus_desc} within "
                    f"{self.reset_timeout_s:g} s (is the node running, in {self.mode} timing?)")
            self._in_fallback = True
            self.counts["timeout"] += 1
            self.first_cycle.setdefault("timeout", 0)

    def _handshake(self) -> bool:
        deadline = time.perf_counter() + self.reset_timeout_s
        retry = 0.0 if self.node is not None else 0.25
        while True:
            alive = self._next_alive()
            if not self._send(P.MODE_RESET, 0.0, alive, t_sim=0.0):
                return False
            if self.node is not None:
                self.node.service(0.0)
            t_try = time.perf_counter() + (retry or 0.0)
            while True:
                now = time.perf_counter()
                wait = min(t_try, deadline) - now
                msg = self._recv(max(wait, 0.0) if self.node is None else 0.0)
                if msg is None:
                    break
                self._log_rx(msg, 0.0)
                kind, st = self.codec.check_status(msg)
                if kind == "ok" and st.echo == alive:
                    self._last_alive = st.alive
                    self._seen_valid = True
                    self._p_meas = self._clamp(st.pressure_pa)
                    self._settle()
                    return True
            if self.node is not None or time.perf_counter() >= deadline:
                return False

    def _settle(self) -> None:
        """After the handshake (remote node): swallow stray answers to repeated resets."""
        if self.node is not None or self.mode == "realtime":
            return
        while True:
            msg = self._recv(0.02)
            if msg is None:
                return
            self._log_rx(msg, 0.0)
            kind, st = self.codec.check_status(msg)
            if kind == "ok":
                self._last_alive = st.alive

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
        except Exception as exc:  # noqa: BLE001 - any bus failure is counted, not raised
            self._event("tx_error")
            self._last_exc = repr(exc)
            return False
        self._sent_alive.append(alive)
        if len(self._sent_alive) > 16:
            del self._sent_alive[0]
        if self._log is not None:
            self._log.write(msg, self._log_time(t_sim), is_rx=False)
        return True

    def _recv(self, timeout: float):
        try:
            return self.bus.recv(timeout=timeout)
        except Exception as exc:  # noqa: BLE001
            self._event("rx_error")
            self._last_exc = repr(exc)
            return None

    def _log_time(self, t_sim: float) -> float:
        if self.mode == "lockstep":
            return self._t_log0 + t_sim
        return time.time()

    def _log_rx(self, msg, t_sim: float) -> None:
        if self._log is not None:
            self._log.write(msg, self._log_time(t_sim), is_rx=True)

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

    def _accept(self, msg, expected: int | None):
        """A received frame -> accepted :class:`~hil.protocol.Status`, or None."""
        kind, st = self.codec.check_status(msg)
        if kind != "ok":
            self._event(kind)
            return None
        if st.state == P.STATE_INIT and self._seen_valid:
            self._event("restart")
            self._last_alive = None
        if self._last_alive is not None:
            delta = (st.alive - self._last_alive) % P.ALIVE_MOD
            if delta == 0:
                self._event("alive_frozen")
                return None
            if delta != 1:
                self._event("alive_gap")
                self.lost_frames += delta - 1
        self._last_alive = st.alive
        self._seen_valid = True
        self._node_fault = bool(st.fault_bits) or st.state in (P.STATE_DEGRADED, P.STATE_FAULT)
        if self._node_fault:
            self._event("node_fault")
        if expected is not None:
            if st.echo != expected:
                self._event("late")
                return None
        else:
            recent = self._sent_alive[-(self.max_echo_lag + 1):]
            if st.echo not in recent:
                self._event("late")
                return None
        if not 0.0 <= st.pressure_pa <= self.p_max * 1.05:
            self._event("implausible")
        return st

    # -- exchanges ----------------------------------------------------------------
    def _exchange_lockstep(self, p_cmd: float, t_sim: float):
        alive = self._next_alive()
        if not self._send(P.MODE_PRESSURE_CONTROL, p_cmd, alive, t_sim):
            return None
        direct = self.node is not None
        if direct:
            self.node.service(0.0)
        # in fallback a remote node is waited for two cycles only, so that a node that
        # died does not cost rx_timeout_s per cycle for the rest of the run
        wait = self.rx_timeout_s if not self._in_fallback else min(self.rx_timeout_s,
                                                                   2 * self.cycle_s)
        deadline = time.perf_counter() + (0.0 if direct else wait)
        while True:
            rem = 0.0 if direct else max(deadline - time.perf_counter(), 0.0)
            msg = self._recv(rem)
            if msg is None:
                return None
            self._log_rx(msg, t_sim)
            st = self._accept(msg, alive)
            if st is not None:
                self._drain(t_sim)
                return st
            if not direct and time.perf_counter() >= deadline:
                return None

    def _drain(self, t_sim: float) -> None:
        """Check (and count) whatever else is already waiting, without waiting."""
        for _ in range(64):
            msg = self._recv(0.0)
            if msg is None:
                return
            self._log_rx(msg, t_sim)
            self._accept(msg, -1)

    def _exchange_realtime(self, p_cmd: float, t_sim: float):
        got = None
        while True:  # what arrived since the last exchange
            msg = self._recv(0.0)
            if msg is None:
                break
            self._log_rx(msg, t_sim)
            st = self._accept(msg, None)
            if st is not None:
                got = st
        self._send(P.MODE_PRESSURE_CONTROL, p_cmd, self._next_alive(), t_sim)
        return got

    # -- the block interface -------------------------------------------------------
    def step(self, p_cmd_pa) -> float:
        """Advance one block period with the command held; return the line pressure."""
        try:
            return self._step(p_cmd_pa)
        except Exception as exc:  # noqa: BLE001 - nothing may escape into the loop
            self._last_exc = repr(exc)
            self._event("internal_error")
            if not self._in_fallback:
                self._in_fallback = True
                self._event("timeout")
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
            self._after_exchange(st)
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

    def _after_exchange(self, st) -> None:
        if st is not None:
            self.status_ok += 1
            self._p_meas = self._clamp(st.pressure_pa)
            self._miss = 0
            self._good += 1
        else:
            self._event("missing")
            self._miss += 1
            self._good = 0
            self.max_consecutive_missing = max(self.max_consecutive_missing, self._miss)
        if not self._in_fallback and self._miss >= self.timeout_cycles:
            self._in_fallback = True
            self._recovering = False
            self._event("timeout")
        elif self._in_fallback and self._good >= self.recover_cycles:
            self._in_fallback = False
            self._recovering = True
            self._event("recovered")

    @property
    def output(self) -> float:
        return self._out

    @property
    def state(self) -> np.ndarray:
        """``[returned pressure, last measured pressure, fallback model pressure,
        consecutive missing cycles, in fallback]``."""
        return np.array([self._out, self._p_meas, self._shadow.output, float(self._miss),
                         float(self._in_fallback)])

    @property
    def fault_active(self) -> bool:
        """True while the status is lost (fallback or ramping back) or the node reports
        a fault: a controller should not rely on the booster then."""
        return self._in_fallback or self._recovering or self._node_fault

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
            "hil_restarts": int(self.counts["restart"]),
            "hil_fallback_cycles": int(self.fallback_cycles),
            "hil_fault_active": bool(self.fault_active),
        }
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
            "fallback": self.fallback,
            "fallback_cycles": int(self.fallback_cycles),
            "fault_active": bool(self.fault_active),
            "timeout_cycles": self.timeout_cycles,
            "recover_cycles": self.recover_cycles,
            "last_exception": self._last_exc,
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
        """Close the logs, the bus if this object opened it, and whatever
        :meth:`add_closer` registered. Idempotent."""
        if self._closed:
            return
        self._closed = True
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
