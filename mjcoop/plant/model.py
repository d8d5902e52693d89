"""Build the MuJoCo model of the car from ``models/scene.xml`` and :class:`VehicleParams`.

The only module that knows MJCF names and raw ``qpos``/``qvel`` addresses: everything
else receives the resolved ids in a :class:`CarModel`. Parameters are applied through
``mujoco.MjSpec`` (no XML surgery), derived quantities (static loads, spring preloads,
loaded ride height, the sprung centre of mass that puts the car's centre of mass at h_g)
are computed here from the parameters.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from mjcoop.channels import WHEELS
from mjcoop.errors import InputError
from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams

MODEL_DIR = Path(__file__).resolve().parents[2] / "models"
SCENE_XML = MODEL_DIR / "scene.xml"

# Rotating mass of a wheel (rim, tyre, disc); the rest of the unsprung mass is the
# knuckle (hub carrier, motor stator, caliper) and a 2 kg suspension link.
WHEEL_ROTATING_MASS_KG = 18.0
LINK_MASS_KG = 2.0


@dataclass
class CarModel:
    """A compiled model with everything the loop needs resolved once."""

    model: mujoco.MjModel
    params: VehicleParams
    chassis_body: int
    wheel_bodies: np.ndarray
    spin_dofs: np.ndarray
    spin_qpos: np.ndarray
    susp_qpos: np.ndarray
    steer_qpos: np.ndarray
    motor_actuators: np.ndarray
    steer_actuators: np.ndarray
    accel_sensor_adr: int
    gyro_sensor_adr: int
    static_wheel_centre_height_m: np.ndarray
    static_fz_n: np.ndarray
    rolling_radius_m: float

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)


def static_corner_loads(p: VehicleParams) -> tuple[float, float]:
    """Static normal load of one front and one rear tyre (N)."""
    c = p.chassis
    w = c.mass_kg * GRAVITY_MPS2
    return 0.5 * w * c.cg_to_rear_m / c.wheelbase_m, 0.5 * w * c.cg_to_front_m / c.wheelbase_m


def static_wheel_centre_heights_m(p: VehicleParams) -> np.ndarray:
    """The wheel centres' heights at rest (fl, fr, rl, rr): the loaded radius under the
    static corner loads."""
    fz_front, fz_rear = static_corner_loads(p)
    static_fz = np.array([fz_front, fz_front, fz_rear, fz_rear])
    return p.tire.radius_m - static_fz / p.tire.vertical_stiffness_npm


def static_rolling_radius_m(p: VehicleParams) -> float:
    """The rolling radius a car with ``p`` has at rest (the mean loaded radius): the
    model's, and the one a controller calibrated with ``p`` believes."""
    return float(np.mean(static_wheel_centre_heights_m(p)))


_COMPILED: dict = {}
_COMPILED_MAX = 16


def build(params: VehicleParams | None = None, xml_path: Path | str | None = None) -> CarModel:
    """Compile the car with ``params`` applied. Raises :class:`InputError` if the model
    file does not load or compile, or compiles with a warning.

    The compiled models of the last few (params, file) pairs are kept, and a build of one
    of them returns a copy (0.4 ms instead of 2-5 ms for parsing and compiling: a sweep
    or a procedure builds the same car many times); a run may change its copy freely."""
    p = params or VehicleParams()
    p.validate()
    path = Path(xml_path) if xml_path else SCENE_XML
    try:
        # the scene and every file beside it (its includes: vehicle.xml), as they are now
        key = (p, str(path.resolve()), path.stat().st_mtime_ns,
               tuple((f.name, f.stat().st_mtime_ns) for f in sorted(path.parent.glob("*.xml"))))
    except OSError:
        key = None  # the file's error is reported below
    if key is not None and key in _COMPILED:
        return _resolve(copy.copy(_COMPILED[key]), p)
    car = _compile(p, path)
    if key is not None:
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = copy.copy(car.model)
    return car


def _compile(p: VehicleParams, path: Path) -> CarModel:
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser's message
        raise InputError(f"model: {path} does not load: {_one_line(exc)}") from None
    missing = [n for n in _REQUIRED_BODIES if spec.body(n) is None]
    missing += [n for n in _REQUIRED_JOINTS if spec.joint(n) is None]
    missing += [n for n in _REQUIRED_ACTUATORS if spec.actuator(n) is None]
    if missing:
        raise InputError(f"model: {path} lacks the elements {', '.join(missing)} of models/vehicle.xml")
    _apply(spec, p)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            model = spec.compile()
    except Exception as exc:
        raise InputError(f"model: {path} does not compile: {_one_line(exc)}") from None
    return _resolve(model, p)


