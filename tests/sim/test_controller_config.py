"""The controller's configuration (issue 16): its name, tuning options and calibration from
a scenario's ``[controller]`` table or ``--controller-option``; the calibration is what the
controller believes, the nominal car unless given, whatever the plant is."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjcoop.cli import main
from mjcoop.errors import InputError
from mjcoop.inputs.params import VehicleParams, override
from mjcoop.inputs.scenario import Scenario, from_dict
from mjcoop.sim.controller import Controller, NoController, make_controller, register_controller
from mjcoop.sim.loop import RunOptions, run

NOMINAL_MASS_KG = VehicleParams().chassis.mass_kg


class Spy(NoController):
    """The ``none`` controller that keeps what it was calibrated with, and one option."""

    name = "spy"
    seen: list = []

    def __init__(self, gain: float = 1.0):
        super().__init__()
        self.gain = gain

    @classmethod
    def from_options(cls, options):
        unknown = set(options) - {"gain"}
        if unknown:
            raise InputError(f"controller.{unknown.pop()}: unknown option of spy")
        return cls(**options)

    def options(self):
        return {"gain": self.gain}

    def reset(self, ctx):
        super().reset(ctx)
        Spy.seen.append((ctx.vehicle.chassis.mass_kg, ctx.rolling_radius_m, self.gain))


register_controller("spy", Spy)


def test_the_controller_table_gives_name_options_and_calibration():
    sc = from_dict({"controller": {"name": "coop", "dyc": False,
                                   "calibration": {"chassis": {"mass_kg": 1500}}}})
    assert sc.controller == "coop"
    assert sc.controller_options == {"dyc": False}
    assert sc.calibration.chassis.mass_kg == 1500.0
    assert sc.vehicle.chassis.mass_kg == NOMINAL_MASS_KG  # the plant stays as it was


@pytest.mark.parametrize("doc, match", [
    ({"controller": {"name": 3}}, r"controller\.name: must be a string"),
    ({"controller": {"calibration": {"chassis": {"mass": 1}}}},
     r"controller\.calibration\.chassis\.mass: unknown parameter"),
    ({"controller": {"calibration": {"chassis": {"mass_kg": -1}}}},
     r"controller\.calibration\.chassis\.mass_kg"),
    ({"controller": {"extra": {"a": 1}}}, r"controller\.extra: unknown table"),
])
def test_a_bad_controller_table_is_refused_naming_the_field(doc, match):
    with pytest.raises(InputError, match=match):
        from_dict(doc)


def test_the_controller_believes_its_calibration_not_the_plant():
    Spy.seen.clear()
    heavy = override(VehicleParams(), {"chassis": {"mass_kg": 1800.0}})
    res = run(Scenario(speed_kmh=20, controller="spy", vehicle=heavy))
    mass, radius, _ = Spy.seen[-1]
    assert mass == NOMINAL_MASS_KG  # the nominal car, not the 1800 kg plant
    nominal = VehicleParams()
    # the static loaded radius of the nominal car: r0 - F_z / k_z, mean over the corners
    w = nominal.chassis.mass_kg * 9.81
    fz = [0.5 * w * nominal.chassis.cg_to_rear_m / nominal.chassis.wheelbase_m] * 2 + \
         [0.5 * w * nominal.chassis.cg_to_front_m / nominal.chassis.wheelbase_m] * 2
    expect = nominal.tire.radius_m - sum(fz) / 4 / nominal.tire.vertical_stiffness_npm
    assert radius == pytest.approx(expect, rel=1e-12)
    s = res.summary
    assert s["calibration"] == {} and s["calibration_matches_plant"] is False

    Spy.seen.clear()
    cal = override(VehicleParams(), {"chassis": {"mass_kg": 1800.0}})
    res = run(Scenario(speed_kmh=20, controller="spy", vehicle=heavy, calibration=cal,
                       controller_options={"gain": 2.0}))
    assert Spy.seen[-1][0] == 1800.0 and Spy.seen[-1][2] == 2.0
    s = res.summary
    assert s["calibration"] == {"chassis.mass_kg": 1800.0}
    assert s["calibration_matches_plant"] is True
    assert s["controller_options"] == {"gain": 2.0}


def test_options_are_checked_by_the_controller():
    with pytest.raises(InputError, match=r"controller\.x: the none controller has no options"):
        make_controller("none", {"x": 1})
    with pytest.raises(InputError, match=r"controller\.bogus: unknown option of spy"):
        make_controller("spy", {"bogus": 1})
    with pytest.raises(InputError, match=r"controller: unknown 'pid'"):
        make_controller("pid")
    assert isinstance(make_controller("spy", {"gain": 3.0}), Controller)


def test_the_battery_table_is_read_and_checked():
    sc = from_dict({"battery": {"regen_limit_w": 5000}})
    assert sc.regen_limit == ((0.0, 5000),)
    sc = from_dict({"battery": {"regen_limit_w": [[0, 16000], [2.0, 0]]}})
    assert sc.regen_limit_table()[1].tolist() == [16000.0, 0.0]
    for doc, match in (({"battery": {"regen_limit_w": -1}}, r"battery\.regen_limit_w"),
                       ({"battery": {"regen_limit_w": [[1, 0], [0.5, 0]]}}, "times must increase"),
                       ({"battery": {"soc": 1}}, r"battery\.soc")):
        with pytest.raises(InputError, match=match):
            from_dict(doc)


def test_controller_options_on_the_command_line(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('speed_kmh = 20\n[controller]\nname = "spy"\ngain = 0.5\n')
    assert main(["brake", "--scenario", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller_options"] == {"gain": 0.5}
    assert main(["brake", "--scenario", str(f), "--controller-option", "gain=4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller_options"] == {"gain": 4}
    for bad, match in ((["--controller-option", "gain"], "expected KEY=VALUE"),
                       (["--controller-option", "nope=1"], "controller.nope")):
        assert main(["brake", "--scenario", str(f), *bad]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1


# -- the battery's regenerative limit: a signal that can change during the run ----------

class RegenSpy(NoController):
    """Asks the motors for full regenerative torque and keeps the limit it is told."""

    name = "regen_spy"
    period_s = 0.005

    def reset(self, ctx):
        super().reset(ctx)
        self.limits = []

    def step(self, t_s, sensors, cmd):
        super().step(t_s, sensors, cmd)
        cmd.motor_torque_cmd_nm[:] = -125.0  # beyond any power limit at speed
        self.limits.append((t_s, sensors.regen_power_limit_w))


@pytest.mark.parametrize("profile", [((0.0, 16000.0),), ((0.0, 5000.0),), ((0.0, 0.0),),
                                     ((0.0, 16000.0), (1.0, 0.0))])
def test_the_plant_holds_the_regenerative_limit_and_the_controller_reads_it(profile):
    ctrl = RegenSpy()
    res = run(Scenario(speed_kmh=60, road="dry_asphalt", max_time_s=2.0, regen_limit=profile),
              RunOptions(controller=ctrl))
    tr = res.traces
    gear = VehicleParams().motor.gear_ratio
    power = -tr["motor_torque_nm"] * gear * tr["wheel_speed_rad_s"]  # > 0 regenerating
    # the limit as given, held from each breakpoint (at most one physics step late)
    t = tr["time_s"]
    expect = np.array([next(w for ts, w in reversed(profile) if ts <= ti + 5e-4) for ti in t])
    np.testing.assert_array_equal(tr["regen_limit_w"], expect)
    assert (power <= expect[:, None] * 1.02 + 1.0).all()  # within 2 % (1 W for the 0 W case)
    seen = dict(ctrl.limits)
    for ts, w in profile:
        after = [v for tt, v in seen.items() if tt >= ts + 0.005]
        assert after and after[0] == w
