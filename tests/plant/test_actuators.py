"""Continuous actuator models and their frequency analysis (issue 3).

References are independent of the code under test: the paper's quoted figures, closed
forms (first- and second-order magnitudes and phases, a pure delay's phase), and an
independent Lagrangian (mass-spring-damper) formulation of the drivetrain.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mjcoop.errors import InputError
from mjcoop.inputs.actuator_params import BoosterParams, DrivetrainParams, MotorDynamicsParams
from mjcoop.inputs.params import ChassisParams, MotorParams, TireParams
from mjcoop.outputs import bode
from mjcoop.plant.actuators import (
    booster_model,
    in_wheel_model,
    mech_model,
    motor_model,
    rigid_torque_ratio,
)

W = np.logspace(0.0, 4.0, 41)


@pytest.fixture(scope="module")
def report():
    return bode.analyse()


def test_analyse_reproduces_paper_figures(report):
    res = report["in_wheel_resonances_rad_s"]
    assert len(res) == 2
    assert res[0] == pytest.approx(88.2, rel=0.02)
    assert res[1] == pytest.approx(1530.0, rel=0.02)
    # 1/(0.01 s + 1) is at half power at exactly 1/tau = 100 rad/s.
    assert report["motor_bandwidth_rad_s"] == pytest.approx(100.0, rel=0.02)
    assert report["booster_bandwidth_rad_s"] == pytest.approx(22.6, rel=0.02)
    assert 50.0 <= report["in_wheel_plus3db_rad_s"] <= 70.0
    assert abs(report["in_wheel_low_frequency_gain_db"]) < 0.05


def test_motor_model_is_first_order_with_exact_delay():
    tau, td = 0.01, 0.01
    g = motor_model(MotorDynamicsParams(tau, td)).frequency_response(W)
    np.testing.assert_allclose(np.abs(g), 1.0 / np.sqrt(1.0 + (W * tau) ** 2), rtol=1e-10)
    # exact delay: phase -atan(w tau) - w tau_d (no Pade); compare on the unit circle
    expected = np.exp(1j * (-np.arctan(W * tau) - W * td))
    np.testing.assert_allclose(g / np.abs(g), expected, atol=1e-9)
    # unwrapped phase at 100 rad/s: -45 deg - 57.3 deg
    ph = motor_model().phase_deg(np.array([1.0, 10.0, 100.0]))[-1]
    assert ph == pytest.approx(-45.0 - math.degrees(1.0), abs=1e-6)


def test_bandwidth_finder_on_other_time_constant():
    m = motor_model(MotorDynamicsParams(time_constant_s=0.02, delay_s=0.0))
    assert bode.bandwidth_rad_s(m) == pytest.approx(50.0, rel=1e-6)


def _lagrange_tyre_torque(w, dt: DrivetrainParams, mo: MotorParams, ti: TireParams,
                          ch: ChassisParams, load: bool = False):
    """T_w(jw) per unit input from M q'' + D q' + K q = F, q = (gear-output angle,
    wheel angle, vehicle-equivalent angle): an independent reference for eq 2-4."""
    n = mo.gear_ratio
    jv = ch.mass_kg * ti.radius_m**2 / 4.0
    m = np.diag([n * n * mo.rotor_inertia_kgm2, ti.wheel_inertia_kgm2, jv])

    def chain(k_ground, k1, k2):
        return np.array([[k_ground + k1, -k1, 0.0], [-k1, k1 + k2, -k2], [0.0, -k2, k2]])

    k = chain(0.0, dt.axle_stiffness_nm_rad, dt.tire_torsional_stiffness_nm_rad)
    d = chain(n * n * dt.rotor_damping_nms, dt.axle_damping_nms, dt.tire_torsional_damping_nms)
    f = np.array([0.0, 0.0, -1.0]) if load else np.array([n, 0.0, 0.0])
    out = np.array([0.0, 1.0, -1.0]) * dt.tire_torsional_stiffness_nm_rad
    res = []
    for wi in w:
        s = 1j * wi
        res.append(out @ np.linalg.solve(m * s * s + d * s + k, f))
    return np.array(res)


@pytest.mark.parametrize(
    "dt",
    [
        DrivetrainParams(),
        DrivetrainParams(rotor_damping_nms=0.05, axle_stiffness_nm_rad=2e5, axle_damping_nms=80.0,
                         tire_torsional_stiffness_nm_rad=15000.0, tire_torsional_damping_nms=5.0),
    ],
)
def test_mech_model_matches_lagrangian_reference(dt):
    mo, ti, ch = MotorParams(), TireParams(), ChassisParams()
    sys = mech_model(dt, mo, ti, ch, normalised=False, with_load=True)
    resp = sys(1j * W)  # (outputs, inputs, freqs)
    np.testing.assert_allclose(resp[0, 0], _lagrange_tyre_torque(W, dt, mo, ti, ch), rtol=1e-8)
    np.testing.assert_allclose(resp[0, 1], _lagrange_tyre_torque(W, dt, mo, ti, ch, True),
                               rtol=1e-8)


def test_mech_low_frequency_gain_is_rigid_torque_split():
    # rigid drivetrain: N T_m accelerates 0.3 + 0.9 + 33.635 kg m^2, the tyre passes the
    # vehicle's share: 5 * 33.635 / 34.835 N m per rotor N m.
    jv = 1400.0 * 0.31**2 / 4.0
    expected = 5.0 * jv / (25.0 * 0.012 + 0.9 + jv)
    # at 0.1 rad/s: far above the b_m pole (7e-4 rad/s), far below the 88 rad/s mode
    g_phys = abs(mech_model(normalised=False)(1j * 0.1))
    assert g_phys == pytest.approx(expected, rel=1e-4)
    assert rigid_torque_ratio() == pytest.approx(expected, rel=1e-12)
    assert abs(mech_model()(1j * 0.1)) == pytest.approx(1.0, rel=1e-4)


def test_in_wheel_is_motor_times_mech():
    g = in_wheel_model().frequency_response(W)
    expected = motor_model().frequency_response(W) * mech_model()(1j * W)
    np.testing.assert_allclose(g, expected, rtol=1e-9)


@pytest.mark.parametrize("zeta", [0.5, 0.8, 1.0, 1.6])
def test_booster_bandwidth_holds_for_any_damping_and_dead_time(zeta):
    bp = BoosterParams(damping_ratio=zeta, dead_time_s=0.02)
    m = booster_model(bp)
    assert bode.bandwidth_rad_s(m) == pytest.approx(22.6, rel=1e-6)
    wn = bp.natural_frequency_rad_s
    s = 1j * W
    expected = wn**2 / (s * s + 2 * zeta * wn * s + wn**2) * np.exp(-s * 0.02)
    np.testing.assert_allclose(m.frequency_response(W), expected, rtol=1e-9)


def test_analyse_reads_parameters_from_vehicle_like_object():
    params = SimpleNamespace(booster=BoosterParams(bandwidth_rad_s=30.0),
                             motor_dynamics=MotorDynamicsParams(time_constant_s=0.005))
    d = bode.analyse(params)
    assert d["booster_bandwidth_rad_s"] == pytest.approx(30.0, rel=1e-6)
    assert d["motor_bandwidth_rad_s"] == pytest.approx(200.0, rel=1e-6)


def test_resonances_move_with_stiffness():
    # quadrupling both stiffnesses doubles both undamped modal frequencies
    base = DrivetrainParams(axle_damping_nms=0.0, tire_torsional_damping_nms=0.0,
                            rotor_damping_nms=0.0)
    stiff = DrivetrainParams(axle_stiffness_nm_rad=4 * base.axle_stiffness_nm_rad,
                             tire_torsional_stiffness_nm_rad=4 * base.tire_torsional_stiffness_nm_rad,
                             axle_damping_nms=0.0, tire_torsional_damping_nms=0.0,
                             rotor_damping_nms=0.0)
    w0 = np.sort(np.abs(np.imag(mech_model(base).poles())))
    w1 = np.sort(np.abs(np.imag(mech_model(stiff).poles())))
    nz = w0 > 1.0
    np.testing.assert_allclose(w1[nz], 2.0 * w0[nz], rtol=1e-8)


def test_report_and_figures(report, tmp_path):
    text = bode.format_report(report)
    assert "88.2" in text and "1530" in text and "22.6" in text and "100.0" in text
    paths = bode.write_figures(tmp_path / "figs")
    assert [p.name for p in paths] == [
        "fig4_in_wheel_bode.png", "fig5_region_a.png", "fig8_booster_bode.png"]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: motor_model(MotorDynamicsParams(time_constant_s=0.0)),
         r"motor_dynamics\.time_constant_s"),
        (lambda: motor_model(MotorDynamicsParams(time_constant_s=-0.01)),
         r"motor_dynamics\.time_constant_s"),
        (lambda: motor_model(MotorDynamicsParams(delay_s=-0.01)), r"motor_dynamics\.delay_s"),
        (lambda: motor_model(MotorDynamicsParams(delay_s=math.nan)), r"motor_dynamics\.delay_s"),
        (lambda: mech_model(DrivetrainParams(axle_stiffness_nm_rad=-1.0)),
         r"drivetrain\.axle_stiffness_nm_rad"),
        (lambda: mech_model(DrivetrainParams(tire_torsional_damping_nms=-1.0)),
         r"drivetrain\.tire_torsional_damping_nms"),
        (lambda: mech_model(motor=MotorParams(gear_ratio=-5.0)), r"motor\.gear_ratio"),
        (lambda: mech_model(tire=TireParams(wheel_inertia_kgm2=0.0)),
         r"tire\.wheel_inertia_kgm2"),
        (lambda: booster_model(BoosterParams(bandwidth_rad_s=0.0)), r"booster\.bandwidth_rad_s"),
        (lambda: booster_model(BoosterParams(bandwidth_rad_s=-22.6)),
         r"booster\.bandwidth_rad_s"),
        (lambda: booster_model(BoosterParams(damping_ratio=0.0)), r"booster\.damping_ratio"),
    ],
)
def test_bad_parameters_are_refused(build, match):
    with pytest.raises(InputError, match=match):
        build()
