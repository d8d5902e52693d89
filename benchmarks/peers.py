"""mjcoop next to its peers (issue 14): the same stop from 100 km/h on mu = 0.5, with the
wheels locked and with a simple ABS, in three models, timed in one process, interleaved.

* CommonRoad's multi-body model (``vehiclemodels.vehicle_dynamics_mb``, the BMW 320i of
  ``parameters_vehicle2``, 29 states with suspension and compliant joints), integrated
  with ``solve_ivp`` RK45. Road mu 0.5: its Magic Formula friction coefficients
  ``p_dx1`` and ``p_dy1`` set to 0.5, the peaks of the pure-slip curves (MF's lambda_mu
  scaling: the slip stiffness ``p_kx1`` is kept). Brake torque: the model's own full
  braking (``a_max`` times ``m R_w``, split ``T_sb`` front), given per wheel.
* A hand-written 7-DOF model (body x, y, yaw and four wheel spins, its right-hand side in
  plain Python floats; Burckhardt's wet-asphalt curve scaled to peak 0.5, the curve
  mjcoop's ``mu=0.5`` is; combined slip on the resultant slip; static plus longitudinal
  load transfer; air drag; no suspension, no actuator dynamics: the brake torque is a
  step, its friction regularised about standstill), with mjcoop's car's mass, geometry,
  wheels and brakes at full pressure (160 bar), integrated with ``solve_ivp`` LSODA.
* mjcoop's ``mjcoop.sim.loop.run`` with its full multibody car, for each controller:
  the whole ``run()`` and the loop-only real-time factor of its summary.

The peers' ABS is a slip threshold at 100 Hz: a wheel's brake torque goes off above
``--abs-off`` slip and back to full below ``--abs-on``, held between the ticks (each peer
integrates in 10 ms chunks); its slip is the model's own, from the car's true speed.
The peers' runs start at the brake application and end when the car's speed falls to
mjcoop's stop speed (0.1 m/s, where CommonRoad's model switches to its kinematic
branch: a trial stage below it sees the model at 0.1 m/s); mjcoop's run includes its
0.2 s before braking, as its summary counts it. CommonRoad's car has no air drag.

Real-time factor = simulated s / wall s, the median of ``--repeats`` rounds interleaved
across all cases (each round in another order) with min..max; the load average before and
after beside it: the machine may be shared. CommonRoad's model is used only here:

    pip install commonroad-vehicle-models     (or pip install -e ".[peers]")
    PYTHONPATH=. python benchmarks/peers.py [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from mjcoop.inputs.actuator_params import BoosterParams
from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.loop import run

SPEED_KMH = 100.0
PEAK_MU = 0.5
GRAVITY_MPS2 = 9.81
ABS_PERIOD_S = 0.01
MAX_TIME_S = 30.0
W_HOLD_RADPS = 0.1
"""7-DOF: the brake torque is ``T tanh(w / W_HOLD_RADPS)``, static friction regularised."""
VX_MIN_MPS = 0.1 + 1e-9
"""CommonRoad: the lowest speed its dynamic branch sees (its kinematic one is below 0.1)."""
V_SLIP_MIN_MPS = 1e-3
"""7-DOF: floor of the slip's denominator, against 0/0 at standstill only."""
BURCKHARDT_WET_ASPHALT = (0.857, 33.822, 0.347)
"""``mu(s) = c1 (1 - exp(-c2 s)) - c3 s`` (Burckhardt 1993, wet asphalt), the curve
mjcoop scales for ``mu=X``."""
MJCOOP_CONTROLLERS = ("none", "abs", "coop")
INSTALL_HINT = ("peers.py: CommonRoad's vehicle models are not installed: "
                "pip install commonroad-vehicle-models (used by this script only)")


def burckhardt_scale(peak_mu: float, c=BURCKHARDT_WET_ASPHALT) -> float:
    """The factor that puts the curve's peak (at s* = ln(c1 c2 / c3) / c2) at ``peak_mu``."""
    c1, c2, c3 = c
    s_peak = math.log(c1 * c2 / c3) / c2
    return peak_mu / (c1 * (1.0 - math.exp(-c2 * s_peak)) - c3 * s_peak)


