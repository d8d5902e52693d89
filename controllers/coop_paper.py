"""``coop`` with ``variant = "paper"``: the paper's section 3 (Ko, Song & Kim, eq 8-23)
as written, without the additions of the ``full`` controller (controllers/coop.py).

Per controller period, from the car's sensors only (:class:`~mjcoop.sim.controller.Sensors`)
and the calibration (``ctx.vehicle``):

A. estimation (3.1): normal loads eq 14-15 with the measured deceleration; the PI
   observer of each tyre's force, eq 8-9 (:func:`controllers.estimators.observer_step`);
   the vehicle speed (:func:`controllers.estimators.speed_step`: the paper's HILS read
   CarSim's vehicle speed, which a car does not have); slip per wheel; road mu per wheel,
   eq 10 in the sliding region (``mu = F_x / F_z``) and eq 11-12 in the adhesion region
   (``K_road = F_x / (slip F_z)`` mapped to a peak through the Figure 11 family,
   :func:`k_road_to_peak`); the torque limit eq 13, ``T_limit = r mu_est F_z``;
B. booster (3.2): the maximum deceleration eq 19 from the estimate, the point of the
   ideal braking curve (eq 20) at it, the front friction force eq 21 and the pressure eq
   22 (re-derived with the r / r_eff lever, :func:`paper_pressure_pa`); the rear gets the
   booster line's hardware ratio;
C. motors (3.3): eq 23, ``T_m_c = T_limit - T_fb`` per wheel with the measured friction
   torque (booster pressure sensor through eq 6).

No slip feedback, no mu probe, no pressure cap, no lead, no yaw control, no radius
estimate. Where the paper says nothing, the least that runs; docs/coop.md, "The paper
variant", lists each such choice. The step is one compiled kernel on preallocated arrays
(no allocation per call) run from :meth:`PaperCoopController.step` (Python path of the
loop; no compiled twin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from mjcoop.errors import InputError
from mjcoop.inputs.params import GRAVITY_MPS2
from mjcoop.sim.controller import (
    Commands,
    Controller,
    ControllerContext,
    MotorFallback,
    Sensors,
    changed_fields,
    dataclass_options,
)

from .estimators import (
    N_V,
    SH_C1,
    SH_C2,
    SH_C3,
    SH_PEAK_MU,
    SH_PEAK_SLIP,
    SHAPE_NAMES,
    V_AD00,
    V_AD01,
    V_AD10,
    V_AD11,
    V_AERO,
    V_BD00,
    V_BD01,
    V_BD10,
    V_BD11,
    V_DT,
    V_FZSTAT,
    V_GEAR,
    V_HG,
    V_KBF,
    V_KBR,
    V_KZ,
    V_L,
    V_L0,
    V_LR,
    V_M,
    V_PDRIVE,
    V_PITCH,
    V_PMAX,
    V_PREGEN,
    V_R,
    V_TMAX,
    axle_loads,
    observer_step,
    shape_table,
    speed_step,
    vehicle_terms,
)

K_ROAD_MAPS = ("scaled", "discrete")


@dataclass(frozen=True)
class PaperTuning:
    """What the paper leaves to us (docs/coop.md, "The paper variant": each choice)."""

    period_s: float = 0.002
    """Controller sample period (the paper gives none; the full controller's 2 ms)."""
    observer_bandwidth_rad_s: float = 100.0
    """omega_o of the PI observer, eq 8 (l1 = J omega_o^2 / r, l0 = 2 zeta omega_o J / r)."""
    observer_damping: float = 0.8
    k_road_map: str = "scaled"
    """How eq 11-12's K_road becomes a peak mu through Figure 11: ``scaled``, the curve of
    ``shape`` scaled to the peak whose secant at the measured slip is K_road; ``discrete``,
    the six Burckhardt curves at their own peaks, the one whose secant at the measured
    slip is nearest K_road (its peak)."""
    shape: str = "wet_asphalt"
    """The Figure 11 shape of the ``scaled`` map (and the first guess of ``discrete``):
    the paper's road is a wet road."""
    sliding_slip: float = 0.0
    """Adhesion / sliding threshold lambda_mu of eq 10-11; 0: the peak slip of the
    (identified) shape."""
    adhesion_slip_min: float = 0.01
    """Below this slip K_road = rho / slip is not formed (a ratio of two small numbers):
    the estimate is held."""
    mu_filter_tau_s: float = 0.02
    """Low-pass on the mu estimate (the K_road / eq 10 value), both ways."""
    mu_initial: float = 1.4
    """mu_est before the wheels have said anything: the most the family holds, so that
    the driver's demand rules (eq 19 with the demand's deceleration) until they do."""
    mu_max: float = 1.4
    mu_min: float = 0.02
    speed_min_mps: float = 2.0
    """Below this estimated speed mu_est is held (slip of a slow wheel means little)."""
    wheel_speed_min_rad_s: float = 1.0
    """Below this the observer is frozen and the motor's braking fades out (a motor
    braking a wheel at rest turns it backwards)."""
    loaded_radius: bool = True
    """The slip uses each wheel's loaded radius from its eq 14-15 load and the nominal
    tyre stiffness; False: the one rolling radius r of eq 7."""
    accel_filter_tau_s: float = 0.02
    """Low-pass on the deceleration of eq 14-15."""
    speed_pullup_tau_s: float = 0.02
    speed_pullup_rate_mps2: float = 0.5
    speed_rolling_tau_s: float = 0.05
    free_torque_nm: float = 20.0
    """The speed estimate (:func:`controllers.estimators.speed_step`): a wheel with less
    brake plus motor torque than this rolls free..."""
    free_min_s: float = 0.05
    """...and the estimate follows it once it has rolled free this long (its tyre's
    force relaxed and the wheel spun up: the full controller's lower bound)."""


# -------------------------------------------------------------- parameter vector
(Q_KUP, Q_KROLL, Q_UPRATE, Q_TFREE, Q_ALP, Q_MUK, Q_MU0, Q_MUMAX, Q_MUMIN, Q_LAMS,
 Q_LAMMIN, Q_VMIN, Q_WMIN, Q_LOADED, Q_MAP, Q_SHAPE, Q_G, Q_FREEMIN) = range(N_V, N_V + 18)
N_Q = N_V + 18
# scalar state
T_INIT, T_V, T_AF = range(3)
N_T = 3
# per-wheel state rows
(R_WH, R_I, R_FX, R_FZ, R_RR, R_VW, R_LAM, R_KROAD, R_MU, R_SEL, R_TLIM, R_FREE,
 R_RGW) = range(13)
N_R = 13

SIGNAL_LAYOUT = (
    ("mu_est", "1", 4),
    ("t_limit_nm", "N m", 4),
    ("fx_hat_n", "N", 4),  # forward positive like the plant's fx_n: < 0 braking
    ("speed_est_mps", "m/s", 1),
    ("slip_est", "1", 4),
    ("p_cmd_pa", "Pa", 1),
    ("mode", "1", 1),
    ("fz_est_n", "N", 4),
    ("k_road", "1", 4),  # eq 12's slip slope (0 where not formed this period)
    ("surface_id", "1", 4),  # the Figure 11 shape the map used (0..5, SHAPE_NAMES)
    ("accel_est_mps2", "m/s^2", 1),
    ("regen_avail_nm", "N m", 4),
)
_OFF = {}
_i = 0
for _name, _unit, _n in SIGNAL_LAYOUT:
    _OFF[_name] = _i
    _i += _n
(G_MU, G_TLIM, G_FX, G_V, G_SLIP, G_P, G_MODE, G_FZ, G_KROAD, G_SURF, G_A,
 G_RG) = (_OFF[n] for n, _, _ in SIGNAL_LAYOUT)
N_SIG = _i

MODE_IDLE, MODE_DEMAND, MODE_ROAD, MODE_LOW_SPEED = 0.0, 1.0, 2.0, 4.0
"""``mode``: not braking; at the driver's demand (below every wheel's mu_est); at the
estimated road limit (the paper's case); below ``speed_min_mps`` (mu_est held)."""


@numba.njit(cache=True)
def k_road_to_peak(tab, k_road, lam, mapping, shape):  # pragma: no cover - compiled
    """Eq 11-12 through Figure 11: the peak mu of the family's curve through the point
    ``(lam, K_road lam)``, and the index of the shape it belongs to.

    ``mapping`` 0 (``scaled``): shape ``shape`` scaled to any peak, ``mu = X S(lam)``
    with the unit-peak shape ``S``: ``X = K_road lam / S(lam)`` (at small slip
    ``K_road / S'(0)``: a K_road equal to the shape's initial slope times X gives X).
    ``mapping`` 1 (``discrete``): the six curves at their own peaks; the one whose secant
    ``mu_k(lam) / lam`` at this slip is nearest K_road, and its peak."""
    if mapping == 0:
        s = tab[shape, SH_C1] * (1.0 - math.exp(-tab[shape, SH_C2] * lam)) - tab[shape, SH_C3] * lam
        return k_road * lam / s, shape
    best = shape
    err = 1e300
    for k in range(tab.shape[0]):
        s = tab[k, SH_C1] * (1.0 - math.exp(-tab[k, SH_C2] * lam)) - tab[k, SH_C3] * lam
        e = abs(tab[k, SH_PEAK_MU] * s / lam - k_road)
        if e < err:
            err = e
            best = k
    return tab[best, SH_PEAK_MU], best


@numba.njit(cache=True)
def paper_kernel(q, tab, st, ws, w, tm, p_meas, a_meas, demand, regen_limit, motor_cmd,
                 caliper_cmd, sig):  # pragma: no cover - compiled
    """One controller period of the paper's section 3; writes ``motor_cmd`` (rotor N m,
    < 0 brakes), ``caliper_cmd`` (NaN: the booster line) and ``sig``; returns the booster
    pressure command (Pa)."""
    dt = q[V_DT]
    gear = q[V_GEAR]
    m = q[V_M]
    g = q[Q_G]
    L = q[V_L]
    lr = q[V_LR]
    h = q[V_HG]
    r = q[V_R]
    kbf = q[V_KBF]
    kbr = q[V_KBR]
    wmin = q[Q_WMIN]
    # the accelerometer reads the pitch's g sin(theta) on top (estimators.pitch_gain)
    f_aero0 = q[V_AERO] * st[T_V] * st[T_V]
    a = (a_meas - q[V_PITCH] * f_aero0 / m) / (1.0 + q[V_PITCH])
    if st[T_INIT] == 0.0:
        st[T_INIT] = 1.0
        st[T_AF] = a
        vs = 0.0
        for i in range(4):
            vs += w[i] * r
            ws[R_WH, i] = w[i]
            ws[R_I, i] = 0.0
            ws[R_MU, i] = q[Q_MU0]
            ws[R_SEL, i] = q[Q_SHAPE]
        st[T_V] = 0.25 * vs
    af = st[T_AF] + q[Q_ALP] * (a - st[T_AF])
    st[T_AF] = af
    v = st[T_V]
    braking = demand > 0.0
    # ---- eq 14-15: normal loads, a_x = dec / g, F_load = the air drag
    dec = -af
    f_load = q[V_AERO] * v * v
    fzf, fzr = axle_loads(m, g, lr, h, L, dec, f_load)
    for i in range(4):
        fz = 0.5 * (fzf if i < 2 else fzr)
        ws[R_FZ, i] = fz
        rr = r
        if q[Q_LOADED] > 0.0:
            rr = r + (q[V_FZSTAT] - fz) / q[V_KZ]
        ws[R_RR, i] = rr
        ws[R_VW, i] = rr * w[i]
        kb = kbf if i < 2 else kbr
        if kb * p_meas + abs(gear * tm[i]) < q[Q_TFREE]:
            ws[R_FREE, i] += dt
        else:
            ws[R_FREE, i] = 0.0
    # ---- eq 8-9: PI observer of F_x (forward positive, < 0 braking)
    for i in range(4):
        wi = w[i]
        if wi > wmin:
            kb = kbf if i < 2 else kbr
            u = gear * tm[i] - kb * p_meas  # N T_m - T_b, T_b from eq 6
            f_hat, wh, ig = observer_step(wi, u, ws[R_WH, i], ws[R_I, i], q[V_AD00], q[V_AD01],
                                          q[V_AD10], q[V_AD11], q[V_BD00], q[V_BD01],
                                          q[V_BD10], q[V_BD11], q[V_L0])
            ws[R_WH, i] = wh
            ws[R_I, i] = ig
            ws[R_FX, i] = f_hat
        else:
            ws[R_WH, i] = wi
    # ---- vehicle speed and slip
    v = speed_step(v, a, ws[R_VW], ws[R_FREE], q[Q_FREEMIN], dt, q[Q_KUP], q[Q_KROLL],
                   q[Q_UPRATE])
    st[T_V] = v
    vd = v if v > 1.0 else 1.0
    for i in range(4):
        ws[R_LAM, i] = 1.0 - ws[R_VW, i] / vd
    # ---- eq 10-12: mu per wheel; eq 13: T_limit
    low = v < q[Q_VMIN]
    mapping = int(q[Q_MAP])
    for i in range(4):
        lam = ws[R_LAM, i]
        rho = -ws[R_FX, i] / ws[R_FZ, i]  # the braking traction coefficient F_x / F_z
        ws[R_KROAD, i] = 0.0
        if braking and not low and w[i] > wmin and rho > 0.0:
            k = int(ws[R_SEL, i])
            lam_mu = q[Q_LAMS] if q[Q_LAMS] > 0.0 else tab[k, SH_PEAK_SLIP]
            raw = -1.0
            if lam >= lam_mu:
                raw = rho  # sliding region, eq 10
            elif lam >= q[Q_LAMMIN]:
                kr = rho / lam  # adhesion region, eq 11-12
                ws[R_KROAD, i] = kr
                raw, ks = k_road_to_peak(tab, kr, lam, mapping, int(q[Q_SHAPE]))
                ws[R_SEL, i] = ks
            if raw >= 0.0:
                if raw > q[Q_MUMAX]:
                    raw = q[Q_MUMAX]
                elif raw < q[Q_MUMIN]:
                    raw = q[Q_MUMIN]
                ws[R_MU, i] += q[Q_MUK] * (raw - ws[R_MU, i])
        ws[R_TLIM, i] = ws[R_RR, i] * ws[R_MU, i] * ws[R_FZ, i]
    # ---- eq 18-19: the deceleration the driver asks for, as a utilised mu
    mu_dem = (m * demand - f_load) / (m * g) if braking else 0.0
    if mu_dem < 0.0:
        mu_dem = 0.0
    road_limited = False
    mu_car = 0.0
    for i in range(4):
        mu_car += 0.25 * ws[R_MU, i]
        if mu_dem >= ws[R_MU, i]:
            road_limited = True
    # ---- motor envelope at each wheel's speed (regeneration as the BMS allows now)
    tmax = q[V_TMAX]
    pregen = regen_limit if regen_limit < q[V_PREGEN] else q[V_PREGEN]
    if pregen < 0.0:
        pregen = 0.0
    for i in range(4):
        wr = abs(gear * w[i])
        trg = tmax
        if wr > 1e-6 and pregen / wr < trg:
            trg = pregen / wr
        if w[i] < wmin:  # a motor brakes a wheel turning forward, not one at rest
            trg *= w[i] / wmin if w[i] > 0.0 else 0.0
        ws[R_RGW, i] = gear * trg  # wheel side
    # ---- eq 19-22: booster pressure on the ideal curve at the maximum deceleration
    p_cmd = 0.0
    if braking:
        mu_u = mu_car if mu_car < mu_dem else mu_dem
        a_star = mu_u * g + f_load / m  # eq 19 with equality
        fzf_s = (m * g * lr + h * (m * a_star - f_load)) / L  # eq 14 at a_x = a* / g
        f_opt_xf = mu_u * fzf_s  # on the ideal curve (eq 20): front at mu_u F_zf
        t_m_max_f = 0.5 * (ws[R_RGW, 0] + ws[R_RGW, 1])  # one front motor, wheel side
        p_cmd = (f_opt_xf * r / 2.0 - t_m_max_f) / kbf  # eq 21-22 with r / r_eff
        if p_cmd < 0.0:
            p_cmd = 0.0
        elif p_cmd > q[V_PMAX]:
            p_cmd = q[V_PMAX]
    # ---- eq 23: T_m_c = T_limit - T_fb (measured), per wheel
    for i in range(4):
        kb = kbf if i < 2 else kbr
        mu_u = ws[R_MU, i] if ws[R_MU, i] < mu_dem else mu_dem  # the demand's share below
        t_c = ws[R_RR, i] * mu_u * ws[R_FZ, i] - kb * p_meas  # wheel side, braking +
        tq = -t_c / gear
        wr = abs(gear * w[i])
        tdr = tmax
        if wr > 1e-6 and q[V_PDRIVE] / wr < tdr:
            tdr = q[V_PDRIVE] / wr
        lo_m = -ws[R_RGW, i] / gear
        if not braking:
            tq = 0.0
        elif tq > tdr:
            tq = tdr
        elif tq < lo_m:
            tq = lo_m
        motor_cmd[i] = tq
        caliper_cmd[i] = np.nan
    # ---- signals
    if not braking:
        mode = MODE_IDLE
    elif low:
        mode = MODE_LOW_SPEED
    elif road_limited:
        mode = MODE_ROAD
    else:
        mode = MODE_DEMAND
    for i in range(4):
        sig[G_MU + i] = ws[R_MU, i]
        sig[G_TLIM + i] = ws[R_TLIM, i]
        sig[G_FX + i] = ws[R_FX, i]
        sig[G_SLIP + i] = ws[R_LAM, i]
        sig[G_FZ + i] = ws[R_FZ, i]
        sig[G_KROAD + i] = ws[R_KROAD, i]
        sig[G_SURF + i] = ws[R_SEL, i]
        sig[G_RG + i] = ws[R_RGW, i]
    sig[G_V] = v
    sig[G_P] = p_cmd
    sig[G_MODE] = mode
    sig[G_A] = a
    return p_cmd


def paper_pressure_pa(f_opt_xf_n: float, t_m_max_f_nm: float, radius_m: float,
                      front_torque_per_pa: float, max_pressure_pa: float) -> float:
    """Eq 22 re-derived from eq 6 and 21 (as the kernel computes it): each front wheel
    carries half of ``F_fb_xf = F_opt_xf - 2 T_m_max_f / r`` at the rolling radius, and
    its caliper gives ``2 mu_disk A_cyl_f r_eff_f P``, so ``P = (F_opt_xf r / 2 -
    T_m_max_f) / (2 mu_disk A_cyl_f r_eff_f)``, within ``[0, max_pressure_pa]``.
    ``t_m_max_f_nm``: one front motor's regenerative torque at the wheel."""
    p = (f_opt_xf_n * radius_m / 2.0 - t_m_max_f_nm) / front_torque_per_pa
    return min(max(p, 0.0), max_pressure_pa)


class PaperCoopController(Controller):
    """``coop`` with ``variant = "paper"``; see the module docstring. ``name`` stays
    ``coop``; :meth:`options` reports the variant, so the summary records it."""

    name = "coop"
    period_s = 0.002
    signal_layout = SIGNAL_LAYOUT

    @classmethod
    def from_options(cls, options: dict) -> PaperCoopController:
        """``[controller]`` options (``variant`` already taken off): fields of
        :class:`PaperTuning`."""
        return cls(dataclass_options(PaperTuning, options, "controller"))

    def options(self) -> dict:
        return {"variant": "paper", **changed_fields(self.tuning)}

    def __init__(self, tuning: PaperTuning | None = None):
        super().__init__()
        tu = tuning if tuning is not None else PaperTuning()
        if tu.k_road_map not in K_ROAD_MAPS:
            raise InputError(f"controller.k_road_map: must be one of {', '.join(K_ROAD_MAPS)}, "
                             f"got {tu.k_road_map!r}")
        if tu.shape not in SHAPE_NAMES:
            raise InputError(f"controller.shape: must be one of {', '.join(SHAPE_NAMES)}, "
                             f"got {tu.shape!r}")
        for key in ("period_s", "observer_bandwidth_rad_s", "observer_damping",
                    "mu_filter_tau_s", "accel_filter_tau_s", "speed_pullup_tau_s",
                    "speed_rolling_tau_s", "mu_max", "mu_min", "adhesion_slip_min"):
            if not getattr(tu, key) > 0.0:
                raise InputError(f"controller.{key}: must be > 0, got {getattr(tu, key)!r}")
        if not tu.mu_min < tu.mu_max:
            raise InputError(f"controller.mu_min: must be below mu_max ({tu.mu_max:g}), "
                             f"got {tu.mu_min:g}")
        if not tu.mu_min <= tu.mu_initial <= tu.mu_max:
            raise InputError(f"controller.mu_initial: must be within mu_min and mu_max "
                             f"({tu.mu_min:g}-{tu.mu_max:g}), got {tu.mu_initial:g}")
        for key in ("sliding_slip", "speed_min_mps", "wheel_speed_min_rad_s",
                    "free_torque_nm", "speed_pullup_rate_mps2", "free_min_s"):
            if getattr(tu, key) < 0.0:
                raise InputError(f"controller.{key}: must be >= 0, got {getattr(tu, key)!r}")
        self.tuning = tu
        self.period_s = float(tu.period_s)
        self.shapes = shape_table()
        self.q = np.zeros(N_Q)
        self.st = np.zeros(N_T)
        self.ws = np.zeros((N_R, 4))

    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        p, tu = ctx.vehicle, self.tuning
        dt = self.period_s
        q = self.q
        q[:] = 0.0
        self.observer_gains = vehicle_terms(q, p, ctx.rolling_radius_m, dt,
                                            tu.observer_bandwidth_rad_s, tu.observer_damping)
        q[Q_KUP] = 1.0 - math.exp(-dt / tu.speed_pullup_tau_s)
        q[Q_KROLL] = 1.0 - math.exp(-dt / tu.speed_rolling_tau_s)
        q[Q_UPRATE] = tu.speed_pullup_rate_mps2
        q[Q_TFREE] = tu.free_torque_nm
        q[Q_ALP] = 1.0 - math.exp(-dt / tu.accel_filter_tau_s)
        q[Q_MUK] = 1.0 - math.exp(-dt / tu.mu_filter_tau_s)
        q[Q_MU0] = tu.mu_initial
        q[Q_MUMAX] = tu.mu_max
        q[Q_MUMIN] = tu.mu_min
        q[Q_LAMS] = tu.sliding_slip
        q[Q_LAMMIN] = tu.adhesion_slip_min
        q[Q_VMIN] = tu.speed_min_mps
        q[Q_WMIN] = tu.wheel_speed_min_rad_s
        q[Q_LOADED] = 1.0 if tu.loaded_radius else 0.0
        q[Q_MAP] = float(K_ROAD_MAPS.index(tu.k_road_map))
        q[Q_SHAPE] = float(SHAPE_NAMES.index(tu.shape))
        q[Q_G] = GRAVITY_MPS2
        q[Q_FREEMIN] = tu.free_min_s
        self.st[:] = 0.0
        self.ws[:] = 0.0
        self._motor_fallback = MotorFallback(ctx, self.period_s)  # booster_fault (hil)
        self._fallback_nm = np.zeros(4)
        # compile (or load from numba's cache) before the run's clock starts
        paper_kernel(q, self.shapes, self.st.copy(), self.ws.copy(), np.full(4, 10.0),
                     np.zeros(4), 0.0, 0.0, 0.0, 0.0, np.zeros(4), np.zeros(4),
                     np.zeros(self.signals.size))

    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        cmd.booster_pressure_cmd_pa = paper_kernel(
            self.q, self.shapes, self.st, self.ws, sensors.wheel_speed_rad_s,
            sensors.motor_torque_nm, float(sensors.booster_pressure_pa),
            float(sensors.accel_x_mps2), float(sensors.demand_decel_mps2),
            float(sensors.regen_power_limit_w), cmd.motor_torque_cmd_nm,
            cmd.caliper_pressure_pa, self.signals)
        if sensors.booster_fault:  # as the full controller: at least the motor fallback
            fb = self._fallback_nm
            self._motor_fallback.step(t_s, sensors, fb)
            np.minimum(cmd.motor_torque_cmd_nm, fb, out=cmd.motor_torque_cmd_nm)

    @staticmethod
    def surface_names() -> tuple[str, ...]:
        """Names of the ``surface_id`` signal's values (0..5)."""
        return SHAPE_NAMES

