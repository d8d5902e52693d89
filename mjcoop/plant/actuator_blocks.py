"""Discrete-time actuator blocks for the step loop (paper 2.1-2.2).

Each block discretises its continuous model (:mod:`mjcoop.plant.actuators`) exactly for
inputs held over a period (zero-order hold) once, in its constructor, with the plain
numpy matrix exponential of :mod:`mjcoop.plant.zoh`: the same matrices as
``control.c2d(..., "zoh")`` to round-off (tests/plant/test_blocks.py), without importing
python-control on a run's path. A pure delay must be a whole number of periods and is an exact sample
buffer. ``step()`` does plain float or preallocated-numpy arithmetic only: no
python-control call, no new arrays.

Timing convention (all blocks): ``step(u)`` holds ``u`` over ``[t_k, t_k + period_s)``
and returns the output at ``t_k + period_s``. In the linear range a block's output
sequence therefore equals the continuous model's response to the piecewise-constant
input, sampled at the period ends, to rounding error.

Non-finite commands: a NaN command is treated as 0 (no torque / no pressure: what an
inverter or booster does with an invalid frame) and counted in ``nan_commands`` so the
loop can report it; +-inf is clamped like any other out-of-range command.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mjcoop.errors import InputError, whole_steps
from mjcoop.inputs.actuator_params import BoosterParams, DrivetrainParams, MotorDynamicsParams
from mjcoop.inputs.params import BrakeParams, ChassisParams, MotorParams, TireParams
from mjcoop.plant.actuators import booster_matrices, mech_matrices, validate_motor_params
from mjcoop.plant.blocks import Block
from mjcoop.plant.native import compiled_only
from mjcoop.plant.zoh import zoh


def _check_period(period_s) -> float:
    if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) \
            or not math.isfinite(period_s) or period_s <= 0.0:
        raise InputError(f"period_s: must be a finite number of seconds > 0, got {period_s!r}")
    return float(period_s)


def motor_lag_matrices(dyn_params: MotorDynamicsParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of eq 1's first-order lag ``x' = (r - x) / tau`` (output ``x``), the
    rational part of :func:`mjcoop.plant.actuators.motor_model` as a state model."""
    tau = dyn_params.time_constant_s
    return np.array([[-1.0 / tau]]), np.array([[1.0 / tau]])


@numba.njit(cache=True)
def _motor_envelope(speed, prm, lo, hi):  # pragma: no cover - compiled
    tmax, pmax, pregen, gear = prm[2], prm[3], prm[4], prm[5]
    for i in range(speed.shape[0]):
        w = gear * speed[i]
        if not np.isfinite(w):
            lo[i] = 0.0
            hi[i] = 0.0
        elif w == 0.0:
            lo[i] = -tmax
            hi[i] = tmax
        else:
            aw = abs(w)
            ld = min(pmax / aw, tmax)
            lr = min(pregen / aw, tmax)
            if w > 0.0:
                lo[i] = -lr
                hi[i] = ld
            else:
                lo[i] = -ld
                hi[i] = lr


@numba.njit(cache=True)
def motor_regen_limit(power_w, max_regen_w, speed, x, lo, hi, prm):  # pragma: no cover - compiled
    """:meth:`MotorBlock.set_regen_limit_w` on the block's arrays (the Python loop's and
    the compiled tick's one implementation): the regenerating side of the envelope at the
    smaller limit, the held torque clipped into the new envelope."""
    prm[4] = max_regen_w if max_regen_w < power_w else power_w  # min(power, max)
    _motor_envelope(speed, prm, lo, hi)
    for i in range(x.shape[0]):
        v = x[i] if x[i] > lo[i] else lo[i]  # np.clip's order
        x[i] = v if v < hi[i] else hi[i]


@compiled_only
def _motor_step_speed(u, speed, x, buf, d, ctr, lo, hi, prm):  # pragma: no cover - compiled
    _motor_envelope(speed, prm, lo, hi)
    _motor_step(u, x, buf, d, ctr, lo, hi, prm)