class OnOffAbs:
    """Per wheel: full torque until the slip exceeds ``s_off``, none until it is below
    ``s_on`` again."""

    def __init__(self, torque_on_nm: np.ndarray, s_off: float, s_on: float):
        self.torque_on_nm = np.asarray(torque_on_nm, dtype=float)
        self.s_off, self.s_on = s_off, s_on
        self.on = np.ones(len(self.torque_on_nm), dtype=bool)

    def __call__(self, slip: np.ndarray) -> np.ndarray:
        self.on = np.where(self.on, slip < self.s_off, slip < self.s_on)
        return np.where(self.on, self.torque_on_nm, 0.0)


def _stop_event(index: int, speed_mps: float):
    def ev(t, y, *args):
        return y[index] - speed_mps
    ev.terminal = True
    ev.direction = -1
    return ev


def integrate_stop(fun, y0, method, rtol, atol, speed_index, stop_speed_mps, torque_nm,
                   slip_of=None, abs_ctrl=None) -> dict:
    """From brake application to ``stop_speed_mps``: in one call with the torque fixed, or
    in ``ABS_PERIOD_S`` chunks with ``abs_ctrl`` choosing each chunk's torque from
    ``slip_of(y)``. Returns time, the state at the stop and the right-hand-side calls."""
    ev = _stop_event(speed_index, stop_speed_mps)
    kw = dict(method=method, rtol=rtol, atol=atol, events=ev)
    if abs_ctrl is None:
        sol = solve_ivp(fun, (0.0, MAX_TIME_S), y0, args=(list(torque_nm),), **kw)
        if sol.status != 1:
            raise RuntimeError(f"{method}: no stop within {MAX_TIME_S} s ({sol.message})")
        return {"time_s": float(sol.t_events[0][0]), "y": sol.y_events[0][0], "nfev": sol.nfev}
    t, y, nfev = 0.0, np.asarray(y0, dtype=float), 0
    while t < MAX_TIME_S:
        torque = abs_ctrl(slip_of(y)).tolist()
        sol = solve_ivp(fun, (t, t + ABS_PERIOD_S), y, args=(torque,), **kw)
        nfev += sol.nfev
        if sol.status == 1:
            return {"time_s": float(sol.t_events[0][0]), "y": sol.y_events[0][0], "nfev": nfev}
        if sol.status != 0:
            raise RuntimeError(f"{method} at t = {t:.2f} s: {sol.message}")
        t, y = float(sol.t[-1]), sol.y[:, -1]
    raise RuntimeError(f"{method}: no stop within {MAX_TIME_S} s")


