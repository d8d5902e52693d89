"""Tyre forces, applied to MuJoCo through its passive-force callback.

Each step MuJoCo calls ``mjcb_passive`` inside ``mj_step``; the callback runs a compiled
(numba) kernel that reads the wheel kinematics MuJoCo has just computed and writes each
tyre's force into ``xfrc_applied`` at the contact point, plus the aerodynamic drag on the
chassis. MuJoCo integrates the result: there is no side integrator of the car's motion.

Per wheel (road plane z = 0, wheel axle = the wheel body's y axis):

* **Normal load** ``F_z = k_z (r0 - h) + c_z (-dh/dt)`` (>= 0) from the wheel centre
  height ``h`` that MuJoCo simulates, so pitch, load transfer and bounce are the
  multibody's own.
* **Slip** as the paper defines it, braking positive: ``lambda = (V - r w) / V`` with V
  the wheel centre's speed along the wheel heading and ``r w`` the circumferential speed
  of the contact point (the loaded radius h). Lateral slip ``tan(alpha) = -V_sy / V``.
* **Transient slip: a carcass in series with the contact** (the single-contact-point
  model in Rill's form, TMeasy). Per unit load, a carcass of deflection ``sigma q`` pushes
  with ``slope q`` (``slope`` = d mu / d s at 0, so ``sigma`` is the relaxation length)
  plus its damper ``d sigma dq/dt / F_z``; the road takes that force through the contact,
  ``g (u - sigma dq/dt) / V``, with ``u`` the rim's slip velocity and ``g = mu(s) / s`` the
  secant of the curve at the *kinematic* slip ``s = |u| / V``. Equal forces give
  ``sigma (g + V d / F_z) dq/dt = g u - V slope q`` (backward Euler) and the force
  ``n = g (slope q + d u / F_z) / (g + V d / F_z)``, a weighted mean of the carcass
  spring's force and the curve's force at the kinematic slip. Hence:

  - steady state: ``n = mu(s)``, the curve at the kinematic slip, at every speed;
  - small slip: ``sigma dq/dt = u - V q``, the classic relaxation length (0.25 m);
  - large slip: the relaxation length shrinks to ``sigma g / slope`` (Pacejka's and Rill's
    nonlinear transient models): the carcass stores only the deflection its force needs,
    a few mm, so a wheel that locks or is released follows the curve within mm of travel.
    (A constant sigma on the slip made a locked wheel's slip state stand for 25 cm of
    carcass wind-up, which gave forces above the curve and, released, spun the wheel up
    ahead of the car.) ``|n|`` never exceeds the curve's peak, and exceeds ``mu(s)`` only
    while a wound-up carcass unwinds under a falling slip;
  - the damper (``carcass_damping_nspm``, 0.65-1.2 of critical for the wheel spinning on
    the carcass spring) damps the wheel's ring on the tyre at every speed.
* **Low speed**: the speed in the transport terms (``V dq``, ``V d``) is floored at
  ``V_FLOOR_MPS`` = 0.05 m/s; the slip ``s`` keeps the true speed, so a locked wheel is at
  slip 1 down to standstill. Below the floor the steady force fades as ``mu(s) V / v_floor``
  (regularised Coulomb friction): no 0/0, no chatter, and a stopped tyre holds no force,
  so a stopped car comes to rest and stays there.
* **Combined slip**: the lateral slip velocity is scaled by ``C_a / C_k`` onto the
  longitudinal curve, ``u = (V_sx, V_sy C_a / C_k)``, ``s = |u| / V``, and both directions
  obey the equations above with the same ``g``: the forces lie along ``(q, u)`` and the
  resultant never exceeds the friction circle. Pure braking reproduces the Burckhardt curve
  exactly; cornering stiffness is ``C_a = cornering_stiffness_per_load * F_z``.
* **Rolling resistance**: a moment ``-f_r F_z h tanh(w / 1 rad/s)`` about the axle.

Forces are applied at the contact point ``(x_c, y_c, 0)`` of the wheel body, so the
longitudinal force decelerates the wheel's spin through its lever arm h, and the lateral
and longitudinal forces pitch and yaw the chassis through the suspension joints.
"""

from __future__ import annotations

import threading

import mujoco
import numba
import numpy as np

