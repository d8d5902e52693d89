"""Plain functions to run the loop over CAN: configuration, node set-up, HIL runs and the
realtime benchmark.

They serve ``mjcoop brake/compare --hil``, ``mjcoop bench --hil realtime`` and scenario
files.

``HilConfig.node`` says where the booster ECU is:

* ``local``: in this process on a private ``virtual`` channel. Lockstep: driven directly
  by the CanBooster after each command (deterministic, nothing waits on a clock).
  Realtime: a cyclic node in a thread.
* ``process``: ``python -m hil booster-node`` in a child process. With ``interface = "virtual"``
  (which cannot leave a process) the two sides meet on a loopback socketcand hub
  (:mod:`hil.hub`) through python-can's ``socketcand`` interface; with any other
  interface the child opens the same interface/channel. The child is always killed.
* ``external``: something else answers on ``interface``/``channel`` (a real booster, or
  ``mjcoop hil booster-node`` started by hand). Lockstep needs a lockstep node.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import platform
import queue
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from mjcoop.errors import SEED, InputError, Range, check_table, non_negative, positive

from . import protocol as P
from .faults import FaultConfig

ROOT = Path(__file__).resolve().parent.parent
_channel_ids = itertools.count()
LOG_SUFFIXES = (".blf", ".asc")
"""CAN log formats (hil.logs): Vector's binary logging format and its ASCII trace."""
_RANGES = {
    "bitrate": Range(5_000, 1_000_000, "bit/s", integer=True),
    "cycle_ms": positive(1000.0, "ms"),
    "noise_bar": non_negative(10.0, "bar"),
    "resolution_bar": non_negative(10.0, "bar"),
    "rx_timeout_s": non_negative(60.0, "s"),
    "seed": SEED,
    "timeout_cycles": Range(1, 1000, integer=True),
    "recover_cycles": Range(1, 1000, integer=True),
}
_PORT = Range(1, 65535, integer=True)
_CHANNEL_INT = Range(0, 2**31 - 1, integer=True)


