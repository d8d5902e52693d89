"""``coop``: cooperative control of the in-wheel motors and the electric booster brake
(Ko, Song & Kim, section 3), with what a working implementation needs on top.

Per controller period (2 ms), from the car's sensors only:

A. Estimation (paper 3.1, :mod:`controllers.estimators`)
   * normal loads per wheel from eq 14-15 with the measured deceleration (pitch
     compensated accelerometer) and the estimated air drag as F_load;
   * tyre braking force per wheel from the PI observer (eq 8-9), driven by the measured
     motor torque (``N T_m``) and the friction torque of the measured booster pressure
     through eq 6;
   * vehicle speed from the accelerometer and the wheel speeds; slip per wheel with the
     loaded radius of the estimated load;
   * road mu per wheel, eq 10-12: the mu-slip curve of the Figure 11 family (the six
     Burckhardt shapes, each scaled to any peak) through the measured (slip, F_x/F_z)
     points; sliding region (slip beyond the curve's peak): ``mu = F_x_hat / F_z``;
     adhesion region: the peak of the fitted curve (``K_road = F_x_hat/(slip F_z)``
     mapped through the family);
   * torque limit eq 13: ``T_limit = r mu_est F_z`` (wheel side).
B. Booster (paper 3.2): maximum deceleration from mu_est (eq 19), the axle forces on the
   ideal braking curve (eq 20), the friction force the motors cannot make (eq 21) and the
   pressure command (eq 22, re-derived per wheel with the r / r_eff lever, see
   docs/coop.md), never more than any wheel can take with its motor reversing.
C. Motors (paper 3.3): ``T_m_c = T_limit - T_fb`` per wheel (eq 23) with the *measured*
   friction torque, plus a slip feedback trim (PI on the slip error) at the motor's
   bandwidth: the motors are fast (100 rad/s), the booster slow (22.6 rad/s).

Additions beyond the paper (docs/coop.md gives the reasons): the slip PI trim, the
integral part of which the booster takes over; the initial mu probe (the estimator has
nothing to go on before the wheels slip); a reserve of motor torque both ways; a
per-wheel cap on the pressure (the booster line is above the ideal curve for the rear
on high-mu roads); driver demand below the road's limit is met with regenerative braking
first; below 2 m/s the slip, too uncertain, is no longer fed back. Stability (issue 11):
a direct yaw-moment control through the motors' left/right torque difference holds the
gyro's yaw rate to the driver's intent (steering angle, speed, and the braking yaw moment
the driver is given to counter-steer); on a split road the one booster pressure is set
wheel by wheel (the high side's need, the low side's cap); the wheel speeds are referred
to the centre of mass with the yaw rate and steering angle, so a yawing car's wheels do
not read as slip.

The whole step is one compiled kernel working in preallocated arrays: no allocation per
call. The controller never reads simulator truth; tests/controllers/test_coop.py replays recorded
sensor data into a fresh controller outside the simulator to check that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from mjcoop.errors import InputError
from mjcoop.inputs.params import GRAVITY_MPS2
from mjcoop.plant.native import compiled_only, f64_array_1d, f64_array_2d
from mjcoop.sim.controller import (
    Commands,
    Controller,
    ControllerContext,
    MotorFallback,
    Sensors,
    changed_fields,
    dataclass_options,
)
from mjcoop.sim.native_step import (
    K_BOOSTER,
    K_CALIPER,
    K_ERROR,
    K_MOTOR,
    N_COMMANDS,
    N_SENSORS,
    S_ACCEL,
    S_BOOSTER,
    S_DEMAND,
    S_MOTOR,
    S_REGEN,
    S_STEER,
    S_WHEEL,
    S_YAW,
    compile_step,
)

from .coop_paper import PaperCoopController
from .estimators import (
    N_SHAPES,
    N_V,
    SH_PEAK_MU,
    SH_PEAK_SLIP,
    SH_SLIP99,
    SH_SLOPE0,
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
    V_J,
    V_KBF,
    V_KBR,
    V_KZ,
    V_L,
    V_L0,
    V_LF,
    V_LR,
    V_M,
    V_PDRIVE,
    V_PITCH,
    V_PMAX,
    V_PREGEN,
    V_R,
    V_TMAX,
    axle_loads,
    fit_update,
    fitted_peak,
    observer_step,
    select_shape,
    shape_mu,
    shape_table,
    speed_step,
    vehicle_terms,
)
from .radius import (
    PH_RELEASE,
    REF_WHEEL,
    RS_K,
    RS_PHASE,
    radius_params,
    radius_state,
    radius_step_compiled,
)

VARIANTS = ("full", "paper")
"""``[controller] variant``: this module's controller, or the paper's section 3 alone
(controllers/coop_paper.py)."""

ABLATIONS = (
    ("slip PI", ("the slip PI trim through the motors", {"slip_pi": False})),
    ("mu probe", ("the initial mu probe (off: mu_max until a wheel slips)", {"mu_probe": False})),
    ("pressure cap", ("the per-wheel cap on the booster pressure", {"pressure_cap": False})),
    ("regen reserve", ("the motors' torque reserve for the trim", {"regen_reserve": 0.0})),
    ("booster shaping", ("the shaped pressure command through the booster's inverse "
                         "(and the lead it replaces)",
                         {"booster_shaping_rad_s": 0.0, "booster_lead_s": 0.0})),
    ("motor lead", ("the motors' friction cancellation extrapolated by their lag",
                    {"motor_lead": False})),
    ("over-slip hand-over", ("a front wheel's trim handed to the booster beyond "
                             "``overslip``", {"overslip": 1.0})),
    ("dump", ("the line released while a wheel is beyond ``dump_slip``",
              {"dump_slip": 2.0})),
    ("yaw control", ("the direct yaw-moment control", {"dyc": False})),
    ("radius estimate", ("the rolling-radius drift estimate", {"radius_release_fraction": 0.0})),
)
"""The additions to the paper's section 3 that ``mjcoop table --ablation`` switches off one
at a time (name, (what, options)); all of them together is the last row there. An
over-slip of 1.0 is a locked wheel's (the rule all but never acts: only on a wheel turning
backwards), a dump slip of 2.0 one no wheel reaches."""


@dataclass(frozen=True)
class CoopTuning:
    """Tuning of the cooperative controller: every number that is ours, not the car's
    (docs/coop.md: how each was chosen)."""

    observer_bandwidth_rad_s: float = 100.0
    """omega_o of the PI force observer (eq 8): fast against the 100 rad/s motor, well
    below the 500 Hz Nyquist rate of the 2 ms period (omega_o dt = 0.2)."""
    observer_damping: float = 0.8
    speed_pullup_tau_s: float = 0.02
    """How fast the speed estimate is pulled up to a wheel turning faster than it."""
    speed_pullup_rate_mps2: float = 0.5
    """...but by at most this much faster than the accelerometer says (a wheel springing
    ahead of the car for a moment must not drag the estimate up)."""
    speed_rolling_tau_s: float = 0.05
    """How fast it follows the mean speed of the wheels that roll free (no torque)."""
    free_torque_nm: float = 20.0
    free_torque_fraction: float = 0.2
    """A wheel with less brake plus motor torque than ``free_torque_nm`` and than this
    fraction of its T_limit counts as rolling free (on ice 20 N m still slips a wheel)..."""
    free_accel_mps2: float = 1.0
    """...once its circumferential acceleration is within this of the car's (a wheel
    spinning back up from a slip is not free yet)."""
    accel_filter_tau_s: float = 0.02
    """Low-pass on the deceleration used for the load transfer of eq 14-15."""
    mu_probe: bool = True
    """The initial mu probe (an addition): before a wheel has slipped its mu is assumed
    to rise from ``mu_initial`` at ``probe_rate_per_s``. False: it is assumed to be
    ``mu_max`` until the wheels' slip says otherwise (the booster builds to the ideal
    curve's pressure at once, as the paper's eq 19-22 with nothing measured yet)."""
    mu_initial: float = 0.2
    """mu assumed when braking starts, before any wheel has slipped: about snow's peak
    (0.19), which the motors and a few bar of line pressure hold at 100 km/h. 0.15 until
    issue 12's stopping distance (dry asphalt's 100-0 km/h stop: 0.2 is 0.5 % shorter)."""
    probe_rate_per_s: float = 8.0
    """Rise of the assumed mu while a wheel has not yet shown slip (0.15 to 1.15 in 0.17 s)."""
    mu_rise_rate_per_s: float = 16.0
    """Slew limit of mu_est upward (a wheel whose curve is measured); downward it follows
    within ``mu_fall_tau_s``. 8 /s until issue 12: from 0.65 at the first slip to dry
    asphalt's 1.1 took 0.06 s, with 2.2 m/s^2 of the deceleration missing for it."""
    mu_fall_tau_s: float = 0.05
    mu_max: float = 1.4
    mu_min: float = 0.02
    slip_target_default: float = 0.08
    """Slip target while the curve is not identified yet (>= 95 % of the peak on every
    surface of Figure 11 except dry cobblestone)."""
    slip_target_min: float = 0.10
    """Slip target: the rising-side slip at 99 % of the identified curve's peak, but not
    below this (every Figure 11 curve but the asphalt/cobblestone ones is flat there)."""
    slip_target_max: float = 0.35
    slip_learned: float = 0.01
    """A wheel's curve counts as measured once its slip has passed this (0.015 until
    issue 12: snow's curve is at 77 % of its peak there, and the probe, still rising, had
    overshot it by then; at 0.01 snow's largest slip stays 0.16 with the faster rise
    above)."""
    id_forget_tau_s: float = 1.0
    """Memory of the curve fit (exponential forgetting)."""
    id_hysteresis: float = 0.7
    """A new curve shape must fit with less than this fraction of the current residual."""
    id_admit: float = 0.25
    """A curve shape may be chosen once the slip has reached this fraction of the shape's
    99 % slip (before that, the data cannot tell it apart)."""
    id_slip_min: float = 0.004
    id_speed_min_mps: float = 3.0
    slip_pi: bool = True
    """The slip PI trim through the motors (an addition: the paper's eq 23 has none);
    False: the motors make ``T_limit`` less the measured friction, nothing more."""
    slip_bandwidth_rad_s: float = 30.0
    """Crossover of the slip loop through the motors (phase margin ~45 deg with the
    motor's 10 ms lag and 10 ms delay); gain scheduled with speed."""
    slip_integral_rad_s: float = 6.0
    """Integral corner of the slip PI (Ki = Kp * this)."""
    slip_trim_add_max: float = 0.3
    """The slip integrator may add at most this much mu (times r F_z) beyond T_limit."""
    regen_reserve: float = 0.15
    """Fraction of the motors' torque envelope kept free for the slip trim, each way."""
    booster_lead_s: float = 0.03
    """Lead time on the pressure target, used only with ``booster_shaping_rad_s = 0``:
    the booster lags a ramp by 2 zeta / w_n (0.062 s for 22.6 rad/s, zeta 0.8). 0
    switches the lead off."""
    booster_lead_filter_s: float = 0.01
    """Low-pass on the target's rate of change used by the lead."""
    booster_shaping_rad_s: float = 90.0
    """In place of the lead: the pressure target passes a critically damped second-order
    reference at this frequency with its slope limited to ``booster_shaping_rate_pa_s``,
    and the command is the calibrated booster's second order inverted on that reference,
    ``r + (2 zeta / w_n) dr/dt + (1 / w_n^2) d2r/dt2`` (its dead time is not inverted).
    The line pressure then follows the target within about 2 / this (22 ms) instead of
    the booster's 2 zeta / w_n (62 ms), the first bars included, which a lead on the
    target's slope does not advance (a booster at rest answers with zero slope). Issue
    12: the 100-0 km/h dry stop 1.2 % shorter; 120 rad/s was shorter still but took
    mu = 0.5's largest slip past the paper's 15 %. 0: the lead instead."""
    booster_shaping_rate_pa_s: float = 9.0e7
    """Slope limit of that reference, 900 bar/s: below the booster's own 1000 bar/s, so
    the inverse never asks for a slope the booster cannot give."""
    motor_lead: bool = True
    """The motors cancel the friction of the line pressure extrapolated by their own
    delay plus time constant (the calibration's), not the present one. False: eq 23 as
    written."""
    pressure_rate_filter_s: float = 0.01
    """Low-pass on the measured pressure's rate of change used by ``motor_lead``."""
    pressure_cap: bool = True
    """The per-wheel cap on the pressure (an addition): no wheel's friction torque beyond
    its target plus what its motor can take back. False: the pressure is the largest
    need (eq 21-22), whatever that leaves the other wheels (the dump below stays)."""
    overslip: float = 0.2
    """A wheel slipping beyond this (and twice its target) hands its slip trim to the
    booster: its motor alone, reversed to the limit, cannot take the friction back..."""
    overslip_rear: float = 1.0
    """...for a rear wheel, beyond this instead (1: never; ``dump_slip`` still guards it
    against a lock): the one line pressure it would release costs each front
    kb_f / kb_r = 2.5 times the brake torque it gives back to the rear, and the rear it
    happens to is the one the pitch overshoot has unloaded for ~0.2 s after brake
    application (dry asphalt: 536 N of a steady 1270 N) on the flat part of a high-mu
    curve, where sliding at 0.3-0.6 slip still gives 83-95 % of the peak (issue 12: the
    hand-over dipped the car from 1.14 to 0.54 g, 1.3 m of the 100-0 km/h stop)."""
    dump_slip: float = 0.6
    """A wheel slipping beyond this caps the booster pressure at 0 until it spins up (its
    observer stands still below ``wheel_speed_min_rad_s``; on a road that turned
    slippery the line pressure of the dry road otherwise holds it locked ~80 ms)."""
    low_speed_mps: float = 2.0
    """Below this estimated speed the slip is not fed back and mu_est is held."""
    wheel_speed_min_rad_s: float = 1.0
    """Below this the friction torque is indeterminate (a held wheel): observer frozen."""
    dyc: bool = True
    """Direct yaw-moment control: the motors' left/right torque difference holds the
    measured yaw rate to the driver's intent (docs/coop.md section 12). False switches it
    off (the wheel speeds are still referred to the centre of mass with the yaw rate)."""
    yaw_ref_extra_understeer_rad_per_mps2: float = 0.0
    """Added to the nominal car's understeer gradient in the reference yaw rate
    ``v delta / (L + K v^2)`` (this car, with equal cornering stiffness per load front and
    rear, is neutral: K = 0). A more understeering reference than the car takes turn
    away from the driver: 2 deg/g (0.0036) halved the yaw of examples/brake_in_turn.toml."""
    yaw_ref_mu_fraction: float = 0.85
    """The reference is saturated at ``this * mu_car g / v`` (the yaw rate a steady turn
    at that lateral acceleration has)."""
    yaw_bandwidth_rad_s: float = 8.0
    """Crossover of the yaw-rate loop: K_p = I_z * this, the car's yaw as an integrator
    of the yaw moment (phase margin with the motor's 10 ms lag and 10 ms delay ~ 60 deg)."""
    split_mu_ratio: float = 0.7
    """Sides whose mu estimates differ by more than this ratio are on a split road: the
    booster pressure is then capped by every wheel's own limit (the low side's), not the
    car's mean mu, so the low side does not overslip and hand its trim to the booster."""
    dyc_rear_first: bool = True
    """The yaw control takes braking off the rear wheel of a side first (as a rear
    select-low); False: the front wheel first."""
    dyc_release_s: float = 0.15
    """The yaw control (and the radius estimate's reference wheel) takes a wheel's
    braking off over at least this long (0: at once): a few periods of the wheel against
    its tyre's carcass at low speed (~55 ms at 8 m/s). On examples/split_mu.toml the
    wheel ran past its car by 1.29 % at 0.1 s, 0.89 % at 0.15 s."""
    yaw_moment_max_nm: float = 6000.0
    """Bound of the yaw-moment demand."""
    yaw_moment_allowed_nm: float = 3500.0
    """Yaw moment of the braking forces (left/right difference, from the force observers)
    the reference lets through: the linear model's yaw rate for it is part of the
    reference, so the yaw control does not take it away and the driver counter-steers it
    (on split mu that difference is the deceleration beyond select-low)."""
    yaw_moment_allowed_rate_nm_s: float = 3500.0
    """...built up at this rate from the start of braking (the driver's time to react, as
    the yaw-moment build-up delay of an ABS)."""
    yaw_moment_split_only: bool = True
    """The braking targets' left/right moment is let into the reference (and fed
    forward beyond the allowance) only on a split road (``split_mu_ratio``). On a
    uniform road that difference is the scatter of the per-wheel mu estimates: with the
    README's sensor noise it swung the reference by +-2.7 deg/s and the yaw control took
    a rear wheel's braking off for 0.1-0.6 s at a time; with a tyre 3 % smaller that held
    wheel's estimate (its slip read high) fell, its target with it, the reference swung
    further and the control took the braking off the whole side (dry asphalt: the front
    left from 0.10 to 0.025 slip for 0.25 s). Until issue 12: False (always)."""
    yaw_guard_start_deg: float = 3.0
    """Heading change since brake start (the gyro integrated) toward the braking moment
    at which the allowance starts to shrink..."""
    yaw_guard_end_deg: float = 8.0
    """...and at which it is gone: a driver who does not counter-steer is not given a
    moment that keeps turning the car."""
    yaw_ref_cornering_fraction: float = 0.5
    """Cornering stiffness of the braked tyres in the reference, as a fraction of the
    free-rolling one (nominal stiffness per load times the estimated axle load)."""
    radius_release_fraction: float = 0.45
    """Rolling-radius drift estimate (:mod:`controllers.radius`): on a sign of drift the
    reference wheel rolls free once the speed has fallen by this fraction; 0 switches the
    estimate off."""
    radius_reapply_s: float = 0.1
    """After its measurement the reference wheel's braking is given back over this long
    (0: at once, as until issue 12's ninth session): the step back to the full target on
    a wheel at its car's speed overshot it to 0.25 slip (pad mu -25 %, mu = 0.5; 0.22-0.24
    over ten noise seeds now). Over ``dyc_release_s`` (0.15 s) the tyre 3 % smaller on dry
    asphalt lost 0.4 % more (0.900 against 0.904 over the seeds)."""
    radius_watch_fraction: float = 0.35
    """The sign of drift (:mod:`controllers.radius`, ``watch_fraction``) is looked for
    once the speed has fallen by this fraction: the largest mean mu estimate is taken
    from there on. 0.3 until issue 12: with the faster brake application the rear
    wheels' recovery from their first slip (mu_est at 1.4 for ~0.1 s) then still fell
    inside the watch on the nominal dry car, whose estimate settled 8 % lower after it:
    a false release, 0.940 -> 0.923."""
    radius_max_slip: float = 0.01
    """A radius measurement whose reference wheel still slips more than this is discarded
    (:func:`controllers.radius.radius_params`' ``lam_max``, 0.03 there). The wheel is let
    go over ``dyc_release_s`` and measured the settle time *after* that (``ramp_s``);
    at 3 % a wheel still braked was read (pad mu -25 %, mu = 0.5: k 1.017, the speed
    estimate then ran 25 % high at 2 m/s, the slip trim took all braking off and the car
    rolled on for 115 s). Until issue 12 the settle time (0.06 s) ran from the release's
    start, while the wheel still braked: the reading was discarded (slip 0.023) or taken
    through the force observer's error (-0.054 slip on dry asphalt, k 0.942 for the
    true 0.969), and only a wheel the yaw control had already let go gave a clean one."""