from mjcoop.channels import CHANNELS, INPUT_DST, INPUT_SRC, N_COLUMNS, N_INPUTS, column
from mjcoop.inputs.params import VehicleParams
from mjcoop.plant import native

# Layout of the per-wheel output row of the kernel.
OUT_FZ, OUT_FX, OUT_FY, OUT_SLIP, OUT_ALPHA, OUT_MU, OUT_KAPPA_T, OUT_VX = range(8)
N_OUT = 8
# Layout of the parameter vector.
(P_R0, P_KZ, P_CZ, P_SIGMA, P_CALPHA, P_VFLOOR, P_DAMP, P_FROLL, P_DRAG) = range(9)
N_PARAM = 9
V_FLOOR_MPS = 0.05
"""Regularisation speed of the contact: below it the sliding force fades in proportion
to the speed (regularised Coulomb friction), so a stopped tyre holds no force."""
SLIP_EPS_MPS = 1e-3
"""Guard of the kinematic slip's denominator against 0/0 at exact standstill."""
SLIP_SPEED_FLOOR_MPS = 0.5
"""The reported kinematic slip divides by max(|V|, this): finite at standstill."""


def param_vector(p: VehicleParams) -> np.ndarray:
    t, c = p.tire, p.chassis
    v = np.zeros(N_PARAM)
    v[P_R0] = t.radius_m
    v[P_KZ] = t.vertical_stiffness_npm
    v[P_CZ] = t.vertical_damping_nspm
    v[P_SIGMA] = t.relaxation_length_m
    v[P_CALPHA] = t.cornering_stiffness_per_load
    v[P_VFLOOR] = V_FLOOR_MPS
    v[P_DAMP] = t.carcass_damping_nspm
    v[P_FROLL] = t.rolling_resistance
    v[P_DRAG] = 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2
    return v


# Layout of the state vector.
S_LAST_T, S_ROW, S_REC_T, S_BAD, S_BAD_VALUE, S_SPEED = 8, 9, 10, 11, 12, 13
# The stop and the divergence at the exact step, for a loop that steps MuJoCo several steps
# per call: the first row (= physics step) at or after S_BRAKE_ROW whose ground speed is
# below S_V_STOP (-1: none yet), and the row and time at which S_BAD was first set.
S_STOP_ROW, S_BRAKE_ROW, S_V_STOP, S_BAD_ROW, S_BAD_T = 14, 15, 16, 17, 18
N_STATE = 19
# What the kernel records from MuJoCo's state, in the order it computes them; the columns
# come from the channel table (mjcoop.channels), as does the copy of the input vector.
KERNEL_SCALARS = ("time_s", "x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "yaw_rate_rad_s",
                  "vehicle_speed_mps", "vehicle_accel_mps2", "ground_speed_mps", "roll_rad")
KERNEL_WHEELS = ("wheel_speed_rad_s", "wheel_linear_speed_mps", "slip", "slip_angle_rad", "fz_n",
                 "fx_n", "fy_n", "road_mu", "wheel_x_m", "wheel_y_m")
_kernel = {c.name for c in CHANNELS if c.source == "kernel"}
if set(KERNEL_SCALARS) | set(KERNEL_WHEELS) != _kernel or len(KERNEL_SCALARS) + len(KERNEL_WHEELS) != len(_kernel):
    raise ImportError("mjcoop.plant.tire: the kernel's channels differ from mjcoop.channels'")
_RECORD_LAYOUT = np.array([column(n) for n in KERNEL_SCALARS + KERNEL_WHEELS]
                          + [len(INPUT_SRC), *INPUT_SRC, *INPUT_DST], dtype=np.int64)
_NK = len(KERNEL_SCALARS) + len(KERNEL_WHEELS)
BAD_NAMES = ("", "tyre normal load fz_n", "tyre force fx_n", "tyre force fy_n",
             "vehicle speed", "chassis height z_m", "wheel speed", "MuJoCo state")


