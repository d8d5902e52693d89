"""Plant acceptance: each test compares the simulation with an independent reference
(analytic formula, eq 14-15, the Burckhardt curve), never with its own earlier output."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.controller import Commands, Controller, Sensors
from mjcoop.sim.loop import RunOptions, run

P = VehicleParams()
M = P.chassis.mass_kg
B_AERO = 0.5 * P.chassis.air_density_kgm3 * P.chassis.drag_coefficient * P.chassis.frontal_area_m2


def brake_start_index(res):
    return int(np.searchsorted(res.time_s, res.scenario.brake_start_s - 1e-9))


@pytest.mark.parametrize("road", ["ice", "snow", "mu=0.5"])
def test_locked_wheel_stopping_distance_matches_analytic(road):
    """m dv/dt = -mu_slide m g - b v^2  =>  x = m / (2 b) ln(1 + b v0^2 / (mu_slide m g))."""
    res = run(Scenario(speed_kmh=100.0, road=road, controller="none"))
    s = res.summary
    assert s["stopped"] and all(s["wheel_locked"].values())
    v0 = res.traces["vehicle_speed_mps"][brake_start_index(res)]
    mu_slide = surface(road).mu(1.0)
    x_ref = M / (2 * B_AERO) * math.log(1 + B_AERO * v0**2 / (mu_slide * M * GRAVITY_MPS2))
    assert s["stopping_distance_m"] == pytest.approx(x_ref, rel=0.03)


def test_normal_loads_follow_eq_14_15_in_steady_braking():
    """Steady 0.5 g on dry asphalt: axle loads against eq 14-15 with the measured
    deceleration and the aerodynamic road load."""
    res = run(Scenario(speed_kmh=120.0, road="dry_asphalt", demand_g=0.5, controller="none"))
    tr = res.traces
    t = res.time_s
    win = (t > res.scenario.brake_start_s + 1.5) & (t < res.scenario.brake_start_s + 3.0)
    assert win.sum() > 500
    v = tr["vehicle_speed_mps"]
    a_g = -np.gradient(v, t)[win] / GRAVITY_MPS2
    c = P.chassis
    L, h = c.wheelbase_m, c.cg_height_m
    f_load = B_AERO * v[win] ** 2
    fzf_ref = M * GRAVITY_MPS2 / L * (c.cg_to_rear_m + h * a_g) - h / L * f_load
    fzr_ref = M * GRAVITY_MPS2 / L * (c.cg_to_front_m - h * a_g) + h / L * f_load
    fz = tr["fz_n"][win]
    assert a_g.mean() == pytest.approx(0.5, abs=0.08)
    np.testing.assert_allclose(fz[:, 0] + fz[:, 1], fzf_ref, rtol=0.03)
    np.testing.assert_allclose(fz[:, 2] + fz[:, 3], fzr_ref, rtol=0.03)


class SlipRig(Controller):
    """Test rig: holds the front wheels at a target slip with the front calipers, the
    rear wheels roll free and serve as the speed reference (as on a tyre test trailer).
    Loaded radii from the rig's own load estimate: static load plus the load transfer
    of the measured deceleration."""

    name = "slip_rig"
    period_s = 0.001

    def __init__(self, target: float):
        super().__init__()
        self.target = target
        self.integ = np.zeros(2)

    def step(self, t_s, sensors: Sensors, cmd: Commands) -> None:
        w = sensors.wheel_speed_rad_s
        cmd.booster_pressure_cmd_pa = 0.0
        cmd.motor_torque_cmd_nm[:] = 0.0
        cmd.caliper_pressure_pa[2:] = 0.0
        if sensors.demand_decel_mps2 <= 0.0:
            cmd.caliper_pressure_pa[:2] = 0.0
            return
        p = self.ctx.vehicle
        c, t = p.chassis, p.tire
        a = -sensors.accel_x_mps2
        transfer = c.mass_kg * a * c.cg_height_m / c.wheelbase_m / 2.0
        fzf = c.mass_kg * GRAVITY_MPS2 * c.cg_to_rear_m / c.wheelbase_m / 2.0 + transfer
        fzr = c.mass_kg * GRAVITY_MPS2 * c.cg_to_front_m / c.wheelbase_m / 2.0 - transfer
        rf = t.radius_m - fzf / t.vertical_stiffness_npm
        rr = t.radius_m - fzr / t.vertical_stiffness_npm
        w_ref = 0.5 * (w[2] + w[3]) * rr / rf * (1.0 - self.target)
        err = w[:2] - w_ref
        self.integ += err * self.period_s
        torque = 400.0 * err + 20000.0 * self.integ
        tpp = self.ctx.vehicle.brake.front.torque_per_pa
        cmd.caliper_pressure_pa[:2] = np.clip(torque / tpp, 0.0, 160e5)


@pytest.mark.parametrize("road", ["dry_asphalt", "mu=0.5", "snow"])
@pytest.mark.parametrize("target", [0.05, 0.1, 0.2, 0.5])
def test_slip_force_relation_traces_figure_11(road, target):
    sc = Scenario(speed_kmh=120.0, road=road, controller="none", brake_start_s=0.1,
                  max_time_s=1.6)
    res = run(sc, RunOptions(controller=SlipRig(target)))
    tr = res.traces
    t = res.time_s
    slip = tr["slip"][:, :2]
    ratio = -tr["fx_n"][:, :2] / tr["fz_n"][:, :2]
    settled = (t > 0.9)[:, None] & (np.abs(slip - target) < 0.2 * target)
    assert settled.sum() > 200, "the rig did not hold the slip"
    ref = surface(road).mu(slip[settled])
    np.testing.assert_allclose(ratio[settled], ref, rtol=0.03)


def test_coast_down_matches_rolling_and_air_resistance():
    """(m + 4 J / r^2) dv/dt = -f_r m g - b v^2  =>  v(t) = sqrt(A/B) tan(atan(v0 sqrt(B/A))
    - sqrt(A B) t / m_eff)."""
    sc = Scenario(speed_kmh=100.0, road="dry_asphalt", demand_g=0.0, max_time_s=30.0)
    res = run(sc)
    t, v = res.time_s, res.traces["vehicle_speed_mps"]
    j = P.tire.wheel_inertia_kgm2 + P.motor.gear_ratio**2 * P.motor.rotor_inertia_kgm2
    r = P.tire.radius_m - M * GRAVITY_MPS2 / 4 / P.tire.vertical_stiffness_npm
    m_eff = M + 4 * j / r**2
    a = P.tire.rolling_resistance * M * GRAVITY_MPS2
    v0 = v[0]
    ref = math.sqrt(a / B_AERO) * np.tan(
        math.atan(v0 * math.sqrt(B_AERO / a)) - math.sqrt(a * B_AERO) * t / m_eff)
    lost, lost_ref = v0 - v[-1], v0 - ref[-1]
    assert lost_ref > 5.0
    assert lost == pytest.approx(lost_ref, rel=0.03)
    np.testing.assert_allclose(v, ref, rtol=0.03)


@pytest.mark.parametrize("high", ["left", "right"])
def test_split_mu_locked_stop_yaws_toward_high_mu(high):
    hi, lo = surface("dry_asphalt"), surface("ice")
    left, right = (hi, lo) if high == "left" else (lo, hi)
    road = Road((Patch(-math.inf, left, right),))
    res = run(Scenario(speed_kmh=80.0, road=road, controller="none", max_time_s=20.0))
    yaw = res.traces["yaw_rad"]
    k = brake_start_index(res)
    # yaw after 0.5 s of braking: positive (counter-clockwise) means turning left
    turned = yaw[k + 500] - yaw[k]
    assert (turned > math.radians(2.0)) if high == "left" else (turned < -math.radians(2.0))


@pytest.mark.parametrize("demand,road", [(1.5, "mu=0.5"), (0.4, "mu=0.5"), (1.5, "dry_asphalt")])
def test_halving_the_timestep_changes_stopping_distance_under_1_percent(demand, road):
    base = Scenario(speed_kmh=100.0, road=road, demand_g=demand, controller="none")
    fine_vehicle = dataclasses.replace(P, sim=dataclasses.replace(P.sim, timestep_s=0.0005))
    fine = dataclasses.replace(base, vehicle=fine_vehicle)
    d1 = run(base).summary["stopping_distance_m"]
    d2 = run(fine).summary["stopping_distance_m"]
    assert d2 == pytest.approx(d1, rel=0.01)


def test_physical_limit_is_the_analytic_ideal_on_a_uniform_road():
    """Uniform road: the ideal decelerates at mu_peak g + b v^2 / m: closed form."""
    res = run(Scenario(speed_kmh=100.0, road="mu=0.5", controller="none"))
    v0 = res.traces["vehicle_speed_mps"][brake_start_index(res)]
    mu = 0.5
    a, b = mu * M * GRAVITY_MPS2, B_AERO
    v_stop = res.scenario.stop_speed_mps
    t_ref = M / math.sqrt(a * b) * (math.atan(v0 * math.sqrt(b / a)) - math.atan(v_stop * math.sqrt(b / a)))
    x_ref = M / (2 * b) * math.log((a + b * v0**2) / (a + b * v_stop**2))
    s = res.summary
    assert s["physical_limit_time_s"] == pytest.approx(t_ref, rel=1e-4)
    assert s["physical_limit_distance_m"] == pytest.approx(x_ref, rel=1e-4)
    assert s["efficiency"] == pytest.approx(t_ref / s["stopping_time_s"], rel=1e-4)


def test_two_runs_in_one_process_do_not_disturb_each_other():
    import mujoco

    a = Scenario(speed_kmh=60.0, road="snow", controller="none", max_time_s=3.0)
    b = Scenario(speed_kmh=90.0, road="dry_asphalt", demand_g=0.3, max_time_s=3.0)
    first = run(a)
    run(b)
    again = run(a)
    assert mujoco.get_mjcb_passive() is None
    np.testing.assert_array_equal(first.traces["vehicle_speed_mps"], again.traces["vehicle_speed_mps"])
    np.testing.assert_array_equal(first.traces["fx_n"], again.traces["fx_n"])


def test_nested_run_from_the_same_thread_is_refused():
    class Nested(Controller):
        name = "nested"
        period_s = 0.01

        def step(self, t_s, sensors, cmd):
            run(Scenario(speed_kmh=50.0, brake_start_s=0.0, max_time_s=0.1))

    with pytest.raises(RuntimeError, match="another mjcoop run is active"):
        run(Scenario(speed_kmh=50.0, brake_start_s=0.0, max_time_s=0.1), RunOptions(controller=Nested()))