@dataclass(frozen=True)
class HilConfig:
    """Everything a HIL run needs besides the scenario (scenario table ``[hil]``, CLI
    ``--hil`` flags)."""

    mode: str = "lockstep"
    """``lockstep`` (CI, deterministic) or ``realtime`` (paced to the wall clock)."""
    node: str = "local"
    """``local``, ``process`` or ``external`` (module docstring)."""
    interface: str = "virtual"
    channel: str | None = None
    """None: a private virtual channel (local), ``can0`` on the hub (process)."""
    bitrate: int | None = None
    bus_kwargs: dict = field(default_factory=dict)
    cycle_ms: float | None = None
    """CAN cycle; None: the DBC's (10 ms). A whole multiple of the block period."""
    noise_bar: float = 0.02
    """Node pressure-sensor noise, standard deviation (local / process nodes)."""
    resolution_bar: float = 0.01
    seed: int = 0
    fallback: str = "model"
    timeout_cycles: int = 3
    """Cycles in a row without usable status that make a timeout (fallback)."""
    recover_cycles: int = 3
    """OK cycles in a row, with an error-free E2E window, that end the fallback."""
    e2e_window_cycles: int = 10
    """E2E window (cycles) over which errors are counted (hil.e2e)."""
    e2e_max_errors: int = 1
    """Errors the window may hold before the link goes INVALID (fallback)."""
    e2e_max_delta_counter: int = 3
    """Largest accepted alive-counter step (1..8)."""
    key_file: str | None = None
    """Authenticate both directions with the key in this file (hil.secoc); the node,
    local or process, gets the same key."""
    rx_timeout_s: float = 1.0
    log: tuple[str, ...] = ()
    """CAN log paths (``.blf``, ``.asc``), in directories that exist."""
    log_replace: bool = False
    """Whether a log may replace an existing file (``--hil-log`` sets it: the command line
    names the file as ``--trace`` does; a scenario's ``[hil] log`` refuses an existing
    file unless this is true)."""
    faults: FaultConfig = field(default_factory=FaultConfig)
    regen_limit_source: str = "scenario"
    """Where the battery's regenerative limit comes from: ``scenario`` (the scenario's
    value or profile, published every cycle as ``BMS_RegenLimit`` for the ECUs on the
    bus) or ``bus`` (``BMS_RegenLimit`` frames of a real BMS or a test bench drive the
    plant's limit and ``Sensors.regen_power_limit_w``; hil.can_booster)."""

    def validate(self) -> None:
        """Every setting in its range (the one numeric check, :class:`mjcoop.errors.Range`),
        the bus settings complete for the interface, the log files creatable. Whether a log
        may replace an existing file is :meth:`check_log_targets` (run right before)."""
        from can import VALID_INTERFACES

        if self.mode not in ("lockstep", "realtime"):
            raise InputError(f"hil.mode: must be lockstep or realtime, got {self.mode!r}")
        if self.node not in ("local", "process", "external"):
            raise InputError(f"hil.node: must be local, process or external, got {self.node!r}")
        if not isinstance(self.interface, str) or self.interface not in VALID_INTERFACES:
            raise InputError(f"hil.interface: unknown {self.interface!r}; python-can knows "
                             f"{', '.join(sorted(VALID_INTERFACES))}")
        if self.node == "local" and self.interface != "virtual":
            raise InputError("hil.node: local needs interface virtual; use process or external")
        if self.interface != "virtual" and self.channel is None:
            raise InputError(f"hil.channel: the {self.interface} interface needs a channel "
                             f"(--hil-channel, e.g. can0, PCAN_USBBUS1, 0)")
        if self.fallback not in ("model", "release"):
            raise InputError(f"hil.fallback: must be model or release, got {self.fallback!r}")
        if self.regen_limit_source not in ("scenario", "bus"):
            raise InputError(f"hil.regen_limit_source: must be scenario or bus, got "
                             f"{self.regen_limit_source!r}")
        ch = self.channel
        if isinstance(ch, str):
            if not 0 < len(ch) <= 100 or not ch.isprintable():
                raise InputError(f"hil.channel: must be a name of 1 to 100 printable "
                                 f"characters, got {ch!r}")
        elif ch is not None:
            if isinstance(ch, bool) or not isinstance(ch, int):
                raise InputError(f"hil.channel: must be a name (string) or a channel number, "
                                 f"got {ch!r}")
            _CHANNEL_INT.check("hil.channel", ch)
        for name, rng in _RANGES.items():
            v = getattr(self, name)
            if v is not None or name not in ("bitrate", "cycle_ms"):
                rng.check(f"hil.{name}", v)
        self._validate_bus_kwargs()
        if not isinstance(self.log_replace, bool):
            raise InputError(f"hil.log_replace: must be true or false, got {self.log_replace!r}")
        seen = set()
        for p in self.log:
            path = Path(p)
            if path.suffix.lower() not in LOG_SUFFIXES:
                raise InputError(f"hil.log: {p!r}: the file name must end in .blf or .asc")
            if not path.parent.is_dir():
                raise InputError(f"hil.log: directory {path.parent} of {p} does not exist")
            if path.is_dir():
                raise InputError(f"hil.log: {p} is a directory")
            key = os.path.abspath(p)
            if key in seen:
                raise InputError(f"hil.log: {p} is named twice")
            seen.add(key)
        self.e2e_config().validate()
        if self.key_file is not None and not isinstance(self.key_file, str):
            raise InputError(f"hil.key_file: must be a file name, got {self.key_file!r}")
        self.faults.validate()

    def e2e_config(self):
        """The :class:`~hil.e2e.E2EConfig` of these settings."""
        # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
        from .e2e import E2EConfig

        return E2EConfig(max_delta_counter=self.e2e_max_delta_counter,
                         window_cycles=self.e2e_window_cycles,
                         max_errors_valid=self.e2e_max_errors,
                         timeout_cycles=self.timeout_cycles,
                         recover_cycles=self.recover_cycles)

    def _validate_bus_kwargs(self) -> None:
        kw = self.bus_kwargs
        if not isinstance(kw, dict):
            raise InputError(f"hil.bus_kwargs: must be a table, got {kw!r}")
        for k, v in kw.items():
            if not isinstance(v, (str, int, float, bool)):
                raise InputError(f"hil.bus_kwargs.{k}: must be a string, number or boolean, "
                                 f"got {v!r}")
        if "port" in kw:
            _PORT.check("hil.bus_kwargs.port", kw["port"])
        own_bus = not (self.node == "process" and self.interface == "virtual")  # not the hub
        if self.interface == "socketcand" and own_bus:
            for k in ("host", "port"):
                if k not in kw:
                    raise InputError(f"hil.bus_kwargs.{k}: the socketcand interface needs host "
                                     f"and port (--hil-bus-arg host=H --hil-bus-arg port=N)")
            if not isinstance(kw["host"], str) or not kw["host"]:
                raise InputError(f"hil.bus_kwargs.host: must be a host name, got {kw['host']!r}")

    def check_log_targets(self) -> None:
        """Right before a run: a log file that exists is replaced only with
        ``log_replace`` (set by ``--hil-log``); a scenario's ``[hil] log`` never silently
        overwrites one."""
        # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
        from mjcoop.outputs.files import check_target

        for p in self.log:
            if Path(p).exists() and not self.log_replace:
                raise InputError(f"hil.log: {p} exists; move it away, choose another name, "
                                 f"or set log_replace = true")
            check_target(Path(p), "hil.log")

    @classmethod
    def from_dict(cls, doc: dict | None, base: HilConfig | None = None) -> HilConfig:
        """From the ``[hil]`` table (``[hil.faults]`` inside); unknown keys refused."""
        doc = dict(check_table({} if doc is None else doc,
                               {f.name for f in dataclasses.fields(cls)}, "hil"))
        if "faults" in doc:
            doc["faults"] = FaultConfig.from_dict(doc["faults"])
        if "log" in doc:
            log = doc["log"]
            if not (isinstance(log, str) or (isinstance(log, list)
                                             and all(isinstance(x, str) for x in log))):
                raise InputError(f"hil.log: must be a file name or a list of file names, got {log!r}")
            doc["log"] = (log,) if isinstance(log, str) else tuple(log)
        cfg = dataclasses.replace(base or cls(), **doc)
        cfg.validate()
        return cfg

    def for_run(self, tag: str) -> HilConfig:
        """The same with ``-TAG`` before each log suffix (two runs of ``compare``)."""
        logs = tuple(str(Path(p).with_name(f"{Path(p).stem}-{tag}{Path(p).suffix}"))
                     for p in self.log)
        return dataclasses.replace(self, log=logs)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["faults"] = self.faults.to_dict()
        d["log"] = list(self.log)
        return d


