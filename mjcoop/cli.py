"""``mjcoop`` command line: brake, compare, bode, table, bench, sweep.

A contract that scripts and tests rely on (README, "Reliability"). Bad input gets one
line on stderr naming the field and what is allowed, and exit status 2; a diverging
simulation gets one line with the time and quantity and exit status 3; SIGINT (Ctrl-C)
and SIGTERM one line and 130 / 143 (128 + the signal's number); a reader that closes
the pipe early (``| head``) a quiet exit with 141 (128 + SIGPIPE). Output files are
written whole or not at all (:mod:`mjcoop.outputs`). Nothing else reaches stderr on a
failure: MuJoCo's own warnings are caught (and ``MUJOCO_LOG.TXT`` is not written), and
Python warnings are held back and shown, one line each, only after a run that succeeded.
A command that succeeds says ``wrote FILE`` on stderr once for each output file (not
with ``--quiet``); on a terminal, long commands draw a progress bar on stderr
(:class:`Progress`), cleared before the result or the error line.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import gc
import json
import math
import os
import signal
import socket
import sys
import time
import warnings
from pathlib import Path
from urllib.parse import urlsplit

from . import outputs
from .errors import InputError, Interrupted, SimulationDiverged

WHEEL_KEYS = ("fl", "fr", "rl", "rr")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def package_version() -> str:
    """The installed package's version (its metadata), else the source tree's."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mjcoop")
    except PackageNotFoundError:
        from . import __version__

        return __version__


