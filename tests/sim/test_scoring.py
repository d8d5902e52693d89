"""Scoring a run (issue: results you can trust on every manoeuvre).

Each test compares with an independent reference: the ideal stop integrated numerically
by scipy from eq 14-15 written out here, the traces' own positions and angles, the
thresholds the README documents, the Burckhardt curve."""

from __future__ import annotations

import bisect
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mjcoop.cli import main
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.inputs.scenario import Scenario, from_dict, load_toml
from mjcoop.sim.controller import Controller
from mjcoop.sim.loop import RunOptions, run
from mjcoop.sim.summary import physical_limit

P = VehicleParams()
C = P.chassis
K_AERO = 0.5 * C.air_density_kgm3 * C.drag_coefficient * C.frontal_area_m2
J_SPIN = P.tire.wheel_inertia_kgm2 + P.motor.gear_ratio ** 2 * P.motor.rotor_inertia_kgm2


def _ideal_by_ode(road: Road, v0: float, x0: float, v_stop: float, demand: float) -> tuple[float, float]:
    """The ideal stop by numerical integration: every axle at the mean peak mu of its two
    sides, eq 14-15 load transfer, drag; below the road's limit the brakes give m D r
    and the car slows with its spinning wheels, rolling resistance and drag."""
    m, g, h, L = C.mass_kg, GRAVITY_MPS2, C.cg_height_m, C.wheelbase_m
    a_f, b_r = C.cg_to_front_m, C.cg_to_rear_m
    m_eff = m + 4 * J_SPIN / P.tire.radius_m ** 2

    starts = [q.start_m for q in road.patches]
    mus = [0.5 * (q.left.peak_mu + q.right.peak_mu) for q in road.patches]

    def axle(x):
        return mus[max(bisect.bisect_right(starts, x) - 1, 0)]

    def rhs(_t, y):
        x, v = y
        fa = K_AERO * v * v
        mf, mr = axle(x + a_f), axle(x - b_r)
        cap = ((mf * (m * g * b_r - h * fa) + mr * (m * g * a_f + h * fa)) / L + fa) / (
            m * (1 - (mf - mr) * h / L))
        dem = (m * (demand + P.tire.rolling_resistance * g) + fa) / m_eff
        return [v, -min(cap, dem)]

    def stop(_t, y):
        return y[1] - v_stop

    stop.terminal, stop.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 5000.0), [x0, v0], events=stop, max_step=0.05, rtol=1e-10,
                    atol=1e-10)
    return float(sol.t_events[0][0]), float(sol.y_events[0][0][0] - x0)


ROADS = {
    "uniform": Road.uniform("mu=0.5"),
    "mu_jump": load_toml("examples/mu_jump.toml").road,
    "split_mu": Road((Patch(-math.inf, surface("dry_asphalt"), surface("ice")),)),
    "jump_then_split": load_toml("examples/split_mu.toml").road,
    "low_to_high": Road((Patch(-math.inf, surface("mu=0.25"), surface("mu=0.25")),
                         Patch(30.0, surface("dry_asphalt"), surface("dry_asphalt")))),
}


@pytest.mark.parametrize("demand_g", [1.5, 0.3, 0.01])
@pytest.mark.parametrize("road", sorted(ROADS))
def test_physical_limit_is_the_integrated_ideal(road, demand_g):
    """The closed form against scipy's integration of the same law: within 1e-6 s."""
    v0, x0, v_stop = 100 / 3.6, -3.0, 0.1
    t_ref, x_ref = _ideal_by_ode(ROADS[road], v0, x0, v_stop, demand_g * GRAVITY_MPS2)
    t, x = physical_limit(ROADS[road], P, v0, x0, v_stop, demand_g * GRAVITY_MPS2)
    assert t == pytest.approx(t_ref, abs=1e-6)
    assert x == pytest.approx(x_ref, abs=1e-5)


def test_physical_limit_beyond_600_s_and_many_patches():
    """No time horizon (an ice-like road from 300 km/h takes ~ 20 min ideally), and a
    road of 2,000 patches gives the same answer as the ODE."""
    road = Road.uniform("mu=0.002")
    t, _ = physical_limit(road, P, 300 / 3.6, 0.0, 0.1)
    t_ref, _ = _ideal_by_ode(road, 300 / 3.6, 0.0, 0.1, math.inf)
    assert t > 600.0 and t == pytest.approx(t_ref, rel=1e-7)
    pieces = [Patch(-math.inf if i == 0 else 2.0 * i, surface("snow" if i % 2 else "mu=0.5"),
                    surface("mu=0.5")) for i in range(2000)]
    many = Road(tuple(pieces))
    t, x = physical_limit(many, P, 100 / 3.6, 0.0, 0.1)
    t_ref, x_ref = _ideal_by_ode(many, 100 / 3.6, 0.0, 0.1, math.inf)
    assert t == pytest.approx(t_ref, abs=1e-5) and x == pytest.approx(x_ref, abs=1e-4)


def _planar_speed_end(res) -> float:
    tr = res.traces
    dt = tr["time_s"][-1] - tr["time_s"][-2]
    return math.hypot(tr["x_m"][-1] - tr["x_m"][-2], tr["y_m"][-1] - tr["y_m"][-2]) / dt


def _max_yaw_deg(res) -> float:
    yaw = np.unwrap(res.traces["yaw_rad"])
    return float(np.degrees(np.abs(yaw - yaw[0]).max()))