class SevenDof:
    """Planar car: state ``[X, Y, psi, vx, vy, r, w_fl, w_fr, w_rl, w_rr]`` (body-frame
    velocities, wheel spins in rad/s), wheels fl, fr, rl, rr; no steering."""

    def __init__(self, vp: VehicleParams | None = None, peak_mu: float = PEAK_MU,
                 drag: bool = True):
        vp = vp or VehicleParams()
        c = vp.chassis
        self.m = c.mass_kg
        self.iz = c.yaw_inertia_kgm2
        a = c.cg_to_front_m
        b = c.wheelbase_m - a
        self.xw = np.array([a, a, -b, -b])
        self.yw = np.array([0.5, -0.5, 0.5, -0.5]) * c.track_m
        self.fz0 = self.m * GRAVITY_MPS2 / (2.0 * c.wheelbase_m) * np.array([b, b, a, a])
        # Fz_i = fz0_i + k_i c_lt ax: the axle's share of m h ax / L, per wheel
        self.k_lt = np.array([-1.0, -1.0, 1.0, 1.0])
        self.c_lt = self.m * c.cg_height_m / (2.0 * c.wheelbase_m)
        self.radius_m = vp.tire.radius_m
        self.iw = vp.tire.wheel_inertia_kgm2
        self.drag_k = (0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2
                       if drag else 0.0)
        k = burckhardt_scale(peak_mu)
        c1, c2, c3 = BURCKHARDT_WET_ASPHALT
        self.c1, self.c2, self.c3 = k * c1, c2, k * c3
        # mu(s) / s as s -> 0
        self.slope0 = self.c1 * self.c2 - self.c3
        br = vp.brake
        p_max = BoosterParams().max_pressure_pa
        tf = br.front.torque_per_pa * p_max
        tr = br.rear.torque_per_pa * br.rear_pressure_ratio * p_max
        self.full_torque_nm = np.array([tf, tf, tr, tr])
        self._wheels = tuple(zip(self.xw.tolist(), self.yw.tolist(), self.fz0.tolist(),
                                 self.k_lt.tolist()))

    def mu(self, s):
        return self.c1 * (1.0 - np.exp(-self.c2 * s)) - self.c3 * s

    def initial_state(self, speed_mps: float) -> np.ndarray:
        y = np.zeros(10)
        y[3] = speed_mps
        y[6:] = speed_mps / self.radius_m
        return y

    def slip(self, y) -> np.ndarray:
        vwx = y[3] - y[5] * self.yw
        return (vwx - self.radius_m * y[6:]) / np.maximum(np.abs(vwx), V_SLIP_MIN_MPS)

    def rhs(self, t, y, torque_nm):
        # scalar Python: on four wheels it is several times faster than numpy's small arrays
        _, _, psi, vx, vy, r, *w = y.tolist()
        rad, c1, c2, c3, c_lt = self.radius_m, self.c1, self.c2, self.c3, self.c_lt
        fxl, fyl = [0.0] * 4, [0.0] * 4
        num = -self.drag_k * vx * abs(vx)
        den_ax = self.m
        for i, (xw, yw, fz0, k) in enumerate(self._wheels):
            vwx = vx - r * yw
            d = max(abs(vwx), V_SLIP_MIN_MPS)
            sx = (vwx - rad * w[i]) / d
            sy = (vy + r * xw) / d
            s = math.hypot(sx, sy)
            ratio = (c1 * (1.0 - math.exp(-c2 * s)) - c3 * s) / s if s > 1e-9 else self.slope0
            fxl[i] = -ratio * sx
            fyl[i] = -ratio * sy
            num += fxl[i] * fz0
            den_ax -= c_lt * k * fxl[i]
        # the longitudinal acceleration sets the loads that set the forces: solved in closed
        # form, since the forces are linear in the loads
        ax = num / den_ax
        sum_fy = yaw_moment = 0.0
        out = [0.0] * 10
        for i, (xw, yw, fz0, k) in enumerate(self._wheels):
            fz = max(fz0 + k * c_lt * ax, 0.0)
            fx, fy = fxl[i] * fz, fyl[i] * fz
            sum_fy += fy
            yaw_moment += xw * fy - yw * fx
            # the brake's friction regularised about standstill (a clamp at w = 0 stalls
            # LSODA's Newton iteration): a locked wheel creeps at about 0.3 W_HOLD_RADPS
            out[6 + i] = (-rad * fx - torque_nm[i] * math.tanh(w[i] / W_HOLD_RADPS)) / self.iw
        cp, sp = math.cos(psi), math.sin(psi)
        out[0] = vx * cp - vy * sp
        out[1] = vx * sp + vy * cp
        out[2] = r
        out[3] = ax + r * vy
        out[4] = sum_fy / self.m - r * vx
        out[5] = yaw_moment / self.iz
        return out

    def stop(self, speed_mps, stop_speed_mps, with_abs, rtol, atol, abs_off, abs_on) -> dict:
        ctrl = OnOffAbs(self.full_torque_nm, abs_off, abs_on) if with_abs else None
        r = integrate_stop(self.rhs, self.initial_state(speed_mps), "LSODA", rtol, atol, 3,
                           stop_speed_mps, self.full_torque_nm, self.slip, ctrl)
        r["distance_m"] = float(math.hypot(r["y"][0], r["y"][1]))
        return r


