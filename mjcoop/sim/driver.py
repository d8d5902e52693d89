"""The driver: who turns the hand-wheel (the scenario's ``[driver]`` table).

Two modes:

* ``open_loop`` (the default): the scenario's ``[[steering]]`` breakpoints, road-wheel
  angles interpolated linearly in time (the open-loop ISO manoeuvres).
* ``lane_keep``: a closed-loop **single-point preview driver** (the compensatory
  tracking driver of the vehicle-dynamics literature: Kondo's preview point, MacAdam's
  optimal-preview driver reduced to one point, Guo and Guan's preview-follower). The
  driver looks a distance ``L_p = preview_time_s * v`` ahead along the car's heading and
  steers against the lateral error of that point from the lane centre, plus the heading
  error::

      e_y   = y - y_lane                      (car's position, left of the lane centre +)
      e_psi = psi - 0                         (the lane runs along world +x)
      e_p   = e_y + L_p sin(e_psi)            (lateral error at the preview point)
      hand-wheel command = -(lateral_gain_rad_per_m e_p + heading_gain e_psi)

  The command goes through a **pure reaction delay** (a sample buffer at the driver's
  period: the command of ``reaction_delay_s`` ago comes out, exactly), then the hand's
  **rate limit** and **angle limit** on the hand-wheel, then the steering ratio:
  road-wheel angle = hand-wheel angle / ``vehicle.steering.ratio``. The angle limit is
  the smaller of the driver's ``max_handwheel_angle_rad`` and the steering's lock
  (``ratio * max_road_wheel_angle_rad``), so road wheel = hand-wheel / ratio holds at
  every instant.

  Linearised on a kinematic car (wheelbase L, speed v, road-wheel gains
  ``k = lateral_gain / ratio``, ``h = heading_gain / ratio``), the lateral error obeys
  ``e_y'' + (v / L)(k v T_p + h) e_y' + (v^2 k / L) e_y = 0``: the preview time is the
  damping (``zeta = omega_n T_p / 2`` without the heading term), the lateral gain the
  stiffness. The default gains give zeta ~ 1.1 at 50 km/h (omega_n 1.6 rad/s) and an
  overdamped return at 100 km/h on the default car.

**What the driver sees.** The car's pose relative to the lane (lateral position,
heading) and its speed: what a human driver sees through the windscreen. They are read
from the chassis' free joint (its origin is the whole car's centre of mass in plan
view). The driver is not a controller: the rule that controllers see only sensor values
is about the brake controllers (mjcoop.sim.controller, controllers/), which see the
resulting steering angle through their steering-angle sensor.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mjcoop.inputs.driver_params import DriverParams
from mjcoop.plant.native import compiled_only

# the driver's parameter vector and state vector (the compiled step reads them)
(DP_LANE_Y, DP_PREVIEW, DP_K_LAT, DP_K_HEAD, DP_RATE_STEP, DP_HW_MAX, DP_RATIO) = range(7)
N_DP = 7
DS_J, DS_HANDWHEEL, DS_ROAD_WHEEL, DS_COMMAND = range(4)
N_DS = 4


@compiled_only
def driver_step(prm, state, buf, y_m, yaw_rad, speed_mps):  # pragma: no cover - compiled
    """One driver period (:meth:`LaneKeepDriver.step`): sees the pose, returns the
    road-wheel angle (rad); ``state``: the step count, hand-wheel, road-wheel and
    undelayed command angles; ``buf``: the reaction delay's samples."""
    n = buf.shape[0]
    j = int(state[DS_J])
    e_psi = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
    e_p = (y_m - prm[DP_LANE_Y]) + prm[DP_PREVIEW] * speed_mps * math.sin(e_psi)
    cmd = -(prm[DP_K_LAT] * e_p + prm[DP_K_HEAD] * e_psi)
    state[DS_COMMAND] = cmd
    buf[j % n] = cmd
    delayed = buf[(j + 1) % n]  # written n - 1 periods ago (0 before that)
    state[DS_J] = j + 1
    hw = state[DS_HANDWHEEL]
    r = prm[DP_RATE_STEP]
    d = delayed - hw
    hw += r if d > r else -r if d < -r else d
    lim = prm[DP_HW_MAX]
    hw = lim if hw > lim else -lim if hw < -lim else hw
    state[DS_HANDWHEEL] = hw
    state[DS_ROAD_WHEEL] = hw / prm[DP_RATIO]
    return state[DS_ROAD_WHEEL]