class NodeProcess:
    """``python -m hil booster-node ARGV`` as a child process; ``close()`` always ends it
    (SIGTERM, then SIGKILL after 2 s). Waits for its ``ready`` line."""

    def __init__(self, argv: list[str], ready_timeout_s: float = 30.0):
        env = dict(os.environ)
        old = env.get("PYTHONPATH")
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + old if old else "")
        self._err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - closed in close()
        self.argv = [sys.executable, "-m", "hil", "booster-node", *argv]
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=self._err,
                                     stdin=subprocess.DEVNULL, text=True, cwd=str(ROOT), env=env)
        self._lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._reader, daemon=True).start()
        deadline = time.monotonic() + ready_timeout_s
        while True:
            try:
                line = self._lines.get(timeout=max(0.0, min(0.2, deadline - time.monotonic())))
            except queue.Empty:
                line = ""
            if line.startswith("booster-node ready"):
                return
            if self.proc.poll() is not None or time.monotonic() > deadline:
                err = " ".join(self.stderr().split())  # one line
                self.close()
                raise InputError(f"hil: booster node process did not start: {err[-500:]}")

    def _reader(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line)

    def stderr(self) -> str:
        try:
            self._err.seek(0)
            return self._err.read()
        except (OSError, ValueError):
            return ""

    @property
    def pid(self) -> int:
        return self.proc.pid

    def close(self) -> None:
        p = self.proc
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(2.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5.0)
        try:
            self._err.close()
        except OSError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def node_argv(cfg: HilConfig, *, interface: str, channel: str, bus_kwargs: dict,
              node_mode: str, booster_params=None, period_s: float = 0.005) -> list[str]:
    """Command line of ``mjcoop hil booster-node`` matching ``cfg``."""
    argv = ["--interface", interface, "--channel", str(channel), "--mode", node_mode,
            "--noise-bar", repr(cfg.noise_bar), "--resolution-bar", repr(cfg.resolution_bar),
            "--seed", str(cfg.seed), "--model-period-ms", repr(period_s * 1e3),
            "--idle-exit", "60"]
    if cfg.bitrate is not None:
        argv += ["--bitrate", str(cfg.bitrate)]
    for k, v in bus_kwargs.items():
        argv += ["--bus-arg", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    if cfg.cycle_ms is not None:
        argv += ["--cycle-ms", repr(cfg.cycle_ms)]
    if cfg.faults.any:
        argv += ["--faults-json", json.dumps(cfg.faults.to_dict())]
    if booster_params is not None:
        argv += ["--booster-json", json.dumps(dataclasses.asdict(booster_params))]
    if cfg.key_file is not None:
        argv += ["--key-file", str(Path(cfg.key_file).resolve())]
    return argv


def _open_bus(interface: str, channel, bitrate: int | None = None, **kwargs):
    """:func:`hil.protocol.open_bus`, its failure as one line (exit 2): python-can raises
    what the driver wrapper raises (CanInitializationError, OSError, NameError when a
    vendor library is missing, TypeError for a missing argument...)."""
    import logging

    # python-can's driver wrappers log why a vendor library is missing ("Kvaser canlib is
    # unavailable.") through logging's last-resort handler, i.e. as extra stderr lines:
    # held here, and put into the one line of the error (or a warning if the bus opens)
    held = _HeldRecords()
    lg = logging.getLogger("can")
    lg.addHandler(held)
    propagate, lg.propagate = lg.propagate, False
    try:
        bus = P.open_bus(interface, channel, bitrate, **kwargs)
    except Exception as exc:  # noqa: BLE001 - any driver failure is the user's bus setting
        raise InputError(f"hil: cannot open the {interface} bus, channel {channel}: "
                         f"{_bus_error(exc, held.messages)}") from None
    finally:
        lg.removeHandler(held)
        lg.propagate = propagate
    for text in held.messages:
        warnings.warn(f"python-can ({interface}): {text}", stacklevel=2)
    return bus


class _HeldRecords:
    """A logging handler that keeps the messages of WARNING and above."""

    level = 0

    def __init__(self):
        self.messages: list[str] = []

    def handle(self, record) -> None:
        if record.levelno >= 30:
            self.messages.append(" ".join(record.getMessage().split()))


def _bus_error(exc: BaseException, logged: list[str]) -> str:
    from can import CanInterfaceNotImplementedError

    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, (NameError, ImportError, CanInterfaceNotImplementedError)):
        text = f"its driver is not installed or not supported on this system ({text})"
    if logged:
        text = f"{'; '.join(logged)}; {text}"
    return text if len(text) <= 300 else text[:297] + "..."


