"""``abs``: a conventional four-channel hydraulic ABS, the paper's baseline (section 4.1).

Two parts, kept apart on purpose:

* :class:`~controllers.modulator.HydraulicModulator` is *plant* (its own module): the ABS
  hydraulic unit between the master cylinder (the booster pressure) and the four calipers,
  integrated every controller call (1 ms).
* :class:`AbsController` is the ECU: Bosch-style logic on wheel deceleration thresholds
  (-a, +a, +A) and on slip against a reference speed it estimates itself from the four
  wheel speeds and the accelerometer. It runs every ``ecu_period_s`` (5 ms) and commands
  the valves until its next tick, including the inlet pulses of the stepped build, whose
  lengths it computes from its own copy of the nominal valve model (run on its commands
  and the master pressure sensor, as real ECUs estimate wheel pressure). It reads only
  :class:`~mjcoop.sim.controller.Sensors`: never the vehicle speed, the road, a tyre force
  or the plant modulator's pressure.

The booster gets the driver's pedal pressure straight through (the ABS only modulates
downstream of the master cylinder); the in-wheel motors stay passive (0 torque).

Two stability functions act across channels (``docs/abs.md`` 4.1, 4.2): on a low-mu road a
rear wheel may not run deeper in slip than the front wheel on its side (a rear axle deeper
in slip than the front makes the car oversteer and its yaw diverge), and a yaw-moment
build-up delay (GMA) lets the higher-pressure front wheel build only while the left/right
difference is below a slowly rising limit (split mu). A wheel that stands still after a
dump keeps dumping (a step from high to low mu, 4.3); below 8 m/s each channel holds its
pressure below the last instability pressure instead of cycling, so that no dump swings
a wheel past the car (4.4); a stop that begins below 10 m/s is in that mode from its
first build, with the inlets open until a confirmed instability (4.7); and a stable wheel
whose pressure has passed the last instability pressure builds in growing steps (a step
from low to high mu, 4.5).

Phase codes published in ``abs_phase`` (per wheel): 0 off (not controlling: inlet open,
outlet closed, the caliper follows the master), 1 build (restore pulse, stepped build or
fast build), 2 hold (both valves closed), 3 dump (outlet open). Rear channels with
select-low share one phase.

The whole per-call work (the ECU tick, the valve commands, both valve units) is one
compiled function, :func:`abs_step` (numba, no fastmath: the arithmetic of the Python
original in its order), on flat arrays the controller allocates at reset (its state
``F_*``/``I_*``, its calibration ``P_*``, and the two units' arrays of
:mod:`controllers.modulator`). :meth:`AbsController.step` calls it once per call;
:meth:`AbsController.native_step` offers it to the loop's compiled tick as a cfunc.

``docs/abs.md`` describes the model, the logic, the thresholds and their tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

import mjcoop.plant.native as native
import mjcoop.sim.native_step as native_step
from controllers.modulator import (
    MF_K_IN,
    MF_MEAN,
    MF_PRESSURE,
    MF_SOURCE,
    MI_IN_CMD,
    MI_IN_OPEN,
    MI_OUT_CMD,
    MI_OUT_OPEN,
    N_MF,
    HydraulicModulator,
    ModulatorParams,
    modulator_step,
)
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

BAR = 1.0e5

# Published phase codes.
PHASE_OFF, PHASE_BUILD, PHASE_HOLD, PHASE_DUMP = 0, 1, 2, 3

# Internal ECU states of one control channel (fl, fr, rear).
S_NORMAL = 0      # no control: inlet open, caliper follows the master
S_HOLD_1 = 1      # -a exceeded: pressure held until instability is confirmed (dump) or not
S_DUMP = 2        # outlet open
S_HOLD_2 = 3      # after a dump: wheel re-accelerating
S_FAST = 4        # +A exceeded: inlet open (fast build)
S_HOLD_3 = 5      # between +A and +a: hold
S_PULSE = 6       # stepped build: one restore pulse, then short inlet pulses and holds


@dataclass(frozen=True)
class AbsParams:
    """ECU calibration.

    Accelerations are the wheel's circumferential acceleration ``a = r dw/dt`` in m/s^2
    (< 0 decelerating); ``a_rel = a + D`` is the same relative to the car, D the vehicle
    deceleration from the accelerometer (through the same filter), so ``a_rel < 0``
    means the wheel's slip is growing. Slip is ``(v_ref - r w) / v_ref`` against the
    ECU's own reference speed, ``dv = v_ref - r w`` the speed deficit. Pressures are the
    ECU's *model* of the caliper pressure (its own copy of the nominal valve model, run
    on its valve commands and the master pressure sensor), never the plant's.
    """

    # --- timing and signals
    ecu_period_s: float = 0.005
    """Period of the ECU logic (the modulator integrates every controller call, 1 ms)."""
    accel_filter_hz: float = 20.0
    """Cut-off of the 2nd-order Butterworth low-pass on the differentiated wheel speeds
    (and on the accelerometer). Lower cut-offs remove more of the wheel's torsional ring
    on the tyre (~25 Hz) but delay the detection and the end of the dumps."""

    # --- acceleration thresholds (Bosch-style -a, +a, +A)
    minus_a_mps2: float = -1.6 * GRAVITY_MPS2
    """-a: wheel deceleration beyond this marks a wheel about to become unstable (beyond
    the ~1.2 g a car reaches on the best road, so stable braking never crosses it)."""
    minus_a_rel_mps2: float = -0.4 * GRAVITY_MPS2
    """-a relative to the car: the wheel decelerates this much faster than the car, its
    slip grows (on low mu, -a alone comes late)."""
    plus_a_mps2: float = 0.6 * GRAVITY_MPS2
    """+a: the wheel re-accelerates; when it falls back below, it is back near the car's
    speed and pressure is rebuilt. Below the ~1.3 g a released wheel reaches on ice."""
    plus_A_mps2: float = 6.0 * GRAVITY_MPS2
    """+A: a re-acceleration so large that the road takes far more than the held pressure
    (a high-mu road, a mu step up): build fast while it lasts."""

    # --- hold after -a: confirm instability or resume
    slip_growth: float = 0.07
    """In the hold that follows -a: a growth of the speed deficit by this fraction of the
    reference speed confirms the wheel is past the peak of its mu-slip curve: dump.
    Smaller: earlier dumps on steep curves (asphalt), but false dumps on flat ones
    (cobblestone peaks at 40 % slip), where a stable wheel settles slowly."""
    hold_growth_lead_s: float = 0.015
    """...judged on the deficit extrapolated this far ahead with its present rate (-a_rel,
    when the wheel falls behind): the valve delay (3 ms), the ECU period (5 ms) and the
    filter's lag pass before a dump acts, and a wheel diving fast on asphalt went on to
    0.25-0.34 slip in the dump that the growth test started late (13 of the 27 mismatch
    cases from 100 km/h over 0.25; with this, 6; 0.02 s: 5, but dry cobblestone, whose
    stable wheels settle slowly, 0.810; 0.03 s: cobblestone 0.76; docs/abs.md 4.7)..."""
    dv_growth_min_mps: float = 0.4
    """...but at least this much growth..."""
    dv_growth_low_speed_m2s2: float = 5.0
    """...and at least this divided by the reference speed: the speed swing that a
    pressure step causes grows as the tyre's lag (relaxation length / V) grows..."""
    recovering_rate_mps3: float = 100.0
    """...and not while a_rel is rising faster than this (the wheel is settling already:
    the growth was the transient of a pressure step on the lagging tyre)."""
    slip_min: float = 0.03
    """No dump below this slip (signal noise, reference errors)."""
    resume_a_rel_mps2: float = 0.0
    """A held wheel whose a_rel is back above this was only disturbed by the pressure
    step (it settles at a new slip): building resumes..."""
    hold_confirm_max_s: float = 0.15
    """...as it does after this long without confirmation, unless the wheel still
    decelerates faster than the car by -a relative (a slow runaway: dump)."""
    slip_max: float = 0.55
    """Slip above which a wheel is dumped whatever its acceleration."""
    slip_hold_max: float = 1.0
    """In the hold after -a, a wheel past this slip that still runs away (a_rel below -a
    relative and falling) dumps without waiting for the growth test (1.0: off, the
    default). The reference reads 3-8 % low below ~60 km/h on dry asphalt (every wheel
    slips), so the growth test comes late there and the wheels run to 0.25-0.32 slip; but
    any value that cuts that costs dry cobblestone, whose peak is at 40 % slip (0.15: its
    efficiency 0.80 -> 0.72, 0.18: 0.77, 0.22: 0.81 with dry asphalt still at 0.32;
    docs/abs.md 4.6)."""
    dv_min_mps: float = 0.5
    """Every slip threshold also needs the wheel this much slower than the reference."""

    # --- dump
    dump_end_a_rel_mps2: float = -0.3 * GRAVITY_MPS2
    """A dump ends when the wheel decelerates less than this relative to the car..."""
    dump_end_lead_s: float = 0.015
    """...judged on a_rel extrapolated this far ahead with its rate of change (the filter
    and the valves lag: stop while the wheel is still recovering)."""

    # --- hold after the dump
    hold_wait_s: float = 0.030
    """A wheel that has not re-accelerated past +a within this after a dump is judged:
    still slipping (above ``slip_unstable``) and falling behind the car (a_rel below
    minus ``settled_a_rel_mps2``) -> more dump; otherwise rebuild."""
    settled_a_rel_mps2: float = 0.1 * GRAVITY_MPS2
    slip_unstable: float = 0.06
    stalled_slip: float = 0.55
    """A wheel beyond this slip that did not spin up faster than ``stalled_spin_up_mps2``
    over the last ECU tick (its unfiltered speed difference) has not recovered from the
    dump, whatever its acceleration signals say: a stopped wheel's ``a_rel`` is the car's
    deceleration, which reads as recovery, and the filtered ``a`` rings past +a after the
    wheel's sudden stop. Such a wheel goes on dumping (the dump does not end, and a hold
    after the dump dumps again): the pressure is still above what the road takes (a step
    from high to low mu, docs/abs.md 4.3)."""
    stalled_spin_up_mps2: float = 1.2 * GRAVITY_MPS2
    """Twice +a: the dump goes on until the wheel recovers quickly (with +a itself a wheel
    on snow stood still for 0.105 s after the step, beyond the 0.1 s lock rule)."""

    # --- rebuild
    restore_fraction: float = 0.6
    """First build after a dump: one pulse back to this fraction of the way from the
    dumped pressure to the pressure at which the wheel became unstable."""
    step_fraction: float = 0.05
    """Stepped build: each pulse adds this fraction of the last instability pressure..."""
    step_min_pa: float = 0.3 * BAR
    """...at least this much (and at least one 1 ms valve opening)."""
    pulse_period_s: float = 0.015
    """One build pulse every this (a multiple of ecu_period_s)."""
    step_growth: float = 2.0
    """Once the modelled pressure is ``step_growth_above`` times the last instability
    pressure and the wheel is still stable, the road takes more than it did (low to high
    mu): each further step is this many times the one before (docs/abs.md 4.5)..."""
    step_growth_above: float = 1.2
    step_gain_max: float = 16.0
    """...up to this many times the normal step."""
    max_pulses: int = 60
    """After this many pulses in one build the wheel is taken as stable: back to normal
    (inlet open), as when the modelled pressure reaches the master's."""
    low_speed_mps: float = 15.0
    """Below this reference speed the restore and the steps shrink in proportion to the
    speed (down to ``low_speed_min_scale``): the tyre's lag grows as the car slows, and
    with it the wheel-speed swing that a pressure step causes."""
    low_speed_min_scale: float = 0.3

    # --- low-speed mode (docs/abs.md 4.4)
    low_mode_speed_mps: float = 8.0
    """Below this reference speed a channel leaves the cycle for a pressure hold until the
    stop ends: the tyre's lag sigma / V (0.03 s here, 0.1 s at 2.5 m/s) outlasts the ECU's
    decisions, and a deep dump then swings the wheel past the car while its carcass
    unwinds."""
    low_mode_hold_fraction: float = 0.9
    """The held target starts at this fraction of the last instability pressure."""
    low_mode_back_off: float = 0.9
    """A sign of instability (a_rel below -a relative) lowers the target to this fraction
    of the present pressure, at most once per ``hold_wait_s``..."""
    low_mode_deep_back_off: float = 0.7
    """...a wheel beyond ``slip_max`` or stalled to this fraction, dumped at the full rate."""
    low_mode_dump_ms: int = 1
    """Otherwise the outlet opens this many ms of each ECU period (a slower dump)."""
    low_mode_rise_s: float = 0.05
    low_mode_rise_fraction: float = 0.1
    """After ``low_mode_rise_s`` without instability the target rises by this fraction.
    (0.3 s and 3 % before the creep rule below: a stop from 30 km/h held 0.9 of a false
    first instability for most of its 1.1 s; faster rises then ran snow's wheels past the
    car, which the creep rule now stops before they go deep.)"""
    low_mode_tol_pa: float = 0.3 * BAR
    """Pressure band around the target in which the valves hold."""
    low_mode_confirm_s: float = 0.010
    """In the low-speed mode a_rel must stay below -a relative this long to count as
    instability: wheel-speed noise differentiated at the ECU rate crosses the threshold
    for single ticks (at three times the README's noise, ~2 m/s^2 of filtered noise
    against the -3.9 m/s^2 threshold), and each false back-off costs 10 % of the
    pressure, more than the rises win back."""
    low_mode_slip: float = 0.12
    """A wheel past this slip whose slip still grows (a_rel below
    ``low_mode_creep_a_rel_mps2``) *creeps*: on a flat low-mu curve (snow) a wheel held
    just above what the road takes runs into slip at far less than -a relative, and a
    rear axle deep in slip yaws the car (docs/abs.md 4.4)..."""
    low_mode_creep_a_rel_mps2: float = 0.0
    low_mode_creep_back_off: float = 0.95
    """...and lowers the target to this fraction of the present pressure (at most once per
    ``hold_wait_s``, as a sign of instability): gentler than ``low_mode_back_off``, so that
    the wheel comes back without its carcass swinging it past the car."""

    # --- slow start: a stop that begins in the low-speed mode (docs/abs.md 4.7)
    slow_start_mps: float = 10.0
    """A stop whose reference speed is below this when braking begins is in the low-speed
    mode from its first build, under the rules below (``slow_*``): the mode's hold below
    the last instability pressure has nothing to start from there, and a stop from
    30 km/h, 1 s long, cannot spend 0.3 s finding the road's limit again. The first build
    keeps the inlet open (the plant's build rate) until the first confirmed instability,
    the target following the master."""
    slow_sign_slip: float = 0.12
    """In the first build the -a relative sign counts only past this slip: a fast build
    slows the wheel faster than its lagging tyre (sigma / V, 30-40 ms at 25 km/h) takes up
    the force, a_rel falls below -0.4 g at 2-5 % slip, and each hold costs build time.
    (The reference is good in the first build: no wheel has slipped yet.)"""
    slow_growth: float = 0.02
    slow_growth_min_mps: float = 0.2
    """After a slow start a sign of instability (a_rel below -a relative for
    ``low_mode_confirm_s``) holds the pressure, and only a growth of the speed deficit by
    this fraction of the reference speed (or this much, whichever is more) over the hold
    confirms it: then the target drops to ``low_mode_back_off`` of the pressure at the
    full dump rate, and each further growth by as much cuts again. A sign that ends with
    a_rel back above 0 was a build step's transient: the hold ends, the target stays.
    (Each unconfirmed sign cost 10 % of the pressure before: the fronts sat at 40-60 bar
    from 30 km/h on dry asphalt, where the road takes ~80.)"""
    slow_dv_min_mps: float = 0.1
    """The deficit the creep rules need after a slow start (``dv_min_mps``, 0.5 m/s, is
    6 % slip at 8 m/s and 50 % at 1 m/s: a front wheel crept into lock at 1 m/s)."""
    slow_creep_slip: float = 0.1
    """``low_mode_slip`` after a slow start..."""
    slow_slip_high: float = 0.25
    """...and past this slip a wheel backs off as a creeping one even when its slip no
    longer grows (a rear wheel held on the falling side of the dry-asphalt curve sat at
    0.35-0.4 slip for 0.2 s)."""
    slow_deep_back_off: float = 0.85
    """``low_mode_deep_back_off`` after a slow start, one step at a time (each once the
    pressure has reached the last): at 2 m/s a wheel takes ~0.1 s to spin up again, and
    a cut every tick took a front wheel from 82 to 22 bar."""
    slow_rise_fraction: float = 0.1
    slow_rise_s: float = 0.03
    """``low_mode_rise_fraction`` and ``low_mode_rise_s`` after a slow start..."""
    slow_off_speed_mps: float = 0.5
    """``off_speed_mps`` after a slow start: below it the wheels lock, and a locked tyre on
    dry asphalt gives 0.76 of the peak (7.9 m/s^2 against 11.5): with 1.5 m/s the last
    1.5 m/s of the stop from 30 km/h took 0.19 s where the road allows 0.13 (dry asphalt
    0.671 -> 0.685, mu = 0.5 0.787 -> 0.820 with this alone, before the other rules).
    Not for the stops from higher speeds: from 100 km/h on snow, where the reference reads
    low at the end, a rear wheel then ran 3 % past the car at 2 m/s (issue 10's 1 %)."""
    slow_tail_mps: float = 3.0
    slow_tail_rise: float = 0.02
    """...and the rise below this reference speed: at 2-3 m/s the tyre's lag is 0.1 s
    and a 10 % rise past the road's limit ran a front wheel into lock before any sign."""

    # --- reference speed
    ref_decel_margin_mps2: float = 0.15
    """The reference speed follows the fastest wheel, but falls at no more than the
    measured deceleration plus this (while every wheel slips)..."""
    ref_rise_margin_mps2: float = 0.3
    """...and rises at no more than this above the measured trend: a wheel spun up by its
    unwinding tyre (faster than the car for a moment) does not drag the reference up."""
    quiet_a_rel_mps2: float = 3.0
    quiet_s: float = 0.010
    """...unless that wheel has rolled steadily with the car (|a_rel| below this) for this
    long: then the reference takes its speed at once."""
    accel_pitch_fraction: float = 0.0
    """The accelerometer sits on the body, which pitches nose-down under braking (this car:
    ~2.9 deg per g), so it reads ``g sin(pitch)`` more deceleration than the car has: on
    the nominal car 5.1 % more (dry asphalt 3.2 deg, 0.54 m/s^2; the same fraction on
    mu = 0.5 and snow). The ECU divides the reading by ``1 + this``. Off (0) by default:
    uncorrected, the reference speed falls faster than the car and reads 0.4-0.7 m/s low
    by 60 km/h on dry asphalt (the slip excursions of docs/abs.md 4.6), but that drift is
    also what hides a tyre radius off its calibration (with 0.051 the -3 % tyre's
    reference stays 1.1 m/s high for the whole stop and dry asphalt falls to 0.67): the
    correction needs a rolling-radius estimate with it."""
    ref_decel_min_mps2: float = 0.5
    ref_decel_max_mps2: float = 1.3 * GRAVITY_MPS2

    # --- scope
    off_speed_mps: float = 1.5
    """Below this reference speed the ABS stops controlling (the car is nearly stopped).
    After a slow start: ``slow_off_speed_mps``."""
    rear_select_low: bool = True
    """Both rear channels follow the rear wheel with the lower speed (stability)."""

    # --- yaw-moment build-up delay on the front axle (GMA)
    gma: bool = True
    """Yaw-moment build-up delay: the front wheel with the higher (modelled) pressure may
    build only while the left/right difference is below a limit that rises at
    ``gma_rate_pa_s`` and falls back with the difference. On split mu the low-mu front
    wheel's first dump leaves the high-mu wheel's pressure there, and the yaw moment then
    grows slowly enough for a driver to countersteer."""
    gma_free_pa: float = 5.0 * BAR
    """Difference allowed at once (front: 23.5 N m/bar over a 0.31 m tyre radius and half
    the 1.5 m track: ~57 N m of yaw moment per bar, so 5 bar is ~0.3 kN m, a yaw
    acceleration of ~8 deg/s^2 on the 2100 kg m^2 car)..."""
    gma_rate_pa_s: float = 30.0 * BAR
    """...and the rate the limit rises at: the ~50 bar a dry-asphalt wheel holds over a
    low-mu one is reached in ~1.7 s, so that a lane-keeping driver countersteers in time
    (with 50 bar/s, ~1 s, the car yawed 14-42 deg and left the 3.5 m lane at 50 km/h)."""

    # --- rear axle no deeper in slip than the front on low mu (stability)
    rear_follows_front: bool = True
    """On a low-mu road, keep each rear wheel's slip at most that of the front wheel on its
    side. A braked tyre's cornering stiffness falls as its longitudinal slip grows, on a
    saturated curve as mu / slip: a rear axle deeper in slip than the front makes the car
    oversteer, and above a critical speed its yaw diverges from any round-off
    (docs/abs.md, section 4.1)."""
    rear_low_mu_decel_mps2: float = 0.1 * GRAVITY_MPS2
    """...applied while the deceleration the tyres give is below this (ice: 0.05 g): the
    accelerometer's, less the car's nominal air drag at the reference speed and its rolling
    resistance (at 200 km/h drag alone is 0.08 g). On grippier roads the curves saturate at
    larger slips and the stop is short: the rule would cost braking there and is not
    needed."""
    rear_follows_min_speed_mps: float = 5.0
    """...and above this reference speed: the oversteer divergence needs speed (its
    critical speed sqrt(g L cf cr / (cf - cr)), cf and cr the axles' cornering stiffness
    per load, is ~5 m/s on ice at 2 % front and 7 % rear slip), and at the end of a stop on
    snow the deceleration sags below the low-mu threshold."""
    rear_low_mu_filter_s: float = 0.3
    """Time constant of the low-pass on the measured deceleration that judges the road; it
    starts from ``ref_decel_max_mps2`` when braking begins (a high-mu road until the
    accelerometer shows otherwise), so the deceleration's build-up and the ABS's own
    cycles do not read as low mu."""
    rear_excess: float = 0.01
    """After a dump a rear wheel rebuilds only once it is no slower than the front wheel on
    its side by more than this fraction of the reference speed..."""
    rear_excess_min_mps: float = 0.1
    """...or this speed, whichever is more."""
    rear_excess_dump: float = 0.005
    """In the hold after -a, a rear wheel slower than its front wheel by more than this
    fraction of the reference speed dumps (unless already recovering)..."""
    rear_excess_dump_min_mps: float = 0.1
    """...or this speed, whichever is more."""

    # --- straight stop: yaw-rate feedback on the front axle (docs/abs.md 4.6)
    yaw_control: bool = True
    """Hold the heading the driver steers: the yaw gyro against the yaw rate the steering
    asks (``v_ref delta / L``, the calibration's wheelbase), and that error's integral (the
    heading error), cap the front wheel on the side the car turns towards below the other
    front wheel's pressure. Left and right wheels cycle apart (sensor noise, a rear axle
    deeper in slip on one side), and with the steering held each yaw impulse leaves a
    heading error that the car keeps for the rest of a long stop."""
    yaw_gain_pa_per_rad_s: float = 1.0e8
    """Pressure the capped front wheel must stay below the other by, per rad/s of the
    combined error (1e8: 1.7 bar per 0.1 deg of heading, ~100 N m of yaw moment; 3e7
    let the split-mu example drift its right wheels onto the dry side)..."""
    yaw_rate_weight: float = 0.3
    """...the error being this times the yaw-rate error (the ABS's own cycles make the
    yaw rate swing; the heading is what a long stop accumulates)..."""
    yaw_heading_time_s: float = 1.0
    """...plus the heading error over this time..."""
    yaw_leak_s: float = 600.0
    """...and the heading error a leaky integral with this time constant (a gyro's bias
    does not wind it up without end)."""
    yaw_deadband_rad_s: float = 0.0005
    """No cap while the combined error is below this (0.03 deg/s)..."""
    yaw_drift_free_m: float = 0.2
    """...nor while the heading error would take the car less than this to the side over
    the whole stop (its length ``v_0^2 / 2 D``, v_0 the reference speed when braking began,
    D the low-passed road deceleration): on dry asphalt the stop is short and a heading
    error costs little offset, while each cap costs braking (0.03 of dry-asphalt
    efficiency without this band); on snow the stop is 200 m and the band is a twentieth
    of a degree. (Over the distance *left* instead, the band widens as the car slows and
    the offsets it lets through add up to several times this.)"""
    yaw_max_pa: float = 20.0 * BAR
    """Largest cap below the other front wheel."""
    yaw_steer_max_rad: float = 0.005
    """Only while the steering (road-wheel angle sensor) has stayed within this of straight
    ahead since braking began (0.3 deg, ~5 deg of hand-wheel); once it has been beyond, the
    heading error is dropped for the rest of the stop: the driver holds the heading (a
    lane-keeping driver's counter-steer passes through zero, and a heading hold that came
    back on each time took the split-mu car from 100 km/h to 20 deg of yaw), and on split mu his counter-steer (the yaw rate the steering
    asks is not the car's there) would read as a heading error, capping the high-mu front
    wheel far below what GMA allows (mean deceleration 0.25 g against R13-H's 0.33 g on
    dry / mu = 0.25)."""
    yaw_pressure_filter_s: float = 0.1
    """The cap is set below the other front wheel's modelled pressure low-passed over
    this, not below its present pressure: a dump of the other wheel does not drag this
    one down with it."""


