"""Cost of writing a run to a rerun recording, as a user pays it.

* ``rrd_cost``: :func:`mjcoop.outputs.rerun.save_rrd` of a finished :class:`Result` against
  the ``run()`` that made it, one pair after the other, median over the pairs (so drift
  of a shared machine's speed cancels within each pair);
* ``cli_rrd_overhead``: ``mjcoop brake --rrd`` against ``mjcoop brake``, whole processes,
  alternated.

Each repetition writes a new file (overwriting one costs the file system a few ms).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mjcoop.sim.loop import run


def _quartiles(xs: list[float]) -> tuple[float, float]:
    q = statistics.quantiles(xs, n=4) if len(xs) >= 2 else [xs[0]] * 3
    return q[0], q[2]


def _cli_repeats(repeats: int) -> int:
    return max(3, repeats // 5)


def rrd_units(repeats: int) -> int:
    """How many times :func:`rrd_cost` calls its ``progress``."""
    return 1 + repeats + _cli_repeats(repeats)


def rrd_cost(scenario, repeats: int = 10, progress=None) -> dict:
    """``progress(label)``, if given, is called as each measurement starts."""
    # lazy: rerun loads only when its cost is measured
    from mjcoop.outputs import rerun as rerun_log

    def step(label):
        if progress is not None:
            progress(label)

    runs, saves, ratios = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        step("rrd warm-up")
        rerun_log.save_rrd(run(scenario), d / "warm.rrd")  # imports and first-use costs
        for i in range(repeats):
            step(f"rrd pair {i + 1}/{repeats}")
            t0 = time.perf_counter()
            res = run(scenario)
            t1 = time.perf_counter()
            rerun_log.save_rrd(res, d / f"run{i}.rrd")
            t2 = time.perf_counter()
            runs.append(t1 - t0)
            saves.append(t2 - t1)
            ratios.append((t2 - t1) / (t1 - t0))
        cli = _cli_overhead(scenario, d, repeats=_cli_repeats(repeats), step=step)
    q1, q3 = _quartiles(ratios)
    return {
        "rrd_cost": statistics.median(ratios),
        "rrd_cost_iqr": [q1, q3],
        "rrd_pairs": repeats,
        "rrd_run_s": statistics.median(runs),
        "rrd_save_s": statistics.median(saves),
        **cli,
    }


def _cli_overhead(scenario, tmp: Path, repeats: int, step=lambda label: None) -> dict:
    """The same as a user sees it: ``mjcoop brake`` with and without ``--rrd``, whole
    processes, alternated."""
    base = [sys.executable, "-m", "mjcoop.cli", "brake", "--speed", f"{scenario.speed_kmh:g}",
            "--road", scenario.road.patches[0].left.name, "--controller", scenario.controller,
            "--json"]
    plain, with_rrd, ratios = [], [], []
    for i in range(repeats):
        step(f"mjcoop brake pair {i + 1}/{repeats}")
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
