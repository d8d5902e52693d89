"""Rolling-radius drift estimation of the cooperative controller (issue 16, robustness).

Why: the speed estimate of :func:`controllers.estimators.speed_step` starts at the wheel
speeds times the *calibrated* rolling radius and then integrates the accelerometer (true
units). A tyre whose radius is off by a fraction ``e`` (wear, pressure, another size, or
the load of a heavier car) makes the wheels read ``(1 + e)`` times too fast or slow: the
start value is ``(1 + e) v0`` and the estimate keeps the *fixed* offset ``e v0`` for the
whole stop while the speed falls, so the estimated slip error grows as ``e v0 / v``
(-3 % radius from 100 km/h: +0.03 at half speed, +0.15 at 5 m/s). The slip loop then
holds a wheel that barely slips at its target, mu_est (sliding region: ``mu = rho``)
follows the falling force down and braking stops.

What is estimated, from what a car measures only: the ratio ``k = r_true / r_cal``
(scale of every wheel's circumferential speed). Slip and radius drift cannot be told
apart from wheel speeds alone while every wheel is braked (one equation, two unknowns per
instant), so once per stop the controller rolls one *reference wheel* free (rear left:
the least loaded, the smallest loss) for about ``t_settle`` while its motor drives
against its friction torque (the booster line is shared, so its pressure stays). Where
the motor's drive envelope (16 kW) cannot cancel all of it, the force left makes a small
slip that the identified curve's initial slope gives (about 1 % on dry asphalt at
70 bar) and that is corrected for. A free wheel's slip is ~0, so with ``v0`` the wheel speed before braking
(slip 0 too) and ``dv_acc`` the pitch-compensated accelerometer integrated since:

    k = dv_acc / (v_w,free - v_w,0)          (both in calibrated-radius units)

and the speed estimate is re-anchored to ``k v_w,free``; from then on every loaded
radius is multiplied by ``k``. The estimate is kept (an ECU stores it) and refined at
the next stop. A ratio outside ``[k_min, k_max]`` or a release that does not settle is
discarded. docs/coop.md, section 5, gives the numbers.

All functions are compiled and work in place on a small state vector (no allocation).
"""

from __future__ import annotations

import numba
import numpy as np

from mjcoop.plant.native import compiled_only

# -------------------------------------------------------------- parameters
(RP_DT, RP_FRAC, RP_VMIN, RP_SETTLE0, RP_SETTLE_SIGMA, RP_SIGMA, RP_AVG, RP_TMAX, RP_KMIN,
 RP_KMAX, RP_LAMMAX, RP_V0LP, RP_VSTART_MIN, RP_ENV, RP_DEAD, RP_MUDROP, RP_WATCH,
 RP_MULP, RP_STEP, RP_RAMP) = range(20)
N_RP = 20

# -------------------------------------------------------------- state
(RS_K, RS_PHASE, RS_V0, RS_DV, RS_T, RS_N, RS_SVW, RS_SDV, RS_V0F, RS_LEARNED, RS_KRAW,
 RS_SLAM, RS_MUMAX, RS_ARMED, RS_MUF) = range(15)
N_RS = 15

PH_IDLE, PH_WAIT, PH_RELEASE, PH_DONE = 0.0, 1.0, 2.0, 3.0
REF_WHEEL = 2
"""Rear left: the least loaded wheel under braking, so the release costs least."""


