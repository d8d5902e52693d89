"""The run's state checks, at the step they happen: divergence and the stop.

Both are compiled (numba) and run inside MuJoCo's passive callback
(:mod:`mjcoop.sim.callback`), so a loop that makes several physics steps per
``mj_step(m, d, n)`` call still learns the exact step: :func:`check_divergence` flags the
first non-finite or huge quantity (tyre load and forces, wheel spin, speed, chassis height,
or MuJoCo resetting its data after a bad state) with the row and time it was found;
:func:`detect_stop` notes the first recorded row, from the braking row on, whose speed over
the road is below the stop speed. The loop reads the results (:data:`BAD_NAMES` names the
quantity) and ends the run.
"""

from __future__ import annotations

import numba
import numpy as np

from mjcoop.plant.tire import OUT_FX, OUT_FY, OUT_FZ

# Layout of the checks' state vector: the time of the last call, the divergence found
# (C_BAD: an index of BAD_NAMES, 0: none; its value, row and time), the stop (C_STOP_ROW:
# the first row at or after C_BRAKE_ROW whose ground speed is below C_V_STOP; -1: none yet).
C_LAST_T, C_BAD, C_BAD_VALUE, C_BAD_ROW, C_BAD_T, C_STOP_ROW, C_BRAKE_ROW, C_V_STOP = range(8)
N_CHECK_STATE = 8
BAD_NAMES = ("", "tyre normal load fz_n", "tyre force fx_n", "tyre force fy_n",
             "vehicle speed", "chassis height z_m", "wheel speed", "MuJoCo state")


def reset_state(state: np.ndarray) -> None:
    """Nothing found, no time seen yet; the loop sets C_BRAKE_ROW and C_V_STOP."""
    state[:] = 0.0
    state[C_LAST_T] = np.nan
    state[C_STOP_ROW] = -1.0


@numba.njit(cache=True, fastmath=False, inline="always")
def check_divergence(time, xmat, cvel, subtree_com, qvel, chassis, spin_dofs, out, state,
                     row):  # pragma: no cover - compiled
    """Flag the first divergence in ``state`` (C_BAD...), found at ``row``; ``out`` is the
    tyre kernel's output of this step."""
    dt = time - state[C_LAST_T]
    was_bad = state[C_BAD] != 0.0
    if dt < 0.0 and state[C_BAD] == 0.0:
        # time went backwards: MuJoCo found a non-finite state and reset the data
        state[C_BAD] = 7.0
        state[C_BAD_VALUE] = state[C_LAST_T]
    state[C_LAST_T] = time
    if state[C_BAD] == 0.0:
        for i in range(4):
            for j, code in ((OUT_FZ, 1.0), (OUT_FX, 2.0), (OUT_FY, 3.0)):
                v = out[i, j]
                if not np.isfinite(v) or abs(v) > 1e6:
                    state[C_BAD] = code
                    state[C_BAD_VALUE] = v
            v = qvel[spin_dofs[i]]
            if not np.isfinite(v) or abs(v) > 1e4:
                state[C_BAD] = 6.0
                state[C_BAD_VALUE] = v
        b = chassis
        hx = xmat[b, 0]
        hy = xmat[b, 3]
        hn = np.sqrt(hx * hx + hy * hy)
        speed = (cvel[b, 3] * hx + cvel[b, 4] * hy) / hn
        if not np.isfinite(speed) or abs(speed) > 1e3:
            state[C_BAD] = 4.0
            state[C_BAD_VALUE] = speed
        z = subtree_com[b, 2]
        if not np.isfinite(z) or abs(z) > 10.0:
            state[C_BAD] = 5.0
            state[C_BAD_VALUE] = z
    if not was_bad and state[C_BAD] != 0.0:
        state[C_BAD_ROW] = row
        state[C_BAD_T] = time


@numba.njit(cache=True, fastmath=False, inline="always")
def detect_stop(cvel, chassis, state, row):  # pragma: no cover - compiled
    """Note ``row`` (the row just recorded; -1: none) as the stop if it is the first at or
    after the braking row whose speed over the road is below the stop speed."""
    if row < 0 or state[C_STOP_ROW] >= 0.0 or row < state[C_BRAKE_ROW]:
        return
    b = chassis
    # the speed over the road, as recorded (ground_speed_mps): a car sliding sideways
    # reads ~0 along its heading while it still moves
    ground = np.sqrt(cvel[b, 3] * cvel[b, 3] + cvel[b, 4] * cvel[b, 4])
    if ground < state[C_V_STOP]:
        state[C_STOP_ROW] = row
