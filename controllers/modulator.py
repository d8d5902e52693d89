"""The ABS hydraulic unit (the valve block between the master cylinder and the calipers):
plant, not controller.

Per wheel a normally open inlet valve and a normally closed outlet valve; flow through each
is an orifice, ``dP/dt = k sqrt(|dP|)``; the outlet dumps into the low-pressure accumulator,
which the return pump keeps near empty; each solenoid switches a few ms after its command;
a check valve across the inlet lets the caliper follow the master down, so a caliper never
holds more than the master.

The ABS ECU (:mod:`controllers.abs`) drives one, and runs a second copy on its own commands
as its pressure estimate. It sits beside the controllers rather than in the plant because
only a controller that models its own valve unit uses it: the loop's plant feeds the
booster line pressure to calipers whose command is NaN (``mjcoop.sim.controller.Commands``).

The step is compiled (:func:`modulator_step`, numba) on two flat arrays per unit (layout:
the ``MF_*`` and ``MI_*`` slots below), so that the ABS's compiled step runs the very
same code on its two units; :class:`HydraulicModulator` is the Python face of one unit's
arrays, for the ECU's set-up and for tests that drive a unit alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from mjcoop.plant.native import compiled_only

BAR = 1e5  # Pa: the parameters below are given in bar

# float64 state of one unit
MF_PRESSURE = 0  # 4: caliper pressure at the end of the step, Pa
MF_MEAN = 4  # 4: its mean over the step, Pa
MF_SOURCE = 8  # 4: master-to-caliper source ratio
MF_K_IN = 12  # inlet orifice coefficient, Pa^0.5 / s
MF_K_OUT = 13  # outlet orifice coefficient, Pa^0.5 / s
MF_P_ACC = 14  # accumulator pressure, Pa
N_MF = 15
# int64 state of one unit (valve states 0 / 1)
MI_IN_OPEN = 0  # 4
MI_OUT_OPEN = 4  # 4
MI_IN_CMD = 8  # 4
MI_OUT_CMD = 12  # 4
MI_N_DELAY = 16  # valve delay, steps
MI_K = 17  # write slot of the delay lines
MI_HIST = 18  # 4 x (n_delay + 1) inlet commands, then as many outlet commands


@dataclass(frozen=True)
class ModulatorParams:
    """The ABS hydraulic unit (per wheel: inlet valve, outlet valve, caliper)."""

    build_rate_pa_s: float = 800.0 * BAR
    """Caliper pressure rise rate with the inlet open at a 100 bar master-to-caliper
    difference (orifice: the rate scales with sqrt of the difference). 800 bar/s: a
    passenger-car inlet valve fills a caliper from 0 to 100 bar in ~0.25 s."""
    dump_rate_pa_s: float = 1500.0 * BAR
    """Caliper pressure fall rate with the outlet open at 100 bar above the accumulator."""
    reference_difference_pa: float = 100.0 * BAR
    """The difference at which the two rates above hold."""
    accumulator_pressure_pa: float = 0.5 * BAR
    """Low-pressure accumulator: the return pump keeps it near empty, ~0.5 bar."""
    valve_delay_s: float = 0.003
    """Solenoid switching delay (command to flow), both directions, both valves."""


@compiled_only
def modulator_step(dt, master_pa, f, m):
    """Advance the unit on the arrays ``f`` (float64, ``MF_*``) and ``m`` (int64, ``MI_*``)
    by ``dt`` with the master pressure ``master_pa``: :meth:`HydraulicModulator.step`."""
    p_acc = f[MF_P_ACC]
    half_in = 0.5 * f[MF_K_IN] * dt
    half_out = 0.5 * f[MF_K_OUT] * dt
    if 0.0 > master_pa:  # Python's max(master_pa, 0.0), NaN and -0.0 included
        master_pa = 0.0
    n1 = m[MI_N_DELAY] + 1
    k = m[MI_K]
    kd = (k + 1) % n1  # the slot written n_delay steps ago (k itself when no delay)
    m[MI_K] = kd
    out_hist = MI_HIST + 4 * n1
    for i in range(4):
        h = MI_HIST + i * n1
        m[h + k] = m[MI_IN_CMD + i]
        m[MI_IN_OPEN + i] = m[h + kd]
        h = out_hist + i * n1
        m[h + k] = m[MI_OUT_CMD + i]
        m[MI_OUT_OPEN + i] = m[h + kd]

        p0 = f[MF_PRESSURE + i]
        p = p0
        src = master_pa * f[MF_SOURCE + i]
        if p < src:
            if m[MI_IN_OPEN + i] != 0:
                r = math.sqrt(src - p) - half_in
                p = src - (r * r if r > 0.0 else 0.0)
        elif p > src:
            # back to the master through the open inlet or its check valve
            r = math.sqrt(p - src) - half_in
            p = src + (r * r if r > 0.0 else 0.0)
        if m[MI_OUT_OPEN + i] != 0 and p > p_acc:
            r = math.sqrt(p - p_acc) - half_out
            p = p_acc + (r * r if r > 0.0 else 0.0)
        f[MF_PRESSURE + i] = p
        f[MF_MEAN + i] = 0.5 * (p0 + p)


class HydraulicModulator:
    """Plant side: the ABS hydraulic unit, four channels.

    ``inlet_cmd[i]`` True (1) opens wheel i's inlet valve (normally open: the ECU sends
    False to close it); ``outlet_cmd[i]`` True opens the outlet. Each valve follows its
    command after ``valve_delay_s``. :meth:`step` advances ``dt`` with the master
    pressure held and returns nothing; ``pressure`` (Pa, per wheel) is the caliper
    pressure at the end of the step and ``mean_pressure`` its mean over the step.
    These, ``inlet_open``/``outlet_open`` (the valves' states) and the commands are views
    of the unit's arrays ``f`` and ``m`` (the ``MF_*``, ``MI_*`` slots; ``m`` is
    reallocated by :meth:`reset`, whose delay sets its size).

    Orifice flow with the caliper as a linear compliance: ``dP/dt = +-k sqrt(D)`` with D
    the pressure difference across the open valve; integrated exactly over the step
    (``sqrt(D)`` falls linearly in time), so the caliper never overshoots the master
    while building nor the accumulator while dumping.
    """

    def __init__(self, params: ModulatorParams | None = None, source_ratio=(1.0, 1.0, 1.0, 1.0)):
        self.params = params or ModulatorParams()
        p = self.params
        sq = math.sqrt(p.reference_difference_pa)
        self.k_in = p.build_rate_pa_s / sq
        self.k_out = p.dump_rate_pa_s / sq
        self.source_ratio = [float(r) for r in source_ratio]
        self.f = np.zeros(N_MF)
        self.f[MF_SOURCE:MF_SOURCE + 4] = self.source_ratio
        self.f[MF_K_IN] = self.k_in
        self.f[MF_K_OUT] = self.k_out
        self.f[MF_P_ACC] = p.accumulator_pressure_pa
        self._alloc(0)

    def _alloc(self, n_delay: int) -> None:
        """Valves at rest (inlet open, outlet closed), delay lines of ``n_delay`` steps."""
        n1 = n_delay + 1
        m = np.zeros(MI_HIST + 8 * n1, dtype=np.int64)
        m[MI_IN_OPEN:MI_IN_OPEN + 4] = 1
        m[MI_IN_CMD:MI_IN_CMD + 4] = 1
        m[MI_HIST:MI_HIST + 4 * n1] = 1
        m[MI_N_DELAY] = n_delay
        self.m = m

    def bind(self, f: np.ndarray, m: np.ndarray) -> None:
        """Go on in ``f`` and ``m`` (views into a caller's larger arrays, of the sizes of
        ``self.f`` and ``self.m``), with the state copied there."""
        f[:] = self.f
        m[:] = self.m
        self.f, self.m = f, m

    @property
    def pressure(self) -> np.ndarray:
        return self.f[MF_PRESSURE:MF_PRESSURE + 4]

    @property
    def mean_pressure(self) -> np.ndarray:
        return self.f[MF_MEAN:MF_MEAN + 4]

    @property
    def inlet_open(self) -> np.ndarray:
        return self.m[MI_IN_OPEN:MI_IN_OPEN + 4]

    @property
    def outlet_open(self) -> np.ndarray:
        return self.m[MI_OUT_OPEN:MI_OUT_OPEN + 4]

    @property
    def inlet_cmd(self) -> np.ndarray:
        return self.m[MI_IN_CMD:MI_IN_CMD + 4]

    @property
    def outlet_cmd(self) -> np.ndarray:
        return self.m[MI_OUT_CMD:MI_OUT_CMD + 4]

    def reset(self, dt: float) -> None:
        """Empty calipers, valves in their rest state (inlet open, outlet closed);
        ``dt`` is the step :meth:`step` will be called with (sets the delay line)."""
        self._alloc(round(self.params.valve_delay_s / dt))
        self.f[MF_PRESSURE:MF_MEAN + 4] = 0.0

    def step(self, dt: float, master_pa: float) -> None:
        """Advance all four channels by ``dt`` with the commands in ``inlet_cmd`` and
        ``outlet_cmd`` (set by the ECU) and the master (booster) pressure ``master_pa``.
        Each valve acts on the command of ``valve_delay_s`` ago (a delay line)."""
        modulator_step_entry(float(dt), float(master_pa), self.f, self.m)


# the Python-callable twin for HydraulicModulator.step (the ABS's compiled step calls
# modulator_step: mjcoop.plant.native.compiled_only)
modulator_step_entry = numba.njit(cache=True)(modulator_step.py_func)
