"""Low-speed tyre forces against the road's own curve (issue 10, item 4).

A locked wheel slides: the road gives mu(1) F_z, the Burckhardt curve's value at slip 1,
computed here from the published coefficients, not from mjcoop's Surface class. The
wheels are locked as a brake holds them, through the spin joints' friction loss, from
the first instant (the car coasts in at the given speed with its wheels stopped), so the
whole stop is a locked-wheel stop down to standstill and beyond.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjcoop.channels import split_rows
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import Road
from mjcoop.inputs.scenario import Scenario
from mjcoop.plant import model as model_mod
from mjcoop.sim.callback import PassiveCallback, exclusive
from mjcoop.sim.loop import run

P = VehicleParams()
M = P.chassis.mass_kg
B_AERO = 0.5 * P.chassis.air_density_kgm3 * P.chassis.drag_coefficient * P.chassis.frontal_area_m2
# Burckhardt (c1, c2, c3), the widely published coefficients; mu=0.5 is the wet-asphalt
# curve scaled to a 0.5 peak
DRY = (1.2801, 23.99, 0.52)
WET = (0.857, 33.822, 0.347)
SNOW = (0.1946, 94.129, 0.0646)


def burckhardt(c, s):
    c1, c2, c3 = c
    return c1 * (1.0 - np.exp(-c2 * s)) - c3 * s


def scaled(c, peak):
    """The curve ``c`` scaled to the given peak (the peak from d mu / d s = 0)."""
    c1, c2, c3 = c
    k = peak / burckhardt(c, math.log(c1 * c2 / c3) / c2)
    return (k * c1, c2, k * c3)


CURVES = {"dry_asphalt": DRY, "mu=0.5": scaled(WET, 0.5), "snow": SNOW}


def locked_stop(speed_mps: float, road: str, seconds: float):
    """The car at ``speed_mps`` with its four wheels held by the brakes from t = 0; the
    recorder's traces over ``seconds``."""
    car = model_mod.build()
    m = car.model
    d = mujoco.MjData(m)
    n = int(round(seconds / car.timestep_s))
    tire = PassiveCallback(car, d, Road.uniform(road), n_rows=n + 2)
    with exclusive(), tire:
        model_mod.initial_state(car, d, speed_mps)
        d.qvel[car.spin_dofs] = 0.0
        m.dof_frictionloss[car.spin_dofs] = 3000.0  # far above mu F_z r: the wheels stay put
        for _ in range(n):
            mujoco.mj_step(m, d)
        qvel = d.qvel.copy()
    tr = split_rows(tire.rec[:tire.rows])
    tr["final_qvel"] = qvel
    return tr


_CACHE: dict = {}


def stop(speed_mps, road, seconds):
    key = (speed_mps, road, seconds)
    if key not in _CACHE:
        _CACHE[key] = locked_stop(speed_mps, road, seconds)
    return _CACHE[key]


def crossing(t, v, level):
    """Time at which the falling ``v`` first crosses ``level`` (linear interpolation)."""
    k = int(np.argmax(v < level))
    assert k > 0, f"never below {level}"
    return t[k - 1] + (v[k - 1] - level) / (v[k - 1] - v[k]) * (t[k] - t[k - 1])


def sliding_time(mu, v0, v1):
    """m dv/dt = -mu m g - b v^2 from v0 to v1."""
    a = mu * M * GRAVITY_MPS2
    k = math.sqrt(B_AERO / a)
    return M / math.sqrt(a * B_AERO) * (math.atan(v0 * k) - math.atan(v1 * k))


def test_locked_wheel_deceleration_from_5_mps_is_the_sliding_value():
    """Dry asphalt, wheels locked from 5 m/s: the mean deceleration down to 0.5 m/s is
    the curve's value at slip 1 (0.760 g; the aerodynamic drag adds 0.0005 g at most)."""
    mu1 = burckhardt(DRY, 1.0)
    assert mu1 == pytest.approx(0.7601, abs=1e-4)
    tr = stop(5.0, "dry_asphalt", 1.2)
    t, v = tr["time_s"], tr["vehicle_speed_mps"]
    assert v[0] == pytest.approx(5.0)
    t_half = crossing(t, v, 0.5)
    decel = (5.0 - 0.5) / t_half
    decel_ref = (5.0 - 0.5) / sliding_time(mu1, 5.0, 0.5)
    assert decel == pytest.approx(decel_ref, rel=0.03)


