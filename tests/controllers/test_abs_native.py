"""The ABS's compiled step as the loop's compiled tick calls it (issue 14): the cfunc of
``AbsController.native_step()``, called through ctypes on the sensor vector of
``mjcoop.sim.native_step``, must write bitwise the commands and signals that
``AbsController.step`` writes on the same ``Sensors`` snapshots. The reference is the
Python interface's path (``step``), fed the sensor sequence of a real run (100 km/h on
mu = 0.5 with its ABS cycles and, on a mu-jump, the high-to-low dumps), not numbers of
this controller's earlier output.
"""

from __future__ import annotations

import copy
import ctypes

import numpy as np
import pytest

import mjcoop.sim.native_step as ns
from controllers.abs import PHASE_DUMP, AbsController
from mjcoop.inputs.scenario import Scenario, from_dict
from mjcoop.sim.controller import Commands
from mjcoop.sim.loop import RunOptions, run

_CFUNC = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                          ctypes.c_void_p)


class _Recording(AbsController):
    """The ABS, keeping a copy of every sensor snapshot and time it is called with."""

    def reset(self, ctx):
        super().reset(ctx)
        self.ctx_seen = ctx
        self.seen = []

    def step(self, t_s, sensors, cmd):
        self.seen.append((t_s, copy.deepcopy(sensors)))
        super().step(t_s, sensors, cmd)


def _sensor_vector(t_s, s, out):
    out[ns.S_WHEEL:ns.S_WHEEL + 4] = s.wheel_speed_rad_s
    out[ns.S_MOTOR:ns.S_MOTOR + 4] = s.motor_torque_nm
    out[ns.S_BOOSTER] = s.booster_pressure_pa
    out[ns.S_ACCEL] = s.accel_x_mps2
    out[ns.S_YAW] = s.yaw_rate_rad_s
    out[ns.S_STEER] = s.steer_angle_rad
    out[ns.S_DEMAND] = s.demand_decel_mps2
    out[ns.S_PEDAL] = s.pedal_pressure_pa
    out[ns.S_FAULT] = 1.0 if s.booster_fault else 0.0
    out[ns.S_REGEN] = s.regen_power_limit_w
    out[ns.S_TIME] = t_s


def _both_paths(scenario, calls):
    rec = _Recording()
    run(scenario, RunOptions(controller=rec))
    seq = rec.seen[:calls]
    py, nat = AbsController(), AbsController()
    py.reset(rec.ctx_seen)
    nat.reset(rec.ctx_seen)
    address, context = nat.native_step()
    assert isinstance(address, int) and context.dtype == np.int64
    f = _CFUNC(address)
    cmd = Commands()
    sens = np.zeros(ns.N_SENSORS)
    kvec = np.full(ns.N_COMMANDS, -1.0)
    sig = nat.signals
    a, b = [], []
    for t_s, s in seq:
        py.step(t_s, s, cmd)
        a.append(np.concatenate(([cmd.booster_pressure_cmd_pa], cmd.caliper_pressure_pa,
                                 cmd.motor_torque_cmd_nm, py.signals)))
        _sensor_vector(t_s, s, sens)
        f(sens.ctypes.data, kvec.ctypes.data, sig.ctypes.data, context.ctypes.data)
        assert kvec[ns.K_ERROR] == -1.0  # no error flagged (the step only sets it on one)
        b.append(np.concatenate((kvec[:ns.K_ERROR], sig)))
    return np.array(a), np.array(b), py


@pytest.mark.parametrize("case", ["mu=0.5", "jump"])
def test_the_cfunc_writes_what_step_writes_bitwise(case):
    if case == "jump":
        sc = from_dict({"speed_kmh": 100.0, "controller": "abs", "max_time_s": 2.0,
                        "road": [{"surface": "dry_asphalt"}, {"from_m": 20.0, "surface": "snow"}]})
    else:
        sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="abs", max_time_s=1.2)
    a, b, py = _both_paths(sc, 1200)
    assert len(a) == 1200
    # the sequence exercises the ABS: wheels dumped, not only the pass-through
    sl = py.signal_slices()["abs_phase"][0]
    assert np.any(a[:, 9 + sl.start:9 + sl.stop] == PHASE_DUMP)
    assert a.tobytes() == b.tobytes(), np.argwhere(a != b)[:5]