class _Butter2:
    """Coefficients of a 2nd-order Butterworth low-pass (bilinear, pre-warped)."""

    def __init__(self, fc_hz: float, dt: float):
        k = math.tan(math.pi * fc_hz * dt)
        q = math.sqrt(2.0)
        norm = 1.0 / (1.0 + q * k + k * k)
        self.b0 = k * k * norm
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) * norm
        self.a2 = (1.0 - q * k + k * k) * norm


# --------------------------------------------------------------------------- flat state
# float64 state (per wheel; index 4 of the filter rows: the accelerometer)
F_VSUM = 0  # 4: wheel speeds summed over the ECU period, m/s
F_VPREV = 4  # 4: last ECU period's mean wheel speeds, m/s
F_X1 = 8  # 5: filter inputs and outputs, one and two ECU ticks ago
F_X2 = 13  # 5
F_Y1 = 18  # 5
F_Y2 = 23  # 5
F_ACC = 28  # 5: filtered wheel accelerations, m/s^2; [4] the vehicle deceleration D
F_SLIP = 33  # 4
F_DV = 37  # 4: speed deficit against the reference, m/s
# per control channel (0 fl, 1 fr, 2 rear [select-low] or 2 rl, 3 rr)
F_DV0 = 41  # 4: deficit when the hold after -a began
F_AREL = 45  # 4: last tick's a_rel
F_VTICK = 49  # 4: last tick's wheel speed
F_PTARGET = 53  # 4: low-speed mode's held pressure, Pa
F_STEPGAIN = 57  # 4
F_PUNSTABLE = 61  # 4: last instability pressure, Pa
F_REF = 65  # reference speed, m/s
F_MASTER = 66  # master pressure sensor, Pa
F_DECEL_LP = 67  # low-passed road deceleration, m/s^2
F_GMA_LIMIT = 68  # allowed front left/right pressure difference, Pa
F_PSI = 69  # heading error against the steering's (integral of the yaw-rate error), rad
F_YAW_U = 70  # the yaw controller's error, rad/s (> 0: turning left of the steering)
F_PFRONT = 71  # 2: the front wheels' modelled pressures, low-passed, Pa
F_YAW_DB = 73  # the yaw controller's deadband now, rad/s
F_V0 = 74  # reference speed when braking began, m/s
F_LOW_DV0 = 75  # 4: deficit when the low-speed mode's sign hold began, m/s
F_MOD = 79  # N_MF: the plant's valve unit (controllers.modulator's MF_* slots)
F_MODEL = F_MOD + N_MF  # N_MF: the ECU's model of it
N_F = F_MODEL + N_MF
# int64 state (per control channel; booleans as 0 / 1), then the tick counts of the calibration
I_STATE = 0  # 4
I_RESUME = 4  # 4
I_TICKS = 8  # 4
I_PULSES = 12  # 4
I_PULSE_MS = 16  # 4
I_SEEN_PLUS_A = 20  # 4
I_IN_LOW = 24  # 4
I_LOW_WAIT = 28  # 4
I_LOW_FAST = 32  # 4
I_LOW_QUIET = 36  # 4
I_QUIET = 40  # 4 (per wheel)
I_BEHIND = 44  # 4: rear channel slower than its front wheel
I_TOO_DEEP = 48  # 4: ...by the dump margin
I_COUNT = 52  # calls since the last ECU tick
I_STARTED = 53
I_GMA_ON = 54
I_ECU_EVERY = 55
I_PULSE_EVERY = 56
I_HOLD_WAIT = 57
I_HOLD1_MAX = 58
I_QUIET_TICKS = 59
I_LOW_RISE_TICKS = 60
I_CHANNELS = 61
I_MOD_N = 62  # size of the plant unit's int state, which starts at N_I (MI_* slots)
I_MODEL = 63  # where the ECU model's int state starts...
I_MODEL_N = 64  # ...and its size
I_YAW_ON = 65
I_LOW_SIGN = 66  # 4: consecutive ticks with a_rel below -a relative (low-speed mode)
I_LOW_CONFIRM = 70
I_YAW_STEERED = 71  # the driver has steered during this stop (no heading hold)
I_LOW_HOLDING = 72  # 4: low-speed mode: a sign of instability holds the pressure, unconfirmed
I_LOW_FIRST = 76  # 4: low-speed mode: no instability yet in this stop (the first build)
I_SLOW_RISE_TICKS = 80
N_I = 81
# float64 calibration, built at reset (AbsParams fields, and what follows from them)
P_RADIUS = 0
P_PERIOD = 1
P_ECU_DT = 2
P_B0, P_B1, P_B2, P_A1, P_A2 = 3, 4, 5, 6, 7
P_MINUS_A = 8
P_MINUS_A_REL = 9
P_PLUS_A = 10
P_PLUS_A_BIG = 11
P_SLIP_GROWTH = 12
P_DV_GROWTH_MIN = 13
P_DV_GROWTH_LOW = 14
P_RECOVERING = 15
P_SLIP_MIN = 16
P_RESUME_A_REL = 17
P_SLIP_MAX = 18
P_DV_MIN = 19
P_DUMP_END = 20
P_DUMP_LEAD = 21
P_SETTLED = 22
P_SLIP_UNSTABLE = 23
P_STALLED_SLIP = 24
P_STALLED_SPIN_UP = 25
P_RESTORE = 26
P_STEP_FRACTION = 27
P_STEP_MIN = 28
P_STEP_GROWTH = 29
P_STEP_GROWTH_ABOVE = 30
P_STEP_GAIN_MAX = 31
P_MAX_PULSES = 32
P_LOW_SPEED = 33
P_LOW_SPEED_MIN_SCALE = 34
P_LOW_MODE_SPEED = 35
P_LOW_HOLD_FRACTION = 36
P_LOW_BACK_OFF = 37
P_LOW_DEEP_BACK_OFF = 38
P_LOW_DUMP_MS = 39
P_LOW_RISE_FRACTION = 40
P_LOW_TOL = 41
P_REF_DECEL_MARGIN = 42
P_REF_RISE_MARGIN = 43
P_QUIET_A_REL = 44
P_REF_DECEL_MIN = 45
P_REF_DECEL_MAX = 46
P_OFF_SPEED = 47
P_GMA = 48  # 1.0 / 0.0
P_GMA_FREE = 49
P_GMA_RATE = 50
P_REAR_FOLLOWS = 51  # 1.0 / 0.0
P_REAR_LOW_MU_DECEL = 52
P_REAR_FOLLOWS_MIN_SPEED = 53
P_REAR_EXCESS = 54
P_REAR_EXCESS_MIN = 55
P_REAR_EXCESS_DUMP = 56
P_REAR_EXCESS_DUMP_MIN = 57
P_DRAG_PER_V2 = 58
P_ROLL_DECEL = 59
P_DECEL_LP_GAIN = 60
P_LOW_SLIP = 61
P_YAW = 62  # 1.0 / 0.0
P_YAW_GAIN = 63
P_YAW_HEADING = 64
P_YAW_LEAK = 65
P_YAW_DEADBAND = 66
P_YAW_MAX = 67
P_WHEELBASE = 68
P_YAW_RATE_WEIGHT = 69
P_YAW_PF_GAIN = 70
P_YAW_FREE = 71
P_YAW_STEER_MAX = 72
P_LOW_CREEP_A_REL = 73
P_LOW_CREEP_BACK_OFF = 74
P_SLIP_HOLD_MAX = 75
P_ACCEL_SCALE = 76
P_SLOW_START = 77
P_SLOW_SIGN_SLIP = 78
P_SLOW_GROWTH = 79
P_SLOW_GROWTH_MIN = 80
P_SLOW_DV_MIN = 81
P_SLOW_CREEP_SLIP = 82
P_SLOW_SLIP_HIGH = 83
P_SLOW_DEEP_BACK_OFF = 84
P_SLOW_RISE_FRACTION = 85
P_SLOW_TAIL = 86
P_SLOW_TAIL_RISE = 87
P_SLOW_OFF_SPEED = 88
P_HOLD_LEAD = 89
N_P = 90

