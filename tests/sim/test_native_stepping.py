"""The compiled tyre callback and the loop's several-steps-per-call stepping.

References: a loop that makes one ``mj_step`` per call (a pacer forces it: the loop then
steps one physics step at a time, as a realtime run does) for the stepping, and an
untouched ``MjData`` (all-zero applied forces) for the callback's "only its own run".
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjcoop.inputs.road import Road
from mjcoop.inputs.scenario import Scenario
from mjcoop.plant import model as model_mod
from mjcoop.sim.callback import PassiveCallback, exclusive
from mjcoop.sim.loop import RunOptions, run


class _OneStepAtATime:
    """A pacer that does not wait: it only makes the loop call ``mj_step`` once per step."""

    def wait(self, k: int) -> None:
        pass


@pytest.mark.parametrize("controller", ["none", "coop"])
def test_several_steps_per_call_equal_one_step_per_call(controller):
    # the stop falls inside a multi-step call: its extra steps must be cut exactly
    sc = Scenario(speed_kmh=40.0, road="mu=0.5", controller=controller, max_time_s=4.0)
    fast = run(sc)
    ref = run(sc, RunOptions(pacer=_OneStepAtATime()))
    assert fast.summary["steps"] == ref.summary["steps"]
    assert fast.summary["stopping_distance_m"] == ref.summary["stopping_distance_m"]
    assert fast.traces.keys() == ref.traces.keys()
    for name in ref.traces:
        np.testing.assert_array_equal(fast.traces[name], ref.traces[name], err_msg=name)
    for name in ref.controller_traces:
        np.testing.assert_array_equal(fast.controller_traces[name], ref.controller_traces[name])


def test_the_callback_leaves_another_mjdata_alone():
    car = model_mod.build()
    m = car.model
    ours, other = mujoco.MjData(m), mujoco.MjData(m)
    with exclusive(), PassiveCallback(car, ours, Road.uniform("mu=0.5")):
        model_mod.initial_state(car, ours, 20.0)
        model_mod.initial_state(car, other, 20.0)
        mujoco.mj_step(m, ours, 50)
        mujoco.mj_step(m, other, 50)
    assert np.any(ours.xfrc_applied != 0.0)
    assert np.all(other.xfrc_applied == 0.0)
    assert mujoco.get_mjcb_passive() is None
