"""Fault injection for the booster link, and what the simulation side detects.

Faults are injected by the booster node (:mod:`hil.node`) on the frames it sends (the
status direction, the one that carries the line pressure into the physics):

=============  ======================================================  ==================
fault          injection (FaultConfig fields)                          detected as
=============  ======================================================  ==================
drop           each status frame in the window is not sent with        ``missing`` in the
               probability ``drop_rate``                               same cycle
delay          each status frame in the window is sent ``delay_s``     ``missing`` in the
               late with probability ``delay_rate`` (lockstep: after    same cycle, ``late``
               ``ceil(delay_s / cycle_s)`` further cycles)             when it arrives
corrupt        each status frame in the window carries a wrong         ``bad_checksum`` in
               checksum with probability ``corrupt_rate``              the same cycle
alive frozen   from ``freeze_alive_at_s`` for ``freeze_for_s`` the     ``alive_frozen`` in
               node retransmits its last frame unchanged (hung          the same cycle
               software, same alive counter)
silent         from ``silent_at_s`` for ``silent_for_s`` the node      ``missing`` in the
               sends nothing (its pressure control goes on)            same cycle,
                                                                       ``timeout`` after
                                                                       ``timeout_cycles``
restart        at ``restart_at_s`` the node reboots: model and state   ``timeout`` after
               reset to zero pressure, silent for ``restart_boot_s``,  ``timeout_cycles``
               then alive counter from 0 and state INIT                (if the boot is that
                                                                       long), ``restart``
                                                                       at its first frame
babble         each cycle, with probability ``babble_rate``, one       ``foreign_id``,
               extra malformed frame: wrong identifier, wrong length   ``bad_length``,
               or bad checksum (in turn)                               ``bad_checksum``
=============  ======================================================  ==================

Times are node time: cycles since the node was last reset (the simulation's
``CanBooster.reset()``), times the cycle. Rate faults (drop, delay, corrupt, babble) act
in ``[start_s, end_s)``. All draws come from generators seeded by ``seed``, one per
fault, so a lockstep run with faults is reproducible.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mjcoop.errors import SEED, InputError, Range, check_table, non_negative

MAX_TIME_S = 600.0
"""Fault times lie within the longest run (``mjcoop.inputs.scenario.MAX_TIME_S``)."""

FAULT_KINDS = ("drop", "delay", "corrupt", "alive_frozen", "silent", "restart", "babble")


@dataclass(frozen=True)
class FaultConfig:
    """Faults the booster node injects on its status frames (all off by default)."""

    drop_rate: float = 0.0
    """Probability that a status frame in the window is not sent."""
    corrupt_rate: float = 0.0
    """Probability that a status frame in the window carries a wrong checksum."""
    delay_s: float = 0.0
    """Extra latency of delayed status frames (lockstep: rounded up to whole cycles)."""
    delay_rate: float = 1.0
    """Probability that a status frame in the window is delayed (when ``delay_s > 0``)."""
    babble_rate: float = 0.0
    """Probability per cycle of one extra malformed frame (wrong ID / length / checksum)."""
    start_s: float = 0.0
    """Start of the window of the rate faults (drop, corrupt, delay, babble)."""
    end_s: float = math.inf
    """End of that window."""
    freeze_alive_at_s: float | None = None
    """From here the node retransmits its last status frame unchanged (frozen alive
    counter)."""
    freeze_for_s: float = math.inf
    silent_at_s: float | None = None
    """From here the node sends nothing."""
    silent_for_s: float = math.inf
    restart_at_s: float | None = None
    """The node reboots here."""
    restart_boot_s: float = 0.05
    """Boot time after a restart, during which the node sends nothing and ignores
    commands."""
    seed: int = 1

    def validate(self, where: str = "hil.faults") -> None:
        """Each field in its range (:data:`_RANGES`); ``*_at_s`` may be None (never),
        ``end_s`` and ``*_for_s`` infinite (forever)."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None and f.name.endswith("_at_s"):
                continue
            if f.name in _FOREVER and isinstance(v, float) and v == math.inf:
                continue
            _RANGES[f.name].check(f"{where}.{f.name}", v)
        if self.end_s <= self.start_s:
            raise InputError(f"{where}.end_s: must be > start_s ({self.start_s}), got {self.end_s}")

    @property
    def any(self) -> bool:
        return self != FaultConfig(seed=self.seed)

    def to_dict(self) -> dict:
        return {k: (None if (isinstance(v, float) and math.isinf(v)) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, doc: dict | None, where: str = "hil.faults") -> FaultConfig:
        """From a scenario table / CLI mapping; unknown keys refused, naming them.
        ``None`` for ``end_s`` / ``*_for_s`` means forever."""
        doc = dict(check_table({} if doc is None else doc,
                               {f.name for f in dataclasses.fields(cls)}, where))
        for key in ("end_s", "freeze_for_s", "silent_for_s"):
            if key in doc and doc[key] is None:
                doc[key] = math.inf
        cfg = cls(**doc)
        cfg.validate(where)
        return cfg


_RATE = Range(0.0, 1.0)
_TIME = non_negative(MAX_TIME_S, "s")
_RANGES = {
    "drop_rate": _RATE, "corrupt_rate": _RATE, "delay_rate": _RATE, "babble_rate": _RATE,
    "delay_s": non_negative(10.0, "s"),
    "start_s": _TIME, "end_s": _TIME,
    "freeze_alive_at_s": _TIME, "freeze_for_s": _TIME,
    "silent_at_s": _TIME, "silent_for_s": _TIME,
    "restart_at_s": _TIME, "restart_boot_s": non_negative(60.0, "s"),
    "seed": SEED,
}
_FOREVER = ("end_s", "freeze_for_s", "silent_for_s")
"""Fields where inf (None in a table) means forever."""


def _window(at_s, for_s, cycle_s):
    if at_s is None:
        return None
    a = round(at_s / cycle_s)
    b = math.inf if math.isinf(for_s) else a + max(1, round(for_s / cycle_s))
    return a, b


class FaultSchedule:
    """The node-side view of a :class:`FaultConfig`: per-cycle decisions, seeded."""

    def __init__(self, cfg: FaultConfig, cycle_s: float):
        cfg.validate()
        self.cfg = cfg
        self.cycle_s = cycle_s
        self.win = (round(cfg.start_s / cycle_s),
                    math.inf if math.isinf(cfg.end_s) else round(cfg.end_s / cycle_s))
        self.freeze = _window(cfg.freeze_alive_at_s, cfg.freeze_for_s, cycle_s)
        self.silent = _window(cfg.silent_at_s, cfg.silent_for_s, cycle_s)
        self.restart_cycle = None if cfg.restart_at_s is None else round(cfg.restart_at_s / cycle_s)
        self.boot_cycles = math.ceil(cfg.restart_boot_s / cycle_s - 1e-9)
        self.delay_cycles = math.ceil(cfg.delay_s / cycle_s - 1e-9) if cfg.delay_s > 0 else 0
        self.reset()

    def reset(self) -> None:
        # lazy: start-up time (`mjcoop brake` builds its --hil options from this package
        # and refuses a bad flag before numpy loads)
        import numpy as np

        s = self.cfg.seed
        self._rng = {k: np.random.default_rng([s, i]) for i, k in enumerate(FAULT_KINDS)}
        self.injected: dict[str, int] = {}
        """fault kind -> node cycle of its first injection."""
        self.counts: dict[str, int] = {k: 0 for k in FAULT_KINDS}
        self.restarted = False
        self._babble_kind = 0

    def mark(self, kind: str, n: int) -> None:
        self.counts[kind] += 1
        self.injected.setdefault(kind, n)

    def in_window(self, n: int) -> bool:
        return self.win[0] <= n < self.win[1]

    @staticmethod
    def _inside(w, n) -> bool:
        return w is not None and w[0] <= n < w[1]

    def frozen(self, n: int) -> bool:
        return self._inside(self.freeze, n)

    def silent_now(self, n: int) -> bool:
        return self._inside(self.silent, n)

    def restart_now(self, n: int) -> bool:
        return self.restart_cycle is not None and n == self.restart_cycle and not self.restarted

    def draw(self, kind: str, rate: float, n: int) -> bool:
        """One seeded Bernoulli draw per frame and fault kind (always drawn inside the
        window so the streams do not depend on each other)."""
        if rate <= 0.0 or not self.in_window(n):
            return False
        return bool(self._rng[kind].random() < rate)

    def next_babble(self) -> int:
        k = self._babble_kind
        self._babble_kind = (k + 1) % 3
        return k


# What the simulation side detects and within how many cycles (documented in docs/hil.md
# and checked by tests/hil/test_hil.py): "the k-th affected cycle" (1 = the first).
DETECTION_CYCLES = {
    "drop": ("missing", 1),
    "delay": ("missing", 1),
    "corrupt": ("bad_checksum", 1),
    "alive_frozen": ("alive_frozen", 1),
    "silent": ("timeout", 3),
    "restart": ("timeout", 3),
    "babble": ("foreign_id/bad_length/bad_checksum", 1),
}
