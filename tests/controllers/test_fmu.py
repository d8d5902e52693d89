"""FMU controllers (controllers/fmu.py): an FMI 2.0 co-simulation FMU built here with
pythonfmu, and an FMI 3.0 one built with pythonfmu3, runs through fmpy as the braking
controller and gives the same commands and stopping distance as the same control law
run as a Python ``Controller``; an FMU that does not fit the variable-name contract is
refused with one line naming the variable. Every test runs for both FMI versions.

The reference of the round trip is the Python path: ``NoController`` for the pedal
pass-through FMU, and a ``Controller`` calling the very function the FMU's script
calls for the per-wheel one, so any difference is the FMU path's (inputs mapped to the
wrong sensor or wheel, outputs to the wrong command, a step late, a period off).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("fmpy")

from mjcoop.cli import main  # noqa: E402
from mjcoop.inputs.scenario import Scenario  # noqa: E402
from mjcoop.sim.controller import Controller  # noqa: E402
from mjcoop.sim.loop import RunOptions, run  # noqa: E402

WHEELS = ("fl", "fr", "rl", "rr")
REAL_SENSORS = (["wheel_speed_rad_s_" + w for w in WHEELS] + ["motor_torque_nm_" + w for w in WHEELS]
                + ["booster_pressure_pa", "accel_x_mps2", "yaw_rate_rad_s", "steer_angle_rad",
                   "demand_decel_mps2", "pedal_pressure_pa"])

# A per-wheel control law using every sensor, written once: the FMU's script calls it,
# and so does the Python twin below. Plain floats, fixed order of operations.
LAW = '''
def law(s):
    """s: dict of the sensor inputs -> dict of the outputs."""
    w = [s["wheel_speed_rad_s_" + k] for k in ("fl", "fr", "rl", "rr")]
    tm = [s["motor_torque_nm_" + k] for k in ("fl", "fr", "rl", "rr")]
    w_max = max(w[0], w[1], w[2], w[3])
    den = w_max if w_max > 1.0 else 1.0
    slip = [(w_max - x) / den for x in w]
    slip_max = max(slip[0], slip[1], slip[2], slip[3])
    mode = 1 if slip_max > 0.08 else 0
    scale = 0.55 if mode else 1.0
    if s["booster_fault"]:
        scale = 0.0
    out = {"booster_pressure_cmd_pa": s["pedal_pressure_pa"] * scale,
           "slip_max": slip_max, "mode": mode}
    demand = s["demand_decel_mps2"] / 9.81
    # every other sensor moves the motor torques a little, so that a sensor mapped to
    # the wrong input shows in the commands
    common = (-0.2 * s["accel_x_mps2"] - 2e-6 * s["booster_pressure_pa"]
              + 50.0 * s["yaw_rate_rad_s"] + 10.0 * s["steer_angle_rad"])
    for i, k in enumerate(("fl", "fr", "rl", "rr")):
        # the rear wheels brake on the motors more than the front ones (index-dependent,
        # so that a swapped wheel shows), less as their slip grows
        t = -(6.0 + 3.0 * i) * demand * (1.0 - 4.0 * slip[i]) - 0.001 * tm[i] + common
        out["motor_torque_cmd_nm_" + k] = t if t < 0.0 else 0.0
    return out
'''


# the two builders' names: FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3)
BUILDERS = {
    "2.0": dict(module="pythonfmu", v="2", real="Real", int="Integer", extra=""),
    "3.0": dict(module="pythonfmu3", v="3", real="Float64", int="Int32",
                # FMI 3 requires exactly one independent variable (fmpy's validation
                # refuses the FMU without); mjcoop leaves it alone
                extra="self.time = 0.0\nself.register_variable(Float64('time', "
                      "causality=Fmi3Causality.independent, "
                      "variability=Fmi3Variability.continuous))"),
}


def _script(cls: str, inputs: list[str], outputs: list[str], step_s: float, body: str,
            bool_inputs=(), int_outputs=(), fmi="2.0", raw=()) -> str:
    b = BUILDERS[fmi]
    v, real, integer = b["v"], b["real"], b["int"]
    reg = [b["extra"]] if b["extra"] else []
    for n in inputs:
        reg.append(f"self.{n} = 0.0\n"
                   f"self.register_variable({real}({n!r}, causality=Fmi{v}Causality.input))")
    for n in bool_inputs:
        reg.append(f"self.{n} = False\n"
                   f"self.register_variable(Boolean({n!r}, causality=Fmi{v}Causality.input, "
                   f"variability=Fmi{v}Variability.discrete))")
    for n in outputs:
        reg.append(f"self.{n} = 0.0\n"
                   f"self.register_variable({real}({n!r}, causality=Fmi{v}Causality.output))")
    for n in int_outputs:
        reg.append(f"self.{n} = 0\n"
                   f"self.register_variable({integer}({n!r}, causality=Fmi{v}Causality.output, "
                   f"variability=Fmi{v}Variability.discrete))")
    reg.extend(raw)  # registrations written out (FMI 3 only: other types, arrays)
    imports = f"Boolean, DefaultExperiment, Fmi{v}Causality, Fmi{v}Slave, Fmi{v}Variability"
    imports += f", {integer}, {real}" + (", Dimension, Fmi3StepResult" if fmi == "3.0" else "")
    return (
        f"from {b['module']} import ({imports})\n"
        + ("import numpy as np\n" if fmi == "3.0" else "")
        + LAW
        + f"\n\nclass {cls}(Fmi{v}Slave):\n"
        + "    def __init__(self, **kwargs):\n"
        + "        super().__init__(**kwargs)\n"
        + f"        self.default_experiment = DefaultExperiment(start_time=0.0, step_size={step_s!r})\n"
        + textwrap.indent("\n".join(reg), " " * 8) + "\n\n"
        + "    def do_step(self, current_time, step_size):\n"
        + textwrap.indent(textwrap.dedent(body), " " * 8) + "\n"
    )


PASS_THROUGH = """
self.booster_pressure_cmd_pa = self.pedal_pressure_pa
return True
"""
PER_WHEEL = """
s = {n: getattr(self, n) for n in INPUTS}
s["booster_fault"] = bool(self.booster_fault)
for k, v in law(s).items():
    setattr(self, k, v)
