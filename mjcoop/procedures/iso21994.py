"""ISO 21994, stopping distance at straight-line braking with the ABS fully engaged (open
loop): 100 km/h to standstill on a dry high-mu road, mean and spread over the runs.

Full pedal; the distance is corrected to the nominal initial speed.

What varies between runs is what varies on a test track: the instant the pedal is hit
(spread over a stated window, so the initial speed differs a little and the correction
has work to do) and the sensors' noise (its seed). The ADAC-style figure is the mean
corrected 100-0 km/h distance in metres, beside the physical limit of the same car on
the same road (mjcoop.sim.summary.physical_limit), corrected the same way.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjcoop.inputs.scenario import SensorNoise
from mjcoop.procedures import common
from mjcoop.procedures import measures as ms
from mjcoop.procedures.base import Manoeuvre, Procedure, Requirement

ROAD = "dry_asphalt"
SPEED_KMH = 100.0
RUNS = 10
ONSET_WINDOW_S = (0.2, 0.5)
"""The pedal is hit between these instants (the car coasts before it)."""
NOISE = SensorNoise(wheel_speed_std_rad_s=0.05, accel_std_mps2=0.05,
                    booster_pressure_std_pa=2000.0, yaw_rate_std_rad_s=0.002)
"""Sensor noise of the runs (the seed is the run's number): a wheel-speed sensor's
0.05 rad/s (~1.5 cm/s at the rim), an accelerometer's 0.05 m/s^2."""
LIMIT_FACTOR = 1.10
SPREAD_MAX_M = 1.0


class ISO21994(Procedure):
    name = "iso21994"
    title = "ISO 21994: stopping distance, straight-line braking with ABS, 100-0 km/h"
    standard = "ISO 21994 (passenger cars, straight-line braking with ABS, open loop)"

    def plan(self, stage, done, base, controller):
        out = []
        lo, hi = ONSET_WINDOW_S
        for i in range(RUNS):
            onset = lo + (hi - lo) * i / (RUNS - 1)
            sensors = dataclasses.replace(NOISE, seed=i + 1)
            name = f"run{i + 1:02d}"
            sc = common.scenario(base, name, speed_kmh=SPEED_KMH, road=ROAD, controller=controller,
                                 brake_start_s=onset, max_time_s=15.0, sensors=sensors)
            out.append(Manoeuvre(name, sc, f"full pedal at {onset:.3f} s, noise seed {i + 1}",
                                 group="stop", meta={"onset_s": onset}))
        return out

    def evaluate(self, done, base, controller):
        v_nom = SPEED_KMH / 3.6
        rows = []
        for mn, r in done.values():
            s = r.summary
            tr = r.traces
            v0 = float(tr["ground_speed_mps"][common.brake_index(r)])
            dist = s["stopping_distance_m"]
            rows.append({"run": mn.name, "onset_s": mn.meta["onset_s"], "v0_kmh": v0 * 3.6,
                         "distance_m": dist,
                         "corrected_m": ms.corrected_distance_m(dist, v0, v_nom),
                         "limit_m": s["physical_limit_distance_m"],
                         "limit_corrected_m": ms.corrected_distance_m(
                             s["physical_limit_distance_m"], v0, v_nom),
                         "outcome": s["outcome"], "locked": common.locked_list(r)})
        corr = np.array([x["corrected_m"] for x in rows])
        lim = np.array([x["limit_corrected_m"] for x in rows])
        mean, spread = float(np.mean(corr)), float(np.std(corr, ddof=1)) if len(rows) > 1 else 0.0
        mean_lim = float(np.mean(lim))
        invalid = [x["run"] for x in rows if x["outcome"] != "stopped"]
        locked = sorted({w for x in rows for w in x["locked"]})
        reqs = [
            Requirement("distance_mean", "ISO 21994 (corrected to 100 km/h)",
                        "mean stopping distance 100-0 km/h", "info", None, mean, "m",
                        f"{len(rows)} runs, v0 {min(x['v0_kmh'] for x in rows):.2f}-"
                        f"{max(x['v0_kmh'] for x in rows):.2f} km/h"),
            Requirement("distance_std", "ISO 21994", "spread (standard deviation) of the "
                        "corrected distances", "<=", SPREAD_MAX_M, spread, "m",
                        "repeatability; the 1 m is mjcoop's"),
            Requirement("distance_vs_limit", "mjcoop (issue 12)",
                        f"mean distance within {LIMIT_FACTOR:g} of the physical limit "
                        f"({mean_lim:.2f} m)", "<=", LIMIT_FACTOR, mean / mean_lim, "x limit",
                        f"{mean:.2f} m against {mean_lim:.2f} m"),
            Requirement("runs_valid", "ISO 21994 (ABS fully engaged, straight line)",
                        "runs that stopped straight and upright", ">=", len(rows),
                        len(rows) - len(invalid), "runs",
                        ("invalid: " + ", ".join(invalid)) if invalid else ""),
            Requirement("no_lock", "ISO 21994 (ABS fully engaged)",
                        "no wheel locked above 15 km/h in any run", "<=", 0, len(locked),
                        "wheels", ", ".join(locked)),
        ]
        return reqs, {"runs": rows, "mean_corrected_m": mean, "std_corrected_m": spread,
                      "mean_limit_corrected_m": mean_lim,
                      "mean_decel_g": v_nom ** 2 / (2 * mean * 9.81)}

    def figures(self, done, reqs, extra, out_dir):
        from mjcoop.procedures.plots import iso21994_figure  # lazy: matplotlib only for figures

        return [iso21994_figure(done, reqs, extra, out_dir / "iso21994.png")]


PROCEDURE = ISO21994()