@compiled_only
def driver_step_from_state(prm, state, buf, qpos, qvel, pose):  # pragma: no cover - compiled
    """:func:`driver_step` on the pose read from MuJoCo's state: ``pose`` = the chassis'
    free joint addresses of y, the quaternion w x y z (qpos) and vx (qvel). The speed is
    ``sqrt(vx^2 + vy^2)``: numba's ``math.hypot`` is not CPython's to the bit."""
    w, x_, y_, z_ = qpos[pose[1]], qpos[pose[2]], qpos[pose[3]], qpos[pose[4]]
    yaw = math.atan2(2.0 * (w * z_ + x_ * y_), 1.0 - 2.0 * (y_ * y_ + z_ * z_))
    vx, vy = qvel[pose[5]], qvel[pose[5] + 1]
    return driver_step(prm, state, buf, qpos[pose[0]], yaw, math.sqrt(vx * vx + vy * vy))


class LaneKeepDriver:
    """The ``lane_keep`` driver of one run. :meth:`step` every ``params.period_s``: one
    call of the compiled :func:`driver_step` on the driver's arrays, which the loop's
    compiled tick calls too.
    """

    __slots__ = ("prm", "state", "buf")

    def __init__(self, params: DriverParams, steering, lane_y_m: float):
        self.prm = np.zeros(N_DP)
        self.prm[DP_LANE_Y] = float(lane_y_m)
        self.prm[DP_PREVIEW] = params.preview_time_s
        self.prm[DP_K_LAT] = params.lateral_gain_rad_per_m
        self.prm[DP_K_HEAD] = params.heading_gain
        self.prm[DP_RATE_STEP] = params.max_handwheel_rate_rad_s * params.period_s
        self.prm[DP_RATIO] = steering.ratio
        self.prm[DP_HW_MAX] = min(params.max_handwheel_angle_rad,
                                  steering.ratio * steering.max_road_wheel_angle_rad)
        self.buf = np.zeros(params.delay_samples + 1)
        self.state = np.zeros(N_DS)
        self.reset()

    def reset(self) -> None:
        self.buf[:] = 0.0
        self.state[:] = 0.0

    @property
    def lane_y_m(self) -> float:
        return float(self.prm[DP_LANE_Y])

    @lane_y_m.setter
    def lane_y_m(self, value: float) -> None:
        self.prm[DP_LANE_Y] = float(value)

    @property
    def handwheel_rad(self) -> float:
        return float(self.state[DS_HANDWHEEL])

    @property
    def road_wheel_rad(self) -> float:
        return float(self.state[DS_ROAD_WHEEL])

    @property
    def command_rad(self) -> float:
        return float(self.state[DS_COMMAND])

    def command(self, y_m: float, yaw_rad: float, speed_mps: float) -> float:
        """The undelayed, unlimited hand-wheel command for this pose."""
        e_psi = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
        e_p = (y_m - self.lane_y_m) + self.prm[DP_PREVIEW] * speed_mps * math.sin(e_psi)
        return -(self.prm[DP_K_LAT] * e_p + self.prm[DP_K_HEAD] * e_psi)

    def step(self, y_m: float, yaw_rad: float, speed_mps: float) -> float:
        """One driver period: sees the pose, returns the road-wheel angle (rad)."""
        return driver_step_entry(self.prm, self.state, self.buf, float(y_m), float(yaw_rad),
                                 float(speed_mps))

    def step_from_state(self, qpos, qvel, pose) -> float:
        """:meth:`step` on the pose in MuJoCo's state (:func:`driver_step_from_state`)."""
        return driver_step_from_state_entry(self.prm, self.state, self.buf, qpos, qvel, pose)


# the Python-callable twins for LaneKeepDriver (the compiled tick calls the kernels:
# mjcoop.plant.native.compiled_only)
driver_step_entry = numba.njit(cache=True)(driver_step.py_func)
driver_step_from_state_entry = numba.njit(cache=True)(driver_step_from_state.py_func)
