"""Acceptance of the conventional ABS baseline (controllers/abs.py, issue 4 part 1).

References are independent of the controller's own output: the UN R13-H Annex 6
adhesion-utilisation minimum (0.75), the 15 km/h lock criterion of mjcoop.sim.summary, the
Burckhardt curves of mjcoop.inputs.road (peak and locked-wheel mu), the valve-rate ranges the
issue asks for (build 300-1000 bar/s, dump 1000-2000 bar/s at full difference, a few ms
of switching delay), and the simulator's true vehicle speed for the ECU's estimate.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.abs import BAR, PHASE_DUMP, AbsController, AbsParams
from controllers.modulator import HydraulicModulator, ModulatorParams
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
from mjcoop.inputs.road import surface
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.controller import Commands, ControllerContext, Sensors
from mjcoop.sim.loop import run

SURFACES = ["dry_asphalt", "wet_asphalt", "dry_cobblestone", "wet_cobblestone", "snow", "ice",
            "mu=0.5"]
R13H_MIN_ADHESION_UTILISATION = 0.75
"""UN R13-H Annex 6, 1.1.2: an ABS must use at least 75 % of the available adhesion."""
LOCK_SPEED_MPS = 15.0 / 3.6

_RUNS: dict[str, object] = {}


def abs_run(road: str):
    """Full braking (the default 1.5 g demand) from 100 km/h with the ``abs`` controller
    by name (through mjcoop.sim.controller.make_controller); each road runs once per session."""
    if road not in _RUNS:
        _RUNS[road] = run(Scenario(speed_kmh=100.0, road=road, controller="abs"))
    return _RUNS[road]


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("road", SURFACES)
def test_no_wheel_locks_above_15_kmh(road):
    res = abs_run(road)
    s = res.summary
    assert s["stopped"]
    assert s["controller"] == "abs"
    assert not any(s["wheel_locked"].values()), s["wheel_locked"]
    # independent of the summary's bookkeeping: no wheel circumference below 0.5 m/s for
    # 0.1 s while the car is faster than 15 km/h
    tr = res.traces
    fast = tr["vehicle_speed_mps"] > LOCK_SPEED_MPS
    slow_wheel = fast[:, None] & (np.abs(tr["wheel_linear_speed_mps"]) < 0.5)
    dt = res.scenario.vehicle.sim.timestep_s
    for i in range(4):
        assert _longest_run(slow_wheel[:, i]) * dt <= 0.1


@pytest.mark.parametrize("road", SURFACES)
def test_adhesion_utilisation_meets_r13h(road):
    s = abs_run(road).summary
    assert s["adhesion_utilisation"] >= R13H_MIN_ADHESION_UTILISATION
    assert s["efficiency"] >= R13H_MIN_ADHESION_UTILISATION
    # and it must not beat the ideal brake by more than the ideal's own approximations
    assert s["efficiency"] <= 1.02


@pytest.mark.parametrize("road", SURFACES)
def test_straight_stop_keeps_the_project_s_efficiency(road):
    """Issue 11, item 4: the stability functions keep the straight-road result of the
    README's table, ABS efficiency at least 0.80 on every surface from 100 km/h."""
    assert abs_run(road).summary["efficiency"] >= 0.80


@pytest.mark.parametrize("road", ["mu=0.5", "dry_asphalt", "snow"])
def test_beats_locked_wheels(road):
    """A working ABS decelerates better than locked wheels can: its mean deceleration
    exceeds the sliding value mu(1) g of the Burckhardt curve."""
    s = abs_run(road).summary
    assert s["mean_decel_g"] > surface(road).slide_mu


def test_paper_test_slip_cycles_like_an_abs():
    """Paper 4.1 (100 km/h, mu = 0.5): the ABS cycles the slip (the paper: 20-30 % early)
    and the wheel speeds oscillate; a threshold ABS must probe past the curve's peak slip
    in every cycle. We ask for repeated dumps on every wheel, a front slip that crosses
    the peak slip again and again in the first 2 s, an early mean slip in the 5-35 % band
    and an efficiency better than the locked-wheel ratio mu(1)/mu_peak."""
    res = abs_run("mu=0.5")
    tr, ct = res.traces, res.controller_traces
    t = tr["time_s"]
    t0 = res.scenario.brake_start_s
    peak_slip = surface("mu=0.5").peak_slip
    phase = ct["abs_phase"]
    for i in range(4):
        dumps = np.count_nonzero(np.diff((phase[:, i] == PHASE_DUMP).astype(int)) == 1)
        assert dumps >= 5
    early = (t > t0 + 0.2) & (t < t0 + 2.0)
    slip_f = tr["slip"][early, 0]
    crossings = np.count_nonzero(np.diff((slip_f > peak_slip).astype(int)) == 1)
    assert crossings >= 3
    assert 0.05 <= slip_f.mean() <= 0.35
    s = res.summary
    assert s["efficiency"] > surface("mu=0.5").slide_mu / surface("mu=0.5").peak_mu