def make_can_booster(scenario, cfg: HilConfig | None = None):
    """A :class:`CanBooster` for ``scenario`` (block period and booster parameters from
    ``scenario.vehicle``) with its node set up as ``cfg`` says. Use as a context manager
    or call ``close()``: it owns the buses, node thread, hub and child process."""
    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from .can_booster import CanBooster

    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from .hub import SocketcandHub

    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from .node import BoosterNode

    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from .secoc import load_key

    if cfg is None:  # the scenario's own [hil] table, checked here for a Python caller
        cfg = HilConfig.from_dict(scenario.hil) if scenario.hil is not None else HilConfig()
    cfg.validate()
    key = load_key(cfg.key_file) if cfg.key_file is not None else None
    cfg.check_log_targets()
    veh = scenario.vehicle
    period_s = veh.sim.actuator_period_s
    params = veh.booster
    cycle_s = None if cfg.cycle_ms is None else cfg.cycle_ms / 1e3
    common = {"period_s": period_s, "mode": cfg.mode, "cycle_s": cycle_s, "params": params,
              "timeout_cycles": cfg.timeout_cycles, "recover_cycles": cfg.recover_cycles,
              "rx_timeout_s": cfg.rx_timeout_s, "fallback": cfg.fallback, "log": cfg.log,
              "window_cycles": cfg.e2e_window_cycles, "max_errors": cfg.e2e_max_errors,
              "max_delta_counter": cfg.e2e_max_delta_counter, "key": key,
              "regen_limit_source": cfg.regen_limit_source}
    closers = []
    try:
        if cfg.node == "local":
            ch = cfg.channel or f"mjcoop-hil-{os.getpid()}-{next(_channel_ids)}"
            node_bus = _open_bus("virtual", ch)
            closers.append(node_bus.shutdown)
            node_mode = "lockstep" if cfg.mode == "lockstep" else "cyclic"
            node = BoosterNode(node_bus, params, mode=node_mode,
                               cycle_s=cycle_s, model_period_s=period_s,
                               noise_std_pa=cfg.noise_bar * P.PA_PER_BAR,
                               resolution_pa=cfg.resolution_bar * P.PA_PER_BAR, seed=cfg.seed,
                               faults=cfg.faults, key=key)
            sim_bus = _open_bus("virtual", ch)
            closers.append(sim_bus.shutdown)
            if cfg.mode == "lockstep":
                cb = CanBooster(sim_bus, node=node, **common)
            else:
                node.start_thread()
                closers.insert(0, node.stop)
                cb = CanBooster(sim_bus, **common)
                cb.local_node = node
        elif cfg.node == "process":
            node_mode = "lockstep" if cfg.mode == "lockstep" else "cyclic"
            if cfg.interface == "virtual":
                hub = SocketcandHub().start()
                closers.append(hub.close)
                iface, ch, kw = "socketcand", cfg.channel or "can0", hub.bus_kwargs()
            else:
                iface, ch, kw = cfg.interface, cfg.channel, dict(cfg.bus_kwargs)
            proc = NodeProcess(node_argv(cfg, interface=iface, channel=ch, bus_kwargs=kw,
                                         node_mode=node_mode, booster_params=params,
                                         period_s=period_s))
            closers.insert(0, proc.close)
            sim_bus = _open_bus(iface, ch, cfg.bitrate, **kw)
            closers.insert(0, sim_bus.shutdown)
            cb = CanBooster(sim_bus, reset_timeout_s=10.0, **common)
            cb.node_process = proc
        else:
            sim_bus = _open_bus(cfg.interface, cfg.channel, cfg.bitrate, **cfg.bus_kwargs)
            closers.append(sim_bus.shutdown)
            cb = CanBooster(sim_bus, **common)
    except BaseException:
        for c in closers:
            try:
                c()
            except Exception:  # noqa: BLE001, S110 - best effort while failing anyway
                pass
        raise
    cb.add_closer(*closers)
    return cb


