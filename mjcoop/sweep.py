"""Sweeps: many runs of one base scenario over axes of its fields, as one table.

A sweep spec (TOML, docs/sweep.md) names a base scenario and axes: lists or ranges of
scenario fields (``speed_kmh``, ``controller``, ``road``, ``brake.demand_g``,
``vehicle.chassis.mass_kg``, ``sensors.seed``, ...), combined as a full grid (the first
axis slowest) or zipped, optionally crossed with a seeded random sample (a Monte-Carlo
tolerance study). Every row's scenario is built and validated before anything runs.

The engine (:func:`run_scenarios`) runs the rows in this process (one worker), on a
process pool (the model compiled and the JIT warm once per worker), or on Dask
distributed; each backend calls the same :func:`run_row` on the same pickled
:class:`~mjcoop.inputs.scenario.Scenario`, nothing random is drawn in a worker, and the rows are
put back in spec order, so the table is the same whatever the backend, worker count or
completion order. Only ``wall_time_s`` and ``real_time_factor`` (:data:`TIMING_COLUMNS`)
measure the machine and differ between runs.

The table (one row per run: ``index``, ``scenario_hash``, the axis values, every summary
key, per-wheel ones flattened to ``KEY_fl`` .. ``KEY_rr``, ``warnings``, ``error`` and
``error_type``) is a pandas DataFrame (pandas: already what the tests use, read by every
plotting and statistics tool, and pyarrow converts to it without copying the numeric
columns; polars would be one more dependency for the same table). On disk: Parquet and
CSV, each written whole (:mod:`mjcoop.outputs.files`), and a journal ``rows.jsonl`` that gets a
line as each run finishes, so that a killed sweep keeps its finished rows and
``resume=True`` runs only the rest.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjcoop import package_version
from mjcoop.errors import SEED, InputError, Range, SimulationDiverged, check_table
from mjcoop.inputs.scenario import Scenario, from_dict, load_toml, read_toml
from mjcoop.outputs.files import atomic_open, atomic_path, check_out_dir, make_out_dir
from mjcoop.outputs.text import jsonable
from mjcoop.plant.model import build
from mjcoop.sim.controller import make_controller
from mjcoop.sim.loop import run

TIMING_COLUMNS = ("wall_time_s", "real_time_factor")
"""The only columns that measure the machine instead of the run."""
MAX_ROWS = 1_000_000
"""Most rows of one sweep: far more than a day of runs on a cluster."""
RESULTS = "results.parquet"
RESULTS_CSV = "results.csv"
JOURNAL = "rows.jsonl"
TRACES_DIR = "traces"
RRD_DIR = "rrd"

# the scenario fields an axis may name: top-level keys of a scenario file and the tables
# whose leaves are sweepable (steering breakpoints, road patches and [hil] are not)
_TOP_FIELDS = ("speed_kmh", "controller", "road", "max_time_s", "stop_speed_kmh",
               "lane_half_width_m", "lane_offset_m")
_TABLES = ("brake", "vehicle", "sensors", "driver")
_SPEC_KEYS = {"base", "combine", "axes", "sample"}
_SAMPLE_KEYS = {"count", "seed", "axes"}
_RANGE_KEYS = {"start", "stop", "step", "num"}
_DISTRIBUTIONS = ("uniform", "normal", "integers", "choice")


# ------------------------------------------------------------------ the spec


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep: the rows' axis values and their validated scenarios."""

    axes: tuple[str, ...]
    """Axis paths, the deterministic ones first, then the sampled ones."""
    values: tuple[tuple[Any, ...], ...]
    """One tuple of axis values per row, in :attr:`axes` order."""
    scenarios: tuple[Any, ...]
    """One :class:`~mjcoop.inputs.scenario.Scenario` per row."""
    hashes: tuple[str, ...]
    """Each row's :func:`scenario_hash`."""
    spec: dict
    """The spec document as read (for the output's metadata)."""

    def __len__(self) -> int:
        return len(self.scenarios)

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(sorted({sc.controller for sc in self.scenarios}))


