"""Tyre forces: the compiled (numba) kernel that MuJoCo's passive-force callback runs first.

Each step MuJoCo calls ``mjcb_passive`` inside ``mj_step``; the run's callback
(:mod:`mjcoop.sim.callback`) calls :func:`tire_kernel`, which reads the wheel kinematics
MuJoCo has just computed and writes each tyre's force into ``xfrc_applied`` at the contact
point, plus the aerodynamic drag on the chassis, and each wheel's tyre quantities (load,
forces, slip, slip angle, road mu) into its output rows. It writes nothing else: the
recorder and the state checks are the simulation's (:mod:`mjcoop.sim.recorder`,
:mod:`mjcoop.sim.checks`). MuJoCo integrates the result: there is no side integrator of
the car's motion.

Per wheel (road plane z = 0, wheel axle = the wheel body's y axis):

* **Normal load** ``F_z = k_z (r0 - h) + c_z (-dh/dt)`` (>= 0) from the wheel centre
  height ``h`` that MuJoCo simulates, so pitch, load transfer and bounce are the
  multibody's own.
* **Slip** as the paper defines it, braking positive: ``lambda = (V - r w) / V`` with V
  the wheel centre's speed along the wheel heading and ``r w`` the circumferential speed
  of the contact point (the loaded radius h). Lateral slip ``tan(alpha) = -V_sy / V``.
* **Transient slip: a carcass in series with the contact** (the single-contact-point
  model in Rill's form, TMeasy). Per unit load, a carcass of deflection ``sigma q`` pushes
  with ``slope q`` (``slope`` = d mu / d s at 0, so ``sigma`` is the relaxation length)
  plus its damper ``d sigma dq/dt / F_z``; the road takes that force through the contact,
  ``g (u - sigma dq/dt) / V``, with ``u`` the rim's slip velocity and ``g = mu(s) / s`` the
  secant of the curve at the *kinematic* slip ``s = |u| / V``. Equal forces give
  ``sigma (g + V d / F_z) dq/dt = g u - V slope q`` (backward Euler) and the force
  ``n = g (slope q + d u / F_z) / (g + V d / F_z)``, a weighted mean of the carcass
  spring's force and the curve's force at the kinematic slip. Hence:

  - steady state: ``n = mu(s)``, the curve at the kinematic slip, at every speed;
  - small slip: ``sigma dq/dt = u - V q``, the classic relaxation length (0.25 m);
  - large slip: the relaxation length shrinks to ``sigma g / slope`` (Pacejka's and Rill's
    nonlinear transient models): the carcass stores only the deflection its force needs,
    a few mm, so a wheel that locks or is released follows the curve within mm of travel.
    (A constant sigma on the slip made a locked wheel's slip state stand for 25 cm of
    carcass wind-up, which gave forces above the curve and, released, spun the wheel up
    ahead of the car.) ``|n|`` never exceeds the curve's peak, and exceeds ``mu(s)`` only
    while a wound-up carcass unwinds under a falling slip;
  - the damper (``carcass_damping_nspm``, 0.65-1.2 of critical for the wheel spinning on
    the carcass spring) damps the wheel's ring on the tyre at every speed.
* **Low speed**: the speed in the transport terms (``V dq``, ``V d``) is floored at
  ``V_FLOOR_MPS`` = 0.05 m/s; the slip ``s`` keeps the true speed, so a locked wheel is at
  slip 1 down to standstill. Below the floor the steady force fades as ``mu(s) V / v_floor``
  (regularised Coulomb friction): no 0/0, no chatter, and a stopped tyre holds no force,
  so a stopped car comes to rest and stays there.
* **Combined slip**: the lateral slip velocity is scaled by ``C_a / C_k`` onto the
  longitudinal curve, ``u = (V_sx, V_sy C_a / C_k)``, ``s = |u| / V``, and both directions
  obey the equations above with the same ``g``: the forces lie along ``(q, u)`` and the
  resultant never exceeds the friction circle. Pure braking reproduces the Burckhardt curve
  exactly; cornering stiffness is ``C_a = cornering_stiffness_per_load * F_z``.
* **Rolling resistance**: a moment ``-f_r F_z h tanh(w / 1 rad/s)`` about the axle.

Forces are applied at the contact point ``(x_c, y_c, 0)`` of the wheel body, so the
longitudinal force decelerates the wheel's spin through its lever arm h, and the lateral
and longitudinal forces pitch and yaw the chassis through the suspension joints.
"""

