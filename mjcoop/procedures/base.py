"""The data model of a test procedure: manoeuvres to run, requirements to score.

A :class:`Procedure` is data plus two functions: :meth:`Procedure.plan` says which
independent runs it needs (a list of :class:`Manoeuvre`, each a scenario), and
:meth:`Procedure.evaluate` turns their results into :class:`Requirement` rows (quantity,
clause, threshold, measured value, pass/fail). The evaluation itself is done by the
array functions of :mod:`mjcoop.procedures.measures`, which know nothing of the loop, so
that they can be checked on synthetic traces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

CHECKS = (">=", "<=", "==", "info")


@dataclass(frozen=True)
class Requirement:
    """One row of a procedure's report.

    ``check``: ``>=`` / ``<=`` (measured against ``threshold``), ``==`` (a yes/no
    condition: ``measured`` and ``threshold`` are booleans), or ``info`` (a quantity the
    standard asks to be measured and reported but gives no limit for: neither passes nor
    fails). ``passed`` is None for ``info`` and for a requirement that could not be
    measured (``measured`` None: then it fails, with the reason in ``note``)."""

    id: str
    clause: str
    text: str
    check: str
    threshold: Any
    measured: Any
    unit: str = ""
    note: str = ""
    manoeuvre: str = ""

    def __post_init__(self):
        if self.check not in CHECKS:
            raise ValueError(f"check: {self.check!r} not in {CHECKS}")

    @property
    def passed(self) -> bool | None:
        if self.check == "info":
            return None
        m = self.measured
        if m is None or (isinstance(m, float) and not math.isfinite(m)):
            return False
        if self.check == "==":
            return bool(m) == bool(self.threshold)
        if self.check == ">=":
            return m >= self.threshold
        return m <= self.threshold

    @property
    def status(self) -> str:
        p = self.passed
        return "INFO" if p is None else ("PASS" if p else "FAIL")

    def to_dict(self) -> dict:
        return {"id": self.id, "clause": self.clause, "text": self.text, "check": self.check,
                "threshold": self.threshold, "measured": self.measured, "unit": self.unit,
                "status": self.status, "passed": self.passed, "note": self.note,
                "manoeuvre": self.manoeuvre}


@dataclass(frozen=True)
class Manoeuvre:
    """One independent run of a procedure: a name (unique in the procedure), the scenario
    and what it is for."""

    name: str
    scenario: Any
    purpose: str = ""
    group: str = ""
    """Manoeuvres of one group are plotted together."""
    meta: dict = field(default_factory=dict)
    """What the evaluation needs to know of the run beyond its scenario (e.g. the rig's
    braked axle)."""


class Procedure:
    """A standard's procedure. Subclasses set the class attributes and implement
    :meth:`plan` and :meth:`evaluate` (and may add :meth:`figures`)."""

    name: str = ""
    title: str = ""
    standard: str = ""

    n_stages: int = 1
    """Stages run one after the other; the runs of one stage are independent of each
    other (run in parallel), and a later stage may be planned from the earlier results
    (the k rig's fine pressure steps from its coarse ones)."""

    def plan(self, stage: int, done: dict, base, controller: str) -> list[Manoeuvre]:
        """The manoeuvres of ``stage`` (0 .. n_stages - 1) for the car of scenario ``base``
        and ``controller``; ``done``: name -> (Manoeuvre, Result) of the earlier stages."""
        raise NotImplementedError  # pragma: no cover

    def evaluate(self, done: dict, base, controller: str) -> tuple[list[Requirement], dict]:
        """(requirements, extra figures for the JSON) from ``done``: name ->
        (Manoeuvre, Result)."""
        raise NotImplementedError  # pragma: no cover

    def figures(self, done: dict, reqs: list[Requirement], extra: dict, out_dir) -> list:
        """Write the procedure's PNGs into ``out_dir``; return their paths."""
        return []