def scenario_hash(sc) -> str:
    """A stable name of what a run simulates: SHA-256 of the scenario's canonical JSON
    (:meth:`Scenario.to_dict`, keys sorted), first 16 hex digits. Equal scenarios, equal
    hash, on any machine."""

    text = json.dumps(jsonable(sc.to_dict()), sort_keys=True, allow_nan=False,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _clean(x: float) -> float:
    """A computed grid value without its round-off tail (0.1 * 3 -> 0.3): 12
    significant digits, far finer than any parameter's tolerance."""
    return float(f"{x:.12g}")


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def axis_values(path: str, spec: Any) -> list:
    """The values of one deterministic axis: a non-empty list of scalars, or a range
    ``{start, stop, step}`` (``stop`` included where the steps land on it) or
    ``{start, stop, num}`` (``num`` evenly spaced values, both ends included)."""
    where = f"axes.{path}"
    if isinstance(spec, list):
        if not spec:
            raise InputError(f"{where}: must list at least one value")
        for v in spec:
            if isinstance(v, (dict, list)):
                raise InputError(f"{where}: values must be numbers, strings or booleans, "
                                 f"got {v!r}")
        if all(_is_num(v) for v in spec) and any(isinstance(v, float) for v in spec):
            return [float(v) for v in spec]  # one type per column
        return list(spec)
    if not isinstance(spec, dict):
        raise InputError(f"{where}: must be a list of values or a range table "
                         f"{{start, stop, step}} or {{start, stop, num}}, got {spec!r}")
    for key in spec:
        if key not in _RANGE_KEYS:
            raise InputError(f"{where}.{key}: unknown key; allowed: start, stop, and step or num")
    if "start" not in spec or "stop" not in spec or ("step" in spec) == ("num" in spec):
        raise InputError(f"{where}: a range needs start, stop, and one of step or num")
    for key, v in spec.items():
        if not _is_num(v) or not math.isfinite(v):
            raise InputError(f"{where}.{key}: must be a finite number, got {v!r}")
    start, stop = spec["start"], spec["stop"]
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or not 1 <= num <= MAX_ROWS:
            raise InputError(f"{where}.num: must be an integer in [1, {MAX_ROWS:,}], got {num!r}")
        if num == 1:
            return [float(start)]
        return [_clean(start + (stop - start) * k / (num - 1)) for k in range(num)]
    step = spec["step"]
    if step == 0 or (stop - start) / step < 0:
        raise InputError(f"{where}.step: must be non-zero and lead from start to stop, got {step!r}")
    n = (stop - start) / step
    if n > MAX_ROWS:
        raise InputError(f"{where}: {n:,.0f} values, more than {MAX_ROWS:,}")
    count = int(math.floor(n + 1e-9)) + 1
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + k * step for k in range(count)]
    return [_clean(start + k * step) for k in range(count)]


def sample_values(path: str, spec: Any, rng, count: int) -> list:
    """``count`` draws of a sampled axis from ``rng`` (a numpy Generator):
    ``{uniform = [lo, hi]}``, ``{normal = [mean, std]}``, ``{integers = [lo, hi]}``
    (both ends included) or ``{choice = [v, ...]}`` (equally likely)."""
    where = f"sample.axes.{path}"
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _DISTRIBUTIONS:
        raise InputError(f"{where}: must be one of {{uniform = [lo, hi]}}, {{normal = [mean, "
                         f"std]}}, {{integers = [lo, hi]}}, {{choice = [values]}}")
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise InputError(f"{where}.choice: must list at least one value")
        choices = axis_values(path, args)
        return [choices[int(i)] for i in rng.integers(0, len(choices), size=count)]
    if not (isinstance(args, list) and len(args) == 2
            and all(_is_num(a) and math.isfinite(a) for a in args)):
        raise InputError(f"{where}.{kind}: must be two finite numbers, got {args!r}")
    a, b = args
    if kind == "uniform":
        if not a <= b:
            raise InputError(f"{where}.uniform: needs lo <= hi, got {args!r}")
        return [float(x) for x in rng.uniform(a, b, size=count)]
    if kind == "normal":
        if not b >= 0:
            raise InputError(f"{where}.normal: the standard deviation must be >= 0, got {b!r}")
        return [float(x) for x in rng.normal(a, b, size=count)]
    if not (isinstance(a, int) and isinstance(b, int) and a <= b):
        raise InputError(f"{where}.integers: must be two integers lo <= hi, got {args!r}")
    return [int(x) for x in rng.integers(a, b, size=count, endpoint=True)]


def combine(axes: dict[str, list], how: str = "grid") -> list[tuple]:
    """Rows of axis values: the full grid (the first axis varies slowest, like nested
    loops in axis order) or the axes zipped (all of one length)."""
    lists = list(axes.values())
    if how == "grid":
        return list(itertools.product(*lists))
    if how == "zip":
        lengths = {len(v) for v in lists}
        if len(lengths) > 1:
            detail = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
            raise InputError(f"axes: combine = \"zip\" needs axes of one length, got {detail}")
        return list(zip(*lists))
    raise InputError(f"combine: must be \"grid\" or \"zip\", got {how!r}")


def _check_path(path: str, where: str) -> None:
    head, _, rest = path.partition(".")
    if head in _TOP_FIELDS and not rest:
        return
    if head in _TABLES and rest:
        return
    if head in _TABLES:
        raise InputError(f"{where}.{path}: name one field, dotted and quoted, e.g. "
                         f"\"{head}.{'chassis.mass_kg' if head == 'vehicle' else '...'}\" = [...]")
    allowed = ", ".join(_TOP_FIELDS + tuple(f"{t}.*" for t in _TABLES))
    raise InputError(f"{where}.{path}: not a sweepable scenario field; allowed: {allowed}")