class _Version(argparse.Action):
    """``--version``: the version is looked up only when asked for (start-up time)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="print the version and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(f"mjcoop {package_version()}\n")
        parser.exit(0)


TRACE_HELP = ("write the time traces; the suffix picks the format: .csv (names, then units "
              "in the first two rows), .parquet, .mf4 (ASAM MDF 4), .mat (MATLAB)")


def _run_group(p: argparse.ArgumentParser, controller: bool = True):
    g = p.add_argument_group("run")
    if controller:
        g.add_argument("--controller", default=None, metavar="NAME|FILE.fmu",
                       help="none, abs, coop (default none), or an FMI co-simulation FMU "
                            "(docs/fmu.md)")
    g.add_argument("--scenario", type=Path, default=None, metavar="FILE.toml",
                   help="scenario file (README: scenario format); options given here override it")
    g.add_argument("--speed", type=float, default=None, metavar="KMH",
                   help="initial speed in km/h (0 < v <= 300; default 100)")
    g.add_argument("--demand", type=float, default=None, metavar="G",
                   help="demanded deceleration in g (default 1.5: full braking)")
    return g


def _road_group(p: argparse.ArgumentParser):
    g = p.add_argument_group("road and car")
    g.add_argument("--road", default=None,
                   help="surface: dry_asphalt, wet_asphalt, dry_cobblestone, wet_cobblestone, "
                        "snow, ice, or mu=X (0 < X <= 2); default mu=0.5")
    g.add_argument("--model", type=Path, default=None, metavar="SCENE.xml",
                   help="an alternative MJCF scene with the same element names as models/scene.xml")
    return g


def _outputs_group(p: argparse.ArgumentParser, *, json_help: str = "print one JSON object",
                   trace: bool = False, out_help: str | None = None, rerun: bool = False):
    g = p.add_argument_group("outputs")
    g.add_argument("--json", action="store_true", help=json_help)
    if trace:
        g.add_argument("--trace", type=Path, default=None, metavar="FILE", help=TRACE_HELP)
    if out_help:
        g.add_argument("--out", type=Path, default=None, metavar="DIR", help=out_help)
    if rerun:
        g.add_argument("--rrd", type=Path, default=None, metavar="PATH.rrd",
                       help="write the run to a rerun recording")
        g.add_argument("--spawn", action="store_true",
                       help="stream to a newly spawned rerun viewer")
        g.add_argument("--connect", default=None, metavar="URL",
                       help="stream to a running rerun viewer")
    g.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bar and no \"wrote FILE\" lines on stderr")
    return g


def _add_run_options(p: argparse.ArgumentParser, *, controller: bool = True, trace: bool = False,
                     out_help: str | None = None) -> None:
    """The options of a simulated stop (brake, compare), in groups, the common ones
    first and the HIL ones last."""
    _run_group(p, controller)
    _road_group(p)
    _outputs_group(p, trace=trace, out_help=out_help, rerun=True)
    from hil.runner import add_cli_arguments

    add_cli_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="mjcoop", description="MuJoCo braking testbed for in-wheel-motor EVs")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    usage = "%(prog)s [options]"
    b = sub.add_parser("brake", help="run one straight-line (or scripted) stop headless",
                       usage=usage)
    _add_run_options(b, trace=True)

    c = sub.add_parser("compare", help="the paper's test: ABS vs cooperative control",
                       usage=usage)
    _add_run_options(c, controller=False, out_help="write Figure 17/18 PNGs")

    d = sub.add_parser("bode", help="frequency responses of motor, in-wheel system, booster")
    _outputs_group(d, out_help="write Figure 4/5/8 PNGs")

    t = sub.add_parser("table", help="results table: none, abs, coop on every surface")
    t.add_argument_group("run").add_argument("--speed", type=float, default=100.0, metavar="KMH",
                                             help="initial speed in km/h (default 100)")
    _outputs_group(t, json_help="print the rows as one JSON object")

    e = sub.add_parser("bench", help="step-time benchmark, ratios taken in one run")
    g = e.add_argument_group("run")
    g.add_argument("--controller", default="all",
                   help="none, abs, coop, or all of them (default)")
    g.add_argument("--steps", type=int, default=20000, help="bare mj_step samples")
    g.add_argument("--rrd", action="store_true", help="also measure the cost of writing a .rrd")
    g.add_argument("--repeats", type=int, default=7, metavar="N",
                   help="interleaved repetitions, medians taken (1 to 100; default 7)")
    _outputs_group(e)
    g = e.add_argument_group("HIL")
    g.add_argument("--hil", choices=("realtime",), default=None,
                   help="benchmark a realtime HIL run instead: overruns and step-start jitter")
    g.add_argument("--hil-node", choices=("local", "process"), default="local")
    g.add_argument("--duration", type=float, default=5.0, metavar="S",
                   help="simulated seconds of the realtime HIL benchmark")

    w = sub.add_parser("sweep", help="many runs over axes of a scenario, on every core or Dask "
                       "(docs/sweep.md)")
    w.add_argument("spec", type=Path, metavar="SPEC.toml", help="the sweep spec (docs/sweep.md)")
    g = w.add_argument_group("run")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: every core; 1: in this process)")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on the workers of this Dask scheduler instead")
    g.add_argument("--resume", action="store_true",
                   help="keep the rows already in --out, run only the others")
    g = _outputs_group(w, json_help="print the sweep's counts and files as one JSON object",
                       out_help="results directory (default SPEC_sweep in the current one)")
    g.add_argument("--traces", action="store_true", help="each run's traces, traces/HASH.parquet")
    g.add_argument("--rrd", action="store_true", help="each run as a rerun recording, rrd/HASH.rrd")
    g.add_argument("--plot", default=None, metavar="KEY",
                   help="draw KEY (a results column, e.g. efficiency) to KEY.png in --out")
    g.add_argument("--plot-x", default=None, metavar="COLUMN", help="the plot's x (default: "
                   "the first numeric axis that varies)")
    g.add_argument("--plot-y", default=None, metavar="COLUMN", help="the heatmap's y (default: "
                   "the second; a road axis as road_peak_mu_min)")

    h = sub.add_parser("hil", help="CAN tools: the emulated booster node, the loopback hub")
    h.add_argument("tool", choices=("booster-node", "hub"))
    h.add_argument("rest", nargs=argparse.REMAINDER, help="the tool's own options (--help)")
    return ap


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    sys.stderr.write(f"mjcoop: warning: {message}\n")


EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE  # what a C tool killed by SIGPIPE reports
VIEWER_TIMEOUT_S = 3.0
"""How long a viewer (``--connect``, a ``--spawn``ed one) may take to accept a
connection before the run is refused."""
SPAWN_TIMEOUT_S = 15.0
"""How long a spawned viewer may take to start listening."""
VIEWER_SETTLE_S = 2.0
"""A spawned viewer must still run this long after it started (one that cannot open
its window exits within half a second)."""


@contextlib.contextmanager
def _interrupts():
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (so that every
    cleanup runs on the way out); a second one while cleaning up is ignored. Signals the
    parent set to be ignored (``nohup``) stay ignored. Restored on exit."""
    seen: list[int] = []

    def handler(signum, frame):
        if seen:
            return
        seen.append(signum)
        raise Interrupted(signum)

    saved = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old = signal.getsignal(sig)
            if old is signal.SIG_IGN:
                continue
            signal.signal(sig, handler)
            saved[sig] = old
        except ValueError:  # not the main thread: leave signals alone
            break
    try:
        yield
    finally:
        for sig, old in saved.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)