# -------------------------------------------------------------- parameter vector
(P_FR, P_SIGMA, P_KUP, P_KROLL, P_ALP, P_MU0, P_PROBE, P_MUUP, P_MUDOWN, P_MUMAX,
 P_MUMIN, P_LAMDEF, P_LAMMIN, P_LAMMAX, P_LAMLEARN, P_FORGET, P_HYST, P_IDLAM, P_IDV,
 P_SLIPBW, P_SLIPKI, P_TRIMADD, P_RESERVE, P_VLOW, P_WMIN, P_ADMIT, P_LEAD, P_LEADLP,
 P_OVERSLIP, P_G, P_VUPRATE, P_TFREE, P_FREEFRAC, P_FREEACC, P_WACCLP, P_DYC, P_TRACK,
 P_KUS, P_YMU, P_YKP, P_YMAX, P_YALLOW, P_YRATE, P_CSTAR, P_SPLIT, P_REARFIRST, P_PSI0,
 P_PSI1, P_DUMPSLIP, P_OVERREAR, P_TMOT, P_DPMLP, P_DYCREL, P_SLIPPI, P_CAPON, P_SHW,
 P_SHR, P_BZW, P_BIW2, P_YSPLIT, P_REAPPLY) = range(N_V, N_V + 61)
N_P = N_V + 61

