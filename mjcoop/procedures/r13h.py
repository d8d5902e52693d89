"""UN R13-H, Annex 6 (anti-lock braking systems), for a passenger car on a flat track.

Runs (docs/procedures.md says what each follows and where mjcoop departs):

* **k rig** (Appendix 2, 1.1): one axle braked (the other's brakes disconnected), the
  ABS off (controller ``none``), 50 km/h, a constant pressure per run, raised in steps;
  z = 0.566 / t(40 -> 20 km/h) of each run without a wheel lock above 20 km/h; t_m from
  the shortest times (1.1.3.2); k_f, k_r with the dynamic axle loads and the unbraked
  axle's rolling resistance (1.1.4-1.1.6). Two stages: coarse pressure steps around the
  surface's nominal limit, then fine steps between the last run without lock and the
  first with one. On the high (~0.8) and the low (<= 0.3) surface.
* **z_AL** (Appendix 2, 1.2.1): the controller under test, full pedal from 55 km/h;
  z_AL = 0.849 / t(45 -> 15 km/h); k_M from k_f, k_r at the axle loads of z_AL (1.2);
  epsilon = z_AL / k_M >= 0.75 (5.2.1), a note where epsilon > 1 (Appendix 2, 2.2).
* **wheel lock** (5.3.1): full pedal at 40 km/h and at 120 km/h (0.8 v_max, at most
  120 km/h) on both surfaces; no wheel may lock above 15 km/h beyond brief periods.
* **transitions** (5.3.2, 5.3.3): high-to-low and low-to-high with the ABS cycling when
  the front axle meets the new surface at about 50 km/h.
* **split-mu** (5.3.4, 5.3.5, Appendix 3): left high, right low, full pedal at 50 km/h,
  the lane-keeping driver; no lock, z_MALS = 0.849 / t(45 -> 15) against
  0.75 (4 k_L + k_H) / 5 and k_L, the hand-wheel corrections, the lane and the yaw.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjcoop.inputs.driver_params import DriverParams
from mjcoop.procedures import common
from mjcoop.procedures import measures as ms
from mjcoop.procedures.base import Manoeuvre, Procedure, Requirement

HIGH = "mu=0.8"
LOW = "mu=0.3"
SURFACES = {"high": (HIGH, 0.8), "low": (LOW, 0.3)}
RIG_SPEED_KMH = 50.0
RIG_COARSE = np.linspace(0.6, 1.25, 7)
"""Coarse pressure steps: demanded braking rate as a share of the axle's nominal limit
(the surface's nominal mu on the axle's dynamic load)."""
RIG_FINE_STEPS = 6
Z_AL_SPEED_KMH = 55.0
LOCK_SPEEDS_KMH = (40.0, 120.0)
TRANSITION_KMH = 50.0
SPLIT_SPEED_KMH = 50.0
EPSILON_MIN = 0.75
HANDWHEEL_2S_DEG = 120.0
HANDWHEEL_TOTAL_DEG = 240.0
YAW_MAX_DEG = 15.0
"""mjcoop's number for 'shall not deviate from its initial course' (the regulation gives
none)."""
RISE_TIME_MAX_S = 1.0
"""mjcoop's number for 'within a reasonable time' (5.3.3)."""
RISE_SHARE = 0.75
"""...to 0.75 of the car's z_AL on the high surface."""
RISE_MEAN_S = 0.05
"""The deceleration is a 50 ms mean of the ground speed's derivative."""


def _rig_vehicle(vehicle, axle: str):
    b = vehicle.brake
    if axle == "front":  # the rear line shut off
        brake = dataclasses.replace(b, rear_pressure_ratio=0.0)
    else:  # the front calipers without friction (the model needs a positive value)
        brake = dataclasses.replace(b, front=dataclasses.replace(b.front, mu_disk=1e-9))
    return dataclasses.replace(vehicle, brake=brake)


