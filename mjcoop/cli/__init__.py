"""``mjcoop`` command line: brake, compare, bode, table, bench, sweep.

A contract that scripts and tests rely on (README, "Reliability"). Bad input gets one
line on stderr naming the field and what is allowed, and exit status 2; a diverging
simulation gets one line with the time and quantity and exit status 3; SIGINT (Ctrl-C)
and SIGTERM one line and 130 / 143 (128 + the signal's number); a reader that closes
the pipe early (``| head``) a quiet exit with 141 (128 + SIGPIPE). Output files are
written whole or not at all (:mod:`mjcoop.outputs.files`). Nothing else reaches stderr on a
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
import importlib.abc
import os
import signal
import sys
import warnings
from pathlib import Path

from mjcoop import package_version
from mjcoop.cli.common import (
    Progress,
    check_out_dir,
    check_output,
    check_viewer,
    hil_config,
    live_view,
    rerun_outputs,
    say_wrote,
    scenario_from_args,
)
from mjcoop.cli.procedure import add_parser as add_procedure_parser
from mjcoop.errors import InputError, Interrupted, SimulationDiverged
from mjcoop.outputs import files as outputs

WHEEL_KEYS = ("fl", "fr", "rl", "rr")


def __getattr__(name: str):
    # lazy (PEP 562): ``mjcoop.cli.dumps`` as before, without loading numpy at start-up
    if name == "dumps":
        from mjcoop.outputs.text import dumps  # lazy: start-up time (it loads numpy)

        return dumps
    raise AttributeError(f"module 'mjcoop.cli' has no attribute {name!r}")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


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
        g.add_argument("--controller-option", action="append", default=None,
                       metavar="KEY=VALUE", dest="controller_option",
                       help="a tuning option of the controller (repeatable; a TOML value: "
                            "0.1, true, \"paper\"); over the scenario's [controller] keys")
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
    # lazy: start-up time (each command loads what it uses)
    from hil.runner import add_cli_arguments

    add_cli_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="mjcoop", description="MuJoCo braking testbed for in-wheel-motor EVs")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    usage = "%(prog)s [options]"
    b = sub.add_parser("brake", help="run one straight-line (or scripted) stop headless",
                       usage=usage)
    _add_run_options(b, trace=True, out_help="write the run's figure, DIR/brake.png (the "
                                             "panels of mjcoop plot)")

    pl = sub.add_parser("plot", help="plot runs (trace files or scenarios) as overlaid panels",
                        usage="%(prog)s RUN... [options]")
    pl.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                    help="a trace file (.csv, .parquet, .mf4, .mat) or a scenario (.toml)")
    g = pl.add_argument_group("outputs")
    g.add_argument("--signals", default=None, metavar="PANEL,...",
                   help="the panels, comma-separated (default: the paper-style set): speed, "
                        "slip, pressure, brake_torque, motor_torque, mu, t_limit, decel, yaw, "
                        "yaw_rate, lateral, handwheel, fz, regen")
    g.add_argument("--out", type=Path, default=None, metavar="FILE.png",
                   help="the figure (default mjcoop-plot.png)")
    g.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bar and no \"wrote FILE\" line on stderr")

    c = sub.add_parser("compare", help="the paper's test: ABS vs cooperative control",
                       usage=usage)
    _add_run_options(c, controller=False, out_help="write Figure 17/18 PNGs")
    c.add_argument("--coop-option", action="append", default=None, metavar="KEY=VALUE",
                   dest="coop_option",
                   help="a tuning option of the coop run only (repeatable; a TOML value), "
                        "e.g. variant=paper: the paper's section 3 alone against the ABS")

    d = sub.add_parser("bode", help="frequency responses of motor, in-wheel system, booster")
    _outputs_group(d, out_help="write Figure 4/5/8 PNGs")

    t = sub.add_parser("table", help="results table: none, abs, coop on every surface")
    g = t.add_argument_group("run")
    g.add_argument("--speed", type=float, default=100.0, metavar="KMH",
                   help="initial speed in km/h (default 100)")
    g.add_argument("--ablation", action="store_true",
                   help="instead: the controller with each of its additions switched off "
                        "(mu=0.5, dry asphalt, snow)")
    g.add_argument("--controller", default="coop", help="for --ablation (default coop)")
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
    g.add_argument("--connect", default=None, metavar="URL",
                   help="show the realtime HIL benchmark live on the rerun viewer at URL "
                        "(its cost in overruns)")


    wm = sub.add_parser("warm", help="compile numba's kernels into its cache (once after a "
                        "fresh clone or an edit), so the first run is not slowed")
    _outputs_group(wm, json_help="print the seconds per controller as one JSON object")

    add_procedure_parser(sub)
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


_MUJOCO_HANDLERS: list = []
"""The warning handler MuJoCo had before each running command caught its messages
(innermost last; None: that command has not touched MuJoCo yet)."""


@contextlib.contextmanager
def _mujoco_messages():
    """MuJoCo prints its warnings ("Nan, Inf or huge value in QACC...") to stderr and
    appends them to ``MUJOCO_LOG.TXT`` in the current directory; the loop reports a
    divergence itself (exit 3), from the warning counters in ``MjData``. Catch them from
    :func:`_catch_mujoco_messages` on, until the command ends (then MuJoCo's handler is
    put back)."""
    _MUJOCO_HANDLERS.append(None)
    try:
        yield
    finally:
        old = _MUJOCO_HANDLERS.pop()
        if old is not None:
            import mujoco  # lazy: loaded already (it caught this command's messages)

            mujoco.set_mju_user_warning(old[0])


def _catch_mujoco_messages() -> None:
    """Catch MuJoCo's warnings for the running command (see :func:`_mujoco_messages`);
    called before the command first uses MuJoCo. ``brake`` calls it after its input is
    checked, so that a bad flag is refused before MuJoCo loads (issue 14)."""
    if not _MUJOCO_HANDLERS or _MUJOCO_HANDLERS[-1] is not None:
        return
    import mujoco  # lazy: start-up time (a bad flag is refused before MuJoCo loads)

    _MUJOCO_HANDLERS[-1] = (mujoco.get_mju_user_warning(),)
    mujoco.set_mju_user_warning(_drop_message)


def _drop_message(message: str) -> None:
    """MuJoCo's warning handler while a command runs: nothing is printed or logged."""


