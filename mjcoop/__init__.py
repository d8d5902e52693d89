"""mjcoop: a MuJoCo testbed for braking control of in-wheel-motor electric vehicles."""

__version__ = "0.1.0"
