"""Estimators of the cooperative controller (paper 3.1), as compiled kernels.

Everything here works on what the car measures (wheel speeds, motor torque, booster
pressure, accelerometer) and on calibration data (nominal vehicle data, the Figure 11
curve family as a table). Nothing reads the simulator. docs/coop.md derives each part.

* :func:`pi_observer_design` / :func:`observer_step`: the PI observer of the tyre's
  longitudinal force, eq 8-9, exactly discretised (zero-order hold) at the controller
  period.
* :func:`speed_step`: vehicle speed from the wheel speeds and the accelerometer (pitch
  compensated integration, pulled up to the fastest wheel; free-rolling wheels average).
* :func:`shape_table` / :func:`surface_step`: identification of the road's mu-slip curve
  among the Figure 11 family scaled to any peak (eq 10-12): weighted least squares of
  ``rho = X S_c(lambda)`` for each of the six normalised Burckhardt shapes ``S_c``.

Sign conventions (also in docs/coop.md): wheel speeds > 0 forward; motor torque at the
rotor < 0 brakes; the friction brake torque ``T_b >= 0`` opposes rotation. ``F_x`` in
the paper's eq 7, ``J_w dw/dt = N T_m - T_b - r F_x``, is the tyre's longitudinal force
*forward positive* (as the plant's ``fx_n``): a braking tyre pushes the car backward,
``F_x < 0``, and that force spins the braked wheel back up (``-r F_x > 0``). The observer
estimates this ``F_x``; the controller's traction coefficient is the braking one,
``rho = -F_x / F_z > 0``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mjcoop.inputs.params import GRAVITY_MPS2
from mjcoop.inputs.road import BURCKHARDT
from mjcoop.plant.native import compiled_only
from mjcoop.plant.zoh import zoh

# ---------------------------------------------------------------- Figure 11 family

SHAPE_NAMES: tuple[str, ...] = tuple(BURCKHARDT)
"""The six Burckhardt surfaces of Figure 11; each is also used scaled to any peak."""
N_SHAPES = len(SHAPE_NAMES)
# columns of shape_table()
SH_C1, SH_C2, SH_C3, SH_PEAK_MU, SH_PEAK_SLIP, SH_SLIP99, SH_SLOPE0 = range(7)
N_SH = 7


def _slip_at_fraction(c1: float, c2: float, c3: float, peak_slip: float, frac: float) -> float:
    """Slip on the rising side where ``mu = frac * peak`` (bisection, unit-peak shape)."""
    lo, hi = 0.0, peak_slip
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if c1 * (1.0 - math.exp(-c2 * mid)) - c3 * mid < frac:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def shape_table() -> np.ndarray:
    """(6, 7) table of the Figure 11 shapes normalised to a unit peak:
    ``c1/peak, c2, c3/peak, peak mu, peak slip, slip at 99 % of peak (rising side),
    initial slope d mu/d s (unnormalised)``. Calibration data, computed once."""
    tab = np.zeros((N_SHAPES, N_SH))
    for k, name in enumerate(SHAPE_NAMES):
        c1, c2, c3 = BURCKHARDT[name]
        ps = 1.0 if c3 <= 0.0 else min(max(math.log(c1 * c2 / c3) / c2, 0.0), 1.0)
        pk = c1 * (1.0 - math.exp(-c2 * ps)) - c3 * ps
        n1, n3 = c1 / pk, c3 / pk
        tab[k] = (n1, c2, n3, pk, ps, _slip_at_fraction(n1, c2, n3, ps, 0.99), c1 * c2 - c3)
    return tab


@compiled_only
def shape_mu(tab, k, slip):  # pragma: no cover - compiled
    """Unit-peak shape ``S_k(slip)``."""
    return tab[k, SH_C1] * (1.0 - math.exp(-tab[k, SH_C2] * slip)) - tab[k, SH_C3] * slip


# ---------------------------------------------------------------- PI force observer


def pi_observer_design(inertia_kgm2: float, radius_m: float, bandwidth_rad_s: float,
                       damping: float, period_s: float):
    """Gains and exact ZOH discretisation of the PI observer (eq 8-9).

    Observer: ``J dw_hat/dt = u - r F_hat``, ``F_hat = -l0 e - int(l1 e)``,
    ``e = w - w_hat``, ``u = N T_m - T_b``. Its error obeys
    ``J e'' + r l0 e' + r l1 e = -r F'``, so ``F_hat / F = (r l0 s + r l1) /
    (J s^2 + r l0 s + r l1)``: unit DC gain and *no* velocity lag (type 2). Poles at
    ``omega_o`` with damping ``zeta``: ``l1 = J omega_o^2 / r``, ``l0 = 2 zeta omega_o J / r``.

    State ``x = [w_hat, I]`` (``I = int l1 e``), inputs ``[u, w]``:
    ``A = [[-r l0/J, r/J], [-l1, 0]]``, ``B = [[1/J, r l0/J], [0, l1]]``.
    Returns ``(l0, l1, Ad (2x2), Bd (2x2))``."""
    J, r, w, z = inertia_kgm2, radius_m, bandwidth_rad_s, damping
    l1 = J * w * w / r
    l0 = 2.0 * z * w * J / r
    a = np.array([[-r * l0 / J, r / J], [-l1, 0.0]])
    b = np.array([[1.0 / J, r * l0 / J], [0.0, l1]])
    ad, bd = zoh(a, b, period_s)
    return l0, l1, ad, bd


@numba.njit(cache=True, inline="always")
def observer_step(w, u, wh, integ, ad00, ad01, ad10, ad11, bd00, bd01, bd10, bd11,
                  l0):  # pragma: no cover - compiled
    """One period of the PI observer of one wheel. ``w``: measured spin rate, ``u =
    N T_m - T_b`` (both held over the period), ``(wh, integ) = (w_hat, I)`` at the start.
    Returns ``(F_hat, w_hat', I')``: the force estimate (forward positive, < 0 braking,
    at the observer's nominal radius) averaged over the period, and the state at its end."""
    wh_n = ad00 * wh + ad01 * integ + bd00 * u + bd01 * w
    integ_n = ad10 * wh + ad11 * integ + bd10 * u + bd11 * w
    # the mean over the period: unbiased when w ramps (a decelerating wheel); the value
    # at the period's start would be off by l0 * (dw/dt) * dt / 2
    f_hat = -l0 * (w - 0.5 * (wh + wh_n)) - 0.5 * (integ + integ_n)
    return f_hat, wh_n, integ_n


# ---------------------------------------------------------------- vehicle speed


@compiled_only
def speed_step(v, a_mps2, vw, free_t, free_min_s, dt, k_up, k_roll,
               up_rate):  # pragma: no cover - compiled
    """Vehicle speed estimate: ``v`` integrated with the (pitch compensated)
    accelerometer ``a_mps2`` (< 0 braking), then

    * if some wheels have been free (no brake or motor torque) for ``free_min_s`` or
      longer (``free_t``: how long each has been), pulled toward their mean speed, up or
      down (fraction ``k_roll`` per period): a free wheel rolls at the car's speed;
    * otherwise (all wheels braked) a braked wheel cannot turn faster than the car
      rolls, so ``v`` is pulled up toward the fastest wheel when that one is faster
      (fraction ``k_up``, but at most ``up_rate`` m/s^2 above the accelerometer: a braked
      wheel can spring ahead of the car for a moment, the car does not speed up), never
      down toward slipping wheels.
    ``vw``: wheel circumferential speeds (loaded radius times spin rate)."""
    vp = v + a_mps2 * dt
    vmax = vw[0]
    n_free = 0
    s_free = 0.0
    for i in range(4):
        if vw[i] > vmax:
            vmax = vw[i]
        if free_t[i] >= free_min_s:
            n_free += 1
            s_free += vw[i]
    if n_free > 0:
        vp += k_roll * (s_free / n_free - vp)
    elif vmax > vp:
        dv = k_up * (vmax - vp)
        if dv > up_rate * dt:
            dv = up_rate * dt
        vp += dv
    if vp < 0.0:
        vp = 0.0
    return vp


# ---------------------------------------------------------------- mu estimation


@compiled_only
def fit_update(i, tab, slip, rho, weight, forget, ida, idb, idc):  # pragma: no cover
    """Add the point ``(slip, rho)`` of wheel ``i`` with weight ``weight`` to the
    exponentially forgotten (factor ``forget`` per point) least-squares fits
    ``rho = X_k S_k(slip)`` of the six unit-peak shapes. ``weight = F_z^2`` makes it a
    fit in force units, so lightly loaded wheels (whose load estimate is least sure)
    count less. No point, no forgetting.

    ``ida[i, k] = sum w S_k^2``, ``idb[i, k] = sum w rho S_k``, ``idc[i] = sum w rho^2``;
    then ``X_k = idb / ida`` and the residual is ``E_k = idc - idb^2 / ida``."""
    if weight <= 0.0:
        return
    idc[i] = forget * idc[i] + weight * rho * rho
    for k in range(tab.shape[0]):
        s = tab[k, SH_C1] * (1.0 - math.exp(-tab[k, SH_C2] * slip)) - tab[k, SH_C3] * slip
        ida[i, k] = forget * ida[i, k] + weight * s * s
        idb[i, k] = forget * idb[i, k] + weight * rho * s


@compiled_only
def select_shape(i, j, tab, ida, idb, idc, cur, max_slip, admit, hysteresis):  # pragma: no cover
    """The shape of smallest summed residual over wheels ``i`` and ``j`` (one side of
    the car: same road), among those admissible: a shape whose 99 % slip exceeds
    ``max_slip / admit`` (the largest slip seen yet, over ``admit``) is not, since the
    data cannot have told it apart. A new shape must beat the current one ``cur`` by the
    factor ``hysteresis`` (< 1). Returns the index."""
    n = tab.shape[0]
    e_cur = 0.0
    best = cur
    e_best = 1e300
    ok = False
    for k in range(n):
        if ida[i, k] <= 1e-12 or ida[j, k] <= 1e-12:
            continue
        e = (idc[i] - idb[i, k] * idb[i, k] / ida[i, k]
             + idc[j] - idb[j, k] * idb[j, k] / ida[j, k])
        if k == cur:
            e_cur = e
            ok = True
        if tab[k, SH_SLIP99] * admit > max_slip and k != cur:
            continue
        if e < e_best:
            best = k
            e_best = e
    if not ok:
        return cur
    if best != cur and e_best < hysteresis * e_cur:
        return best
    return cur


@compiled_only
def fitted_peak(i, k, ida, idb):  # pragma: no cover
    """Peak ``X`` of shape ``k`` fitted to wheel ``i``'s data (0 without data)."""
    if ida[i, k] <= 1e-12:
        return 0.0
    return idb[i, k] / ida[i, k]


def pitch_gain(vehicle) -> float:
    """``g k_p``: the accelerometer reads ``a (1 + g k_p)`` in steady braking, with
    ``k_p = theta / a = m h_g / (k' L^2)`` the pitch per deceleration of the suspension
    springs in series with the tyres (``k'`` per corner, same front and rear) — the
    load transfer ``m a h_g / L`` compresses the front and extends the rear."""
    c, s, t = vehicle.chassis, vehicle.suspension, vehicle.tire
    kt = t.vertical_stiffness_npm
    kf = s.front_stiffness_npm * kt / (s.front_stiffness_npm + kt)
    kr = s.rear_stiffness_npm * kt / (s.rear_stiffness_npm + kt)
    L = c.wheelbase_m
    # load transfer dF per axle: front deflects dF / (2 kf), rear rises dF / (2 kr)
    per_force = (1.0 / (2.0 * kf) + 1.0 / (2.0 * kr)) / L
    k_p = c.mass_kg * c.cg_height_m / L * per_force
    return GRAVITY_MPS2 * k_p


# ------------------------------------------- the calibration's terms of both coop kernels
(V_DT, V_GEAR, V_J, V_R, V_M, V_L, V_LF, V_LR, V_HG, V_KZ,
 V_FZSTAT, V_AERO, V_PITCH, V_TMAX, V_PDRIVE, V_PREGEN, V_KBF, V_KBR, V_PMAX, V_L0,
 V_AD00, V_AD01, V_AD10, V_AD11, V_BD00, V_BD01, V_BD10, V_BD11) = range(28)
N_V = 28
"""The first slots of coop's and the paper variant's parameter vectors: the car (the
controller's calibration) as their estimators see it, filled by :func:`vehicle_terms`."""


def vehicle_terms(q, vehicle, radius_m: float, dt: float, bandwidth_rad_s: float,
                  damping: float) -> tuple[float, float]:
    """Fill ``q[:N_V]`` from ``vehicle`` (the calibration), the rolling radius and the
    controller period: gear, the wheel's inertia with the rotor's through the gear, the
    chassis, static load, air drag, the accelerometer's pitch gain, the motor's and
    brakes' limits and gains, and the PI force observer (eq 8) designed at
    ``bandwidth_rad_s`` / ``damping``. Returns its gains ``(l0, l1)``."""
    c, t, b, mo = vehicle.chassis, vehicle.tire, vehicle.brake, vehicle.motor
    j = t.wheel_inertia_kgm2 + mo.gear_ratio**2 * mo.rotor_inertia_kgm2
    l0, l1, ad, bd = pi_observer_design(j, radius_m, bandwidth_rad_s, damping, dt)
    q[V_DT] = dt
    q[V_GEAR] = mo.gear_ratio
    q[V_J] = j
    q[V_R] = radius_m
    q[V_M] = c.mass_kg
    q[V_L] = c.wheelbase_m
    q[V_LF] = c.cg_to_front_m
    q[V_LR] = c.cg_to_rear_m
    q[V_HG] = c.cg_height_m
    q[V_KZ] = t.vertical_stiffness_npm
    q[V_FZSTAT] = c.mass_kg * GRAVITY_MPS2 / 4.0
    q[V_AERO] = 0.5 * c.air_density_kgm3 * c.drag_coefficient * c.frontal_area_m2
    q[V_PITCH] = pitch_gain(vehicle)
    q[V_TMAX] = mo.max_torque_nm
    q[V_PDRIVE] = mo.max_power_w
    q[V_PREGEN] = min(mo.max_power_w, mo.max_regen_power_w)
    q[V_KBF] = b.front.torque_per_pa
    q[V_KBR] = b.rear.torque_per_pa * b.rear_pressure_ratio
    q[V_PMAX] = vehicle.booster.max_pressure_pa
    q[V_L0] = l0
    q[V_AD00], q[V_AD01], q[V_AD10], q[V_AD11] = ad.ravel()
    q[V_BD00], q[V_BD01], q[V_BD10], q[V_BD11] = bd.ravel()
    return l0, l1


@compiled_only
def axle_loads(m, g, lr, h, L, dec, f_load):  # pragma: no cover - compiled
    """Eq 14-15: the front and rear axles' normal loads (N) of a car of mass ``m``
    braking at ``dec`` (m/s^2, > 0) against the road load ``f_load`` (the air drag, at
    the centre of mass), each kept to at least 5 % of the weight."""
    fzf = (m * g * lr + h * (m * dec - f_load)) / L
    lo = 0.05 * m * g
    if fzf < lo:
        fzf = lo
    elif fzf > m * g - lo:
        fzf = m * g - lo
    return fzf, m * g - fzf
