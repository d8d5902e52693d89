"""A controller from another tool: an FMI 2.0 co-simulation FMU run through fmpy.

``--controller path/to/controller.fmu`` (or ``controller = "x.fmu"`` in a scenario)
runs the FMU as the braking controller at the FMU's own step size (its default
experiment's ``stepSize``, which must be a whole number of physics steps: the loop
checks it). The FMU and mjcoop meet through variable names (docs/fmu.md):

* **inputs** (causality ``input``): the fields of :class:`mjcoop.sim.controller.Sensors`,
  a four-wheel field as four variables ``NAME_fl NAME_fr NAME_rl NAME_rr``. An FMU
  declares those it reads; every input it declares must be one of them (all four
  wheels of a four-wheel one). ``booster_fault`` is a Boolean, the others Real.
* **outputs** (causality ``output``): the fields of :class:`mjcoop.sim.controller.Commands`:
  ``booster_pressure_cmd_pa`` (required), ``motor_torque_cmd_nm_fl`` .. ``_rr``
  (optional, all four or none; 0 without them), ``caliper_pressure_pa_fl`` .. ``_rr``
  (optional, all four or none; NaN = the booster line pressure). Any other Real,
  Integer or Boolean output is published as a controller signal
  (``Result.controller_traces``), with the unit the model description gives it.

Each controller period at time t the loop's sensors are set as the FMU's inputs, the
FMU is stepped from t to t + h, and its outputs are the commands from t on: an FMU that
computes its outputs from the inputs of the step (a sampled ECU) is the same controller
as one written in Python; one whose outputs follow its inputs only at the end of the
step adds one period of delay, as it would on the car. An FMU that does not fit is
refused before the run with one line naming the variable; a failing FMU step ends the
run with one line naming the time and the FMU's last log message.
"""

from __future__ import annotations

import math
import shutil
import weakref
from pathlib import Path

import numpy as np

from mjcoop.errors import InputError
from mjcoop.sim.controller import Commands, Controller, ControllerContext, Sensors

WHEELS = ("fl", "fr", "rl", "rr")  # the order of every per-wheel sensor and command

# the contract: mjcoop name -> (FMI type, size); sizes 4 are per wheel (NAME_fl ...)
SENSOR_INPUTS: dict[str, tuple[str, int]] = {
    "wheel_speed_rad_s": ("Real", 4),
    "motor_torque_nm": ("Real", 4),
    "booster_pressure_pa": ("Real", 1),
    "accel_x_mps2": ("Real", 1),
    "yaw_rate_rad_s": ("Real", 1),
    "steer_angle_rad": ("Real", 1),
    "demand_decel_mps2": ("Real", 1),
    "pedal_pressure_pa": ("Real", 1),
    "booster_fault": ("Boolean", 1),
}
COMMAND_OUTPUTS: dict[str, tuple[int, bool]] = {  # name -> (size, required)
    "booster_pressure_cmd_pa": (1, True),
    "motor_torque_cmd_nm": (4, False),
    "caliper_pressure_pa": (4, False),
}


def _names(field: str, size: int) -> list[str]:
    return [field] if size == 1 else [f"{field}_{w}" for w in WHEELS]


def _allowed_inputs() -> str:
    return ", ".join(n for f, (_, k) in SENSOR_INPUTS.items() for n in _names(f, k))


def _fmpy():
    try:
        import fmpy  # lazy: start-up time
    except ImportError:
        raise InputError('controller: running an FMU needs fmpy, which is not installed '
                         '(pip install "mjcoop[fmu]")') from None
    return fmpy