def _nominal_z(vehicle, axle: str, mu: float) -> float:
    """Braking rate at which the braked axle reaches ``mu`` on its dynamic load."""
    c = vehicle.chassis
    hl = c.cg_height_m / c.wheelbase_m
    if axle == "front":
        return mu * c.cg_to_rear_m / c.wheelbase_m / (1.0 - mu * hl)
    return mu * c.cg_to_front_m / c.wheelbase_m / (1.0 + mu * hl)


class R13H(Procedure):
    name = "r13h"
    title = "UN R13-H Annex 6: anti-lock braking (adhesion utilisation, locks, split-mu)"
    standard = "UN Regulation No. 13-H, Annex 6 and its Appendices 2 and 3"
    n_stages = 2

    def _rig(self, base, surf: str, axle: str, z: float, tag: str) -> Manoeuvre:
        spec, mu = SURFACES[surf]
        veh = _rig_vehicle(base.vehicle, axle)
        name = f"k_{surf}_{axle}_{tag}"
        # long enough for the lowest rate on the low surface to pass 20 km/h
        t_max = 0.2 + (RIG_SPEED_KMH - 19.0) / 3.6 / max(z * 9.81, 0.3) * 1.5 + 1.0
        sc = common.scenario(base, name, speed_kmh=RIG_SPEED_KMH, road=spec, controller="none",
                             demand_g=z, stop_speed_kmh=19.0, max_time_s=min(t_max, 60.0),
                             vehicle=veh)
        return Manoeuvre(name, sc, f"k rig, {axle} axle braked alone, {surf} surface, "
                         f"demand {z:.3f} g", group=f"k_{surf}_{axle}",
                         meta={"surface": surf, "axle": axle, "z_demand": z})

    def plan(self, stage, done, base, controller):
        if stage == 1:
            return self._fine(done, base)
        out = []
        for surf, (_, mu) in SURFACES.items():
            for axle in ("front", "rear"):
                z0 = _nominal_z(base.vehicle, axle, mu)
                out += [self._rig(base, surf, axle, float(f * z0), f"c{i}")
                        for i, f in enumerate(RIG_COARSE)]
        for surf, (spec, _) in SURFACES.items():
            out.append(Manoeuvre(f"zal_{surf}", common.scenario(
                base, f"zal_{surf}", speed_kmh=Z_AL_SPEED_KMH, road=spec, controller=controller,
                stop_speed_kmh=14.0, max_time_s=15.0),
                f"z_AL: full pedal from 55 km/h, {surf} surface", group="zal"))
            for v in LOCK_SPEEDS_KMH:
                n = f"lock_{surf}_{v:.0f}"
                out.append(Manoeuvre(n, common.scenario(
                    base, n, speed_kmh=v, road=spec, controller=controller, stop_speed_kmh=14.0,
                    max_time_s=25.0), f"wheel lock: full pedal at {v:g} km/h, {surf} surface",
                    group="lock", meta={"surface": surf, "speed_kmh": v}))
        out += self._transitions(base, controller)
        out.append(Manoeuvre("split", common.scenario(
            base, "split", speed_kmh=SPLIT_SPEED_KMH, road=common.road_patches((0, HIGH, LOW)),
            controller=controller, stop_speed_kmh=5.0, max_time_s=12.0,
            driver=DriverParams(mode="lane_keep")),
            "split-mu: left high, right low, full pedal at 50 km/h, lane-keeping driver",
            group="split"))
        return out

    def _transitions(self, base, controller):
        c = base.vehicle.chassis
        out = []
        for name, first, second, mu_first, v0 in (("high_to_low", HIGH, LOW, 0.8, 70.0),
                                                  ("low_to_high", LOW, HIGH, 0.3, 60.0)):
            v0_mps, v1 = v0 / 3.6, TRANSITION_KMH / 3.6
            brake_s = 0.2
            # where the front axle is expected at 50 km/h with the ABS cycling (0.85 of
            # the surface's mu) after the pedal's rise (~0.1 s at the initial speed)
            x_cg = v0_mps * (brake_s + 0.1) + (v0_mps ** 2 - v1 ** 2) / (2 * 0.85 * mu_first * 9.81)
            boundary = x_cg + c.cg_to_front_m
            road = common.road_patches((0, first, first), (boundary, second, second))
            sc = common.scenario(base, name, speed_kmh=v0, road=road, controller=controller,
                                 brake_start_s=brake_s, stop_speed_kmh=5.0, max_time_s=15.0)
            out.append(Manoeuvre(name, sc, f"{name.replace('_', '-')}: full pedal from "
                                 f"{v0:g} km/h, the new surface from {boundary:.1f} m",
                                 group="transition", meta={"boundary_m": boundary}))
        return out

    def _fine(self, done, base):
        out = []
        for surf in SURFACES:
            for axle in ("front", "rear"):
                runs = [(m.meta["z_demand"], _rig_run(r)) for m, r in done.values()
                        if m.meta.get("surface") == surf and m.meta.get("axle") == axle]
                runs.sort()
                ok = [z for z, (t, locked) in runs if not locked and math.isfinite(t)]
                bad = [z for z, (t, locked) in runs if locked]
                lo = max(ok) if ok else 0.0
                above = [z for z in bad if z > lo]
                hi = min(above) if above else lo * 1.3
                zs = np.linspace(lo, hi, RIG_FINE_STEPS + 2)[1:-1]
                out += [self._rig(base, surf, axle, float(z), f"f{i}") for i, z in enumerate(zs)]
        return out

    def evaluate(self, done, base, controller):
        v = base.vehicle
        c = v.chassis
        m, h, e = c.mass_kg, c.cg_height_m, c.wheelbase_m
        ff, fr = common.static_axle_loads_n(v)
        reqs: list[Requirement] = []
        extra: dict = {"k": {}, "rig": {}}
        k_m = {}
        z_al_v = {}
        for surf in SURFACES:
            ks = {}
            for axle in ("front", "rear"):
                pts = []
                for mn, r in done.values():
                    if mn.meta.get("surface") == surf and mn.meta.get("axle") == axle:
                        t, locked = _rig_run(r)
                        pts.append({"z_demand": mn.meta["z_demand"], "t_40_20_s": t,
                                    "z": ms.z_k(t) if math.isfinite(t) else math.nan,
                                    "locked_above_20kmh": locked})
                pts.sort(key=lambda p: p["z_demand"])
                valid = [p["t_40_20_s"] for p in pts if not p["locked_above_20kmh"]]
                tm = ms.rig_time(valid)
                zm = ms.z_k(tm) if math.isfinite(tm) else math.nan
                fn = ms.k_front if axle == "front" else ms.k_rear
                ks[axle] = fn(zm, m, ff, fr, h, e) if math.isfinite(zm) else math.nan
                extra["rig"][f"{surf}_{axle}"] = {"runs": pts, "t_m_s": tm, "z_m": zm,
                                                  "k": ks[axle]}
            res = done[f"zal_{surf}"][1]
            tr = res.traces
            t45 = ms.time_between(tr["time_s"], tr["ground_speed_mps"], 45 / 3.6, 15 / 3.6)
            z_al_v[surf] = ms.z_al([t45])
            k_m[surf] = ms.k_vehicle(ks["front"], ks["rear"], m, ff, fr, h, e, z_al_v[surf])
            eps = z_al_v[surf] / k_m[surf]
            extra["k"][surf] = {"k_f": ks["front"], "k_r": ks["rear"], "k_M": k_m[surf],
                                "z_AL": z_al_v[surf], "t_45_15_s": t45, "epsilon": eps}
            note = (f"z_AL {z_al_v[surf]:.3f} (t 45->15 {t45:.3f} s), k_f {ks['front']:.3f}, "
                    f"k_r {ks['rear']:.3f}, k_M {k_m[surf]:.3f}")
            if eps > 1.0:
                note += ("; epsilon > 1: the regulation asks for k to be measured again, "
                         "a 10 % tolerance accepted (Appendix 2, 2.2): "
                         + ("within it" if eps <= 1.10 else "beyond it"))
            reqs.append(Requirement(f"epsilon_{surf}", "Annex 6 5.2.1; App. 2 1.2",
                                    f"utilisation of adhesion epsilon = z_AL / k_M, {surf} surface",
                                    ">=", EPSILON_MIN, eps, "", note, f"zal_{surf}"))
        kh, kl = k_m["high"], k_m["low"]
        reqs.append(Requirement("surfaces_kH", "Annex 6 5.3.4", "test surfaces: k_H >= 0.5",
                                ">=", 0.5, kh, "", "k_M of the high surface (Appendix 2)"))
        reqs.append(Requirement("surfaces_ratio", "Annex 6 5.3.4",
                                "test surfaces: k_H / k_L >= 2", ">=", 2.0, kh / kl, "",
                                f"k_H {kh:.3f}, k_L {kl:.3f}"))
        for mn, r in done.values():
            if mn.group == "lock":
                reqs.append(_lock_req(r, mn, "Annex 6 5.3.1", mn.purpose.split(": ", 1)[1]))
        # transitions
        hl = done["high_to_low"]
        reqs.append(_lock_req(hl[1], hl[0], "Annex 6 5.3.2",
                              f"high-to-low at {_passage_kmh(*hl):.0f} km/h"))
        lh_m, lh = done["low_to_high"]
        rise = _rise_time(lh_m, lh, base.vehicle, RISE_SHARE * z_al_v["high"])
        reqs.append(Requirement("low_to_high_rise", "Annex 6 5.3.3 (mjcoop)",
                                f"low-to-high at {_passage_kmh(lh_m, lh):.0f} km/h: "
                                f"deceleration rises to {RISE_SHARE:g} z_AL(high) "
                                f"({RISE_SHARE * z_al_v['high']:.2f} g) after the rear axle "
                                f"meets the high surface", "<=", RISE_TIME_MAX_S, rise, "s",
                                "the regulation: 'within a reasonable time'; the 1 s is "
                                "mjcoop's", "low_to_high"))
        reqs.append(Requirement("low_to_high_course", "Annex 6 5.3.3 (mjcoop)",
                                "low-to-high: the car keeps its course (wheel centres in "
                                "the 3.5 m lane)", "<=", 1.75, common.lane_offset_max_m(lh), "m",
                                "no steering input; the 3.5 m lane is mjcoop's reading", "low_to_high"))
        # split-mu
        sm, sr = done["split"]
        tr = sr.traces
        t45 = ms.time_between(tr["time_s"], tr["ground_speed_mps"], 45 / 3.6, 15 / 3.6)
        z_mals = ms.z_al([t45])
        thr = ms.z_mals_threshold(kh, kl)
        reqs.append(_lock_req(sr, sm, "Annex 6 5.3.4", "split-mu at 50 km/h"))
        reqs.append(Requirement("split_z_mals", "Annex 6 5.3.5; App. 3 1.3",
                                "split-mu: z_MALS >= 0.75 (4 k_L + k_H) / 5", ">=", thr, z_mals,
                                "", f"z_MALS = 0.849 / t(45->15) = 0.849 / {t45:.3f} s; "
                                f"k_H {kh:.3f}, k_L {kl:.3f}", "split"))
        reqs.append(Requirement("split_z_mals_kl", "Annex 6 5.3.5; App. 3 1.3",
                                "split-mu: z_MALS >= k_L", ">=", kl, z_mals, "", "", "split"))
        s = sr.summary
        reqs.append(Requirement("split_handwheel_2s", "Annex 6 5.3.5",
                                "split-mu: hand-wheel correction in the first 2 s", "<=",
                                HANDWHEEL_2S_DEG, s["max_handwheel_deg_first_2s"], "deg", "",
                                "split"))
        reqs.append(Requirement("split_handwheel_total", "Annex 6 5.3.5",
                                "split-mu: total hand-wheel correction", "<=",
                                HANDWHEEL_TOTAL_DEG, s["max_handwheel_deg"], "deg", "", "split"))
        reqs.append(Requirement("split_lane", "Annex 6 5.3.5 (mjcoop)",
                                "split-mu: wheel centres stay in the 3.5 m lane", "<=", 1.75,
                                common.lane_offset_max_m(sr), "m",
                                f"verdict: {s['outcome']}; the 3.5 m lane is mjcoop's reading "
                                f"of 'shall not deviate from its course'", "split"))
        reqs.append(Requirement("split_yaw", "Annex 6 5.3.4 (mjcoop)",
                                "split-mu: |yaw angle| from the initial heading", "<=",
                                YAW_MAX_DEG, common.yaw_max_deg(sr), "deg",
                                "the regulation gives no number; 15 deg is mjcoop's", "split"))
        extra.update({"z_MALS": z_mals, "z_MALS_threshold": thr, "k_H": kh, "k_L": kl,
                      "rise_target_g": RISE_SHARE * z_al_v["high"], "rise_mean_s": RISE_MEAN_S,
                      "rise_from_s": rear_meets_s(lh_m, lh, base.vehicle)})
        return reqs, extra

    def figures(self, done, reqs, extra, out_dir):
        from mjcoop.procedures.plots import r13h_figure  # lazy: matplotlib only for figures

        return [r13h_figure(done, reqs, extra, out_dir / "r13h.png")]