def _quiet_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so that the interpreter's final flush
    does not fail again (the recipe of Python's signal module documentation)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


_EXIT_CODE = [0]  # the process's status, for an exit that skips the interpreter's teardown
_FAST_EXIT = [False]
"""Set by a command whose process may end without the interpreter's teardown
(:func:`_leave_now`): every file it wrote is closed, it started no thread or child that
needs one, and it loaded no foreign code (an FMU, a viewer, a CAN node)."""


def _leave_if_python_fmu() -> None:
    """An FMU made by PythonFMU runs its Python model in this interpreter through its
    library; with one loaded, 1-2 of 16 processes aborted in the interpreter's teardown
    (a corrupted heap, found by libgfortran's exit handler: SIGABRT, status 134, after a
    run that had written everything). Such a process ends here, after every other exit
    handler, its outputs flushed, with the command's status."""
    fmu = sys.modules.get("controllers.fmu")
    if fmu is not None and fmu.python_fmu_loaded():
        for f in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                f.flush()
        os._exit(_EXIT_CODE[0])


class _NumbaProbes(importlib.abc.MetaPathFinder):
    """When numba sets up its CPU target (at the first kernel a run loads from its cache)
    it imports two optional libraries only to probe them: ``scipy.linalg``, to decide
    whether a jitted ``np.convolve`` / ``np.correlate`` may call BLAS
    (``numba.np.arraymath._check_blas``), and ``cffi``, to recognise cffi functions
    passed to jitted code (``numba.core.typing.cffi_utils``). Together 0.2-0.25 s of CPU,
    a fifth of a ``brake`` process (issue 14; most of it scipy's array-API layer walking
    every lazy submodule of numpy: numpy.f2py, numpy.testing). No code here jits either
    numpy function or uses cffi (``tests/cli/test_startup.py`` checks), so these two
    imports, and only when numba's probe makes them, are refused: numba answers as on a
    machine without scipy or cffi, which it supports, and every kernel compiles to the
    same code. Any other import of scipy or cffi goes on as usual."""

    # module refused -> the numba function (and file) whose import of it is refused
    _PROBES = {
        "scipy.linalg": ("_check_blas", os.path.join("numba", "np", "arraymath.py")),
        "cffi": ("<module>", os.path.join("numba", "core", "typing", "cffi_utils.py")),
    }

    def find_spec(self, name, path=None, target=None):
        probe = self._PROBES.get(name)
        if probe is None:
            return None
        frame = sys._getframe(1)
        while frame is not None:
            code = frame.f_code
            if code.co_name == probe[0] and code.co_filename.endswith(probe[1]):
                raise ModuleNotFoundError(f"{name} (skipped for numba's probe)", name=name)
            frame = frame.f_back
        return None


def _as_process() -> None:
    """Start-up and exit settings for a process that is this command (the console script,
    ``python -m mjcoop.cli``), never for a caller in its own process (which passes argv).
    Measured in issue 14."""
    atexit.register(_leave_if_python_fmu)  # first registered: called last
    sys.meta_path.insert(0, _NumbaProbes())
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


def _leave_now(code: int) -> None:
    """End the process with ``code`` without the interpreter's teardown, which after a run
    frees the objects of numba, llvmlite, mujoco and numpy one module at a time (30-40 ms
    of a ``brake`` process; issue 14). The exit handlers still run (the PythonFMU one
    included). Returns, leaving the exit to the interpreter, when a thread that is not a
    daemon still runs (the interpreter would wait for it) or stdout or stderr cannot be
    flushed (the interpreter reports that as it always does)."""
    threading = sys.modules.get("threading")
    if threading is not None and any(t.is_alive() and not t.daemon
                                     for t in threading.enumerate()
                                     if t is not threading.main_thread()):
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    atexit._run_exitfuncs()
    for f in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            f.flush()
    os._exit(code)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        _as_process()
        _EXIT_CODE[0] = code = _main(argv)
        if _FAST_EXIT[0]:
            _leave_now(code)
        return code
    return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line_warning  # one line each, no source excerpt
    if args.command == "hil":  # long-running tools with their own signal handling
        from hil.hub import main_hub  # lazy: start-up time (each command loads what it uses)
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
        return _brake(args)  # catches MuJoCo's messages once its input is checked
    _catch_mujoco_messages()
    if args.command == "compare":
        return _compare(args)
    if args.command == "bode":
        return _bode(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "table":
        return _table(args)
    if args.command == "warm":
        return _warm(args)
    if args.command == "plot":
        # lazy: start-up time (each command loads what it uses)
        from mjcoop.cli.plot import run_plot

        return run_plot(args)
    if args.command == "procedure":
        from mjcoop.cli.procedure import main as procedure  # lazy: start-up time

        return procedure(args)
    if args.command == "sweep":
        from mjcoop.cli.sweep import main_sweep  # lazy: start-up time

        return main_sweep(args)
    raise AssertionError(args.command)  # argparse allows no other


def _brake(args) -> int:
    if args.trace is not None:
        # lazy: start-up time (each command loads what it uses)
        from mjcoop.outputs.export import check_trace_target

        check_trace_target(args.trace, "--trace")
    check_output(args.rrd, ".rrd", "--rrd")
    check_out_dir(args.out)
    sc = scenario_from_args(args)
    cfg = hil_config(args, sc)
    if cfg is not None:
        if args.model is not None:
            raise InputError("--model: not supported together with --hil")
        cfg.check_log_targets()
    viewer = check_viewer(args)
    # lazy: start-up time (a bad flag is refused before numpy loads)
    from mjcoop.inputs.scenario import CONTROLLERS

    # a built-in controller, no CAN, no rerun: nothing needs the interpreter's teardown
    _FAST_EXIT[0] = (cfg is None and viewer is None and args.rrd is None
                     and sc.controller in CONTROLLERS)
    _catch_mujoco_messages()
    # lazy: start-up time (each command loads what it uses)
    from mjcoop.sim.loop import RunOptions, run

    live = live_view(viewer, [cfg], scenario=sc)
    opts = RunOptions(observer=live.observer() if live is not None else None)
    # one run: the bar shows only when it lasts (a realtime HIL run, a long stop)
    with Progress(args, delay_s=2.0) as progress:
        progress(0, 1, f"brake {sc.controller}")
        if cfg is not None:
            from hil.runner import run_hil  # lazy: start-up time (each command loads what it uses)

            res, _report = run_hil(sc, cfg, opts)
        else:
            res = run(sc, opts, model_xml=args.model)
        if args.trace:
            progress(1, 1, f"writing {args.trace.name}")
            # lazy: start-up time (each command loads what it uses)
            from mjcoop.outputs.export import write_trace

            write_trace(res, args.trace)
        rerun_outputs(args, viewer, {res.summary["controller"]: res}, live)
        figure = None
        if args.out is not None:
            progress(1, 1, "writing brake.png")
            # lazy: start-up time (matplotlib only for a figure)
            from mjcoop.outputs.figures import plot_runs, save_png, title_of

            runs = {res.summary["controller"]: res}
            figure = save_png(plot_runs(runs, title=title_of(runs)),
                              outputs.make_out_dir(args.out) / "brake.png")
    wrote = list(cfg.log) if cfg is not None else []
    wrote += [p for p in (args.trace, args.rrd, figure) if p is not None]
    say_wrote(args, wrote)
    # lazy: start-up time (the result module loads numpy; a bad flag is refused first)
    from mjcoop.outputs.text import dumps, format_summary

    print(dumps(res.summary) if args.json else format_summary(res.summary))
    return 0


def _compare(args) -> int:
    from mjcoop.cli.compare import run_compare  # lazy: start-up time

    return run_compare(args)


def _bode(args) -> int:
    from mjcoop.outputs import bode  # lazy: start-up time (each command loads what it uses)
    from mjcoop.outputs.text import dumps

    check_out_dir(args.out)
    res = bode.analyse()
    if args.out is not None:
        say_wrote(args, bode.write_figures(outputs.make_out_dir(args.out)))
    print(dumps(res) if args.json else bode.format_report(res))
    return 0


def _table(args) -> int:
    # lazy: start-up time (each command loads what it uses)
    from mjcoop.inputs.scenario import _SPEED
    from mjcoop.table import results_table  # lazy: start-up time (each command loads what it uses)

    _SPEED.check("--speed", args.speed)
    if args.ablation:
        # lazy: start-up time (each command loads what it uses)
        from mjcoop.table import ablation_table, ablation_variants

        ablation_variants(args.controller)  # refused before anything runs
        with Progress(args) as progress:
            text = ablation_table(args.controller, speed_kmh=args.speed, as_json=args.json,
                                  progress=progress)
        print(text)
        return 0
    with Progress(args) as progress:
        text = results_table(speed_kmh=args.speed, as_json=args.json, progress=progress)
    print(text)
    return 0


def _warm(args) -> int:
    """A short stop per built-in controller: each compiles (or loads) the kernels its
    run needs: the tyre callback, the compiled tick, the controller's own."""
    # lazy: start-up time (each command loads what it uses)
    import time

    # lazy: start-up time (each command loads what it uses)
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.outputs.text import dumps  # lazy: start-up time
    from mjcoop.sim.loop import run  # lazy: start-up time

    took = {}
    for c in ("none", "abs", "coop"):
        t0 = time.perf_counter()
        run(Scenario(speed_kmh=30.0, road="mu=0.5", controller=c, max_time_s=0.5))
        took[c] = time.perf_counter() - t0
    if args.json:
        print(dumps({f"{c}_s": round(v, 3) for c, v in took.items()}))
    else:
        print("numba's cache is warm: " + ", ".join(f"{c} {v:.1f} s" for c, v in took.items()))
    return 0


def _bench(args) -> int:
    # lazy: start-up time (each command loads what it uses)
    from mjcoop.bench import format_bench, run_bench
    from mjcoop.errors import Range  # lazy: start-up time (each command loads what it uses)
    from mjcoop.outputs.text import dumps

    if args.hil == "realtime":
        # lazy: start-up time (each command loads what it uses)
        from hil.runner import HilConfig, bench_realtime, format_bench_realtime

        Range(0.5, 120.0, "s").check("--duration", args.duration)
        viewer = check_viewer(args)
        live = None
        if viewer is not None:
            live = live_view(viewer, [HilConfig(mode="realtime")])
        with Progress(args) as progress:
            progress(0, 1, f"bench realtime HIL, {args.duration:g} s")
            res = bench_realtime(args.duration, node=args.hil_node, live=live)
        print(dumps(res) if args.json else format_bench_realtime(res))
        return 0
    Range(1000, 10_000_000, integer=True).check("--steps", args.steps)
    Range(1, 100, integer=True).check("--repeats", args.repeats)
    with Progress(args) as progress:
        res = run_bench(controller=args.controller, bare_steps=args.steps, rrd=args.rrd,
                        repeats=args.repeats, progress=progress)
    print(dumps(res) if args.json else format_bench(res))
    return 0