def read_description(path: str | Path):
    """The FMU's model description, checked to be an FMI 2.0 co-simulation FMU with a
    binary for this platform; :class:`InputError` otherwise."""
    fmpy = _fmpy()
    p = Path(path)
    if not p.is_file():
        raise InputError(f"controller: FMU file {p} does not exist")
    try:
        md = fmpy.read_model_description(str(p))
    except Exception as exc:  # a zip without (valid) modelDescription.xml, a bad file
        raise InputError(f"controller: {p} is not a readable FMU ({exc})") from None
    if md.fmiVersion != "2.0":
        raise InputError(f"controller: {p.name} is an FMI {md.fmiVersion} FMU; mjcoop runs "
                         f"FMI 2.0 co-simulation FMUs")
    if md.coSimulation is None:
        raise InputError(f"controller: {p.name} has no co-simulation interface (a model "
                         f"exchange FMU needs a solver); export it for co-simulation")
    plats = fmpy.supported_platforms(str(p))
    if fmpy.platform not in plats:
        raise InputError(f"controller: {p.name} has no binary for {fmpy.platform} (it has: "
                         f"{', '.join(plats) or 'none'})")
    return md


def fmu_period_s(path: str | Path) -> float:
    """The FMU's step size (its default experiment's ``stepSize``)."""
    md = read_description(path)
    step = md.defaultExperiment.stepSize if md.defaultExperiment is not None else None
    if step is None:
        raise InputError(f"controller: {Path(path).name} gives no step size (DefaultExperiment "
                         f"stepSize): set one, a whole number of physics steps")
    try:
        h = float(step)
    except ValueError:
        raise InputError(f"controller: {Path(path).name}: stepSize {step!r} is not a number") from None
    if not (math.isfinite(h) and h > 0.0):
        raise InputError(f"controller: {Path(path).name}: stepSize must be above 0, got {step}")
    return h


def _bind(md, fname: str):
    """Check the FMU's variables against the contract. Returns (inputs, outputs,
    signals): lists of (variable, what) with what a contract slot."""
    by_name = {v.name: v for v in md.modelVariables}
    inputs, outputs, signals = [], [], []
    known_in = {}
    for field, (typ, size) in SENSOR_INPUTS.items():
        for i, n in enumerate(_names(field, size)):
            known_in[n] = (field, typ, size, i)
    for v in md.modelVariables:
        if v.causality != "input":
            continue
        if v.name not in known_in:
            raise InputError(f"controller: {fname}: FMU input {v.name!r} is not one of "
                             f"mjcoop's sensors ({_allowed_inputs()})")
        field, typ, size, i = known_in[v.name]
        if v.type != typ:
            raise InputError(f"controller: {fname}: FMU input {v.name!r} is {v.type}; it "
                             f"must be {typ}")
        if size == 4:
            missing = [n for n in _names(field, 4) if n not in by_name
                       or by_name[n].causality != "input"]
            if missing:
                raise InputError(f"controller: {fname}: FMU input {missing[0]!r} is missing "
                                 f"({v.name!r} is there: a per-wheel sensor needs all four "
                                 f"wheels, {', '.join(_names(field, 4))})")
        inputs.append((v, (field, i)))
    taken = set()
    for field, (size, required) in COMMAND_OUTPUTS.items():
        names = _names(field, size)
        have = [n for n in names if n in by_name and by_name[n].causality == "output"]
        if not have:
            if required:
                raise InputError(f"controller: {fname}: FMU output {names[0]!r} is missing "
                                 f"(the booster pressure command, Pa; required)")
            continue
        if len(have) < len(names):
            lack = [n for n in names if n not in have]
            raise InputError(f"controller: {fname}: FMU output {lack[0]!r} is missing "
                             f"({have[0]!r} is there: give all four wheels, "
                             f"{', '.join(names)})")
        for i, n in enumerate(names):
            v = by_name[n]
            if v.type != "Real":
                raise InputError(f"controller: {fname}: FMU output {n!r} is {v.type}; it must "
                                 f"be Real")
            outputs.append((v, (field, i)))
            taken.add(n)
    for v in md.modelVariables:
        if v.causality == "output" and v.name not in taken:
            if v.type not in ("Real", "Integer", "Boolean", "Enumeration"):
                continue  # strings: nothing to plot
            signals.append(v)
    return inputs, outputs, signals