@compiled_only
def _motor_step(u, x, buf, d, ctr, lo, hi, prm):  # pragma: no cover - compiled
    a, b, tmax = prm[0], prm[1], prm[2]
    row = ctr[0]
    for i in range(u.shape[0]):
        c = u[i]
        if np.isnan(c):
            ctr[1] += 1
            c = 0.0
        elif c > tmax:
            c = tmax
        elif c < -tmax:
            c = -tmax
        if d > 0:
            r = buf[row, i]
            buf[row, i] = c
        else:
            r = c
        lo_i, hi_i = lo[i], hi[i]
        if r > hi_i:
            r = hi_i
        elif r < lo_i:
            r = lo_i
        y = a * x[i] + b * r
        if y > hi_i:
            y = hi_i
        elif y < lo_i:
            y = lo_i
        x[i] = y
    if d > 0:
        ctr[0] = row + 1 if row + 1 < d else 0


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class MotorBlock(Block):
    """Torque dynamics (eq 1) and torque-speed envelope of ``n`` in-wheel motors.

    ``step(cmd, wheel_speed_rad_s=None)``: ``cmd`` is the torque command per motor in N m
    at the rotor, shape ``(n,)`` or a scalar for all; ``wheel_speed_rad_s`` the signed
    wheel speeds, shape ``(n,)`` (None: keep the last ones, see :meth:`set_speed`;
    initially 0). Returns the actual rotor torques, shape ``(n,)``: a read-only view of
    the block's buffer, overwritten by the next step (copy it to keep it).

    Signs: positive torque and positive speed are forward; rotor speed is
    ``N * wheel speed``. Per step:

    1. NaN -> 0 (counted), clamp to +-max_torque_nm;
    2. delay by ``delay_s / period_s`` periods (exact buffer);
    3. clamp the delayed command to the envelope at the current speed, then the exact
       ZOH first-order lag ``x <- a x + (1 - a) r``; the state is clamped to the same
       envelope (no wind-up when the speed rises).

    Envelope at rotor speed w: ``|T| <= max_torque_nm``; driving (``T w > 0``):
    ``|T w| <= max_power_w``; regenerating (``T w < 0``): ``|T w| <= max_regen_power_w``.
    A non-finite speed gives a zero envelope (no torque). Inside the envelope the block
    is linear and exact.
    """

    def __init__(self, params: MotorParams, dyn_params: MotorDynamicsParams, period_s: float,
                 n: int = 4):
        validate_motor_params(params)
        dyn_params.validate()
        self.period_s = _check_period(period_s)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"n: number of motors must be an integer >= 1, got {n!r}")
        self.n = n
        self.params = params
        self.dyn_params = dyn_params
        self.delay_steps = whole_steps(dyn_params.delay_s, self.period_s,
                                       "motor_dynamics.delay_s", "block periods",
                                       allow_zero=True)
        ad, bd = zoh(*motor_lag_matrices(dyn_params), self.period_s)
        # a, b, tmax, pmax, pregen, gear: read by the compiled step
        self._prm = np.array([float(ad[0, 0]), float(bd[0, 0]),
                              float(params.max_torque_nm), float(params.max_power_w),
                              float(params.max_regen_power_w), float(params.gear_ratio)])
        self._x = np.zeros(n)
        self._buf = np.zeros((max(self.delay_steps, 1), n))
        self._ctr = np.zeros(2, dtype=np.int64)  # ring index, NaN commands
        self._speed = np.zeros(n)
        self._lo = np.zeros(n)
        self._hi = np.zeros(n)
        self._u = np.zeros(n)
        self._out = _readonly(self._x)
        self.reset()

    def reset(self) -> None:
        self._x[:] = 0.0
        self._buf[:] = 0.0
        self._ctr[:] = 0
        self._prm[4] = self.params.max_regen_power_w
        self.set_speed(0.0)

    def set_regen_limit_w(self, power_w: float) -> None:
        """The battery's regenerative power limit per motor now (the BMS lowers it for a
        full or cold battery): the envelope's regenerating side is the smaller of it and
        ``max_regen_power_w``. The torque held now is clamped to it at once: the inverter
        follows a lowered limit within its current loop, far faster than a block period."""
        motor_regen_limit(float(power_w), float(self.params.max_regen_power_w), self._speed,
                          self._x, self._lo, self._hi, self._prm)

    @property
    def nan_commands(self) -> int:
        return int(self._ctr[1])

    def set_speed(self, wheel_speed_rad_s) -> None:
        """Set the wheel speeds (rad/s, signed, shape (n,) or scalar) used by the envelope."""
        sp = np.broadcast_to(np.asarray(wheel_speed_rad_s, dtype=float), (self.n,)) \
            if np.ndim(wheel_speed_rad_s) == 0 else np.asarray(wheel_speed_rad_s, dtype=float)
        if sp.shape != (self.n,):
            raise InputError(f"wheel_speed_rad_s: expected {self.n} values, got {sp.size}")
        self._speed[:] = sp
        _motor_envelope(self._speed, self._prm, self._lo, self._hi)

    def step(self, u, wheel_speed_rad_s=None):
        if (type(u) is np.ndarray and u.shape == (self.n,) and u.dtype == np.float64
                and type(wheel_speed_rad_s) is np.ndarray
                and wheel_speed_rad_s.shape == (self.n,) and wheel_speed_rad_s.dtype == np.float64):
            # the loop's path: one compiled call, no copies
            self._speed[:] = wheel_speed_rad_s
            _motor_step_speed_entry(u, self._speed, self._x, self._buf, self.delay_steps,
                                    self._ctr, self._lo, self._hi, self._prm)
            return self._out
        if wheel_speed_rad_s is not None:
            self.set_speed(wheel_speed_rad_s)
        if type(u) is np.ndarray and u.shape == (self.n,):
            self._u[:] = u
        else:
            uu = np.asarray(u, dtype=float)
            if uu.ndim == 0:
                self._u[:] = uu
            elif uu.shape == (self.n,):
                self._u[:] = uu
            else:
                raise InputError(f"motor command: expected {self.n} values, got {uu.size}")
        _motor_step_entry(self._u, self._x, self._buf, self.delay_steps, self._ctr, self._lo,
                          self._hi, self._prm)
        return self._out

    @property
    def output(self):
        return self._out

    @property
    def state(self) -> np.ndarray:
        """``[x (n), delayed commands oldest first (delay_steps x n)]``."""
        d = self.delay_steps
        i = int(self._ctr[0])
        rows = [self._buf[(i + k) % d] for k in range(d)]
        return np.concatenate([self._x, *rows]) if d else self._x.copy()

    def envelope(self, wheel_speed_rad_s) -> tuple[np.ndarray, np.ndarray]:
        """``(lowest, highest)`` rotor torque allowed at these wheel speeds, shape (n,)
        (for controllers and plots; leaves the block's speeds unchanged)."""
        saved = self._speed.copy()
        self.set_speed(wheel_speed_rad_s)
        lo, hi = self._lo.copy(), self._hi.copy()
        self.set_speed(saved)
        return lo, hi