def run_hil(scenario, cfg: HilConfig | None = None, options=None):
    """Run ``scenario`` with the booster over CAN. Returns ``(result, report)``:
    ``result.summary`` gains the ``hil_*`` keys of :meth:`CanBooster.summary_keys`;
    ``report`` is :meth:`CanBooster.report` (plus ``node_process_stderr`` on failure)."""
    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from mjcoop.sim.loop import RunOptions, run

    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from .can_booster import RealtimePacer

    with make_can_booster(scenario, cfg) as cb:
        # the CanBooster is the battery too: it publishes the scenario's regenerative
        # limit, or hands the loop the one on the bus (regen_limit_source)
        opts = dataclasses.replace(options or RunOptions(), booster=cb, battery=cb)
        if cb.mode == "realtime":
            # pace every physics step (the physics rate), not only the block period
            cb.pace = False
            cb.pacer = RealtimePacer(scenario.vehicle.sim.timestep_s, cb.pacer.spin_s)
            # a live view (RunOptions.observer) sends in the pacer's idle time only
            cb.pacer.idle = getattr(opts.observer, "idle", None)
            opts = dataclasses.replace(opts, pacer=cb.pacer)
        res = run(scenario, opts)  # the loop adds cb.summary_keys() to the summary
        cb.close_log()
        return res, cb.report()


