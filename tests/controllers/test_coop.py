"""Cooperative controller (controllers/coop.py): acceptance against independent
references: the physical limit (computed from the parameters alone, mjcoop.sim.summary), the
Burckhardt curves' own peaks, the issue's thresholds, and closed-form checks of the
observer and of eq 20 and 22. Never the controller's own earlier output."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from replay_helpers import assert_replays, recording

from controllers.coop import SIGNAL_LAYOUT, CoopController, ideal_rear_force, pressure_command_pa
from controllers.estimators import SH_SLIP99, observer_step, pi_observer_design, shape_table
from mjcoop.errors import InputError
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import BURCKHARDT, surface
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.controller import Commands, ControllerContext, Sensors
from mjcoop.sim.loop import RunOptions, run

ROOT = Path(__file__).resolve().parents[2]
P = VehicleParams()
SURFACES = tuple(BURCKHARDT) + ("mu=0.5",)
FAST_KMH = 15.0


@pytest.fixture(scope="module")
def full_stops():
    """One full-braking (1.5 g demand) coop stop from 100 km/h per surface."""
    return {road: run(Scenario(speed_kmh=100.0, road=road, controller="coop"))
            for road in SURFACES}


def _window(res, delay_s=0.5):
    t = res.time_s
    v = res.traces["vehicle_speed_mps"]
    return (t >= res.scenario.brake_start_s + delay_s) & (v > FAST_KMH / 3.6)


@pytest.mark.parametrize("road", SURFACES)
def test_stops_within_physical_limit_over_0_9(full_stops, road):
    """The users' way: pytest on stopping time. efficiency >= 0.90 <=> t <= t_limit / 0.9,
    t_limit being the ideal brake's stop (every wheel at its curve's peak, eq 14-15)."""
    s = full_stops[road].summary
    assert s["stopped"]
    assert s["stopping_time_s"] <= s["physical_limit_time_s"] / 0.90
    assert s["efficiency"] >= 0.90
    assert not any(s["wheel_locked"].values()), s["wheel_locked"]


@pytest.mark.parametrize("road", ["dry_asphalt", "wet_asphalt", "mu=0.5", "snow"])
def test_mu_estimate_tracks_the_true_peak(full_stops, road):
    """mu_est from 0.5 s after braking starts to 15 km/h, averaged per axle, within 0.1
    of the peak of the road's Burckhardt curve (closed form, mjcoop.inputs.road.Surface)."""
    res = full_stops[road]
    win = _window(res)
    assert win.sum() > 200
    mu = res.controller_traces["mu_est"][win]
    peak = surface(road).peak_mu
    assert mu[:, :2].mean() == pytest.approx(peak, abs=0.1)
    assert mu[:, 2:].mean() == pytest.approx(peak, abs=0.1)


def test_paper_case_slip_stays_below_15_percent(full_stops):
    """Paper 4.2: 'the slip ratio was less than 15 % for both the front and rear wheels'
    (100 km/h, mu = 0.5, demand above the road's limit)."""
    s = full_stops["mu=0.5"].summary
    assert max(s["max_slip"].values()) < 0.15, s["max_slip"]


def test_speed_estimate_is_the_controllers_own_and_close(full_stops):
    """The controller's speed (accelerometer + wheels) against the plant's true speed."""
    res = full_stops["mu=0.5"]
    win = _window(res, 0.0)
    err = res.controller_traces["speed_est_mps"][win] - res.traces["vehicle_speed_mps"][win]
    assert np.abs(err).max() < 0.3


def test_demand_below_the_limit_is_met_mostly_by_regeneration():
    """0.3 g on dry asphalt (limit 1.17): the car decelerates at the demand (the
    summary's mean deceleration, measured on the plant) and the motors recover more than
    half the kinetic energy 1/2 m v0^2 (never more than all of it)."""
    res = run(Scenario(speed_kmh=100.0, road="dry_asphalt", demand_g=0.3, controller="coop"))
    s = res.summary
    assert s["mean_decel_g"] == pytest.approx(0.3, abs=0.01)
    tr = res.traces
    power = np.clip(-tr["motor_torque_nm"] * P.motor.gear_ratio * tr["wheel_speed_rad_s"],
                    0.0, None).sum(axis=1)
    energy = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(res.time_s)))
    v0 = res.traces["vehicle_speed_mps"][0]
    kinetic = 0.5 * P.chassis.mass_kg * v0**2
    assert 0.5 * kinetic < energy < kinetic
    assert max(s["max_slip"].values()) < 0.05


