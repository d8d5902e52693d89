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

import numpy as np

from mjcoop.inputs.driver_params import DriverParams


class LaneKeepDriver:
    """The ``lane_keep`` driver of one run. :meth:`step` every ``params.period_s``.

    Everything is preallocated; a step is a few float operations and one buffer write.
    """

    __slots__ = ("lane_y_m", "preview_time_s", "k_lat", "k_head", "rate_step", "hw_max",
                 "ratio", "buf", "n_buf", "j", "handwheel_rad", "road_wheel_rad",
                 "command_rad")

    def __init__(self, params: DriverParams, steering, lane_y_m: float):
        self.lane_y_m = float(lane_y_m)
        self.preview_time_s = params.preview_time_s
        self.k_lat = params.lateral_gain_rad_per_m
        self.k_head = params.heading_gain
        self.rate_step = params.max_handwheel_rate_rad_s * params.period_s
        self.ratio = steering.ratio
        self.hw_max = min(params.max_handwheel_angle_rad,
                          steering.ratio * steering.max_road_wheel_angle_rad)
        self.n_buf = params.delay_samples + 1
        self.buf = np.zeros(self.n_buf)
        self.reset()

    def reset(self) -> None:
        self.buf[:] = 0.0
        self.j = 0
        self.handwheel_rad = 0.0
        self.road_wheel_rad = 0.0
        self.command_rad = 0.0

    def command(self, y_m: float, yaw_rad: float, speed_mps: float) -> float:
        """The undelayed, unlimited hand-wheel command for this pose."""
        e_psi = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
        e_p = (y_m - self.lane_y_m) + self.preview_time_s * speed_mps * math.sin(e_psi)
        return -(self.k_lat * e_p + self.k_head * e_psi)

    def step(self, y_m: float, yaw_rad: float, speed_mps: float) -> float:
        """One driver period: sees the pose, returns the road-wheel angle (rad)."""
        n = self.n_buf
        j = self.j
        self.command_rad = self.command(y_m, yaw_rad, speed_mps)
        self.buf[j % n] = self.command_rad
        delayed = self.buf[(j + 1) % n]  # written n - 1 periods ago (0 before that)
        self.j = j + 1
        hw = self.handwheel_rad
        r = self.rate_step
        d = delayed - hw
        hw += r if d > r else -r if d < -r else d
        lim = self.hw_max
        hw = lim if hw > lim else -lim if hw < -lim else hw
        self.handwheel_rad = hw
        self.road_wheel_rad = hw / self.ratio
        return self.road_wheel_rad
