"""The ABS hydraulic unit (the valve block between the master cylinder and the calipers):
plant, not controller. Per wheel a normally open inlet valve and a normally closed outlet
valve; flow through each is an orifice, ``dP/dt = k sqrt(|dP|)``; the outlet dumps into the
low-pressure accumulator, which the return pump keeps near empty; each solenoid switches a
few ms after its command; a check valve across the inlet lets the caliper follow the master
down, so a caliper never holds more than the master.

The ABS ECU (:mod:`controllers.abs`) drives one, and runs a second copy on its own commands
as its pressure estimate. It sits beside the controllers rather than in the plant because
only a controller that models its own valve unit uses it: the loop's plant feeds the
booster line pressure to calipers whose command is NaN (``mjcoop.sim.controller.Commands``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BAR = 1e5  # Pa: the parameters below are given in bar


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


class HydraulicModulator:
    """Plant side: the ABS hydraulic unit, four channels.

    ``inlet_cmd[i]`` True opens wheel i's inlet valve (normally open: the ECU sends
    False to close it); ``outlet_cmd[i]`` True opens the outlet. Each valve follows its
    command after ``valve_delay_s``. :meth:`step` advances ``dt`` with the master
    pressure held and returns nothing; ``pressure`` (Pa, per wheel) is the caliper
    pressure at the end of the step and ``mean_pressure`` its mean over the step.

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
        self.pressure = [0.0] * 4
        self.mean_pressure = [0.0] * 4
        self.inlet_open = [True] * 4
        self.outlet_open = [False] * 4
        self.inlet_cmd = [True] * 4
        self.outlet_cmd = [False] * 4
        self._n_delay = 0
        self._in_hist: list[list[bool]] = [[True] for _ in range(4)]
        self._out_hist: list[list[bool]] = [[False] for _ in range(4)]
        self._k = 0

    def reset(self, dt: float) -> None:
        """Empty calipers, valves in their rest state (inlet open, outlet closed);
        ``dt`` is the step :meth:`step` will be called with (sets the delay line)."""
        n = round(self.params.valve_delay_s / dt)
        self._n_delay = n
        self._k = 0
        for i in range(4):
            self.pressure[i] = 0.0
            self.mean_pressure[i] = 0.0
            self.inlet_open[i] = True
            self.outlet_open[i] = False
            self.inlet_cmd[i] = True
            self.outlet_cmd[i] = False
            self._in_hist[i] = [True] * (n + 1)
            self._out_hist[i] = [False] * (n + 1)

    def step(self, dt: float, master_pa: float) -> None:
        """Advance all four channels by ``dt`` with the commands in ``inlet_cmd`` and
        ``outlet_cmd`` (set by the ECU) and the master (booster) pressure ``master_pa``.
        Each valve acts on the command of ``valve_delay_s`` ago (a delay line)."""
        p_acc = self.params.accumulator_pressure_pa
        half_in = 0.5 * self.k_in * dt
        half_out = 0.5 * self.k_out * dt
        master_pa = max(master_pa, 0.0)
        n1 = self._n_delay + 1
        k = self._k
        kd = (k + 1) % n1  # the slot written n_delay steps ago (k itself when no delay)
        self._k = kd
        for i in range(4):
            hist = self._in_hist[i]
            hist[k] = self.inlet_cmd[i]
            self.inlet_open[i] = hist[kd]
            hist = self._out_hist[i]
            hist[k] = self.outlet_cmd[i]
            self.outlet_open[i] = hist[kd]

            p0 = self.pressure[i]
            p = p0
            src = master_pa * self.source_ratio[i]
            if p < src:
                if self.inlet_open[i]:
                    r = math.sqrt(src - p) - half_in
                    p = src - (r * r if r > 0.0 else 0.0)
            elif p > src:
                # back to the master through the open inlet or its check valve
                r = math.sqrt(p - src) - half_in
                p = src + (r * r if r > 0.0 else 0.0)
            if self.outlet_open[i] and p > p_acc:
                r = math.sqrt(p - p_acc) - half_out
                p = p_acc + (r * r if r > 0.0 else 0.0)
            self.pressure[i] = p
            self.mean_pressure[i] = 0.5 * (p0 + p)
