"""A procedure's independent manoeuvres run in parallel: :func:`run_many`, through the
sweep engine, and the :func:`worker_pool` a procedure keeps for all its stages.

:func:`run_many` uses :func:`mjcoop.sweep.run_results` (its pool machinery, with jobs that
return whole Results); the pool is forked when the process has one thread, so that the
workers start at once.

Each run is a deterministic function of its scenario (the sensor noise has its own
seed), so the results do not depend on the number of workers or on which worker ran
what; they come back in the order of the scenarios.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence

from mjcoop.sim.result import Result
from mjcoop.sweep import default_workers, make_pool, run_results


@contextlib.contextmanager
def worker_pool(workers: int | None = None):
    """A pool of ``workers`` processes (default: the cores) for several
    :func:`run_many` calls, started at once: enter it before any thread starts (a
    progress bar's), so that the workers are forked from a one-thread process
    (:func:`mjcoop.sweep.make_pool`, without its warm-up runs). Yields None for one worker
    (the runs then go in this process)."""
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers <= 1:
        yield None
        return
    with make_pool(workers, controllers=()) as pool:
        try:
            yield pool
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def run_many(scenarios: Sequence, workers: int | None = None,
             progress: Callable[[int, int], None] | None = None, pool=None) -> list[Result]:
    """Run every scenario headless and return the results in the same order, through the
    sweep engine (:func:`mjcoop.sweep.run_results`). ``workers``: processes to use
    (default: the cores); 1 runs them here, one after the other. ``pool``: a
    :func:`worker_pool` to use instead of a new one. ``progress(done, total)`` is called
    as runs finish."""
    n = len(scenarios)
    if pool is None:
        workers = default_workers() if workers is None else max(1, int(workers))
        if min(workers, n) > 1:
            with worker_pool(min(workers, n)) as own:
                return run_results(scenarios, executor=own, progress=progress)
        return run_results(scenarios, workers=1, progress=progress)
    return run_results(scenarios, executor=pool, progress=progress)
