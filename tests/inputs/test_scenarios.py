"""Scenario files with every controller: the users' "pytest on stopping time" on roads
that change under the car. References: the physical limit (independent ideal) and the
issue's thresholds (coop >= 0.90, ABS >= 0.75 of it), no wheel lock above 15 km/h."""

from __future__ import annotations

import dataclasses

import pytest

from mjcoop.inputs.scenario import load_toml
from mjcoop.sim.loop import run

THRESHOLD = {"abs": 0.75, "coop": 0.90}


@pytest.mark.parametrize("controller", ["abs", "coop"])
def test_mu_jump_stop(root, controller):
    sc = dataclasses.replace(load_toml(root / "examples" / "mu_jump.toml"), controller=controller)
    s = run(sc).summary
    assert s["stopped"]
    assert not any(s["wheel_locked"].values())
    assert s["stopping_time_s"] <= s["physical_limit_time_s"] / THRESHOLD[controller]


@pytest.mark.parametrize("controller", ["abs", "coop"])
def test_split_mu_stop_without_lock(root, controller):
    sc = dataclasses.replace(load_toml(root / "examples" / "split_mu.toml"), controller=controller)
    s = run(sc).summary
    assert s["stopped"]
    assert not any(s["wheel_locked"].values())
