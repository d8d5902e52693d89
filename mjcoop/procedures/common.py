"""What the procedures share: building their scenarios from the user's car, and reading
the quantities every procedure reports from a run."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjcoop.inputs.driver_params import DriverParams
from mjcoop.inputs.params import GRAVITY_MPS2
from mjcoop.inputs.road import Patch, Road, surface
from mjcoop.procedures import measures as ms

FULL_DEMAND_G = 1.5
"""Full force on the pedal: more than any road here allows (mjcoop's default demand)."""


def scenario(base, name: str, *, speed_kmh: float, road, controller: str,
             demand_g: float = FULL_DEMAND_G, brake_start_s: float = 0.2,
             stop_speed_kmh: float = 0.36, max_time_s: float = 20.0, steering=(),
             driver: DriverParams | None = None, vehicle=None, sensors=None,
             lane_half_width_m: float = 1.75):
    """A procedure run on the car of ``base`` (its vehicle and sensor noise); everything
    the procedure prescribes is set here, whatever ``base`` says."""
    if isinstance(road, str):
        road = Road.uniform(road)
    return dataclasses.replace(
        base, name=name, speed_kmh=speed_kmh, road=road, controller=controller,
        demand_g=demand_g, brake_start_s=brake_start_s, stop_speed_kmh=stop_speed_kmh,
        max_time_s=max_time_s, steering=tuple(steering), driver=driver or DriverParams(),
        vehicle=vehicle if vehicle is not None else base.vehicle,
        sensors=sensors if sensors is not None else base.sensors,
        lane_half_width_m=lane_half_width_m, lane_offset_m=0.0, hil=None)


def road_patches(*rows) -> Road:
    """``rows``: (from_m, left, right) with surface specs; the first from -inf."""
    patches = []
    for i, (start, left, right) in enumerate(rows):
        patches.append(Patch(-math.inf if i == 0 else float(start), surface(left),
                             surface(right)))
    return Road(tuple(patches))


def brake_index(res) -> int:
    t = res.traces["time_s"]
    dt = float(t[1] - t[0]) if t.size > 1 else 1e-3
    return min(int(np.searchsorted(t, res.scenario.brake_start_s - 0.5 * dt)), len(t) - 1)


def locked_list(res, after_brake: bool = True, above_kmh: float = 15.0) -> list[str]:
    """The wheels locked by Annex 6, 5.3's rule (longer than 0.1 s above 15 km/h)."""
    tr = res.traces
    flags = ms.locked_wheels(tr["time_s"], tr["ground_speed_mps"],
                             tr["wheel_linear_speed_mps"], above_mps=above_kmh / 3.6,
                             after_s=res.scenario.brake_start_s if after_brake else -math.inf)
    return [w for w, f in zip(("fl", "fr", "rl", "rr"), flags) if f]


def static_axle_loads_n(vehicle) -> tuple[float, float]:
    c = vehicle.chassis
    w = c.mass_kg * GRAVITY_MPS2
    return w * c.cg_to_rear_m / c.wheelbase_m, w * c.cg_to_front_m / c.wheelbase_m


def lane_offset_max_m(res) -> float:
    """Largest distance of a wheel centre from the lane centre after brake start."""
    tr = res.traces
    k0 = brake_index(res)
    return float(np.abs(tr["wheel_y_m"][k0:] - tr["y_m"][0]).max(initial=0.0))


def yaw_max_deg(res) -> float:
    tr = res.traces
    k0 = brake_index(res)
    yaw = np.unwrap(tr["yaw_rad"])
    return float(np.degrees(np.abs(yaw[k0:] - yaw[k0]).max(initial=0.0)))
