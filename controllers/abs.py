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
a wheel past the car (4.4); and a stable wheel whose pressure has passed the last
instability pressure builds in growing steps (a step from low to high mu, 4.5).

Phase codes published in ``abs_phase`` (per wheel): 0 off (not controlling: inlet open,
outlet closed, the caliper follows the master), 1 build (restore pulse, stepped build or
fast build), 2 hold (both valves closed), 3 dump (outlet open). Rear channels with
select-low share one phase.

``docs/abs.md`` describes the model, the logic, the thresholds and their tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.modulator import HydraulicModulator, ModulatorParams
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
_PHASE_OF = (PHASE_OFF, PHASE_HOLD, PHASE_DUMP, PHASE_HOLD, PHASE_BUILD, PHASE_HOLD, PHASE_BUILD)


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
    low_mode_rise_s: float = 0.3
    low_mode_rise_fraction: float = 0.03
    """After ``low_mode_rise_s`` without instability the target rises by this fraction."""
    low_mode_tol_pa: float = 0.3 * BAR
    """Pressure band around the target in which the valves hold."""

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
    ref_decel_min_mps2: float = 0.5
    ref_decel_max_mps2: float = 1.3 * GRAVITY_MPS2

    # --- scope
    off_speed_mps: float = 1.5
    """Below this reference speed the ABS stops controlling (the car is nearly stopped)."""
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
    signal_layout = (
        ("abs_phase", "code: 0 off, 1 build, 2 hold, 3 dump", 4),
        ("ref_speed_mps", "m/s", 1),
        ("slip_est", "-", 4),
        ("wheel_accel_mps2", "m/s^2", 4),
        ("pressure_model_pa", "Pa", 4),
        ("inlet_open", "bool", 4),
        ("outlet_open", "bool", 4),
        ("gma_limit_pa", "Pa", 1),
    )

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
        self.modulator_params = modulator or ModulatorParams()
        self.ecu_model_params = ecu_model or self.modulator_params
        self.modulator = HydraulicModulator(self.modulator_params)
        self.model = HydraulicModulator(self.ecu_model_params)
        sl = self.signal_slices()
        self._sig_phase = sl["abs_phase"][0].start
        self._sig_ref = sl["ref_speed_mps"][0].start
        self._sig_slip = sl["slip_est"][0].start
        self._sig_acc = sl["wheel_accel_mps2"][0].start
        self._sig_pm = sl["pressure_model_pa"][0].start
        self._sig_in = sl["inlet_open"][0].start
        self._sig_out = sl["outlet_open"][0].start
        self._sig_gma = sl["gma_limit_pa"][0].start
        # per wheel (index 4: the accelerometer through the same filter)
        self._v_sum = [0.0] * 4
        self._v_prev = [0.0] * 4
        self._x1 = [0.0] * 5
        self._x2 = [0.0] * 5
        self._y1 = [0.0] * 5
        self._y2 = [0.0] * 5
        self._acc = [0.0] * 5
        self._slip = [0.0] * 4
        self._dv = [0.0] * 4
        # per control channel (0 fl, 1 fr, 2 rear [select-low] or 2 rl, 3 rr)
        self._state = [S_NORMAL] * 4
        self._resume = [S_NORMAL] * 4
        self._ticks = [0] * 4
        self._pulses = [0] * 4
        self._pulse_ms = [0] * 4
        self._seen_plus_a = [False] * 4
        self._dv0 = [0.0] * 4
        self._arel_prev = [0.0] * 4
        self._v_prev_tick = [0.0] * 4
        self._p_target = [0.0] * 4
        self._in_low = [False] * 4
        self._low_wait = [0] * 4
        self._low_fast = [False] * 4
        self._low_quiet = [0] * 4
        self._step_gain = [1.0] * 4
        self._p_unstable = [0.0] * 4
        self._quiet = [0] * 4
        self._behind = [False] * 4  # rear channel slower than its front wheel
        self._too_deep = [False] * 4  # ...by the dump margin
        self._gma_limit = 0.0  # allowed front left/right pressure difference, Pa
        self._gma_on = False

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
        self._ecu_every = round(n)
        if self._ecu_every < 1 or abs(n - self._ecu_every) > 1e-6:
            raise InputError(
                f"abs.ecu_period_s: must be a whole number of controller periods "
                f"({self.period_s * 1e3:g} ms), got {p.ecu_period_s * 1e3:g} ms")
        self._ecu_dt = self._ecu_every * self.period_s
        self._pulse_every = max(1, round(p.pulse_period_s / p.ecu_period_s))
        self._hold_wait = max(1, round(p.hold_wait_s / p.ecu_period_s))
        self._hold1_max = max(1, round(p.hold_confirm_max_s / p.ecu_period_s))
        self._filt = _Butter2(p.accel_filter_hz, self._ecu_dt)
        self._count = 0
        self._started = False
        self._ref = 0.0
        self._master = 0.0
        for lst in (self._v_sum, self._v_prev, self._x1, self._x2, self._y1, self._y2,
                    self._acc, self._slip, self._dv, self._dv0, self._arel_prev,
                    self._v_prev_tick, self._p_target, self._p_unstable):
            for i in range(len(lst)):
                lst[i] = 0.0
        for i in range(4):
            self._state[i] = S_NORMAL
            self._resume[i] = S_NORMAL
            self._ticks[i] = 0
            self._pulses[i] = 0
            self._pulse_ms[i] = 0
            self._seen_plus_a[i] = False
            self._quiet[i] = 0
            self._behind[i] = False
            self._too_deep[i] = False
            self._in_low[i] = False
            self._low_wait[i] = 0
            self._low_fast[i] = False
            self._low_quiet[i] = 0
        self._quiet_ticks = max(1, round(p.quiet_s / p.ecu_period_s))
        self._low_rise_ticks = max(1, round(p.low_mode_rise_s / p.ecu_period_s))
        self._quiet_ticks = max(1, round(p.quiet_s / p.ecu_period_s))
        self._decel_lp = p.ref_decel_max_mps2
        self._gma_limit = p.gma_free_pa
        self._gma_on = False
        ch = ctx.vehicle.chassis
        self._drag_per_v2 = 0.5 * ch.air_density_kgm3 * ch.drag_coefficient * ch.frontal_area_m2 \
            / ch.mass_kg
        self._roll_decel = ctx.vehicle.tire.rolling_resistance * GRAVITY_MPS2
        self._decel_lp_gain = self._ecu_dt / (p.rear_low_mu_filter_s + self._ecu_dt)
        self._channels = 3 if p.rear_select_low else 4
        self._motor_fallback = MotorFallback(ctx, self.period_s)  # booster_fault (hil)

    # ------------------------------------------------------------------ every call
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        w = sensors.wheel_speed_rad_s
        r = self.radius
        vs = self._v_sum
        vs[0] += float(w[0]) * r
        vs[1] += float(w[1]) * r
        vs[2] += float(w[2]) * r
        vs[3] += float(w[3]) * r
        master = float(sensors.booster_pressure_pa)
        self._master = master
        self._count += 1
        if self._count >= self._ecu_every:
            self._ecu(sensors)
        self._drive_valves()
        self.model.step(self.period_s, master)
        mod = self.modulator
        mod.step(self.period_s, master)
        cp = cmd.caliper_pressure_pa
        mp = mod.mean_pressure
        cp[0] = mp[0]
        cp[1] = mp[1]
        cp[2] = mp[2]
        cp[3] = mp[3]
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        mt = cmd.motor_torque_cmd_nm
        if sensors.booster_fault:  # booster not to be trusted (hil): the motors help
            self._motor_fallback.step(t_s, sensors, mt)
        else:
            mt[0] = mt[1] = mt[2] = mt[3] = 0.0

    def _drive_valves(self) -> None:
        """This call's valve commands, from each channel's state; a build pulse keeps the
        inlet open for its remaining whole milliseconds. The ECU's model gets the same."""
        mod, mdl = self.modulator, self.model
        inl, out = mod.inlet_cmd, mod.outlet_cmd
        nch = self._channels
        for c in range(nch):
            st = self._state[c]
            if st == S_NORMAL or st == S_FAST:
                i_open, o_open = True, False
            elif st == S_DUMP:
                i_open = False
                # the low-speed mode dumps in short openings (a slower dump)
                o_open = not self._in_low[c] or self._low_fast[c] \
                    or self._count < self.params.low_mode_dump_ms
            elif st == S_PULSE:
                o_open = False
                left = self._pulse_ms[c]
                if left > 0:
                    i_open = True
                    self._pulse_ms[c] = left - 1
                else:
                    i_open = False
            else:  # holds
                i_open, o_open = False, False
            inl[c] = i_open
            out[c] = o_open
        if self._gma_on:
            pm = mdl.pressure
            hi = 0 if pm[0] > pm[1] else 1
            if pm[hi] - pm[1 - hi] >= self._gma_limit:
                inl[hi] = False  # GMA: the high-pressure front wheel waits
        if nch == 3:
            inl[3] = inl[2]
            out[3] = out[2]
        m_in, m_out = mdl.inlet_cmd, mdl.outlet_cmd
        for i in range(4):
            m_in[i] = inl[i]
            m_out[i] = out[i]

    # ------------------------------------------------------------------ ECU tick
    def _ecu(self, sensors: Sensors) -> None:
        p = self.params
        n = self._count
        self._count = 0
        dt = self._ecu_dt
        inv_n = 1.0 / n
        vs, vp, acc = self._v_sum, self._v_prev, self._acc
        x1, x2, y1, y2 = self._x1, self._x2, self._y1, self._y2
        f = self._filt
        started = self._started
        for i in range(5):
            if i < 4:
                v = vs[i] * inv_n  # wheel speed averaged over the ECU period
                vs[i] = 0.0
                x = (v - vp[i]) / dt if started else 0.0
                vp[i] = v
            else:
                x = -float(sensors.accel_x_mps2)  # vehicle deceleration D (> 0 braking)
            y = f.b0 * x + f.b1 * x1[i] + f.b2 * x2[i] - f.a1 * y1[i] - f.a2 * y2[i]
            x2[i] = x1[i]
            x1[i] = x
            y2[i] = y1[i]
            y1[i] = y
            acc[i] = y
        decel = acc[4]
        vmax = -1e9
        quiet_max = False
        quiet = self._quiet
        for i in range(4):
            q = quiet[i] + 1 if abs(acc[i] + decel) < p.quiet_a_rel_mps2 else 0
            quiet[i] = q
            if vp[i] > vmax:
                vmax = vp[i]
                quiet_max = q >= self._quiet_ticks
        # reference speed: the fastest wheel, kept within margins of the measured trend
        if not started:
            self._started = True
            self._ref = vmax
        else:
            slope = decel + p.ref_decel_margin_mps2
            if slope < p.ref_decel_min_mps2:
                slope = p.ref_decel_min_mps2
            elif slope > p.ref_decel_max_mps2:
                slope = p.ref_decel_max_mps2
            lo = self._ref - slope * dt
            hi = self._ref - (decel - p.ref_rise_margin_mps2) * dt
            if vmax < lo:
                self._ref = lo
            elif vmax <= hi or quiet_max:
                self._ref = vmax  # a wheel rolling steadily with the car: trust it
            else:
                self._ref = hi
        ref = self._ref
        den = max(0.5, ref)
        for i in range(4):
            dv = ref - vp[i]
            self._dv[i] = dv
            self._slip[i] = dv / den

        if sensors.pedal_pressure_pa > 0.0:
            # what the tyres give: the car's nominal air drag and rolling resistance off
            road = decel - self._drag_per_v2 * ref * ref - self._roll_decel
            self._decel_lp += self._decel_lp_gain * (road - self._decel_lp)
        else:
            self._decel_lp = p.ref_decel_max_mps2
        active = sensors.pedal_pressure_pa > 0.0 and ref > p.off_speed_mps
        # GMA: the limit rises at its rate, and falls back with the difference
        if p.gma and active:
            pm = self.model.pressure
            dp = abs(pm[0] - pm[1])
            lim = self._gma_limit + p.gma_rate_pa_s * dt
            self._gma_limit = min(lim, dp + p.gma_free_pa)
            self._gma_on = True
        else:
            self._gma_limit = p.gma_free_pa
            self._gma_on = False
        nch = self._channels
        for c in range(nch):
            if nch == 3 and c == 2:
                j = 2 if vp[2] <= vp[3] else 3  # select-low: the slower rear wheel rules
            else:
                j = c
            if c >= 2 and p.rear_follows_front:
                low_mu = self._decel_lp < p.rear_low_mu_decel_mps2 \
                    and ref > p.rear_follows_min_speed_mps
                ex = vp[j - 2] - vp[j]
                self._behind[c] = low_mu and ex > max(p.rear_excess * ref, p.rear_excess_min_mps)
                self._too_deep[c] = low_mu and ex > max(p.rear_excess_dump * ref,
                                                        p.rear_excess_dump_min_mps)
            if active and (self._in_low[c] or ref < p.low_mode_speed_mps):
                self._low_logic(c, acc[j] + decel, self._slip[j], self._dv[j])
            elif active:
                self._logic(c, acc[j], acc[j] + decel, self._slip[j], self._dv[j])
            else:
                self._state[c] = S_NORMAL
                self._ticks[c] = 0
                self._in_low[c] = False

        sig = self.signals
        mod = self.modulator
        pm = self.model.pressure
        for i in range(4):
            c = i if (nch == 4 or i < 2) else 2
            sig[self._sig_phase + i] = _PHASE_OF[self._state[c]]
            sig[self._sig_slip + i] = self._slip[i]
            sig[self._sig_acc + i] = acc[i]
            sig[self._sig_pm + i] = pm[i]
            sig[self._sig_in + i] = 1.0 if mod.inlet_open[i] else 0.0
            sig[self._sig_out + i] = 1.0 if mod.outlet_open[i] else 0.0
        sig[self._sig_ref] = ref
        sig[self._sig_gma] = self._gma_limit

    def _enter(self, c: int, state: int) -> None:
        prev = self._state[c]
        self._state[c] = state
        self._ticks[c] = 0
        if state == S_DUMP:
            if prev != S_HOLD_2:  # a further dump keeps the pressure that was too much
                self._p_unstable[c] = self.model.pressure[c]
        elif state == S_PULSE:
            self._pulses[c] = 0
            self._step_gain[c] = 1.0
            # restore most of the dumped pressure in one pulse
            pu = self._p_unstable[c]
            now = self.model.pressure[c]
            self._pulse_to(c, now + self.params.restore_fraction * self._gentle() * (pu - now))
        elif state == S_HOLD_2:
            self._seen_plus_a[c] = False

    def _gentle(self) -> float:
        """Scale of the build steps: 1 above ``low_speed_mps``, falling in proportion to
        the reference speed below it (down to ``low_speed_min_scale``)."""
        p = self.params
        if p.low_speed_mps <= 0.0:
            return 1.0
        g = self._ref / p.low_speed_mps
        if g > 1.0:
            return 1.0
        return max(p.low_speed_min_scale, g)

    def _pulse_to(self, c: int, target: float) -> None:
        """Open channel ``c``'s inlet long enough (whole ms, at least one) for the ECU's
        valve model to reach ``target`` from its present pressure."""
        mdl = self.model
        src = self._master * mdl.source_ratio[c]
        now = mdl.pressure[c]
        target = min(target, src)
        if target <= now:
            self._pulse_ms[c] = 0
            return
        t = 2.0 * (math.sqrt(src - now) - math.sqrt(src - target)) / mdl.k_in
        self._pulse_ms[c] = max(1, int(t / self.period_s + 0.5))
        self._pulses[c] += 1

    def _low_logic(self, c: int, a_rel: float, slip: float, dv: float) -> None:
        """One ECU tick of channel ``c`` in the low-speed mode: the pressure is held at a
        target below the last instability pressure, and the target only steps down."""
        p = self.params
        mdl = self.model
        pm = mdl.pressure[c]
        if not self._in_low[c]:
            self._in_low[c] = True
            self._low_wait[c] = 0
            self._low_fast[c] = False
            self._low_quiet[c] = 0
            pu = self._p_unstable[c]
            if self._state[c] == S_NORMAL or pu <= 0.0:
                self._p_target[c] = self._master * mdl.source_ratio[c]
            else:
                self._p_target[c] = p.low_mode_hold_fraction * pu
        v = self._ref - dv
        stalled = dv > p.dv_min_mps and slip > p.stalled_slip \
            and v - self._v_prev_tick[c] < p.stalled_spin_up_mps2 * self._ecu_dt
        self._v_prev_tick[c] = v
        deep = stalled or (dv > p.dv_min_mps and slip > p.slip_max)
        unstable = deep or a_rel < p.minus_a_rel_mps2
        if deep:
            # a wheel near lock: release it at the full dump rate
            self._p_target[c] = min(self._p_target[c], p.low_mode_deep_back_off * pm)
            self._low_fast[c] = True
        elif self._low_wait[c] > 0:
            self._low_wait[c] -= 1
        elif unstable:
            self._p_target[c] = min(self._p_target[c], p.low_mode_back_off * pm)
            self._low_wait[c] = self._hold_wait
            self._low_fast[c] = False
            self._low_quiet[c] = 0
        else:
            # stable for a while at the target: the road may take more, try a step up
            self._low_quiet[c] += 1
            if self._low_quiet[c] >= self._low_rise_ticks and pm >= self._p_target[c] \
                    - p.low_mode_tol_pa:
                self._low_quiet[c] = 0
                self._p_target[c] += max(p.low_mode_rise_fraction * self._p_target[c],
                                         p.step_min_pa)
        target = self._p_target[c]
        if pm > target + p.low_mode_tol_pa:
            self._state[c] = S_DUMP
            self._pulse_ms[c] = 0
        elif pm < target - p.low_mode_tol_pa and not unstable:
            if self._state[c] != S_PULSE:
                self._state[c] = S_PULSE
                self._ticks[c] = 0
            self._ticks[c] += 1
            if self._pulse_ms[c] == 0 and self._ticks[c] % self._pulse_every == 1:
                step = max(p.step_fraction * target, p.step_min_pa)
                self._pulse_to(c, min(target, pm + step))
        else:
            self._state[c] = S_HOLD_1
            self._pulse_ms[c] = 0

    def _logic(self, c: int, a: float, a_rel: float, slip: float, dv: float) -> None:
        """One ECU tick of channel ``c``: wheel acceleration ``a``, the same relative to
        the car ``a_rel``, slip and speed deficit ``dv`` against the reference."""
        p = self.params
        st = self._state[c]
        self._ticks[c] += 1
        a_rel_prev = self._arel_prev[c]
        self._arel_prev[c] = a_rel
        slip_ok = dv > p.dv_min_mps
        # the wheel's own spin-up over the last tick, unfiltered (the filter rings past +a
        # after a wheel stops dead): a wheel deep in slip that does not spin up faster than
        # +a has not recovered
        v = self._ref - dv
        stalled = slip_ok and slip > p.stalled_slip \
            and v - self._v_prev_tick[c] < p.stalled_spin_up_mps2 * self._ecu_dt
        self._v_prev_tick[c] = v
        if st == S_NORMAL or st == S_PULSE:
            if slip_ok and slip > p.slip_max:
                self._enter(c, S_DUMP)
            elif a_rel < p.minus_a_rel_mps2 or a < p.minus_a_mps2:
                self._resume[c] = st
                self._enter(c, S_HOLD_1)
                self._dv0[c] = dv
            elif st == S_PULSE and self._ticks[c] % self._pulse_every == 0:
                pm = self.model.pressure[c]
                full = 0.98 * self._master * self.model.source_ratio[c]
                if self._pulses[c] >= p.max_pulses or pm >= full:
                    self._enter(c, S_NORMAL)
                else:
                    step = p.step_fraction * self._gentle() * self._p_unstable[c]
                    step = max(step, p.step_min_pa)
                    if pm > p.step_growth_above * self._p_unstable[c]:
                        # past the pressure that last made the wheel unstable and still
                        # stable: the road takes more (low to high mu), each step larger
                        self._step_gain[c] = min(self._step_gain[c] * p.step_growth,
                                                 p.step_gain_max)
                        step *= self._step_gain[c]
                    self._pulse_to(c, pm + step)
        elif st == S_HOLD_1:
            ref = self._ref
            grow = p.slip_growth * ref
            grow = max(grow, p.dv_growth_min_mps)
            low = p.dv_growth_low_speed_m2s2 / max(1.0, ref)
            grow = max(grow, low)
            recovering = (a_rel - a_rel_prev) > p.recovering_rate_mps3 * self._ecu_dt
            if slip_ok and (slip > p.slip_max or (dv > self._dv0[c] + grow and slip > p.slip_min
                                                  and not recovering)) \
                    or (self._too_deep[c] and not recovering):
                self._enter(c, S_DUMP)
            elif self._ticks[c] >= self._hold1_max and a_rel < p.minus_a_rel_mps2 \
                    and slip_ok and slip > p.slip_min:
                self._enter(c, S_DUMP)  # still running away after the whole hold: a slow
                # runaway on a flat curve that the growth test misses
            elif a_rel > p.resume_a_rel_mps2 or self._ticks[c] >= self._hold1_max:
                # stable: the step was a transient; go on building as before
                self._state[c] = self._resume[c]
                self._ticks[c] = 0
        elif st == S_DUMP:
            a_pred = a_rel + p.dump_end_lead_s * (a_rel - a_rel_prev) / self._ecu_dt
            if a_pred > p.dump_end_a_rel_mps2 and a > p.minus_a_mps2 and not stalled:
                self._enter(c, S_HOLD_2)
        elif st == S_HOLD_2:
            slipping = (slip_ok and slip > p.slip_unstable) or self._behind[c]
            if stalled:
                self._enter(c, S_DUMP)  # not recovering: the road takes less than this
            elif a > p.plus_A_mps2:
                self._enter(c, S_FAST)
            elif a > p.plus_a_mps2:
                self._seen_plus_a[c] = True
            elif self._seen_plus_a[c]:
                self._enter(c, S_PULSE)
            elif self._ticks[c] >= self._hold_wait:
                if slipping and a_rel < -p.settled_a_rel_mps2:
                    self._enter(c, S_DUMP)  # not coming back: the road takes less
                elif not slipping or a_rel < p.settled_a_rel_mps2:
                    # stable without a marked re-acceleration, or settled at the car's
                    # speed (a released wheel: the reference is off)
                    self._enter(c, S_PULSE)
        elif st == S_FAST:
            if a < p.plus_A_mps2:
                self._enter(c, S_HOLD_3)
        elif st == S_HOLD_3 and a < p.plus_a_mps2:
            self._enter(c, S_PULSE)