@numba.njit(cache=True, fastmath=False)
def tire_kernel(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, wheel_bodies, chassis,
                prm, road_starts, road_coef, state, out, rec, qvel, sensordata, act,
                spin_dofs, acc_adr, r_roll, kcol, in_src, in_dst):  # pragma: no cover - compiled
    """Compute and apply tyre and drag forces; record one row per new time.

    ``state``: the transient slips q_x(4), q_y(4) (lateral scaled by C_a / C_k), then the
    S_* slots."""
    r0 = prm[P_R0]
    kz = prm[P_KZ]
    cz = prm[P_CZ]
    sigma = prm[P_SIGMA]
    calpha = prm[P_CALPHA]
    vfloor = prm[P_VFLOOR]
    damp = prm[P_DAMP]
    froll = prm[P_FROLL]
    dt = time - state[S_LAST_T]
    advance = dt > 0.0
    was_bad = state[S_BAD] != 0.0
    if dt < 0.0 and state[S_BAD] == 0.0:
        # time went backwards: MuJoCo found a non-finite state and reset the data
        state[S_BAD] = 7.0
        state[S_BAD_VALUE] = state[S_LAST_T]
    state[S_LAST_T] = time
    root = chassis
    cx = subtree_com[root, 0]
    cy = subtree_com[root, 1]
    cz0 = subtree_com[root, 2]
    npatch = road_starts.shape[0]
    for i in range(4):
        b = wheel_bodies[i]
        px = xpos[b, 0]
        py = xpos[b, 1]
        h = xpos[b, 2]
        ax = xmat[b, 1]
        ay = xmat[b, 4]
        # heading on the ground: axle x up, normalised
        ex = ay
        ey = -ax
        n = np.sqrt(ex * ex + ey * ey)
        ex /= n
        ey /= n
        wx = cvel[b, 0]
        wy = cvel[b, 1]
        wz = cvel[b, 2]
        rx = px - cx
        ry = py - cy
        rz = h - cz0
        vcx = cvel[b, 3] + wy * rz - wz * ry
        vcy = cvel[b, 4] + wz * rx - wx * rz
        vcz = cvel[b, 5] + wx * ry - wy * rx
        # contact point velocity on the wheel body: v_c + w x (0, 0, -h)
        vpx = vcx - h * wy
        vpy = vcy + h * wx
        vx = vcx * ex + vcy * ey
        vsx = vpx * ex + vpy * ey
        vsy = -vpx * ey + vpy * ex
        # normal load
        defl = r0 - h
        fz = 0.0
        if defl > 0.0:
            fz = kz * defl - cz * vcz
            if fz < 0.0:
                fz = 0.0
        avx = abs(vx)
        # surface under the contact point
        k = 0
        for j in range(1, npatch):
            if px >= road_starts[j]:
                k = j
        side = 0 if py >= 0.0 else 1
        c1 = road_coef[k, side, 0]
        c2 = road_coef[k, side, 1]
        c3 = road_coef[k, side, 2]
        slope = road_coef[k, side, 3]
        # rim slip velocity, lateral scaled onto the longitudinal curve (C_a / C_k)
        ux = vsx
        uy = vsy * (calpha / slope)
        # secant g = mu(s) / s of the curve at the kinematic slip s = |u| / vs. vs is the
        # true speed, so a locked wheel is at slip 1 down to standstill; a tyre that
        # slides faster than it rolls (locked, sideways) reads its sliding speed, capped
        # at vfloor: the curve is taken at min(s, 1) exactly, and the steady force below
        # is mu(min(s, 1)) times vs / vref <= 1 (the fade of regularised friction)
        un = np.sqrt(ux * ux + uy * uy)
        vs = un if un < vfloor else vfloor
        if avx > vs:
            vs = avx
        if vs < SLIP_EPS_MPS:
            vs = SLIP_EPS_MPS
        s = un / vs
        if s > 1e-9:
            se = s if s < 1.0 else 1.0
            g = (c1 * (1.0 - np.exp(-c2 * se)) - c3 * se) / s
        else:
            g = slope
        vref = avx if avx > vfloor else vfloor
        dl = 0.0  # carcass damping per unit load (s/m)
        if fz > 1.0:
            dl = damp / fz
        den = g + vref * dl
        if advance:
            # backward Euler of sigma (g + vref dl) dq/dt = g u - vref slope q
            a = sigma * den
            bq = a + dt * vref * slope
            state[i] = (a * state[i] + dt * g * ux) / bq
            state[4 + i] = (a * state[4 + i] + dt * g * uy) / bq
        # the contact force equals the carcass force (spring slope q, damper dl u):
        # a blend of the carcass spring and the curve's force at the kinematic slip
        sx = g * (slope * state[i] + dl * ux) / den
        sy = g * (slope * state[4 + i] + dl * uy) / den
        fx = -fz * sx
        fy = -fz * sy
        wa = wx * ax + wy * ay + wz * xmat[b, 7]
        trr = -froll * fz * h * np.tanh(wa)
        fwx = fx * ex - fy * ey
        fwy = fx * ey + fy * ex
        xfrc[b, 0] = fwx
        xfrc[b, 1] = fwy
        xfrc[b, 2] = fz
        # moment of the contact force about the wheel centre, plus rolling resistance
        xfrc[b, 3] = h * fwy + trr * ax
        xfrc[b, 4] = -h * fwx + trr * ay
        xfrc[b, 5] = trr * xmat[b, 7]
        out[i, OUT_FZ] = fz
        out[i, OUT_FX] = fx
        out[i, OUT_FY] = fy
        out[i, OUT_SLIP] = vsx / (avx if avx > 0.5 else 0.5)
        out[i, OUT_ALPHA] = np.arctan2(-vsy, avx if avx > 0.5 else 0.5)
        out[i, OUT_MU] = road_coef[k, side, 4]
        out[i, OUT_KAPPA_T] = state[i]
        out[i, OUT_VX] = vx
    # aerodynamic drag on the chassis, opposite its horizontal velocity
    b = chassis
    rx = xipos[b, 0] - cx
    ry = xipos[b, 1] - cy
    rz = xipos[b, 2] - cz0
    wx = cvel[b, 0]
    wy = cvel[b, 1]
    wz = cvel[b, 2]
    vx = cvel[b, 3] + wy * rz - wz * ry
    vy = cvel[b, 4] + wz * rx - wx * rz
    sp = np.sqrt(vx * vx + vy * vy)
    xfrc[b, 0] = -prm[P_DRAG] * sp * vx
    xfrc[b, 1] = -prm[P_DRAG] * sp * vy
    # heading, speed, divergence check
    hx = xmat[b, 0]
    hy = xmat[b, 3]
    hn = np.sqrt(hx * hx + hy * hy)
    speed = (cvel[b, 3] * hx + cvel[b, 4] * hy) / hn
    # the run ends on the speed over the road: a car sliding sideways reads ~0 along
    # its heading while it still moves
    ground = np.sqrt(cvel[b, 3] * cvel[b, 3] + cvel[b, 4] * cvel[b, 4])
    state[S_SPEED] = ground
    if state[S_BAD] == 0.0:
        for i in range(4):
            for j, code in ((OUT_FZ, 1.0), (OUT_FX, 2.0), (OUT_FY, 3.0)):
                v = out[i, j]
                if not np.isfinite(v) or abs(v) > 1e6:
                    state[S_BAD] = code
                    state[S_BAD_VALUE] = v
            v = qvel[spin_dofs[i]]
            if not np.isfinite(v) or abs(v) > 1e4:
                state[S_BAD] = 6.0
                state[S_BAD_VALUE] = v
        if not np.isfinite(speed) or abs(speed) > 1e3:
            state[S_BAD] = 4.0
            state[S_BAD_VALUE] = speed
        z = subtree_com[b, 2]
        if not np.isfinite(z) or abs(z) > 10.0:
            state[S_BAD] = 5.0
            state[S_BAD_VALUE] = z
    if not was_bad and state[S_BAD] != 0.0:
        state[S_BAD_ROW] = state[S_ROW]
        state[S_BAD_T] = time
    # recorder: one row per simulated instant
    if time != state[S_REC_T]:
        row = int(state[S_ROW])
        if row < rec.shape[0]:
            r = rec[row]
            r[kcol[0]] = time
            r[kcol[1]] = cx
            r[kcol[2]] = cy
            r[kcol[3]] = cz0
            r[kcol[4]] = np.arctan2(hy, hx)
            r[kcol[5]] = -np.arcsin(min(1.0, max(-1.0, xmat[b, 6])))
            r[kcol[6]] = cvel[b, 2]
            r[kcol[7]] = speed
            r[kcol[8]] = sensordata[acc_adr]
            r[kcol[9]] = ground
            r[kcol[10]] = np.arctan2(xmat[b, 7], xmat[b, 8])
            for q in range(in_src.size):  # the held inputs, as the channel table lays them out
                r[in_dst[q]] = act[in_src[q]]
            for i in range(4):
                w = qvel[spin_dofs[i]]
                r[kcol[11] + i] = w
                r[kcol[12] + i] = w * r_roll
                r[kcol[13] + i] = out[i, OUT_SLIP]
                r[kcol[14] + i] = out[i, OUT_ALPHA]
                r[kcol[15] + i] = out[i, OUT_FZ]
                r[kcol[16] + i] = out[i, OUT_FX]
                r[kcol[17] + i] = out[i, OUT_FY]
                r[kcol[18] + i] = out[i, OUT_MU]
                r[kcol[19] + i] = xpos[wheel_bodies[i], 0]
                r[kcol[20] + i] = xpos[wheel_bodies[i], 1]
            state[S_ROW] = row + 1
            state[S_REC_T] = time
            if state[S_STOP_ROW] < 0.0 and row >= state[S_BRAKE_ROW] and ground < state[S_V_STOP]:
                state[S_STOP_ROW] = row


