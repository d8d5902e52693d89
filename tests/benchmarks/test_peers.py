"""The peer models of ``benchmarks/peers.py`` against analytic references: a car whose four
wheels are locked decelerates at the tyre's sliding mu times g (no drag), so it stops in
``v0^2 / (2 mu g)``; and the road is mjcoop's own ``mu=0.5``. CommonRoad's checks skip
where its package (optional, the benchmark's only) is not installed."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mjcoop.inputs.road import surface

PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "peers.py"
V0_MPS = 100.0 / 3.6
G = 9.81


@pytest.fixture(scope="module")
def peers():
    spec = importlib.util.spec_from_file_location("peers_bench", PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop(spec.name, None)


def test_seven_dof_road_is_mjcoops_mu_half(peers):
    s = np.linspace(0.0, 1.0, 20001)
    ours = peers.SevenDof().mu(s)
    assert ours.max() == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(ours, surface("mu=0.5").mu(s), rtol=1e-12, atol=1e-12)


def test_seven_dof_locked_stop_is_v2_over_2_mu_g(peers):
    car = peers.SevenDof(drag=False)
    stop_mps = 0.1
    r = car.stop(V0_MPS, stop_mps, False, 1e-6, 1e-6, 0.15, 0.05)
    mu = surface("mu=0.5").slide_mu
    # the first ~30 ms, before the wheels lock, brake harder than sliding: a little short
    assert r["distance_m"] == pytest.approx((V0_MPS**2 - stop_mps**2) / (2 * mu * G), rel=0.01)
    assert r["time_s"] == pytest.approx((V0_MPS - stop_mps) / (mu * G), rel=0.01)
    assert abs(r["y"][1]) < 1e-6 and abs(r["y"][2]) < 1e-9  # straight: no y, no yaw


def test_seven_dof_abs_stops_shorter_than_locked(peers):
    # a wheel kept near the peak of the curve outbrakes a sliding one: the ABS stop's mean
    # deceleration lies between sliding mu g and peak mu g (to 5 m/s: the cycling at
    # walking pace costs most of the run's time)
    car = peers.SevenDof(drag=False)
    r = car.stop(V0_MPS, 5.0, True, 1e-6, 1e-6, 0.15, 0.05)
    road = surface("mu=0.5")
    decel = (V0_MPS - 5.0) / r["time_s"]
    assert road.slide_mu * G < decel < road.peak_mu * G


def test_commonroad_torque_per_wheel_is_its_own_full_braking(peers):
    pytest.importorskip("vehiclemodels")
    from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

    cr = peers.CommonRoadMb()
    p = cr.p
    x = cr.initial_state(V0_MPS)
    x[23:27] *= 0.9  # some slip on each wheel
    own = vehicle_dynamics_mb(x.tolist(), [0.0, -p.longitudinal.a_max], p)
    ours = cr.rhs(0.0, x, list(cr.full_torque_nm))
    np.testing.assert_allclose(ours, own, rtol=1e-12, atol=1e-9)


def test_commonroad_locked_stop_is_v2_over_2_mu_g(peers):
    pytest.importorskip("vehiclemodels")
    from vehiclemodels.utils import tire_model

    cr = peers.CommonRoadMb()
    fz = 3000.0
    # Magic Formula: D = p_dx1 Fz is the peak; at slip 1 the curve is D sin(C atan(...))
    t = cr.p.tire
    b = t.p_kx1 / (t.p_cx1 * t.p_dx1)
    k = 1.0 - t.p_hx1  # braking slip 1 in the formula's own signs, with its shift S_hx
    # (its S_vx = Fz p_vx1 sits inside the sine in CommonRoad's code: a few hundredths)
    mu_slide = t.p_dx1 * math.sin(t.p_cx1 * math.atan(b * k - t.p_ex1 * (b * k - math.atan(b * k)))
                                  - fz * t.p_vx1)
    assert -tire_model.formula_longitudinal(1.0, 0.0, fz, t) / fz == pytest.approx(mu_slide, rel=1e-12)
    assert cr.peak_mu == pytest.approx(0.5, abs=1e-3)
    r = cr.stop(V0_MPS, 0.1, False, 1e-6, 1e-6, 0.15, 0.05)
    # the model's loads move with pitch and bounce: within 2 % of the rigid car's figure
    assert r["distance_m"] == pytest.approx((V0_MPS**2 - 0.01) / (2 * mu_slide * G), rel=0.02)
