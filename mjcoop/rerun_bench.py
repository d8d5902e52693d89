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
    return {"rrd_overhead": statistics.median(ratios), "rrd_save_s": statistics.median(saves),
            "run_wall_s": statistics.median(walls)}
