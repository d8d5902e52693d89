"""Typed errors and the one check of every number that comes from outside.

The CLI turns :class:`InputError` into one line and exit status 2. :class:`Range` is the
single rule for a numeric field (a parameter, a scenario field, a ``[hil]`` setting): a
number (not a bool, not a string), finite, inside bounds that make physical sense, and
whole where it counts something. Python ints of any size are compared exactly, so a
400-digit integer is refused by its bounds instead of overflowing a float conversion.
"""

from __future__ import annotations

from typing import Any, NamedTuple


class InputError(ValueError):
    """Bad user input: a parameter, option or scenario field. The message names the
    field and what is allowed."""


def check_table(table, allowed, where: str) -> dict:
    """``table`` must be a dict whose keys are all in ``allowed``: the one rule for every
    table of a scenario file (and the CAN settings in it)."""
    if not isinstance(table, dict):
        raise InputError(f"{where}: must be a table, got {_show(table)}")
    for key in table:
        if key not in allowed:
            raise InputError(f"{where}.{key}: unknown key; allowed: {', '.join(sorted(allowed))}")
    return table


def _show(value: Any) -> str:
    """A value for a message, short (a huge integer or a long string is summarised)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**25:
        return f"an integer of {len(str(abs(value)))} digits"
    if isinstance(value, float):
        return f"{value:g}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _num_text(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else f"{x:,}" if abs(x) >= 10**6 else str(x)


class Range(NamedTuple):
    """Allowed values of one numeric field: ``lo <= v <= hi`` (``lo < v`` when
    ``lo_open``); ``integer``: a Python int (a float such as 1.0 is refused)."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        """The bounds as the messages state them ("lie in [0, 3] g")."""
        u = f" {self.unit}" if self.unit else ""
        lo, hi = _num_text(self.lo), _num_text(self.hi)
        if self.integer:
            return f"be an integer in [{lo}, {hi}]{u}"
        if self.lo_open:
            return f"be > {lo} and <= {hi}{u}" if self.lo == 0 else f"lie in ({lo}, {hi}]{u}"
        return f"lie in [{lo}, {hi}]{u}"

    def check(self, name: str, value: Any) -> float | int:
        """``value`` if allowed (as a float, or an int when ``integer``), else
        :class:`InputError` naming ``name`` and the bounds."""
        kind = "an integer" if self.integer else "a number"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{name}: must be {kind}, got {_show(value)}")
        if self.integer and isinstance(value, float):  # 1.0 would reach numpy's seeding
            raise InputError(f"{name}: must be an integer, got {_show(value)}")
        low_ok = value > self.lo if self.lo_open else value >= self.lo
        if not (low_ok and value <= self.hi):  # exact for ints of any size; nan fails too
            raise InputError(f"{name}: must {self.describe()}, got {_show(value)}")
        return int(value) if self.integer else float(value)


def positive(hi: float, unit: str = "") -> Range:
    """``0 < v <= hi``."""
    return Range(0.0, hi, unit, lo_open=True)


def non_negative(hi: float, unit: str = "") -> Range:
    """``0 <= v <= hi``."""
    return Range(0.0, hi, unit)


SEED = Range(0, 2**63 - 1, integer=True)
"""A seed of numpy's generators: a non-negative 64-bit integer."""


def whole_steps(value_s: float, step_s: float, field: str, steps: str, *,
                allow_zero: bool = False) -> int:
    """``value_s`` as a whole number of ``step_s`` (periods, physics steps), or
    :class:`InputError` naming ``field`` and what ``steps`` are. The one such check: every
    period and delay of the loop, its blocks, controllers and CAN nodes goes through it
    (tolerance 1e-6 of a step, for decimal rounding)."""
    n = value_s / step_s
    k = int(round(n))
    if k < (0 if allow_zero else 1) or abs(n - k) > 1e-6 * max(1.0, n):
        raise InputError(f"{field}: {value_s * 1e3:g} ms is not a whole number of {steps} "
                         f"({step_s * 1e3:g} ms each)" + ("" if k or allow_zero else ", and not 0"))
    return k


class SimulationDiverged(RuntimeError):
    """The simulation produced a non-finite or absurd value; the message names the
    simulated time and the quantity."""

    def __init__(self, time_s: float, quantity: str, value: float):
        self.time_s = time_s
        self.quantity = quantity
        self.value = value
        tail = "" if value != value else f" = {value:g}"
        super().__init__(f"simulation diverged at t = {time_s:.4f} s: {quantity}{tail}")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived during a command (the CLI raises it from its signal
    handler so that every ``finally`` and temporary-file cleanup runs)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signum)
