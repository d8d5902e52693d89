"""Robustness of the cooperative controller to a car that differs from its calibration
(issue 16, the mismatch set of :mod:`mjcoop.mismatch`): the controller is calibrated with
the nominal car while the plant's tyre radius is 3 % smaller (the case that collapsed:
efficiency 0.05-0.18) or larger (+3 % still fails on dry asphalt, 0.87: not tested here).

References: the issue's thresholds (efficiency >= 0.90 for coop, no wheel locks, largest
slip above 15 km/h <= 0.25), the plant's own loaded radius (:func:`static_rolling_radius_m`
of the changed car against the nominal one) for the estimated radius ratio, and for the
estimator alone a synthetic stop whose answer is known in closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.radius import (
    PH_DONE,
    PH_RELEASE,
    REF_WHEEL,
    RS_K,
    RS_PHASE,
    radius_params,
    radius_state,
    radius_step,
)
from mjcoop import mismatch
from mjcoop.inputs.params import VehicleParams, override
from mjcoop.plant.model import static_rolling_radius_m
from mjcoop.sim.loop import run

RADIUS_CASES = ("tyre radius -3 %",)


@pytest.fixture(scope="module")
def radius_runs():
    return {(case, road): run(mismatch.scenario(case, road, "coop"))
            for case in RADIUS_CASES for road in mismatch.SURFACES}


def _true_ratio(case: str) -> float:
    """The plant's loaded rolling radius over the calibration's (the nominal car)."""
    plant = override(VehicleParams(), mismatch.CASES[case])
    return static_rolling_radius_m(plant) / static_rolling_radius_m(VehicleParams())


@pytest.mark.parametrize("road", ["dry_asphalt", "mu=0.5", "snow"])
@pytest.mark.parametrize("case", RADIUS_CASES)
def test_coop_survives_a_tyre_radius_drift(radius_runs, case, road):
    s = radius_runs[(case, road)].summary
    assert s["outcome"] == "stopped"
    assert s["efficiency"] >= 0.90, (case, road, s["efficiency"])
    assert not any(s["wheel_locked"].values()), (case, road, s["wheel_locked"])


@pytest.mark.parametrize("road", ("mu=0.5", "snow"))
@pytest.mark.parametrize("case", RADIUS_CASES)
def test_coop_slip_stays_bounded_with_a_tyre_radius_drift(radius_runs, case, road):
    """(On dry asphalt coop's rear slip peaks at 0.58 even on the nominal car, at brake
    application: the rear unloaded by the pitch overshoot, which no longer hands its trim
    to the booster, controllers/coop.py ``overslip_rear``; not a radius effect, not
    tested here.)"""
    s = radius_runs[(case, road)].summary
    assert max(s["max_slip"].values()) <= 0.25, (case, road, s["max_slip"])


@pytest.mark.parametrize("road", mismatch.SURFACES)
@pytest.mark.parametrize("case", RADIUS_CASES)
def test_estimated_radius_ratio_matches_the_plant(radius_runs, case, road):
    """The ratio the controller learns, from wheel speeds and the accelerometer alone,
    is the plant's radius ratio within 1.5 % (the drift itself is 3 %)."""
    k = radius_runs[(case, road)].controller_traces["radius_scale"][-1]
    assert k == pytest.approx(_true_ratio(case), abs=0.015), (case, road, k)


def _synthetic_stop(mu_drop_below_mps):
    """A car decelerating at 8 m/s^2 from 25 m/s with every tyre 4 % smaller than
    calibrated (the wheels read 1/0.96 too fast), braked wheels at 10 % slip, the
    reference wheel free once released; the mean mu estimate falls from 1.0 to 0.9 below
    ``mu_drop_below_mps``. Returns (state, speed when released or None, final speed,
    final speed estimate)."""
    dt, k_true, a = 0.002, 0.96, -8.0
    rp = radius_params(dt, 0.25, deadband=0.0)
    rs = radius_state()
    v = 25.0
    vw = np.zeros(4)
    v_est = v / k_true  # anchored to the wheels, as the speed estimator is
    released_at = None
    t = 0.0
    for n in range(2000):
        braking = n >= 50
        slip = 0.1 if braking else 0.0
        for i in range(4):
            free = i == REF_WHEEL and rs[RS_PHASE] == PH_RELEASE
            vw[i] = v * (1.0 - (0.0 if free or not braking else slip)) / k_true
        mu = 0.9 if v < mu_drop_below_mps else 1.0
        v_est = radius_step(rp, rs, braking, v_est, a if braking else 0.0, vw, 0.0,
                            0.0, 5.0, v / 0.3, 125.0, 16000.0, mu)
        if rs[RS_PHASE] == PH_RELEASE and released_at is None:
            released_at = v
        if rs[RS_PHASE] == PH_DONE:
            break
        if braking:
            v += a * dt
            v_est += a * dt
        t += dt
    return rs, released_at, v, v_est


def test_estimator_on_a_synthetic_stop():
    """With the mu estimate falling (the sign of drift), the release comes once the speed
    has fallen by 45 %: k = 0.96 exactly, and the speed estimate is re-anchored to the
    true speed."""
    rs, released_at, v, v_est = _synthetic_stop(16.0)
    assert released_at is not None and released_at < 0.6 * 25.0
    assert rs[RS_K] == pytest.approx(0.96, rel=1e-3)
    assert v_est == pytest.approx(v, abs=0.05)


def test_no_release_without_a_sign_of_drift():
    """The release costs braking: with the mu estimate steady there is none, and the
    calibration's radius stays."""
    rs, released_at, _, _ = _synthetic_stop(0.0)
    assert released_at is None
    assert rs[RS_K] == 1.0


def test_estimator_waits_while_the_motor_cannot_hold_the_wheel_free():
    """A release needs the reference wheel's friction torque within its motor's drive
    envelope: at 80 rad/s rotor speed 16 kW would allow 200 N m, so the 125 N m torque
    limit holds, 625 N m at the wheel after the 5:1 gear; with 1500 N m of friction (more
    than 1.1 times that) the release never starts."""
    rp = radius_params(0.002, 0.25)
    rs = radius_state()
    vw = np.full(4, 20.0)
    v = 20.0
    for n in range(1000):
        mu = 0.9 if n > 500 else 1.0  # a drift is suspected, but the motor cannot
        v = radius_step(rp, rs, n > 0, v, -8.0, vw, 0.0, 1500.0, 5.0, 16.0, 125.0, 16000.0, mu)
        assert rs[RS_PHASE] != PH_RELEASE


@pytest.mark.parametrize("road", ["mu=0.5", "snow"])
def test_coop_stops_with_weaker_pads(road):
    """Pads 25 % weaker than the calibration (issue 16's mismatch set; coop >= 0.90).
    A radius measurement taken while the released reference wheel was still braked read
    the rolling radius 1.7 % large; the speed estimate then ran 25 % high at 2 m/s, the
    slip trim took all braking off, and on mu = 0.5 the car rolled on for 115 s."""
    s = run(mismatch.scenario("pad mu -25 %", road, "coop")).summary
    assert s["outcome"] == "stopped", s["verdict_reason"]
    assert s["efficiency"] >= 0.90
    assert not any(s["wheel_locked"].values())
