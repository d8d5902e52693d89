"""Braking controllers for mjcoop: ``abs`` (controllers.abs) and ``coop`` (controllers.coop)."""