class DrivetrainBlock(Block):
    """The in-wheel mechanical system of eq 2-4 for one wheel, discretised exactly (ZOH).

    ``step(torque_nm, load_nm=0.0)``: rotor torque T_m (N m at the rotor) and load T_L
    (N m, resisting on the vehicle inertia) held over the period; returns the tyre torque
    ``T_w = K_t theta_t`` in N m at the wheel (``normalised=True``: divided by
    ``N kappa`` as in the Bode analysis). State ``[h_m, theta_a, h_w, theta_t, h_v]``.

    Not needed by a loop whose plant already integrates wheel and vehicle inertia (that
    would count them twice); it is the time-domain twin of ``G_mech`` for checks.
    """

    def __init__(self, drivetrain: DrivetrainParams, period_s: float, *,
                 motor: MotorParams | None = None, tire: TireParams | None = None,
                 chassis: ChassisParams | None = None, normalised: bool = False):
        self.period_s = _check_period(period_s)
        a, b, c = mech_matrices(drivetrain, motor, tire, chassis, normalised=normalised)
        ad, bd = zoh(a, b, self.period_s)
        self._ad = np.ascontiguousarray(ad)
        self._b0 = np.ascontiguousarray(bd[:, 0])
        self._b1 = np.ascontiguousarray(bd[:, 1])
        self._c = np.ascontiguousarray(c[0, :], dtype=float)
        self._x = np.zeros(5)
        self._tmp = np.zeros(5)
        self._tmp2 = np.zeros(5)
        self.reset()

    def reset(self) -> None:
        self._x[:] = 0.0
        self._y = 0.0

    def step(self, u, load_nm: float = 0.0):
        np.dot(self._ad, self._x, out=self._tmp)
        np.multiply(self._b0, float(u), out=self._tmp2)
        np.add(self._tmp, self._tmp2, out=self._x)
        if load_nm:
            np.multiply(self._b1, float(load_nm), out=self._tmp2)
            self._x += self._tmp2
        self._y = float(self._c @ self._x)
        return self._y

    @property
    def output(self) -> float:
        return self._y

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()