_REQUIRED_BODIES = ["chassis"] + [f"{k}_{w}" for k in ("corner", "knuckle", "wheel") for w in WHEELS]
_REQUIRED_JOINTS = [f"{k}_{w}" for k in ("susp", "spin") for w in WHEELS] + ["steer_fl", "steer_fr"]
_REQUIRED_ACTUATORS = [f"motor_{w}" for w in WHEELS] + ["steer_fl", "steer_fr"]


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _apply(spec: mujoco.MjSpec, p: VehicleParams) -> None:
    c, s, t, mo = p.chassis, p.suspension, p.tire, p.motor
    spec.option.timestep = p.sim.timestep_s
    # tyre forces are the callback's; MuJoCo contacts (kept in the XML for the plain
    # viewer) would add a second, unmodelled tyre
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    # every dof hangs off the chassis: one constraint island, so discovering islands
    # each step finds nothing to split (3 % of a bare mj_step, bit-identical results;
    # issue 14)
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
    spec.option.gravity = [0.0, 0.0, -GRAVITY_MPS2]
    fz_front, fz_rear = static_corner_loads(p)
    knuckle_mass = c.unsprung_mass_kg - WHEEL_ROTATING_MASS_KG - LINK_MASS_KG
    if knuckle_mass <= 0.0:
        raise InputError(
            f"chassis.unsprung_mass_kg: must exceed {WHEEL_ROTATING_MASS_KG + LINK_MASS_KG} kg "
            f"(rotating wheel plus link), got {c.unsprung_mass_kg}"
        )
    heights = {}
    for corner in WHEELS:
        front = corner[0] == "f"
        fz = fz_front if front else fz_rear
        z_wheel = t.radius_m - fz / t.vertical_stiffness_npm
        heights[corner] = z_wheel
        x = c.cg_to_front_m if front else -c.cg_to_rear_m
        y = 0.5 * c.track_m if corner[1] == "l" else -0.5 * c.track_m
        spec.body(f"corner_{corner}").pos = [x, y, z_wheel]
        spec.body(f"corner_{corner}").mass = LINK_MASS_KG
        spec.body(f"knuckle_{corner}").mass = knuckle_mass
        wheel = spec.body(f"wheel_{corner}")
        wheel.mass = WHEEL_ROTATING_MASS_KG
        wheel.inertia = [0.5, t.wheel_inertia_kgm2, 0.5]
        susp = spec.joint(f"susp_{corner}")
        k = s.front_stiffness_npm if front else s.rear_stiffness_npm
        susp.stiffness[0] = k
        susp.damping[0] = s.front_damping_nspm if front else s.rear_damping_nspm
        susp.range = [-s.travel_m, s.travel_m]
        # springref < 0 preloads the spring with the sprung corner weight: at qpos = 0
        # the spring pushes the chassis up by exactly that weight.
        susp.springref = -(fz - c.unsprung_mass_kg * GRAVITY_MPS2) / k
        spin = spec.joint(f"spin_{corner}")
        spin.armature = mo.gear_ratio**2 * mo.rotor_inertia_kgm2
        act = spec.actuator(f"motor_{corner}")
        act.gear[0] = mo.gear_ratio
        act.ctrlrange = [-mo.max_torque_nm, mo.max_torque_nm]
        for geom in wheel.geoms:
            if geom.name.startswith("tyre_"):
                geom.size[0] = t.radius_m
    # Sprung centre of mass placed so the whole car's lies at x = 0, height h_g.
    mu4 = c.unsprung_mass_kg
    x_s = -(2 * mu4 * c.cg_to_front_m - 2 * mu4 * c.cg_to_rear_m) / c.sprung_mass_kg
    z_u = sum(heights.values())
    z_s = (c.mass_kg * c.cg_height_m - mu4 * z_u) / c.sprung_mass_kg
    body = spec.body("chassis")
    body.mass = c.sprung_mass_kg
    body.ipos = [x_s, 0.0, z_s]
    body.inertia = [c.roll_inertia_kgm2, c.pitch_inertia_kgm2, c.yaw_inertia_kgm2]
    spec.site("imu").pos = [0.0, 0.0, c.cg_height_m]


def _resolve(model: mujoco.MjModel, p: VehicleParams) -> CarModel:
    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def aid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    def sid(name):
        return model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)]

    wheel_bodies = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"wheel_{w}") for w in WHEELS]
    )
    spin = [jid(f"spin_{w}") for w in WHEELS]
    susp = [jid(f"susp_{w}") for w in WHEELS]
    steer = [jid(f"steer_{w}") for w in ("fl", "fr")]
    if min(wheel_bodies.min(), *spin, *susp, *steer) < 0:
        raise InputError("model: the model file lacks a wheel_*, spin_*, susp_* or steer_* element")
    fz_front, fz_rear = static_corner_loads(p)
    static_fz = np.array([fz_front, fz_front, fz_rear, fz_rear])
    heights = static_wheel_centre_heights_m(p)
    return CarModel(
        model=model,
        params=p,
        chassis_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis"),
        wheel_bodies=wheel_bodies,
        spin_dofs=np.array([model.jnt_dofadr[j] for j in spin]),
        spin_qpos=np.array([model.jnt_qposadr[j] for j in spin]),
        susp_qpos=np.array([model.jnt_qposadr[j] for j in susp]),
        steer_qpos=np.array([model.jnt_qposadr[j] for j in steer]),
        motor_actuators=np.array([aid(f"motor_{w}") for w in WHEELS]),
        steer_actuators=np.array([aid(f"steer_{w}") for w in ("fl", "fr")]),
        accel_sensor_adr=int(sid("imu_acc")),
        gyro_sensor_adr=int(sid("imu_gyro")),
        static_wheel_centre_height_m=heights,
        static_fz_n=static_fz,
        rolling_radius_m=static_rolling_radius_m(p),
    )


def initial_state(car: CarModel, data: mujoco.MjData, speed_mps: float) -> None:
    """Put the car at static ride height, rolling freely at ``speed_mps`` along +x."""
    mujoco.mj_resetData(car.model, data)
    data.qvel[0] = speed_mps
    data.qvel[car.spin_dofs] = speed_mps / car.static_wheel_centre_height_m
    mujoco.mj_forward(car.model, data)
