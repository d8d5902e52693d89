"""The compiled tick (mjcoop.sim.tick) against the Python loop: the same run, traces,
controller signals and summary equal to the bit, on the cases that exercise each part of
the tick (controller and block periods, the stop inside a multi-step call, a run cut by
max_time_s, the regenerative limit's breakpoints, blocks at every physics step)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjcoop.inputs.params import override
from mjcoop.inputs.scenario import Scenario, from_dict, load_toml
from mjcoop.sim.loop import RunOptions, run
from mjcoop.sim.tick import TickContext

NATIVE_CONTROLLERS = ("none", "abs", "coop")


def _cases(c):
    return {
        "mu05": Scenario(speed_kmh=100, road="mu=0.5", controller=c),
        "mu_jump": dataclasses.replace(load_toml("examples/mu_jump.toml"), controller=c),
        "regen_step": from_dict({"speed_kmh": 100.0, "controller": c, "road": "mu=0.5",
                                 "battery": {"regen_limit_w": [[0.0, 16000.0], [0.7, 3000.0],
                                                               [2.0, 0.0]]}}),
        "late_brake_cut": from_dict({"speed_kmh": 80.0, "controller": c, "road": "snow",
                                     "brake": {"start_s": 0.5037}, "max_time_s": 1.2345}),
        "blocks_1ms": Scenario(speed_kmh=60, road="dry_asphalt", controller=c,
                               vehicle=override(Scenario().vehicle,
                                                {"sim": {"actuator_period_s": 0.001}})),
        "noise": from_dict({"speed_kmh": 100.0, "controller": c, "road": "mu=0.5",
                            "sensors": {"wheel_speed_std_rad_s": 0.2, "accel_std_mps2": 0.3,
                                        "yaw_rate_std_rad_s": 0.01,
                                        "booster_pressure_std_pa": 2e4, "seed": 7}}),
        "steering": dataclasses.replace(load_toml("examples/brake_in_turn.toml"), controller=c),
        "lane_keep": dataclasses.replace(load_toml("examples/split_mu_lane_keep.toml"),
                                         controller=c),
    }


def _same(a, b):
    assert a.traces.keys() == b.traces.keys()
    for k in a.traces:
        np.testing.assert_array_equal(a.traces[k], b.traces[k], err_msg=k)
    assert a.controller_traces.keys() == b.controller_traces.keys()
    for k in a.controller_traces:
        np.testing.assert_array_equal(a.controller_traces[k], b.controller_traces[k], err_msg=k)
    skip = {"wall_time_s", "real_time_factor", "compiled_tick"}
    sa = {k: v for k, v in a.summary.items() if k not in skip}
    sb = {k: v for k, v in b.summary.items() if k not in skip}
    assert repr(sa) == repr(sb)  # repr: NaN equals NaN


@pytest.mark.parametrize("controller", NATIVE_CONTROLLERS)
@pytest.mark.parametrize("case", ["mu05", "mu_jump", "regen_step", "late_brake_cut",
                                  "blocks_1ms", "noise", "steering", "ideal", "lane_keep"])
def test_compiled_tick_equals_python_loop(controller, case, monkeypatch):
    ideal = case == "ideal"
    monkeypatch.setattr(TickContext, "NOISE_ROWS", 97)  # several blocks of drawn noise
    sc = _cases(controller)["regen_step" if ideal else case]
    fast = run(sc, RunOptions(ideal_actuators=ideal))
    slow = run(sc, RunOptions(native=False, ideal_actuators=ideal))
    assert fast.summary["compiled_tick"] is True
    assert slow.summary["compiled_tick"] is False
    _same(fast, slow)


def test_runs_that_need_python_between_steps_take_the_python_loop():
    class View:  # a live view reads the rows as they come: Python between steps
        def start(self, live):
            self.live = live

    sc = Scenario(speed_kmh=50, road="mu=0.5", controller="coop", max_time_s=0.5)
    assert run(sc, RunOptions(observer=View())).summary["compiled_tick"] is False


def test_a_subclass_that_overrides_step_runs_its_own_step():
    from mjcoop.sim.controller import NoController

    class Half(NoController):
        def step(self, t_s, sensors, cmd):
            super().step(t_s, sensors, cmd)
            cmd.booster_pressure_cmd_pa *= 0.5

    sc = Scenario(speed_kmh=60, road="dry_asphalt", controller="none", max_time_s=1.5)
    res = run(sc, RunOptions(controller=Half()))
    assert res.summary["compiled_tick"] is False
    full = run(sc)
    peak = np.max(res.traces["booster_pressure_cmd_pa"])
    assert peak == pytest.approx(0.5 * np.max(full.traces["booster_pressure_cmd_pa"]))


def test_the_ticks_steering_interpolation_is_numpys_to_the_bit():
    import numba

    from mjcoop.sim.tick import _interp

    f = numba.njit(lambda x, xp, fp: _interp(x, xp, fp))
    rng = np.random.default_rng(3)
    for trial in range(400):
        n = int(rng.integers(1, 7))
        xp = np.sort(rng.uniform(0.0, 10.0, n))
        if n > 2 and trial % 3 == 0:
            xp[1] = xp[2]  # a step in the table
        fp = rng.normal(size=n)
        for x in np.concatenate([rng.uniform(-1.0, 11.0, 10), xp]):
            assert f(x, xp, fp) == np.interp(x, xp, fp)


def test_the_compiled_loop_handing_python_a_turn_changes_nothing(monkeypatch):
    import mjcoop.sim.loop as loop_mod

    sc = _cases("abs")["noise"]
    monkeypatch.setattr(TickContext, "NOISE_ROWS", 97)
    ref = run(sc, RunOptions(native=False))
    monkeypatch.setattr(loop_mod, "_PYTHON_EVERY", 333)  # not a multiple of any period
    _same(run(sc), ref)


def test_without_mujocos_c_library_a_run_takes_the_python_loop(monkeypatch):
    import mjcoop.sim.loop as loop_mod

    def missing():
        raise RuntimeError("not found")

    monkeypatch.setattr(loop_mod, "mj_step_address", missing)
    sc = Scenario(speed_kmh=50, road="mu=0.5", controller="coop", max_time_s=0.6)
    res = run(sc)
    assert res.summary["compiled_tick"] is False
    monkeypatch.undo()
    _same(res, run(sc))


def test_a_compiled_step_that_raises_stops_the_run_with_an_error_naming_it():
    from mjcoop.sim.controller import NoController
    from mjcoop.sim.native_step import K_ERROR, compile_step

    def failing(sens, cmd, sig, ctx):  # what a controller's cfunc does on an exception
        ctx[0] += 1
        if ctx[0] > 30:
            cmd[K_ERROR] = 1.0

    cf = compile_step(failing)

    class Failing(NoController):
        name = "failing"

        def native_step(self):
            self._ctx = np.zeros(1, dtype=np.int64)
            return cf.address, self._ctx

    sc = Scenario(speed_kmh=50, road="mu=0.5", max_time_s=2.0)
    with pytest.raises(RuntimeError, match=r"controller failing: its compiled step raised at "
                                           r"t = 0\.300 s"):
        run(sc, RunOptions(controller=Failing()))


def test_coop_refuses_a_yaw_guard_that_ends_before_it_starts():
    from controllers.coop import CoopController
    from mjcoop.errors import InputError

    with pytest.raises(InputError, match="controller.yaw_guard_end_deg"):
        CoopController(yaw_guard_start_deg=0.5, yaw_guard_end_deg=0.5)