# -------------------------------------------------------------- scalar state
(S_INIT, S_V, S_AF, S_PROBE, S_BRAKING, S_A, S_PT, S_DPT, S_MZ, S_RREF, S_TBRK, S_PSI, S_PM,
 S_DPM, S_AYR, S_AYD, S_RF, S_DRF) = range(18)
N_S = 18
AY_TAU_S = 0.5
"""Low-pass of the two lateral accelerations of a steered turn (gyro, steering): a steady
turn passes, a driver's corrections against a yaw disturbance average out."""

# -------------------------------------------------------------- per-wheel state rows
(W_WH, W_I, W_FX, W_RHO, W_LAM, W_LAMF, W_MU, W_PINT, W_SEL, W_LEARN, W_FZ, W_RR, W_VW,
 W_IDC, W_TLIM, W_TDES, W_TRIM, W_LAMT, W_RGW, W_SAT, W_LMAX, W_VALID, W_FREET, W_WACC,
 W_DYC, W_TTGT, W_DYCP, W_TPREV, W_BN, W_REAPPLY) = range(30)
N_W = 30

N_BUF = 2048
"""Fit points kept per wheel for the re-expression at a radius re-anchor (4.1 s at the
2 ms period: older points weigh under 2 % at ``id_forget_tau_s`` = 1 s)."""
B_LAM, B_RHO, B_WT, B_V = range(4)
N_B = 4
"""Columns of a stored fit point: (filtered) slip, rho, weight, the speed estimate then."""

SIGNAL_LAYOUT = (
    ("mu_est", "1", 4),
    ("t_limit_nm", "N m", 4),
    ("fx_hat_n", "N", 4),  # forward positive like the plant's fx_n: < 0 braking
    ("speed_est_mps", "m/s", 1),
    ("slip_est", "1", 4),
    ("p_cmd_pa", "Pa", 1),
    ("mode", "1", 1),
    ("fz_est_n", "N", 4),
    ("slip_target", "1", 4),
    ("t_target_nm", "N m", 4),
    ("slip_trim_nm", "N m", 4),
    ("surface_id", "1", 4),
    ("accel_est_mps2", "m/s^2", 1),
    ("regen_avail_nm", "N m", 4),
    ("yaw_rate_ref_rad_s", "rad/s", 1),
    ("yaw_moment_cmd_nm", "N m", 1),
    ("dyc_reduction_nm", "N m", 4),  # braking the yaw control takes off (< 0: adds)
    ("radius_scale", "1", 1),  # estimated r_true / r_calibration (controllers/radius.py)
)
_OFF = {}
_i = 0
for _name, _unit, _n in SIGNAL_LAYOUT:
    _OFF[_name] = _i
    _i += _n
G_MU, G_TLIM, G_FX, G_V, G_SLIP, G_P, G_MODE, G_FZ, G_LAMT, G_TDES, G_TRIM, G_SURF, G_A, \
    G_RG, G_RREF, G_MZ, G_DYC, G_RK = (_OFF[n] for n, _, _ in SIGNAL_LAYOUT)
N_SIG = _i

SHAPE_DEFAULT = float(SHAPE_NAMES.index("wet_asphalt"))

MODE_IDLE, MODE_DEMAND, MODE_ROAD, MODE_PROBE, MODE_LOW_SPEED = 0.0, 1.0, 2.0, 3.0, 4.0
"""``mode`` signal: not braking; braking to the driver's demand (below the road's
limit); braking at the estimated road limit (the paper's case); still probing the road
(some wheel has not slipped yet); below ``low_speed_mps`` (slip no longer fed back)."""


@compiled_only
def _ideal_axle_decel(mu_f, mu_r, m, g, L, lf, lr, h, f_aero):  # pragma: no cover
    """Deceleration (m/s^2) with every front tyre at mu_f and every rear one at mu_r,
    eq 14-15 load transfer and road load f_aero (eq 18-19; equal mus: a = mu g + F/m)."""
    num = (mu_f * (m * g * lr - h * f_aero) + mu_r * (m * g * lf + h * f_aero)) / L + f_aero
    return num / (m * (1.0 - (mu_f - mu_r) * h / L))


@numba.njit(cache=True, inline="always")
def _split(wst, ratio):  # pragma: no cover - compiled
    """The sides' load-weighted mu estimates apart by more than ``ratio``: a split road."""
    ml = ((wst[W_MU, 0] * wst[W_FZ, 0] + wst[W_MU, 2] * wst[W_FZ, 2])
          / (wst[W_FZ, 0] + wst[W_FZ, 2]))
    mr = ((wst[W_MU, 1] * wst[W_FZ, 1] + wst[W_MU, 3] * wst[W_FZ, 3])
          / (wst[W_FZ, 1] + wst[W_FZ, 3]))
    return ml < ratio * mr or mr < ratio * ml


@compiled_only
def _reexpress_fit(i, tab, buf, wst, ida, idb, forget, dv, ratio):  # pragma: no cover
    """The rolling radius was re-anchored (scale ``ratio = k_new / k_old`` on every
    wheel speed, ``dv`` added to the speed estimate): wheel ``i``'s points of this stop
    are re-expressed as the new radius reads them and its curve fit is made again from
    them alone (points of earlier stops, with the old radius, are dropped).

    Before the re-anchor the speed estimate was off by a fixed offset (it integrates the
    accelerometer, in true units, from a start the old radius read), so at a point's
    time the speed was ``v + dv``, and its wheel's speed ``ratio`` times what was read:
    ``1 - lam' = (1 - lam) ratio v / (v + dv)``."""
    n = int(wst[W_BN, i])
    if n == 0:
        return
    m = n if n < N_BUF else N_BUF
    for k in range(tab.shape[0]):
        ida[i, k] = 0.0
        idb[i, k] = 0.0
    wst[W_IDC, i] = 0.0
    lmax = 0.0
    for q in range(n - m, n):
        r = i * N_BUF + q % N_BUF
        vs = buf[r, B_V]
        vn = vs + dv
        if vn < 0.1:
            continue
        lam = 1.0 - (1.0 - buf[r, B_LAM]) * ratio * vs / vn
        buf[r, B_LAM] = lam
        buf[r, B_V] = vn
        if lam > 0.0 and lam < 0.6:
            fit_update(i, tab, lam, buf[r, B_RHO], buf[r, B_WT], forget, ida, idb, wst[W_IDC])
            if lam > lmax:
                lmax = lam
    wst[W_LMAX, i] = lmax


