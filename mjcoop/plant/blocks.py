"""The discrete-block interface shared by actuators, controllers and CAN stand-ins.

Every block has a fixed period (an integer number of physics steps, checked by the
loop), its own state, ``reset()`` and ``step(u)``. Outputs are held between updates
(zero-order hold), as Drake's periodic discrete updates are. The booster block and the
CAN booster of ``hil/`` implement the same interface so the loop can swap one for the
other.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Block(ABC):
    """A discrete-time system ``x[k+1] = f(x[k], u[k])``, ``y[k] = g(x[k], u[k])``.

    Subclasses set ``period_s`` and implement :meth:`reset` and :meth:`step`.
    """

    period_s: float

    fault_active: bool = False
    """Whether the block has fallen back from its normal function (a CAN booster that lost
    its link sets it); the loop hands it to the controller as ``Sensors.booster_fault``."""

    def summary_keys(self) -> dict:
        """Figures the block adds to a run's summary (a CAN booster's counters); none here."""
        return {}

    @abstractmethod
    def reset(self) -> None:
        """Return to the initial state (zero output unless the block says otherwise)."""

    @abstractmethod
    def step(self, u):
        """Advance one period with input ``u`` held over it; return the new output."""

    @property
    @abstractmethod
    def output(self):
        """The output held since the last :meth:`step`."""

    @property
    @abstractmethod
    def state(self) -> np.ndarray:
        """A copy of the internal state vector."""