def radius_params(dt: float, sigma_m: float, *, release_fraction: float = 0.45,
                  v_min_mps: float = 6.0, settle_s: float = 0.06, settle_sigmas: float = 3.0,
                  average_s: float = 0.02, max_release_s: float = 0.3, k_min: float = 0.9,
                  k_max: float = 1.1, lam_max: float = 0.03,
                  envelope_fraction: float = 1.1, deadband: float = 0.015,
                  mu_drop: float = 0.05, watch_fraction: float = 0.3,
                  mu_filter_s: float = 0.1,
                  v0_filter_s: float = 0.02, v_start_min_mps: float = 6.0,
                  road_step: float = 0.6, ramp_s: float = 0.0) -> np.ndarray:
    """The parameter vector. ``release_fraction``: the reference wheel is released once
    the speed has fallen by this fraction of its start value (the larger the drop, the
    surer ``k``); ``max(settle_s, settle_sigmas * sigma / v)``: time from the release to
    the first sample (the motor's response and the wheel's spin-up overshoot, or the
    tyre's relaxation length ``sigma`` at low speed);
    ``average_s``: the samples averaged; ``lam_max``: a measurement whose reference
    wheel still slips more than this (linear-region estimate) is discarded;
    ``envelope_fraction``: the release waits until the reference wheel's friction torque
    is below this fraction of its motor's drive envelope; ``deadband``: a measured ``k``
    within this of the one in use changes nothing (the loaded-radius model and the
    accelerometer's pitch compensation are good to about 1 %, and a re-anchor on a
    measurement that is not surer than that does more harm than good); ``mu_drop``,
    ``watch_fraction``: the release costs ~0.1 s of one rear wheel's braking (0.5-0.8 %
    efficiency on the high-mu surfaces), so it is made only on a sign of drift: once the
    speed has fallen by ``watch_fraction``, the mean mu estimate falls by ``mu_drop``
    below its largest value since (a calibrated radius too large shows as an apparent
    slip that grows as ``1 / v`` while the force falls), mu low-passed over
    ``mu_filter_s`` (noise on mu_est must not trigger it); ``v_min_mps``: no release
    below this speed (too late to help, and the wheel would not settle in time);
    ``v_start_min_mps``: no release on a stop that starts slower than this;
    ``road_step``: a mean mu estimate that falls below ``road_step`` of its largest value
    is a step onto a slipperier road, not a radius drift (which shows as a slow fall): no
    release on that stop; ``ramp_s``: the caller takes the reference wheel's braking off
    over this long, and the settle time starts after it (a wheel measured while it still
    brakes reads the slip its force leaves: discarded beyond ``lam_max``, or corrected
    through the observer's force, whose error is then the measurement's)."""
    p = np.zeros(N_RP)
    p[RP_DT] = dt
    p[RP_FRAC] = release_fraction
    p[RP_VMIN] = v_min_mps
    p[RP_SETTLE0] = settle_s
    p[RP_SETTLE_SIGMA] = settle_sigmas
    p[RP_SIGMA] = sigma_m
    p[RP_AVG] = average_s
    p[RP_TMAX] = max_release_s
    p[RP_KMIN] = k_min
    p[RP_KMAX] = k_max
    p[RP_LAMMAX] = lam_max
    p[RP_ENV] = envelope_fraction
    p[RP_DEAD] = deadband
    p[RP_MUDROP] = mu_drop
    p[RP_WATCH] = watch_fraction
    p[RP_MULP] = 1.0 - np.exp(-dt / mu_filter_s) if mu_filter_s > 0.0 else 1.0
    p[RP_V0LP] = 1.0 - np.exp(-dt / v0_filter_s)
    p[RP_VSTART_MIN] = v_start_min_mps
    p[RP_STEP] = road_step
    p[RP_RAMP] = ramp_s
    return p


def radius_state() -> np.ndarray:
    """A fresh state: ``k = 1`` (the calibration), nothing learned."""
    s = np.zeros(N_RS)
    s[RS_K] = 1.0
    return s