@numba.njit(cache=True)
def coop_kernel(prm, tab, st, wst, ida, idb, w, tm, p_meas, a_meas, demand, yaw_rate, steer,
                regen_limit, motor_cmd, caliper_cmd, sig, rprm, rad,
                buf):  # pragma: no cover - compiled
    """One controller period; writes ``motor_cmd`` (rotor N m), ``caliper_cmd`` (NaN:
    the booster line) and ``sig``; returns the booster pressure command (Pa).
    ``regen_limit``: the battery's regenerative power limit per motor now (W, the BMS's
    signal), below the calibrated motor's own limit when the battery takes less.
    ``buf``: this stop's fit points per wheel (``N_BUF`` rows a wheel, columns ``B_*``)."""
    dt = prm[V_DT]
    gear = prm[V_GEAR]
    m = prm[V_M]
    g = prm[P_G]
    L = prm[V_L]
    lf = prm[V_LF]
    lr = prm[V_LR]
    h = prm[V_HG]
    kbf = prm[V_KBF]
    kbr = prm[V_KBR]
    wmin = prm[P_WMIN]
    # ---- accelerometer: the chassis pitches nose down under the tyres' braking force
    # (not under the air drag, which acts at the centre of mass) and the sensor then
    # reads g sin(pitch) on top: a_meas = a - g k_p (-a - F_aero / m), so
    # a = (a_meas - g k_p F_aero / m) / (1 + g k_p)
    f_aero0 = prm[V_AERO] * st[S_V] * st[S_V]
    a = (a_meas - prm[V_PITCH] * f_aero0 / prm[V_M]) / (1.0 + prm[V_PITCH])
    if st[S_INIT] == 0.0:
        st[S_INIT] = 1.0
        st[S_AF] = a
        st[S_PM] = p_meas
        vs = 0.0
        for i in range(4):
            vs += w[i] * prm[V_R]
            wst[W_WH, i] = w[i]
            wst[W_I, i] = 0.0
            wst[W_MU, i] = prm[P_MU0]
            wst[W_SEL, i] = SHAPE_DEFAULT  # wet asphalt: the shape of the scaled family
            wst[W_VW, i] = w[i] * prm[V_R]
            wst[W_WACC, i] = a
        st[S_V] = 0.25 * vs
    st[S_A] = a
    af = st[S_AF] + prm[P_ALP] * (a - st[S_AF])
    st[S_AF] = af
    v = st[S_V]
    braking = demand > 0.0
    # a wheel rolls at the speed of its own point of the car: referred to the centre of
    # mass with the yaw rate (v_i = (v_x - r y_i) cos d + r x_i sin d, side slip
    # velocity neglected), a yawing car's wheels do not read as slip (+-1.7 % left/right
    # at 0.3 rad/s and 50 km/h, which cut the estimates of a dry side by half)
    half_track = 0.5 * prm[P_TRACK]
    cos_d = math.cos(steer)
    if cos_d < 0.5:
        cos_d = 0.5
    yaw_x_front = yaw_rate * lf * math.sin(steer)
    # ---- normal loads, eq 14-15 (a_x in g = dec / g), road load = air drag
    dec = -af
    f_aero = prm[V_AERO] * v * v
    fzf, fzr = axle_loads(m, g, lr, h, L, dec, f_aero)
    for i in range(4):
        fz = 0.5 * (fzf if i < 2 else fzr)
        wst[W_FZ, i] = fz
        rr = (prm[V_R] + (prm[V_FZSTAT] - fz) / prm[V_KZ]) * rad[RS_K]  # k: drift estimate
        wst[W_RR, i] = rr
        vw_new = rr * w[i]
        if i < 2:
            vw_new = (vw_new - yaw_x_front) / cos_d
        vw_new += yaw_rate * (half_track if i % 2 == 0 else -half_track)
        wst[W_WACC, i] += prm[P_WACCLP] * ((vw_new - wst[W_VW, i]) / dt - wst[W_WACC, i])
        wst[W_VW, i] = vw_new
        # a wheel with (almost) no brake or motor torque, little against what the road
        # takes (T_limit of the last period), that is not spinning up (its acceleration
        # is the car's) rolls freely: how long so far
        kb = kbf if i < 2 else kbr
        tq = kb * p_meas + abs(gear * tm[i])
        if (tq < prm[P_TFREE] and tq < prm[P_FREEFRAC] * wst[W_TLIM, i]
                and abs(wst[W_WACC, i] - a) < prm[P_FREEACC]):
            wst[W_FREET, i] += dt
        else:
            wst[W_FREET, i] = 0.0
    # ---- PI observer of the braking force, eq 8-9
    for i in range(4):
        wi = w[i]
        if wi > wmin:
            kb = kbf if i < 2 else kbr
            u = gear * tm[i] - kb * p_meas
            f_hat, wh, ig = observer_step(wi, u, wst[W_WH, i], wst[W_I, i], prm[V_AD00],
                                          prm[V_AD01], prm[V_AD10], prm[V_AD11], prm[V_BD00],
                                          prm[V_BD01], prm[V_BD10], prm[V_BD11], prm[V_L0])
            wst[W_WH, i] = wh
            wst[W_I, i] = ig
            wst[W_FX, i] = f_hat * prm[V_R] / wst[W_RR, i]
        else:
            wst[W_WH, i] = wi
        # braking traction coefficient rho = -F_x / F_z. The observer lumps the rolling
        # resistance moment f_r F_z r (it opposes rotation like a brake) into F_hat as
        # +f_r F_z; the tyre's own force is F_hat - f_r F_z.
        wst[W_RHO, i] = -wst[W_FX, i] / wst[W_FZ, i] + prm[P_FR]
    # ---- vehicle speed and slip
    # free long enough for its slip to have relaxed (tyre sigma / v) and spun up
    free_min = 4.0 * prm[P_SIGMA] / (v if v > 0.5 else 0.5)
    if free_min < 0.05:
        free_min = 0.05
    v = speed_step(v, a, wst[W_VW], wst[W_FREET], free_min, dt, prm[P_KUP], prm[P_KROLL],
                   prm[P_VUPRATE])
    # rolling-radius drift (controllers/radius.py): may roll the reference wheel free
    kr = int(wst[W_SEL, REF_WHEEL])
    lam_ref = wst[W_RHO, REF_WHEEL] / (wst[W_MU, REF_WHEEL] * tab[kr, SH_SLOPE0] / tab[kr, SH_PEAK_MU])
    if lam_ref < 0.0:
        # the reference wheel's motor cancels its friction and never drives it: what
        # force is left brakes it, so its slip is >= 0, and a negative estimate (-0.054 on
        # dry asphalt, the force observer's error on a wheel whose true slip was within
        # +-0.5 %) would scale its speed down by 5 % and the radius with it
        lam_ref = 0.0
    k_old = rad[RS_K]
    v_old = v
    v = radius_step_compiled(rprm, rad, braking, v, a, wst[W_VW], lam_ref,
                    kbr * p_meas, gear, w[REF_WHEEL], prm[V_TMAX], prm[V_PDRIVE],
                    0.25 * (wst[W_MU, 0] + wst[W_MU, 1] + wst[W_MU, 2] + wst[W_MU, 3]))
    if rad[RS_K] != k_old:
        # re-anchored: the curve fit was made of slips the old radius read (a tyre 3 %
        # smaller: ~5 % high by then), which fit a flatter curve than the road's once
        # the slips are read right (dry asphalt's wheels then ran to 0.75-0.99 slip)
        ratio = rad[RS_K] / k_old
        for i in range(4):
            _reexpress_fit(i, tab, buf, wst, ida, idb, prm[P_FORGET], v - v_old, ratio)
            wst[W_VW, i] *= ratio
            wst[W_LAMF, i] = 1.0 - (1.0 - wst[W_LAMF, i]) * ratio * v_old / (v if v > 0.1 else 0.1)
    rel_w = REF_WHEEL if rad[RS_PHASE] == PH_RELEASE else -1
    st[S_V] = v
    vd = v if v > 1.0 else 1.0
    vr = v if v > 0.5 else 0.5
    alpha = 1.0 - math.exp(-dt * vr / prm[P_SIGMA])  # tyre relaxation sigma / v
    for i in range(4):
        lam = 1.0 - wst[W_VW, i] / vd
        wst[W_LAM, i] = lam
        wst[W_LAMF, i] += alpha * (lam - wst[W_LAMF, i])
    # ---- braking phase bookkeeping
    if braking and st[S_BRAKING] == 0.0:
        st[S_BRAKING] = 1.0
        st[S_PROBE] = prm[P_MU0]
        for i in range(4):
            wst[W_LEARN, i] = 0.0
            wst[W_PINT, i] = 0.0
            wst[W_LMAX, i] = 0.0
            wst[W_BN, i] = 0.0
            if wst[W_MU, i] > prm[P_MU0]:
                wst[W_MU, i] = prm[P_MU0]
        st[S_TBRK] = 0.0
        st[S_PSI] = 0.0
    elif not braking:
        st[S_BRAKING] = 0.0
    if braking:
        st[S_TBRK] += dt
        st[S_PSI] += yaw_rate * dt
    low = v < prm[P_VLOW]
    probing = False
    if braking and not low:
        st[S_PROBE] += prm[P_PROBE] * dt
        if st[S_PROBE] > prm[P_MUMAX]:
            st[S_PROBE] = prm[P_MUMAX]
    # ---- mu estimation, eq 10-12, and torque limit eq 13
    forget = prm[P_FORGET]
    # a wheel that has not slipped yet takes the mean estimate of those that have (same
    # road, most likely), or the probe while none has
    n_learned = 0.0
    mu_learned = 0.0
    for i in range(4):
        if wst[W_LEARN, i] > 0.0:
            n_learned += 1.0
            mu_learned += wst[W_MU, i]
    mu_unlearned = mu_learned / n_learned if n_learned > 0.0 else st[S_PROBE]
    # the lateral acceleration of a turn the driver steers: the gyro's r v and the
    # steering's v^2 delta / L, both low-passed over AY_TAU_S, agreeing in sign (the
    # smaller of the two). On a split road the driver steers against the yaw, mostly,
    # and the low side carries little of any cornering force: where the sides' last
    # estimates are apart by the split ratio, none is credited
    k_ay = dt / AY_TAU_S
    st[S_AYR] += k_ay * (yaw_rate * v - st[S_AYR])
    st[S_AYD] += k_ay * (v * v * steer / L - st[S_AYD])
    ay_r = st[S_AYR]
    ay_d = st[S_AYD]
    ay_g = 0.0
    if ay_r * ay_d > 0.0 and not _split(wst, prm[P_SPLIT]):
        ay_g = (ay_r if abs(ay_r) < abs(ay_d) else ay_d) / g
    for i in range(4):
        lamf = wst[W_LAMF, i]
        rho = wst[W_RHO, i]
        valid = (braking and v > prm[P_IDV] and w[i] > wmin and lamf > prm[P_IDLAM]
                 and lamf < 0.6 and rho > 0.01 and i != rel_w)
        wst[W_VALID, i] = 1.0 if valid else 0.0
        if valid:
            fzk = 1e-3 * wst[W_FZ, i]
            fit_update(i, tab, lamf, rho, fzk * fzk, forget, ida, idb, wst[W_IDC])
            r = i * N_BUF + int(wst[W_BN, i]) % N_BUF
            buf[r, B_LAM] = lamf
            buf[r, B_RHO] = rho
            buf[r, B_WT] = fzk * fzk
            buf[r, B_V] = v
            wst[W_BN, i] += 1.0
            if lamf > wst[W_LMAX, i]:
                wst[W_LMAX, i] = lamf
    for side in range(2):
        i = side
        j = side + 2
        lm = wst[W_LMAX, i] if wst[W_LMAX, i] > wst[W_LMAX, j] else wst[W_LMAX, j]
        k = select_shape(i, j, tab, ida, idb, wst[W_IDC], int(wst[W_SEL, i]), lm,
                         prm[P_ADMIT], prm[P_HYST])
        wst[W_SEL, i] = k
        wst[W_SEL, j] = k
    for i in range(4):
        lamf = wst[W_LAMF, i]
        rho = wst[W_RHO, i]
        valid = wst[W_VALID, i] > 0.0
        k = int(wst[W_SEL, i])
        x = fitted_peak(i, k, ida, idb)
        if valid and lamf >= prm[P_LAMLEARN]:
            wst[W_LEARN, i] = 1.0
        if wst[W_LEARN, i] > 0.0:
            if lamf >= tab[k, SH_PEAK_SLIP]:
                mu_raw = rho  # sliding region, eq 10
            elif lamf >= prm[P_LAMLEARN]:
                # adhesion region, eq 11-12: K_road = rho / slip at the current point,
                # mapped to a peak through the identified Figure 11 curve:
                # X = K_road slip / S_k(slip)
                mu_raw = rho / shape_mu(tab, k, lamf)
            else:
                # too little slip for the secant to mean much: the fitted curve's peak
                mu_raw = x
            lt = tab[k, SH_SLIP99]
            if lt < prm[P_LAMMIN]:
                lt = prm[P_LAMMIN]
            if lt > prm[P_LAMMAX]:
                lt = prm[P_LAMMAX]
        else:
            mu_raw = mu_unlearned
            lt = prm[P_LAMDEF]
            probing = True
        if wst[W_LEARN, i] > 0.0:
            # in a turn the tyre also carries its share of the cornering force, about
            # a_y / g of its load: the road's mu bounds the two together (friction
            # ellipse), where the longitudinal curve alone reads low
            mu_raw = math.sqrt(mu_raw * mu_raw + ay_g * ay_g)
        if mu_raw > prm[P_MUMAX]:
            mu_raw = prm[P_MUMAX]
        elif mu_raw < prm[P_MUMIN]:
            mu_raw = prm[P_MUMIN]
        wst[W_LAMT, i] = lt
        informative = (w[i] > wmin and lamf > prm[P_IDLAM] and rho > 0.01) \
            or wst[W_LEARN, i] == 0.0
        if braking and not low and informative and i != rel_w:
            mu = wst[W_MU, i]
            if mu_raw > mu:
                up = mu + prm[P_MUUP] * dt
                mu = mu_raw if mu_raw < up else up
            else:
                mu += prm[P_MUDOWN] * (mu_raw - mu)
            wst[W_MU, i] = mu
        wst[W_TLIM, i] = wst[W_RR, i] * wst[W_MU, i] * wst[W_FZ, i]
    # ---- demand: the utilised mu the driver asks for (eq 18 with F_load)
    mu_dem = (m * demand - f_aero) / (m * g) if braking else 0.0
    if mu_dem < 0.0:
        mu_dem = 0.0
    road_limited = False
    for i in range(4):
        if mu_dem >= wst[W_MU, i]:
            road_limited = True
    # ---- per-wheel torque targets: T_limit or the demand's share, with the slip trim
    tmax = prm[V_TMAX]
    # what the battery takes now: the motors' regenerative torque shrinks with it, and the
    # booster is asked for the rest (eq 21-22 below)
    pregen = regen_limit if regen_limit < prm[V_PREGEN] else prm[V_PREGEN]
    if pregen < 0.0:
        pregen = 0.0
    res = 1.0 - prm[P_RESERVE]
    dec_pos = dec if dec > 0.0 else 0.0
    for i in range(4):
        wr = abs(gear * w[i])
        trg = tmax
        tdr = tmax
        if wr > 1e-6:
            if pregen / wr < trg:
                trg = pregen / wr
            if prm[V_PDRIVE] / wr < tdr:
                tdr = prm[V_PDRIVE] / wr
        # a motor brakes a wheel that turns forward; at a standstill its braking torque
        # would turn the wheel backwards (snow: -8 m/s, 0.2 s after the stop), so it
        # fades out below wheel_speed_min_rad_s, where the friction brake holds the car
        if w[i] < wmin:
            trg *= w[i] / wmin if w[i] > 0.0 else 0.0
        wst[W_RGW, i] = gear * trg  # wheel-side regenerative torque available
        mu_i = wst[W_MU, i]
        limited = mu_dem >= mu_i
        mu_u = mu_i if limited else mu_dem
        rr = wst[W_RR, i]
        fz = wst[W_FZ, i]
        # brake torque for the ground force mu_u F_z: less the rolling resistance moment
        # (it brakes too), plus what decelerating the wheel's own inertia takes
        t_tgt = rr * (mu_u - prm[P_FR]) * fz + prm[V_J] * dec_pos / rr
        if t_tgt < 0.0:
            t_tgt = 0.0
        wst[W_TTGT, i] = t_tgt
        trim = 0.0
        pint0 = wst[W_PINT, i]
        if braking:
            if not low and prm[P_SLIPPI] > 0.0:
                kp = prm[P_SLIPBW] * prm[V_J] * vd / rr
                e = wst[W_LAM, i] - wst[W_LAMT, i]
                pint = wst[W_PINT, i]
                # conditional integration: not further into a saturated motor
                sat = wst[W_SAT, i]
                # a wheel the yaw control holds below its limit must not have its slip
                # loop wind back the braking it took off (a threshold, 2 % of mu: a
                # round-off reduction must not switch one side's slip loop to a limiter)
                held = wst[W_DYC, i] > 0.02 * rr * fz
                if not ((e < 0.0 and (sat > 0.0 or held)) or (e > 0.0 and sat < 0.0)):
                    pint += kp * prm[P_SLIPKI] * e * dt
                # the integrator adds braking only at the estimated limit of a wheel
                # whose curve is measured (while probing, the probe raises the torque)
                lo_i = 0.0
                if limited and wst[W_LEARN, i] > 0.0:
                    lo_i = -prm[P_TRIMADD] * rr * fz
                hi_i = t_tgt + gear * tdr
                if pint < lo_i:
                    pint = lo_i
                elif pint > hi_i:
                    pint = hi_i
                wst[W_PINT, i] = pint
                trim = kp * e + pint
                if (held or not limited) and trim < 0.0:
                    trim = 0.0
            else:
                trim = wst[W_PINT, i]
        else:
            wst[W_PINT, i] = 0.0
        t_des = t_tgt - trim
        if t_des < 0.0 or not braking:
            t_des = 0.0
        if i == rel_w:  # the reference wheel rolls free: its motor cancels the friction
            # (its braking taken off over ``dyc_release_s``, as the yaw control's)
            t_rel = wst[W_TPREV, i] - t_tgt * prm[P_DYCREL]
            t_rel = t_rel if t_rel > 0.0 else 0.0
            t_des = t_des if t_des < t_rel else t_rel
            trim = 0.0
            wst[W_PINT, i] = pint0
            wst[W_REAPPLY, i] = 1.0 if braking else 0.0
        elif wst[W_REAPPLY, i] > 0.0:
            # ... and given it back gradually (``radius_reapply_s``), its slip loop's
            # integrator held meanwhile (the ramp is not its error)
            t_up = wst[W_TPREV, i] + t_tgt * prm[P_REAPPLY]
            if t_des > t_up and braking:
                t_des = t_up
                trim = 0.0
                wst[W_PINT, i] = pint0
            else:
                wst[W_REAPPLY, i] = 0.0
        wst[W_TRIM, i] = trim
        wst[W_TDES, i] = t_des
        # store the drive envelope (wheel side) temporarily in the command array
        motor_cmd[i] = gear * tdr
    # ---- direct yaw-moment control (docs/coop.md section 12): the yaw rate the driver
    # asks for, from the linear single-track model driven by the steering angle and by
    # the braking's own yaw moment as far as it is allowed, at most the yaw rate of a
    # steady turn at mu_car g; a proportional yaw moment on the error plus a feed-forward
    # of the braking moment beyond the allowance, made as a left/right torque difference
    # through the motors: it never adds braking beyond a wheel's limit, so it cannot
    # lock a wheel
    sw = 0.0
    swm = 0.0
    for i in range(4):
        sw += wst[W_FZ, i]
        swm += wst[W_FZ, i] * wst[W_MU, i]
    mu_car = swm / sw
    # the yaw moment the braking targets' left/right difference makes (torque over
    # radius: the steady force; the targets from the mu estimates, before the slip trim
    # and the yaw control, so that neither's action feeds back into the reference), up
    # to what is allowed so far, as the steering angle that would make the same yaw
    # rate: (1/C_f + 1/C_r) M / L
    mt = 0.0
    for i in range(4):
        fi = wst[W_TTGT, i] / wst[W_RR, i]
        mt += fi if i % 2 == 0 else -fi
    mt *= half_track
    if prm[P_YSPLIT] > 0.0 and not _split(wst, prm[P_SPLIT]):
        mt = 0.0
    m_allow = prm[P_YRATE] * st[S_TBRK]
    if m_allow > prm[P_YALLOW]:
        m_allow = prm[P_YALLOW]
    psi_m = st[S_PSI] if mt > 0.0 else -st[S_PSI]  # heading change toward the moment
    if psi_m > prm[P_PSI0]:
        fade = (prm[P_PSI1] - psi_m) / (prm[P_PSI1] - prm[P_PSI0])
        m_allow *= fade if fade > 0.0 else 0.0
    m_ref = mt
    if m_ref > m_allow:
        m_ref = m_allow
    elif m_ref < -m_allow:
        m_ref = -m_allow
    d_eq = m_ref * (1.0 / fzf + 1.0 / fzr) / (prm[P_CSTAR] * L)
    r_ref = v * (steer + d_eq) / (L + prm[P_KUS] * v * v)
    r_lim = prm[P_YMU] * mu_car * g / vd
    # ... but never below the yaw rate of the turn the driver steers and the car makes
    # (a_y from the gyro and the steering, as in the mu estimate): that grip the road
    # has, while mu_car starts at the cautious probe and grows only as the wheels slip;
    # capped below it, the reference would steer a cornering car out of its turn and
    # take its braking off
    r_turn = abs(ay_g) * g / vd
    if r_lim < r_turn:
        r_lim = r_turn
    if r_ref > r_lim:
        r_ref = r_lim
    elif r_ref < -r_lim:
        r_ref = -r_lim
    mz = 0.0
    ymax = prm[P_YMAX]
    if braking and not low and prm[P_DYC] > 0.0:
        e_r = r_ref - yaw_rate
        # feed-forward: what the braking targets' difference would add beyond the
        # allowed moment, taken away at once
        ff = 0.0
        if mt > m_allow:
            ff = m_allow - mt
        elif mt < -m_allow:
            ff = -m_allow - mt
        mz = prm[P_YKP] * e_r + ff
        if mz > ymax:
            mz = ymax
        elif mz < -ymax:
            mz = -ymax
    st[S_MZ] = mz
    st[S_RREF] = r_ref
    # mz > 0 (more left yaw): more braking on the left (even) wheels, less on the right
    # (odd) ones; a braking force change dF on one wheel gives dF t / 2, so the two
    # sides' changes add up to 2 |mz| / t. Wheels braking to the driver's demand, below
    # their limit, take half of it as added braking (a pure left/right difference, the
    # deceleration kept); the rest is taken off the other side.
    side = 1 if mz > 0.0 else 0
    opp = 1 - side
    total_f = 2.0 * abs(mz) / prm[P_TRACK]
    for i in range(4):
        wst[W_DYC, i] = 0.0
    if total_f > 0.0:
        h0 = 0.0
        h1 = 0.0
        for j in (opp, opp + 2):
            hj = 0.0
            if mu_dem < wst[W_MU, j]:
                hj = (wst[W_TLIM, j] - wst[W_TDES, j]) / wst[W_RR, j]
                if hj < 0.0:
                    hj = 0.0
            if j == opp:
                h0 = hj
            else:
                h1 = hj
        add = 0.5 * total_f
        if add > h0 + h1:
            add = h0 + h1
        if add > 0.0:
            for j in (opp, opp + 2):
                hj = h0 if j == opp else h1
                dj = add * hj / (h0 + h1) * wst[W_RR, j]
                wst[W_DYC, j] = -dj
                wst[W_TDES, j] += dj
        rest = total_f - add
        # the rear wheel first (as a rear select-low: the rear tyres keep their
        # cornering force), what it cannot give up from the front one
        j0 = side + 2
        j1 = side
        if prm[P_REARFIRST] == 0.0:
            j0 = side
            j1 = side + 2
        # the most braking force each can give up; taken off over at least
        # ``dyc_release_s``: a step release rings the wheel against its tyre's carcass
        # (sigma 0.25 m: ~115 rad/s, damping v / (2 sigma w_n), 0.15 at 8 m/s), past
        # free rolling and ahead of the car (issue 10: 2.2 % on split mu), too fast for
        # the motor's 20 ms to damp
        c0 = wst[W_TDES, j0]
        c1 = wst[W_TDES, j1]
        l0 = wst[W_DYCP, j0] + c0 * prm[P_DYCREL]
        l1 = wst[W_DYCP, j1] + c1 * prm[P_DYCREL]
        c0 = (c0 if c0 < l0 else l0) / wst[W_RR, j0]
        c1 = (c1 if c1 < l1 else l1) / wst[W_RR, j1]
        if c0 < 0.0:
            c0 = 0.0
        if c1 < 0.0:
            c1 = 0.0
        f0 = rest if rest < c0 else c0
        rest -= f0
        f1 = rest if rest < c1 else c1
        wst[W_DYC, j0] = f0 * wst[W_RR, j0]
        wst[W_DYC, j1] = f1 * wst[W_RR, j1]
        wst[W_TDES, j0] -= wst[W_DYC, j0]
        wst[W_TDES, j1] -= wst[W_DYC, j1]
    for i in range(4):
        wst[W_DYCP, i] = wst[W_DYC, i] if wst[W_DYC, i] > 0.0 else 0.0
        wst[W_TPREV, i] = wst[W_TDES, i]
    # ---- booster, eq 19-22: ideal curve at the maximum (or demanded) deceleration
    p_cmd = 0.0
    if braking:
        # one road mu for the car, eq 19: the load-weighted mean of the wheels' estimates
        # (the heavily loaded front ones, whose load estimate is surest, count most)
        if mu_car > mu_dem:
            mu_car = mu_dem
        mu_f = mu_car
        mu_r = mu_car
        a_star = _ideal_axle_decel(mu_f, mu_r, m, g, L, lf, lr, h, f_aero)
        fzf_s = (m * g * lr + h * (m * a_star - f_aero)) / L  # eq 14 at a_x = a* / g
        fzr_s = m * g - fzf_s
        lo_p = 0.0
        hi_p = prm[V_PMAX]
        # (with the yaw control only: without it the high side's extra braking is a yaw
        # moment nothing limits)
        split = prm[P_DYC] > 0.0 and _split(wst, prm[P_SPLIT])
        for i in range(4):
            if i < 2:
                t_opt = wst[W_RR, i] * (mu_f - prm[P_FR]) * 0.5 * fzf_s  # F_opt_xf r / 2
                kb = kbf
            else:
                t_opt = wst[W_RR, i] * (mu_r - prm[P_FR]) * 0.5 * fzr_s
                kb = kbr
            t_opt += prm[V_J] * a_star / wst[W_RR, i]
            if split:
                # on a split road the one pressure is set wheel by wheel: every wheel's
                # own target (its limit, or its share of a lower demand), the high
                # side's as the need, the low side's as the cap
                t_opt = wst[W_TTGT, i]
            # the booster takes the feed-forward and the integral trim's reductions; the
            # motors alone add braking beyond T_limit (a slow booster would overshoot)
            pi_i = wst[W_PINT, i]
            slow = t_opt - (pi_i if pi_i > 0.0 else 0.0)
            need = (slow - res * wst[W_RGW, i]) / kb  # eq 21-22 for this wheel
            # the cap keeps every wheel's friction torque within what its motor can take
            # back; a wheel slipping far beyond its target (its motor reversed to the
            # limit) also hands its slip trim to the booster
            over = (wst[W_LAM, i] > 2.0 * wst[W_LAMT, i]
                    and wst[W_LAM, i] > (prm[P_OVERSLIP] if i < 2 else prm[P_OVERREAR]))
            cap = ((t_opt - wst[W_TRIM, i] if over else t_opt) + res * motor_cmd[i]) / kb
            if prm[P_CAPON] == 0.0:
                cap = prm[V_PMAX]
            if wst[W_LAM, i] > prm[P_DUMPSLIP] and (not low or pregen > 0.0):
                # a wheel all but stopped (a road that turned slippery under it): its
                # force estimate is frozen and says nothing; release the line until it
                # spins up again, as an ABS dumps
                cap = 0.0
            if need > lo_p:
                lo_p = need
            if cap < hi_p:
                hi_p = cap
        p_t = lo_p if lo_p < hi_p else hi_p
        if p_t < 0.0:
            p_t = 0.0
        # lead on the pressure target (without the shaping below): the booster lags a
        # ramp by about 2 zeta / w_n; commanding P_t + T_lead dP_t/dt makes the line
        # pressure follow P_t without that lag
        dpt = (p_t - st[S_PT]) / dt
        st[S_DPT] += prm[P_LEADLP] * (dpt - st[S_DPT])
        st[S_PT] = p_t
        p_cmd = p_t + prm[P_LEAD] * st[S_DPT]
        wf = prm[P_SHW]
        if wf > 0.0:
            # (booster_shaping_rad_s) the reference and its two derivatives, Euler at
            # the period (w_f dt = 0.18), and the command the booster's inverse asks
            acc = wf * wf * (p_t - st[S_RF]) - 2.0 * wf * st[S_DRF]
            vr = st[S_DRF] + acc * dt
            if vr > prm[P_SHR]:
                vr = prm[P_SHR]
            elif vr < -prm[P_SHR]:
                vr = -prm[P_SHR]
            acc = (vr - st[S_DRF]) / dt
            st[S_DRF] = vr
            st[S_RF] += vr * dt
            p_cmd = st[S_RF] + prm[P_BZW] * vr + prm[P_BIW2] * acc
        if p_cmd < 0.0:
            p_cmd = 0.0
        elif p_cmd > prm[V_PMAX]:
            p_cmd = prm[V_PMAX]
    else:
        st[S_PT] = 0.0
        st[S_DPT] = 0.0
        st[S_RF] = 0.0
        st[S_DRF] = 0.0
    # ---- motors, eq 23 with the measured friction torque, as it will be when the
    # motor's torque arrives (its delay and time constant later): against a falling
    # line pressure the cancellation of the present friction turns into drive on a
    # wheel the yaw control has taken all braking off (issue 10: the wheel ran 1.9 %
    # ahead of its car, its motor 19 N m above its 444 N m of friction)
    st[S_DPM] += prm[P_DPMLP] * ((p_meas - st[S_PM]) / dt - st[S_DPM])
    st[S_PM] = p_meas
    p_mot = p_meas + prm[P_TMOT] * st[S_DPM]
    if p_mot < 0.0:
        p_mot = 0.0
    for i in range(4):
        kb = kbf if i < 2 else kbr
        t_m = wst[W_TDES, i] - kb * p_mot  # wheel-side braking torque for the motor
        tq = -t_m / gear
        hi_m = motor_cmd[i] / gear
        lo_m = -wst[W_RGW, i] / gear
        sat = 0.0
        if not braking:
            tq = 0.0
        elif tq > hi_m:
            tq = hi_m
            sat = -1.0
        elif tq < lo_m:
            tq = lo_m
            sat = 1.0
        wst[W_SAT, i] = sat
        motor_cmd[i] = tq
        caliper_cmd[i] = np.nan
    # ---- signals
    if not braking:
        mode = MODE_IDLE
    elif low:
        mode = MODE_LOW_SPEED
    elif probing:
        mode = MODE_PROBE
    elif road_limited:
        mode = MODE_ROAD
    else:
        mode = MODE_DEMAND
    for i in range(4):
        sig[G_MU + i] = wst[W_MU, i]
        sig[G_TLIM + i] = wst[W_TLIM, i]
        sig[G_FX + i] = wst[W_FX, i]
        sig[G_SLIP + i] = wst[W_LAM, i]
        sig[G_FZ + i] = wst[W_FZ, i]
        sig[G_LAMT + i] = wst[W_LAMT, i]
        sig[G_TDES + i] = wst[W_TDES, i]
        sig[G_TRIM + i] = wst[W_TRIM, i]
        sig[G_SURF + i] = wst[W_SEL, i]
        sig[G_RG + i] = wst[W_RGW, i]
        sig[G_DYC + i] = wst[W_DYC, i]
    sig[G_RREF] = r_ref
    sig[G_MZ] = mz
    sig[G_V] = v
    sig[G_P] = p_cmd
    sig[G_MODE] = mode
    sig[G_A] = a
    sig[G_RK] = rad[RS_K]
    return p_cmd