return True
"""
FAILS_LATE = """
self.booster_pressure_cmd_pa = self.pedal_pressure_pa
return current_time < 0.5
"""
CMD_OUT = ["booster_pressure_cmd_pa"]
MOTOR_OUT = ["motor_torque_cmd_nm_" + w for w in WHEELS]

FMUS = {
    # name: (inputs, outputs, step, body, bool inputs, integer outputs), both versions
    "Pedal": (["pedal_pressure_pa"], CMD_OUT + MOTOR_OUT, 0.01, PASS_THROUGH, (), ()),
    "PerWheel": (REAL_SENSORS, CMD_OUT + MOTOR_OUT + ["slip_max"], 0.002, PER_WHEEL,
                 ("booster_fault",), ("mode",)),
    "MissingWheel": (["wheel_speed_rad_s_fl", "wheel_speed_rad_s_fr", "wheel_speed_rad_s_rl",
                      "pedal_pressure_pa"], CMD_OUT, 0.01, PASS_THROUGH, (), ()),
    "UnknownInput": (["pedal_pressure_pa", "brake_pedal_travel_m"], CMD_OUT, 0.01,
                     PASS_THROUGH, (), ()),
    "NoBoosterCommand": (["pedal_pressure_pa"], ["pressure_cmd"], 0.01,
                         "self.pressure_cmd = self.pedal_pressure_pa\nreturn True", (), ()),
    "OddStep": (["pedal_pressure_pa"], CMD_OUT, 0.0015, PASS_THROUGH, (), ()),
    "FailsLate": (["pedal_pressure_pa"], CMD_OUT, 0.01, FAILS_LATE, (), ()),
}
# FMI 3 only: the contract's Real is Float64 and its variables are scalars; a step may
# ask the importer to end the simulation
PEDAL_IN = ["self.pedal_pressure_pa = 0.0\nself.register_variable(Float64("
            "'pedal_pressure_pa', causality=Fmi3Causality.input))"]
FMUS3 = {
    # name: (registrations beyond a Float64 booster_pressure_cmd_pa output, do_step body)
    "IntegerInput": (["self.pedal_pressure_pa = 0\nself.register_variable(Int32("
                      "'pedal_pressure_pa', causality=Fmi3Causality.input))"], "return True"),
    "ArrayInput": (["self.pedal_pressure_pa = np.zeros(2)\nself.register_variable(Float64("
                    "'pedal_pressure_pa', causality=Fmi3Causality.input, "
                    "dimensions=[Dimension(start='2')]))"], "return True"),
    "Terminates": (PEDAL_IN, "self.booster_pressure_cmd_pa = self.pedal_pressure_pa\n"
                             "return Fmi3StepResult(terminateSimulation=current_time >= 0.5)"),
}


@pytest.fixture(scope="module", params=["2.0", "3.0"], ids=["fmi2", "fmi3"])
def fmus(request, tmp_path_factory):
    """Every FMU above, in one FMI version, built by pythonfmu (FMI 2.0) or pythonfmu3
    (FMI 3.0) in one child process (offline)."""
    fmi = request.param
    module = BUILDERS[fmi]["module"]
    pytest.importorskip(module)
    d = tmp_path_factory.mktemp("fmus" + BUILDERS[fmi]["v"])
    # the model (and script module) names differ between the versions: Python FMUs of
    # both builders share this process's interpreter, where a second module "Pedal"
    # would be the first one
    suffix = "" if fmi == "2.0" else "3"
    scripts = []
    specs = dict(FMUS)
    if fmi == "3.0":
        specs.update({n: ([], CMD_OUT, 0.01, body, (), (), raw)
                      for n, (raw, body) in FMUS3.items()})
    for name, (inputs, outputs, step, body, bools, ints, *raw) in specs.items():
        src = _script(name + suffix, inputs, outputs, step, body, bools, ints, fmi, *raw)
        if "INPUTS" in body:
            src = src.replace(LAW, LAW + f"\nINPUTS = {inputs!r}\n", 1)
        p = d / f"{name}{suffix}.py"
        p.write_text(src)
        scripts.append(str(p))
    code = (f"import sys\nfrom {module} import FmuBuilder\n"
            "for s in sys.argv[2:]:\n    FmuBuilder.build_FMU(s, dest=sys.argv[1])\n")
    subprocess.run([sys.executable, "-c", code, str(d), *scripts], check=True,
                   capture_output=True, timeout=120)
    out = {name: d / f"{name}{suffix}.fmu" for name in specs}
    assert all(p.is_file() for p in out.values())
    out["_dir"] = d
    out["_fmi"] = fmi
    out["_suffix"] = suffix
    return out


def _law_module(fmus):
    spec = importlib.util.spec_from_file_location("fmu_twin_law", fmus["PerWheel"].with_suffix(".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.law


class PerWheelTwin(Controller):
    """The per-wheel FMU's law as a Python controller."""

    name = "per_wheel_twin"
    period_s = 0.002
    signal_layout = (("slip_max", "", 1), ("mode", "", 1))

    def __init__(self, law):
        super().__init__()
        self.law = law

    def step(self, t_s, sensors, cmd):
        s = {}
        for i, w in enumerate(WHEELS):
            s["wheel_speed_rad_s_" + w] = float(sensors.wheel_speed_rad_s[i])
            s["motor_torque_nm_" + w] = float(sensors.motor_torque_nm[i])
        for n in ("booster_pressure_pa", "accel_x_mps2", "yaw_rate_rad_s", "steer_angle_rad",
                  "demand_decel_mps2", "pedal_pressure_pa"):
            s[n] = float(getattr(sensors, n))
        s["booster_fault"] = bool(sensors.booster_fault)
        out = self.law(s)
        cmd.booster_pressure_cmd_pa = out["booster_pressure_cmd_pa"]
        for i, w in enumerate(WHEELS):
            cmd.motor_torque_cmd_nm[i] = out["motor_torque_cmd_nm_" + w]
        cmd.caliper_pressure_pa[:] = np.nan
        self.signals[0] = out["slip_max"]
        self.signals[1] = out["mode"]


