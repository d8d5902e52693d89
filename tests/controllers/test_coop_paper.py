"""coop ``variant = "paper"`` (controllers/coop_paper.py), the paper's section 3 alone,
against independent references: the Burckhardt curves' closed forms (eq 11-12's map),
eq 6 and 14-15 evaluated by hand from the vehicle's parameters (eq 22, eq 23), the
scenario / CLI contract (variant dispatch, one line and exit 2 for bad input), a replay
outside the simulator (no simulator truth), and the paper's own claims for its test
(4.2: it stops, faster than the ABS; its estimate near the road's mu = 0.5)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from replay_helpers import assert_replays, recording

from controllers.coop import CoopController
from controllers.coop_paper import PaperCoopController, PaperTuning, k_road_to_peak
from controllers.estimators import SHAPE_NAMES, pitch_gain, shape_table
from mjcoop.cli import main
from mjcoop.compare import compare_metrics
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import BURCKHARDT, surface
from mjcoop.inputs.scenario import Scenario, load_toml
from mjcoop.sim.controller import Commands, ControllerContext, Sensors, make_controller
from mjcoop.sim.loop import RunOptions, run

P = VehicleParams()
TAB = shape_table()
R_M = 0.296  # a rolling radius for the hand computations (any value: both sides use it)


def _burckhardt(name, s):
    c1, c2, c3 = BURCKHARDT[name]
    return c1 * (1.0 - math.exp(-c2 * s)) - c3 * s


def _peak(name):
    """Peak (slip, mu) of a Burckhardt curve in closed form: d mu / d s = 0."""
    c1, c2, c3 = BURCKHARDT[name]
    s = 1.0 if c3 == 0.0 else math.log(c1 * c2 / c3) / c2
    return s, _burckhardt(name, s)


# ---------------------------------------------------------------- eq 11-12


@pytest.mark.parametrize("name", SHAPE_NAMES)
@pytest.mark.parametrize("peak", [0.1, 0.5, 1.17])
def test_k_road_equal_to_a_shapes_initial_slope_times_a_peak_maps_to_that_peak(name, peak):
    """The scaled map at (almost) zero slip: the shape scaled to peak X has the initial
    slope X (c1 c2 - c3) / mu_peak; a K_road equal to that gives X."""
    c1, c2, c3 = BURCKHARDT[name]
    slope_unit = (c1 * c2 - c3) / _peak(name)[1]
    k = SHAPE_NAMES.index(name)
    x, ks = k_road_to_peak(TAB, peak * slope_unit, 1e-9, 0, k)
    assert ks == k
    assert x == pytest.approx(peak, rel=1e-6)


@pytest.mark.parametrize("lam", [0.02, 0.05, 0.1])
@pytest.mark.parametrize("peak", [0.3, 0.5, 0.9])
def test_k_road_of_a_point_on_a_scaled_curve_maps_to_its_peak(lam, peak):
    """The curve through the point: K_road = rho / lambda of the wet-asphalt shape scaled
    to X, at slip lambda, gives X (not K_road over the initial slope)."""
    rho = peak * _burckhardt("wet_asphalt", lam) / _peak("wet_asphalt")[1]
    x, _ = k_road_to_peak(TAB, rho / lam, lam, 0, SHAPE_NAMES.index("wet_asphalt"))
    assert x == pytest.approx(peak, rel=1e-9)


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_discrete_map_identifies_each_figure_11_curve(name):
    """The six curves at their own peaks: K_road of a point on curve n maps to n's peak."""
    lam = 0.03
    x, ks = k_road_to_peak(TAB, _burckhardt(name, lam) / lam, lam, 1, 0)
    assert SHAPE_NAMES[ks] == name
    assert x == pytest.approx(_peak(name)[1], rel=1e-6)


def test_discrete_map_reads_the_papers_road_as_snow():
    """Why ``scaled`` is the default: the road mu = 0.5 (the wet-asphalt shape scaled)
    has snow's initial slope (0.5 * 35.7 = 17.9 against 18.3): the six curves read it as
    snow, peak 0.19."""
    lam = 0.005
    rho = 0.5 * _burckhardt("wet_asphalt", lam) / _peak("wet_asphalt")[1]
    x, ks = k_road_to_peak(TAB, rho / lam, lam, 1, 0)
    assert SHAPE_NAMES[ks] == "snow"
    assert x == pytest.approx(_peak("snow")[1], rel=1e-6)


# ---------------------------------------------------------------- eq 14-15, 22, 23


def _ctx(vehicle=P):
    return ControllerContext(vehicle=vehicle, rolling_radius_m=R_M, physics_timestep_s=0.001)


def _one_step(w_rad_s, p_pa, accel_mps2, demand_mps2, **tuning):
    """A fresh controller's first period on the given sensors (all four wheels at
    ``w_rad_s``): (controller, commands)."""
    c = PaperCoopController(PaperTuning(**tuning))
    c.reset(_ctx())
    s = Sensors(wheel_speed_rad_s=np.full(4, float(w_rad_s)), booster_pressure_pa=p_pa,
                accel_x_mps2=accel_mps2, demand_decel_mps2=demand_mps2,
                regen_power_limit_w=P.motor.max_regen_power_w)
    cmd = Commands()
    c.step(0.0, s, cmd)
    return c, cmd