SIGNAL_LAYOUT = (
    ("abs_phase", "code: 0 off, 1 build, 2 hold, 3 dump", 4),
    ("ref_speed_mps", "m/s", 1),
    ("slip_est", "-", 4),
    ("wheel_accel_mps2", "m/s^2", 4),
    ("pressure_model_pa", "Pa", 4),
    ("inlet_open", "bool", 4),
    ("outlet_open", "bool", 4),
    ("gma_limit_pa", "Pa", 1),
)
SIG_PHASE, SIG_REF, SIG_SLIP, SIG_ACC, SIG_PM, SIG_IN, SIG_OUT, SIG_GMA, N_SIG = (
    sum(n for _, _, n in SIGNAL_LAYOUT[:k]) for k in range(len(SIGNAL_LAYOUT) + 1))


# --------------------------------------------------------------------------- compiled step
# Python's max(a, b) and min(a, b) return a unless b is strictly larger (smaller): the
# same choice here, for bitwise the same result with -0.0 or NaN.
@native.compiled_only
def _max(a, b):
    return b if b > a else a


@native.compiled_only
def _min(a, b):
    return b if b < a else a


@native.compiled_only
def _phase_of(st):
    if st == S_NORMAL:
        return PHASE_OFF
    if st == S_DUMP:
        return PHASE_DUMP
    if st == S_FAST or st == S_PULSE:
        return PHASE_BUILD
    return PHASE_HOLD


