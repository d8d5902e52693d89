"""The plant: the car as MuJoCo bodies, its tyres, and the actuator blocks that drive it.

Reads :mod:`mjcoop.inputs`; knows nothing of controllers, scoring or outputs."""