class _State:
    """What an instance holds outside Python's heap: the FMU instance and the folder it
    was extracted to; released by :meth:`close` (also when the controller is
    collected)."""

    def __init__(self):
        self.fmu = None
        self.unzip_dir = None

    def close(self):
        fmu, self.fmu = self.fmu, None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
        d, self.unzip_dir = self.unzip_dir, None
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)


class FmuController(Controller):
    """An FMI 2.0 co-simulation FMU as a :class:`Controller` (module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.md = read_description(self.path)
        self.period_s = fmu_period_s(self.path)
        self.name = f"fmu:{self.md.modelName}"
        self._inputs, self._outputs, self._signal_vars = _bind(self.md, self.path.name)
        self.signal_layout = tuple((v.name, _unit(v), 1) for v in self._signal_vars)
        super().__init__()
        self._state = _State()
        self._finalizer = weakref.finalize(self, _State.close, self._state)
        self.messages: list[str] = []
        self._prepare_buffers()

    # -- setup -------------------------------------------------------------------------
    def _prepare_buffers(self) -> None:
        """ctypes buffers for every FMI call of a step, with numpy views on them, and the
        index of each input in :meth:`_gather`'s vector."""
        # lazy: start-up time
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        def buffers(ctype, vrs):
            vr = (fmi2ValueReference * max(1, len(vrs)))(*vrs)
            buf = (ctype * max(1, len(vrs)))()
            return vr, buf, len(vrs)

        real_in = [(v, w) for v, w in self._inputs if v.type == "Real"]
        self._real_in_vr, self._real_in, self._n_real_in = buffers(
            fmi2Real, [v.valueReference for v, _ in real_in])
        self._real_in_view = np.ctypeslib.as_array(self._real_in)
        self._real_in_idx = np.array([_GATHER[f] + i for _, (f, i) in real_in] or [0],
                                     dtype=np.intp)
        bool_in = [v for v, _ in self._inputs if v.type == "Boolean"]
        self._bool_in_vr, self._bool_in, self._n_bool_in = buffers(
            fmi2Boolean, [v.valueReference for v in bool_in])
        self._gathered = np.zeros(_GATHER_SIZE)
        # outputs: the booster command first, then the per-wheel blocks in wheel order
        self._out_vr, self._out, self._n_out = buffers(
            fmi2Real, [v.valueReference for v, _ in self._outputs])
        self._out_view = np.ctypeslib.as_array(self._out)
        fields = [w[0] for _, w in self._outputs]
        self._motor_idx = np.array([j for j, f in enumerate(fields) if f == "motor_torque_cmd_nm"],
                                   dtype=np.intp)
        self._caliper_idx = np.array([j for j, f in enumerate(fields)
                                      if f == "caliper_pressure_pa"], dtype=np.intp)
        kinds = {"Real": [], "Integer": [], "Boolean": []}
        for j, v in enumerate(self._signal_vars):
            kinds["Integer" if v.type == "Enumeration" else v.type].append((j, v.valueReference))
        self._sig = []
        for typ, ctype in (("Real", fmi2Real), ("Integer", fmi2Integer),
                           ("Boolean", fmi2Boolean)):
            rows = kinds[typ]
            if rows:
                vr, buf, n = buffers(ctype, [r for _, r in rows])
                self._sig.append((typ, vr, buf, n, np.ctypeslib.as_array(buf),
                                  np.array([j for j, _ in rows], dtype=np.intp)))

    def _gather(self, sensors: Sensors) -> np.ndarray:
        """Every Real sensor in one vector (layout :data:`_GATHER`)."""
        g = self._gathered
        g[0:4] = sensors.wheel_speed_rad_s
        g[4:8] = sensors.motor_torque_nm
        g[8] = sensors.booster_pressure_pa
        g[9] = sensors.accel_x_mps2
        g[10] = sensors.yaw_rate_rad_s
        g[11] = sensors.steer_angle_rad
        g[12] = sensors.demand_decel_mps2
        g[13] = sensors.pedal_pressure_pa
        return g

    def _logger(self):
        """FMI callbacks whose logger keeps the FMU's messages (fmpy's default prints them
        on stdout, into the one JSON object of ``--json``)."""
        from ctypes import byref

        from fmpy import calloc, free  # lazy: start-up time
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy  # lazy: start-up time

        messages = self.messages

        def log(env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            if len(messages) >= 100:
                del messages[0]
            messages.append(" ".join(text.split()))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._callbacks = cb  # kept alive as long as the instance
        return cb

    def _fail(self, what: str, exc=None) -> InputError:
        last = f"; the FMU said: {self.messages[-1]}" if self.messages else ""
        why = f" ({exc})" if exc is not None and not self.messages else ""
        return InputError(f"controller: {self.path.name}: {what}{why}{last}")

    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        fmpy = _fmpy()
        from fmpy.fmi2 import FMU2Slave  # lazy: start-up time

        st = self._state
        st.close()
        self.messages.clear()
        st.unzip_dir = fmpy.extract(str(self.path))
        md = self.md
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=st.unzip_dir,
                        modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="mjcoop_controller")
        try:
            fmu.instantiate(callbacks=self._logger())
        except Exception as exc:
            st.close()
            raise self._fail("cannot be instantiated", exc) from None
        st.fmu = fmu
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        except Exception as exc:
            st.close()
            raise self._fail("initialisation failed", exc) from None
        self._fmu = fmu
        self._component = fmu.component
        self._set_real = fmu.fmi2SetReal
        self._set_bool = fmu.fmi2SetBoolean
        self._get_real = fmu.fmi2GetReal
        self._get_int = fmu.fmi2GetInteger
        self._get_bool = fmu.fmi2GetBoolean
        self._do_step = fmu.fmi2DoStep
        self._steps = 0

    def close(self) -> None:
        """Free the FMU instance and its extracted files now (also done when the
        controller is collected)."""
        self._state.close()

    # -- the controller period ---------------------------------------------------------
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        # preallocated ctypes buffers (numpy views on them) and fmpy's typed FMI
        # functions: nothing is allocated per call but the call frames
        c = self._component
        h = self.period_s
        t_comm = self._steps * h  # exact multiples: an FMU may check the time it is given
        try:
            if self._n_real_in:
                np.take(self._gather(sensors), self._real_in_idx, out=self._real_in_view)
                self._set_real(c, self._real_in_vr, self._n_real_in, self._real_in)
            if self._n_bool_in:
                self._bool_in[0] = 1 if sensors.booster_fault else 0
                self._set_bool(c, self._bool_in_vr, self._n_bool_in, self._bool_in)
            self._do_step(c, t_comm, h, 1)
            self._get_real(c, self._out_vr, self._n_out, self._out)
            for typ, vr, buf, n, view, idx in self._sig:
                get = self._get_real if typ == "Real" else (
                    self._get_int if typ == "Integer" else self._get_bool)
                get(c, vr, n, buf)
                self.signals[idx] = view
        except Exception as exc:  # fmpy's FMICallException: status error or fatal
            raise self._fail(f"the FMU step at t = {t_s:.3f} s failed", exc) from None
        self._steps += 1
        out = self._out_view
        cmd.booster_pressure_cmd_pa = float(out[0])
        if len(self._motor_idx):
            np.take(out, self._motor_idx, out=cmd.motor_torque_cmd_nm)
        else:
            cmd.motor_torque_cmd_nm[:] = 0.0
        if len(self._caliper_idx):
            np.take(out, self._caliper_idx, out=cmd.caliper_pressure_pa)
        else:
            cmd.caliper_pressure_pa[:] = np.nan


# where each Real sensor sits in FmuController._gather's vector
_GATHER = {"wheel_speed_rad_s": 0, "motor_torque_nm": 4, "booster_pressure_pa": 8,
           "accel_x_mps2": 9, "yaw_rate_rad_s": 10, "steer_angle_rad": 11,
           "demand_decel_mps2": 12, "pedal_pressure_pa": 13}
_GATHER_SIZE = 14


def _unit(v) -> str:
    if v.unit:
        return v.unit
    dt = getattr(v, "declaredType", None)
    return (getattr(dt, "unit", None) or "") if dt is not None else ""
