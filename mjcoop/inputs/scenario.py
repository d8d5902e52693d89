"""Braking scenarios: what to run, from Python or from a TOML file.

A :class:`Scenario` holds the vehicle parameters, initial speed, road, braking demand,
steering, controller and stop condition. :func:`load_toml` reads the file format
documented in the README and refuses unknown keys, naming them.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mjcoop.errors import SEED, InputError, Range, check_table, non_negative, positive
from mjcoop.inputs.actuator_params import RANGES, check_fields
from mjcoop.inputs.driver_params import DriverParams
from mjcoop.inputs.params import VehicleParams, override
from mjcoop.inputs.road import Patch, Road, surface

if TYPE_CHECKING:
    import numpy as np


def __getattr__(name: str):
    # lazy (PEP 562): ``ROW_BYTES`` as before; the channel table loads numpy, and a bad
    # flag is refused before that (issue 14)
    if name == "ROW_BYTES":
        from mjcoop.channels import ROW_BYTES  # lazy: start-up time (it loads numpy)

        return ROW_BYTES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

MAX_SPEED_KMH = 300.0
MAX_TIME_S = 600.0
MAX_STEPS = 600_000
"""Most physics steps in one run (``max_time_s / vehicle.sim.timestep_s``): 600 s at the
default 1 ms step, 60 s at the finest 0.1 ms. Every step's row of traces stays in memory
(:data:`ROW_BYTES`, 576 bytes, in the recorder and as much again in the result), so
this bounds a run's traces to about 0.65 GB."""
MAX_PATCHES = 1000
"""Most road patches: the tyre kernel looks each wheel's patch up every step."""
MAX_ROAD_M = 1e5
"""Patch starts lie within +-100 km of the start (300 km/h for 600 s is 50 km)."""
DEFAULT_DEMAND_G = 1.5
"""Default demanded deceleration: more than any of the six surfaces allows (dry asphalt
peaks at mu = 1.17), i.e. full braking."""
CONTROLLERS = ("none", "abs", "coop")