def _doc(paths: Iterable[str], values: Iterable, base) -> dict:
    """The scenario-file document that sets ``paths`` to ``values`` over ``base``. A
    ``[sensors]`` or ``[driver]`` table of a scenario file replaces the whole table, so
    the base's other fields are carried into it."""
    doc: dict = {}
    for path, value in zip(paths, values):
        *tables, leaf = path.split(".")
        node = doc
        for t in tables:
            node = node.setdefault(t, {})
            if not isinstance(node, dict):
                raise InputError(f"axes.{path}: {t} is a value, not a table")
        node[leaf] = value
    for name, current in (("sensors", base.sensors), ("driver", base.driver)):
        if name in doc:
            doc[name] = {**dataclasses.asdict(current), **doc[name]}
    return doc


def _base(spec: dict, spec_dir: Path, name: str):

    base = spec.get("base", {})
    if isinstance(base, str):
        path = Path(base)
        sc = load_toml(path if path.is_absolute() else spec_dir / path)
    elif isinstance(base, dict):
        sc = from_dict(base, Scenario(name=name))
    else:
        raise InputError(f"base: must be a scenario file name or a table of scenario fields, "
                         f"got {base!r}")
    if sc.hil is not None:
        raise InputError("base.hil: a sweep runs without CAN; leave out the [hil] table")
    return sc


def expand(spec: dict, spec_dir: Path | str = ".", name: str = "sweep") -> Sweep:
    """Expand a spec document (what :func:`load_spec` reads) into validated rows.
    Raises :class:`InputError` naming the field for an unknown axis or a bad value,
    before anything runs."""
    import numpy as np


    check_table(spec, _SPEC_KEYS, "sweep")
    base = _base(spec, Path(spec_dir), name)
    axes_doc = check_table(spec.get("axes", {}), set(spec.get("axes", {})), "axes")
    axes = {}
    for path, v in axes_doc.items():
        _check_path(path, "axes")
        axes[path] = axis_values(path, v)
        if path == "controller":  # an FMU beside the spec, as in a scenario file
            axes[path] = [str(Path(spec_dir) / c) if isinstance(c, str) and c.lower()
                          .endswith(".fmu") and not Path(c).is_absolute() else c
                          for c in axes[path]]
        for value in dict.fromkeys(axes[path]):  # every value alone: the message names it
            try:
                from_dict(_doc([path], [value], base), base)
            except InputError as exc:
                raise InputError(f"axes.{path}: {exc}") from None
    how = spec.get("combine", "grid")
    if how == "grid" and math.prod(len(v) for v in axes.values()) > MAX_ROWS:
        raise InputError(f"axes: {math.prod(len(v) for v in axes.values()):,} rows, more "
                         f"than {MAX_ROWS:,}")
    rows = combine(axes, how) if axes else [()]
    paths = list(axes)
    if "sample" in spec:
        sample = check_table(spec["sample"], _SAMPLE_KEYS, "sample")
        if "count" not in sample or "seed" not in sample:
            raise InputError("sample: needs count and seed")
        count = Range(1, MAX_ROWS, integer=True).check("sample.count", sample["count"])
        seed = SEED.check("sample.seed", sample["seed"])
        s_axes = check_table(sample.get("axes", {}), set(sample.get("axes", {})), "sample.axes")
        if not s_axes:
            raise InputError("sample.axes: name at least one sampled field")
        rng = np.random.default_rng(seed)
        drawn = {}
        for path, v in s_axes.items():
            _check_path(path, "sample.axes")
            if path in axes:
                raise InputError(f"sample.axes.{path}: already an axis of [axes]")
            drawn[path] = sample_values(path, v, rng, count)
        if len(rows) * count > MAX_ROWS:
            raise InputError(f"sample.count: {len(rows) * count:,} rows, more than "
                             f"{MAX_ROWS:,}")
        draws = list(zip(*drawn.values()))
        # each deterministic row meets the same draws: controllers and speeds are
        # compared on the same sample of cars
        rows = [r + d for r in rows for d in draws]
        paths += list(drawn)
    scenarios = []
    for k, r in enumerate(rows):
        try:
            scenarios.append(from_dict(_doc(paths, r, base), base))
        except InputError as exc:
            where = ", ".join(f"{p} = {v!r}" for p, v in zip(paths, r))
            raise InputError(f"row {k} ({where}): {exc}") from None
    _check_runnable(scenarios)
    return Sweep(tuple(paths), tuple(rows), tuple(scenarios),
                 tuple(scenario_hash(sc) for sc in scenarios), spec)