SPLIT_CASES = {
    "examples/split_mu.toml": lambda: load_toml("examples/split_mu.toml"),
    "100 km/h dry left / mu=0.3 right": lambda: from_dict(
        {"speed_kmh": 100.0, "controller": "none",
         "road": [{"left": "dry_asphalt", "right": "mu=0.3"}]}),
}


@pytest.mark.parametrize("case", sorted(SPLIT_CASES))
def test_split_mu_stop_is_a_stop_in_the_plane_and_a_spin_is_called_one(case):
    res = run(SPLIT_CASES[case]())
    s = res.summary
    if s["stopped"]:  # stopped means the car no longer moves over the road
        assert _planar_speed_end(res) < res.scenario.stop_speed_mps * 1.05
    assert s["final_speed_mps"] == pytest.approx(_planar_speed_end(res), abs=0.02)
    # these locked-wheel cars yaw past 90 deg: the README's threshold for a spin
    assert _max_yaw_deg(res) > 90.0
    assert s["outcome"] == "spun" and s["valid"] is False
    for key in ("efficiency", "adhesion_utilisation", "mean_decel_g"):
        assert math.isnan(s[key])
    assert s["road_peak_mu_max"] == pytest.approx(surface("dry_asphalt").peak_mu)
    assert s["road_peak_mu_min"] < s["road_peak_mu_max"]


def test_a_car_that_follows_a_circle_has_not_spun():
    """ISO 7975's calibration run: steering held, coasting round a 100 m circle for 12 s.
    The heading turns with the path (v t / R, over 90 deg here) while the body's side
    slip stays a few degrees: that is not a spin. The same car sliding round through
    180 deg on a split road is one (the test above)."""
    angle_deg = math.degrees(VehicleParams().chassis.wheelbase_m / 100.0)
    sc = from_dict({"speed_kmh": 80.0, "controller": "none", "road": "dry_asphalt",
                    "max_time_s": 14.0, "brake": {"start_s": 2.0, "demand_g": 0.0},
                    "steering": [{"t_s": 0.0, "angle_deg": 0.0},
                                 {"t_s": 1.0, "angle_deg": angle_deg}]})
    res = run(sc)
    tr = res.traces
    k0 = int(np.searchsorted(tr["time_s"], 2.0))
    yaw = np.unwrap(tr["yaw_rad"])
    course = np.unwrap(np.arctan2(np.gradient(tr["y_m"]), np.gradient(tr["x_m"])))
    assert abs(yaw[-1] - yaw[k0]) > math.radians(90.0)  # the old rule's spin
    assert np.abs(yaw - course)[k0:].max() < math.radians(10.0)  # it follows its path
    assert res.summary["outcome"] != "spun", res.summary["verdict_reason"]


def test_run_that_ends_at_max_time_says_it_still_moves():
    res = run(Scenario(speed_kmh=100.0, road="mu=0.5", demand_g=0.2, max_time_s=3.0))
    s = res.summary
    assert s["stopped"] is False and s["outcome"] == "not_stopped"
    assert s["final_speed_mps"] == pytest.approx(_planar_speed_end(res), abs=0.02)
    assert s["final_speed_mps"] > 15.0 and math.isnan(s["stopping_time_s"])


def test_tall_car_that_goes_over_is_rolled_over_with_null_scores(tmp_path, capsys):
    sc = tmp_path / "tall.toml"
    sc.write_text('speed_kmh = 100.0\ncontroller = "none"\nroad = "mu=0.5"\n'
                  "[vehicle.chassis]\ncg_height_m = 3.0\n")
    assert main(["brake", "--scenario", str(sc), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "rolled_over" and doc["valid"] is False
    assert doc["efficiency"] is None and doc["mean_decel_g"] is None
    assert doc["adhesion_utilisation"] is None
    assert max(doc["max_abs_pitch_deg"], doc["max_abs_roll_deg"]) > 45.0
    assert main(["brake", "--scenario", str(sc)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "INVALID rolled_over" in first


def test_partial_demand_is_scored_against_the_ideal_for_that_demand(capsys):
    """0.3 g on dry asphalt is well inside the road's limit: the open-loop pedal of
    ``none`` reaches the ideal stop for that demand."""
    assert main(["brake", "--speed", "100", "--road", "dry_asphalt", "--demand", "0.3",
                 "--controller", "none", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "stopped"
    assert 0.97 <= doc["efficiency"] <= 1.0


def test_braking_in_a_turn_is_scored_against_its_demand():
    """examples/brake_in_turn.toml asks 0.4 g on wet asphalt (peak 0.80): reachable, so
    the open-loop pedal comes close to the ideal for that demand (not to full braking's,
    which read 0.493)."""
    s = run(load_toml("examples/brake_in_turn.toml")).summary
    assert s["outcome"] == "stopped" and s["demand_g"] == 0.4
    assert 0.95 <= s["efficiency"] <= 1.0


def test_a_custom_controller_is_reported_by_its_own_name(tmp_path):
    class Coast(Controller):
        name = "my_coast"
        period_s = 0.01

        def step(self, t_s, sensors, cmd):
            cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa

    res = run(Scenario(speed_kmh=40.0, road="mu=0.5", max_time_s=8.0),
              RunOptions(controller=Coast()))
    assert res.summary["controller"] == "my_coast"
    from rrd_helpers import _read_static

    from mjcoop.outputs import rerun as rerun_log

    path = rerun_log.save_rrd(res, tmp_path / "custom.rrd")
    text = _read_static(path, "/info/summary", "TextDocument:text")[0]
    assert "| controller | my_coast |" in text