@native.compiled_only
def _gentle(F, P):
    """Scale of the build steps: 1 above ``low_speed_mps``, falling in proportion to the
    reference speed below it (down to ``low_speed_min_scale``)."""
    if P[P_LOW_SPEED] <= 0.0:
        return 1.0
    g = F[F_REF] / P[P_LOW_SPEED]
    if g > 1.0:
        return 1.0
    return _max(P[P_LOW_SPEED_MIN_SCALE], g)


@native.compiled_only
def _pulse_to(c, target, F, I, P, EF):
    """Open channel ``c``'s inlet long enough (whole ms, at least one) for the ECU's
    valve model ``EF`` to reach ``target`` from its present pressure."""
    src = F[F_MASTER] * EF[MF_SOURCE + c]
    now = EF[MF_PRESSURE + c]
    target = _min(target, src)
    if target <= now:
        I[I_PULSE_MS + c] = 0
        return
    t = 2.0 * (math.sqrt(src - now) - math.sqrt(src - target)) / EF[MF_K_IN]
    n = int(t / P[P_PERIOD] + 0.5)
    I[I_PULSE_MS + c] = n if n > 1 else 1
    I[I_PULSES + c] += 1


# callers pass the state as np.int64(S_...): a bare constant is a literal to numba, and
# each value would compile a specialisation of its own
@native.compiled_only
def _enter(c, state, F, I, P, EF):
    prev = I[I_STATE + c]
    I[I_STATE + c] = state
    I[I_TICKS + c] = 0
    if state == S_DUMP:
        if prev != S_HOLD_2:  # a further dump keeps the pressure that was too much
            F[F_PUNSTABLE + c] = EF[MF_PRESSURE + c]
    elif state == S_PULSE:
        I[I_PULSES + c] = 0
        F[F_STEPGAIN + c] = 1.0
        # restore most of the dumped pressure in one pulse
        pu = F[F_PUNSTABLE + c]
        now = EF[MF_PRESSURE + c]
        _pulse_to(c, now + P[P_RESTORE] * _gentle(F, P) * (pu - now), F, I, P, EF)
    elif state == S_HOLD_2:
        I[I_SEEN_PLUS_A + c] = 0


