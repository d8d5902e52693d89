"""What a run has recorded so far, for an observer that shows the run while it runs.

:func:`mjcoop.sim.loop.run` hands a :class:`LiveRun` to ``RunOptions.observer.start``
once, before the first step. It holds views (no copies) of the arrays the loop fills:
the recorder's rows (one per physics step, the columns of :mod:`mjcoop.channels`) and
the controller's signal rows (one per controller step, on their own time base). The
loop itself calls nothing more: the observer reads them when it is given time, e.g. in
the realtime pacer's idle time (``hil/``), from the loop's own thread, so it always
sees the arrays between two steps. Rows below :meth:`plant_rows` /
:meth:`controller_rows` are final; rows above are not yet written.
"""

from __future__ import annotations

import numpy as np

from mjcoop.channels import CHANNELS, column, plant_units
from mjcoop.sim.recorder import R_ROW


class LiveRun:
    """Views of one running run's records (see the module docstring)."""

    def __init__(self, scenario, callback, controller, sig_t: np.ndarray, sig_buf: np.ndarray):
        self.scenario = scenario
        self.controller_name = controller.name
        self._state = callback.record_state
        rec = callback.rec
        self.plant_time_s = rec[:, column("time_s")]
        """The physics steps' times (a view of the recorder's time column)."""
        self.plant: dict[str, np.ndarray] = {
            c.name: rec[:, column(c.name):column(c.name) + 4] if c.per_wheel
            else rec[:, column(c.name)] for c in CHANNELS}
        """Trace name -> view of its recorder column(s), as :attr:`Result.traces` names them."""
        self.controller_time_s = sig_t
        """The controller steps' times; NaN where the controller has not stepped yet."""
        self.controller: dict[str, np.ndarray] = {}
        """Signal name -> view of its rows, as :attr:`Result.controller_traces` names them."""
        self.units = plant_units()
        for name, (sl, unit, n) in controller.signal_slices().items():
            self.controller[name] = sig_buf[:, sl.start] if n == 1 else sig_buf[:, sl]
            self.units[f"controller_{name}"] = unit

    def plant_rows(self) -> int:
        """Rows of :attr:`plant` written so far."""
        return int(self._state[R_ROW])

    def controller_rows(self) -> int:
        """Rows of :attr:`controller` written so far (the times not NaN: NaN sorts last)."""
        return int(np.searchsorted(self.controller_time_s, np.inf, side="right"))


__all__ = ["LiveRun"]