Recorder = recording(CoopController)
"""Copies every Sensors snapshot and the commands the controller gave."""


def test_replayed_sensors_give_identical_commands_outside_the_simulator():
    """The commands are a function of the Sensors sequence alone: a fresh controller fed
    the recorded sensors, with no simulation running, repeats them bit for bit. A
    controller that peeked at simulator truth (road mu, true speed, tyre forces) would
    not."""
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="coop", max_time_s=1.5)
    rec = Recorder()
    run(sc, RunOptions(controller=rec))
    assert_replays(rec, CoopController())


FORBIDDEN = ("mujoco", "mjcoop.plant.tire", "mjcoop.sim.loop", "mjcoop.plant.model", "mjcoop.plant.chain",
             "mjcoop.sim.summary", "mjcoop.sim.result", "mjcoop.sim.callback", "mjcoop.sim.recorder",
             "mjcoop.sim.checks")
ROAD_ALLOWED = {"BURCKHARDT", "SCALED_BASE"}


@pytest.mark.parametrize("path", sorted((ROOT / "controllers").glob("*.py")),
                         ids=lambda p: p.name)
def test_controllers_import_no_simulator(path):
    """Controllers may use calibration data (mjcoop.inputs.params, the Figure 11 coefficient
    table of mjcoop.inputs.road) but nothing that holds or computes simulator truth."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                mod = "controllers." + mod if mod else "controllers"
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
            if mod == "mjcoop.inputs.road":
                bad = {a.name for a in node.names} - ROAD_ALLOWED
                assert not bad, f"{path.name} imports {bad} from mjcoop.inputs.road"
            if mod == "mjcoop":
                bad = {a.name for a in node.names} & {"tire", "loop", "model", "road"}
                assert not bad, f"{path.name} imports {bad} from mjcoop"
        else:
            continue
        for n in names:
            for f in FORBIDDEN:
                assert n != f and not n.startswith(f + "."), f"{path.name} imports {n}"


def test_pi_observer_recovers_a_known_force_on_a_decelerating_wheel():
    """Closed loop of eq 7 and the observer (eq 8-9): with a constant road force on a
    wheel decelerating at 40 rad/s^2 the estimate converges to that force (type-2
    observer: no bias on a ramp), within 0.1 % after 0.1 s."""
    j = P.tire.wheel_inertia_kgm2 + P.motor.gear_ratio**2 * P.motor.rotor_inertia_kgm2
    r, dt = 0.296, 0.002
    l0, _l1, ad, bd = pi_observer_design(j, r, 100.0, 0.8, dt)
    f_true = -2000.0  # forward positive: a braking tyre
    u = -r * (-f_true) - 40.0 * j  # N T_m - T_b giving dw/dt = -40 rad/s^2 with F
    w, wh, ig = 90.0, 90.0, 0.0
    for _ in range(60):
        f, wh, ig = observer_step(w, u, wh, ig, ad[0, 0], ad[0, 1], ad[1, 0], ad[1, 1],
                                  bd[0, 0], bd[0, 1], bd[1, 0], bd[1, 1], l0)
        w += dt * (u - r * f_true) / j
    assert f == pytest.approx(f_true, rel=1e-3)


def test_ideal_braking_curve_eq20_puts_both_axles_at_the_limit():
    """Eq 20 against eq 14-18 directly: at a = mu g (no road load) both axles brake with
    mu times their normal load, and eq 20 maps the front force to the rear one."""
    c = P.chassis
    mg = c.mass_kg * GRAVITY_MPS2
    for mu in (0.05, 0.2, 0.5, 0.8, 1.17):
        fzf = mg / c.wheelbase_m * (c.cg_to_rear_m + c.cg_height_m * mu)
        fzr = mg / c.wheelbase_m * (c.cg_to_front_m - c.cg_height_m * mu)
        assert ideal_rear_force(mu * fzf, P) == pytest.approx(mu * fzr, rel=1e-9)


def test_pressure_command_eq22_holds_the_torque_balance_of_eq6_and_21():
    """Two front calipers at P (eq 6) plus two front motors at T_m_max make F_opt_xf."""
    r, f_opt, t_m = 0.295, 9000.0, 150.0
    p = pressure_command_pa(f_opt, t_m, P, r)
    t_fb = 2.0 * P.brake.front.mu_disk * p * P.brake.front.cylinder_area_m2 \
        * P.brake.front.effective_radius_m
    assert 2.0 * (t_fb + t_m) / r == pytest.approx(f_opt, rel=1e-12)


def test_target_slip_is_near_each_curves_peak():
    """The slip targets the table gives are on the rising side at >= 97 % of the peak
    for every Figure 11 surface (closed form of the Burckhardt curves)."""
    tab = shape_table()
    tu = CoopController().tuning
    for k, name in enumerate(BURCKHARDT):
        s = surface(name)
        target = min(max(tab[k, SH_SLIP99], tu.slip_target_min), tu.slip_target_max)
        assert s.mu(target) >= 0.97 * s.peak_mu, name


def test_signals_and_period():
    sizes = {name: n for name, _unit, n in SIGNAL_LAYOUT}
    for name, n in (("mu_est", 4), ("t_limit_nm", 4), ("fx_hat_n", 4), ("speed_est_mps", 1),
                    ("slip_est", 4), ("p_cmd_pa", 1), ("mode", 1)):
        assert sizes[name] == n
    c = CoopController()
    assert c.name == "coop"
    steps = c.period_s / P.sim.timestep_s
    assert abs(steps - round(steps)) < 1e-9 and round(steps) >= 1


def test_step_runs_standalone_on_a_long_sensor_sequence():
    """The controller steps on sensors alone for 10 s of calls and stays finite (its
    speed is measured by `mjcoop bench --controller coop`, not by a timed test)."""
    c = CoopController()
    c.reset(ControllerContext(vehicle=P, rolling_radius_m=0.296, physics_timestep_s=0.001))
    s, cmd = Sensors(), Commands()
    s.wheel_speed_rad_s[:] = 90.0
    s.demand_decel_mps2 = 14.7
    n = 5000
    for k in range(n):
        s.wheel_speed_rad_s[:] = 90.0 - 0.01 * k
        c.step(k * c.period_s, s, cmd)
        assert math.isfinite(cmd.booster_pressure_cmd_pa)
        assert np.all(np.isfinite(cmd.motor_torque_cmd_nm))


@pytest.mark.parametrize("key, value", [("booster_shaping_rad_s", -1.0),
                                        ("booster_shaping_rad_s", 420.0),
                                        ("booster_shaping_rate_pa_s", 0.0),
                                        ("radius_watch_fraction", 1.0),
                                        ("radius_reapply_s", -0.1)])
def test_coop_refuses_shaping_and_watch_options_outside_their_range(key, value):
    """A negative shaping frequency (an unstable reference), a slope limit of zero (the
    pressure never rises), a drift watch that starts at standstill and a negative
    give-back time are refused, naming the option (the CLI turns InputError into one
    line and exit status 2)."""
    with pytest.raises(InputError, match=f"controller.{key}: must be"):
        CoopController.from_options({key: value})


def test_the_shaping_bound_is_where_its_euler_step_stays_stable():
    """booster_shaping_rad_s is accepted below 0.8 / period: the reference's update
    (semi-implicit Euler of a critically damped second-order system at the period) has
    its eigenvalues inside the unit circle there, and outside a little above (0.85)."""
    def radius(x):  # x = w_f dt; state (reference, its rate times dt)
        a = np.array([[1.0 - x * x, 1.0 - 2.0 * x], [-x * x, 1.0 - 2.0 * x]])
        return max(abs(np.linalg.eigvals(a)))

    dt = CoopController.period_s
    bound = 0.8 / dt
    assert radius(bound * dt) < 1.0 < radius(0.85)
    CoopController.from_options({"booster_shaping_rad_s": 0.99 * bound})
    with pytest.raises(InputError, match="booster_shaping_rad_s"):
        CoopController.from_options({"booster_shaping_rad_s": bound})


@pytest.mark.parametrize("demand_mps2", [2.0, 4.0, 6.0])
def test_braking_in_a_turn_gives_the_demanded_deceleration(demand_mps2):
    """ISO 7975's manoeuvre: a steady 100 m circle at 5 m/s^2 on dry asphalt, steering
    held, then a braking demand. The friction ellipse leaves sqrt((mu g)^2 - a_y^2) =
    10.3 m/s^2 for braking (peak mu 1.17), so every demand here is reachable and the
    controller must give it (within 10 %, over 0.5-1.5 s after the brake application,
    once the booster has built up). coop's yaw reference used to be capped at the yaw
    rate its cautious starting mu estimate allowed (0.15 g): the yaw control then steered
    the car out of the turn and took the braking off (1.45 m/s^2 at every demand). Until
    issue 12's ninth session 6 m/s^2 gave 5.18: the inner wheels' mu estimates fell
    (combined slip), the braking targets' left/right difference entered the yaw
    reference and the yaw control turned the car out of the circle (now that difference
    counts only on a split road, ``yaw_moment_split_only``)."""
    p = VehicleParams()
    v0 = math.sqrt(5.0 * 100.0)
    sc = Scenario(speed_kmh=3.6 * (v0 + 1.2), road="dry_asphalt", controller="coop",
                  demand_g=demand_mps2 / GRAVITY_MPS2, brake_start_s=4.0, max_time_s=6.0,
                  steering=((0.0, 0.0), (1.0, 1.0 * p.chassis.wheelbase_m / 100.0 * 1.07)))
    res = run(sc)
    tr = res.traces
    t = tr["time_s"]
    k = int(np.searchsorted(t, 4.0))
    ay = float(np.mean((tr["yaw_rate_rad_s"] * tr["ground_speed_mps"])[k - 100:k]))
    assert 4.0 < ay < 6.0  # the turn it brakes in
    i, j = np.searchsorted(t, [4.5, 5.5])
    decel = -(tr["ground_speed_mps"][j] - tr["ground_speed_mps"][i]) / (t[j] - t[i])
    assert decel == pytest.approx(demand_mps2, rel=0.10)


@pytest.mark.parametrize("profile", [16000.0, 5000.0, 0.0, [[0.0, 16000.0], [2.0, 0.0]]],
                         ids=["16kW", "5kW", "0W", "16kW-to-0W-at-2s"])
def test_a_battery_that_takes_less_regeneration_hands_the_braking_to_the_booster(profile):
    """Issue 16: coop reads the battery's regenerative limit (a sensor signal that may
    change during the run) and asks the booster for what the motors may no longer give:
    efficiency >= 0.93 on mu = 0.5 from 100 km/h for each limit; the motors' power never
    beyond the limit by more than 2 % (1 W at 0 W)."""
    from mjcoop.inputs.scenario import from_dict

    res = run(from_dict({"speed_kmh": 100.0, "controller": "coop", "road": "mu=0.5",
                         "battery": {"regen_limit_w": profile}}))
    s = res.summary
    assert s["outcome"] == "stopped"
    assert s["efficiency"] >= 0.93, s["efficiency"]
    tr = res.traces
    gear = VehicleParams().motor.gear_ratio
    power = -tr["motor_torque_nm"] * gear * tr["wheel_speed_rad_s"]  # > 0 regenerating
    limit = tr["regen_limit_w"][:, None]
    assert (power <= limit * 1.02 + 1.0).all()