@native.compiled_only
def _low_logic(c, a_rel, slip, dv, F, I, P, EF):
    """One ECU tick of channel ``c`` in the low-speed mode: the pressure is held at a
    target below the last instability pressure, and the target only steps down. A stop
    that began below ``slow_start_mps`` is in this mode from its first build and follows
    the slow-start rules (``slow_*``, docs/abs.md 4.7)."""
    pm = EF[MF_PRESSURE + c]
    slow = F[F_V0] < P[P_SLOW_START]
    if I[I_IN_LOW + c] == 0:
        I[I_IN_LOW + c] = 1
        I[I_LOW_WAIT + c] = 0
        I[I_LOW_FAST + c] = 0
        I[I_LOW_QUIET + c] = 0
        I[I_LOW_HOLDING + c] = 0
        pu = F[F_PUNSTABLE + c]
        if I[I_STATE + c] == S_NORMAL or pu <= 0.0:
            F[F_PTARGET + c] = F[F_MASTER] * EF[MF_SOURCE + c]
            I[I_LOW_FIRST + c] = 1
        else:
            F[F_PTARGET + c] = P[P_LOW_HOLD_FRACTION] * pu
            I[I_LOW_FIRST + c] = 0
    first = slow and I[I_LOW_FIRST + c] != 0
    if first:
        # no instability yet: the master is the limit (it may still be building)
        F[F_PTARGET + c] = _max(F[F_PTARGET + c], F[F_MASTER] * EF[MF_SOURCE + c])
    v = F[F_REF] - dv
    stalled = dv > P[P_DV_MIN] and slip > P[P_STALLED_SLIP] \
        and v - F[F_VTICK + c] < P[P_STALLED_SPIN_UP] * P[P_ECU_DT]
    F[F_VTICK + c] = v
    deep = stalled or (dv > P[P_DV_MIN] and slip > P[P_SLIP_MAX])
    if slow:
        # at the speeds of a slow start the 0.5 m/s deficit of dv_min_mps is 6-50 % slip
        creeping = dv > P[P_SLOW_DV_MIN] and slip > P[P_SLOW_CREEP_SLIP] \
            and (a_rel < P[P_LOW_CREEP_A_REL] or slip > P[P_SLOW_SLIP_HIGH])
    else:
        creeping = dv > P[P_DV_MIN] and slip > P[P_LOW_SLIP] and a_rel < P[P_LOW_CREEP_A_REL]
    I[I_LOW_SIGN + c] = I[I_LOW_SIGN + c] + 1 if a_rel < P[P_MINUS_A_REL] else 0
    falling = I[I_LOW_SIGN + c] >= I[I_LOW_CONFIRM]
    holding = False
    confirmed = False
    if slow:
        # the sign only holds the pressure, and the deficit's growth over the hold
        # confirms it: a build's transient on the lagging tyre ends with a_rel back above
        # 0 (in the first build, the sign counts only past slow_sign_slip)
        if I[I_LOW_HOLDING + c] == 0:
            if falling and (not first or slip > P[P_SLOW_SIGN_SLIP]):
                I[I_LOW_HOLDING + c] = 1
                F[F_LOW_DV0 + c] = dv
        elif a_rel > P[P_RESUME_A_REL]:
            I[I_LOW_HOLDING + c] = 0
        if I[I_LOW_HOLDING + c] != 0:
            holding = True
            grow = _max(P[P_SLOW_GROWTH] * F[F_REF], P[P_SLOW_GROWTH_MIN])
            if dv > F[F_LOW_DV0 + c] + grow:
                confirmed = True
                F[F_LOW_DV0 + c] = dv  # each further growth by as much cuts again
        falling = False
    unstable = deep or creeping or falling or confirmed
    if unstable:
        I[I_LOW_FIRST + c] = 0
    if deep:
        # a wheel near lock: release it at the full dump rate (after a slow start one
        # step at a time: at 2 m/s the wheel takes ~0.1 s to spin up, sigma / V)
        if not slow:
            F[F_PTARGET + c] = _min(F[F_PTARGET + c], P[P_LOW_DEEP_BACK_OFF] * pm)
        elif pm <= F[F_PTARGET + c] + _min(P[P_LOW_TOL], 0.1 * F[F_PTARGET + c]):
            F[F_PTARGET + c] = _min(F[F_PTARGET + c], P[P_SLOW_DEEP_BACK_OFF] * pm)
        I[I_LOW_FAST + c] = 1
    elif confirmed:
        # a confirmed runaway: released at the full rate, whatever the last back-off
        F[F_PTARGET + c] = P[P_LOW_BACK_OFF] * _min(F[F_PTARGET + c], pm)
        I[I_LOW_WAIT + c] = I[I_HOLD_WAIT]
        I[I_LOW_FAST + c] = 1
        I[I_LOW_QUIET + c] = 0
    elif I[I_LOW_WAIT + c] > 0:
        I[I_LOW_WAIT + c] -= 1
    elif unstable:
        back = P[P_LOW_BACK_OFF] if falling else P[P_LOW_CREEP_BACK_OFF]
        # from the target when the pressure is still within its band above it: each
        # sign lowers the target, and a few of them then cross the band
        F[F_PTARGET + c] = back * _min(F[F_PTARGET + c], pm)
        I[I_LOW_WAIT + c] = I[I_HOLD_WAIT]
        I[I_LOW_FAST + c] = 0
        I[I_LOW_QUIET + c] = 0
    elif holding:
        I[I_LOW_QUIET + c] = 0
    else:
        # stable for a while at the target: the road may take more, try a step up
        I[I_LOW_QUIET + c] += 1
        if slow:
            every = I[I_SLOW_RISE_TICKS]
            rise = P[P_SLOW_RISE_FRACTION] if F[F_REF] > P[P_SLOW_TAIL] else P[P_SLOW_TAIL_RISE]
        else:
            every = I[I_LOW_RISE_TICKS]
            rise = P[P_LOW_RISE_FRACTION]
        if I[I_LOW_QUIET + c] >= every and pm >= F[F_PTARGET + c] - P[P_LOW_TOL]:
            I[I_LOW_QUIET + c] = 0
            F[F_PTARGET + c] += _max(rise * F[F_PTARGET + c], P[P_STEP_MIN])
    target = F[F_PTARGET + c]
    # the band, at most a tenth of the target (on ice the target is 2 bar)
    tol = _min(P[P_LOW_TOL], 0.1 * target)
    if pm > target + tol:
        I[I_STATE + c] = S_DUMP
        I[I_PULSE_MS + c] = 0
    elif holding:
        I[I_STATE + c] = S_HOLD_1
        I[I_PULSE_MS + c] = 0
    elif pm < target - tol and not unstable and first:
        # the first build of a slow start: the inlet open (the plant's build rate, as the
        # normal cycle builds) until the first instability
        I[I_STATE + c] = S_NORMAL
        I[I_PULSE_MS + c] = 0
    elif pm < target - tol and not unstable:
        if I[I_STATE + c] != S_PULSE:
            I[I_STATE + c] = S_PULSE
            I[I_TICKS + c] = 0
        I[I_TICKS + c] += 1
        if I[I_PULSE_MS + c] == 0 and I[I_TICKS + c] % I[I_PULSE_EVERY] == 1:
            step = _max(P[P_STEP_FRACTION] * target, P[P_STEP_MIN])
            _pulse_to(c, _min(target, pm + step), F, I, P, EF)
    else:
        I[I_STATE + c] = S_HOLD_1
        I[I_PULSE_MS + c] = 0


@native.compiled_only
def _logic(c, a, a_rel, slip, dv, F, I, P, EF):
    """One ECU tick of channel ``c``: wheel acceleration ``a``, the same relative to the
    car ``a_rel``, slip and speed deficit ``dv`` against the reference."""
    st = I[I_STATE + c]
    I[I_TICKS + c] += 1
    a_rel_prev = F[F_AREL + c]
    F[F_AREL + c] = a_rel
    slip_ok = dv > P[P_DV_MIN]
    # the wheel's own spin-up over the last tick, unfiltered (the filter rings past +a
    # after a wheel stops dead): a wheel deep in slip that does not spin up faster than
    # +a has not recovered
    v = F[F_REF] - dv
    stalled = slip_ok and slip > P[P_STALLED_SLIP] \
        and v - F[F_VTICK + c] < P[P_STALLED_SPIN_UP] * P[P_ECU_DT]
    F[F_VTICK + c] = v
    if st == S_NORMAL or st == S_PULSE:
        if slip_ok and slip > P[P_SLIP_MAX]:
            _enter(c, np.int64(S_DUMP), F, I, P, EF)
        elif a_rel < P[P_MINUS_A_REL] or a < P[P_MINUS_A]:
            I[I_RESUME + c] = st
            _enter(c, np.int64(S_HOLD_1), F, I, P, EF)
            F[F_DV0 + c] = dv
        elif st == S_PULSE and I[I_TICKS + c] % I[I_PULSE_EVERY] == 0:
            pm = EF[MF_PRESSURE + c]
            full = 0.98 * F[F_MASTER] * EF[MF_SOURCE + c]
            if I[I_PULSES + c] >= P[P_MAX_PULSES] or pm >= full:
                _enter(c, np.int64(S_NORMAL), F, I, P, EF)
            else:
                step = P[P_STEP_FRACTION] * _gentle(F, P) * F[F_PUNSTABLE + c]
                step = _max(step, P[P_STEP_MIN])
                if pm > P[P_STEP_GROWTH_ABOVE] * F[F_PUNSTABLE + c]:
                    # past the pressure that last made the wheel unstable and still
                    # stable: the road takes more (low to high mu), each step larger
                    F[F_STEPGAIN + c] = _min(F[F_STEPGAIN + c] * P[P_STEP_GROWTH],
                                             P[P_STEP_GAIN_MAX])
                    step *= F[F_STEPGAIN + c]
                _pulse_to(c, pm + step, F, I, P, EF)
    elif st == S_HOLD_1:
        ref = F[F_REF]
        grow = P[P_SLIP_GROWTH] * ref
        grow = _max(grow, P[P_DV_GROWTH_MIN])
        low = P[P_DV_GROWTH_LOW] / _max(1.0, ref)
        grow = _max(grow, low)
        recovering = (a_rel - a_rel_prev) > P[P_RECOVERING] * P[P_ECU_DT]
        # the deficit's growth judged where its present rate takes it within the lead (a
        # wheel diving fast is past the test by the time the valves act)
        dv_ahead = dv - P[P_HOLD_LEAD] * _min(a_rel, 0.0)
        if slip_ok and (slip > P[P_SLIP_MAX] or (dv_ahead > F[F_DV0 + c] + grow and slip > P[P_SLIP_MIN]
                                                 and not recovering)) \
                or (I[I_TOO_DEEP + c] != 0 and not recovering) \
                or (slip_ok and slip > P[P_SLIP_HOLD_MAX] and a_rel < P[P_MINUS_A_REL]
                    and a_rel < a_rel_prev):
            _enter(c, np.int64(S_DUMP), F, I, P, EF)
        elif I[I_TICKS + c] >= I[I_HOLD1_MAX] and a_rel < P[P_MINUS_A_REL] \
                and slip_ok and slip > P[P_SLIP_MIN]:
            _enter(c, np.int64(S_DUMP), F, I, P, EF)  # still running away after the whole hold: a
            # slow runaway on a flat curve that the growth test misses
        elif a_rel > P[P_RESUME_A_REL] or I[I_TICKS + c] >= I[I_HOLD1_MAX]:
            # stable: the step was a transient; go on building as before
            I[I_STATE + c] = I[I_RESUME + c]
            I[I_TICKS + c] = 0
    elif st == S_DUMP:
        a_pred = a_rel + P[P_DUMP_LEAD] * (a_rel - a_rel_prev) / P[P_ECU_DT]
        if a_pred > P[P_DUMP_END] and a > P[P_MINUS_A] and not stalled:
            _enter(c, np.int64(S_HOLD_2), F, I, P, EF)
    elif st == S_HOLD_2:
        slipping = (slip_ok and slip > P[P_SLIP_UNSTABLE]) or I[I_BEHIND + c] != 0
        if stalled:
            _enter(c, np.int64(S_DUMP), F, I, P, EF)  # not recovering: the road takes less than this
        elif a > P[P_PLUS_A_BIG]:
            _enter(c, np.int64(S_FAST), F, I, P, EF)
        elif a > P[P_PLUS_A]:
            I[I_SEEN_PLUS_A + c] = 1
        elif I[I_SEEN_PLUS_A + c] != 0:
            _enter(c, np.int64(S_PULSE), F, I, P, EF)
        elif I[I_TICKS + c] >= I[I_HOLD_WAIT]:
            if slipping and a_rel < -P[P_SETTLED]:
                _enter(c, np.int64(S_DUMP), F, I, P, EF)  # not coming back: the road takes less
            elif not slipping or a_rel < P[P_SETTLED]:
                # stable without a marked re-acceleration, or settled at the car's
                # speed (a released wheel: the reference is off)
                _enter(c, np.int64(S_PULSE), F, I, P, EF)
    elif st == S_FAST:
        if a < P[P_PLUS_A_BIG]:
            _enter(c, np.int64(S_HOLD_3), F, I, P, EF)
    elif st == S_HOLD_3 and a < P[P_PLUS_A]:
        _enter(c, np.int64(S_PULSE), F, I, P, EF)