class CommonRoadMb:
    """CommonRoad's multi-body model with per-wheel brake torques: the model's input
    acceleration stays 0, and the torque enters each wheel's spin equation as the model's
    own brake torque does (``T_B / I_y_w``, no torque on a wheel stopped at 0)."""

    def __init__(self, peak_mu: float = PEAK_MU):
        # lazy: CommonRoad's models are this script's optional peer, not a dependency
        from vehiclemodels.init_mb import init_mb
        from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
        from vehiclemodels.utils import tire_model
        from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

        self._mb, self._init = vehicle_dynamics_mb, init_mb
        p = parameters_vehicle2()
        p.tire.p_dx1 = peak_mu
        p.tire.p_dy1 = peak_mu
        self.p = p
        # the model's full braking: acceleration -a_max as torque m R_w a_max, T_sb front
        total = p.m * p.R_w * p.longitudinal.a_max
        front, rear = 0.5 * p.T_sb * total, 0.5 * (1.0 - p.T_sb) * total
        self.full_torque_nm = np.array([front, front, rear, rear])
        fz = 0.25 * p.m * GRAVITY_MPS2
        self.locked_mu = -tire_model.formula_longitudinal(1.0, 0.0, fz, p.tire) / fz
        self.peak_mu = max(-tire_model.formula_longitudinal(s, 0.0, fz, p.tire) / fz
                           for s in np.linspace(0.0, 1.0, 2001))

    def initial_state(self, speed_mps: float) -> np.ndarray:
        return np.array(self._init([0.0, 0.0, 0.0, speed_mps, 0.0, 0.0, 0.0], self.p))

    def slip(self, y) -> np.ndarray:
        p = self.p
        u = np.array([y[3] + 0.5 * p.T_f * y[5], y[3] - 0.5 * p.T_f * y[5],
                      y[3] + 0.5 * p.T_r * y[5], y[3] - 0.5 * p.T_r * y[5]])
        return 1.0 - p.R_w * y[23:27] / np.maximum(u, 1e-3)

    def rhs(self, t, y, torque_nm):
        x = y.tolist()  # the model writes into its state argument: give it a copy
        if x[3] < VX_MIN_MPS:
            # a trial stage past the stop (0.1 m/s): the model's kinematic branch starts
            # here and it divides by 0 below -0.1 m/s; hold it at its last valid speed
            x[3] = VX_MIN_MPS
        f = self._mb(x, [0.0, 0.0], self.p)
        iw = self.p.I_y_w
        for i in range(4):
            if y[23 + i] >= 0.0:
                f[23 + i] -= torque_nm[i] / iw
            else:  # the model's own rule: no spin below 0
                f[23 + i] = 0.0
        return f

    def stop(self, speed_mps, stop_speed_mps, with_abs, rtol, atol, abs_off, abs_on) -> dict:
        ctrl = OnOffAbs(self.full_torque_nm, abs_off, abs_on) if with_abs else None
        r = integrate_stop(self.rhs, self.initial_state(speed_mps), "RK45", rtol, atol, 3,
                           stop_speed_mps, self.full_torque_nm, self.slip, ctrl)
        r["distance_m"] = float(math.hypot(r["y"][0], r["y"][1]))
        return r


