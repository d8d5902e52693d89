"""What the commands share: the scenario from the command line, the progress bar, the output
and viewer checks made before a run, and the rerun outputs made after it.

Used by :mod:`mjcoop.cli` and its command modules (``compare``, ``sweep``, ``procedure``);
imports nothing of them."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlsplit

from mjcoop.errors import InputError
from mjcoop.outputs import files as outputs

_VIEWERS: list = []
"""Viewers spawned by this process (kept referenced: no ResourceWarning when dropped)."""
VIEWER_TIMEOUT_S = 3.0
"""How long a viewer (``--connect``, a ``--spawn``ed one) may take to accept a
connection before the run is refused."""


SPAWN_TIMEOUT_S = 15.0
"""How long a spawned viewer may take to start listening."""


VIEWER_SETTLE_S = 2.0
"""A spawned viewer must still run this long after it started (one that cannot open
its window exits within half a second)."""


def controller_options(items: list[str], flag: str = "--controller-option") -> dict:
    """``--controller-option KEY=VALUE`` items (or ``flag``'s) as a dict; VALUE is read as
    a TOML value (a bare word that is not one is taken as a string)."""
    import tomllib  # lazy: start-up time

    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key.replace("_", "").replace(".", "").isalnum():
            raise InputError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        if isinstance(value, (dict, list)):
            raise InputError(f"{flag}: {key}: a number, true/false or a string, "
                             f"got {text!r}")
        out[key] = value
    return out


def scenario_from_args(args, controller: str | None = None):
    """Scenario from --scenario plus the command-line options that override it."""
    import dataclasses

    # lazy: start-up time (a bad flag is refused before numpy loads)
    from mjcoop.inputs.road import Road

    # lazy: start-up time (a bad flag is refused before numpy loads)
    from mjcoop.inputs.scenario import _DEMAND, _SPEED, Scenario, load_toml

    sc = load_toml(args.scenario) if args.scenario else None
    if sc is not None and sc.hil is not None:  # hil/ owns the [hil] table: refuse a bad
        # lazy: start-up time (a bad flag is refused before numpy loads)
        from hil.runner import HilConfig

        HilConfig.from_dict(sc.hil)  # one before any run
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
    given = getattr(args, "controller_option", None)
    if sc is None:  # built after the flags are checked: its default road loads numpy
        sc = Scenario()
    if given:
        kw["controller_options"] = {**sc.controller_options, **controller_options(given)}
    coop_given = getattr(args, "coop_option", None)
    if coop_given:
        extra = controller_options(coop_given, "--coop-option")  # checked for both runs
        if ctrl == "coop":
            kw["controller_options"] = {**kw.get("controller_options", sc.controller_options),
                                        **extra}
    return dataclasses.replace(sc, **kw) if kw else sc


def hil_config(args, sc, tag: str | None = None):
    """The HIL configuration of ``--hil*`` options over the scenario's ``[hil]`` table,
    or None for a run without CAN."""
    # lazy: start-up time (a bad flag is refused before numpy loads)
    from hil.runner import HilConfig, config_from_args

    base = HilConfig.from_dict(sc.hil) if sc.hil is not None else None
    cfg = config_from_args(args, base)
    if cfg is not None and tag is not None:
        cfg = cfg.for_run(tag)
    return cfg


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

            class _Bar(tqdm):
                # no monitor thread (this bar has its own ticker, joined at close): a
                # process left with one thread forks its next workers (mjcoop.sweep)
                monitor_interval = 0

            try:  # a terminal that reports no size (0 columns) would get an empty bar
                width = os.get_terminal_size(sys.stderr.fileno()).columns
            except (OSError, ValueError, AttributeError):
                width = 0
            self.bar = _Bar(total=self._state[1], desc=self._state[2], file=sys.stderr,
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


def check_output(path: Path | None, suffix: str, option: str) -> None:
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


def live_view(viewer_url: str | None, cfgs: list, names: list[str] | None = None,
              scenario=None):
    """The live view (:class:`mjcoop.outputs.rerun.LiveStream`) of ``--spawn`` /
    ``--connect`` when every run is a realtime HIL run (its pacer has idle time to send
    in); None otherwise (the runs are sent after they end). ``names``: the runs' names
    (None: one run, no prefix); ``scenario``: the 3D view frames its expected stop."""
    if viewer_url is None or not cfgs or any(c is None or c.mode != "realtime" for c in cfgs):
        return None
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own log lines would break the one line
    # lazy: start-up time (a bad flag is refused before numpy loads)
    from mjcoop.outputs import rerun as rerun_log

    extent = rerun_log.expected_extent(scenario) if scenario is not None else (0.0,) * 4
    return rerun_log.LiveStream(viewer_url, names, path_extent_m=extent)


def rerun_outputs(args, viewer_url: str | None, results: dict, live=None) -> None:
    """--rrd: write the finished runs to a file; --spawn / --connect: send them to the
    viewer :func:`check_viewer` reached before the run (``live``: the rest of what a
    :func:`live_view` sent while they ran). One run is logged without a prefix, several
    under their names."""
    if not (args.rrd or viewer_url):
        return
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own log lines would break the one line
    # lazy: start-up time (a bad flag is refused before numpy loads)
    from mjcoop.outputs import rerun as rerun_log

    single = next(iter(results.values())) if len(results) == 1 else results
    if args.rrd:
        rerun_log.save_rrd(single, args.rrd)
    if viewer_url is None:
        return
    try:
        if live is not None:
            live.finish(single, flush_timeout_s=30.0)
        else:
            rec = rerun_log.stream(single, connect_url=viewer_url, flush_timeout_s=30.0)
            rec.disconnect()
    except RuntimeError as exc:  # rerun's gRPC client gave up (the viewer went away)
        raise InputError(f"viewer: cannot send the run to {viewer_url}: {exc}") from None
