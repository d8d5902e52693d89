"""The step loop: one scheduler owns time.

Per physics step (``timestep_s``, 1 kHz by default):

1. every controller period: sensors -> controller -> commands (at its rate);
2. every block period: motor block (torque command -> rotor torque), booster block
   (pressure command -> line pressure), caliper pressures -> brake torque (eq 6), steering
   (the open-loop breakpoints, or every driver period the lane-keeping driver's road-wheel
   angle, mjcoop.sim.driver); the results go into MuJoCo (``ctrl`` for the motors and steering servos, the spin
   joints' ``dof_frictionloss`` for the brakes);
3. ``mj_step``: inside it MuJoCo calls the run's passive callback (mjcoop.sim.callback,
   compiled C: no Python): the tyre forces (mjcoop.plant.tire), the state checks that flag a
   divergence and the stop at the step they happen (mjcoop.sim.checks), and the recorder,
   which writes the row of traces for this instant into a preallocated array
   (mjcoop.sim.recorder). Between
   two ticks of 1. and 2. only physics happens, so one ``mj_step(m, d, n)`` call makes the
   ``n`` steps; the steps a call makes after the stop are cut from the traces, so the
   result is the one a step-by-step loop gives.

The hot path holds no allocation, no name lookup and no logging: ids are resolved once
(mjcoop.plant.model), recording is a row write inside the compiled callback. When the
controller has a compiled step and nothing needs Python between steps (no realtime
pacer, no live view, the model's or ideal blocks), 1.-3. run as one compiled loop
(mjcoop.sim.tick) with the same arithmetic, to the bit (tests/sim/test_native_tick.py).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import mujoco
import numpy as np

from mjcoop.channels import INPUT_SLOT, plant_units, split_rows
from mjcoop.errors import SimulationDiverged, whole_steps
from mjcoop.inputs.scenario import Scenario
from mjcoop.plant import model as model_mod
from mjcoop.plant.actuator_blocks import BoosterBlock, MotorBlock
from mjcoop.plant.chain import ActuatorChain, IdealActuator
from mjcoop.sim.callback import PassiveCallback, exclusive
from mjcoop.sim.checks import (
    BAD_NAMES,
    C_BAD,
    C_BAD_ROW,
    C_BAD_T,
    C_BAD_VALUE,
    C_BRAKE_ROW,
    C_STOP_ROW,
    C_V_STOP,
)
from mjcoop.sim.controller import (
    Commands,
    Controller,
    ControllerContext,
    Sensors,
    make_controller,
    pedal_pressure_pa,
)
from mjcoop.sim.driver import LaneKeepDriver
from mjcoop.sim.live import LiveRun
from mjcoop.sim.native_step import S_REGEN
from mjcoop.sim.recorder import R_ROW
from mjcoop.sim.result import WHEELS, Result
from mjcoop.sim.summary import summarize
from mjcoop.sim.tick import (
    CONTROLLER_RAISED,
    NEED_NOISE,
    RUN_END,
    RUN_STOPPED,
    TickContext,
    advance,
    mj_step_address,
)

IN_DEMAND = INPUT_SLOT["demand_decel_mps2"]
IN_HANDWHEEL = INPUT_SLOT["handwheel_angle_rad"]
IN_REGEN = INPUT_SLOT["regen_limit_w"]


@dataclass
class RunOptions:
    """Loop options that are not part of the scenario."""

    controller: Controller | None = None
    """A controller instance to use instead of ``scenario.controller``'s."""
    booster: object | None = None
    """A booster block (same interface as mjcoop's) to use instead of the model, e.g. a
    CAN booster from hil/."""
    battery: object | None = None
    """The battery's regenerative limit from elsewhere than the scenario's profile:
    ``battery.regen_limit_w(t_s, profile_w) -> float`` is called at every block tick,
    before the blocks step, with the profile's value now; what it returns is the plant's
    limit and ``Sensors.regen_power_limit_w`` (hil/: the BMS frame on the CAN bus). It
    also sees the profile's value, so that it can publish it. Takes the Python loop."""
    pacer: object | None = None
    """Realtime pacing: ``pacer.wait(k)`` is called before physics step k (hil/)."""
    ideal_actuators: bool = False
    """Replace the motor and booster blocks by ideal ones (benchmarks, what-if)."""
    native: bool = True
    """Take the compiled tick (mjcoop.sim.tick) where the run allows it; False: the
    Python loop always (the tests compare the two)."""
    observer: object | None = None
    """A live view: ``observer.start(live)`` is called once before the first step with a
    :class:`mjcoop.sim.live.LiveRun` (views of the rows recorded so far); the loop calls
    nothing per step. The observer reads the rows where it is given time (e.g. the
    realtime pacer's idle time: ``hil.runner.run_hil``)."""