def _eq14_front(a_x_g, f_load):
    ch = P.chassis
    m, g, L = ch.mass_kg, GRAVITY_MPS2, ch.wheelbase_m
    return m * g / L * (ch.cg_to_rear_m + ch.cg_height_m * a_x_g) - ch.cg_height_m / L * f_load


def _eq6(axle):
    return 2.0 * axle.mu_disk * axle.cylinder_area_m2 * axle.effective_radius_m


def _aero(v):
    ch = P.chassis
    return 0.5 * ch.air_density_kgm3 * ch.drag_coefficient * ch.frontal_area_m2 * v * v


@pytest.mark.parametrize("speed_kmh, demand_g", [(100.0, 0.3), (100.0, 0.6), (100.0, 1.5), (20.0, 1.5)])
def test_pressure_command_is_eq22_from_eq6_by_hand(speed_kmh, demand_g):
    """Eq 19-22 on a fresh controller (mu_est = mu_initial): the maximum deceleration is
    the smaller of the demand and mu_est g, plus F_load / m (eq 19), the front force on
    the ideal curve there, less the two front motors' regenerative force (eq 21), over
    eq 6's torque per pascal with the lever r (eq 22 re-derived):
    ``P = (F_opt_xf r / 2 - N T_regen) / (2 mu_disk A_cyl_f r_eff_f)``."""
    w = speed_kmh / 3.6 / R_M
    _, cmd = _one_step(w, 0.0, 0.0, demand_g * GRAVITY_MPS2)
    v = w * R_M  # F_load of the speed at the period's start: the first, the wheels' mean
    m, g = P.chassis.mass_kg, GRAVITY_MPS2
    f_load = _aero(v)
    mu_u = min(PaperTuning().mu_initial, (m * demand_g * g - f_load) / (m * g))
    a_star_g = mu_u + f_load / (m * g)
    f_opt_xf = mu_u * _eq14_front(a_star_g, f_load)
    mo = P.motor
    t_regen = P.motor.gear_ratio * min(mo.max_torque_nm, mo.max_regen_power_w / (mo.gear_ratio * w))
    p_hand = (f_opt_xf * R_M / 2.0 - t_regen) / _eq6(P.brake.front)
    assert p_hand > 0.0
    assert cmd.booster_pressure_cmd_pa == pytest.approx(p_hand, rel=1e-9)
    assert np.all(np.isnan(cmd.caliper_pressure_pa))  # the booster line feeds the rear


def test_motor_command_is_eq23_with_the_measured_friction_by_hand():
    """Eq 23 per wheel: ``N T_m,c = -(T_limit - T_fb)`` with ``T_limit = r mu_est F_z``
    (eq 13; F_z from eq 14-15 with the measured, pitch-compensated deceleration) and
    ``T_fb`` the measured booster pressure through eq 6 (rear at the line's ratio)."""
    mu0, p_pa, acc, w = 0.6, 10e5, -4.0, 10.0
    c, cmd = _one_step(w, p_pa, acc, 1.5 * GRAVITY_MPS2, mu_initial=mu0, loaded_radius=False)
    v = w * R_M  # F_load of the speed at the period's start: the first, the wheels' mean
    f_load = _aero(v)
    dec = -acc / (1.0 + pitch_gain(P))  # the chassis pitch reads as deceleration
    m, g = P.chassis.mass_kg, GRAVITY_MPS2
    fzf = _eq14_front(dec / g, f_load)
    fz = [fzf / 2, fzf / 2, (m * g - fzf) / 2, (m * g - fzf) / 2]
    kb = [_eq6(P.brake.front)] * 2 + [_eq6(P.brake.rear) * P.brake.rear_pressure_ratio] * 2
    for i in range(4):
        t_limit = R_M * mu0 * fz[i]
        expect = -(t_limit - kb[i] * p_pa) / P.motor.gear_ratio
        assert abs(expect) < P.motor.max_torque_nm  # inside the motor's envelope
        assert cmd.motor_torque_cmd_nm[i] == pytest.approx(expect, rel=1e-9)
    sl = c.signal_slices()
    np.testing.assert_allclose(c.signals[sl["fz_est_n"][0]], fz, rtol=1e-12)


def test_motor_regeneration_is_limited_to_the_motors_power_at_speed():
    """At 100 km/h eq 23 asks more than a motor regenerates: the command is the
    envelope, ``-min(T_max, P_regen / (N w))`` at the rotor."""
    w = 100.0 / 3.6 / R_M
    _, cmd = _one_step(w, 0.0, 0.0, 1.5 * GRAVITY_MPS2)
    mo = P.motor
    lim = min(mo.max_torque_nm, mo.max_regen_power_w / (mo.gear_ratio * w))
    np.testing.assert_allclose(cmd.motor_torque_cmd_nm, -lim, rtol=1e-12)


# ---------------------------------------------------------------- dispatch


