"""Sensor noise: the statistics the controller sees, reproducibility, and the controllers'
robustness to it (thresholds from the issue: coop >= 0.90, ABS >= 0.75 of the ideal)."""

from __future__ import annotations

import numpy as np
import pytest

from mjcoop.errors import InputError
from mjcoop.inputs.scenario import Scenario, SensorNoise, from_dict
from mjcoop.sim.controller import Controller
from mjcoop.sim.loop import RunOptions, run


class Recorder(Controller):
    """Passes the pedal through and records what it was shown (it never acts on it, so
    the plant is the same with and without noise)."""

    name = "recorder"
    period_s = 0.002

    def __init__(self):
        super().__init__()
        self.rows = []

    def step(self, t_s, sensors, cmd):
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        cmd.caliper_pressure_pa[:] = np.nan
        cmd.motor_torque_cmd_nm[:] = 0.0
        self.rows.append([*sensors.wheel_speed_rad_s, sensors.accel_x_mps2,
                          sensors.yaw_rate_rad_s, sensors.booster_pressure_pa])


NOISE = SensorNoise(wheel_speed_std_rad_s=0.2, accel_std_mps2=0.3, yaw_rate_std_rad_s=0.01,
                    booster_pressure_std_pa=0.5e5, seed=7)


def recorded(noise):
    rec = Recorder()
    run(Scenario(speed_kmh=60.0, road="snow", demand_g=0.1, max_time_s=4.0, sensors=noise),
        RunOptions(controller=rec))
    return np.array(rec.rows)


def test_noise_has_the_configured_statistics():
    clean, noisy = recorded(SensorNoise()), recorded(NOISE)
    err = noisy - clean
    std = [NOISE.wheel_speed_std_rad_s] * 4 + [NOISE.accel_std_mps2, NOISE.yaw_rate_std_rad_s,
                                               NOISE.booster_pressure_std_pa]
    assert len(err) > 1500
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.08)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * np.array(std) / np.sqrt(len(err)))


def test_equal_seeds_give_identical_runs_and_other_seeds_do_not():
    a, b = recorded(NOISE), recorded(NOISE)
    np.testing.assert_array_equal(a, b)
    c = recorded(SensorNoise(wheel_speed_std_rad_s=0.2, seed=8))
    assert not np.array_equal(a[:, 0], c[:, 0])


@pytest.mark.parametrize("controller,threshold", [("coop", 0.90), ("abs", 0.75)])
def test_controllers_stay_within_their_thresholds_with_noisy_sensors(controller, threshold):
    noise = SensorNoise(wheel_speed_std_rad_s=0.1, accel_std_mps2=0.1,
                        booster_pressure_std_pa=0.2e5, seed=1)
    s = run(Scenario(road="mu=0.5", controller=controller, sensors=noise)).summary
    assert not any(s["wheel_locked"].values())
    assert s["efficiency"] >= threshold


def test_sensors_table_in_a_scenario():
    sc = from_dict({"sensors": {"wheel_speed_std_rad_s": 0.1, "seed": 3}})
    assert sc.sensors.wheel_speed_std_rad_s == 0.1 and sc.sensors.seed == 3
    with pytest.raises(InputError, match="sensors.wheel_std: unknown key"):
        from_dict({"sensors": {"wheel_std": 0.1}})
    with pytest.raises(InputError, match=r"sensors.accel_std_mps2: must lie in \[0, 100\] m/s\^2"):
        from_dict({"sensors": {"accel_std_mps2": -1.0}})
    with pytest.raises(InputError, match="sensors.seed: must be an integer"):
        from_dict({"sensors": {"seed": 1.5}})
