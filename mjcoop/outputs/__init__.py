"""Outputs: what is made from a finished :class:`~mjcoop.sim.result.Result` (text, JSON, trace
files, figures, Bode plots, rerun recordings), each file written whole or not at all."""