def test_reference_speed_estimate_tracks_the_car():
    """The ECU's own reference speed (never the true speed) stays within a few per cent of
    the true vehicle speed at high speed and within 25 % down to 15 km/h."""
    res = abs_run("mu=0.5")
    v = res.traces["vehicle_speed_mps"]
    t = res.traces["time_s"]
    ref = res.controller_traces["ref_speed_mps"]
    after = t > res.scenario.brake_start_s
    high = after & (v > 20.0)
    low = after & (v > LOCK_SPEED_MPS)
    assert np.all(np.abs(ref[high] - v[high]) <= 0.05 * v[high])
    assert np.all(np.abs(ref[low] - v[low]) <= 0.25 * v[low])


def test_caliper_never_exceeds_master_and_booster_gets_the_pedal():
    res = abs_run("dry_asphalt")
    tr = res.traces
    master = tr["booster_pressure_pa"]
    ratio = np.array([1.0, 1.0, *[res.scenario.vehicle.brake.rear_pressure_ratio] * 2])
    assert np.all(tr["caliper_pressure_pa"] <= master[:, None] * ratio + 0.01 * BAR)
    braking = tr["time_s"] > res.scenario.brake_start_s + 0.01
    cmd = tr["booster_pressure_cmd_pa"][braking]
    assert np.ptp(cmd) < 1.0 and cmd[0] > 50 * BAR  # the 1.5 g pedal, held
    assert np.all(tr["motor_torque_cmd_nm"] == 0.0)


def test_ecu_runs_every_5_ms_and_publishes_its_signals():
    res = abs_run("wet_asphalt")
    ct = res.controller_traces
    for name, n in (("abs_phase", 4), ("ref_speed_mps", 1), ("slip_est", 4)):
        assert name in ct
        assert (ct[name].shape[1] if ct[name].ndim == 2 else 1) == n
    assert set(np.unique(ct["abs_phase"])) <= {0.0, 1.0, 2.0, 3.0}
    assert {1.0, 2.0, 3.0} <= set(np.unique(ct["abs_phase"]))
    # the ECU signals change only on its 5 ms grid (the controller itself is called
    # every 1 ms for the hydraulics)
    t = res.traces["time_s"]
    changed = np.flatnonzero(np.any(np.diff(ct["slip_est"], axis=0) != 0.0, axis=1)) + 1
    ticks = np.round(t[changed] / 0.001).astype(int)
    assert changed.size > 100
    assert np.unique(ticks % 5).size == 1
    assert AbsController.period_s == pytest.approx(0.001)
    assert AbsParams().ecu_period_s == pytest.approx(0.005)


# --------------------------------------------------------------------------- no truth
def _context():
    return ControllerContext(vehicle=VehicleParams(), rolling_radius_m=0.296,
                             physics_timestep_s=0.001)


def _scripted_sensors(n=1500, lock_from=400):
    """A hand-made sequence, no simulator: 100 km/h, the car decelerating at 0.5 g, the
    pedal at 90 bar from step 50, the master following at 1000 bar/s; from ``lock_from``
    the front-left wheel decelerates at 3 g (a wheel running into lock), the others roll
    with the car."""
    r = 0.296
    seq = []
    v = 27.8
    wfl = v / r
    p_master = 0.0
    for k in range(n):
        braking = k >= 50
        if braking:
            v -= 0.5 * GRAVITY_MPS2 * 0.001
            p_master = min(p_master + 1000.0 * BAR * 0.001, 90.0 * BAR)
        if k >= lock_from:
            wfl = max(wfl - 3.0 * GRAVITY_MPS2 * 0.001 / r, 0.0)
        else:
            wfl = v / r
        w = np.array([wfl, v / r, v / r, v / r])
        seq.append(Sensors(wheel_speed_rad_s=w, booster_pressure_pa=p_master,
                           accel_x_mps2=-0.5 * GRAVITY_MPS2 if braking else 0.0,
                           demand_decel_mps2=1.5 * GRAVITY_MPS2 if braking else 0.0,
                           pedal_pressure_pa=90.0 * BAR if braking else 0.0))
    return seq


def _play(seq):
    ctrl = AbsController()
    ctrl.reset(_context())
    cmd = Commands()
    out = []
    for k, s in enumerate(seq):
        ctrl.step(k * 0.001, s, cmd)
        out.append((cmd.booster_pressure_cmd_pa, *cmd.caliper_pressure_pa,
                    *cmd.motor_torque_cmd_nm, *ctrl.signals))
    return np.array(out), ctrl


def test_commands_depend_only_on_the_sensor_sequence():
    seq = _scripted_sensors()
    a, ctrl = _play(seq)
    b, _ = _play(seq)
    np.testing.assert_array_equal(a, b)  # deterministic in the sensors alone
    booster, cal, motor = a[:, 0], a[:, 1:5], a[:, 5:9]
    master = np.array([s.booster_pressure_pa for s in seq])
    pedal = np.array([s.pedal_pressure_pa for s in seq])
    np.testing.assert_array_equal(booster, pedal)
    assert np.all(motor == 0.0)
    assert np.all(cal <= master[:, None] + 1e-6)
    # the wheel running into lock is dumped; the rolling ones keep the master pressure
    sl = ctrl.signal_slices()
    phase = a[:, 9 + sl["abs_phase"][0].start: 9 + sl["abs_phase"][0].stop]
    assert np.any(phase[:, 0] == PHASE_DUMP)
    assert cal[-1, 0] < 0.2 * cal[399, 0]
    assert np.all(cal[-1, 1:] > 0.95 * 90.0 * BAR)
    ref = a[:, 9 + sl["ref_speed_mps"][0].start]
    v_true = np.array([s.wheel_speed_rad_s[1] * 0.296 for s in seq])
    assert np.all(np.abs(ref[60:] - v_true[60:]) < 0.05 * v_true[60:])