COMMANDS = ("booster_pressure_cmd_pa", "motor_torque_cmd_nm", "caliper_pressure_pa",
            "booster_pressure_pa", "motor_torque_nm")


def test_the_fmus_are_of_their_fmi_version(fmus):
    import fmpy

    for name in FMUS:
        md = fmpy.read_model_description(str(fmus[name]))
        assert md.fmiVersion == fmus["_fmi"] and md.coSimulation is not None, name


def test_pass_through_fmu_is_the_none_controller(fmus):
    sc = dict(speed_kmh=40.0, road="mu=0.5")
    a = run(Scenario(**sc, controller=str(fmus["Pedal"])))
    b = run(Scenario(**sc, controller="none"))
    assert a.summary["controller"] == "fmu:Pedal" + fmus["_suffix"]
    for k in COMMANDS:
        assert np.array_equal(a.traces[k], b.traces[k], equal_nan=True), k
    assert a.summary["stopping_distance_m"] == b.summary["stopping_distance_m"]
    assert a.summary["stopping_time_s"] == b.summary["stopping_time_s"]


def test_per_wheel_fmu_matches_its_python_twin(fmus):
    """Every sensor in, every command out, at a 2 ms step, on a split road (the wheels
    differ left to right and front to rear)."""
    import dataclasses

    from mjcoop.inputs.scenario import from_dict

    sc = from_dict({"speed_kmh": 50.0, "road": [{"left": "dry_asphalt",
                                                 "right": "wet_cobblestone"}]})

    a = run(dataclasses.replace(sc, controller=str(fmus["PerWheel"])))
    b = run(sc, RunOptions(controller=PerWheelTwin(_law_module(fmus))))
    for k in COMMANDS:
        assert np.array_equal(a.traces[k], b.traces[k], equal_nan=True), k
    for k in ("slip_max", "mode"):
        assert np.array_equal(a.controller_traces[k], b.controller_traces[k]), k
    assert a.controller_traces["mode"].max() == 1  # the law's branch was taken
    m = a.traces["motor_torque_cmd_nm"]
    assert (m < 0).any() and not np.array_equal(m[:, 0], m[:, 3])  # wheels differ
    assert a.summary["stopping_distance_m"] == b.summary["stopping_distance_m"]
    # the MDF export puts the FMU's signals in a group at the FMU's step
    from mjcoop.outputs.export import rate_groups

    ctl = [g for g in rate_groups(a) if g.name.startswith("controller")]
    assert ctl and ctl[0].period_s == pytest.approx(0.002)