@native.compiled_only
def _ecu(accel_x, pedal, yaw, steer, F, I, P, MI, EF, sig):
    """The ECU tick: filtered accelerations, reference speed, slips, the road's
    deceleration, the GMA limit, each channel's logic, and the published signals."""
    n = I[I_COUNT]
    I[I_COUNT] = 0
    dt = P[P_ECU_DT]
    inv_n = 1.0 / n
    started = I[I_STARTED] != 0
    for i in range(5):
        if i < 4:
            v = F[F_VSUM + i] * inv_n  # wheel speed averaged over the ECU period
            F[F_VSUM + i] = 0.0
            x = (v - F[F_VPREV + i]) / dt if started else 0.0
            F[F_VPREV + i] = v
        else:
            x = -accel_x * P[P_ACCEL_SCALE]  # vehicle deceleration D (> 0 braking)
        y = P[P_B0] * x + P[P_B1] * F[F_X1 + i] + P[P_B2] * F[F_X2 + i] \
            - P[P_A1] * F[F_Y1 + i] - P[P_A2] * F[F_Y2 + i]
        F[F_X2 + i] = F[F_X1 + i]
        F[F_X1 + i] = x
        F[F_Y2 + i] = F[F_Y1 + i]
        F[F_Y1 + i] = y
        F[F_ACC + i] = y
    decel = F[F_ACC + 4]
    vmax = -1e9
    quiet_max = False
    for i in range(4):
        q = I[I_QUIET + i] + 1 if abs(F[F_ACC + i] + decel) < P[P_QUIET_A_REL] else 0
        I[I_QUIET + i] = q
        if F[F_VPREV + i] > vmax:
            vmax = F[F_VPREV + i]
            quiet_max = q >= I[I_QUIET_TICKS]
    # reference speed: the fastest wheel, kept within margins of the measured trend
    if not started:
        I[I_STARTED] = 1
        F[F_REF] = vmax
        F[F_V0] = vmax  # a run that brakes from its first tick
    else:
        slope = decel + P[P_REF_DECEL_MARGIN]
        if slope < P[P_REF_DECEL_MIN]:
            slope = P[P_REF_DECEL_MIN]
        elif slope > P[P_REF_DECEL_MAX]:
            slope = P[P_REF_DECEL_MAX]
        lo = F[F_REF] - slope * dt
        hi = F[F_REF] - (decel - P[P_REF_RISE_MARGIN]) * dt
        if vmax < lo:
            F[F_REF] = lo
        elif vmax <= hi or quiet_max:
            F[F_REF] = vmax  # a wheel rolling steadily with the car: trust it
        else:
            F[F_REF] = hi
    ref = F[F_REF]
    den = _max(0.5, ref)
    for i in range(4):
        dv = ref - F[F_VPREV + i]
        F[F_DV + i] = dv
        F[F_SLIP + i] = dv / den

    if pedal > 0.0:
        # what the tyres give: the car's nominal air drag and rolling resistance off
        road = decel - P[P_DRAG_PER_V2] * ref * ref - P[P_ROLL_DECEL]
        F[F_DECEL_LP] += P[P_DECEL_LP_GAIN] * (road - F[F_DECEL_LP])
    else:
        F[F_DECEL_LP] = P[P_REF_DECEL_MAX]
    if pedal <= 0.0:
        F[F_V0] = ref  # until braking begins: then the stop's start speed
    off = P[P_SLOW_OFF_SPEED] if F[F_V0] < P[P_SLOW_START] else P[P_OFF_SPEED]
    active = pedal > 0.0 and ref > off
    # GMA: the limit rises at its rate, and falls back with the difference
    if P[P_GMA] != 0.0 and active:
        dp = abs(EF[MF_PRESSURE + 0] - EF[MF_PRESSURE + 1])
        lim = F[F_GMA_LIMIT] + P[P_GMA_RATE] * dt
        F[F_GMA_LIMIT] = _min(lim, dp + P[P_GMA_FREE])
        I[I_GMA_ON] = 1
    else:
        F[F_GMA_LIMIT] = P[P_GMA_FREE]
        I[I_GMA_ON] = 0
    for i in range(2):
        # the envelope of the recent peaks: up at once, down over yaw_pressure_filter_s
        pf = F[F_PFRONT + i] + P[P_YAW_PF_GAIN] * (EF[MF_PRESSURE + i] - F[F_PFRONT + i])
        F[F_PFRONT + i] = _max(pf, EF[MF_PRESSURE + i])
    if active and abs(steer) >= P[P_YAW_STEER_MAX]:
        I[I_YAW_STEERED] = 1  # the driver steers: for the rest of this stop, his heading
    elif not active:
        I[I_YAW_STEERED] = 0
    if P[P_YAW] != 0.0 and active and I[I_YAW_STEERED] == 0:
        e_r = yaw - ref * steer / P[P_WHEELBASE]
        F[F_PSI] += dt * (e_r - F[F_PSI] / P[P_YAW_LEAK])
        F[F_YAW_U] = P[P_YAW_RATE_WEIGHT] * e_r + F[F_PSI] / P[P_YAW_HEADING]
        # the heading error that would drift the car yaw_drift_free_m over the whole stop
        d_stop = F[F_V0] * F[F_V0] / (2.0 * _max(F[F_DECEL_LP], P[P_REF_DECEL_MIN]))
        F[F_YAW_DB] = _max(P[P_YAW_DEADBAND],
                           P[P_YAW_FREE] / (_max(d_stop, 1.0) * P[P_YAW_HEADING]))
        I[I_YAW_ON] = 1
    else:
        F[F_PSI] = 0.0
        F[F_YAW_U] = 0.0
        I[I_YAW_ON] = 0
    nch = I[I_CHANNELS]
    for c in range(nch):
        if nch == 3 and c == 2:
            j = 2 if F[F_VPREV + 2] <= F[F_VPREV + 3] else 3  # select-low: the slower rear wheel
        else:
            j = c
        if c >= 2 and P[P_REAR_FOLLOWS] != 0.0:
            low_mu = F[F_DECEL_LP] < P[P_REAR_LOW_MU_DECEL] and ref > P[P_REAR_FOLLOWS_MIN_SPEED]
            ex = F[F_VPREV + j - 2] - F[F_VPREV + j]
            I[I_BEHIND + c] = 1 if low_mu and ex > _max(P[P_REAR_EXCESS] * ref,
                                                         P[P_REAR_EXCESS_MIN]) else 0
            I[I_TOO_DEEP + c] = 1 if low_mu and ex > _max(P[P_REAR_EXCESS_DUMP] * ref,
                                                           P[P_REAR_EXCESS_DUMP_MIN]) else 0
        if active and (I[I_IN_LOW + c] != 0 or ref < P[P_LOW_MODE_SPEED]
                       or F[F_V0] < P[P_SLOW_START]):
            _low_logic(c, F[F_ACC + j] + decel, F[F_SLIP + j], F[F_DV + j], F, I, P, EF)
        elif active:
            _logic(c, F[F_ACC + j], F[F_ACC + j] + decel, F[F_SLIP + j], F[F_DV + j],
                   F, I, P, EF)
        else:
            I[I_STATE + c] = S_NORMAL
            I[I_TICKS + c] = 0
            I[I_IN_LOW + c] = 0

    for i in range(4):
        c = i if (nch == 4 or i < 2) else 2
        sig[SIG_PHASE + i] = _phase_of(I[I_STATE + c])
        sig[SIG_SLIP + i] = F[F_SLIP + i]
        sig[SIG_ACC + i] = F[F_ACC + i]
        sig[SIG_PM + i] = EF[MF_PRESSURE + i]
        sig[SIG_IN + i] = 1.0 if MI[MI_IN_OPEN + i] != 0 else 0.0
        sig[SIG_OUT + i] = 1.0 if MI[MI_OUT_OPEN + i] != 0 else 0.0
    sig[SIG_REF] = ref
    sig[SIG_GMA] = F[F_GMA_LIMIT]


@native.compiled_only
def _drive_valves(F, I, P, MI, EF, EI):
    """This call's valve commands, from each channel's state; a build pulse keeps the
    inlet open for its remaining whole milliseconds. The ECU's model gets the same."""
    nch = I[I_CHANNELS]
    for c in range(nch):
        st = I[I_STATE + c]
        if st == S_NORMAL or st == S_FAST:
            i_open, o_open = 1, 0
        elif st == S_DUMP:
            i_open = 0
            # the low-speed mode dumps in short openings (a slower dump)
            o_open = 1 if I[I_IN_LOW + c] == 0 or I[I_LOW_FAST + c] != 0 \
                or I[I_COUNT] < P[P_LOW_DUMP_MS] else 0
        elif st == S_PULSE:
            o_open = 0
            left = I[I_PULSE_MS + c]
            if left > 0:
                i_open = 1
                I[I_PULSE_MS + c] = left - 1
            else:
                i_open = 0
        else:  # holds
            i_open, o_open = 0, 0
        MI[MI_IN_CMD + c] = i_open
        MI[MI_OUT_CMD + c] = o_open
    if I[I_GMA_ON] != 0:
        hi = 0 if EF[MF_PRESSURE + 0] > EF[MF_PRESSURE + 1] else 1
        if EF[MF_PRESSURE + hi] - EF[MF_PRESSURE + 1 - hi] >= F[F_GMA_LIMIT]:
            MI[MI_IN_CMD + hi] = 0  # GMA: the high-pressure front wheel waits
    if I[I_YAW_ON] != 0:
        u = F[F_YAW_U]
        d = P[P_YAW_GAIN] * (abs(u) - F[F_YAW_DB])
        if d > 0.0:
            # more brake on the left yaws the car left (u > 0): cap the front wheel on
            # the side it turns towards below the other one
            side = 0 if u > 0.0 else 1
            cap = F[F_PFRONT + 1 - side] - _min(d, P[P_YAW_MAX])
            pm = EF[MF_PRESSURE + side]
            if pm > cap:
                MI[MI_IN_CMD + side] = 0
                # held at the cap as the low-speed mode holds a wheel at its target: the
                # same hold band and dump pulse (low_mode_tol_pa, low_mode_dump_ms), one
                # setting for the valves' way of holding a pressure, retuned together
                if pm > cap + P[P_LOW_TOL] and I[I_COUNT] < P[P_LOW_DUMP_MS]:
                    MI[MI_OUT_CMD + side] = 1
    if nch == 3:
        MI[MI_IN_CMD + 3] = MI[MI_IN_CMD + 2]
        MI[MI_OUT_CMD + 3] = MI[MI_OUT_CMD + 2]
    for i in range(4):
        EI[MI_IN_CMD + i] = MI[MI_IN_CMD + i]
        EI[MI_OUT_CMD + i] = MI[MI_OUT_CMD + i]