@numba.njit(cache=True, inline="always")
def tire_step(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, qvel, sensordata, pack, rec,
              ipack):  # pragma: no cover - compiled
    """The run's own arrays travel packed in one float and one int buffer, unpacked here as
    views. Inlined into the compiled callback (:func:`_passive`): one compilation fewer
    when numba's cache is cold."""
    npatch = ipack[10]
    o = ipack[11:19]
    prm = pack[o[0]:o[1]]
    road_starts = pack[o[1]:o[2]]
    road_coef = pack[o[2]:o[3]].reshape((npatch, 2, 5))
    state = pack[o[3]:o[4]]
    out = pack[o[4]:o[5]].reshape((4, N_OUT))
    act = pack[o[5]:o[6]]
    r_roll = pack[o[6]]
    kcol = ipack[19:19 + _NK]  # the record layout (_RECORD_LAYOUT) follows the offsets
    nin = ipack[19 + _NK]
    in_src = ipack[20 + _NK:20 + _NK + nin]
    in_dst = ipack[20 + _NK + nin:20 + _NK + 2 * nin]
    tire_kernel(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, ipack[0:4], ipack[4], prm,
                road_starts, road_coef, state, out, rec, qvel, sensordata, act, ipack[5:9],
                ipack[9], r_roll, kcol, in_src, in_dst)