def run(scenario: Scenario, options: RunOptions | None = None, model_xml=None) -> Result:
    """Run ``scenario`` headless and return its :class:`Result`.

    ``model_xml``: an alternative scene file with the same element names."""
    opts = options or RunOptions()
    with exclusive():
        car = model_mod.build(scenario.vehicle, model_xml)
        return _run(car, scenario, opts)


def _run(car: model_mod.CarModel, sc: Scenario, opts: RunOptions) -> Result:
    m = car.model
    d = mujoco.MjData(m)
    p = sc.vehicle
    dt = car.timestep_s
    ctrl = opts.controller or make_controller(sc.controller, sc.controller_options)
    # the controller believes its calibration, never the plant (sc.vehicle)
    cal = sc.calibration
    ctx = ControllerContext(vehicle=cal, rolling_radius_m=model_mod.static_rolling_radius_m(cal),
                            physics_timestep_s=dt)
    ctrl.reset(ctx)
    ctrl_every = whole_steps(ctrl.period_s, dt, f"controller {ctrl.name}: period", "physics steps")
    if opts.ideal_actuators:
        chain = ActuatorChain(car, dt, booster=opts.booster or IdealActuator(),
                              motor=IdealActuator(4, p.motor.max_torque_nm))
    else:
        chain = ActuatorChain(car, dt, booster=opts.booster)
    chain.reset()
    chain_every = chain.every

    n_steps = int(math.ceil(sc.max_time_s / dt)) + 1
    n_ctrl = n_steps // ctrl_every + 2
    # NaN: not stepped yet (a live observer counts the rows written by it); the rows of
    # sig_buf are read only once written (np.empty: a zeroed max_time_s buffer cost 6 ms)
    sig_t, sig_buf = np.full(n_ctrl, np.nan), np.empty((n_ctrl, ctrl.signals.size))
    cb = PassiveCallback(car, d, sc.road, n_rows=n_steps + 2)

    sensors = Sensors()
    cmd = Commands()
    act = cb.act
    st = cb.check_state
    steer_t, steer_a = sc.steering_table()
    steering = bool(sc.steering)
    ratio = p.steering.ratio
    driver = None
    drv_every = 1
    if sc.driver.mode == "lane_keep":
        drv_every = chain_every * whole_steps(
            sc.driver.period_s, p.sim.actuator_period_s, "driver.period_s",
            "actuator block periods (vehicle.sim.actuator_period_s)")
        # the lane runs along world x; its centre is at the car's start plus the offset
        driver = LaneKeepDriver(sc.driver, p.steering, lane_y_m=0.0)
    qpos = d.qpos
    jnt = m.body_jntadr[car.chassis_body]
    # the chassis' free joint: position, then the orientation quaternion (w, x, y, z)
    qy = int(m.jnt_qposadr[jnt]) + 1
    # the driver's view of the pose: qpos y and the quaternion (w, x, y, z), qvel vx
    pose = np.array([qy, *(int(m.jnt_qposadr[jnt]) + i for i in (3, 4, 5, 6)),
                     int(m.jnt_dofadr[jnt])], dtype=np.int64)
    brake_step = int(round(sc.brake_start_s / dt))
    demand = sc.demand_decel_mps2
    pedal = pedal_pressure_pa(demand, p, car.rolling_radius_m)
    v_stop = sc.stop_speed_mps
    qvel = d.qvel
    sdata = d.sensordata
    spin = np.asarray(car.spin_dofs, dtype=np.int64)
    wheel_speed = np.zeros(4)
    acc = car.accel_sensor_adr
    gyro_z = car.gyro_sensor_adr + 2
    steer_act = car.steer_actuators
    ctrl_view = d.ctrl
    step = mujoco.mj_step
    booster = chain.booster  # the model's block, or a CAN booster (the same interface)
    # the battery's regenerative limit: breakpoints held, applied at the block ticks
    regen_t, regen_w = sc.regen_limit_table()
    regen_i = 0
    regen_next_s = regen_t[1] if len(regen_t) > 1 else math.inf
    chain.motor.set_regen_limit_w(regen_w[0])
    sensors.regen_power_limit_w = float(regen_w[0])
    act[IN_REGEN] = regen_w[0]
    battery = opts.battery
    regen_now = float(regen_w[0])
    half_dt = 0.5 * dt
    sn = sc.sensors
    noisy = sn.enabled
    rng = np.random.default_rng(sn.seed)
    noise4 = np.zeros(4)
    noise3 = np.zeros(3)

    with cb:
        model_mod.initial_state(car, d, sc.speed_mps)
        if driver is not None:
            driver.lane_y_m = float(qpos[qy]) + sc.lane_offset_m
        chain.apply(cmd, act)  # compiles/loads the kernels before the clock starts
        cb.compute()
        # the callback's checks flag the stop and a divergence at the step they happen
        st[C_BRAKE_ROW] = brake_step
        st[C_V_STOP] = v_stop
        if opts.observer is not None:
            opts.observer.start(LiveRun(sc, cb, ctrl, sig_t, sig_buf))
        native = _native_step(ctrl, opts, chain)
        if native is not None:
            tc = TickContext(
                model=m, data=d, chain=chain, ctrl_address=native[0], ctrl_context=native[1],
                signals=ctrl.signals, sig_buf=sig_buf, sig_t=sig_t, act=act, regen_t=regen_t,
                regen_w=regen_w, ctrl_every=ctrl_every, chain_every=chain_every,
                n_steps=n_steps, brake_step=brake_step, acc_adr=acc, gyro_adr=gyro_z,
                demand=demand, pedal=pedal, half_dt=half_dt, ideal=opts.ideal_actuators,
                noise=sn if noisy else None, rng=rng,
                steer_t=steer_t if steering else None, steer_a=steer_a,
                steer_act=steer_act, steer_ratio=ratio, check_state=st, driver=driver,
                driver_every=drv_every, qpos=qpos, pose_adr=pose)
            tc.sens[S_REGEN] = regen_w[0]
            advance.compile(_ADVANCE_SIG)  # compiles/loads it before the clock starts
        wall0 = _time.perf_counter()
        j = 0
        k = 0
        stopped_step = -1
        if native is not None:
            # the compiled tick at each instant where more than physics runs, then the
            # physics to the next one in one call
            cx = tc.cx
            while True:
                k, why = advance(cx, k, k + _PYTHON_EVERY)
                if why == NEED_NOISE:
                    tc.draw_noise()
                    continue
                if why == CONTROLLER_RAISED:
                    raise RuntimeError(
                        f"controller {ctrl.name}: its compiled step raised at t = "
                        f"{d.time:.3f} s (numba cannot carry the exception out of compiled "
                        "code; RunOptions(native=False) runs its Python step, which shows it)")
                if why == RUN_END and k < n_steps:
                    continue  # back in Python a moment: signals, other threads
                if why == RUN_STOPPED:
                    stop_row = st[C_STOP_ROW] if st[C_STOP_ROW] >= 0.0 else math.inf
                    if st[C_BAD] != 0.0 and st[C_BAD_ROW] <= stop_row:
                        _diverged(d, st, dt)
                    stopped_step = int(stop_row)
                break
            j = tc.finish(chain)
        else:
            pacer = opts.pacer
            while k < n_steps:
                braking = k >= brake_step
                if k % ctrl_every == 0:
                    qvel.take(spin, out=sensors.wheel_speed_rad_s)  # ndarray.take: a third of np.take's call cost
                    sensors.motor_torque_nm[:] = chain.motor_torque_nm
                    sensors.booster_pressure_pa = chain.booster_pressure_pa
                    sensors.accel_x_mps2 = sdata[acc]
                    sensors.yaw_rate_rad_s = sdata[gyro_z]
                    sensors.demand_decel_mps2 = demand if braking else 0.0
                    sensors.pedal_pressure_pa = pedal if braking else 0.0
                    sensors.booster_fault = booster.fault_active
                    if noisy:
                        rng.standard_normal(out=noise4)
                        noise4 *= sn.wheel_speed_std_rad_s
                        sensors.wheel_speed_rad_s += noise4
                        rng.standard_normal(out=noise3)
                        sensors.accel_x_mps2 += sn.accel_std_mps2 * noise3[0]
                        sensors.yaw_rate_rad_s += sn.yaw_rate_std_rad_s * noise3[1]
                        sensors.booster_pressure_pa += sn.booster_pressure_std_pa * noise3[2]
                    ctrl.step(d.time, sensors, cmd)
                    sig_buf[j] = ctrl.signals
                    sig_t[j] = d.time
                    j += 1
                    if k % chain_every:  # (a block tick now applies the commands anyway)
                        chain.apply(cmd, act)
                if k % chain_every == 0:
                    if d.time >= regen_next_s - half_dt:
                        while regen_i + 1 < len(regen_t) and d.time >= regen_t[regen_i + 1] - half_dt:
                            regen_i += 1
                        regen_next_s = regen_t[regen_i + 1] if regen_i + 1 < len(regen_t) else math.inf
                        if battery is None:
                            chain.motor.set_regen_limit_w(regen_w[regen_i])
                            sensors.regen_power_limit_w = float(regen_w[regen_i])
                            act[IN_REGEN] = regen_w[regen_i]
                    if battery is not None:
                        w = battery.regen_limit_w(d.time, float(regen_w[regen_i]))
                        if w != regen_now:
                            regen_now = w
                            chain.motor.set_regen_limit_w(w)
                            sensors.regen_power_limit_w = w
                            act[IN_REGEN] = w
                    if driver is not None:
                        if k % drv_every == 0:
                            a = driver.step_from_state(qpos, qvel, pose)
                            ctrl_view[steer_act[0]] = a
                            ctrl_view[steer_act[1]] = a
                            sensors.steer_angle_rad = a
                            act[IN_HANDWHEEL] = driver.handwheel_rad
                    elif steering:
                        a = float(np.interp(d.time, steer_t, steer_a))
                        ctrl_view[steer_act[0]] = a
                        ctrl_view[steer_act[1]] = a
                        sensors.steer_angle_rad = a
                        act[IN_HANDWHEEL] = a * ratio
                    qvel.take(spin, out=wheel_speed)
                    chain.update_blocks(cmd, wheel_speed, d)
                    chain.apply(cmd, act)
                    act[IN_DEMAND] = sensors.demand_decel_mps2
                if pacer is not None:
                    pacer.wait(k)
                    n = 1
                else:
                    # physics alone until the next tick of the controller or the blocks: one
                    # call, the recorder records every step
                    n = min(ctrl_every - k % ctrl_every, chain_every - k % chain_every, n_steps - k)
                step(m, d, n)
                k += n
                if st[C_BAD] != 0.0 or st[C_STOP_ROW] >= 0.0:
                    stop_row = st[C_STOP_ROW] if st[C_STOP_ROW] >= 0.0 else math.inf
                    if st[C_BAD] != 0.0 and st[C_BAD_ROW] <= stop_row:
                        _diverged(d, st, dt)
                    stopped_step = int(stop_row)
                    break
        if stopped_step >= 0 and cb.rows > stopped_step + 1:
            # the steps of the last call after the stop are cut; the one after the stop is
            # the final instant (what mj_forward records below, computed by the same step)
            cb.record_state[R_ROW] = stopped_step + 2
        else:
            mujoco.mj_forward(m, d)  # records the final instant
        k = stopped_step if stopped_step >= 0 else n_steps - 1
    wall = _time.perf_counter() - wall0
    res = _result(sc, car, ctrl, cb, sig_buf[:j], sig_t[:j], wall, k + 1, stopped_step >= 0)
    res.summary["compiled_tick"] = native is not None
    res.summary.update(booster.summary_keys())  # e.g. a CAN booster's counters
    return res