def _check_runnable(scenarios) -> None:
    """What the scenario's own validation cannot see: the controllers are installed and
    every distinct car compiles (2 ms each)."""

    for name in sorted({sc.controller for sc in scenarios}):
        if not name.lower().endswith(".fmu"):
            make_controller(name)
        elif not Path(name).is_file():
            raise InputError(f"controller: FMU {name} does not exist")
    seen = set()
    for sc in scenarios:
        key = json.dumps(dataclasses.asdict(sc.vehicle), sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            build(sc.vehicle)


def load_spec(path: str | Path) -> Sweep:
    """Read and expand a sweep spec file (TOML). The base scenario file is found
    relative to the spec."""

    p = Path(path)
    return expand(read_toml(p, "spec"), p.parent, p.stem)


# ------------------------------------------------------------------ one run


def _scalar(v):
    """A summary value as a plain Python scalar (numpy's bools and numbers are not JSON)."""
    if isinstance(v, (str, type(None), bool, int, float)):
        return v
    import numpy as np

    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return str(v)


def flatten_summary(summary: dict) -> dict:
    """Summary keys as columns; a per-wheel dict ``{"fl": ..}`` becomes ``KEY_fl`` ..."""
    out = {}
    for k, v in summary.items():
        if isinstance(v, dict):
            for w, x in v.items():
                out[f"{k}_{w}"] = _scalar(x)
        else:
            out[k] = _scalar(v)
    return out


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def run_row(index: int, scenario, traces_path: str | None = None,
            rrd_path: str | None = None, raise_errors: bool = False) -> dict:
    """Run one row: ``{"index", "warnings", "error", "error_type", *summary}``. A run
    that raises (a divergence, a bad parameter found while running, a controller's own
    error) gives a row with its error instead (``raise_errors``: the exception is
    raised); failing to write a trace raises."""

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = run(scenario)
        except Exception as exc:  # any failure of this run is this row's result
            if raise_errors:
                raise
            return {"index": index, "warnings": _warnings_text(caught),
                    "error": _one_line(exc), "error_type": type(exc).__name__}
    row = {"index": index, **flatten_summary(res.summary),
           "warnings": _warnings_text(caught), "error": None, "error_type": None}
    if traces_path is not None:
        # lazy: pyarrow and rerun load only for --traces / --rrd
        from mjcoop.outputs.export import write_parquet

        write_parquet(res, traces_path)
    if rrd_path is not None:
        os.environ.setdefault("RUST_LOG", "off")
        # lazy: pyarrow and rerun load only for --traces / --rrd
        from mjcoop.outputs.rerun import save_rrd

        save_rrd(res, rrd_path)
    return row


def _warnings_text(caught) -> str | None:
    return "; ".join(" ".join(str(w.message).split()) for w in caught) or None


@contextlib.contextmanager
def _mujoco_quiet():
    """MuJoCo's warnings go to stderr and MUJOCO_LOG.TXT; the loop reports a divergence
    itself from MjData's warning counters (as the CLI does, mjcoop.cli)."""
    import mujoco

    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(old)


WARM_SCENARIO = {"speed_kmh": 30.0, "max_time_s": 0.5}
"""The short run that loads (or compiles) each controller's kernels in a new worker."""


def warm_worker(controllers: Iterable[str] = ("none",), ignore_sigint: bool = False) -> None:
    """A new worker process: quiet MuJoCo, load the kernels by one short run per
    built-in controller, so that no row pays the JIT. ``ignore_sigint``: Ctrl-C reaches
    the whole process group; the parent stops the sweep, the workers must not die
    half-way through a run."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if ignore_sigint:  # a pool's worker (a Dask worker's plugin runs off the main thread)
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # a forked worker has the command's handlers (SIGTERM raising Interrupted): the
        # parent ends its workers with SIGTERM, which must end them quietly, as it ends a
        # spawned one
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    import mujoco


    mujoco.set_mju_user_warning(lambda msg: None)
    for c in controllers:
        if c in ("none", "abs", "coop"):
            with contextlib.suppress(Exception), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                run(Scenario(controller=c, **WARM_SCENARIO))


try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # Dask is optional: only --scheduler / client= need it
    _WorkerPlugin = object


class WarmPlugin(_WorkerPlugin):
    """Dask worker plugin: :func:`warm_worker` on every worker, present and future."""

    def __init__(self, controllers: Iterable[str]):
        self.controllers = tuple(controllers)

    def setup(self, worker) -> None:
        warm_worker(self.controllers)


# ------------------------------------------------------------------ the engine


def default_workers() -> int:
    """Every core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def run_scenarios(scenarios, *, workers: int | None = None, client=None,
                  traces: list | None = None, rrds: list | None = None,
                  indices: list[int] | None = None, on_row: Callable[[dict], None] | None = None,
                  progress=None, raise_errors: bool = False, executor=None) -> list[dict]:
    """Run ``scenarios`` and return their rows (:func:`run_row`) sorted by index.

    ``client``: a ``dask.distributed.Client`` (the rows run on its workers); otherwise
    ``workers`` processes (default :func:`default_workers`; 1: in this process), or the
    processes of ``executor``, a ``concurrent.futures`` executor kept between calls whose
    initializer is :func:`warm_worker` (benchmarks/sweep_bench.py).
    ``traces`` / ``rrds``: per scenario a file to write (or None). ``indices``: the row
    numbers (default 0..n-1). ``on_row(row)`` is called in this process as each row
    finishes (in completion order). ``progress(done, total, label)`` as in
    :class:`mjcoop.cli.Progress`. ``raise_errors``: a run's exception ends the sweep
    (in this process only: :class:`~mjcoop.errors.SimulationDiverged` does not
    survive pickling) instead of becoming its row. On KeyboardInterrupt the pending runs are cancelled,
    the workers stopped, and the exception raised again: every row passed to ``on_row``
    before it is finished and whole."""
    n = len(scenarios)
    indices = list(range(n)) if indices is None else list(indices)
    traces = traces or [None] * n
    rrds = rrds or [None] * n
    jobs = [(indices[k], scenarios[k], traces[k] and str(traces[k]), rrds[k] and str(rrds[k]),
             raise_errors) for k in range(n)]
    rows: list[dict] = []
    controllers = sorted({sc.controller for sc in scenarios})

    def done(row):
        rows.append(row)
        if on_row is not None:
            on_row(row)
        if progress is not None:
            progress(len(rows), n, label)

    if client is not None:
        label = f"sweep on Dask ({len(client.scheduler_info().get('workers', {}))} workers)"
    else:
        if executor is not None and workers is None:  # (no public attribute tells it)
            workers = getattr(executor, "_max_workers", 2)
        workers = default_workers() if workers is None else workers
        label = f"sweep, {min(workers, max(n, 1))} worker{'s' if workers > 1 else ''}"
    serial = client is None and ((executor is None and (workers <= 1 or n <= 1)) or raise_errors)
    own = None
    try:
        if client is None and not serial and executor is None:
            # before the progress bar's first call: its thread would rule out the fork
            executor = own = make_pool(min(workers, n), controllers)
        if progress is not None:
            progress(0, n, label)
        if n == 0:
            return rows
        if client is not None:
            _run_dask(client, jobs, controllers, done)
        elif serial:
            with _mujoco_quiet():
                for job in jobs:
                    done(run_row(*job))
        else:
            _run_pool(min(workers, n), jobs, controllers, done, executor)
    finally:
        if own is not None:
            own.shutdown(wait=True)
    return sorted(rows, key=lambda r: r["index"])


def start_method() -> str:
    """``fork`` where it is safe: a Linux process with one Python thread that has not
    loaded rerun (its workers start at once, with everything imported and the kernels
    loaded, and a caller's script needs no ``__main__`` guard); ``spawn`` otherwise (a
    fresh interpreter per worker, as on a Dask worker). A fork copies another thread's
    locks, held or not (a progress bar's); rerun's native side runs threads Python does
    not count, whose state a forked worker writing a recording would inherit; macOS's
    system libraries are not fork-safe, which is why Python spawns there. pyarrow's
    thread pools (after ``--resume`` read the old rows) are native threads too; Arrow
    re-creates them in a forked child (its at-fork handlers), and a forked worker read and
    wrote Parquet. A forked worker keeps the parent's BLAS thread count (the command sets
    ``OPENBLAS_NUM_THREADS=1`` before numpy loads; a spawned worker sets it itself)."""
    import multiprocessing
    import sys
    import threading

    if (sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1
            and not any(m in sys.modules for m in ("rerun", "rerun_bindings"))):
        return "fork"
    return "spawn"


def _noop(i: int) -> int:
    return i


def make_pool(workers: int, controllers: Iterable[str] = ("none", "abs", "coop")):
    """A process pool of ``workers`` warm workers (:func:`warm_worker`), forked where
    :func:`start_method` says it is safe (0.5 s against 4-5 s to spawn two warm workers
    on the 2-core machine; on the fork path every worker exists when this returns, and
    one has finished its warm-up), else spawned as their first jobs arrive. An interrupt
    or a failure during the warm-up ends the workers before it is raised again."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    method = start_method()
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method),
                             initializer=warm_worker, initargs=(tuple(controllers), True))
    if method == "fork":
        # the first submit forks every worker before the pool's manager thread starts;
        # a later submit from a process with more threads (a progress bar's) forks none
        from concurrent.futures.process import BrokenProcessPool

        try:
            ex.submit(_noop, 0).result()
        except BaseException as exc:
            _end_pool(ex)
            if isinstance(exc, BrokenProcessPool):  # one line, not a trace
                raise InputError(_DIED) from None
            raise
    return ex


def _end_pool(ex) -> None:
    """End a pool's workers now, not after what they run (ProcessPoolExecutor has no
    public way to)."""
    procs = getattr(ex, "_processes", None) or {}
    for p in list(procs.values()):
        with contextlib.suppress(Exception):
            p.terminate()
    ex.shutdown(wait=True, cancel_futures=True)


_DIED = ("sweep: a worker process died (killed, or out of memory?); the finished rows are "
         "kept, --resume runs the others")


def _run_pool(workers: int, jobs, controllers, done, executor=None, job_fn=None) -> None:
    """The engine's pool: ``job_fn(*job)`` (default :func:`run_row`) for every job on
    ``workers`` processes (``executor``'s, or a new warm pool), a bounded window of them
    submitted at a time, ``done(result)`` called here as each finishes; an interrupt or a
    failure ends the workers at once."""
    job_fn = job_fn or run_row
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    ex = executor or make_pool(workers, controllers)
    try:
        # a bounded window of submitted runs: few pickled scenarios in flight, and an
        # interrupt has little to cancel
        todo = iter(jobs)
        pending = set()
        for job in itertools.islice(todo, 2 * workers):
            pending.add(ex.submit(job_fn, *job))
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                done(f.result())
                nxt = next(todo, None)
                if nxt is not None:
                    pending.add(ex.submit(job_fn, *nxt))
    except BaseException as exc:
        # an interrupt or a failed output: stop now, not after the running stops
        _end_pool(ex)
        if isinstance(exc, BrokenProcessPool):  # killed, out of memory: one line, not a trace
            raise InputError(_DIED) from None
        raise
    if executor is None:
        ex.shutdown(wait=True)


def result_job(index: int, scenario):
    """A job that returns the whole :class:`~mjcoop.sim.result.Result` (the procedures
    need the traces), or the pieces of a divergence, whose exception does not pickle."""
    try:
        return index, run(scenario)
    except SimulationDiverged as exc:
        return index, ("diverged", exc.time_s, exc.quantity, exc.value)


def run_results(scenarios, *, workers: int | None = None, executor=None,
                progress: Callable[[int, int], None] | None = None) -> list:
    """Run ``scenarios`` through the engine of :func:`run_scenarios` (its process pool,
    or ``executor``'s processes; one worker: in this process) and return their whole
    Results in the scenarios' order; a diverging run raises
    :class:`~mjcoop.errors.SimulationDiverged` here. ``progress(done, total)`` as runs
    finish."""
    n = len(scenarios)
    out: list = [None] * n
    count = [0]

    def done(pair):
        i, res = pair
        if isinstance(res, tuple):
            _, t, quantity, value = res
            raise SimulationDiverged(t, f"{quantity} (run {scenarios[i].name})", value)
        out[i] = res
        count[0] += 1
        if progress is not None:
            progress(count[0], n)

    if executor is None:
        workers = default_workers() if workers is None else max(1, int(workers))
    jobs = [(i, sc) for i, sc in enumerate(scenarios)]
    if n == 0:
        return out
    if executor is None and (workers <= 1 or n == 1):
        for job in jobs:
            done(result_job(*job))
    else:
        controllers = sorted({sc.controller for sc in scenarios})
        width = workers if executor is None else getattr(executor, "_max_workers", 2)
        _run_pool(min(width, n), jobs, controllers, done, executor, job_fn=result_job)
    return out


def _run_dask(client, jobs, controllers, done) -> None:
    from distributed import as_completed

    client.register_plugin(WarmPlugin(controllers), name="mjcoop-sweep-warm")
    futures = [client.submit(run_row, *job, pure=False, key=f"mjcoop-run-{job[0]}-{time.time_ns()}")
               for job in jobs]
    try:
        for f in as_completed(futures):
            done(f.result())
    except BaseException:
        client.cancel(futures)
        raise


# ------------------------------------------------------------------ the table


def _columns(rows: list[dict], axes: tuple[str, ...]) -> list[str]:
    first = ["index", "scenario_hash", *axes]
    seen = dict.fromkeys(first)
    for r in rows:
        for k in r:
            if k not in ("warnings", "error", "error_type"):
                seen.setdefault(k)
    return list(seen) + ["warnings", "error", "error_type"]


def to_arrow(rows: list[dict], axes: tuple[str, ...] = (), metadata: dict | None = None):
    """The rows (sorted by index) as a pyarrow Table, every column in every row (None
    where a row lacks it, e.g. the summary keys of a failed run)."""
    import pyarrow as pa

    rows = sorted(rows, key=lambda r: r["index"])
    cols = _columns(rows, axes)
    data = {c: [r.get(c) for r in rows] for c in cols}
    # text columns, also where no row has any (a sweep without failures)
    data.update({c: pa.array(data[c], type=pa.string())
                 for c in ("scenario_hash", "warnings", "error", "error_type")})
    table = pa.table(data)
    if metadata:
        table = table.replace_schema_metadata({k: str(v) for k, v in metadata.items()})
    return table


def _read_journal(path: Path) -> list[dict]:
    """The finished rows of an earlier (possibly killed) sweep; a last line cut off by
    the kill is left out."""
    rows = []
    try:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(row, dict) and "scenario_hash" in row:
                    rows.append(row)
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise InputError(f"--resume: cannot read {path}: {exc.strerror}") from None
    return rows


def _read_results(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pylist()
    except Exception as exc:  # pyarrow's errors for a file that is not Parquet
        raise InputError(f"--resume: cannot read {path}: {_one_line(exc)}") from None


def write_results(table, out: Path) -> list[Path]:
    """``results.parquet`` and ``results.csv`` in ``out``, each whole or not at all."""
    import pyarrow.parquet as pq


    paths = [out / RESULTS, out / RESULTS_CSV]
    with atomic_open(paths[0], "wb") as fh:
        pq.write_table(table, fh, compression="zstd")
    with atomic_open(paths[1], "w", newline="") as fh:
        # Python's shortest repr of every float: the CSV reads back to the same doubles
        table.to_pandas().to_csv(fh, index=False, float_format=None)
    return paths


def run_sweep(spec, *, workers: int | None = None, client=None, scheduler: str | None = None,
              out: str | Path | None = None, traces: bool = False, rrd: bool = False,
              resume: bool = False, progress=None, stats: dict | None = None):
    """Run a sweep and return its table as a pandas DataFrame, one row per run in spec
    order.

    ``spec``: a spec file, a spec document (dict) or an expanded :class:`Sweep`.
    ``client`` (a ``dask.distributed.Client``) or ``scheduler`` (``tcp://host:port``):
    run on Dask; else on ``workers`` processes (default: every core; 1: this process).
    ``out``: a directory for ``results.parquet``, ``results.csv`` and the journal
    ``rows.jsonl`` (created; required by ``traces``, ``rrd`` and ``resume``).
    ``traces``: each run's traces as ``traces/HASH.parquet``; ``rrd``: ``rrd/HASH.rrd``.
    ``resume``: rows whose scenario hash is already in ``out`` are not run again.
    ``stats`` (a dict) receives ``rows``, ``ran``, ``skipped``, ``failed``, ``wall_s``
    and ``files``.

    On Ctrl-C (KeyboardInterrupt) the finished rows are written before it is raised
    again."""
    sweep = spec if isinstance(spec, Sweep) else (
        expand(spec) if isinstance(spec, dict) else load_spec(spec))
    if (traces or rrd or resume) and out is None:
        raise InputError("--out: traces, rrd and resume need an output directory")
    need_table_libraries()
    own_client = None
    if scheduler is not None and client is None:
        client = own_client = connect(scheduler)
    stats = {} if stats is None else stats
    t0 = time.perf_counter()
    try:
        return _sweep(sweep, workers, client, Path(out) if out is not None else None,
                      traces, rrd, resume, progress, stats, t0)
    finally:
        if own_client is not None:
            own_client.close()


def need_table_libraries() -> None:
    import importlib.util

    for module in ("pyarrow", "pandas"):
        if importlib.util.find_spec(module) is None:
            raise InputError(f"sweep: needs {module}, which is not installed "
                             f"(pip install \"mjcoop[sweep]\")")


def connect(address: str):
    """A Dask client of the scheduler at ``address`` (``tcp://host:port``)."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler: needs dask.distributed, which is not installed "
                         "(pip install \"mjcoop[sweep]\")") from None
    if "://" not in address:
        raise InputError(f"--scheduler: must be an address such as tcp://10.0.0.5:8786, "
                         f"got {address!r}")
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler: no Dask scheduler answers at {address} "
                         f"({_one_line(exc)})") from None


def _sweep(sweep: Sweep, workers, client, out, traces, rrd, resume, progress, stats, t0):

    meta = {"mjcoop.version": package_version(),
            "mjcoop.sweep_spec": json.dumps(sweep.spec, sort_keys=True, default=str),
            "mjcoop.axes": json.dumps(list(sweep.axes))}
    old: dict[str, dict] = {}
    if out is not None:
        check_out_dir(out, "--out")
        if resume:
            for r in _read_results(out / RESULTS) + _read_journal(out / JOURNAL):
                old[r["scenario_hash"]] = r
    identity = []
    for k in range(len(sweep)):
        identity.append({"index": k, "scenario_hash": sweep.hashes[k],
                         **dict(zip(sweep.axes, sweep.values[k]))})
    kept = [{**old[ident["scenario_hash"]], **ident} for ident in identity
            if ident["scenario_hash"] in old]
    todo = [k for k in range(len(sweep)) if sweep.hashes[k] not in old]
    trace_paths = rrd_paths = None
    journal = None
    if out is not None:
        make_out_dir(out)
        if traces:
            d = make_out_dir(out / TRACES_DIR)
            trace_paths = [d / f"{sweep.hashes[k]}.parquet" for k in todo]
        if rrd:
            d = make_out_dir(out / RRD_DIR)
            rrd_paths = [d / f"{sweep.hashes[k]}.rrd" for k in todo]
        # the journal starts with the rows kept: the next --resume finds them there
        journal = open(out / JOURNAL, "w", encoding="utf-8")
        for r in kept:
            journal.write(json.dumps(r) + "\n")
        journal.flush()
    new: list[dict] = []

    def on_row(row):
        row = {**row, **identity[row["index"]]}
        new.append(row)
        if journal is not None:
            journal.write(json.dumps(row) + "\n")
            journal.flush()  # a killed sweep keeps it

    files: list[Path] = []
    try:
        run_scenarios([sweep.scenarios[k] for k in todo], workers=workers, client=client,
                      traces=trace_paths, rrds=rrd_paths, indices=todo, on_row=on_row,
                      progress=progress)
    finally:
        if journal is not None:
            journal.close()
        rows = kept + new
        table = to_arrow(rows, sweep.axes, meta)
        if out is not None and rows:  # also on an interrupt: every finished row
            files = write_results(table, out)
    failed = sum(1 for r in rows if r.get("error"))
    stats.update(rows=len(rows), ran=len(new), skipped=len(kept), failed=failed,
                 wall_s=time.perf_counter() - t0, files=[str(f) for f in files])
    return table.to_pandas()


def read_results(path: str | Path):
    """A sweep's ``results.parquet`` (or the directory holding it) as a DataFrame."""
    import pandas as pd

    p = Path(path)
    return pd.read_parquet(p / RESULTS if p.is_dir() else p)


# ------------------------------------------------------------------ plots

_UNITS = (("_kmh", "km/h"), ("_mps2", "m/s²"), ("_mps", "m/s"), ("_rad_s", "rad/s"),
          ("_deg_s", "deg/s"), ("_deg", "deg"), ("_rad", "rad"), ("_nm", "N m"),
          ("_npm", "N/m"), ("_nspm", "N s/m"), ("_kg", "kg"), ("_pa", "Pa"),
          ("_n", "N"), ("_g", "g"), ("_s", "s"), ("_m", "m"))
_DIMENSIONLESS = ("efficiency", "adhesion_utilisation", "slip", "mu")


def label(column: str) -> str:
    """An axis label with the unit its name carries (``speed_kmh`` -> ``speed_kmh
    [km/h]``; efficiency, slip, mu: ``[1]``)."""
    leaf = column.rsplit(".", 1)[-1]
    for suffix, unit in _UNITS:
        if leaf.endswith(suffix):
            return f"{column} [{unit}]"
    if any(word in leaf for word in _DIMENSIONLESS):
        return f"{column} [1]"
    return column


def _numeric(df, col) -> bool:
    import pandas as pd

    return col in df and pd.api.types.is_numeric_dtype(df[col]) \
        and not pd.api.types.is_bool_dtype(df[col])


def plot(df, key: str, path: str | Path, x: str | None = None, y: str | None = None,
         by: str | None = None, axes: Iterable[str] = ()) -> Path:
    """A PNG of summary column ``key``: a heatmap over ``x`` × ``y`` (the mean where
    several rows share a cell, e.g. over sampled seeds), or a line over ``x`` when there
    is no ``y``; one panel (heatmap) or line (plot) per value of ``by`` (default
    ``controller`` where it varies). ``x``/``y`` default to the numeric axes that vary,
    a ``road`` axis standing as its ``road_peak_mu_min``. Failed rows are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np


    if not _numeric(df, key):
        allowed = ", ".join(c for c in df.columns if _numeric(df, c) and c != "index")
        raise InputError(f"--plot: {key!r} is not a numeric column; allowed: {allowed}")
    cands = []
    for a in axes:
        col = "road_peak_mu_min" if a == "road" else a
        if _numeric(df, col) and df[col].nunique() > 1 and col not in cands:
            cands.append(col)
    x = x or (cands[0] if cands else None)
    if y is None and len(cands) > 1:
        y = next(c for c in cands if c != x)
    for name, col in (("--plot-x", x), ("--plot-y", y)):
        if col is not None and not _numeric(df, col):
            raise InputError(f"{name}: {col!r} is not a numeric column of the results")
    if x is None:
        raise InputError("--plot: no numeric axis varies; name one with --plot-x")
    if by is None and "controller" in df and df["controller"].nunique() > 1:
        by = "controller"
    ok = df[df["error"].isna()] if "error" in df else df
    groups = list(ok.groupby(by, sort=False)) if by else [(None, ok)]
    if y is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for g, d in groups:
            m = d.groupby(x)[key].mean()
            ax.plot(m.index, m.values, marker="o", label=str(g) if by else None)
        ax.set_xlabel(label(x))
        ax.set_ylabel(label(key))
        if by:
            ax.legend(title=by)
        ax.grid(True, alpha=0.3)
    else:
        fig, axs = plt.subplots(1, len(groups), figsize=(4.2 * len(groups) + 1.2, 4.0),
                                squeeze=False, sharey=True)
        vmin, vmax = ok[key].min(), ok[key].max()
        # every panel on the whole grid: a cell without a value (a car that did not stop
        # has no stopping time) stays blank, marked n/a
        xs, ys = np.sort(ok[x].unique()).astype(float), np.sort(ok[y].unique()).astype(float)
        im = None
        for ax, (g, d) in zip(axs[0], groups):
            grid = d.pivot_table(index=y, columns=x, values=key, aggfunc="mean")
            cells = grid.reindex(index=ys, columns=xs).to_numpy(float)
            im = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(cells),
                               vmin=vmin, vmax=vmax, cmap="viridis", shading="flat")
            for (i, j), v in np.ndenumerate(cells):
                ax.text(xs[j], ys[i], f"{v:.3g}" if np.isfinite(v) else "n/a", ha="center",
                        va="center", fontsize=7,
                        color="w" if np.isfinite(v) and v < (vmin + vmax) / 2 else "k")
            ax.set_xlabel(label(x))
            ax.set_title(f"{by} = {g}" if by else "")
        axs[0][0].set_ylabel(label(y))
        fig.colorbar(im, ax=axs[0].tolist(), label=label(key))
    fig.suptitle(f"{key} over {x}" + (f" x {y}" if y else ""))
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _edges(c):
    """Cell edges around sorted centres (half-way between neighbours)."""
    import numpy as np

    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = (c[1:] + c[:-1]) / 2
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


# ------------------------------------------------------------------ the command