def is_fmu(controller: object) -> bool:
    """A controller given as an FMU file name (``NAME.fmu``)."""
    return isinstance(controller, str) and controller.lower().endswith(".fmu")


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise on what the controller sees (standard deviations, SI), from
    a seeded generator: equal seeds give identical runs. All zero by default."""

    wheel_speed_std_rad_s: float = 0.0
    accel_std_mps2: float = 0.0
    booster_pressure_std_pa: float = 0.0
    yaw_rate_std_rad_s: float = 0.0
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return any(getattr(self, f.name) > 0.0 for f in dataclasses.fields(self)
                   if f.name != "seed")

    def validate(self) -> None:
        check_fields(self, "sensors")


RANGES[SensorNoise] = {
    "wheel_speed_std_rad_s": non_negative(100.0, "rad/s"),
    "accel_std_mps2": non_negative(100.0, "m/s^2"),
    "booster_pressure_std_pa": non_negative(1e7, "Pa"),
    "yaw_rate_std_rad_s": non_negative(10.0, "rad/s"),
    "seed": SEED,
}


@dataclass(frozen=True)
class Scenario:
    """One scripted run.

    Parameters
    ----------
    speed_kmh : initial speed, 0 < v <= 300 km/h (km/h at the edge; ``speed_mps`` inside).
    road : a :class:`Road`, or a surface string for a uniform road.
    brake_start_s : time the driver hits the pedal.
    demand_g : demanded deceleration in g (default 1.5: full braking). ``0`` = coast.
    steering : breakpoints ``((t_s, road_wheel_angle_rad), ...)``, linearly
        interpolated and held after the last; empty = straight. Only with
        ``driver.mode = "open_loop"``.
    controller : ``none``, ``abs``, ``coop``, or the path of an FMI 2.0 or 3.0
        co-simulation FMU (``NAME.fmu``, controllers/fmu.py; in a scenario file,
        relative to the file).
    stop_speed_kmh : the run ends when the car is slower than this after braking starts.
    max_time_s : the run ends here in any case.
    lane_half_width_m : half-width of the lane, centred on the car's initial position
        (default 1.75 m: a 3.5 m lane); a straight-ahead or lane-keeping run whose wheel
        centre leaves it is scored ``left_lane``.
    lane_offset_m : the lane centre's lateral position from the car's start (world y,
        left +; default 0: the car starts on the lane centre). The lane runs along x.
    driver : who steers (:class:`mjcoop.inputs.driver_params.DriverParams`, ``[driver]``).
    vehicle : the car (the plant).
    controller_options : the controller's tuning (``[controller]`` keys besides ``name``
        and ``calibration``; ``--controller-option KEY=VALUE``), checked by the controller
        when the run starts (an unknown option or a bad value is refused then, naming it).
    calibration : the vehicle data the controller believes (``[controller.calibration]``,
        laid out as ``[vehicle.*]``): the nominal car unless given, whatever the plant's
        ``vehicle`` is, so that a plant that differs from its calibration can be studied.
    """

    speed_kmh: float = 100.0
    road: Road = field(default_factory=lambda: Road.uniform("mu=0.5"))
    brake_start_s: float = 0.2
    demand_g: float = DEFAULT_DEMAND_G
    steering: tuple[tuple[float, float], ...] = ()
    controller: str = "none"
    controller_options: dict = field(default_factory=dict)
    calibration: VehicleParams = field(default_factory=VehicleParams)
    stop_speed_kmh: float = 0.36
    max_time_s: float = 120.0
    lane_half_width_m: float = 1.75
    lane_offset_m: float = 0.0
    driver: DriverParams = field(default_factory=DriverParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    name: str = "brake"
    hil: dict | None = None
    """The ``[hil]`` table of a scenario file (booster over CAN), kept as written: it is
    hil/'s to check (``hil.runner.HilConfig.from_dict``, which the CLI calls on load and
    ``hil.runner.run_hil`` before a run); None: none."""
    sensors: SensorNoise = field(default_factory=SensorNoise)
    """Noise on the controller's sensors (``[sensors]`` table)."""
    regen_limit: tuple[tuple[float, float], ...] = ()
    """The battery's regenerative power limit per motor over time (``[battery]
    regen_limit_w``): ``(t_s, power_w)`` breakpoints, each held until the next; empty:
    ``vehicle.motor.max_regen_power_w`` throughout."""

    def __post_init__(self):
        if isinstance(self.road, str):
            object.__setattr__(self, "road", Road.uniform(self.road))
        self.validate()

    @property
    def speed_mps(self) -> float:
        return self.speed_kmh / 3.6

    @property
    def stop_speed_mps(self) -> float:
        return self.stop_speed_kmh / 3.6

    @property
    def demand_decel_mps2(self) -> float:
        return self.demand_g * 9.81

    def validate(self) -> None:
        _SPEED.check("speed_kmh", self.speed_kmh)
        _BRAKE_START.check("brake.start_s", self.brake_start_s)
        _DEMAND.check("brake.demand_g", self.demand_g)
        _MAX_TIME.check("max_time_s", self.max_time_s)
        if self.brake_start_s >= self.max_time_s:
            raise InputError(
                f"brake.start_s: must come before max_time_s ({self.max_time_s:g} s), "
                f"got {self.brake_start_s:g}"
            )
        _LANE_HALF_WIDTH.check("lane_half_width_m", self.lane_half_width_m)
        _LANE_OFFSET.check("lane_offset_m", self.lane_offset_m)
        _STOP_SPEED.check("stop_speed_kmh", self.stop_speed_kmh)
        if not self.stop_speed_kmh < self.speed_kmh:
            raise InputError(
                f"stop_speed_kmh: must be > 0 and below the initial speed, got {self.stop_speed_kmh:g}"
            )
        # any name: a controller may be registered at run time
        # (mjcoop.sim.controller.register_controller); an unknown one is refused when the
        # run starts, before anything is simulated or written
        if not isinstance(self.controller, str) or not self.controller.strip():
            raise InputError(f"controller: must be a name ({', '.join(CONTROLLERS)}, ...) or "
                             f"an FMU file (NAME.fmu), got {self.controller!r}")
        if not isinstance(self.controller_options, dict) or not all(
                isinstance(k, str) for k in self.controller_options):
            raise InputError(f"controller: options must be a table of KEY = VALUE, got "
                             f"{self.controller_options!r}")
        if not isinstance(self.calibration, VehicleParams):
            raise InputError("controller.calibration: must be vehicle parameters "
                             "(a table laid out as [vehicle.*])")
        self.calibration.validate()
        last = -math.inf
        for t, a in self.steering:
            _STEER_T.check("steering.t_s", t)
            _STEER_ANGLE.check("steering.angle_rad", a)
            if t < last:
                raise InputError("steering: breakpoints must be in increasing time")
            last = t
        self.driver.validate()
        if self.steering and self.driver.mode != "open_loop":
            raise InputError(f"steering: breakpoints are for driver.mode = \"open_loop\"; "
                             f"driver.mode is {self.driver.mode!r}")
        if len(self.road.patches) > MAX_PATCHES:
            raise InputError(f"road: at most {MAX_PATCHES} patches, got {len(self.road.patches)}")
        self.vehicle.validate()
        lock = self.vehicle.steering.max_road_wheel_angle_rad
        for _, a in self.steering:
            if abs(a) > lock:
                raise InputError(
                    f"steering.angle_deg: must lie within the steering lock "
                    f"vehicle.steering.max_road_wheel_angle_rad ({math.degrees(lock):g} deg), "
                    f"got {math.degrees(a):g}"
                )
        self.sensors.validate()
        last = -math.inf
        for i, row in enumerate(self.regen_limit):
            if not (isinstance(row, tuple) and len(row) == 2):
                raise InputError(f"battery.regen_limit_w[{i}]: must be [t_s, power_w]")
            t_s = _REGEN_T.check(f"battery.regen_limit_w[{i}] t_s", row[0])
            _REGEN_W.check(f"battery.regen_limit_w[{i}] power_w", row[1])
            if t_s <= last:
                raise InputError(f"battery.regen_limit_w[{i}]: times must increase, got "
                                 f"{t_s:g} s after {last:g} s")
            last = t_s
        steps = self.max_time_s / self.vehicle.sim.timestep_s
        if steps > MAX_STEPS:
            # lazy: start-up time (the channel table loads numpy; a bad flag is refused first)
            from mjcoop.channels import ROW_BYTES

            raise InputError(
                f"max_time_s: {self.max_time_s:g} s at vehicle.sim.timestep_s = "
                f"{self.vehicle.sim.timestep_s:g} s is {steps:,.0f} physics steps, more than "
                f"{MAX_STEPS:,} (every step's traces stay in memory: {ROW_BYTES} bytes each, "
                f"twice); lower max_time_s or raise vehicle.sim.timestep_s"
            )

    def regen_limit_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The regenerative limit's breakpoints ``(t_s, power_w)``, held; the first one
        holds from t = 0 too."""
        import numpy as np  # lazy: start-up time (a bad flag is refused before numpy loads)

        rows = self.regen_limit or ((0.0, self.vehicle.motor.max_regen_power_w),)
        return np.array([float(r[0]) for r in rows]), np.array([float(r[1]) for r in rows])

    def steering_table(self) -> tuple[np.ndarray, np.ndarray]:
        import numpy as np  # lazy: start-up time (a bad flag is refused before numpy loads)

        if not self.steering:
            return np.array([0.0]), np.array([0.0])
        t = np.array([s[0] for s in self.steering])
        a = np.array([s[1] for s in self.steering])
        return t, a

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "speed_kmh": self.speed_kmh,
            "road": self.road.describe(),
            "road_peak_mu_min": self.road.peak_mu,
            "road_peak_mu_max": self.road.peak_mu_max,
            "brake_start_s": self.brake_start_s,
            "demand_g": self.demand_g,
            "steering_deg": [(t, math.degrees(a)) for t, a in self.steering],
            "controller": self.controller,
            "controller_options": dict(self.controller_options),
            "calibration": dataclasses.asdict(self.calibration),
            "stop_speed_kmh": self.stop_speed_kmh,
            "max_time_s": self.max_time_s,
            "lane_half_width_m": self.lane_half_width_m,
            "lane_offset_m": self.lane_offset_m,
            "driver": dataclasses.asdict(self.driver),
            "hil": self.hil,
            "sensors": dataclasses.asdict(self.sensors),
            "regen_limit": [list(r) for r in self.regen_limit],
            "vehicle": dataclasses.asdict(self.vehicle),
        }


_SPEED = positive(MAX_SPEED_KMH, "km/h")
_BRAKE_START = non_negative(MAX_TIME_S, "s")
_DEMAND = non_negative(3.0, "g")
_MAX_TIME = positive(MAX_TIME_S, "s")
_STOP_SPEED = positive(MAX_SPEED_KMH, "km/h")
_LANE_HALF_WIDTH = Range(0.5, 50.0, "m")
_LANE_OFFSET = Range(-50.0, 50.0, "m")
_STEER_T = non_negative(MAX_TIME_S, "s")
_STEER_ANGLE = Range(-0.6, 0.6, "rad")
_STEER_DEG = Range(-34.0, 34.0, "deg")
_FROM_M = Range(-MAX_ROAD_M, MAX_ROAD_M, "m")
_REGEN_T = non_negative(MAX_TIME_S, "s")
_REGEN_W = non_negative(1e6, "W")


_TOP_KEYS = {"name", "speed_kmh", "controller", "max_time_s", "stop_speed_kmh",
             "lane_half_width_m", "lane_offset_m", "brake",
             "road", "steering", "driver", "vehicle", "hil", "sensors", "battery"}
_BRAKE_KEYS = {"start_s", "demand_g"}
_ROAD_KEYS = {"from_m", "surface", "left", "right"}
_STEER_KEYS = {"t_s", "angle_deg"}



def from_dict(doc: dict, base: Scenario | None = None) -> Scenario:
    """Build a scenario from the TOML document structure (see the README)."""
    made = [base] if base is not None else []

    def base_() -> Scenario:
        # the default scenario, made only once needed (its road loads numpy): a bad key
        # is refused before that (issue 14)
        if not made:
            made.append(Scenario())
        return made[0]

    check_table(doc, _TOP_KEYS, "scenario")
    kw: dict[str, Any] = {}
    for key in ("name", "speed_kmh", "controller", "max_time_s", "stop_speed_kmh",
                "lane_half_width_m", "lane_offset_m"):
        if key in doc:
            kw[key] = doc[key]
    if isinstance(doc.get("controller"), dict):
        kw.update(_controller_table(doc["controller"], base_()))
    if "brake" in doc:
        brake = check_table(doc["brake"], _BRAKE_KEYS, "brake")
        if "start_s" in brake:
            kw["brake_start_s"] = brake["start_s"]
        if "demand_g" in brake:
            kw["demand_g"] = brake["demand_g"]
    if "road" in doc:
        kw["road"] = _road(doc["road"])
    if "steering" in doc:
        rows = doc["steering"]
        if not isinstance(rows, list):
            raise InputError("steering: must be an array of tables [[steering]] with t_s and angle_deg")
        steer = []
        for i, row in enumerate(rows):
            check_table(row, _STEER_KEYS, f"steering[{i}]")
            if set(row) != _STEER_KEYS:
                raise InputError(f"steering[{i}]: needs both t_s and angle_deg")
            t_s = _STEER_T.check(f"steering[{i}].t_s", row["t_s"])
            angle = _STEER_DEG.check(f"steering[{i}].angle_deg", row["angle_deg"])
            steer.append((t_s, math.radians(angle)))
        kw["steering"] = tuple(steer)
    if "vehicle" in doc:
        kw["vehicle"] = override(base_().vehicle, doc["vehicle"])
    if "battery" in doc:
        battery = check_table(doc["battery"], {"regen_limit_w"}, "battery")
        if "regen_limit_w" in battery:
            lim = battery["regen_limit_w"]
            if isinstance(lim, list):
                if not lim or not all(isinstance(r, list) and len(r) == 2 for r in lim):
                    raise InputError("battery.regen_limit_w: a number (W per motor) or a "
                                     "list of [t_s, power_w] breakpoints")
                kw["regen_limit"] = tuple((r[0], r[1]) for r in lim)
            else:
                kw["regen_limit"] = ((0.0, lim),)
    if "sensors" in doc:
        names = {f.name for f in dataclasses.fields(SensorNoise)}
        table = check_table(doc["sensors"], names, "sensors")
        kw["sensors"] = SensorNoise(**table)
    if "driver" in doc:
        names = {f.name for f in dataclasses.fields(DriverParams)}
        table = dict(check_table(doc["driver"], names, "driver"))
        if "mode" in table and not isinstance(table["mode"], str):
            raise InputError(f"driver.mode: must be a string, got {table['mode']!r}")
        for key, value in table.items():
            if key != "mode":
                table[key] = RANGES[DriverParams][key].check(f"driver.{key}", value)
        kw["driver"] = DriverParams(**table)
    if "hil" in doc:
        # the [hil] table belongs to hil/ (hil.runner.HilConfig checks every key); the core
        # keeps it whole and never imports hil, and the CLI checks it on load
        if not isinstance(doc["hil"], dict):
            raise InputError(f"hil: must be a table, got {doc['hil']!r}")
        kw["hil"] = dict(doc["hil"])
    for key in ("name", "controller"):
        if key in kw and not isinstance(kw[key], str):
            raise InputError(f"{key}: must be a string, got {kw[key]!r}")
    return dataclasses.replace(base_(), **kw)


def _controller_table(table: dict, base: Scenario) -> dict[str, Any]:
    """``[controller]``: ``name`` (or ``fmu``), ``calibration`` (as ``[vehicle.*]``), and
    the controller's own options (every other key, checked by the controller)."""
    table = dict(table)
    out: dict[str, Any] = {}
    if "name" in table and "fmu" in table:
        raise InputError("controller: give name or fmu, not both")
    name = table.pop("name", table.pop("fmu", base.controller))
    if not isinstance(name, str):
        raise InputError(f"controller.name: must be a string, got {name!r}")
    out["controller"] = name
    if "calibration" in table:
        out["calibration"] = override(VehicleParams(), table.pop("calibration"),
                                      "controller.calibration")
    for key, value in table.items():
        if isinstance(value, dict):
            raise InputError(f"controller.{key}: unknown table; [controller] holds name, "
                             f"calibration and the controller's options (KEY = VALUE)")
    out["controller_options"] = table
    return out


