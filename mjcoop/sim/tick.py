"""The step loop's compiled tick: everything the loop does at an instant where more than the
physics runs (the controller's period, the actuator blocks' period), in one compiled call.

Used for runs whose every part has a compiled form.

At tick ``k`` (time ``t``), in the order of the Python loop (mjcoop.sim.loop):

1. every controller period: the sensor snapshot (wheel speeds, the motor torques and the
   booster pressure the blocks apply now, accelerometer, gyro, the driver's demand once
   the pedal is down), the controller's compiled step (mjcoop.sim.native_step), its
   signals into the run's buffer; between block periods the calipers follow at once;
2. every block period: the battery's regenerative limit (its breakpoints), the steering
   (the lane-keeping driver at its period, or the open-loop table), the motor block and
   the booster block (each applies the output of its previous period: the
   sample-and-hold of mjcoop.plant.chain), the calipers and brake torques into MuJoCo;

and returns the number of physics steps to the next tick. :func:`advance` runs the
ticks and MuJoCo's C ``mj_step`` between them in one compiled loop, back to Python when
the run stops or diverges (the callback's check flags), needs more drawn sensor noise,
the controller's compiled step raised, or every ``k_until`` steps. The run's arrays reach it as one table of addresses and sizes
(:class:`TickContext`), so a call costs a few scalar arguments, not thirty arrays.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from mjcoop.channels import INPUT_SLOT
from mjcoop.plant.actuator_blocks import _booster_step, _motor_step_speed, motor_regen_limit
from mjcoop.plant.chain import _SLOTS, _hydraulics
from mjcoop.plant.native import array_in_table, compiled_only, f64_array_1d, time_address
from mjcoop.sim.checks import C_BAD, C_STOP_ROW, N_CHECK_STATE
from mjcoop.sim.driver import DS_HANDWHEEL, driver_step_from_state
from mjcoop.sim.native_step import (
    K_BOOSTER,
    K_CALIPER,
    K_ERROR,
    K_MOTOR,
    N_COMMANDS,
    N_SENSORS,
    S_ACCEL,
    S_BOOSTER,
    S_DEMAND,
    S_MOTOR,
    S_PEDAL,
    S_REGEN,
    S_STEER,
    S_TIME,
    S_WHEEL,
    S_YAW,
    call_step,
)

# the float arrays (address, size) ...
(A_QVEL, A_SDATA, A_CTRL, A_FLOSS, A_ACT, A_SENS, A_CMD, A_SIG, A_SIGT, A_REGT, A_REGW,
 A_FS, A_MX, A_MLO, A_MHI, A_MPRM, A_MSPEED, A_BST, A_BBUF, A_BPRM, A_RATIO, A_TPP, A_CAL,
 A_BT, A_MTQ, A_STEER_T, A_STEER_A, A_QPOS, A_DPRM, A_DSTATE, A_DBUF) = range(31)
N_A = 31
# ... the 2-D float arrays (address, rows, columns) ...
B_SIGBUF, B_MBUF, B_NOISE = 0, 1, 2
N_B = 3
O_B = 2 * N_A
# ... the int arrays (address, size) ...
I_SPIN, I_MACT, I_MCTR, I_BCTR, I_SLOT, I_CCTX, I_IST, I_STEER_ACT, I_POSE = range(9)
N_I = 9
O_I = O_B + 3 * N_B
# ... and the int scalars
(X_CTRL_EVERY, X_CHAIN_EVERY, X_N_STEPS, X_BRAKE_STEP, X_ACC, X_GYRO, X_MDELAY, X_BDELAY,
 X_CFN, X_NREGEN, X_IDEAL, X_NOISY, X_STEERING, X_MJ_STEP, X_MODEL, X_DATA, X_TIME,
 X_CHECK, X_DRIVER, X_DRIVER_EVERY) = range(20)
O_X = O_I + 2 * N_I
N_CTX = O_X + 20
# the float scalars (A_FS)
(FS_DEMAND, FS_PEDAL, FS_HALF_DT, FS_REGEN_NEXT, FS_PCMD, FS_PLINE, FS_PMAX, FS_REGEN_MAX,
 FS_W_STD, FS_A_STD, FS_Y_STD, FS_P_STD, FS_RATIO) = range(13)
N_FS = 13
# the int state (I_IST): rows of signals written, the regenerative breakpoint in force,
# the next row of the drawn sensor noise
IS_J, IS_REGEN, IS_NOISE = 0, 1, 2
NEED_NOISE = -1
"""What :func:`tick` returns when the drawn noise is used up: the loop draws the next
block (:meth:`TickContext.draw_noise`) and calls it again for the same step."""
CONTROLLER_RAISED = -2
"""What :func:`tick` (and :func:`advance`) return when the controller's compiled step
raised: the loop stops the run with an error."""
# what advance() returns with the step it reached
RUN_END, RUN_STOPPED = 0, 1
IN_DEMAND = INPUT_SLOT["demand_decel_mps2"]
IN_REGEN = INPUT_SLOT["regen_limit_w"]
IN_HANDWHEEL = INPUT_SLOT["handwheel_angle_rad"]


_f = array_in_table(types.float64, 1, 0, 2)
"""``_f(cx, A_*)``: the float array of the table's slot."""
_f2 = array_in_table(types.float64, 2, O_B, 3)
"""``_f2(cx, B_*)``: the 2-D float array of the table's slot."""
_i = array_in_table(types.int64, 1, O_I, 2)
"""``_i(cx, I_*)``: the int array of the table's slot."""