# Layout of a run's context array, which the native callback reads through the slot of
# mjcoop.plant.native: the MjData it serves, the address of its time, its arrays' and the
# run's buffers' addresses, then their sizes.
(C_DATA, C_TIME, C_XPOS, C_XMAT, C_XIPOS, C_CVEL, C_COM, C_XFRC, C_QVEL, C_SENS, C_PACK, C_REC,
 C_IPACK, C_NBODY, C_NV, C_NSENS, C_NPACK, C_NROWS, C_NCOLS, C_NIPACK) = range(20)
N_CTX = 20
_PASSIVE_SIG = numba.types.void(numba.types.voidptr, numba.types.voidptr)


def _passive(m_ptr, d_ptr):  # pragma: no cover - compiled
    """MuJoCo's passive callback, compiled: the run's arrays from its context, then
    :func:`tire_step`. Another MjData than the run's is left alone."""
    a = native.context_address()
    if a == 0:
        return
    c = native.i64_array_1d(a, (N_CTX,))
    if native.address_of(d_ptr) != c[C_DATA]:
        return
    nb = c[C_NBODY]
    a1 = native.f64_array_1d
    a2 = native.f64_array_2d
    tire_step(a1(c[C_TIME], (1,))[0], a2(c[C_XPOS], (nb, 3)), a2(c[C_XMAT], (nb, 9)),
              a2(c[C_XIPOS], (nb, 3)), a2(c[C_CVEL], (nb, 6)), a2(c[C_COM], (nb, 3)),
              a2(c[C_XFRC], (nb, 6)), a1(c[C_QVEL], (c[C_NV],)), a1(c[C_SENS], (c[C_NSENS],)),
              a1(c[C_PACK], (c[C_NPACK],)), a2(c[C_REC], (c[C_NROWS], c[C_NCOLS])),
              native.i64_array_1d(c[C_IPACK], (c[C_NIPACK],)))


_native: list = [None]


def native_passive():
    """The compiled callback (compiled, or loaded from numba's cache, on first use: not at
    import, so that commands that do not run cost nothing)."""
    if _native[0] is None:
        _native[0] = numba.cfunc(_PASSIVE_SIG, cache=True)(_passive)
    return _native[0]