from __future__ import annotations

import numpy as np

from mjcoop.inputs.params import VehicleParams
from mjcoop.plant.native import compiled_only

# Layout of the per-wheel output row of the kernel.
OUT_FZ, OUT_FX, OUT_FY, OUT_SLIP, OUT_ALPHA, OUT_MU, OUT_KAPPA_T, OUT_VX = range(8)
N_OUT = 8
# Layout of the parameter vector.
(P_R0, P_KZ, P_CZ, P_SIGMA, P_CALPHA, P_VFLOOR, P_DAMP, P_FROLL, P_DRAG) = range(9)
N_PARAM = 9
V_FLOOR_MPS = 0.05
"""Regularisation speed of the contact: below it the sliding force fades in proportion
to the speed (regularised Coulomb friction), so a stopped tyre holds no force."""
SLIP_EPS_MPS = 1e-3
"""Guard of the kinematic slip's denominator against 0/0 at exact standstill."""
SLIP_SPEED_FLOOR_MPS = 0.5
"""The reported kinematic slip divides by max(|V|, this): finite at standstill."""


def param_vector(p: VehicleParams) -> np.ndarray:
    t, c = p.tire, p.chassis
    v = np.zeros(N_PARAM)
    v[P_R0] = t.radius_m
    v[P_KZ] = t.vertical_stiffness_npm
    v[P_CZ] = t.vertical_damping_nspm
    v[P_SIGMA] = t.relaxation_length_m
    v[P_CALPHA] = t.cornering_stiffness_per_load
    v[P_VFLOOR] = V_FLOOR_MPS
    v[P_DAMP] = t.carcass_damping_nspm
    v[P_FROLL] = t.rolling_resistance
    v[P_DRAG] = 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2
    return v


# Layout of the tyre's state vector: the transient slips q_x(4), q_y(4) (lateral scaled by
# C_a / C_k), then the time of the last call (the slips advance when it moves on).
T_LAST_T = 8
N_TIRE_STATE = 9


def reset_state(state: np.ndarray) -> None:
    """No carcass deflection, no time seen yet."""
    state[:] = 0.0
    state[T_LAST_T] = np.nan