def _road(rows: Any) -> Road:
    if isinstance(rows, str):
        return Road.uniform(rows)
    if not isinstance(rows, list) or not rows:
        raise InputError('road: must be a surface string or an array of tables [[road]]')
    if len(rows) > MAX_PATCHES:
        raise InputError(f"road: at most {MAX_PATCHES} patches, got {len(rows)}")
    patches = []
    for i, row in enumerate(rows):
        where = f"road[{i}]"
        check_table(row, _ROAD_KEYS, where)
        start = row.get("from_m", -math.inf if i == 0 else None)
        if start is None:
            raise InputError(f"{where}.from_m: required for every patch but the first")
        if not (i == 0 and "from_m" not in row):
            start = _FROM_M.check(f"{where}.from_m", start)
        if "surface" in row:
            if "left" in row or "right" in row:
                raise InputError(f"{where}: give either surface or left and right, not both")
            left = right = surface(row["surface"])
        elif "left" in row and "right" in row:
            left, right = surface(row["left"]), surface(row["right"])
        else:
            raise InputError(f"{where}: needs surface, or left and right (split-mu)")
        if patches and start <= patches[-1].start_m:
            raise InputError(f"{where}.from_m: patches must be in increasing from_m")
        patches.append(Patch(float(start), left, right))
    return Road(tuple(patches))