_ADVANCE_SIG = "UniTuple(int64, 2)(int64[::1], int64, int64)"
_PYTHON_EVERY = 20000
"""Physics steps the compiled loop makes before it hands Python a turn (~0.2 s of wall
time: a Ctrl-C waits no longer; the turn itself costs under a microsecond)."""


def _native_step(ctrl, opts, chain):
    """The controller's compiled step if the whole run can take the compiled tick: a
    compiled controller, the model's motor and booster blocks (or ideal ones), and
    nothing that runs in Python between steps (a pacer, a live view, a battery); else
    None."""
    if not opts.native or opts.pacer is not None or opts.observer is not None \
            or opts.booster is not None or opts.battery is not None:
        return None
    if not opts.ideal_actuators and (type(chain.motor) is not MotorBlock
                                     or type(chain.booster) is not BoosterBlock):
        return None
    mro = type(ctrl).__mro__
    owner = next((c for c in mro if "native_step" in c.__dict__), None)
    stepper = next((c for c in mro if "step" in c.__dict__), None)
    if owner is None or stepper is None or mro.index(owner) > mro.index(stepper) \
            or "step" in getattr(ctrl, "__dict__", {}):
        return None  # a step overridden by a subclass or replaced on the instance: Python
    try:
        mj_step_address()
    except (OSError, RuntimeError, AttributeError):
        return None  # a MuJoCo build whose C library is not found: the Python loop
    return ctrl.native_step()