def mjcoop_stop(controller: str) -> dict:
    t0 = time.perf_counter()
    res = run(Scenario(speed_kmh=SPEED_KMH, road=f"mu={PEAK_MU:g}", controller=controller,
                       name="peers"))
    wall = time.perf_counter() - t0
    s = res.summary
    if not s["stopped"]:
        raise RuntimeError(f"mjcoop {controller}: did not stop ({s['outcome']})")
    return {"wall_s": wall, "sim_s": s["sim_time_s"], "time_s": s["stopping_time_s"],
            "distance_m": s["stopping_distance_m"], "loop_rtf": s["real_time_factor"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (>= 1)")
    ap.add_argument("--rtol", type=float, default=1e-6, help="solve_ivp rtol of the peers")
    ap.add_argument("--atol", type=float, default=1e-6, help="solve_ivp atol of the peers")
    ap.add_argument("--abs-off", type=float, default=0.15, help="peers' ABS: release above")
    ap.add_argument("--abs-on", type=float, default=0.05, help="peers' ABS: reapply below")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    for name, ok in (("--repeats", args.repeats >= 1),
                     ("--rtol", 0.0 < args.rtol < 1.0), ("--atol", 0.0 < args.atol < 1.0),
                     ("--abs-on", 0.0 < args.abs_on < args.abs_off < 1.0)):
        if not ok:
            print(f"peers.py: {name}: must be {'>= 1' if name == '--repeats' else 'in (0, 1)'}"
                  + (" and below --abs-off" if name == "--abs-on" else ""), file=sys.stderr)
            return 2
    os.environ.setdefault("MUJOCO_GL", "disable")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        cr = CommonRoadMb()
    except ImportError:
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    seven = SevenDof()
    speed_mps = SPEED_KMH / 3.6
    stop_mps = Scenario().stop_speed_mps
    ivp = dict(rtol=args.rtol, atol=args.atol, abs_off=args.abs_off, abs_on=args.abs_on)

    def peer(model, with_abs):
        def go():
            t0 = time.perf_counter()
            r = model.stop(speed_mps, stop_mps, with_abs, **ivp)
            wall = time.perf_counter() - t0
            return {"wall_s": wall, "sim_s": r["time_s"], "time_s": r["time_s"],
                    "distance_m": r["distance_m"], "nfev": r["nfev"]}
        return go

    cases = {
        ("CommonRoad vehicle_dynamics_mb", "RK45", "locked"): peer(cr, False),
        ("CommonRoad vehicle_dynamics_mb", "RK45", "ABS 100 Hz"): peer(cr, True),
        ("7-DOF hand-written", "LSODA", "locked"): peer(seven, False),
        ("7-DOF hand-written", "LSODA", "ABS 100 Hz"): peer(seven, True),
    }
    for c in MJCOOP_CONTROLLERS:
        cases[("mjcoop run()", "MuJoCo 1 kHz", c)] = (lambda c=c: mjcoop_stop(c))
    names = list(cases)
    raw = {k: [] for k in names}
    try:
        for go in cases.values():  # warm: numba cache, first calls
            go()
        load0 = os.getloadavg()
        for r in range(args.repeats):
            k = r % len(names)
            for key in names[k:] + names[:k]:
                raw[key].append(cases[key]())
                x = raw[key][-1]
                print(f"round {r + 1}/{args.repeats} {' / '.join(key):52s} "
                      f"{x['sim_s'] / x['wall_s']:7.1f} x real time", file=sys.stderr,
                      flush=True)
    except RuntimeError as e:  # a peer that did not stop: no table from part of the cases
        print(f"peers.py: {e}", file=sys.stderr)
        return 3
    load1 = os.getloadavg()

    def stats(v):
        return {"median": statistics.median(v), "min": min(v), "max": max(v)}

    rows = []
    for key, runs in raw.items():
        row = {"model": key[0], "integrator": key[1], "case": key[2],
               "real_time_factor": stats([x["sim_s"] / x["wall_s"] for x in runs]),
               "wall_ms": stats([x["wall_s"] * 1e3 for x in runs]),
               "sim_time_s": runs[0]["sim_s"], "stopping_time_s": runs[0]["time_s"],
               "stopping_distance_m": runs[0]["distance_m"]}
        if "loop_rtf" in runs[0]:
            row["loop_real_time_factor"] = stats([x["loop_rtf"] for x in runs])
        if "nfev" in runs[0]:
            row["rhs_calls"] = runs[0]["nfev"]
        rows.append(row)
    locked_mu = {"commonroad_mf_p_dx1_0.5": cr.locked_mu,
                 "burckhardt_wet_scaled_0.5": float(seven.mu(1.0))}
    res = {"machine": f"{platform.machine()} {os.cpu_count()} CPUs, Python "
                      f"{platform.python_version()}",
           "repeats": args.repeats, "rtol": args.rtol, "atol": args.atol,
           "abs_off_slip": args.abs_off, "abs_on_slip": args.abs_on,
           "stop_speed_mps": stop_mps, "load_average_before": load0,
           "load_average_after": load1,
           "commonroad_peak_mu": cr.peak_mu, "locked_wheel_mu": locked_mu,
           "rows": rows}
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"{res['machine']}; load average {' '.join(f'{x:.2f}' for x in load0)} before, "
          f"{' '.join(f'{x:.2f}' for x in load1)} after; medians of {args.repeats} "
          f"interleaved rounds (min..max); 100 km/h to {stop_mps:.1f} m/s on mu = 0.5; "
          f"peers' solve_ivp rtol {args.rtol:g}, atol {args.atol:g}\n")
    print("| model | integrator | case | real-time factor | loop only | "
          "stopping time | stopping distance |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        rtf = row["real_time_factor"]
        loop = row.get("loop_real_time_factor")
        loop_s = (f"{loop['median']:.0f} ({loop['min']:.0f}..{loop['max']:.0f})"
                  if loop else "")
        print(f"| {row['model']} | {row['integrator']} | {row['case']} | "
              f"{rtf['median']:.1f} ({rtf['min']:.1f}..{rtf['max']:.1f}) | {loop_s} | "
              f"{row['stopping_time_s']:.2f} s | {row['stopping_distance_m']:.1f} m |")
    print(f"\nlocked-wheel mu: CommonRoad's MF with p_dx1 = 0.5 (peak "
          f"{cr.peak_mu:.3f}) {cr.locked_mu:.3f}, Burckhardt wet asphalt scaled to 0.5 "
          f"(7-DOF, mjcoop) {seven.mu(1.0):.3f}; v^2 / (2 mu g) from 100 km/h: "
          + ", ".join(f"{speed_mps ** 2 / (2 * m * GRAVITY_MPS2):.1f} m"
                      for m in (cr.locked_mu, float(seven.mu(1.0)))))
    print("real-time factor: simulated s / wall s; mjcoop: whole run() (its 0.2 s before "
          "braking counted), loop only from its summary; peers: from brake application")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
