"""Cost of writing a run to a rerun recording, measured against the same run without.

Three figures, each a median over interleaved repetitions in one process (or, for the
command line, one benchmark call):

* ``rrd_overhead``: ``run(sc, RunOptions(rrd=...))`` against ``run(sc)``, the writer
  process already started (as after a first run): what ``--rrd`` adds to a run;
* ``rrd_save_after_overhead``: :func:`mjcoop.rerun_log.save_rrd` of a finished result in
  this process, against the run: the after-the-fact path, for comparison;
* ``cli_rrd_overhead``: ``mjcoop brake --rrd`` against ``mjcoop brake``, whole processes.

Each repetition writes a new file (overwriting one costs the file system a few ms).
"""

from __future__ import annotations

import statistics
import tempfile
import time
import warnings
from pathlib import Path

from .loop import RunOptions, run


def _quartiles(xs: list[float]) -> tuple[float, float]:
    q = statistics.quantiles(xs, n=4) if len(xs) >= 2 else [xs[0]] * 3
    return q[0], q[2]


def rrd_overhead(scenario, repeats: int = 10) -> dict:
    from . import rerun_log, rrd_stream

    rrd_stream.prestart()
    streamed, plain, after, ratios, after_ratios = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        run(scenario, RunOptions(rrd=d / "warm.rrd"))  # writer started and warm
        for i in range(repeats):
            pair = {}
            order = ("plain", "rrd") if i % 2 == 0 else ("rrd", "plain")
            for kind in order:  # alternate, so drift of the machine's speed cancels
                rrd_stream.sync()  # the writer idle: nothing of one run spills into the next
                with warnings.catch_warnings():
                    # a fallback would time the in-process path under the streamed name
                    warnings.simplefilter("error", rrd_stream.RrdFallbackWarning)
                    t0 = time.perf_counter()
                    res = run(scenario,
                              RunOptions(rrd=d / f"run{i}.rrd") if kind == "rrd" else None)
                    pair[kind] = time.perf_counter() - t0
                if kind == "plain":
                    t1 = time.perf_counter()
                    rerun_log.save_rrd(res, d / f"after{i}.rrd")
                    after.append(time.perf_counter() - t1)
            plain.append(pair["plain"])
            streamed.append(pair["rrd"])
            ratios.append(pair["rrd"] / pair["plain"] - 1.0)
            after_ratios.append(after[-1] / pair["plain"])
        cli = _cli_overhead(scenario, d, repeats=max(3, repeats // 5))
    q1, q3 = _quartiles(ratios)
    return {
        "rrd_overhead": statistics.median(ratios),
        "rrd_overhead_of_minima": min(streamed) / min(plain) - 1.0,
        "rrd_overhead_iqr": [q1, q3],
        "rrd_pairs": repeats,
        "rrd_run_plain_s": statistics.median(plain),
        "rrd_run_streamed_s": statistics.median(streamed),
        "rrd_save_after_s": statistics.median(after),
        "rrd_save_after_overhead": statistics.median(after_ratios),
        **cli,
    }


def _cli_overhead(scenario, tmp: Path, repeats: int) -> dict:
    """The same as a user sees it: ``mjcoop brake`` with and without ``--rrd``, whole
    processes, alternated."""
    import subprocess
    import sys

    base = [sys.executable, "-m", "mjcoop.cli", "brake", "--speed", f"{scenario.speed_kmh:g}",
            "--road", scenario.road.patches[0].left.name, "--controller", scenario.controller,
            "--json"]
    plain, with_rrd, ratios = [], [], []
    for i in range(repeats):
        pair = {}
        order = ((base, "plain"), (base + ["--rrd", str(tmp / f"cli{i}.rrd")], "rrd"))
        for argv, kind in order if i % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, timeout=300)
            pair[kind] = time.perf_counter() - t0
        plain.append(pair["plain"])
        with_rrd.append(pair["rrd"])
        ratios.append(pair["rrd"] / pair["plain"] - 1.0)
    return {"cli_wall_s": statistics.median(plain), "cli_rrd_wall_s": statistics.median(with_rrd),
            "cli_rrd_overhead": statistics.median(ratios)}
