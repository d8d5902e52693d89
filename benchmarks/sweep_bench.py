"""Sweep throughput (issue 15): stops from 100 km/h on mu = 0.5 per minute, per controller,
in this process, on process pools of 1 and 2 workers and on a Dask LocalCluster.

Through the sweep engine (mjcoop.sweep.run_scenarios), on warm process pools and a Dask
LocalCluster of 2 worker processes on loopback.

Pools and cluster are started and warmed once, before the timing: the figures are the
steady rate of a long sweep; the start-up is timed on its own.
Every figure is the median of ``--rounds`` rounds interleaved across backends and
controllers (each round ``--stops`` stops), with the load average (1 min) read before each
round beside it: the machine is shared.

    PYTHONPATH=. python benchmarks/sweep_bench.py [--rounds 5] [--stops 8] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

from mjcoop.inputs.scenario import Scenario
from mjcoop.sweep import make_pool, run_scenarios, warm_worker

CONTROLLERS = ("none", "abs", "coop")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stops", type=int, default=8, help="stops per round and backend")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "disable")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

    scen = {c: Scenario(speed_kmh=100.0, road="mu=0.5", controller=c, name="bench")
            for c in CONTROLLERS}
    startup = {}
    warm_worker(CONTROLLERS)
    t0 = time.perf_counter()
    pools = {1: make_pool(1), 2: make_pool(2)}
    for w, ex in pools.items():  # start and warm every worker
        run_scenarios([scen["none"]] * (2 * w), executor=ex, workers=w)
    startup["pools_1_and_2_s"] = time.perf_counter() - t0
    backends = {"this process": dict(workers=1),
                "pool, 1 worker": dict(executor=pools[1], workers=1),
                "pool, 2 workers": dict(executor=pools[2], workers=2)}
    cluster = client = None
    if not args.no_dask:
        from distributed import Client, LocalCluster

        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
        run_scenarios([scen["none"]] * 4, client=client)
        startup["dask_localcluster_2_s"] = time.perf_counter() - t0
        backends["Dask LocalCluster, 2 workers"] = dict(client=client)
    # what a task costs with no simulation in it: the backend's own overhead per run,
    # measurable where the runs' times drown in the machine's noise
    empty = {"pool, 2 workers": [], "Dask LocalCluster, 2 workers": []}
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        list(pools[2].map(abs, range(200)))
        empty["pool, 2 workers"].append((time.perf_counter() - t0) / 200 * 1e3)
        if client is not None:
            t0 = time.perf_counter()
            client.gather(client.map(abs, range(200), pure=False))
            empty["Dask LocalCluster, 2 workers"].append((time.perf_counter() - t0) / 200 * 1e3)
    raw = {b: {c: [] for c in CONTROLLERS} for b in backends}
    loads = {b: {c: [] for c in CONTROLLERS} for b in backends}
    load0 = os.getloadavg()
    names = list(backends)
    try:
        for r in range(args.rounds):
            k = r % len(names)
            for b in names[k:] + names[:k]:  # each backend first in turn
                for c in CONTROLLERS:
                    loads[b][c].append(os.getloadavg()[0])
                    t0 = time.perf_counter()
                    rows = run_scenarios([scen[c]] * args.stops, **backends[b])
                    wall = time.perf_counter() - t0
                    assert not any(row["error"] for row in rows), rows
                    raw[b][c].append(args.stops / wall * 60.0)
                    print(f"round {r + 1}/{args.rounds} {b:30s} {c:5s} "
                          f"{raw[b][c][-1]:6.0f} stops/min (load {loads[b][c][-1]:.2f})",
                          file=sys.stderr, flush=True)
    finally:
        for ex in pools.values():
            ex.shutdown()
        if client is not None:
            client.close()
            cluster.close()
    res = {"machine": f"{platform.machine()} {os.cpu_count()} CPUs, Python "
                      f"{platform.python_version()}",
           "rounds": args.rounds, "stops_per_round": args.stops, "startup_s": startup,
           "load_average_before": load0, "load_average_after": os.getloadavg(),
           "stops_per_min": {b: {c: {"median": statistics.median(v), "min": min(v),
                                     "max": max(v),
                                     "load_1min_median": statistics.median(loads[b][c])}
                                 for c, v in per.items()} for b, per in raw.items()}}
    per = res["stops_per_min"]
    res["empty_task_ms"] = {b: statistics.median(v) for b, v in empty.items() if v}
    res["scaling_1_to_2"] = {c: per["pool, 2 workers"][c]["median"]
                             / per["pool, 1 worker"][c]["median"] for c in CONTROLLERS}
    if "Dask LocalCluster, 2 workers" in per:
        res["dask_overhead_ms_per_run"] = {
            c: (60.0 / per["Dask LocalCluster, 2 workers"][c]["median"]
                - 60.0 / per["pool, 2 workers"][c]["median"]) * 2 * 1e3 for c in CONTROLLERS}
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"{res['machine']}; load average {' '.join(f'{x:.2f}' for x in load0)} before, "
          f"{' '.join(f'{x:.2f}' for x in res['load_average_after'])} after; medians of "
          f"{args.rounds} rounds of {args.stops} stops (min..max; 1-min load average "
          f"before the rounds, median)\n")
    print("| backend | " + " | ".join(CONTROLLERS) + " |")
    print("|---|" + "---|" * len(CONTROLLERS))
    for b, pc in per.items():
        cells = [f"{v['median']:.0f} ({v['min']:.0f}..{v['max']:.0f}; load "
                 f"{v['load_1min_median']:.1f})" for v in pc.values()]
        print(f"| {b} | " + " | ".join(cells) + " |")
    print("\nscaling 1 -> 2 workers: " + ", ".join(f"{c} {x:.2f}x"
                                                   for c, x in res["scaling_1_to_2"].items()))
    if "dask_overhead_ms_per_run" in res:
        print("Dask overhead per run against the 2-worker pool (worker time): "
              + ", ".join(f"{c} {x:+.0f} ms" for c, x in res["dask_overhead_ms_per_run"].items()))
    print("an empty task, wall per task over 200 (2 workers): " + ", ".join(
        f"{b} {x:.2f} ms" for b, x in res["empty_task_ms"].items()))
    print("start-up: " + ", ".join(f"{k} {v:.1f} s" for k, v in startup.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