class CoopController(Controller):
    """The cooperative controller (paper section 3); see the module docstring.

    ``CoopController(**tuning)`` overrides fields of :class:`CoopTuning`."""

    name = "coop"
    period_s = 0.002
    """2 ms (500 Hz), two physics steps: the slip loop crosses over at 30 rad/s and the
    observer runs at 100 rad/s, so omega dt <= 0.2; the actuator blocks run at 5 ms."""
    signal_layout = SIGNAL_LAYOUT

    @classmethod
    def from_options(cls, options: dict) -> Controller:
        """The scenario's ``[controller]`` options: ``variant`` (``full``, the default, or
        ``paper``: :class:`controllers.coop_paper.PaperCoopController`), then fields of
        :class:`CoopTuning` (of ``PaperTuning`` for the paper variant)."""
        options = dict(options)
        variant = options.pop("variant", "full")
        if variant == "paper":
            return PaperCoopController.from_options(options)
        if variant != "full":
            raise InputError(f"controller.variant: must be one of {', '.join(VARIANTS)}, "
                             f"got {variant!r}")
        tuning = dataclass_options(CoopTuning, options, "controller")
        return cls(**changed_fields(tuning))

    def options(self) -> dict:
        return changed_fields(self.tuning)

    @classmethod
    def ablations(cls) -> dict[str, tuple[str, dict]]:
        """Each addition beyond the paper's section 3 (module docstring), and the
        options of :class:`CoopTuning` that switch it off."""
        return dict(ABLATIONS)

    @classmethod
    def variants(cls) -> dict[str, tuple[str, dict]]:
        """``variant = "paper"``: the paper's section 3 alone (controllers/coop_paper.py),
        not the same as every addition off (eq 11-12 as the paper defines them, no
        curve fit)."""
        return {"paper": ("the paper's section 3 alone", {"variant": "paper"})}

    def __init__(self, **tuning):
        super().__init__()
        names = {f.name for f in fields(CoopTuning)}
        for k in tuning:
            if k not in names:
                raise TypeError(f"CoopController: unknown tuning {k!r}; allowed: {sorted(names)}")
        self.tuning = CoopTuning(**tuning)
        if not self.tuning.yaw_guard_end_deg > self.tuning.yaw_guard_start_deg:
            raise InputError(
                f"controller.yaw_guard_end_deg: must exceed yaw_guard_start_deg "
                f"({self.tuning.yaw_guard_start_deg:g}), got {self.tuning.yaw_guard_end_deg:g}")
        tu = self.tuning
        for key, ok, allowed in (
                # the shaping reference's Euler step at the period is stable for
                # w_f dt < 0.83 (spectral radius 1): 0.8 keeps a margin
                ("booster_shaping_rad_s",
                 0.0 <= tu.booster_shaping_rad_s < 0.8 / self.period_s,
                 f">= 0 (0: the lead) and below {0.8 / self.period_s:g} rad/s (0.8 over the "
                 f"{self.period_s * 1e3:g} ms period: the shaping's Euler step is unstable "
                 f"beyond)"),
                ("booster_shaping_rate_pa_s", tu.booster_shaping_rate_pa_s > 0.0, "> 0"),
                ("radius_watch_fraction", 0.0 <= tu.radius_watch_fraction < 1.0,
                 "in [0, 1)"),
                ("radius_reapply_s", tu.radius_reapply_s >= 0.0, ">= 0 (0: at once)")):
            if not ok:
                raise InputError(f"controller.{key}: must be {allowed}, got {getattr(tu, key):g}")
        self.shapes = shape_table()
        self.prm = np.zeros(N_P)
        self.st = np.zeros(N_S)
        self.wst = np.zeros((N_W, 4))
        self.ida = np.zeros((4, N_SHAPES))
        self.idb = np.zeros((4, N_SHAPES))
        self.rad = radius_state()
        self.buf = np.zeros((4 * N_BUF, N_B))

    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        p, tu = ctx.vehicle, self.tuning
        c, t = p.chassis, p.tire
        dt = self.period_s
        q = self.prm
        self.observer_gains = vehicle_terms(q, p, ctx.rolling_radius_m, dt,
                                            tu.observer_bandwidth_rad_s, tu.observer_damping)
        q[P_FR] = t.rolling_resistance
        q[P_SIGMA] = t.relaxation_length_m
        q[P_KUP] = 1.0 - math.exp(-dt / tu.speed_pullup_tau_s)
        q[P_KROLL] = 1.0 - math.exp(-dt / tu.speed_rolling_tau_s)
        q[P_VUPRATE] = tu.speed_pullup_rate_mps2
        q[P_TFREE] = tu.free_torque_nm
        q[P_FREEFRAC] = tu.free_torque_fraction
        q[P_FREEACC] = tu.free_accel_mps2
        q[P_WACCLP] = 1.0 - math.exp(-dt / 0.01)
        q[P_ALP] = 1.0 - math.exp(-dt / tu.accel_filter_tau_s)
        # without the probe a wheel that has not slipped yet assumes the highest mu
        q[P_MU0] = tu.mu_initial if tu.mu_probe else tu.mu_max
        q[P_PROBE] = tu.probe_rate_per_s if tu.mu_probe else 0.0
        q[P_MUUP] = tu.mu_rise_rate_per_s
        q[P_MUDOWN] = 1.0 - math.exp(-dt / tu.mu_fall_tau_s)
        q[P_MUMAX] = tu.mu_max
        q[P_MUMIN] = tu.mu_min
        q[P_LAMDEF] = tu.slip_target_default
        q[P_LAMMIN] = tu.slip_target_min
        q[P_LAMMAX] = tu.slip_target_max
        q[P_LAMLEARN] = tu.slip_learned
        q[P_FORGET] = math.exp(-dt / tu.id_forget_tau_s)
        q[P_HYST] = tu.id_hysteresis
        q[P_ADMIT] = tu.id_admit
        q[P_LEAD] = tu.booster_lead_s
        q[P_OVERSLIP] = tu.overslip
        q[P_G] = GRAVITY_MPS2
        q[P_LEADLP] = 1.0 - math.exp(-dt / tu.booster_lead_filter_s)
        q[P_IDLAM] = tu.id_slip_min
        q[P_IDV] = tu.id_speed_min_mps
        q[P_SLIPBW] = tu.slip_bandwidth_rad_s
        q[P_SLIPKI] = tu.slip_integral_rad_s
        q[P_TRIMADD] = tu.slip_trim_add_max
        q[P_RESERVE] = tu.regen_reserve
        q[P_VLOW] = tu.low_speed_mps
        q[P_WMIN] = tu.wheel_speed_min_rad_s
        q[P_DYC] = 1.0 if tu.dyc else 0.0
        q[P_TRACK] = c.track_m
        # understeer gradient of the nominal single-track model (cornering stiffness per
        # load times the static axle loads): (m / L)(l_r / C_f - l_f / C_r)
        cs = t.cornering_stiffness_per_load
        mg = c.mass_kg * GRAVITY_MPS2
        c_f = cs * mg * c.cg_to_rear_m / c.wheelbase_m
        c_r = cs * mg * c.cg_to_front_m / c.wheelbase_m
        k_car = c.mass_kg / c.wheelbase_m * (c.cg_to_rear_m / c_f - c.cg_to_front_m / c_r)
        q[P_KUS] = k_car + tu.yaw_ref_extra_understeer_rad_per_mps2
        q[P_YMU] = tu.yaw_ref_mu_fraction
        q[P_YKP] = c.yaw_inertia_kgm2 * tu.yaw_bandwidth_rad_s
        q[P_YMAX] = tu.yaw_moment_max_nm
        q[P_SPLIT] = tu.split_mu_ratio
        q[P_REARFIRST] = 1.0 if tu.dyc_rear_first else 0.0
        q[P_DUMPSLIP] = tu.dump_slip
        q[P_OVERREAR] = tu.overslip_rear
        md = p.motor_dynamics
        q[P_TMOT] = (md.time_constant_s + md.delay_s) if tu.motor_lead else 0.0
        q[P_DPMLP] = 1.0 - math.exp(-dt / tu.pressure_rate_filter_s)
        q[P_SLIPPI] = 1.0 if tu.slip_pi else 0.0
        q[P_CAPON] = 1.0 if tu.pressure_cap else 0.0
        q[P_SHW] = tu.booster_shaping_rad_s
        q[P_SHR] = tu.booster_shaping_rate_pa_s
        wn = p.booster.natural_frequency_rad_s
        q[P_BZW] = 2.0 * p.booster.damping_ratio / wn
        q[P_BIW2] = 1.0 / (wn * wn)
        q[P_DYCREL] = dt / tu.dyc_release_s if tu.dyc_release_s > 0.0 else 1.0
        q[P_PSI0] = math.radians(tu.yaw_guard_start_deg)
        q[P_PSI1] = math.radians(tu.yaw_guard_end_deg)
        q[P_YALLOW] = tu.yaw_moment_allowed_nm
        q[P_YSPLIT] = 1.0 if tu.yaw_moment_split_only else 0.0
        q[P_REAPPLY] = dt / tu.radius_reapply_s if tu.radius_reapply_s > 0.0 else 1.0
        q[P_YRATE] = tu.yaw_moment_allowed_rate_nm_s
        q[P_CSTAR] = tu.yaw_ref_cornering_fraction * cs
        self.st[:] = 0.0
        self.wst[:] = 0.0
        self.ida[:] = 0.0
        self.idb[:] = 0.0
        self.buf[:] = 0.0
        self.rprm = radius_params(dt, t.relaxation_length_m,
                                  release_fraction=tu.radius_release_fraction,
                                  lam_max=tu.radius_max_slip,
                                  watch_fraction=tu.radius_watch_fraction,
                                  ramp_s=tu.dyc_release_s)
        self.rad[:] = radius_state()
        self._motor_fallback = MotorFallback(ctx, self.period_s)  # booster_fault (hil)
        self._fallback_nm = np.zeros(4)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernel before the run's clock starts,
        on scratch copies of the state."""
        w = np.full(4, 10.0)
        coop_kernel(self.prm, self.shapes, self.st.copy(), self.wst.copy(), self.ida.copy(),
                    self.idb.copy(), w, np.zeros(4), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros(4),
                    np.zeros(4), np.zeros(self.signals.size), self.rprm, self.rad.copy(),
                    self.buf.copy())

    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        cmd.booster_pressure_cmd_pa = coop_kernel(
            self.prm, self.shapes, self.st, self.wst, self.ida, self.idb,
            sensors.wheel_speed_rad_s, sensors.motor_torque_nm,
            float(sensors.booster_pressure_pa), float(sensors.accel_x_mps2),
            float(sensors.demand_decel_mps2), float(sensors.yaw_rate_rad_s),
            float(sensors.steer_angle_rad), float(sensors.regen_power_limit_w),
            cmd.motor_torque_cmd_nm,
            cmd.caliper_pressure_pa, self.signals, self.rprm, self.rad, self.buf)
        if sensors.booster_fault:  # booster not to be trusted (hil): at least the
            fb = self._fallback_nm  # motor fallback's braking on every wheel
            self._motor_fallback.step(t_s, sensors, fb)
            np.minimum(cmd.motor_torque_cmd_nm, fb, out=cmd.motor_torque_cmd_nm)

    def native_step(self):
        """The compiled step (mjcoop.sim.native_step): :func:`coop_kernel` on this
        controller's arrays, whose addresses the context holds (valid until the next
        :meth:`reset`)."""
        arrays = (self.prm, self.shapes, self.st, self.wst, self.ida, self.idb, self.rprm,
                  self.rad, self.buf)
        ctx = []
        for a in arrays:
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise RuntimeError("coop: a state array is not C-contiguous float64")
            ctx += [a.ctypes.data, *a.shape] if a.ndim == 2 else [a.ctypes.data, a.size]
        self._native_ctx = np.array(ctx + [self.signals.size], dtype=np.int64)
        return _coop_native().address, self._native_ctx

    @staticmethod
    def surface_names() -> tuple[str, ...]:
        """Names of the ``surface_id`` signal's values (0..5)."""
        return SHAPE_NAMES