@numba.njit(cache=True)
def abs_step(w, wo, master, accel_x, pedal, yaw, steer, cal, co, mot, mo, F, I, P, sig):
    """One controller call (1 ms): wheel speeds ``w[wo:wo + 4]`` (rad/s), the master
    pressure sensor, the accelerometer and the pedal pressure in; the plant unit's mean
    caliper pressures to ``cal[co:co + 4]`` and zero motor torques to ``mot[mo:mo + 4]``.
    ``F``, ``I``: the ECU's state and, after it, the two valve units' (the plant's and the
    ECU's model of it); ``P``: the calibration; ``sig``: the signals."""
    MF = F[F_MOD:F_MOD + N_MF]
    EF = F[F_MODEL:F_MODEL + N_MF]
    MI = I[N_I:N_I + I[I_MOD_N]]
    EI = I[I[I_MODEL]:I[I_MODEL] + I[I_MODEL_N]]
    r = P[P_RADIUS]
    for i in range(4):
        F[F_VSUM + i] += w[wo + i] * r
    F[F_MASTER] = master
    I[I_COUNT] += 1
    if I[I_COUNT] >= I[I_ECU_EVERY]:
        _ecu(accel_x, pedal, yaw, steer, F, I, P, MI, EF, sig)
    _drive_valves(F, I, P, MI, EF, EI)
    modulator_step(P[P_PERIOD], master, EF, EI)
    modulator_step(P[P_PERIOD], master, MF, MI)
    for i in range(4):
        cal[co + i] = MF[MF_MEAN + i]
        mot[mo + i] = 0.0


# the context array of the compiled step: address and size of each array
X_F, X_I, X_P = 0, 2, 4
X_NSIG = 6
N_X = 7


def _native(sens, cmd, sig, ctx):  # pragma: no cover - compiled
    # the compiled path never has a booster fault (only a booster other than the model's
    # reports one, and such a run takes the Python path with its motor fallback): S_FAULT
    # is not read
    c = numba.carray(ctx, N_X)
    s = numba.carray(sens, native_step.N_SENSORS)
    k = numba.carray(cmd, native_step.N_COMMANDS)
    # the offsets as np.int64, not literals: the same specialisation of abs_step as step()'s
    wo, co, mo = (np.int64(native_step.S_WHEEL), np.int64(native_step.K_CALIPER),
                  np.int64(native_step.K_MOTOR))
    master, accel, pedal = (s[native_step.S_BOOSTER], s[native_step.S_ACCEL],
                            s[native_step.S_PEDAL])
    yaw, steer = s[native_step.S_YAW], s[native_step.S_STEER]
    f = native.f64_array_1d(c[X_F], (c[X_F + 1],))
    i = native.i64_array_1d(c[X_I], (c[X_I + 1],))
    p = native.f64_array_1d(c[X_P], (c[X_P + 1],))
    g = numba.carray(sig, c[X_NSIG])
    # the try holds the one call, its arguments made before it (none of them can raise):
    # on Python 3.11 numba splits a try's code at each instruction that could, and the
    # argument expressions inside it cost 2-3 s of the cold compile
    try:
        abs_step(s, wo, master, accel, pedal, yaw, steer, k, co, k, mo, f, i, p, g)
    except Exception:  # a cfunc cannot raise: the loop stops the run (K_ERROR)
        k[native_step.K_ERROR] = 1.0
    k[native_step.K_BOOSTER] = s[native_step.S_PEDAL]


_native_cfunc: list = [None]


def _native_compiled():
    if _native_cfunc[0] is None:
        _native_cfunc[0] = native_step.compile_step(_native)
    return _native_cfunc[0]


_POSITIVE = ("yaw_heading_time_s", "yaw_leak_s")
"""Options the kernel divides by."""
_NOT_NEGATIVE = ("yaw_gain_pa_per_rad_s", "yaw_rate_weight", "yaw_deadband_rad_s",
                 "yaw_drift_free_m", "yaw_max_pa", "yaw_steer_max_rad",
                 "yaw_pressure_filter_s", "low_mode_confirm_s", "low_mode_tol_pa",
                 "low_mode_slip", "hold_growth_lead_s", "slow_growth", "slow_growth_min_mps",
                 "slow_dv_min_mps", "slow_rise_fraction", "slow_tail_rise", "slow_start_mps",
                 "slow_off_speed_mps", "slow_tail_mps", "slow_rise_s")
_FRACTIONS = (("low_mode_creep_back_off", 0.0, 1.0), ("slip_hold_max", 0.0, 1.0),
              ("slow_deep_back_off", 0.0, 1.0), ("slow_sign_slip", 0.0, 1.0),
              ("slow_creep_slip", 0.0, 1.0), ("slow_slip_high", 0.0, 1.0))
"""(option, lowest (excluded), highest): what the low-speed creep rule and the slip
ceiling can work with."""


def _check_params(p: AbsParams) -> None:
    """:class:`InputError` naming the option for a value the kernel cannot run with (a
    division by zero, a negative time or gain) before the run starts."""
    for name in _POSITIVE:
        v = getattr(p, name)
        if not v > 0.0:
            raise InputError(f"controller.{name}: must be > 0, got {v:g}")
    for name in _NOT_NEGATIVE:
        v = getattr(p, name)
        if not v >= 0.0:
            raise InputError(f"controller.{name}: must be >= 0, got {v:g}")
    for name, lo, hi in _FRACTIONS:
        v = getattr(p, name)
        if not lo < v <= hi:
            raise InputError(f"controller.{name}: must be in ({lo:g}, {hi:g}], got {v:g}")
    if not 0.0 <= p.accel_pitch_fraction <= 0.5:
        raise InputError(f"controller.accel_pitch_fraction: must be in [0, 0.5], got "
                         f"{p.accel_pitch_fraction:g}")