@intrinsic
def _mj_step(typingctx, address, model, data):
    """``mj_step(model, data)`` through the C function at ``address`` (all int64)."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(cgctx, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return cgctx.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True)
def advance(cx, k, k_until):  # pragma: no cover - compiled
    """From physics step ``k``: the tick, then the physics to the next tick (MuJoCo's
    ``mj_step`` called from here, its passive callback the run's compiled one), until
    step ``k_until`` (or the next tick after it) or the run's end, the callback's checks
    flag a stop or a divergence, or the drawn sensor noise is used up. Returns ``(k,
    RUN_END | RUN_STOPPED | NEED_NOISE)``; RUN_END with ``k`` short of the run's steps:
    back at ``k_until`` (the loop returns to Python now and then, where Ctrl-C and other
    threads get their turn)."""
    time = f64_array_1d(cx[O_X + X_TIME], (1,))
    st = f64_array_1d(cx[O_X + X_CHECK], (N_CHECK_STATE,))
    fn, m, d = cx[O_X + X_MJ_STEP], cx[O_X + X_MODEL], cx[O_X + X_DATA]
    n_steps = cx[O_X + X_N_STEPS]
    if k_until < n_steps:
        n_steps = k_until
    while k < n_steps:
        n = tick(cx, k, time[0])
        if n < 0:  # NEED_NOISE, CONTROLLER_RAISED
            return k, n
        for _ in range(n):
            _mj_step(fn, m, d)
        k += n
        if st[C_BAD] != 0.0 or st[C_STOP_ROW] >= 0.0:
            return k, RUN_STOPPED
    return k, RUN_END


@compiled_only
def tick(cx, k, t):  # pragma: no cover - compiled
    """The tick at physics step ``k``, time ``t`` (see the module docstring); returns
    the physics steps to make before the next one."""
    ctrl_every = cx[O_X + X_CTRL_EVERY]
    chain_every = cx[O_X + X_CHAIN_EVERY]
    fs = _f(cx, A_FS)
    sens = _f(cx, A_SENS)
    cmd = _f(cx, A_CMD)
    act = _f(cx, A_ACT)
    qvel = _f(cx, A_QVEL)
    spin = _i(cx, I_SPIN)
    mtq = _f(cx, A_MTQ)
    ist = _i(cx, I_IST)
    braking = k >= cx[O_X + X_BRAKE_STEP]
    chain_now = k % chain_every == 0
    if k % ctrl_every == 0:
        noisy = cx[O_X + X_NOISY] != 0
        if noisy and ist[IS_NOISE] >= cx[O_B + 3 * B_NOISE + 1]:
            return NEED_NOISE
        sdata = _f(cx, A_SDATA)
        for i in range(4):
            sens[S_WHEEL + i] = qvel[spin[i]]
            sens[S_MOTOR + i] = mtq[i]
        sens[S_BOOSTER] = fs[FS_PLINE]
        sens[S_ACCEL] = sdata[cx[O_X + X_ACC]]
        sens[S_YAW] = sdata[cx[O_X + X_GYRO]]
        sens[S_DEMAND] = fs[FS_DEMAND] if braking else 0.0
        sens[S_PEDAL] = fs[FS_PEDAL] if braking else 0.0
        sens[S_TIME] = t
        if noisy:  # the loop's draws: 4 for the wheels, then 3 (the same stream)
            z = _f2(cx, B_NOISE)[ist[IS_NOISE]]
            ist[IS_NOISE] += 1
            w_std = fs[FS_W_STD]
            for i in range(4):
                sens[S_WHEEL + i] += z[i] * w_std
            sens[S_ACCEL] += fs[FS_A_STD] * z[4]
            sens[S_YAW] += fs[FS_Y_STD] * z[5]
            sens[S_BOOSTER] += fs[FS_P_STD] * z[6]
        sig = _f(cx, A_SIG)
        call_step(cx[O_X + X_CFN], sens, cmd, sig, _i(cx, I_CCTX))
        if cmd[K_ERROR] != 0.0:
            return CONTROLLER_RAISED
        j = ist[IS_J]
        sigbuf = _f2(cx, B_SIGBUF)
        for i in range(sig.shape[0]):
            sigbuf[j, i] = sig[i]
        _f(cx, A_SIGT)[j] = t
        ist[IS_J] = j + 1
        if not chain_now:  # (a block tick now applies the commands anyway)
            _apply(cx, fs, cmd, mtq, act, spin)
    if chain_now:
        mprm = _f(cx, A_MPRM)
        mspeed = _f(cx, A_MSPEED)
        mx = _f(cx, A_MX)
        mlo = _f(cx, A_MLO)
        mhi = _f(cx, A_MHI)
        if t >= fs[FS_REGEN_NEXT] - fs[FS_HALF_DT]:
            regt = _f(cx, A_REGT)
            regw = _f(cx, A_REGW)
            n_reg = cx[O_X + X_NREGEN]
            r = ist[IS_REGEN]
            while r + 1 < n_reg and t >= regt[r + 1] - fs[FS_HALF_DT]:
                r += 1
            ist[IS_REGEN] = r
            fs[FS_REGEN_NEXT] = regt[r + 1] if r + 1 < n_reg else np.inf
            # MotorBlock.set_regen_limit_w: min(power, max_regen_power_w), then the
            # envelope at the block's speeds, the held torque clipped to it
            w = regw[r]
            if cx[O_X + X_IDEAL] == 0:  # (an ideal motor has no envelope)
                motor_regen_limit(w, fs[FS_REGEN_MAX], mspeed, mx, mlo, mhi, mprm)
            sens[S_REGEN] = w
            act[IN_REGEN] = w
        ctrl = _f(cx, A_CTRL)
        if cx[O_X + X_DRIVER] != 0:  # the lane-keeping driver, at its period
            if k % cx[O_X + X_DRIVER_EVERY] == 0:
                dst = _f(cx, A_DSTATE)
                _steer(cx, ctrl, sens, act,
                       driver_step_from_state(_f(cx, A_DPRM), dst, _f(cx, A_DBUF),
                                              _f(cx, A_QPOS), qvel, _i(cx, I_POSE)),
                       dst[DS_HANDWHEEL])
        elif cx[O_X + X_STEERING] != 0:  # the open-loop steering table
            a = _interp(t, _f(cx, A_STEER_T), _f(cx, A_STEER_A))
            _steer(cx, ctrl, sens, act, a, a * fs[FS_RATIO])
        # ActuatorChain.update_blocks
        fs[FS_PCMD] = cmd[K_BOOSTER]
        mact = _i(cx, I_MACT)
        if cx[O_X + X_IDEAL] != 0:  # ideal actuators: the commands at once
            for i in range(4):
                mtq[i] = cmd[K_MOTOR + i]
                ctrl[mact[i]] = mtq[i]
            fs[FS_PLINE] = fs[FS_PCMD]
        else:
            for i in range(4):
                mtq[i] = mx[i]
                mspeed[i] = qvel[spin[i]]
            _motor_step_speed(cmd[K_MOTOR:K_MOTOR + 4], mspeed, mx, _f2(cx, B_MBUF),
                              cx[O_X + X_MDELAY], _i(cx, I_MCTR), mlo, mhi, mprm)
            for i in range(4):
                ctrl[mact[i]] = mtq[i]
            bst = _f(cx, A_BST)
            fs[FS_PLINE] = bst[0]
            _booster_step(fs[FS_PCMD], bst, _f(cx, A_BBUF), _i(cx, I_BCTR),
                          cx[O_X + X_BDELAY], _f(cx, A_BPRM))
        _apply(cx, fs, cmd, mtq, act, spin)
        act[IN_DEMAND] = sens[S_DEMAND]
    n = ctrl_every - k % ctrl_every
    m = chain_every - k % chain_every
    if m < n:
        n = m
    m = cx[O_X + X_N_STEPS] - k
    return m if m < n else n


@numba.njit(cache=True, inline="always")
def _interp(x, xp, fp):  # pragma: no cover - compiled
    """``np.interp(x, xp, fp)`` for one finite ``x``, NumPy's arithmetic to the bit
    (numba's own np.interp took 3.5 s of a cold cache's compile): the last breakpoint
    at or before ``x``, the end values outside, a NaN from one side retried from the
    other."""
    n = xp.shape[0]
    if n == 1 or x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    j = 0
    while xp[j + 1] <= x:
        j += 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if np.isnan(r):
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(r) and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@numba.njit(cache=True, inline="always")
def _steer(cx, ctrl, sens, act, road_wheel_rad, handwheel_rad):  # pragma: no cover - compiled
    """The steering angle into both steering servos, the steering sensor and the trace."""
    sact = _i(cx, I_STEER_ACT)
    ctrl[sact[0]] = road_wheel_rad
    ctrl[sact[1]] = road_wheel_rad
    sens[S_STEER] = road_wheel_rad
    act[IN_HANDWHEEL] = handwheel_rad


@numba.njit(cache=True, inline="always")
def _apply(cx, fs, cmd, mtq, act, spin):  # pragma: no cover - compiled
    """ActuatorChain.apply: caliper pressures -> brake torques -> MuJoCo."""
    _hydraulics(fs[FS_PCMD], fs[FS_PLINE], cmd[K_CALIPER:K_CALIPER + 4], _f(cx, A_RATIO),
                _f(cx, A_TPP), fs[FS_PMAX], cmd[K_MOTOR:K_MOTOR + 4], mtq, _f(cx, A_CAL),
                _f(cx, A_BT), _f(cx, A_FLOSS), spin, act, _i(cx, I_SLOT))


class TickContext:
    """The table of one run's arrays for :func:`tick`; it keeps them alive. ``sens``,
    ``cmd``: the sensor and command vectors; ``fs``, ``ist``: the tick's float and int
    state (FS_*, IS_*)."""

    NOISE_ROWS = 4096
    """Controller periods of sensor noise drawn at a time."""

    def __init__(self, *, model, data, chain, ctrl_address, ctrl_context, signals, sig_buf,
                 sig_t, act, regen_t, regen_w, ctrl_every, chain_every, n_steps, brake_step,
                 acc_adr, gyro_adr, demand, pedal, half_dt, ideal=False, noise=None, rng=None,
                 steer_t=None, steer_a=None, steer_act=(0, 0), steer_ratio=1.0,
                 check_state=None, driver=None, driver_every=1, qpos=None,
                 pose_adr=(0, 0, 0, 0, 0, 0)):
        motor, booster = chain.motor, chain.booster
        if ideal:  # stand-ins for the blocks' state, which the tick then leaves alone
            motor, booster = _NoMotor(), _NoBooster()
        self.sens = np.zeros(N_SENSORS)
        self.cmd = np.zeros(N_COMMANDS)
        self.cmd[K_CALIPER:K_CALIPER + 4] = np.nan  # Commands' defaults
        self.fs = np.zeros(N_FS)
        self.ist = np.zeros(3, dtype=np.int64)
        self._rng = rng
        self.noise = np.zeros((self.NOISE_ROWS if noise is not None else 0, 7))
        self.ist[IS_NOISE] = self.noise.shape[0]  # drawn at the first controller period
        if noise is not None:
            self.fs[FS_W_STD] = noise.wheel_speed_std_rad_s
            self.fs[FS_A_STD] = noise.accel_std_mps2
            self.fs[FS_Y_STD] = noise.yaw_rate_std_rad_s
            self.fs[FS_P_STD] = noise.booster_pressure_std_pa
        steering = steer_t is not None
        self._steer_t = np.ascontiguousarray(steer_t if steering else [0.0], dtype=np.float64)
        self._steer_a = np.ascontiguousarray(steer_a if steering else [0.0], dtype=np.float64)
        self._steer_act = np.array(steer_act, dtype=np.int64)
        self.fs[FS_RATIO] = steer_ratio
        self.fs[FS_DEMAND] = demand
        self.fs[FS_PEDAL] = pedal
        self.fs[FS_HALF_DT] = half_dt
        self.fs[FS_REGEN_NEXT] = regen_t[1] if len(regen_t) > 1 else np.inf
        self.fs[FS_PCMD] = chain._p_cmd
        self.fs[FS_PLINE] = chain.booster_pressure_pa
        self.fs[FS_PMAX] = chain.p_max
        self.fs[FS_REGEN_MAX] = motor.params.max_regen_power_w if not ideal else 0.0
        self._regen_t = np.ascontiguousarray(regen_t, dtype=np.float64)
        self._regen_w = np.ascontiguousarray(regen_w, dtype=np.float64)
        self._spin = np.ascontiguousarray(chain._spin, dtype=np.int64)
        self._mact = np.ascontiguousarray(chain._motor_act, dtype=np.int64)
        f1 = [None] * N_A
        f1[A_QVEL], f1[A_SDATA], f1[A_CTRL] = data.qvel, data.sensordata, data.ctrl
        f1[A_FLOSS], f1[A_ACT], f1[A_SENS], f1[A_CMD] = model.dof_frictionloss, act, \
            self.sens, self.cmd
        f1[A_SIG], f1[A_SIGT], f1[A_REGT], f1[A_REGW] = signals, sig_t, self._regen_t, \
            self._regen_w
        f1[A_FS], f1[A_MX], f1[A_MLO], f1[A_MHI] = self.fs, motor._x, motor._lo, motor._hi
        f1[A_MPRM], f1[A_MSPEED], f1[A_BST], f1[A_BBUF] = motor._prm, motor._speed, \
            booster._st, booster._buf
        f1[A_BPRM], f1[A_RATIO], f1[A_TPP], f1[A_CAL] = booster._prm, chain.ratio, \
            chain.torque_per_pa, chain.caliper
        f1[A_BT], f1[A_MTQ] = chain.brake_torque, chain.motor_torque_nm
        f1[A_STEER_T], f1[A_STEER_A] = self._steer_t, self._steer_a
        self._no_driver = np.zeros(1)
        f1[A_QPOS] = qpos if qpos is not None else self._no_driver
        f1[A_DPRM] = driver.prm if driver is not None else self._no_driver
        f1[A_DSTATE] = driver.state if driver is not None else self._no_driver
        f1[A_DBUF] = driver.buf if driver is not None else self._no_driver
        f2 = [None] * N_B
        f2[B_SIGBUF], f2[B_MBUF], f2[B_NOISE] = sig_buf, motor._buf, self.noise
        i1 = [None] * N_I
        i1[I_SPIN], i1[I_MACT], i1[I_MCTR], i1[I_BCTR] = self._spin, self._mact, motor._ctr, \
            booster._ctr
        i1[I_SLOT], i1[I_CCTX], i1[I_IST] = _SLOTS, ctrl_context, self.ist
        i1[I_STEER_ACT] = self._steer_act
        self._pose = np.array(pose_adr, dtype=np.int64)
        i1[I_POSE] = self._pose
        for a, want in [(a, np.float64) for a in f1 + f2] + [(a, np.int64) for a in i1]:
            if a.dtype != want or not a.flags.c_contiguous:
                raise RuntimeError("mjcoop.sim.tick: an array is not C-contiguous "
                                   f"{np.dtype(want).name}")
        self._keep = (f1, f2, i1)
        cx = []
        for a in f1:
            cx += [a.ctypes.data, a.size]
        for a in f2:
            cx += [a.ctypes.data, a.shape[0], a.shape[1]]
        for a in i1:
            cx += [a.ctypes.data, a.size]
        cx += [ctrl_every, chain_every, n_steps, brake_step, acc_adr, gyro_adr,
               motor.delay_steps, booster.delay_steps, ctrl_address, len(self._regen_t),
               int(ideal), int(noise is not None), int(steering), mj_step_address(),
               model._address, data._address, time_address(data),
               check_state.ctypes.data if check_state is not None else 0,
               int(driver is not None), int(driver_every)]
        if check_state is None or check_state.dtype != np.float64 \
                or check_state.size != N_CHECK_STATE:
            raise RuntimeError("mjcoop.sim.tick: the check state is not the callback's")
        self._check = check_state
        self.cx = np.array(cx, dtype=np.int64)
        assert self.cx.size == N_CTX

    def draw_noise(self) -> None:
        """The next block of sensor noise from the run's generator: per controller period
        4 normal draws for the wheels, then 3 (accelerometer, gyro, booster pressure), the
        order in which the Python loop draws them (one call gives the same stream)."""
        self._rng.standard_normal(out=self.noise)
        self.ist[IS_NOISE] = 0

    def finish(self, chain) -> int:
        """Hand the chain's scalars back to it; returns the signal rows written. (A
        noise generator is left past the block drawn last: the run is over.)"""
        chain._p_cmd = float(self.fs[FS_PCMD])
        chain.booster_pressure_pa = float(self.fs[FS_PLINE])
        return int(self.ist[IS_J])


class _NoMotor:
    """Empty state arrays in place of the motor block's (ideal actuators)."""

    delay_steps = 0

    def __init__(self):
        self._x, self._lo, self._hi, self._speed = (np.zeros(4) for _ in range(4))
        self._prm = np.zeros(6)
        self._buf = np.zeros((1, 4))
        self._ctr = np.zeros(2, dtype=np.int64)


class _NoBooster:
    """Empty state arrays in place of the booster block's (ideal actuators)."""

    delay_steps = 0

    def __init__(self):
        self._st, self._buf, self._prm = np.zeros(2), np.zeros(1), np.zeros(9)
        self._ctr = np.zeros(2, dtype=np.int64)


_MJ_STEP: list[int] = [0]


def mj_step_address() -> int:
    """The address of MuJoCo's C ``mj_step`` in the library the bindings loaded (the one
    libmujoco beside them). Called from compiled code, a MuJoCo error inside it (none
    happens with mjcoop's model: warnings, such as a bad qacc, are flags the checks read)
    would abort the process instead of raising; the Python loop remains for a run that
    wants MuJoCo's own error handling (``RunOptions(native=False)``)."""
    if _MJ_STEP[0] == 0:
        here = Path(mujoco.__file__).parent
        lib = [p for pat in ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll")
               for p in sorted(here.glob(pat))]
        if not lib:
            raise RuntimeError("mjcoop.sim.tick: the MuJoCo library is not beside the bindings")
        f = ctypes.CDLL(str(lib[0])).mj_step
        _MJ_STEP[0] = ctypes.cast(f, ctypes.c_void_p).value
    return _MJ_STEP[0]