def bench_realtime(duration_s: float = 2.0, *, node: str = "local", cycle_ms: float | None = None,
                   seed: int = 0, live=None) -> dict:
    """``mjcoop bench --hil realtime``: a realtime HIL run of ``duration_s`` simulated
    seconds (100 km/h, mu = 0.5, no ABS, a demand low enough not to stop before the end),
    the node cyclic in a thread (``node="local"``) or a child process (``"process"``).
    Returns overruns, step-start jitter percentiles and the link counters.
    ``live``: a live view (``mjcoop.outputs.rerun.LiveStream``) the run is shown on
    while it runs, in the pacer's idle time (``--connect``: its cost in overruns)."""
    # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
    from mjcoop.inputs.scenario import Scenario

    if not (isinstance(duration_s, (int, float)) and 0.1 <= duration_s <= 600):
        raise InputError(f"bench duration: must lie in [0.1, 600] s, got {duration_s!r}")
    v0 = 100.0 / 3.6
    demand = min(0.4, 0.5 * v0 / (duration_s * 9.81))
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=demand,
                  brake_start_s=min(0.2, 0.1 * duration_s), max_time_s=float(duration_s),
                  name="bench-hil")
    cfg = HilConfig(mode="realtime", node=node, cycle_ms=cycle_ms, seed=seed)
    if live is not None:
        # lazy: the CLI builds its parser from this module; the CAN side loads only for a HIL run
        from mjcoop.sim.loop import RunOptions

        res, _rep = run_hil(sc, cfg, RunOptions(observer=live.observer()))
        live.finish(res, flush_timeout_s=30.0)
    else:
        res, _rep = run_hil(sc, cfg)
    s = res.summary
    out = {k: v for k, v in s.items() if k.startswith("hil_")}
    out["live_view"] = live is not None
    out.update({
        "duration_s": float(duration_s),
        "sim_time_s": s["sim_time_s"],
        "wall_time_s": s["wall_time_s"],
        "real_time_factor": s["real_time_factor"],
        "block_period_ms": sc.vehicle.sim.actuator_period_s * 1e3,
        "node": node,
        "machine": f"{platform.machine()} {os.cpu_count()} cpu",
        "python": platform.python_version(),
    })
    return out


def format_bench_realtime(r: dict) -> str:
    return "\n".join([
        (f"realtime HIL      {r['duration_s']:g} s simulated, node {r['node']}, "
         f"cycle {r['hil_cycle_ms']:g} ms, block {r['block_period_ms']:g} ms"),
        (f"overruns          {r['hil_overruns']} of {r.get('hil_paced_steps', r['hil_steps'])} "
         f"paced physics steps (max {r['hil_overrun_max_us']:.0f} us late)"),
        (f"step-start jitter p50 {r['hil_jitter_p50_us']:.0f} us, "
         f"p99 {r['hil_jitter_p99_us']:.0f} us, max {r['hil_jitter_max_us']:.0f} us"),
        (f"status frames     {r['hil_status_ok']} ok, {r['hil_missing']} cycles missing, "
         f"{r['hil_timeouts']} timeouts"),
        f"real-time factor  {r['real_time_factor']:.3f}",
        *([f"live view         on: {r['hil_idle_calls']} idle calls, "
           f"{r['hil_idle_overshoots']} ran past a step's start"] if r.get("live_view") else []),
    ])


# -- command line -----------------------------------------------------------------------

_FAULT_FLAGS = (  # flag, FaultConfig field, scale (flag unit -> field unit), help
    ("--hil-drop-rate", "drop_rate", 1.0, "probability a status frame is dropped"),
    ("--hil-corrupt-rate", "corrupt_rate", 1.0, "probability of a bad status checksum"),
    ("--hil-delay-ms", "delay_s", 1e-3, "delay status frames by this much"),
    ("--hil-delay-rate", "delay_rate", 1.0, "probability a status frame is delayed"),
    ("--hil-babble-rate", "babble_rate", 1.0, "probability per cycle of a malformed frame"),
    ("--hil-fault-start", "start_s", 1.0, "window start of the rate faults (s)"),
    ("--hil-fault-end", "end_s", 1.0, "window end of the rate faults (s)"),
    ("--hil-freeze-at", "freeze_alive_at_s", 1.0, "freeze the alive counter at (s)"),
    ("--hil-freeze-for", "freeze_for_s", 1.0, "... for (s)"),
    ("--hil-silent-at", "silent_at_s", 1.0, "node goes silent at (s)"),
    ("--hil-silent-for", "silent_for_s", 1.0, "... for (s)"),
    ("--hil-restart-at", "restart_at_s", 1.0, "node restarts at (s)"),
    ("--hil-restart-boot", "restart_boot_s", 1.0, "boot time after a restart (s)"),
)


