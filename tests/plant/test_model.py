"""The MJCF car: compiles clean, agrees with params.py, steps without MuJoCo warnings."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.road import Road
from mjcoop.plant import model as model_mod
from mjcoop.sim.callback import PassiveCallback, exclusive


def test_vehicle_xml_compiles_without_warnings(root):
    m = mujoco.MjModel.from_xml_path(str(root / "models" / "vehicle.xml"))
    assert m.nu == 6 and m.nbody == 14
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)


def test_xml_nominal_values_agree_with_params(root):
    """vehicle.xml opens on its own in the viewer; its numbers must be params.py's."""
    p = VehicleParams()
    raw = mujoco.MjModel.from_xml_path(str(root / "models" / "scene.xml"))
    car = model_mod.build(p)
    built = car.model
    np.testing.assert_allclose(raw.body_mass, built.body_mass, rtol=1e-6)
    np.testing.assert_allclose(raw.body_inertia, built.body_inertia, rtol=1e-6)
    np.testing.assert_allclose(raw.jnt_stiffness, built.jnt_stiffness, rtol=1e-6)
    np.testing.assert_allclose(raw.dof_damping, built.dof_damping, rtol=1e-6)
    np.testing.assert_allclose(raw.dof_armature, built.dof_armature, rtol=1e-6)
    np.testing.assert_allclose(raw.actuator_gear, built.actuator_gear, rtol=1e-6)
    np.testing.assert_allclose(raw.body_pos, built.body_pos, atol=2e-4)
    np.testing.assert_allclose(raw.body_ipos, built.body_ipos, atol=2e-4)
    np.testing.assert_allclose(raw.qpos_spring, built.qpos_spring, atol=2e-4)
    assert raw.opt.timestep == built.opt.timestep


def test_whole_car_mass_and_cg_height():
    p = VehicleParams()
    car = model_mod.build(p)
    m = car.model
    d = mujoco.MjData(m)
    model_mod.initial_state(car, d, 0.0)
    assert math.isclose(m.body_subtreemass[car.chassis_body], p.chassis.mass_kg, rel_tol=1e-9)
    com = d.subtree_com[car.chassis_body]
    assert abs(com[0]) < 1e-6
    assert math.isclose(com[2], p.chassis.cg_height_m, rel_tol=1e-3)


def test_steps_with_in_range_controls_without_warnings():
    car = model_mod.build()
    m = car.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    with exclusive(), PassiveCallback(car, d, Road.uniform("dry_asphalt")):
        model_mod.initial_state(car, d, 15.0)
        for k in range(3000):
            if k % 10 == 0:
                d.ctrl[car.motor_actuators] = rng.uniform(-125, 125, 4)
                d.ctrl[car.steer_actuators] = rng.uniform(-0.1, 0.1)
                m.dof_frictionloss[car.spin_dofs] = rng.uniform(0, 500, 4)
            mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))


def test_car_at_rest_stays_at_rest():
    """No tyre wind-up, no chatter: a parked car with locked wheels does not move."""
    car = model_mod.build()
    m = car.model
    d = mujoco.MjData(m)
    tire = PassiveCallback(car, d, Road.uniform("mu=0.5"))
    with exclusive(), tire:
        model_mod.initial_state(car, d, 0.0)
        m.dof_frictionloss[car.spin_dofs] = 1000.0
        for _ in range(3000):
            mujoco.mj_step(m, d)
    assert np.all(np.abs(d.qvel) < 1e-3)
    assert abs(d.qpos[0]) < 1e-3
    assert np.all(np.isfinite(tire.out))


def test_bad_model_files_are_refused(tmp_path, root):
    from mjcoop.errors import InputError

    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    with pytest.raises(InputError, match="does not load"):
        model_mod.build(xml_path=bad)
    text = (root / "models" / "vehicle.xml").read_text().replace('joint="spin_rr"', 'joint="nope"')
    (tmp_path / "vehicle.xml").write_text(text)
    with pytest.raises(InputError, match="model: .* (does not compile|does not load)"):
        model_mod.build(xml_path=tmp_path / "vehicle.xml")


def test_contacts_are_off_in_mjcoop_and_on_for_the_plain_viewer(root):
    """The tyres are the callback's: the built model has no MuJoCo contacts. The plain
    scene (the viewer's) keeps them so the car stands on the road there."""
    car = model_mod.build()
    assert car.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    m = mujoco.MjModel.from_xml_path(str(root / "models" / "scene.xml"))
    d = mujoco.MjData(m)
    for _ in range(2000):
        mujoco.mj_step(m, d)
    assert d.ncon >= 4 and abs(d.qpos[2]) < 0.05  # resting on its four tyres