class AbsController(Controller):
    """Four-channel ABS: ECU logic every ``ecu_period_s`` (5 ms), hydraulic modulator
    every call (``period_s`` = 1 ms). See the module docstring and ``docs/abs.md``.

    ``modulator`` is the plant's hydraulic unit; ``ecu_model`` the valve model the ECU
    calibrates with (nominal values; the same as the plant's unless given apart), which
    it runs on its own commands and the master pressure sensor to know roughly what
    pressure it holds.
    """

    name = "abs"
    period_s = 0.001
    signal_layout = SIGNAL_LAYOUT

    @classmethod
    def from_options(cls, options: dict) -> AbsController:
        """The scenario's ``[controller]`` options: fields of :class:`AbsParams`, and of
        the valve unit as ``modulator.FIELD`` (:class:`ModulatorParams`)."""
        mod = {k.split(".", 1)[1]: v for k, v in options.items() if k.startswith("modulator.")}
        own = {k: v for k, v in options.items() if not k.startswith("modulator.")}
        return cls(params=dataclass_options(AbsParams, own, "controller"),
                   modulator=dataclass_options(ModulatorParams, mod, "controller.modulator"))

    def options(self) -> dict:
        out = changed_fields(self.params)
        out.update({f"modulator.{k}": v for k, v in changed_fields(self.modulator_params).items()})
        return out

    def __init__(self, params: AbsParams | None = None, modulator: ModulatorParams | None = None,
                 ecu_model: ModulatorParams | None = None):
        super().__init__()
        self.params = params or AbsParams()
        _check_params(self.params)
        self.modulator_params = modulator or ModulatorParams()
        self.ecu_model_params = ecu_model or self.modulator_params
        self.modulator = HydraulicModulator(self.modulator_params)
        self.model = HydraulicModulator(self.ecu_model_params)
        self.state = np.zeros(N_F)  # the float state (F_* slots), set by reset
        self.istate = np.zeros(N_I, dtype=np.int64)  # the int state (I_* slots), set by reset
        self.prm = np.zeros(N_P)  # its calibration (P_* slots), set by reset
        self._native_ctx = None

    # ------------------------------------------------------------------ setup
    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        p = self.params
        ratio = ctx.vehicle.brake.rear_pressure_ratio
        src = (1.0, 1.0, ratio, ratio)
        self.modulator = HydraulicModulator(self.modulator_params, src)
        self.modulator.reset(self.period_s)
        self.model = HydraulicModulator(self.ecu_model_params, src)
        self.model.reset(self.period_s)
        self.radius = float(ctx.rolling_radius_m)
        n = p.ecu_period_s / self.period_s
        ecu_every = round(n)
        if ecu_every < 1 or abs(n - ecu_every) > 1e-6:
            raise InputError(
                f"abs.ecu_period_s: must be a whole number of controller periods "
                f"({self.period_s * 1e3:g} ms), got {p.ecu_period_s * 1e3:g} ms")
        ecu_dt = ecu_every * self.period_s
        filt = _Butter2(p.accel_filter_hz, ecu_dt)
        ch = ctx.vehicle.chassis
        q = self.prm
        q[P_RADIUS] = self.radius
        q[P_PERIOD] = self.period_s
        q[P_ECU_DT] = ecu_dt
        q[P_B0], q[P_B1], q[P_B2], q[P_A1], q[P_A2] = filt.b0, filt.b1, filt.b2, filt.a1, filt.a2
        q[P_MINUS_A] = p.minus_a_mps2
        q[P_MINUS_A_REL] = p.minus_a_rel_mps2
        q[P_PLUS_A] = p.plus_a_mps2
        q[P_PLUS_A_BIG] = p.plus_A_mps2
        q[P_SLIP_GROWTH] = p.slip_growth
        q[P_DV_GROWTH_MIN] = p.dv_growth_min_mps
        q[P_DV_GROWTH_LOW] = p.dv_growth_low_speed_m2s2
        q[P_RECOVERING] = p.recovering_rate_mps3
        q[P_SLIP_MIN] = p.slip_min
        q[P_RESUME_A_REL] = p.resume_a_rel_mps2
        q[P_SLIP_MAX] = p.slip_max
        q[P_SLIP_HOLD_MAX] = p.slip_hold_max
        q[P_ACCEL_SCALE] = 1.0 / (1.0 + p.accel_pitch_fraction)
        q[P_DV_MIN] = p.dv_min_mps
        q[P_DUMP_END] = p.dump_end_a_rel_mps2
        q[P_DUMP_LEAD] = p.dump_end_lead_s
        q[P_SETTLED] = p.settled_a_rel_mps2
        q[P_SLIP_UNSTABLE] = p.slip_unstable
        q[P_STALLED_SLIP] = p.stalled_slip
        q[P_STALLED_SPIN_UP] = p.stalled_spin_up_mps2
        q[P_RESTORE] = p.restore_fraction
        q[P_STEP_FRACTION] = p.step_fraction
        q[P_STEP_MIN] = p.step_min_pa
        q[P_STEP_GROWTH] = p.step_growth
        q[P_STEP_GROWTH_ABOVE] = p.step_growth_above
        q[P_STEP_GAIN_MAX] = p.step_gain_max
        q[P_MAX_PULSES] = p.max_pulses  # compared with an int count: exact as a float
        q[P_LOW_SPEED] = p.low_speed_mps
        q[P_LOW_SPEED_MIN_SCALE] = p.low_speed_min_scale
        q[P_LOW_MODE_SPEED] = p.low_mode_speed_mps
        q[P_LOW_HOLD_FRACTION] = p.low_mode_hold_fraction
        q[P_LOW_BACK_OFF] = p.low_mode_back_off
        q[P_LOW_DEEP_BACK_OFF] = p.low_mode_deep_back_off
        q[P_LOW_DUMP_MS] = p.low_mode_dump_ms
        q[P_LOW_RISE_FRACTION] = p.low_mode_rise_fraction
        q[P_LOW_TOL] = p.low_mode_tol_pa
        q[P_LOW_SLIP] = p.low_mode_slip
        q[P_SLOW_START] = p.slow_start_mps
        q[P_SLOW_SIGN_SLIP] = p.slow_sign_slip
        q[P_SLOW_GROWTH] = p.slow_growth
        q[P_SLOW_GROWTH_MIN] = p.slow_growth_min_mps
        q[P_SLOW_DV_MIN] = p.slow_dv_min_mps
        q[P_SLOW_CREEP_SLIP] = p.slow_creep_slip
        q[P_SLOW_SLIP_HIGH] = p.slow_slip_high
        q[P_SLOW_DEEP_BACK_OFF] = p.slow_deep_back_off
        q[P_SLOW_RISE_FRACTION] = p.slow_rise_fraction
        q[P_SLOW_TAIL] = p.slow_tail_mps
        q[P_SLOW_TAIL_RISE] = p.slow_tail_rise
        q[P_SLOW_OFF_SPEED] = p.slow_off_speed_mps
        q[P_HOLD_LEAD] = p.hold_growth_lead_s
        q[P_YAW] = 1.0 if p.yaw_control else 0.0
        q[P_YAW_GAIN] = p.yaw_gain_pa_per_rad_s
        q[P_YAW_HEADING] = p.yaw_heading_time_s
        q[P_YAW_LEAK] = p.yaw_leak_s
        q[P_YAW_DEADBAND] = p.yaw_deadband_rad_s
        q[P_YAW_MAX] = p.yaw_max_pa
        q[P_WHEELBASE] = ch.wheelbase_m
        q[P_YAW_RATE_WEIGHT] = p.yaw_rate_weight
        q[P_YAW_PF_GAIN] = ecu_dt / (p.yaw_pressure_filter_s + ecu_dt)
        q[P_YAW_FREE] = p.yaw_drift_free_m
        q[P_YAW_STEER_MAX] = p.yaw_steer_max_rad
        q[P_LOW_CREEP_A_REL] = p.low_mode_creep_a_rel_mps2
        q[P_LOW_CREEP_BACK_OFF] = p.low_mode_creep_back_off
        q[P_REF_DECEL_MARGIN] = p.ref_decel_margin_mps2
        q[P_REF_RISE_MARGIN] = p.ref_rise_margin_mps2
        q[P_QUIET_A_REL] = p.quiet_a_rel_mps2
        q[P_REF_DECEL_MIN] = p.ref_decel_min_mps2
        q[P_REF_DECEL_MAX] = p.ref_decel_max_mps2
        q[P_OFF_SPEED] = p.off_speed_mps
        q[P_GMA] = 1.0 if p.gma else 0.0
        q[P_GMA_FREE] = p.gma_free_pa
        q[P_GMA_RATE] = p.gma_rate_pa_s
        q[P_REAR_FOLLOWS] = 1.0 if p.rear_follows_front else 0.0
        q[P_REAR_LOW_MU_DECEL] = p.rear_low_mu_decel_mps2
        q[P_REAR_FOLLOWS_MIN_SPEED] = p.rear_follows_min_speed_mps
        q[P_REAR_EXCESS] = p.rear_excess
        q[P_REAR_EXCESS_MIN] = p.rear_excess_min_mps
        q[P_REAR_EXCESS_DUMP] = p.rear_excess_dump
        q[P_REAR_EXCESS_DUMP_MIN] = p.rear_excess_dump_min_mps
        q[P_DRAG_PER_V2] = 0.5 * ch.air_density_kgm3 * ch.drag_coefficient * ch.frontal_area_m2 \
            / ch.mass_kg
        q[P_ROLL_DECEL] = ctx.vehicle.tire.rolling_resistance * GRAVITY_MPS2
        q[P_DECEL_LP_GAIN] = ecu_dt / (p.rear_low_mu_filter_s + ecu_dt)
        # the ECU's state, then the two units' (which go on in these arrays)
        n_mod, n_model = self.modulator.m.size, self.model.m.size
        f = self.state = np.zeros(N_F)
        m = self.istate = np.zeros(N_I + n_mod + n_model, dtype=np.int64)
        self.modulator.bind(f[F_MOD:F_MOD + N_MF], m[N_I:N_I + n_mod])
        self.model.bind(f[F_MODEL:F_MODEL + N_MF], m[N_I + n_mod:])
        m[I_MOD_N] = n_mod
        m[I_MODEL] = N_I + n_mod
        m[I_MODEL_N] = n_model
        m[I_STATE:I_STATE + 4] = S_NORMAL
        m[I_RESUME:I_RESUME + 4] = S_NORMAL
        f[F_STEPGAIN:F_STEPGAIN + 4] = 1.0
        f[F_DECEL_LP] = p.ref_decel_max_mps2
        f[F_GMA_LIMIT] = p.gma_free_pa
        m[I_ECU_EVERY] = ecu_every
        m[I_PULSE_EVERY] = max(1, round(p.pulse_period_s / p.ecu_period_s))
        m[I_HOLD_WAIT] = max(1, round(p.hold_wait_s / p.ecu_period_s))
        m[I_HOLD1_MAX] = max(1, round(p.hold_confirm_max_s / p.ecu_period_s))
        m[I_QUIET_TICKS] = max(1, round(p.quiet_s / p.ecu_period_s))
        m[I_LOW_RISE_TICKS] = max(1, round(p.low_mode_rise_s / p.ecu_period_s))
        m[I_SLOW_RISE_TICKS] = max(1, round(p.slow_rise_s / p.ecu_period_s))
        m[I_LOW_CONFIRM] = max(1, round(p.low_mode_confirm_s / p.ecu_period_s))
        m[I_CHANNELS] = 3 if p.rear_select_low else 4
        self._native_ctx = None
        self._motor_fallback = MotorFallback(ctx, self.period_s)  # booster_fault (hil)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the step before the run's clock starts,
        on scratch copies of the state."""
        w = np.full(4, 10.0)
        out = np.zeros(4)
        abs_step(w, 0, 0.0, 0.0, 0.0, 0.0, 0.0, out, 0, out, 0, self.state.copy(),
                 self.istate.copy(),
                 self.prm, np.zeros(self.signals.size))

    # ------------------------------------------------------------------ every call
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        mt = cmd.motor_torque_cmd_nm
        abs_step(sensors.wheel_speed_rad_s, 0, float(sensors.booster_pressure_pa),
                 float(sensors.accel_x_mps2), float(sensors.pedal_pressure_pa),
                 float(sensors.yaw_rate_rad_s), float(sensors.steer_angle_rad),
                 cmd.caliper_pressure_pa, 0, mt, 0, self.state, self.istate, self.prm,
                 self.signals)
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        if sensors.booster_fault:  # booster not to be trusted (hil): the motors help
            self._motor_fallback.step(t_s, sensors, mt)

    def native_step(self):
        """:func:`abs_step` as a cfunc of :data:`mjcoop.sim.native_step.SIGNATURE`, on this
        controller's arrays (their addresses in the context array, which it keeps)."""
        arrays = (self.state, self.istate, self.prm)
        ctx = np.zeros(N_X, dtype=np.int64)
        for k, a in enumerate(arrays):
            ctx[2 * k] = a.ctypes.data
            ctx[2 * k + 1] = a.size
        ctx[X_NSIG] = self.signals.size
        self._native_ctx = ctx  # the arrays themselves live as long as the controller
        return _native_compiled().address, ctx