def _rig_run(res) -> tuple[float, bool]:
    """(t from 40 to 20 km/h, a braked wheel locked above 20 km/h) of a k-rig run."""
    tr = res.traces
    t = ms.time_between(tr["time_s"], tr["ground_speed_mps"], 40 / 3.6, 20 / 3.6)
    locked = bool(common.locked_list(res, above_kmh=20.0))
    return t, locked


def _lock_req(res, mn, clause, what) -> Requirement:
    locked = common.locked_list(res)
    return Requirement(f"lock_{mn.name}", clause, f"no wheel locks: {what}", "<=", 0,
                       len(locked), "wheels",
                       ("locked above 15 km/h: " + ", ".join(locked)) if locked else
                       "no wheel locked above 15 km/h for more than 0.1 s", mn.name)


def _passage_kmh(mn, res) -> float:
    """Speed when the front axle meets the new surface."""
    c = res.scenario.vehicle.chassis
    tr = res.traces
    x_front = tr["x_m"] + c.cg_to_front_m
    return ms.value_at(x_front, tr["ground_speed_mps"], mn.meta["boundary_m"]) * 3.6


def rear_meets_s(mn, res, vehicle) -> float:
    """When the rear axle meets the new surface of a transition run."""
    tr = res.traces
    return ms.value_at(tr["x_m"] - vehicle.chassis.cg_to_rear_m, tr["time_s"],
                       mn.meta["boundary_m"])


def _rise_time(mn, res, vehicle, z_target) -> float:
    """From the rear axle meeting the high surface to the deceleration (from the ground
    speed, 50 ms average) reaching ``z_target`` g; nan if it never does."""
    t = res.traces["time_s"]
    t_in = rear_meets_s(mn, res, vehicle)
    decel = ms.smoothed_decel_mps2(t, res.traces["ground_speed_mps"], RISE_MEAN_S)
    after = (t >= t_in) & (decel >= z_target * 9.81)
    if not math.isfinite(t_in) or not after.any():
        return math.nan
    return float(t[int(np.argmax(after))] - t_in)


PROCEDURE = R13H()