class BoosterBlock(Block):
    """Electric booster: pressure command (Pa) -> output pressure (Pa), both floats.

    Per step:

    1. NaN -> 0 (counted in ``nan_commands``), clamp the command to 0..max_pressure_pa;
    2. dead time of ``dead_time_s / period_s`` periods (exact buffer);
    3. the exact ZOH step of the second-order model in ``x = [P, dP/dt]``;
    4. rate limit: ``|dP/dt| <= rate_limit_pa_s`` on the state and
       ``|P[k+1] - P[k]| <= rate_limit_pa_s * period_s`` on the output;
    5. range: 0 <= P <= max_pressure_pa (dP/dt zeroed if it points outward).

    Steps 4-5 never act in the linear range (small changes, inside the range), where the
    block equals the continuous model exactly.
    """

    def __init__(self, params: BoosterParams, period_s: float):
        params.validate()
        self.period_s = _check_period(period_s)
        self.params = params
        self.delay_steps = whole_steps(params.dead_time_s, self.period_s,
                                       "booster.dead_time_s", "block periods",
                                       allow_zero=True)
        a_c, b_c, _ = booster_matrices(params)
        a, b = zoh(a_c, b_c, self.period_s)
        rate = float(params.rate_limit_pa_s)
        # read by the compiled step (_booster_step)
        self._prm = np.array([float(a[0, 0]), float(a[0, 1]), float(a[1, 0]), float(a[1, 1]),
                              float(b[0, 0]), float(b[1, 0]), rate, rate * self.period_s,
                              float(params.max_pressure_pa)])
        self._st = np.zeros(2)
        self._buf = np.zeros(max(self.delay_steps, 1))
        self._ctr = np.zeros(2, dtype=np.int64)  # delay-line index, NaN commands
        self.reset()

    def reset(self) -> None:
        self._buf[:] = 0.0
        self._st[:] = 0.0
        self._ctr[:] = 0

    @property
    def nan_commands(self) -> int:
        return int(self._ctr[1])

    def step(self, u):
        return _booster_step_entry(float(u), self._st, self._buf, self._ctr, self.delay_steps,
                                   self._prm)

    @property
    def output(self) -> float:
        return float(self._st[0])

    @property
    def state(self) -> np.ndarray:
        """``[P, dP/dt, delayed commands oldest first]``."""
        d = self.delay_steps
        i = int(self._ctr[0])
        delayed = [self._buf[(i + k) % d] for k in range(d)]
        return np.array([self._st[0], self._st[1], *delayed])


@compiled_only
def _booster_step(u, st, buf, ctr, delay, prm):  # pragma: no cover - compiled
    """One booster period (the steps of :class:`BoosterBlock`): ``st`` = [P, dP/dt],
    ``ctr`` = [delay-line index, NaN commands], ``prm`` = the ZOH matrix entries
    a11 a12 a21 a22 b1 b2, the rate limit, its per-period step, the pressure range;
    returns the output pressure at the period's end."""
    if np.isnan(u):
        ctr[1] += 1
        u = 0.0
    pmax = prm[8]
    if u < 0.0:
        u = 0.0
    elif u > pmax:
        u = pmax
    if delay:
        i = ctr[0]
        ref = buf[i]
        buf[i] = u
        ctr[0] = i + 1 if i + 1 < delay else 0
    else:
        ref = u
    p, v = st[0], st[1]
    pn = prm[0] * p + prm[1] * v + prm[4] * ref
    vn = prm[2] * p + prm[3] * v + prm[5] * ref
    rate = prm[6]
    if vn > rate:
        vn = rate
    elif vn < -rate:
        vn = -rate
    dp_max = prm[7]
    if pn > p + dp_max:
        pn = p + dp_max
    elif pn < p - dp_max:
        pn = p - dp_max
    if pn >= pmax:
        pn = pmax
        if vn > 0.0:  # min(vn, 0.0)
            vn = 0.0
    elif pn <= 0.0:
        pn = 0.0
        if vn < 0.0:  # max(vn, 0.0)
            vn = 0.0
    st[0] = pn
    st[1] = vn
    return pn


def caliper_pressures(p_out: float, brake_params: BrakeParams) -> tuple[float, float]:
    """``(front_pa, rear_pa)`` from the booster output: the rear line sees
    ``rear_pressure_ratio`` times the front (the booster brake line)."""
    return p_out, p_out * brake_params.rear_pressure_ratio


def caliper_torques(p_out: float, brake_params: BrakeParams) -> tuple[float, float]:
    """Eq 6 per wheel, ``T_fb = 2 mu_disk P A_cyl r_eff``: ``(front_nm, rear_nm)``
    (magnitudes; the friction torque opposes wheel rotation)."""
    front_pa, rear_pa = caliper_pressures(p_out, brake_params)
    return (brake_params.front.torque_per_pa * front_pa,
            brake_params.rear.torque_per_pa * rear_pa)


# the Python-callable twins of the compiled-only kernels above, for the blocks' own
# methods (the compiled tick calls the kernels: mjcoop.plant.native.compiled_only).
# _motor_envelope and motor_regen_limit have no twin: a run's set-up calls them from
# Python, compiled tick or not, and one compilation then serves both
_motor_step_speed_entry = numba.njit(cache=True)(_motor_step_speed.py_func)
_motor_step_entry = numba.njit(cache=True)(_motor_step.py_func)
_booster_step_entry = numba.njit(cache=True)(_booster_step.py_func)