@contextlib.contextmanager
def _mujoco_messages():
    """MuJoCo prints its warnings ("Nan, Inf or huge value in QACC...") to stderr and
    appends them to ``MUJOCO_LOG.TXT`` in the current directory; the loop reports a
    divergence itself (exit 3), from the warning counters in ``MjData``. Catch them."""
    import mujoco

    caught: list[str] = []
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(caught.append)
    try:
        yield caught
    finally:
        mujoco.set_mju_user_warning(old)


def _quiet_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so that the interpreter's final flush
    does not fail again (the recipe of Python's signal module documentation)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _as_process() -> None:
    """Start-up and exit settings for a process that is this command (the console script,
    ``python -m mjcoop.cli``), never for a caller in its own process (which passes argv).
    Measured in issue 14."""
    # nothing here renders: MuJoCo need not load GLFW (0.1-0.15 s of `import mujoco`)
    os.environ.setdefault("MUJOCO_GL", "disable")
    # every matrix here is tiny: OpenBLAS' worker threads (one per core, started when
    # numpy and, through numba's BLAS probe, scipy load it) only spin ~0.1 s of CPU each
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # no cyclic collection while numba, scipy and mujoco load their ~130,000 objects
    # (0.15-0.2 s of collections at start-up); a run leaves no cyclic garbage (measured:
    # gc.collect() after each of none, abs, coop frees 0 objects). Not for the
    # long-running CAN tools of `mjcoop hil`.
    if sys.argv[1:2] != ["hil"]:
        gc.disable()
    # the interpreter's exit collects garbage over the ~130,000 objects of numba, scipy
    # and mujoco (0.3-0.4 s): frozen, they are skipped. Runs after the other exit
    # handlers (registered first, called last); every output is written and closed by
    # then, and objects are still freed by reference count as modules are torn down.
    atexit.register(gc.freeze)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        _as_process()
    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line_warning  # one line each, no source excerpt
    if args.command == "hil":  # long-running tools with their own signal handling
        from hil.hub import main_hub
        from hil.node import main_booster_node

        return (main_booster_node if args.tool == "booster-node" else main_hub)(args.rest)
    code = EXIT_BAD_INPUT
    held: list = []
    with _interrupts():
        try:
            with _mujoco_messages(), warnings.catch_warnings(record=True) as held:
                code = _dispatch(args)  # (the filters stay as they are: held, not shown)
                sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        except Interrupted as exc:
            name = signal.Signals(exc.signum).name
            sys.stderr.write(f"mjcoop {args.command}: interrupted ({name})\n")
            return 128 + exc.signum
        except KeyboardInterrupt:  # SIGINT with Python's own handler (not the main thread)
            sys.stderr.write(f"mjcoop {args.command}: interrupted (SIGINT)\n")
            return 128 + signal.SIGINT
        except BrokenPipeError:
            _quiet_stdout()
            return EXIT_BROKEN_PIPE
        except InputError as exc:
            _error(args, exc)
            return EXIT_BAD_INPUT
        except SimulationDiverged as exc:
            _error(args, exc)
            return EXIT_DIVERGED
        except OSError as exc:  # an output that became unwritable during the run
            where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
            _error(args, f"cannot write{where}: {exc.strerror or exc}")
            return EXIT_BAD_INPUT
        except MemoryError:
            _error(args, "out of memory; lower max_time_s or raise vehicle.sim.timestep_s")
            return EXIT_BAD_INPUT
    for w in held:  # the run succeeded: its warnings, one line each
        _one_line_warning(w.message, w.category, w.filename, w.lineno)
    return code


def _error(args, exc) -> None:
    text = " ".join(str(exc).split())  # one line, whatever the message holds
    sys.stderr.write(f"mjcoop {args.command}: error: {text}\n")


def _dispatch(args) -> int:
    if args.command == "brake":
        return _brake(args)
    if args.command == "compare":
        return _compare(args)
    if args.command == "bode":
        return _bode(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "table":
        return _table(args)
    if args.command == "sweep":
        from .sweep import main_sweep

        return main_sweep(args)
    raise AssertionError(args.command)  # argparse allows no other


def scenario_from_args(args, controller: str | None = None):
    """Scenario from --scenario plus the command-line options that override it."""
    import dataclasses

    from .road import Road
    from .scenario import _DEMAND, _SPEED, Scenario, load_toml

    sc = load_toml(args.scenario) if args.scenario else Scenario()
    kw = {}
    if args.speed is not None:
        kw["speed_kmh"] = _SPEED.check("--speed", args.speed)
    if args.road is not None:
        kw["road"] = Road.uniform(args.road)
    if args.demand is not None:
        kw["demand_g"] = _DEMAND.check("--demand", args.demand)
    ctrl = controller or getattr(args, "controller", None)
    if ctrl is not None:
        kw["controller"] = ctrl
    return dataclasses.replace(sc, **kw) if kw else sc


def hil_config(args, sc, tag: str | None = None):
    """The HIL configuration of ``--hil*`` options over the scenario's ``[hil]`` table,
    or None for a run without CAN."""
    from hil.runner import HilConfig, config_from_args

    base = HilConfig.from_dict(sc.hil) if sc.hil is not None else None
    cfg = config_from_args(args, base)
    if cfg is not None and tag is not None:
        cfg = cfg.for_run(tag)
    return cfg


def _jsonable(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def dumps(obj) -> str:
    return json.dumps(_jsonable(obj), allow_nan=False)


class Progress:
    """A progress bar on stderr (tqdm) for work that runs several simulations or lasts
    more than a few seconds; nothing at all under ``--json`` or ``--quiet``, or when
    stderr is not a terminal. Call it as ``progress(done, total, label)``: ``done`` of
    ``total`` units are finished, ``label`` says what runs now. While a unit runs, the
    bar's clock is redrawn twice a second from a thread (the simulation holds the main
    one). ``delay_s``: the bar appears only once the work has lasted that long. Used as
    a context manager, it clears its line on the way out, before any result or error."""

    TICK_S = 0.5

    def __init__(self, args, delay_s: float = 0.0):
        quiet = getattr(args, "json", False) or getattr(args, "quiet", False)
        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.enabled = tty and not quiet
        self.delay_s = delay_s
        self.bar = None
        self._state = (0, 1, "")
        self._t0 = None
        self._lock = None
        self._stop = None
        self._ticker = None

    def __call__(self, done: int, total: int, label: str = "") -> None:
        if not self.enabled:
            return
        if self._ticker is None:
            import threading

            self._t0 = time.monotonic()
            self._lock = threading.Lock()
            self._stop = threading.Event()
            self._ticker = threading.Thread(target=self._tick, daemon=True,
                                            name="mjcoop-progress")
            self._ticker.start()
        with self._lock:
            self._state = (done, total, label)
            self._draw()

    def _draw(self) -> None:
        """Draw the current state (the lock is held); the bar is made once the delay
        has passed."""
        if self.bar is None:
            if time.monotonic() - self._t0 < self.delay_s:
                return
            from tqdm import tqdm  # lazy: start-up time

            try:  # a terminal that reports no size (0 columns) would get an empty bar
                width = os.get_terminal_size(sys.stderr.fileno()).columns
            except (OSError, ValueError, AttributeError):
                width = 0
            self.bar = tqdm(total=self._state[1], desc=self._state[2], file=sys.stderr,
                            leave=False, unit="run", ncols=width if width > 0 else 80,
                            mininterval=0.1)
            self.bar.start_t -= time.monotonic() - self._t0  # the clock counts the delay too
        done, total, label = self._state
        self.bar.total = total
        self.bar.n = done
        self.bar.set_description_str(label, refresh=False)
        self.bar.refresh()

    def _tick(self) -> None:
        while not self._stop.wait(self.TICK_S):
            with self._lock:
                self._draw()

    def close(self) -> None:
        if self._ticker is not None:
            self._stop.set()
            self._ticker.join()
            self._ticker = None
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def say_wrote(args, paths) -> None:
    """One ``wrote FILE`` line on stderr per output file (none under ``--quiet``)."""
    if getattr(args, "quiet", False):
        return
    for p in paths:
        sys.stderr.write(f"wrote {p}\n")
    sys.stderr.flush()


def _check_output(path: Path | None, suffix: str, option: str) -> None:
    """Refuse, before any simulation, an output file that could not be written."""
    if path is not None:
        outputs.check_target(path, option, suffix)


def check_out_dir(directory: Path | None, option: str = "--out") -> None:
    """An output directory: it exists, or its parent does (it is created only when the
    files are written); writable. Nothing is created here."""
    if directory is not None:
        outputs.check_out_dir(directory, option)


def check_viewer(args) -> str | None:
    """Before a run: the viewer of ``--spawn`` / ``--connect`` answers within a few
    seconds, or :class:`InputError`. Returns the URL to stream to after the run (None:
    no viewer asked for)."""
    spawn, url = getattr(args, "spawn", False), getattr(args, "connect", None)
    if spawn and url is not None:
        raise InputError("--spawn, --connect: give one of them (--spawn starts a viewer, "
                         "--connect URL streams to a running one)")
    if url is not None:
        host, port = _viewer_address(url)
        _probe(host, port, VIEWER_TIMEOUT_S, f"--connect: no rerun viewer answers at {url}")
        return url
    if not spawn:
        return None
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); "
                         "write the run with --rrd FILE and open it with `rerun FILE`")
    import shutil
    import subprocess

    port = 9876  # rerun's default; a viewer already there is used as it is
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:
        _probe("127.0.0.1", port, 0.3, "")
        return url
    except InputError:
        pass
    exe = shutil.which("rerun")
    if exe is None:
        raise InputError("--spawn: the rerun viewer (`rerun`) is not on PATH")
    # detached and quiet: a viewer that cannot open a window must not print into the
    # one-line contract (its failure is the probe's timeout below)
    viewer = subprocess.Popen([exe, "--port", str(port), "--memory-limit", "75%"],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True,
                              env={**os.environ, "CI": "true", "TELEMETRY_ENABLED": "false"})
    t0 = time.monotonic()
    listening = False
    # a viewer without a usable display opens its port, then exits when the window fails:
    # it must listen and still run VIEWER_SETTLE_S after its start
    while not listening or time.monotonic() - t0 < VIEWER_SETTLE_S:
        if viewer.poll() is not None:
            raise InputError(f"--spawn: the rerun viewer exited at once (status "
                             f"{viewer.returncode}); is the display usable?")
        if not listening:
            if time.monotonic() - t0 > SPAWN_TIMEOUT_S:
                viewer.kill()
                raise InputError(f"--spawn: the rerun viewer did not listen on port {port} "
                                 f"within {SPAWN_TIMEOUT_S:g} s")
            try:
                _probe("127.0.0.1", port, 0.1, "")
                listening = True
            except InputError:
                pass
        time.sleep(0.05)
    _VIEWERS.append(viewer)  # it outlives this command (detached); no warning when dropped
    return url


_VIEWERS: list = []


def _viewer_address(url: str) -> tuple[str, int]:
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise InputError(f"--connect: not a viewer URL: {url!r} ({exc})") from None
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname:
        raise InputError(f"--connect: not a viewer URL: {url!r}; e.g. "
                         f"rerun+http://127.0.0.1:9876/proxy")
    return parts.hostname, port if port is not None else 9876  # rerun's default port


def _probe(host: str, port: int, timeout_s: float, message: str) -> None:
    """A TCP connection to ``host:port`` within ``timeout_s`` (retried while refused)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host, port), timeout=max(0.1, min(left, 2.0))):
                return
        except OSError as exc:
            if time.monotonic() + 0.2 >= deadline:
                reason = exc.strerror or type(exc).__name__
                raise InputError(f"{message} ({reason} within {timeout_s:g} s)") from None
            time.sleep(0.2)


def _brake(args) -> int:
    from .export import check_trace_target

    if args.trace is not None:
        check_trace_target(args.trace, "--trace")
    _check_output(args.rrd, ".rrd", "--rrd")
    sc = scenario_from_args(args)
    cfg = hil_config(args, sc)
    if cfg is not None:
        if args.model is not None:
            raise InputError("--model: not supported together with --hil")
        cfg.check_log_targets()
    viewer = check_viewer(args)
    from .loop import RunOptions, run
    from .report import format_summary, write_trace

    opts = RunOptions()
    # one run: the bar shows only when it lasts (a realtime HIL run, a long stop)
    with Progress(args, delay_s=2.0) as progress:
        progress(0, 1, f"brake {sc.controller}")
        if cfg is not None:
            from hil.runner import run_hil

            res, _report = run_hil(sc, cfg, opts)
        else:
            res = run(sc, opts, model_xml=args.model)
        if args.trace:
            progress(1, 1, f"writing {args.trace.name}")
            write_trace(res, args.trace)
        _rerun_outputs(args, viewer, {res.summary["controller"]: res})
    wrote = list(cfg.log) if cfg is not None else []
    wrote += [p for p in (args.trace, args.rrd) if p is not None]
    say_wrote(args, wrote)
    print(dumps(res.summary) if args.json else format_summary(res.summary))
    return 0


def _rerun_outputs(args, viewer_url: str | None, results: dict) -> None:
    """--rrd: write the finished runs to a file; --spawn / --connect: send them to the
    viewer :func:`check_viewer` reached before the run. One run is logged without a
    prefix, several under their names."""
    if not (args.rrd or viewer_url):
        return
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own log lines would break the one line
    from . import rerun_log

    single = next(iter(results.values())) if len(results) == 1 else results
    if args.rrd:
        rerun_log.save_rrd(single, args.rrd)
    if viewer_url is None:
        return
    try:
        rec = rerun_log.stream(single, connect_url=viewer_url, flush_timeout_s=30.0)
        rec.disconnect()
    except RuntimeError as exc:  # rerun's gRPC client gave up (the viewer went away)
        raise InputError(f"viewer: cannot send the run to {viewer_url}: {exc}") from None


def _compare(args) -> int:
    from .compare import run_compare

    return run_compare(args)


def _bode(args) -> int:
    from . import bode

    check_out_dir(args.out)
    res = bode.analyse()
    if args.out is not None:
        say_wrote(args, bode.write_figures(outputs.make_out_dir(args.out)))
    print(dumps(res) if args.json else bode.format_report(res))
    return 0


def _table(args) -> int:
    from .scenario import _SPEED
    from .table import results_table

    _SPEED.check("--speed", args.speed)
    with Progress(args) as progress:
        text = results_table(speed_kmh=args.speed, as_json=args.json, progress=progress)
    print(text)
    return 0


def _bench(args) -> int:
    from .bench import format_bench, run_bench
    from .errors import Range

    if args.hil == "realtime":
        from hil.runner import bench_realtime, format_bench_realtime

        Range(0.5, 120.0, "s").check("--duration", args.duration)
        with Progress(args) as progress:
            progress(0, 1, f"bench realtime HIL, {args.duration:g} s")
            res = bench_realtime(args.duration, node=args.hil_node)
        print(dumps(res) if args.json else format_bench_realtime(res))
        return 0
    Range(1000, 10_000_000, integer=True).check("--steps", args.steps)
    Range(1, 100, integer=True).check("--repeats", args.repeats)
    with Progress(args) as progress:
        res = run_bench(controller=args.controller, bare_steps=args.steps, rrd=args.rrd,
                        repeats=args.repeats, progress=progress)
    print(dumps(res) if args.json else format_bench(res))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
