"""Simulation: the controller interface, the driver, the step loop, the result and its scores.

Reads :mod:`mjcoop.inputs` and :mod:`mjcoop.plant`; returns a :class:`~mjcoop.sim.result.Result`
that the outputs read after the run."""
