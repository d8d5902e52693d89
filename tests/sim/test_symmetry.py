"""Symmetric in, symmetric out (issue 10, item 5; issue 11, item 2).

On a uniform road with the steering held straight nothing distinguishes left from right,
so every shipped controller must bring the car to standstill as it started: within 0.5 deg
of yaw and 0.2 m of lateral offset (the issue's thresholds), from 200 km/h on ice and from
100 km/h on every surface. The car is judged on the plant's own traces (chassis yaw and
world position), over the whole run, and its standstill on the planar speed from the
world positions, not on the loop's stop rule.

On main the ABS on ice turned the car 44 deg and 61 m sideways: the rear axle ran at 5-10 %
slip against the front's 0-5 %, and a tyre that deep in slip has little cornering
stiffness, so the car oversteered and its yaw diverged from round-off (docs/abs.md 4.1).

The yaw-moment build-up delay (GMA) of the ABS is checked against its documented limit on
a split-mu road: the pressure of the high-mu front wheel, read from the plant's calipers,
builds no faster than ``gma_free_pa + gma_rate_pa_s * t``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.abs import AbsController, AbsParams
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.loop import RunOptions, run
from mjcoop.table import SURFACES

MAX_YAW_DEG = 0.5
MAX_LATERAL_M = 0.2
STANDSTILL_MPS = 0.3
"""Planar speed of the last recorded instant: three times the scenario's default stop
speed (0.36 km/h = 0.1 m/s), for the lag of a difference quotient over the last
milliseconds of the deceleration; a car still sliding (sideways or not) fails it."""
CONTROLLERS = ("none", "abs", "coop")
CASES = [(road, 100.0) for road in SURFACES] + [("ice", 200.0)]

_RUNS: dict[tuple[str, str, float], object] = {}


def _run(controller: str, road: str, speed_kmh: float):
    """Full braking (the default 1.5 g demand), straight steering; each cell runs once per
    session. max_time_s leaves room beyond the ~80 s an ice stop from 200 km/h takes."""
    key = (controller, road, speed_kmh)
    if key not in _RUNS:
        _RUNS[key] = run(Scenario(speed_kmh=speed_kmh, road=road, controller=controller,
                                  max_time_s=200.0))
    return _RUNS[key]


def _planar_speed_end(tr) -> float:
    """|v_xy| of the chassis at the end, from its world positions 1 ms apart."""
    t, x, y = tr["time_s"], tr["x_m"], tr["y_m"]
    i = len(t) - 1
    j = i - 1
    while j > 0 and t[i] - t[j] < 0.001 - 1e-9:
        j -= 1
    return float(math.hypot(x[i] - x[j], y[i] - y[j]) / (t[i] - t[j]))


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("road,speed_kmh", CASES)
def test_straight_stop_stays_straight(controller, road, speed_kmh):
    tr = _run(controller, road, speed_kmh).traces
    assert _planar_speed_end(tr) < STANDSTILL_MPS
    yaw_deg = np.degrees(np.abs(tr["yaw_rad"]))
    assert yaw_deg.max() <= MAX_YAW_DEG, f"yaw reached {yaw_deg.max():.3g} deg"
    lateral = np.abs(tr["y_m"] - tr["y_m"][0])
    assert lateral.max() <= MAX_LATERAL_M, f"lateral offset reached {lateral.max():.3g} m"


# --------------------------------------------------------------------------- GMA
def _split_run(gma: bool):
    road = Road((Patch(-math.inf, surface("dry_asphalt"), surface("mu=0.25")),))
    sc = Scenario(speed_kmh=50.0, road=road, controller="abs", max_time_s=1.5)
    # the heading hold (docs/abs.md 4.6: the steering is held straight here) caps the
    # high-mu front wheel too; off, so that GMA is measured alone
    ctrl = AbsController(AbsParams(gma=gma, yaw_control=False))
    return run(sc, RunOptions(controller=ctrl)), ctrl.params


def _excess_over_gma_limit(res, prm) -> float:
    """Largest amount (Pa) by which the high-mu front wheel's caliper pressure (plant)
    rises above the GMA line after the low-mu front wheel's first dump:
    ``p_hi(t) - p_hi(t0) <= max(0, p_lo(t) - p_lo(t0)) + gma_free_pa + gma_rate_pa_s (t - t0)``
    (the difference may widen by the low wheel's dumps, and the high wheel may follow the
    low wheel up, but may itself build only at the GMA rate). The allowance adds one ECU
    period of build at full rate plus the valve delay (the ECU judges every 5 ms, the
    valve follows 3 ms late)."""
    tr = res.traces
    t = tr["time_s"]
    p = tr["caliper_pressure_pa"]
    phase = res.controller_traces["abs_phase"]
    first = int(np.argmax(phase[:, 1] == 3))  # fr is on mu = 0.25
    assert phase[first, 1] == 3
    hi = p[first:, 0] - p[first, 0]
    lo = np.maximum(p[first:, 1] - p[first, 1], 0.0)
    slack = 800e5 * (prm.ecu_period_s + 0.003)  # the inlet's rate at a full difference
    line = lo + prm.gma_free_pa + prm.gma_rate_pa_s * (t[first:] - t[first]) + slack
    return float(np.max(hi - line))


def test_gma_limits_the_rise_of_the_front_pressure_difference_on_split_mu():
    res, prm = _split_run(gma=True)
    assert _excess_over_gma_limit(res, prm) <= 0.0
    # the bound is not loose: without GMA the high-mu wheel goes straight to the master
    res_off, _ = _split_run(gma=False)
    assert _excess_over_gma_limit(res_off, prm) > 10e5