def test_a_changed_sensor_changes_the_commands():
    """The same sequence with the front-left wheel healthy: no dump, full pressure."""
    seq = _scripted_sensors(lock_from=10**9)
    a, _ = _play(seq)
    assert np.all(a[-1, 1:5] > 0.95 * 90.0 * BAR)


FORBIDDEN = ("mujoco", "mjcoop.plant.tire", "mjcoop.inputs.road", "mjcoop.sim.loop", "mjcoop.plant.model",
             "mjcoop.sim.summary", "mjcoop.sim.result", "mjcoop.plant.chain", "mjcoop.inputs.scenario",
             "mjcoop.sim.callback", "mjcoop.sim.recorder", "mjcoop.sim.checks")


def test_module_imports_nothing_of_the_simulator():
    src = Path(__file__).resolve().parents[2] / "controllers" / "abs.py"
    tree = ast.parse(src.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module or "")
    for name in names:
        assert not any(name == f or name.startswith(f + ".") for f in FORBIDDEN), name
    assert names <= {"__future__", "math", "dataclasses", "numba", "numpy", "mjcoop.sim.controller",
                     "mjcoop.sim.native_step", "mjcoop.plant.native", "mjcoop.inputs.params",
                     "mjcoop.errors", "controllers.modulator"}, names


# --------------------------------------------------------------------------- modulator
def _unit(**kw):
    m = HydraulicModulator(ModulatorParams(**kw))
    m.reset(0.001)
    return m


def _steps(m, n, master):
    out = []
    for _ in range(n):
        m.step(0.001, master)
        out.append(list(m.pressure))
    return np.array(out)


def test_modulator_build_and_dump_rates_in_the_issue_ranges():
    m = _unit()
    p = _steps(m, 400, 100.0 * BAR)  # inlet open (rest state), empty caliper
    rate0 = np.max(np.diff(p[:, 0])) / 0.001 / BAR
    assert 300.0 <= rate0 <= 1000.0  # bar/s at full difference
    assert np.all(p <= 100.0 * BAR)  # never above the master
    assert p[-1, 0] == pytest.approx(100.0 * BAR, rel=1e-6)
    # orifice: the rate scales with sqrt of the difference
    i = int(np.argmax(p[:, 0] > 75.0 * BAR))
    rate_25 = (p[i + 1, 0] - p[i, 0]) / 0.001
    diff = 100.0 * BAR - 0.5 * (p[i, 0] + p[i + 1, 0])
    assert rate_25 == pytest.approx(rate0 * BAR * math.sqrt(diff / (100.0 * BAR)), rel=0.05)
    for c in range(4):
        m.inlet_cmd[c] = False
        m.outlet_cmd[c] = True
    q = _steps(m, 200, 100.0 * BAR)
    dump0 = -np.min(np.diff(q[:, 0])) / 0.001 / BAR
    assert 1000.0 <= dump0 <= 2000.0
    assert q[-1, 0] < 1.0 * BAR  # down to the accumulator


def test_modulator_valve_delay_hold_pulse_and_check_valve():
    m = _unit(valve_delay_s=0.003)
    _steps(m, 30, 60.0 * BAR)
    p0 = m.pressure[0]
    m.inlet_cmd[0] = False  # hold: the inlet closes 3 ms later
    p = _steps(m, 10, 90.0 * BAR)[:, 0]
    assert p[1] > p0 and p[2] > p[1]  # still open for the delay
    assert np.all(p[4:] == p[4])  # then held
    held = p[-1]
    # a 2 ms build pulse: a step of k sqrt(dP) x 2 ms, then held again
    m.inlet_cmd[0] = True
    _steps(m, 2, 90.0 * BAR)
    m.inlet_cmd[0] = False
    p = _steps(m, 10, 90.0 * BAR)[:, 0]
    k = 800.0 * BAR / math.sqrt(100.0 * BAR)
    expect = k * math.sqrt(90.0 * BAR - held) * 0.002
    assert p[-1] - held == pytest.approx(expect, rel=0.05)
    assert np.all(p[4:] == p[-1])
    # the master falls below the held caliper: the check valve lets it follow
    p = _steps(m, 200, 20.0 * BAR)[:, 0]
    assert p[-1] == pytest.approx(20.0 * BAR, rel=1e-3)
    assert np.all(p <= max(p[0], held + expect) + 1.0)


def _longest_run(mask):
    best = cur = 0
    for x in mask:
        cur = cur + 1 if x else 0
        best = max(best, cur)
    return best
