"""The blocks' numpy zero-order hold (mjcoop.plant.zoh) against python-control and scipy.

References: ``control.c2d(sys, T, "zoh")`` of the python-control models in
mjcoop.plant.actuators, ``scipy.linalg.expm``, and closed forms (first-order lag, rotation).
And the reason it exists: a run imports no python-control and wakes no BLAS thread.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

from mjcoop.inputs.actuator_params import BoosterParams, DrivetrainParams, MotorDynamicsParams
from mjcoop.inputs.params import MotorParams
from mjcoop.plant.actuator_blocks import BoosterBlock, DrivetrainBlock, MotorBlock
from mjcoop.plant.actuators import booster_state_space, mech_model, motor_model
from mjcoop.plant.zoh import expm, zoh

ROOT = Path(__file__).resolve().parents[2]
PERIODS = [0.0005, 0.001, 0.002, 0.005, 0.01]


def close(actual, expected, tol=1e-12):
    """Equal to ``tol`` of the matrix's largest entry (entries that round to 0 in one
    method are not compared relatively)."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape
    scale = max(np.abs(expected).max(), 1e-300)
    err = np.abs(actual - expected).max() / scale
    assert err <= tol, err


@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("tau_s", [0.002, 0.01, 0.05])
def test_motor_block_equals_c2d_of_eq1(period_s, tau_s):
    dyn = MotorDynamicsParams(time_constant_s=tau_s, delay_s=0.0)
    blk = MotorBlock(MotorParams(), dyn, period_s)
    # y[k+1] = a y[k] + b u[k]  <=>  G(z) = b / (z - a)
    tfd = control.c2d(motor_model(dyn).system, period_s, "zoh")
    num, den = (np.ravel(v) for v in control.tfdata(tfd))
    a_ref, b_ref = -den[1] / den[0], num[-1] / den[0]
    close([blk._prm[0], blk._prm[1]], [a_ref, b_ref])
    close([blk._prm[0], blk._prm[1]], [math.exp(-period_s / tau_s), 1 - math.exp(-period_s / tau_s)])


@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("params", [BoosterParams(dead_time_s=0.0),
                                    BoosterParams(bandwidth_rad_s=150.0, damping_ratio=0.4,
                                                  dead_time_s=0.0)])
def test_booster_block_equals_c2d(period_s, params):
    blk = BoosterBlock(params, period_s)
    d = control.c2d(booster_state_space(params), period_s, "zoh")
    a11, a12, a21, a22, b1, b2 = blk._prm[:6]  # the compiled step's matrix entries
    close([[a11, a12], [a21, a22]], d.A)
    close([[b1], [b2]], d.B)


@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("normalised", [False, True])
@pytest.mark.parametrize("drivetrain", [DrivetrainParams(),
                                        DrivetrainParams(axle_stiffness_nm_rad=50_000.0)])
def test_drivetrain_block_equals_c2d(period_s, normalised, drivetrain):
    blk = DrivetrainBlock(drivetrain, period_s, normalised=normalised)
    d = control.c2d(mech_model(drivetrain, normalised=normalised, with_load=True),
                    period_s, "zoh")
    close(blk._ad, d.A)
    close(np.column_stack([blk._b0, blk._b1]), d.B)
    close(blk._c, d.C[0])


def _random(n, scale):
    return np.random.default_rng(n * 1000 + int(scale * 100)).standard_normal((n, n)) * scale


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 0.1, 0.5, 1.0, 3.0, 10.0, 50.0])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 7])
def test_expm_equals_scipy(scale, n):
    a = _random(n, scale)
    # scipy's own error grows with the norm (1.6e-12 at ||A||_1 = 27 for one of these)
    close(expm(a), scipy.linalg.expm(a), tol=1e-13 * max(1.0, np.abs(a).sum(axis=0).max()))


@pytest.mark.parametrize("scale", [0.1, 3.0, 10.0, 50.0])
@pytest.mark.parametrize("n", [3, 7])
def test_expm_equals_50_digit_reference(scale, n):
    mpmath = pytest.importorskip("mpmath")
    a = _random(n, scale)
    with mpmath.workdps(50):
        ref = np.array(mpmath.expm(mpmath.matrix(a.tolist())).tolist(), dtype=float)
    close(expm(a), ref, tol=1e-13)


@pytest.mark.parametrize("w", [0.01, 1.0, 30.0, 1000.0])
def test_expm_rotation_closed_form(w):
    # many squarings for the large angles; the result stays a rotation
    e = expm([[0.0, w], [-w, 0.0]])
    c, s = math.cos(w), math.sin(w)
    np.testing.assert_allclose(e, [[c, s], [-s, c]], rtol=0, atol=1e-13 * max(1.0, w))


def test_zoh_of_an_integrator_and_a_lag():
    # x' = u: Ad = 1, Bd = T; x' = -x/tau + u/tau: Bd = 1 - exp(-T/tau)
    ad, bd = zoh([[0.0]], [[1.0]], 0.25)
    assert (ad[0, 0], bd[0, 0]) == (1.0, 0.25)
    ad, bd = zoh([[-100.0]], [[100.0]], 0.001)
    assert ad[0, 0] == pytest.approx(math.exp(-0.1), rel=1e-15)
    assert bd[0, 0] == pytest.approx(1.0 - math.exp(-0.1), rel=1e-14)


def test_expm_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="square"):
        expm(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        expm([[np.nan]])


RUN_IN_CHILD = textwrap.dedent("""
    import json, os, sys, threading, time

    def cpu_ticks():
        out = {}
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
            out[int(tid)] = int(f[11]) + int(f[12])
        return out

    from mjcoop.sim.loop import run
    from mjcoop.inputs.scenario import Scenario

    run(Scenario(speed_kmh=30.0, road="mu=0.5", controller="none"))  # loads the kernels
    main = threading.get_native_id()
    before = cpu_ticks()
    for ctrl in ("none", "abs", "coop"):
        run(Scenario(speed_kmh=100.0, road="mu=0.5", controller=ctrl))
    time.sleep(0.3)  # an OpenBLAS worker woken by a BLAS call spins about 0.1 s
    after = cpu_ticks()
    other = sum(t - before.get(tid, 0) for tid, t in after.items() if tid != main)
    print(json.dumps({"modules": sorted(m for m in ("control", "scipy.signal", "scipy.stats",
                                                      "matplotlib", "rerun", "can", "cantools")
                                        if m in sys.modules),
                      "new_threads": len(set(after) - set(before)),
                      "other_thread_ticks": other}))
""")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_run_imports_no_analysis_tools_and_wakes_no_thread():
    out = subprocess.run([sys.executable, "-c", RUN_IN_CHILD], cwd=ROOT, capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["modules"] == []
    assert got["new_threads"] == 0
    # a clock tick is 10 ms; a woken OpenBLAS worker spins for ~10 of them
    assert got["other_thread_ticks"] <= 1, got