def add_cli_arguments(p, *, hil_flag: bool = True) -> None:
    """Add the ``--hil*`` options of ``mjcoop brake`` / ``compare`` to an argparse
    parser, in their own argument group (``hil_flag=False``: leave ``--hil`` itself to
    the caller)."""
    p = p.add_argument_group("HIL (the booster over CAN)")
    if hil_flag:
        p.add_argument("--hil", choices=("lockstep", "realtime"), default=None,
                       help="run the booster over CAN (booster.dbc): lockstep (deterministic) "
                            "or realtime (wall clock)")
    p.add_argument("--hil-node", choices=("local", "process", "external"), default=None,
                   help="booster ECU: local (in-process, default), process (child process), "
                        "external (already on the bus, e.g. a real booster)")
    p.add_argument("--hil-interface", default=None, help="python-can interface (default virtual)")
    p.add_argument("--hil-channel", default=None)
    p.add_argument("--hil-bitrate", type=int, default=None)
    p.add_argument("--hil-bus-arg", action="append", default=None, metavar="KEY=VALUE")
    p.add_argument("--hil-cycle-ms", type=float, default=None, help="CAN cycle (default 10)")
    p.add_argument("--hil-noise-bar", type=float, default=None, help="node sensor noise (bar)")
    p.add_argument("--hil-seed", type=int, default=None)
    p.add_argument("--hil-fallback", choices=("model", "release"), default=None)
    p.add_argument("--hil-regen-limit-source", choices=("scenario", "bus"), default=None,
                   help="the battery's regenerative limit: the scenario's, published on the "
                        "bus (default), or from BMS_RegenLimit frames on the bus")
    p.add_argument("--hil-log", action="append", default=None, metavar="PATH.blf|PATH.asc",
                   help="write the CAN traffic (repeatable; replaces an existing file)")
    p.add_argument("--hil-key-file", default=None, metavar="PATH",
                   help="authenticate the booster frames with this key (hex, 16-64 bytes)")
    for flag, _field, _scale, text in _FAULT_FLAGS:
        p.add_argument(flag, type=float, default=None, help=text)


def config_from_args(args, base: HilConfig | None = None) -> HilConfig | None:
    """The :class:`HilConfig` of parsed ``--hil*`` options over ``base`` (e.g. the
    scenario's ``[hil]`` table); None when neither asks for HIL."""
    mode = getattr(args, "hil", None)
    if mode is None and base is None:
        given = [k for k, v in vars(args).items() if k.startswith("hil_") and v is not None]
        if given:
            flag = "--" + sorted(given)[0].replace("_", "-")
            raise InputError(f"{flag}: only with --hil lockstep|realtime or a [hil] table in "
                             f"the scenario")
        return None
    cfg = base or HilConfig()
    kw = {}
    if mode is not None:
        kw["mode"] = mode
    for flag, name in (("hil_node", "node"), ("hil_interface", "interface"),
                       ("hil_channel", "channel"), ("hil_bitrate", "bitrate"),
                       ("hil_cycle_ms", "cycle_ms"), ("hil_noise_bar", "noise_bar"),
                       ("hil_seed", "seed"), ("hil_fallback", "fallback"),
                       ("hil_key_file", "key_file"),
                       ("hil_regen_limit_source", "regen_limit_source")):
        v = getattr(args, flag, None)
        if v is not None:
            kw[name] = v
    if getattr(args, "hil_bus_arg", None):
        try:
            kw["bus_kwargs"] = {**cfg.bus_kwargs, **P.parse_bus_args(args.hil_bus_arg)}
        except ValueError as exc:
            raise InputError(str(exc)) from None
    if getattr(args, "hil_log", None):
        kw["log"] = tuple(args.hil_log)
        kw["log_replace"] = True  # named on the command line, as --trace is
    fk = {}
    flags = {f"hil.{name}": f"--hil-{name.replace('_', '-')}" for name in
             ("node", "interface", "channel", "bitrate", "cycle_ms", "noise_bar", "seed",
              "fallback", "log", "regen_limit_source")}
    for flag, field_name, scale, _ in _FAULT_FLAGS:
        v = getattr(args, flag[2:].replace("-", "_"), None)
        if v is not None:
            fk[field_name] = v * scale
            flags[f"hil.faults.{field_name}"] = flag
    if fk:
        kw["faults"] = dataclasses.replace(cfg.faults, **fk)
    cfg = dataclasses.replace(cfg, **kw)
    try:
        cfg.validate()
    except InputError as exc:  # name the flag the user typed, beside the setting
        field_path = str(exc).split(":", 1)[0]
        flag = flags.get(field_path)
        if flag is None or getattr(args, flag[2:].replace("-", "_"), None) is None:
            raise
        raise InputError(f"{flag}: {exc}") from None
    return cfg
