"""MuJoCo's passive callback of one run: tyre forces, state checks, recorder, one native call.

Each step MuJoCo calls ``mjcb_passive`` inside ``mj_step``. The run's callback is one numba
``@cfunc`` (a C function pointer: MuJoCo calls it, no Python per step; it finds the run's
arrays through the context slot of :mod:`mjcoop.plant.native`) that calls, in this order,
the tyre kernel (:func:`mjcoop.plant.tire.tire_kernel`: forces into ``xfrc_applied``, the
tyre quantities into its outputs), the divergence check (:mod:`mjcoop.sim.checks`), the
recorder (:func:`mjcoop.sim.recorder.record_row`) and the stop detection; the last three
are inlined into it (numba's ``inline="always"``), so the split costs no calls per step
over the one kernel it replaced (a plain call passes each array as a handful of
scalars). The composition
lives here, in the simulation layer, because it joins a plant kernel with the simulation's
own: the plant does not import the simulation.

numba caches the callback by this file only: after editing one of the kernels it calls
(``mjcoop/plant/tire.py``, ``mjcoop/plant/native.py``, ``mjcoop/sim/recorder.py``,
``mjcoop/sim/checks.py``), delete this folder's ``__pycache__/*.nbi`` and ``*.nbc`` (or
the whole ``NUMBA_CACHE_DIR``), or the old code runs on.
"""

from __future__ import annotations

import threading

import mujoco
import numba
import numpy as np

from mjcoop.channels import N_COLUMNS, N_INPUTS
from mjcoop.plant import native
from mjcoop.plant import tire as tire_mod
from mjcoop.plant.tire import N_OUT, N_TIRE_STATE, T_LAST_T, param_vector, tire_kernel
from mjcoop.sim import checks, recorder
from mjcoop.sim.checks import C_LAST_T, N_CHECK_STATE, check_divergence, detect_stop
from mjcoop.sim.recorder import LAYOUT, N_RECORD_STATE, R_REC_T, R_ROW, record_row

# Layout of the run's int buffer: the wheel bodies, the chassis body, the spin dofs, the
# accelerometer's address, the road's patch count, the float buffer's offsets (one per
# part, and its end), then the recorder's layout (mjcoop.sim.recorder.LAYOUT).
I_WHEELS, I_CHASSIS, I_SPIN, I_ACC, I_NPATCH, I_OFFSETS = 0, 4, 5, 9, 10, 11
# The parts of the float buffer, in this order.
(F_PRM, F_STARTS, F_COEF, F_TIRE, F_OUT, F_ACT, F_RROLL, F_RECORD, F_CHECK) = range(9)
N_PARTS = 9
I_LAYOUT = I_OFFSETS + N_PARTS + 1


@numba.njit(cache=True, inline="always")
def step(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, qvel, sensordata, pack, rec,
         ipack):  # pragma: no cover - compiled
    """One call of the callback. The run's own arrays travel packed in one float and one
    int buffer, unpacked here as views. Inlined into the compiled callback
    (:func:`_passive`): one compilation fewer when numba's cache is cold."""
    o = ipack[I_OFFSETS:I_OFFSETS + N_PARTS + 1]
    npatch = ipack[I_NPATCH]
    wheels = ipack[I_WHEELS:I_WHEELS + 4]
    chassis = ipack[I_CHASSIS]
    spin = ipack[I_SPIN:I_SPIN + 4]
    out = pack[o[F_OUT]:o[F_OUT + 1]].reshape((4, N_OUT))
    cstate = pack[o[F_CHECK]:o[F_CHECK + 1]]
    rstate = pack[o[F_RECORD]:o[F_RECORD + 1]]
    tire_kernel(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, wheels, chassis,
                pack[o[F_PRM]:o[F_PRM + 1]], pack[o[F_STARTS]:o[F_STARTS + 1]],
                pack[o[F_COEF]:o[F_COEF + 1]].reshape((npatch, 2, 5)),
                pack[o[F_TIRE]:o[F_TIRE + 1]], out)
    check_divergence(time, xmat, cvel, subtree_com, qvel, chassis, spin, out, cstate,
                     rstate[R_ROW])
    row = record_row(time, xpos, xmat, cvel, subtree_com, qvel, sensordata, wheels, chassis,
                     spin, ipack[I_ACC], pack[o[F_RROLL]], out, pack[o[F_ACT]:o[F_ACT + 1]],
                     rec, rstate, ipack[I_LAYOUT:])
    detect_stop(cvel, chassis, cstate, row)


