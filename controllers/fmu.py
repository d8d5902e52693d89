"""A controller from another tool: an FMI 2.0 or 3.0 co-simulation FMU run through fmpy.

``--controller path/to/controller.fmu`` (or ``controller = "x.fmu"`` in a scenario)
runs the FMU as the braking controller at the FMU's own step size (its default
experiment's ``stepSize``, which must be a whole number of physics steps: the loop
checks it). The FMI version is read from the model description; both versions meet
mjcoop through the same variable names (docs/fmu.md):

* **inputs** (causality ``input``): the fields of :class:`mjcoop.sim.controller.Sensors`,
  a four-wheel field as four variables ``NAME_fl NAME_fr NAME_rl NAME_rr``. An FMU
  declares those it reads; every input it declares must be one of them (all four
  wheels of a four-wheel one). ``booster_fault`` is a Boolean, the others Real (FMI 2)
  or Float64 (FMI 3), scalars (no FMI 3 dimensions).
* **outputs** (causality ``output``): the fields of :class:`mjcoop.sim.controller.Commands`:
  ``booster_pressure_cmd_pa`` (required), ``motor_torque_cmd_nm_fl`` .. ``_rr``
  (optional, all four or none; 0 without them), ``caliper_pressure_pa_fl`` .. ``_rr``
  (optional, all four or none; NaN = the booster line pressure), Real / Float64. Any
  other scalar numeric or Boolean output is published as a controller signal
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

# the contract: mjcoop name -> (FMI 2 type, size); sizes 4 are per wheel (NAME_fl ...)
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


# the contract's types in each FMI version ("Real" is FMI 3's "Float64")
_CONTRACT_TYPE = {"2.0": {"Real": "Real", "Boolean": "Boolean"},
                  "3.0": {"Real": "Float64", "Boolean": "Boolean"}}
# the output types published as controller signals, in each FMI version
_SIGNAL_TYPES = {"2.0": ("Real", "Integer", "Boolean", "Enumeration"),
                 "3.0": ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                         "UInt32", "Int64", "UInt64", "Boolean", "Enumeration")}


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
    """The FMU's model description, checked to be an FMI 2.0 or 3.0 co-simulation FMU
    with a binary for this platform; :class:`InputError` otherwise."""
    fmpy = _fmpy()
    p = Path(path)
    if not p.is_file():
        raise InputError(f"controller: FMU file {p} does not exist")
    try:
        md = fmpy.read_model_description(str(p))
    except Exception as exc:  # a zip without (valid) modelDescription.xml, a bad file
        raise InputError(f"controller: {p} is not a readable FMU ({exc})") from None
    if md.fmiVersion not in _CONTRACT_TYPE:
        raise InputError(f"controller: {p.name} is an FMI {md.fmiVersion} FMU; mjcoop runs "
                         f"FMI 2.0 and 3.0 co-simulation FMUs")
    if md.coSimulation is None:
        raise InputError(f"controller: {p.name} has no co-simulation interface (a model "
                         f"exchange FMU needs a solver); export it for co-simulation")
    plats = fmpy.supported_platforms(str(p))
    if fmpy.platform not in plats:
        raise InputError(f"controller: {p.name} has no binary for {fmpy.platform} (it has: "
                         f"{', '.join(plats) or 'none'})")
    return md


def fmu_period_s(path: str | Path) -> float:
    """The FMU's step size (its default experiment's ``stepSize``, in FMI 2 and 3)."""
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
    types = _CONTRACT_TYPE[md.fmiVersion]
    real = types["Real"]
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
        typ = types[typ]
        if v.type != typ:
            raise InputError(f"controller: {fname}: FMU input {v.name!r} is {v.type}; it "
                             f"must be {typ}")
        _scalar(v, "input", fname)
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
            if v.type != real:
                raise InputError(f"controller: {fname}: FMU output {n!r} is {v.type}; it must "
                                 f"be {real}")
            _scalar(v, "output", fname)
            outputs.append((v, (field, i)))
            taken.add(n)
    for v in md.modelVariables:
        if v.causality == "output" and v.name not in taken:
            if v.type not in _SIGNAL_TYPES[md.fmiVersion] or _dims(v):
                continue  # strings, binaries, clocks, arrays: not one channel to plot
            signals.append(v)
    return inputs, outputs, signals


def _dims(v) -> list:
    return getattr(v, "dimensions", None) or []  # FMI 3 arrays; none in FMI 2


def _scalar(v, what: str, fname: str) -> None:
    if _dims(v):
        raise InputError(f"controller: {fname}: FMU {what} {v.name!r} is an array (FMI 3 "
                         f"Dimension); the contract takes scalars (NAME_fl .. NAME_rr for "
                         f"the wheels)")


_PYTHON_FMUS = [False]


def _hosts_python(md) -> bool:
    """An FMU made by PythonFMU (pythonfmu, pythonfmu3) runs its Python model in this
    interpreter. Its library is not unloaded, and a process that loaded one should not
    tear the interpreter down (:func:`python_fmu_loaded`): with one loaded, 1-2 of 16
    test processes aborted at exit with a corrupted heap (libgfortran's exit handler
    found it), with or without the unload."""
    return (md.generationTool or "").startswith("PythonFMU")


def python_fmu_loaded() -> bool:
    """Whether this process has instantiated an FMU made by PythonFMU (the ``mjcoop``
    command and the test suite then leave with ``os._exit`` after their output)."""
    return _PYTHON_FMUS[0]


class _State:
    """What an instance holds outside Python's heap: the FMU instance and the folder it
    was extracted to; released by :meth:`close` (also when the controller is
    collected)."""

    def __init__(self):
        self.fmu = None
        self.unzip_dir = None
        self.failed = False  # a call returned discard, error or fatal
        self.keep_library = False

    def close(self):
        fmu, self.fmu = self.fmu, None
        if fmu is not None:
            # FMI's state machine: after an error only freeInstance (and reset) may be
            # called
            if not self.failed:
                try:
                    fmu.terminate()
                except Exception:
                    pass
            try:
                if self.keep_library:
                    free = fmu.fmi3FreeInstance if hasattr(fmu, "fmi3FreeInstance") \
                        else fmu.fmi2FreeInstance
                    free(fmu.component)
                else:
                    fmu.freeInstance()  # and unloads its library
            except Exception:
                pass
        d, self.unzip_dir = self.unzip_dir, None
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)


class FmuController(Controller):
    """An FMI 2.0 or 3.0 co-simulation FMU as a :class:`Controller` (module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.md = read_description(self.path)
        self.period_s = fmu_period_s(self.path)
        self.name = f"fmu:{self.md.modelName}"
        self._v3 = self.md.fmiVersion == "3.0"
        self._real_type = _CONTRACT_TYPE[self.md.fmiVersion]["Real"]
        self._inputs, self._outputs, self._signal_vars = _bind(self.md, self.path.name)
        self.signal_layout = tuple((v.name, _unit(v), 1) for v in self._signal_vars)
        super().__init__()
        self._state = _State()
        self._finalizer = weakref.finalize(self, _State.close, self._state)
        self.messages: list[str] = []
        self._prepare_buffers()

    # -- setup -------------------------------------------------------------------------
    def _prepare_buffers(self) -> None:
        """ctypes buffers for every FMI call of a step, with numpy views on them, the
        index of each input in :meth:`_gather`'s vector, and the FMI functions (by name,
        looked up once in :meth:`reset`) that read and write them."""
        if self._v3:
            from fmpy import fmi3 as fmi  # lazy: start-up time

            vr_t, real_t, bool_t = fmi.fmi3ValueReference, fmi.fmi3Float64, fmi.fmi3Boolean
            set_real, set_bool, get_real = "fmi3SetFloat64", "fmi3SetBoolean", "fmi3GetFloat64"
            # an FMI 3 enumeration is read as Int64; every other type by its own getter
            getter = {t: (f"fmi3Get{b}", getattr(fmi, f"fmi3{b}"))
                      for t in _SIGNAL_TYPES["3.0"]
                      for b in ("Int64" if t == "Enumeration" else t,)}
        else:
            from fmpy import fmi2 as fmi  # lazy: start-up time

            vr_t, real_t, bool_t = fmi.fmi2ValueReference, fmi.fmi2Real, fmi.fmi2Boolean
            set_real, set_bool, get_real = "fmi2SetReal", "fmi2SetBoolean", "fmi2GetReal"
            getter = {"Real": ("fmi2GetReal", fmi.fmi2Real),
                      "Integer": ("fmi2GetInteger", fmi.fmi2Integer),
                      "Enumeration": ("fmi2GetInteger", fmi.fmi2Integer),
                      "Boolean": ("fmi2GetBoolean", fmi.fmi2Boolean)}

        def buffers(ctype, vrs):
            vr = (vr_t * max(1, len(vrs)))(*vrs)
            buf = (ctype * max(1, len(vrs)))()
            return vr, buf, len(vrs)

        # (FMI function name, value references, buffer, count): the calls of a step
        self._set_spec, self._get_spec = [], []
        real_in = [(v, w) for v, w in self._inputs if v.type == self._real_type]
        vr, self._real_in, n = buffers(real_t, [v.valueReference for v, _ in real_in])
        if n:
            self._set_spec.append((set_real, vr, self._real_in, n))
        self._real_in_view = np.ctypeslib.as_array(self._real_in)
        self._real_in_idx = np.array([_GATHER[f] + i for _, (f, i) in real_in] or [0],
                                     dtype=np.intp)
        self._n_real_in = n
        bool_in = [v for v, _ in self._inputs if v.type == "Boolean"]
        vr, self._bool_in, self._n_bool_in = buffers(bool_t, [v.valueReference for v in bool_in])
        if self._n_bool_in:
            self._set_spec.append((set_bool, vr, self._bool_in, self._n_bool_in))
        self._gathered = np.zeros(_GATHER_SIZE)
        # outputs: the booster command first, then the per-wheel blocks in wheel order
        vr, out, n = buffers(real_t, [v.valueReference for v, _ in self._outputs])
        self._get_spec.append((get_real, vr, out, n))
        self._out_view = np.ctypeslib.as_array(out)
        fields = [w[0] for _, w in self._outputs]
        self._motor_idx = np.array([j for j, f in enumerate(fields) if f == "motor_torque_cmd_nm"],
                                   dtype=np.intp)
        self._caliper_idx = np.array([j for j, f in enumerate(fields)
                                      if f == "caliper_pressure_pa"], dtype=np.intp)
        by_getter: dict[str, list] = {}
        for j, v in enumerate(self._signal_vars):
            by_getter.setdefault(getter[v.type], []).append((j, v.valueReference))
        self._sig = []  # (numpy view on a getter's buffer, the signals it fills)
        for (fname, ctype), rows in by_getter.items():
            vr, buf, n = buffers(ctype, [r for _, r in rows])
            self._get_spec.append((fname, vr, buf, n))
            self._sig.append((np.ctypeslib.as_array(buf),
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
        """FMI 2 callbacks whose logger keeps the FMU's messages (fmpy's default prints
        them on stdout, into the one JSON object of ``--json``)."""
        from ctypes import byref

        from fmpy import calloc, free  # lazy: start-up time
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy  # lazy: start-up time

        messages = self.messages  # not self: the callbacks must not keep it alive

        def logger(env, instance, status, category, message):
            _keep(messages, message)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._callbacks = cb  # kept alive as long as the instance
        return cb

    def _fail(self, what: str, exc=None) -> InputError:
        last = f"; the FMU said: {self.messages[-1]}" if self.messages else ""
        why = f" ({exc})" if exc is not None and not self.messages else ""
        return InputError(f"controller: {self.path.name}: {what}{why}{last}")

    def _instantiate(self, unzip_dir: str):
        """A new FMU instance of the FMU's version, instantiated and initialised at
        t = 0 (ready to step); :class:`InputError` naming the stage that failed."""
        md = self.md
        st = self._state
        messages = self.messages  # not self: the FMU's callback must not keep it alive
        if self._v3:
            from fmpy.fmi3 import FMU3Slave  # lazy: start-up time

            fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip_dir,
                            modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="mjcoop_controller")

            def instantiate():
                # no event mode, no early return: a plain fixed-step co-simulation
                fmu.instantiate(logMessage=lambda env, status, category, message:
                                _keep(messages, message))
        else:
            from fmpy.fmi2 import FMU2Slave  # lazy: start-up time

            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                            modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="mjcoop_controller")

            def instantiate():
                fmu.instantiate(callbacks=self._logger())
        try:
            instantiate()
        except Exception as exc:
            st.close()
            raise self._fail("cannot be instantiated", exc) from None
        st.fmu = fmu
        st.failed = False
        try:
            if self._v3:
                fmu.enterInitializationMode(startTime=0.0)
            else:
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        except Exception as exc:
            st.failed = True
            st.close()
            raise self._fail("initialisation failed", exc) from None
        return fmu

    def reset(self, ctx: ControllerContext) -> None:
        super().reset(ctx)
        fmpy = _fmpy()
        st = self._state
        st.close()
        self.messages.clear()
        st.unzip_dir = fmpy.extract(str(self.path))
        st.keep_library = _hosts_python(self.md)
        if st.keep_library:
            _PYTHON_FMUS[0] = True
        fmu = self._instantiate(st.unzip_dir)
        self._fmu = fmu
        c = fmu.component
        self._component = c
        # fmpy's typed FMI functions with their arguments, bound once; FMI 3's getters
        # and setters take the number of values after the buffer (scalars: the count)
        tail = (lambda n: (n,)) if self._v3 else (lambda n: ())
        self._set_calls = tuple((getattr(fmu, f), (c, vr, n, buf, *tail(n)))
                                for f, vr, buf, n in self._set_spec)
        self._get_calls = tuple((getattr(fmu, f), (c, vr, n, buf, *tail(n)))
                                for f, vr, buf, n in self._get_spec)
        if self._v3:
            from ctypes import byref

            from fmpy.fmi3 import fmi3Boolean, fmi3Float64  # lazy: start-up time

            # doStep's out-arguments: event handling needed, terminate, early return,
            # last successful time; only "terminate" matters without event mode
            self._terminate = fmi3Boolean()
            outs = (fmi3Boolean(), self._terminate, fmi3Boolean(), fmi3Float64())
            self._do_step = fmu.fmi3DoStep
            self._step_tail = (True, *(byref(o) for o in outs))
            self._step_outs = outs  # kept alive with the references to them
        else:
            self._terminate = None
            self._do_step = fmu.fmi2DoStep
            self._step_tail = (1,)
        self._steps = 0

    def close(self) -> None:
        """Free the FMU instance and its extracted files now (also done when the
        controller is collected)."""
        self._state.close()

    # -- the controller period ---------------------------------------------------------
    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        # preallocated ctypes buffers (numpy views on them) and fmpy's typed FMI
        # functions bound to them in reset: nothing is allocated per call but the
        # call frames
        h = self.period_s
        t_comm = self._steps * h  # exact multiples: an FMU may check the time it is given
        try:
            if self._n_real_in:
                np.take(self._gather(sensors), self._real_in_idx, out=self._real_in_view)
            if self._n_bool_in:
                self._bool_in[0] = 1 if sensors.booster_fault else 0
            for fn, args in self._set_calls:
                fn(*args)
            self._do_step(self._component, t_comm, h, *self._step_tail)
            for fn, args in self._get_calls:
                fn(*args)
        except Exception as exc:  # fmpy's FMICallException: status discard, error, fatal
            self._state.failed = True
            raise self._fail(f"the FMU step at t = {t_s:.3f} s failed", exc) from None
        if self._terminate is not None and self._terminate.value:
            raise self._fail(f"the FMU asked to end the simulation at t = {t_s:.3f} s")
        for view, idx in self._sig:
            self.signals[idx] = view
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


def _keep(messages: list[str], message) -> None:
    """Keep an FMU log message (the last 100), on one line."""
    text = message.decode("utf-8", "replace") if message else ""
    if len(messages) >= 100:
        del messages[0]
    messages.append(" ".join(text.split()))


def _unit(v) -> str:
    if v.unit:
        return v.unit
    dt = getattr(v, "declaredType", None)
    return (getattr(dt, "unit", None) or "") if dt is not None else ""