def test_every_sensor_reaches_its_input_and_every_output_its_command(fmus):
    """Controller-level: random sensors, the booster fault on and off (a run raises it
    only over CAN), each period's commands and signals as the Python twin's."""
    from controllers.fmu import FmuController
    from mjcoop.inputs.params import VehicleParams
    from mjcoop.sim.controller import Commands, ControllerContext, Sensors

    ctx = ControllerContext(vehicle=VehicleParams(), rolling_radius_m=0.3,
                            physics_timestep_s=0.001)
    fmu, twin = FmuController(fmus["PerWheel"]), PerWheelTwin(_law_module(fmus))
    fmu.reset(ctx)
    twin.reset(ctx)
    rng = np.random.default_rng(7)
    a, b = Commands(), Commands()
    try:
        for k in range(40):
            s = Sensors(wheel_speed_rad_s=rng.uniform(20.0, 40.0, 4),
                        motor_torque_nm=rng.uniform(-300.0, 0.0, 4),
                        booster_pressure_pa=rng.uniform(0.0, 8e6),
                        accel_x_mps2=rng.uniform(-10.0, 0.0), yaw_rate_rad_s=rng.normal(0, 0.1),
                        steer_angle_rad=rng.normal(0, 0.05),
                        demand_decel_mps2=rng.uniform(0.0, 10.0),
                        pedal_pressure_pa=rng.uniform(0.0, 1e7), booster_fault=k % 3 == 1)
            fmu.step(k * 0.002, s, a)
            twin.step(k * 0.002, s, b)
            assert a.booster_pressure_cmd_pa == b.booster_pressure_cmd_pa, k
            assert (a.booster_pressure_cmd_pa == 0.0) == s.booster_fault, k
            assert np.array_equal(a.motor_torque_cmd_nm, b.motor_torque_cmd_nm), k
            assert np.isnan(a.caliper_pressure_pa).all()
            assert np.array_equal(fmu.signals, twin.signals), k
    finally:
        fmu.close()