def _coop_step(sens, cmd, sig, ctx):  # pragma: no cover - compiled
    # the context: prm, shapes (2-D), st, wst (2-D), ida (2-D), idb (2-D), rprm, rad,
    # buf (2-D), as address and shape; then the signals' size
    s = numba.carray(sens, (N_SENSORS,))
    c = numba.carray(cmd, (N_COMMANDS,))
    x = numba.carray(ctx, (24,))
    a1, a2 = f64_array_1d, f64_array_2d
    # the compiled path never has a booster fault (only a booster other than the model's
    # reports one, and such a run takes the Python path): no motor fallback here
    prm, tab, st = a1(x[0], (x[1],)), a2(x[2], (x[3], x[4])), a1(x[5], (x[6],))
    wst, ida, idb = a2(x[7], (x[8], x[9])), a2(x[10], (x[11], x[12])), a2(x[13], (x[14], x[15]))
    w, tm, mot, cal = (s[S_WHEEL:S_WHEEL + 4], s[S_MOTOR:S_MOTOR + 4], c[K_MOTOR:K_MOTOR + 4],
                       c[K_CALIPER:K_CALIPER + 4])
    p, a, d, y, st_rad, rg = (s[S_BOOSTER], s[S_ACCEL], s[S_DEMAND], s[S_YAW], s[S_STEER],
                              s[S_REGEN])
    g, rprm, rad = numba.carray(sig, (x[23],)), a1(x[16], (x[17],)), a1(x[18], (x[19],))
    buf = a2(x[20], (x[21], x[22]))
    # the try holds the one call, its arguments made before it (none of them can raise):
    # on Python 3.11 numba splits a try's code at each instruction that could, and the
    # argument expressions inside it cost 2-3 s of the cold compile
    try:
        out = coop_kernel(prm, tab, st, wst, ida, idb, w, tm, p, a, d, y, st_rad, rg, mot, cal,
                          g, rprm, rad, buf)
    except Exception:  # a cfunc cannot raise: the loop stops the run (K_ERROR)
        c[K_ERROR] = 1.0
        return
    c[K_BOOSTER] = out


