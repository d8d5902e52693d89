"""The recorder: one row of the channel table's per-step channels for each physics step.

:func:`record_row` is compiled (numba) and runs inside MuJoCo's passive callback, after the
tyre kernel (:mod:`mjcoop.sim.callback`). It writes the ``recorder`` channels of
:mod:`mjcoop.channels` from MuJoCo's state (time, chassis pose and speeds, accelerometer,
wheel spin and positions), copies the ``tyre`` channels from the tyre kernel's per-wheel
outputs (:mod:`mjcoop.plant.tire`) and the ``input`` channels from the input vector (held
between the loop's and the actuator chain's updates), into a preallocated row array. The
columns come from the channel table, through :data:`LAYOUT`.
"""

from __future__ import annotations

import numba
import numpy as np

from mjcoop.channels import CHANNELS, INPUT_DST, INPUT_SRC, column
from mjcoop.plant.tire import OUT_ALPHA, OUT_FX, OUT_FY, OUT_FZ, OUT_MU, OUT_SLIP

# Layout of the recorder's state vector: the next row, and the time of the last row (one
# row per simulated instant: a second call at the same time writes none).
R_ROW, R_REC_T = 0, 1
N_RECORD_STATE = 2


def reset_state(state: np.ndarray) -> None:
    """No row written yet."""
    state[:] = 0.0
    state[R_REC_T] = np.nan


# What the recorder reads from MuJoCo's state, in the order it computes them, and which
# tyre output each ``tyre`` channel is; the columns come from the channel table.
STATE_SCALARS = ("time_s", "x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "yaw_rate_rad_s",
                 "vehicle_speed_mps", "vehicle_accel_mps2", "ground_speed_mps", "roll_rad")
STATE_WHEELS = ("wheel_speed_rad_s", "wheel_linear_speed_mps", "wheel_x_m", "wheel_y_m")
TYRE_OUTPUTS = {"slip": OUT_SLIP, "slip_angle_rad": OUT_ALPHA, "fz_n": OUT_FZ, "fx_n": OUT_FX,
                "fy_n": OUT_FY, "road_mu": OUT_MU}
_state = [c.name for c in CHANNELS if c.source == "recorder"]
_tyre = [c.name for c in CHANNELS if c.source == "tyre"]
if sorted(STATE_SCALARS + STATE_WHEELS) != sorted(_state) or sorted(TYRE_OUTPUTS) != sorted(_tyre):
    raise ImportError("mjcoop.sim.recorder: the recorded channels differ from mjcoop.channels'")
_NS = len(STATE_SCALARS) + len(STATE_WHEELS)
LAYOUT = np.array([column(n) for n in STATE_SCALARS + STATE_WHEELS]
                  + [len(TYRE_OUTPUTS), *(column(n) for n in TYRE_OUTPUTS), *TYRE_OUTPUTS.values()]
                  + [len(INPUT_SRC), *INPUT_SRC, *INPUT_DST], dtype=np.int64)
"""The row columns of the state channels, then the tyre channels' count, columns and output
columns, then the input vector's count, indices and row columns. It travels with the run's
buffers (not compiled in: numba's cache would keep a stale one)."""


@numba.njit(cache=True, fastmath=False, inline="always")
def record_row(time, xpos, xmat, cvel, subtree_com, qvel, sensordata, wheel_bodies, chassis,
               spin_dofs, acc_adr, r_roll, out, act, rec, state, layout):  # pragma: no cover - compiled
    """Write the row of this instant into ``rec`` (none if ``time`` is the last row's or the
    array is full); return its index, or -1 if none was written."""
    if time == state[R_REC_T]:
        return -1
    row = int(state[R_ROW])
    if row >= rec.shape[0]:
        return -1
    kcol = layout[0:_NS]
    nt = layout[_NS]
    tcol = layout[_NS + 1:_NS + 1 + nt]
    tout = layout[_NS + 1 + nt:_NS + 1 + 2 * nt]
    a = _NS + 1 + 2 * nt
    nin = layout[a]
    in_src = layout[a + 1:a + 1 + nin]
    in_dst = layout[a + 1 + nin:a + 1 + 2 * nin]
    b = chassis
    hx = xmat[b, 0]
    hy = xmat[b, 3]
    hn = np.sqrt(hx * hx + hy * hy)
    r = rec[row]
    r[kcol[0]] = time
    r[kcol[1]] = subtree_com[b, 0]
    r[kcol[2]] = subtree_com[b, 1]
    r[kcol[3]] = subtree_com[b, 2]
    r[kcol[4]] = np.arctan2(hy, hx)
    r[kcol[5]] = -np.arcsin(min(1.0, max(-1.0, xmat[b, 6])))
    r[kcol[6]] = cvel[b, 2]
    r[kcol[7]] = (cvel[b, 3] * hx + cvel[b, 4] * hy) / hn
    r[kcol[8]] = sensordata[acc_adr]
    # the speed over the road: a car sliding sideways reads ~0 along its heading while
    # it still moves
    r[kcol[9]] = np.sqrt(cvel[b, 3] * cvel[b, 3] + cvel[b, 4] * cvel[b, 4])
    r[kcol[10]] = np.arctan2(xmat[b, 7], xmat[b, 8])
    for q in range(in_src.size):  # the held inputs, as the channel table lays them out
        r[in_dst[q]] = act[in_src[q]]
    for i in range(4):
        w = qvel[spin_dofs[i]]
        r[kcol[11] + i] = w
        r[kcol[12] + i] = w * r_roll
        r[kcol[13] + i] = xpos[wheel_bodies[i], 0]
        r[kcol[14] + i] = xpos[wheel_bodies[i], 1]
        for c in range(nt):
            r[tcol[c] + i] = out[i, tout[c]]
    state[R_ROW] = row + 1
    state[R_REC_T] = time
    return row