@pytest.mark.parametrize("fmu, names", [
    ("MissingWheel", ["wheel_speed_rad_s_rr", "missing"]),
    ("UnknownInput", ["brake_pedal_travel_m", "is not one of mjcoop's sensors"]),
    ("NoBoosterCommand", ["booster_pressure_cmd_pa", "missing"]),
    ("OddStep", ["1.5 ms is not a whole number of physics steps"]),
])
def test_an_fmu_that_does_not_fit_is_one_line_exit_2(capsys, tmp_path, fmus, fmu, names):
    trace = tmp_path / "run.csv"
    code = main(["brake", "--speed", "40", "--controller", str(fmus[fmu]),
                 "--trace", str(trace)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("mjcoop brake: error: controller")
    for n in names:
        assert n in err, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmu, names", [
    ("IntegerInput", ["'pedal_pressure_pa' is Int32; it must be Float64"]),
    ("ArrayInput", ["'pedal_pressure_pa' is an array", "scalars"]),
])
def test_an_fmi3_variable_outside_the_contract_is_one_line_exit_2(capsys, fmus, fmu, names):
    if fmus["_fmi"] != "3.0":
        pytest.skip("FMI 3 types and arrays")
    code = main(["brake", "--speed", "40", "--controller", str(fmus[fmu])])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("mjcoop brake: error: controller")
    for n in names:
        assert n in err, err


def test_a_failing_fmu_step_names_the_time(capsys, tmp_path, fmus):
    code = main(["brake", "--speed", "40", "--controller", str(fmus["FailsLate"]), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "FMU step at t = 0.5" in err, err


def test_an_fmi3_step_that_asks_to_terminate_names_the_time(capsys, fmus):
    if fmus["_fmi"] != "3.0":
        pytest.skip("terminateSimulation is FMI 3's")
    code = main(["brake", "--speed", "40", "--controller", str(fmus["Terminates"]), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "asked to end the simulation at t = 0.500 s" in err, err


def test_a_scenario_names_its_fmu_beside_it(capsys, tmp_path, fmus, monkeypatch):
    d = tmp_path / "case"
    d.mkdir()
    (d / "ctrl.fmu").write_bytes(fmus["Pedal"].read_bytes())
    (d / "stop.toml").write_text('speed_kmh = 40.0\ncontroller = "ctrl.fmu"\n')
    monkeypatch.chdir(tmp_path)  # not the scenario's directory
    code = main(["brake", "--scenario", str(d / "stop.toml"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    ref = run(Scenario(speed_kmh=40.0, controller="none")).summary
    assert doc["controller"] == "fmu:Pedal" + fmus["_suffix"]
    assert doc["stopping_distance_m"] == ref["stopping_distance_m"]