MAX_FILE_BYTES = 10**7
"""A scenario file is text a person writes: 10 MB is far beyond any."""


def read_toml(path: str | Path, what: str = "scenario") -> dict:
    """The TOML document in ``path``, or :class:`InputError` naming ``what`` (a missing
    or unreadable file, one over :data:`MAX_FILE_BYTES`, not UTF-8, not TOML, nested too
    deeply). The one reader of every TOML file mjcoop is given (scenarios, sweep specs)."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_FILE_BYTES:
            raise InputError(f"{what}: {p} is larger than {MAX_FILE_BYTES // 10**6} MB")
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{what}: cannot read {p}: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what}: {p} is not UTF-8 text (byte {exc.start}); TOML files "
                         f"are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what}: {p} is not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{what}: {p} nests tables or arrays too deeply") from None


def load_toml(path: str | Path) -> Scenario:
    """Read a scenario file. Raises :class:`InputError` on a missing file, bad TOML or an
    unknown or malformed key."""
    p = Path(path)
    doc = read_toml(p)
    sc = from_dict(doc)
    if is_fmu(sc.controller) and not Path(sc.controller).is_absolute():
        # an FMU named in a scenario file sits beside it, wherever the run starts from
        sc = dataclasses.replace(sc, controller=str(p.parent / sc.controller))
    if "name" not in doc:
        sc = dataclasses.replace(sc, name=p.stem)
    return sc
