"""Inputs: what a run is given (vehicle and actuator parameters, the road, the scenario).

Imports nothing of mjcoop but :mod:`mjcoop.errors`; every layer above reads these."""
