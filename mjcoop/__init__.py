"""mjcoop: a MuJoCo testbed for braking control of in-wheel-motor electric vehicles.

The layers, each importing only those before it: :mod:`mjcoop.inputs` (parameters, road,
scenario) -> :mod:`mjcoop.plant` (MuJoCo model, tyres, actuator blocks) -> :mod:`mjcoop.sim`
(controller interface, driver, loop, result, scores) -> :mod:`mjcoop.outputs` (text, trace
files, figures, rerun) -> the commands (:mod:`mjcoop.compare`, :mod:`mjcoop.table`,
:mod:`mjcoop.bench`, ...) -> :mod:`mjcoop.cli`. ``controllers/`` and ``hil/`` sit beside them
and import the core, never the other way (``tests/test_layout.py`` checks it).

``from mjcoop import run, Scenario, Result`` is the short way in.
"""

__version__ = "0.1.0"

_API = {
    "run": "mjcoop.sim.loop", "RunOptions": "mjcoop.sim.loop",
    "Scenario": "mjcoop.inputs.scenario", "load_toml": "mjcoop.inputs.scenario",
    "Result": "mjcoop.sim.result", "Road": "mjcoop.inputs.road",
    "Controller": "mjcoop.sim.controller", "Sensors": "mjcoop.sim.controller",
    "Commands": "mjcoop.sim.controller",
}
__all__ = [*_API, "package_version"]


def __getattr__(name: str):
    # lazy (PEP 562): `import mjcoop` for the CLI's bad-input path must not load MuJoCo
    if name in _API:
        import importlib  # lazy: start-up time

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mjcoop' has no attribute {name!r}")


def package_version() -> str:
    """The installed package's version (its metadata), else the source tree's."""
    from importlib.metadata import PackageNotFoundError, version  # lazy: start-up time

    try:
        return version("mjcoop")
    except PackageNotFoundError:
        return __version__
