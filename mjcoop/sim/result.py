"""The result of a run: full time traces as arrays, plus a summary.

Outputs (CSV, JSON, rerun, plots, pytest) read a :class:`Result`; they never reach back
into the loop. Traces are recorded at every physics step into preallocated arrays.

Trace names carry their unit. Per-wheel traces have shape ``(n, 4)`` in the order
``WHEELS = ("fl", "fr", "rl", "rr")``; scalar traces have shape ``(n,)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjcoop.channels import CHANNELS, WHEELS

# name -> (unit, per_wheel, description), from the one channel table (mjcoop.channels)
PLANT_CHANNELS: dict[str, tuple[str, bool, str]] = {
    c.name: (c.unit, c.per_wheel, c.description) for c in CHANNELS}


@dataclass
class Result:
    """What a run returns.

    Attributes
    ----------
    scenario : the :class:`mjcoop.inputs.scenario.Scenario` that was run.
    traces : plant traces, see ``PLANT_CHANNELS``.
    controller_traces : the controller's own signals (e.g. ``mu_est``, ``t_limit_nm``,
        ``abs_phase``), sampled at every physics step (zero-order hold of the
        controller's outputs); shapes as for ``traces``.
    units : unit of every trace, plant and controller.
    summary : the scored figures (the ``mjcoop brake --json`` object).
    road_patches : the road as a list of ``{"start_m", "end_m", "side", "surface",
        "peak_mu"}`` (side is ``"both"``, ``"left"`` or ``"right"``).
    controller_period_s : the period the controller ran at (None: not known, a Result
        made by hand).
    """

    scenario: Any
    traces: dict[str, np.ndarray]
    controller_traces: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    road_patches: list[dict[str, Any]] = field(default_factory=list)
    controller_period_s: float | None = None

    @property
    def time_s(self) -> np.ndarray:
        return self.traces["time_s"]

    def all_traces(self) -> dict[str, np.ndarray]:
        out = dict(self.traces)
        for k, v in self.controller_traces.items():
            out[f"controller_{k}"] = v
        return out


__all__ = ["Result", "PLANT_CHANNELS", "WHEELS"]