@compiled_only(fastmath=False)
def tire_kernel(time, xpos, xmat, xipos, cvel, subtree_com, xfrc, wheel_bodies, chassis,
                prm, road_starts, road_coef, state, out):  # pragma: no cover - compiled
    """Compute the tyre and drag forces and write them into ``xfrc``; each wheel's
    quantities into ``out`` (the OUT_* columns).

    ``state``: the tyre's state vector (T_LAST_T, :func:`reset_state`); the transient
    slips advance when ``time`` has moved on since the last call."""
    r0 = prm[P_R0]
    kz = prm[P_KZ]
    cz = prm[P_CZ]
    sigma = prm[P_SIGMA]
    calpha = prm[P_CALPHA]
    vfloor = prm[P_VFLOOR]
    damp = prm[P_DAMP]
    froll = prm[P_FROLL]
    dt = time - state[T_LAST_T]
    advance = dt > 0.0
    state[T_LAST_T] = time
    root = chassis
    cx = subtree_com[root, 0]
    cy = subtree_com[root, 1]
    cz0 = subtree_com[root, 2]
    npatch = road_starts.shape[0]
    for i in range(4):
        b = wheel_bodies[i]
        px = xpos[b, 0]
        py = xpos[b, 1]
        h = xpos[b, 2]
        ax = xmat[b, 1]
        ay = xmat[b, 4]
        # heading on the ground: axle x up, normalised
        ex = ay
        ey = -ax
        n = np.sqrt(ex * ex + ey * ey)
        ex /= n
        ey /= n
        wx = cvel[b, 0]
        wy = cvel[b, 1]
        wz = cvel[b, 2]
        rx = px - cx
        ry = py - cy
        rz = h - cz0
        vcx = cvel[b, 3] + wy * rz - wz * ry
        vcy = cvel[b, 4] + wz * rx - wx * rz
        vcz = cvel[b, 5] + wx * ry - wy * rx
        # contact point velocity on the wheel body: v_c + w x (0, 0, -h)
        vpx = vcx - h * wy
        vpy = vcy + h * wx
        vx = vcx * ex + vcy * ey
        vsx = vpx * ex + vpy * ey
        vsy = -vpx * ey + vpy * ex
        # normal load
        defl = r0 - h
        fz = 0.0
        if defl > 0.0:
            fz = kz * defl - cz * vcz
            if fz < 0.0:
                fz = 0.0
        avx = abs(vx)
        # surface under the contact point
        k = 0
        for j in range(1, npatch):
            if px >= road_starts[j]:
                k = j
        side = 0 if py >= 0.0 else 1
        c1 = road_coef[k, side, 0]
        c2 = road_coef[k, side, 1]
        c3 = road_coef[k, side, 2]
        slope = road_coef[k, side, 3]
        # rim slip velocity, lateral scaled onto the longitudinal curve (C_a / C_k)
        ux = vsx
        uy = vsy * (calpha / slope)
        # secant g = mu(s) / s of the curve at the kinematic slip s = |u| / vs. vs is the
        # true speed, so a locked wheel is at slip 1 down to standstill; a tyre that
        # slides faster than it rolls (locked, sideways) reads its sliding speed, capped
        # at vfloor: the curve is taken at min(s, 1) exactly, and the steady force below
        # is mu(min(s, 1)) times vs / vref <= 1 (the fade of regularised friction)
        un = np.sqrt(ux * ux + uy * uy)
        vs = un if un < vfloor else vfloor
        if avx > vs:
            vs = avx
        if vs < SLIP_EPS_MPS:
            vs = SLIP_EPS_MPS
        s = un / vs
        if s > 1e-9:
            se = s if s < 1.0 else 1.0
            g = (c1 * (1.0 - np.exp(-c2 * se)) - c3 * se) / s
        else:
            g = slope
        vref = avx if avx > vfloor else vfloor
        dl = 0.0  # carcass damping per unit load (s/m)
        if fz > 1.0:
            dl = damp / fz
        den = g + vref * dl
        if advance:
            # backward Euler of sigma (g + vref dl) dq/dt = g u - vref slope q
            a = sigma * den
            bq = a + dt * vref * slope
            state[i] = (a * state[i] + dt * g * ux) / bq
            state[4 + i] = (a * state[4 + i] + dt * g * uy) / bq
        # the contact force equals the carcass force (spring slope q, damper dl u):
        # a blend of the carcass spring and the curve's force at the kinematic slip
        sx = g * (slope * state[i] + dl * ux) / den
        sy = g * (slope * state[4 + i] + dl * uy) / den
        fx = -fz * sx
        fy = -fz * sy
        wa = wx * ax + wy * ay + wz * xmat[b, 7]
        trr = -froll * fz * h * np.tanh(wa)
        fwx = fx * ex - fy * ey
        fwy = fx * ey + fy * ex
        xfrc[b, 0] = fwx
        xfrc[b, 1] = fwy
        xfrc[b, 2] = fz
        # moment of the contact force about the wheel centre, plus rolling resistance
        xfrc[b, 3] = h * fwy + trr * ax
        xfrc[b, 4] = -h * fwx + trr * ay
        xfrc[b, 5] = trr * xmat[b, 7]
        out[i, OUT_FZ] = fz
        out[i, OUT_FX] = fx
        out[i, OUT_FY] = fy
        out[i, OUT_SLIP] = vsx / (avx if avx > 0.5 else 0.5)
        out[i, OUT_ALPHA] = np.arctan2(-vsy, avx if avx > 0.5 else 0.5)
        out[i, OUT_MU] = road_coef[k, side, 4]
        out[i, OUT_KAPPA_T] = state[i]
        out[i, OUT_VX] = vx
    # aerodynamic drag on the chassis, opposite its horizontal velocity
    b = chassis
    rx = xipos[b, 0] - cx
    ry = xipos[b, 1] - cy
    rz = xipos[b, 2] - cz0
    wx = cvel[b, 0]
    wy = cvel[b, 1]
    wz = cvel[b, 2]
    vx = cvel[b, 3] + wy * rz - wz * ry
    vy = cvel[b, 4] + wz * rx - wx * rz
    sp = np.sqrt(vx * vx + vy * vy)
    xfrc[b, 0] = -prm[P_DRAG] * sp * vx
    xfrc[b, 1] = -prm[P_DRAG] * sp * vy