_native: list = [None]


def _coop_native():
    """The compiled step, compiled (or loaded from numba's cache) when first asked for."""
    if _native[0] is None:
        _native[0] = compile_step(_coop_step)
    return _native[0]


def ideal_rear_force(f_xf: float, vehicle) -> float:
    """Eq 20 re-derived: the rear braking force on the ideal braking curve for the front
    braking force ``f_xf`` (both axles at the same utilised adhesion; F_load cancels):
    ``F_xr = m g sqrt((L_r / 2h)^2 + L F_xf / (m g h)) - m g L_r / (2 h) - F_xf``."""
    c = vehicle.chassis
    mg, h, L, lr = c.mass_kg * GRAVITY_MPS2, c.cg_height_m, c.wheelbase_m, c.cg_to_rear_m
    return mg * math.sqrt((lr / (2.0 * h)) ** 2 + L * f_xf / (mg * h)) - mg * lr / (2.0 * h) - f_xf


def pressure_command_pa(f_opt_xf: float, t_m_max_f: float, vehicle, radius_m: float) -> float:
    """Eq 22 re-derived from eq 6 and 21: ``P = (F_opt_xf r / 2 - T_m_max_f) /
    (2 mu_disk A_cyl_f r_eff_f)`` for the two front wheels, ``T_m_max_f`` the
    regenerative torque of one front motor at the wheel (N times its rotor torque)."""
    return max(f_opt_xf * radius_m / 2.0 - t_m_max_f, 0.0) / vehicle.brake.front.torque_per_pa
