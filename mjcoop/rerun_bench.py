"""Cost of writing a run to a rerun recording, measured against the run itself."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from .loop import run


def rrd_overhead(scenario, repeats: int = 5) -> dict:
    """Median over ``repeats`` of (time to save the .rrd) / (wall time of the run)."""
    from . import rerun_log

    ratios, saves, walls = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = run(scenario)
            wall = time.perf_counter() - t0
            t1 = time.perf_counter()
            rerun_log.save_rrd(res, path)
            save = time.perf_counter() - t1
            ratios.append(save / wall)
            saves.append(save)
            walls.append(wall)
        cli = _cli_overhead(scenario, Path(tmp), repeats=max(3, repeats // 2))
    return {"rrd_overhead": statistics.median(ratios), "rrd_save_s": statistics.median(saves),
            "run_wall_s": statistics.median(walls), **cli}


def _cli_overhead(scenario, tmp: Path, repeats: int) -> dict:
    """The same as a user sees it: ``mjcoop brake`` with and without ``--rrd``, whole
    processes, alternated."""
    import subprocess
    import sys

    base = [sys.executable, "-m", "mjcoop.cli", "brake", "--speed", f"{scenario.speed_kmh:g}",
            "--road", scenario.road.patches[0].left.name, "--controller", scenario.controller,
            "--json"]
    plain, with_rrd = [], []
    for i in range(repeats):
        for argv, bucket in ((base, plain), (base + ["--rrd", str(tmp / f"cli{i}.rrd")], with_rrd)):
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, timeout=300)
            bucket.append(time.perf_counter() - t0)
    a, b = statistics.median(plain), statistics.median(with_rrd)
    return {"cli_wall_s": a, "cli_rrd_wall_s": b, "cli_rrd_overhead": b / a - 1.0}
