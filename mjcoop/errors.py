"""Typed errors. The CLI turns :class:`InputError` into one line and exit status 2."""


class InputError(ValueError):
    """Bad user input: a parameter, option or scenario field. The message names the
    field and what is allowed."""


class SimulationDiverged(RuntimeError):
    """The simulation produced a non-finite or absurd value; the message names the
    simulated time and the quantity."""

    def __init__(self, time_s: float, quantity: str, value: float):
        self.time_s = time_s
        self.quantity = quantity
        self.value = value
        tail = "" if value != value else f" = {value:g}"
        super().__init__(f"simulation diverged at t = {time_s:.4f} s: {quantity}{tail}")