def _options_of(ctrl) -> dict | None:
    """The tuning a controller reports (None: the scenario's options stand); a controller
    that does not derive from :class:`Controller` (a stand-in in a test) reports none."""
    options = getattr(ctrl, "options", None)
    return (options() or None) if callable(options) else None


def _diverged(d, st, dt):
    code = int(st[C_BAD])
    if code == 7:
        what = "MuJoCo state"
        for w in ("BADQACC", "BADQVEL", "BADQPOS"):
            stat = d.warning[getattr(mujoco.mjtWarning, f"mjWARN_{w}")]
            if stat.number:
                what = f"{w[3:].lower()} of dof {stat.lastinfo} (non-finite or huge)"
        raise SimulationDiverged(float(st[C_BAD_VALUE]), what, math.nan)
    # the time at the end of the step that found it (MuJoCo may have stepped on since)
    raise SimulationDiverged(float(st[C_BAD_T]) + dt, BAD_NAMES[code], float(st[C_BAD_VALUE]))


def _result(sc, car, ctrl, cb, sig_buf, sig_t, wall, steps, stopped) -> Result:
    traces = split_rows(cb.rec[:cb.rows])
    units = plant_units()
    # controller signals, zero-order held onto the physics time base
    t = traces["time_s"]
    idx = np.searchsorted(sig_t, t, side="right") - 1
    idx = np.clip(idx, 0, max(len(sig_t) - 1, 0))
    held = sig_buf[idx] if len(sig_t) else np.zeros((len(t), sig_buf.shape[1]))
    ctraces = {}
    for name, (sl, unit, n) in ctrl.signal_slices().items():
        col = held[:, sl]
        ctraces[name] = col[:, 0].copy() if n == 1 else col.copy()
        units[f"controller_{name}"] = unit
    res = Result(scenario=sc, traces=traces, controller_traces=ctraces, units=units,
                 road_patches=sc.road.to_dicts(), controller_period_s=float(ctrl.period_s))
    res.summary = summarize(res, car, wall_time_s=wall, steps=steps, stopped=stopped,
                            controller=ctrl.name,
                            controller_options=_options_of(ctrl))
    return res


__all__ = ["run", "RunOptions", "WHEELS"]