_lock = threading.Lock()
_owner: list[int | None] = [None]


class exclusive:
    """Hold MuJoCo's process-global callbacks for one run: from building the model to
    the end of the loop. A run in another thread waits; a second run entered from the
    same thread (e.g. from inside a controller) is refused."""

    def __enter__(self):
        me = threading.get_ident()
        if _owner[0] == me:
            raise RuntimeError(
                "another mjcoop run is active in this thread; MuJoCo's callbacks are "
                "process-global, so runs cannot be nested or interleaved"
            )
        _lock.acquire()
        _owner[0] = me
        return self

    def __exit__(self, *exc) -> None:
        _owner[0] = None
        _lock.release()


class TireForces:
    """Tyre state and the passive callback of one run.

    Use as a context manager inside :class:`exclusive`: it installs the callback on
    enter and restores the previous one on exit. The callback ignores any ``MjData``
    but its own.
    """
    def __init__(self, car, data: mujoco.MjData, road, n_rows: int = 1):
        self.car = car
        self.data = data
        prm = param_vector(car.params)
        starts, coef = road.as_arrays()
        parts = [prm, starts, coef.ravel(), np.zeros(N_STATE), np.zeros(4 * N_OUT),
                 np.zeros(N_INPUTS), np.array([car.rolling_radius_m])]
        offsets = np.cumsum([0] + [len(x) for x in parts])
        self.pack = np.concatenate(parts)
        views = [self.pack[offsets[i]:offsets[i + 1]] for i in range(len(parts))]
        self.prm, self.road_starts = views[0], views[1]
        self.road_coef = views[2].reshape(coef.shape)
        self.state = views[3]
        self.out = views[4].reshape(4, N_OUT)
        self.act = views[5]
        self.ipack = np.array([*car.wheel_bodies, car.chassis_body, *car.spin_dofs,
                               car.accel_sensor_adr, len(starts), *offsets, *_RECORD_LAYOUT],
                              dtype=np.int64)
        self.rec = np.zeros((max(int(n_rows), 1), N_COLUMNS))
        self._prev = None
        self.reset()
        d = data
        self._args = (d.xpos, d.xmat, d.xipos, d.cvel, d.subtree_com, d.xfrc_applied, d.qvel,
                      d.sensordata, self.pack, self.rec, self.ipack)
        ctx = np.zeros(N_CTX, dtype=np.int64)
        ctx[C_DATA] = d._address
        ctx[C_TIME] = native.time_address(d)
        for i, a in enumerate(self._args):
            ctx[C_XPOS + i] = a.ctypes.data
        ctx[C_NBODY:] = (d.xpos.shape[0], d.qvel.size, d.sensordata.size, self.pack.size,
                         self.rec.shape[0], self.rec.shape[1], self.ipack.size)
        self._ctx = ctx
        self._prev_ctx = 0

    def reset(self) -> None:
        self.state[:] = 0.0
        self.state[S_LAST_T] = np.nan
        self.state[S_REC_T] = np.nan
        self.state[S_STOP_ROW] = -1.0

    @property
    def rows(self) -> int:
        return int(self.state[S_ROW])

    def compute(self) -> None:
        """Evaluate the forces at the current state without advancing the slip state."""
        d = self.data
        keep = self.state[[S_LAST_T, S_ROW, S_REC_T]]
        self.state[S_LAST_T] = d.time
        self.state[S_REC_T] = d.time
        # through the compiled callback itself (one compilation of the kernel, not two)
        prev = native.set_context(self._ctx.ctypes.data)
        try:
            native_passive().ctypes(None, d._address)
        finally:
            native.set_context(prev)
        self.state[[S_LAST_T, S_ROW, S_REC_T]] = keep

    def __enter__(self):
        if _owner[0] != threading.get_ident():
            raise RuntimeError("TireForces must be entered inside mjcoop.plant.tire.exclusive()")
        cb = self._cb = native_passive().ctypes  # a C function pointer: MuJoCo calls it, no Python
        self._prev = mujoco.get_mjcb_passive()
        self._prev_ctx = native.set_context(self._ctx.ctypes.data)
        mujoco.set_mjcb_passive(cb)
        return self

    def __exit__(self, *exc) -> None:
        mujoco.set_mjcb_passive(self._prev)
        native.set_context(self._prev_ctx)
        self._prev = None
