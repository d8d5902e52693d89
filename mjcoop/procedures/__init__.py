"""Standard brake test procedures (``mjcoop procedure``): UN R13-H Annex 6, ISO 21994,
ISO 14512, ISO 7975.

Each is a :class:`~mjcoop.procedures.base.Procedure` (data: its manoeuvres, the quantities
measured, thresholds and clauses); :func:`run_procedure` runs its manoeuvres in parallel and
scores them. docs/procedures.md describes them."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from mjcoop.procedures import iso7975, iso14512, iso21994, r13h
from mjcoop.procedures.base import Manoeuvre, Procedure, Requirement
from mjcoop.procedures.pool import run_many


def registry() -> dict[str, Procedure]:
    """name -> procedure, in the order ``--list`` shows them."""
    return {p.name: p for p in (r13h.PROCEDURE, iso21994.PROCEDURE, iso14512.PROCEDURE,
                                iso7975.PROCEDURE)}


@dataclass
class ProcedureResult:
    procedure: Procedure
    controller: str
    requirements: list[Requirement]
    extra: dict
    done: dict = field(repr=False)
    """name -> (Manoeuvre, Result)."""
    wall_time_s: float = 0.0

    @property
    def passed(self) -> bool:
        return all(r.passed is not False for r in self.requirements)

    @property
    def failed(self) -> list[Requirement]:
        return [r for r in self.requirements if r.passed is False]

    def to_dict(self) -> dict:
        p = self.procedure
        return {"procedure": p.name, "title": p.title, "standard": p.standard,
                "controller": self.controller, "passed": self.passed,
                "failed": [r.id for r in self.failed],
                "requirements": [r.to_dict() for r in self.requirements],
                "figures": self.extra,
                "manoeuvres": [{"name": m.name, "purpose": m.purpose,
                                "outcome": r.summary.get("outcome"),
                                "stopping_distance_m": r.summary.get("stopping_distance_m")}
                               for m, r in self.done.values()],
                "runs": len(self.done), "wall_time_s": self.wall_time_s}


def run_procedure(proc: Procedure, base, controller: str, workers: int | None = None,
                  progress=None, pool=None) -> ProcedureResult:
    """Plan, run (in parallel, stage by stage) and score ``proc`` for the car of scenario
    ``base`` and ``controller``. ``progress(done, total, label)`` as runs finish;
    ``pool``: a :func:`mjcoop.procedures.pool.worker_pool` to run them in."""
    t0 = time.perf_counter()
    done: dict[str, tuple[Manoeuvre, object]] = {}
    for stage in range(proc.n_stages):
        mans = proc.plan(stage, done, base, controller)
        if not mans:
            continue
        label = f"{proc.name} {controller} stage {stage + 1}/{proc.n_stages}"

        def tick(k, n, label=label):
            if progress:
                progress(k, n, label)

        results = run_many([m.scenario for m in mans], workers, tick, pool=pool)
        for m, r in zip(mans, results):
            if m.name in done:
                raise AssertionError(f"duplicate manoeuvre {m.name}")
            done[m.name] = (m, r)
    reqs, extra = proc.evaluate(done, base, controller)
    return ProcedureResult(proc, controller, reqs, extra, done, time.perf_counter() - t0)


__all__ = ["Manoeuvre", "Procedure", "ProcedureResult", "Requirement", "registry",
           "run_procedure"]
