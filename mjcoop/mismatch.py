"""The mismatch set of issue 16: cases whose plant differs from the car the controller is
calibrated for (the nominal one), as production cars differ from the one an ECU was tuned on.

Each case is a scenario whose ``[vehicle.*]`` is changed and whose
``[controller.calibration]`` stays nominal.

``python -m mjcoop.mismatch [--speed KMH] [--json]`` prints the efficiency, wheel locks and
largest slip above 15 km/h of abs and coop in every case on dry asphalt, mu = 0.5 and snow.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from mjcoop.inputs.params import VehicleParams, override
from mjcoop.inputs.scenario import Scenario, SensorNoise
from mjcoop.outputs.text import dumps

SURFACES = ("dry_asphalt", "mu=0.5", "snow")
CONTROLLERS = ("abs", "coop")
README_NOISE = SensorNoise(wheel_speed_std_rad_s=0.1, accel_std_mps2=0.1,
                           booster_pressure_std_pa=2e4, yaw_rate_std_rad_s=0.0, seed=1)
"""The README's sensor-noise levels (Scenario files, ``[sensors]``)."""


def _scaled(path: tuple[str, ...], factor: float) -> dict:
    """``{"chassis": {"mass_kg": nominal * factor}}`` for ``path = ("chassis", "mass_kg")``."""
    obj = VehicleParams()
    for p in path:
        obj = getattr(obj, p)
    doc: dict = {path[-1]: float(obj) * factor}
    for p in reversed(path[:-1]):
        doc = {p: doc}
    return doc


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


CASES: dict[str, dict] = {
    "nominal": {},
    "mass +25 %": _scaled(("chassis", "mass_kg"), 1.25),
    "mass -15 %": _scaled(("chassis", "mass_kg"), 0.85),
    "pad mu +25 %": _merge(_scaled(("brake", "front", "mu_disk"), 1.25),
                           _scaled(("brake", "rear", "mu_disk"), 1.25)),
    "pad mu -25 %": _merge(_scaled(("brake", "front", "mu_disk"), 0.75),
                           _scaled(("brake", "rear", "mu_disk"), 0.75)),
    "cg height +20 %": _scaled(("chassis", "cg_height_m"), 1.20),
    "tyre radius -3 %": _scaled(("tire", "radius_m"), 0.97),
    "tyre radius +3 %": _scaled(("tire", "radius_m"), 1.03),
    "sensor noise x3": {},
}
"""Case -> the plant's ``[vehicle.*]`` changes (the controller's calibration stays the
nominal car)."""


def scenario(case: str, road: str, controller: str, speed_kmh: float = 100.0) -> Scenario:
    noise = README_NOISE
    if case == "sensor noise x3":
        noise = dataclasses.replace(README_NOISE, wheel_speed_std_rad_s=0.3, accel_std_mps2=0.3,
                                    booster_pressure_std_pa=6e4)
    return Scenario(speed_kmh=speed_kmh, road=road, controller=controller,
                    vehicle=override(VehicleParams(), CASES[case]), sensors=noise,
                    name=f"{case} / {road} / {controller}")


def rows(speed_kmh: float = 100.0, cases=tuple(CASES), surfaces=SURFACES,
         controllers=CONTROLLERS) -> list[dict]:
    from mjcoop.sim.loop import run  # lazy: start-up time

    out = []
    for case in cases:
        for road in surfaces:
            for ctrl in controllers:
                s = run(scenario(case, road, ctrl, speed_kmh)).summary
                out.append({"case": case, "road": road, "controller": ctrl,
                            "efficiency": s["efficiency"], "outcome": s["outcome"],
                            "wheel_locked": any(s["wheel_locked"].values()),
                            "max_slip": max(s["max_slip"].values())})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mjcoop.mismatch")
    ap.add_argument("--speed", type=float, default=100.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = rows(args.speed)
    if args.json:
        print(dumps(r))
        return 0
    print(f"{'case':18s} {'road':12s} {'ctrl':5s} {'eff':>6s} {'lock':>5s} {'slip':>6s} outcome")
    for x in r:
        eff = "n/a" if x["efficiency"] is None else f"{x['efficiency']:.3f}"
        print(f"{x['case']:18s} {x['road']:12s} {x['controller']:5s} {eff:>6s} "
              f"{'yes' if x['wheel_locked'] else 'no':>5s} {x['max_slip']:6.3f} {x['outcome']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