@numba.njit(cache=True)
def radius_step(rp, rs, braking, v, a_mps2, vw, lam_ref, t_fric_nm, gear, w_ref, t_max_nm,
                p_drive_w, mu_car):  # pragma: no cover
    """One controller period. ``v``: the speed estimate (m/s), ``a_mps2``: the pitch
    compensated accelerometer (< 0 braking), ``vw``: the wheels' circumferential speeds
    (m/s, loaded radii times the current ``k``), ``lam_ref``: the slip the reference
    wheel's remaining force makes in the linear region of the identified curve (where its
    motor cannot cancel all its friction), ``t_fric_nm``, ``gear``, ``w_ref``,
    ``t_max_nm``, ``p_drive_w``: the reference wheel's friction torque (at the wheel), the
    gear ratio, its spin rate and its motor's torque and power limits (the drive envelope
    at the wheel follows: the release waits until it nearly covers the friction),
    ``mu_car``: the mean mu estimate. Returns the speed estimate, re-anchored when a measurement completes.
    ``rs[RS_PHASE] == PH_RELEASE`` tells the caller to roll the reference wheel free."""
    dt = rp[RP_DT]
    ph = rs[RS_PHASE]
    wr = abs(gear * w_ref)
    t_drive_nm = t_max_nm
    if wr > 1e-6 and p_drive_w / wr < t_drive_nm:
        t_drive_nm = p_drive_w / wr
    t_drive_nm *= gear
    kc = rs[RS_K]  # speeds below in calibrated-radius units
    vm = 0.25 * (vw[0] + vw[1] + vw[2] + vw[3]) / kc
    if not braking:
        if ph != PH_IDLE or rs[RS_V0F] == 0.0:  # first call, or a new coast
            rs[RS_V0F] = vm
        rs[RS_V0F] += rp[RP_V0LP] * (vm - rs[RS_V0F])
        rs[RS_PHASE] = PH_IDLE
        return v
    if ph == PH_IDLE:
        rs[RS_V0] = rs[RS_V0F] if rs[RS_V0F] > 0.0 else vm  # braking from the first call
        rs[RS_DV] = 0.0
        rs[RS_MUMAX] = 0.0
        rs[RS_ARMED] = 0.0
        rs[RS_MUF] = mu_car
        on = rp[RP_FRAC] > 0.0 and rs[RS_V0] > rp[RP_VSTART_MIN]
        rs[RS_PHASE] = PH_WAIT if on else PH_DONE
        return v
    rs[RS_DV] += a_mps2 * dt
    if ph == PH_WAIT:
        drop = -rs[RS_DV]
        rs[RS_MUF] += rp[RP_MULP] * (mu_car - rs[RS_MUF])
        muf = rs[RS_MUF]
        if rs[RS_MUMAX] > 0.0 and muf < rp[RP_STEP] * rs[RS_MUMAX]:
            # a step onto a slipperier road, not a drift: the mu estimate then varies as
            # the new road's identification settles, no sign of drift is left to read, and
            # this stop is not the one to learn the radius on
            rs[RS_ARMED] = 0.0
            rs[RS_PHASE] = PH_DONE
            return v
        if drop >= rp[RP_WATCH] * rs[RS_V0]:
            if muf > rs[RS_MUMAX]:
                rs[RS_MUMAX] = muf
            elif muf < (1.0 - rp[RP_MUDROP]) * rs[RS_MUMAX]:
                rs[RS_ARMED] = 1.0
        if (rs[RS_ARMED] > 0.0 and drop >= rp[RP_FRAC] * rs[RS_V0] and v > rp[RP_VMIN]
                and t_fric_nm < rp[RP_ENV] * t_drive_nm):
            rs[RS_PHASE] = PH_RELEASE
            rs[RS_T] = 0.0
            rs[RS_N] = 0.0
            rs[RS_SVW] = 0.0
            rs[RS_SDV] = 0.0
            rs[RS_SLAM] = 0.0
        elif v <= rp[RP_VMIN]:
            rs[RS_PHASE] = PH_DONE
        return v
    if ph == PH_RELEASE:
        rs[RS_T] += dt
        vv = v if v > 1.0 else 1.0
        settle = rp[RP_SETTLE_SIGMA] * rp[RP_SIGMA] / vv
        if settle < rp[RP_SETTLE0]:
            settle = rp[RP_SETTLE0]
        settle += rp[RP_RAMP]
        if rs[RS_T] > settle:
            rs[RS_N] += 1.0
            rs[RS_SVW] += vw[REF_WHEEL] / kc
            rs[RS_SDV] += rs[RS_DV]
            rs[RS_SLAM] += lam_ref
            if rs[RS_T] > settle + rp[RP_AVG]:
                lam = rs[RS_SLAM] / rs[RS_N]
                vwf = rs[RS_SVW] / rs[RS_N] / (1.0 - lam)
                dva = rs[RS_SDV] / rs[RS_N]
                den = vwf - rs[RS_V0]
                rs[RS_PHASE] = PH_DONE
                if den < -1e-3 and lam < rp[RP_LAMMAX]:
                    k = dva / den
                    rs[RS_KRAW] = k
                    if rp[RP_KMIN] <= k <= rp[RP_KMAX] and abs(k - kc) > rp[RP_DEAD] * kc:
                        rs[RS_K] = k
                        rs[RS_LEARNED] += 1.0
                        # the free wheel rolls at the car's speed; advance from the
                        # window's middle to now with the accelerometer
                        return k * vwf + (rs[RS_DV] - dva)
        if rs[RS_T] > rp[RP_TMAX]:
            rs[RS_PHASE] = PH_DONE
        return v
    return v


radius_step_compiled = compiled_only(radius_step.py_func)
""":func:`radius_step` for compiled callers (coop's kernel): no Python entry built when the
cache is cold (mjcoop.plant.native.compiled_only)."""