# Layout of a run's context array, which the native callback reads through the slot of
# mjcoop.plant.native: the MjData it serves, the address of its time, its arrays' and the
# run's buffers' addresses, then their sizes.
(C_DATA, C_TIME, C_XPOS, C_XMAT, C_XIPOS, C_CVEL, C_COM, C_XFRC, C_QVEL, C_SENS, C_PACK, C_REC,
 C_IPACK, C_NBODY, C_NV, C_NSENS, C_NPACK, C_NROWS, C_NCOLS, C_NIPACK) = range(20)
N_CTX = 20
_PASSIVE_SIG = numba.types.void(numba.types.voidptr, numba.types.voidptr)


def _passive(m_ptr, d_ptr):  # pragma: no cover - compiled
    """MuJoCo's passive callback, compiled: the run's arrays from its context, then
    :func:`step`. Another MjData than the run's is left alone."""
    a = native.context_address()
    if a == 0:
        return
    c = native.i64_array_1d(a, (N_CTX,))
    if native.address_of(d_ptr) != c[C_DATA]:
        return
    nb = c[C_NBODY]
    a1 = native.f64_array_1d
    a2 = native.f64_array_2d
    step(a1(c[C_TIME], (1,))[0], a2(c[C_XPOS], (nb, 3)), a2(c[C_XMAT], (nb, 9)),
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


class PassiveCallback:
    """The buffers and the passive callback of one run.

    ``out``: the tyre kernel's per-wheel outputs (mjcoop.plant.tire's OUT_* columns);
    ``act``: the input vector (mjcoop.channels' ``input`` channels), which the loop and
    the actuator chain fill; ``rec``: the recorder's rows (``rows`` of them written);
    ``record_state``, ``check_state``: the recorder's and the checks' state vectors
    (mjcoop.sim.recorder's R_*, mjcoop.sim.checks' C_* slots).

    Use as a context manager inside :class:`exclusive`: it installs the callback on
    enter and restores the previous one on exit. The callback ignores any ``MjData``
    but its own.
    """

    def __init__(self, car, data: mujoco.MjData, road, n_rows: int = 1):
        self.car = car
        self.data = data
        starts, coef = road.as_arrays()
        parts = [None] * N_PARTS
        parts[F_PRM] = param_vector(car.params)
        parts[F_STARTS] = starts
        parts[F_COEF] = coef.ravel()
        parts[F_TIRE] = np.zeros(N_TIRE_STATE)
        parts[F_OUT] = np.zeros(4 * N_OUT)
        parts[F_ACT] = np.zeros(N_INPUTS)
        parts[F_RROLL] = np.array([car.rolling_radius_m])
        parts[F_RECORD] = np.zeros(N_RECORD_STATE)
        parts[F_CHECK] = np.zeros(N_CHECK_STATE)
        offsets = np.cumsum([0] + [len(x) for x in parts])
        self.pack = np.concatenate(parts)
        views = [self.pack[offsets[i]:offsets[i + 1]] for i in range(N_PARTS)]
        self.tire_state = views[F_TIRE]
        self.out = views[F_OUT].reshape(4, N_OUT)
        self.act = views[F_ACT]
        self.record_state = views[F_RECORD]
        self.check_state = views[F_CHECK]
        self.ipack = np.array([*car.wheel_bodies, car.chassis_body, *car.spin_dofs,
                               car.accel_sensor_adr, len(starts), *offsets, *LAYOUT],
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
        tire_mod.reset_state(self.tire_state)
        recorder.reset_state(self.record_state)
        checks.reset_state(self.check_state)

    @property
    def rows(self) -> int:
        return int(self.record_state[R_ROW])

    def compute(self) -> None:
        """Evaluate the forces at the current state without advancing the slip state and
        without recording a row."""
        d = self.data
        ts, rs, cs = self.tire_state, self.record_state, self.check_state
        keep = (ts[T_LAST_T], rs[R_ROW], rs[R_REC_T], cs[C_LAST_T])
        ts[T_LAST_T] = rs[R_REC_T] = cs[C_LAST_T] = d.time
        # through the compiled callback itself (one compilation of the kernels, not two)
        prev = native.set_context(self._ctx.ctypes.data)
        try:
            native_passive().ctypes(None, d._address)
        finally:
            native.set_context(prev)
        ts[T_LAST_T], rs[R_ROW], rs[R_REC_T], cs[C_LAST_T] = keep

    def __enter__(self):
        if _owner[0] != threading.get_ident():
            raise RuntimeError("PassiveCallback must be entered inside "
                               "mjcoop.sim.callback.exclusive()")
        cb = self._cb = native_passive().ctypes  # a C function pointer: MuJoCo calls it, no Python
        self._prev = mujoco.get_mjcb_passive()
        self._prev_ctx = native.set_context(self._ctx.ctypes.data)
        mujoco.set_mjcb_passive(cb)
        return self

    def __exit__(self, *exc) -> None:
        mujoco.set_mjcb_passive(self._prev)
        native.set_context(self._prev_ctx)
        self._prev = None