def test_locked_wheel_deceleration_in_a_full_stop_from_100_kmh():
    """The same window of a locked stop from 100 km/h through the step loop."""
    mu1 = burckhardt(DRY, 1.0)
    res = run(Scenario(speed_kmh=100.0, road="dry_asphalt", controller="none"))
    assert all(res.summary["wheel_locked"].values())
    t, v = res.time_s, res.traces["vehicle_speed_mps"]
    dt = crossing(t, v, 0.5) - crossing(t, v, 5.0)
    assert (5.0 - 0.5) / dt == pytest.approx((5.0 - 0.5) / sliding_time(mu1, 5.0, 0.5), rel=0.03)


@pytest.mark.parametrize("road", list(CURVES))
@pytest.mark.parametrize("speed_mps", [1.1, 5.0])
def test_a_locked_wheel_takes_no_more_than_the_curve_at_its_slip(road, speed_mps):
    """Every instant of a locked stop from 1.1 m/s (where the old treatment gave
    1.03-1.13 g on dry asphalt) or 5 m/s while the contact patch slides: |F| / F_z at
    most 3 % above mu(kinematic slip), and never above the curve's peak. The kinematic
    slip is that of the contact point, (V - h w_y) / V: V the wheel centre's speed (from
    its recorded path), h the loaded radius from the recorded load and the tyre's
    vertical stiffness, w_y the wheel's rotation rate over the road, its spin plus the
    chassis pitch rate (the wheel turns with the body that carries it as the car dives).
    Where the patch stops sliding (the diving body turning the locked wheel forward at the
    end of a short stop), the force is static friction: bounded by the peak only."""
    c = CURVES[road]
    mu1 = burckhardt(c, 1.0)
    tr = stop(speed_mps, road, 1.5 * speed_mps / (mu1 * GRAVITY_MPS2) + 0.3)
    t = tr["time_s"]
    fz = tr["fz_n"]
    v_wheel = np.gradient(tr["wheel_x_m"], t, axis=0)
    h = P.tire.radius_m - fz / P.tire.vertical_stiffness_npm
    w_y = tr["wheel_speed_rad_s"] + np.gradient(tr["pitch_rad"], t)[:, None]
    sliding_mps = v_wheel - h * w_y
    moving = (t > 0.0)[:, None] & (v_wheel > 0.02) & (fz > 100.0)
    sliding = moving & (sliding_mps > 0.02)
    assert sliding.sum() > 400
    slip = sliding_mps / np.where(moving, v_wheel, 1.0)
    ratio = np.hypot(tr["fx_n"], tr["fy_n"]) / np.maximum(fz, 1.0)
    allowed = burckhardt(c, np.clip(slip, 0.0, 1.0))
    s_peak = math.log(c[0] * c[1] / c[2]) / c[1]
    assert ratio[moving].max() <= burckhardt(c, s_peak) * (1.0 + 1e-9) + 1e-9
    worst = np.max(ratio[sliding] - 1.03 * allowed[sliding])
    assert worst <= 0.0, f"{worst:.3f} above 1.03 mu(slip)"


def test_a_car_stopped_on_locked_wheels_comes_to_rest_and_stays():
    """After a locked stop from 5 m/s on dry asphalt: the wheels move back after the stop
    by no more than the carcass deflection at the sliding force (relaxation length times
    mu(1) / slip stiffness per load) plus the locked wheel rolling back with the body as
    it pitches out of its dive and rocks (loaded radius times the pitch swing after the
    stop); within 3 s
    everything is at rest, the tyre forces have died out and the car stays put."""
    tr = stop(5.0, "dry_asphalt", 4.5)
    t, v = tr["time_s"], tr["vehicle_speed_mps"]
    k = int(np.argmax(v < 1e-3))
    assert t[k] < 1.0
    slope = DRY[0] * DRY[1] - DRY[2]
    carcass = P.tire.relaxation_length_m * burckhardt(DRY, 1.0) / slope
    h = P.tire.radius_m - tr["fz_n"][k] / P.tire.vertical_stiffness_npm
    pitch = tr["pitch_rad"][k:]
    allowed = carcass + h * (pitch[0] - pitch.min())
    back = tr["wheel_x_m"][k] - tr["wheel_x_m"][k:].min(axis=0)
    np.testing.assert_array_less(back, 1.2 * allowed)
    later = t > t[k] + 3.0
    assert later.sum() > 400
    x = tr["wheel_x_m"][later]
    assert np.ptp(x, axis=0).max() < 1e-4  # 0.1 mm: no creep
    assert np.abs(tr["fx_n"][later]).max() < 0.01 * P.chassis.mass_kg * GRAVITY_MPS2 / 4
    assert np.abs(tr["final_qvel"]).max() < 1e-3