def test_variant_dispatch_and_the_default_stays_full():
    assert type(make_controller("coop")) is CoopController
    assert type(make_controller("coop", {"variant": "full"})) is CoopController
    full = make_controller("coop", {"variant": "full", "dyc": False})
    assert type(full) is CoopController and full.options() == {"dyc": False}
    paper = make_controller("coop", {"variant": "paper", "observer_bandwidth_rad_s": 50.0})
    assert type(paper) is PaperCoopController and paper.name == "coop"
    assert paper.options() == {"variant": "paper", "observer_bandwidth_rad_s": 50.0}
    assert paper.ablations() == {}


def test_scenario_file_selects_the_paper_variant_and_the_summary_records_it(tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text('speed_kmh = 60.0\nroad = "mu=0.5"\nmax_time_s = 0.5\n[controller]\n'
                    'name = "coop"\nvariant = "paper"\nmu_filter_tau_s = 0.05\n')
    res = run(load_toml(path))
    assert res.summary["controller"] == "coop"
    assert res.summary["controller_options"] == {"variant": "paper", "mu_filter_tau_s": 0.05}
    assert "k_road" in res.controller_traces  # the paper controller's own signal


def test_cli_option_selects_the_paper_variant(capsys):
    code = main(["brake", "--speed", "40", "--road", "mu=0.5", "--controller", "coop",
                 "--controller-option", "variant=paper", "--json", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    doc = json.loads(out)
    assert doc["controller_options"] == {"variant": "paper"}
    assert doc["outcome"] == "stopped"


@pytest.mark.parametrize("option, field", [
    ("variant=fast", "controller.variant"),
    ("variant=3", "controller.variant"),
    ("k_road_map=linear", "controller.k_road_map"),
    ("shape=gravel", "controller.shape"),
    ("observer_bandwidth_rad_s=-5", "controller.observer_bandwidth_rad_s"),
    ("mu_initial=2.0", "controller.mu_initial"),
    ("period_s=0.0015", "period"),
    ("slip_pi=false", "controller.slip_pi"),  # the full controller's, not the paper's
])
def test_bad_variant_or_option_is_one_line_exit_2(capsys, option, field):
    code = main(["brake", "--speed", "40", "--controller", "coop", "--controller-option",
                 option, *(["--controller-option", "variant=paper"]
                           if not option.startswith("variant") else []), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], err
    if field == "controller.variant":
        assert "full" in lines[0] and "paper" in lines[0]


# ---------------------------------------------------------------- no simulator truth


Recorder = recording(PaperCoopController)


def test_replayed_sensors_give_identical_commands_outside_the_simulator():
    """As for the full controller (tests/controllers/test_coop.py): the commands are a
    function of the Sensors sequence and the calibration alone."""
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="coop", max_time_s=1.5,
                  controller_options={"variant": "paper"})
    rec = Recorder()
    run(sc, RunOptions(controller=rec))
    assert_replays(rec, PaperCoopController())


def test_the_calibration_not_the_plant_sets_the_controller():
    """A heavier plant (``[vehicle.chassis]``) with the nominal calibration: the
    controller's context is the calibration's car."""
    heavy = dataclasses.replace(P, chassis=dataclasses.replace(P.chassis, mass_kg=1750.0))
    sc = Scenario(speed_kmh=60.0, road="mu=0.5", vehicle=heavy, max_time_s=0.3,
                  controller="coop", controller_options={"variant": "paper"})
    rec = Recorder()
    run(sc, RunOptions(controller=rec))
    assert rec.ctx.vehicle.chassis.mass_kg == P.chassis.mass_kg


# ---------------------------------------------------------------- the paper's test


@pytest.fixture(scope="module")
def paper_test():
    """Paper 4: 100 km/h, wet road mu = 0.5, a demand (1.5 g) above the road's limit."""
    sc = dict(speed_kmh=100.0, road="mu=0.5", demand_g=1.5)
    return (run(Scenario(**sc, controller="coop", controller_options={"variant": "paper"})),
            run(Scenario(**sc, controller="abs")))


def test_papers_test_stops_without_nan_or_lock(paper_test):
    res, _ = paper_test
    s = res.summary
    assert s["outcome"] == "stopped" and s["stopped"]
    assert not any(s["wheel_locked"].values()), s["wheel_locked"]
    for name, arr in res.controller_traces.items():
        assert np.all(np.isfinite(arr)), name


def test_papers_test_is_shorter_than_the_abs(paper_test):
    """Paper 4.2: the cooperative control's braking time (4.9 s) is shorter than the
    ABS's (6.8 s)."""
    coop, abs_ = paper_test
    assert coop.summary["stopping_time_s"] < abs_.summary["stopping_time_s"]


def test_papers_test_estimates_the_roads_mu(paper_test):
    """mu_est per axle, from 0.5 s after braking starts to 15 km/h (mjcoop compare's
    window), within 0.1 of the road's peak (the surface's closed form)."""
    m = compare_metrics(paper_test[0])
    peak = surface("mu=0.5").peak_mu
    assert m["mean_mu_est_front"] == pytest.approx(peak, abs=0.1)
    assert m["mean_mu_est_rear"] == pytest.approx(peak, abs=0.1)
