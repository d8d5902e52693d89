"""mjcoop.outputs.rerun: .rrd round trip through rerun's own reader and CLI, on synthetic Results.

References are independent of the module: the expected stored values are computed here
from the arrays with the documented conversions (km/h = m/s * 3.6, bar = Pa / 1e5),
time stamps from ``time_s`` directly, rotations with scipy.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from mjcoop.outputs import rerun as rerun_log
from mjcoop.outputs.rerun.record import _new_recording
from mjcoop.outputs.rerun.series import SeriesWriter, _result_channels
from mjcoop.sim.result import PLANT_CHANNELS, WHEELS, Result

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader
from rrd_helpers import (
    _chunks,
    _expected_ns,
    _read_series,
    _read_static,
    assert_round_trip,
    assert_rrd_verifies,
)

N = 6000  # 6 s at 1 kHz
DT = 1e-3


@dataclass
class _Scenario:
    name: str = "split_mu_abs"
    v0_kmh: float = 100.0
    controller: dict = field(default_factory=lambda: {"kind": "abs", "slip_target": 0.12})

    def to_dict(self) -> dict:
        return asdict(self)


def make_result(seed: int = 0, v0: float = 27.78, decel: float = 8.0, n: int = N) -> Result:
    """A braking-like run: constant-ish deceleration, ABS-like slip cycling, booster lag."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    t_on = 0.5
    braking = t >= t_on
    a = np.where(braking, -decel * (1 - np.exp(-(t - t_on) / 0.1)), 0.0)
    v = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * DT)]), 0.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    yaw = 0.02 * np.sin(0.7 * t) * braking
    y = 0.05 * np.sin(0.5 * t)
    pitch = 0.01 * braking + 0.001 * rng.standard_normal(n)
    r_roll = 0.305
    phase = np.array([0.0, 0.9, 1.7, 2.5])
    slip = np.where(braking[:, None], 0.1 + 0.06 * np.sin(2 * np.pi * 8 * t[:, None] + phase), 0.0)
    slip += 0.002 * rng.standard_normal((n, 4))
    wlin = v[:, None] * (1 - slip)
    omega = wlin / r_roll
    body_x = np.array([1.12, 1.12, -1.43, -1.43])
    body_y = np.array([0.75, -0.75, 0.75, -0.75])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    wx = x[:, None] + c * body_x - s * body_y
    wy = y[:, None] + s * body_x + c * body_y
    p_cmd = np.where(braking, 80e5, 0.0)
    p_boost = np.concatenate([[0.0], np.zeros(n - 1)])
    for k in range(1, n):
        p_boost[k] = p_boost[k - 1] + (p_cmd[k] - p_boost[k - 1]) * DT / 0.05
    caliper = p_boost[:, None] * (0.8 + 0.2 * np.cos(2 * np.pi * 8 * t[:, None] + phase))
    fz = np.array([4200.0, 4200.0, 2800.0, 2800.0]) + 900.0 * (a[:, None] / -9.81) * np.array(
        [1, 1, -1, -1]
    )
    road_mu = np.where(np.array([True, False, True, False])[None, :], 0.3, 0.9) * np.ones((n, 1))
    traces = {
        "time_s": t,
        "x_m": x,
        "y_m": y,
        "z_m": 0.55 - 0.02 * braking,
        "yaw_rad": yaw,
        "pitch_rad": pitch,
        "yaw_rate_rad_s": np.gradient(yaw, DT),
        "vehicle_speed_mps": v,
        "vehicle_accel_mps2": a + 0.05 * rng.standard_normal(n),
        "demand_decel_mps2": np.where(braking, 8.0, 0.0),
        "booster_pressure_cmd_pa": p_cmd,
        "booster_pressure_pa": p_boost,
        "ground_speed_mps": np.hypot(v, 0.01 * v),
        "roll_rad": 0.002 * np.sin(t),
        "handwheel_angle_rad": np.round(0.3 * np.sin(2.0 * t), 2),  # held: changes in steps
        "regen_limit_w": np.where(t < 2.0, 16000.0, 0.0),  # held: one step
        "wheel_speed_rad_s": omega,
        "wheel_linear_speed_mps": wlin,
        "slip": slip,
        "slip_angle_rad": 0.01 * rng.standard_normal((n, 4)),
        "fz_n": fz,
        "fx_n": -road_mu * fz * np.clip(slip / 0.12, 0, 1),
        "fy_n": 50.0 * rng.standard_normal((n, 4)),
        "road_mu": road_mu,
        "caliper_pressure_pa": caliper,
        "brake_torque_nm": caliper * 23.5e-5,
        "motor_torque_cmd_nm": -np.where(braking[:, None], 300.0, 0.0) * np.ones((1, 4)),
        "motor_torque_nm": -np.where(braking[:, None], 290.0, 0.0) * np.ones((1, 4)),
        "wheel_x_m": wx,
        "wheel_y_m": wy,
    }
    assert set(traces) == set(PLANT_CHANNELS)
    ctrl = {
        "mu_est": np.clip(road_mu + 0.05 * rng.standard_normal((n, 4)), 0, 1.2),
        "t_limit_nm": 400.0 + 100.0 * rng.standard_normal((n, 4)),
        "abs_phase": (np.floor(t * 16)[:, None].astype(np.int64) + np.arange(4)) % 4,
        "mode": (t > 1.0).astype(np.int64) + (t > 3.0),
    }
    units = {k: u for k, (u, _, _) in PLANT_CHANNELS.items()}
    units.update({"mu_est": "1", "t_limit_nm": "N m", "abs_phase": "1", "mode": "1"})
    patches = [
        {"start_m": 0.0, "end_m": 40.0, "side": "both", "surface": "dry_asphalt", "peak_mu": 0.9},
        {"start_m": 40.0, "end_m": 120.0, "side": "left", "surface": "ice", "peak_mu": 0.3},
        {
            "start_m": 40.0,
            "end_m": 120.0,
            "side": "right",
            "surface": "dry_asphalt",
            "peak_mu": 0.9,
        },
    ]
    return Result(
        scenario=_Scenario(),
        traces=traces,
        controller_traces=ctrl,
        units=units,
        summary={"stopping_distance_m": float(x[-1]), "stop_time_s": 4.1, "max_yaw_rad": 0.02},
        road_patches=patches,
    )


# --- reading back with rerun's own reader --------------------------------------------


@pytest.fixture(scope="module")
def result() -> Result:
    return make_result()


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, result) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    rerun_log.save_rrd(result, path)
    return path


def test_signals_round_trip_sample_by_sample(rrd, result):
    t = result.traces["time_s"]
    tr, ct = result.traces, result.controller_traces
    kmh, bar, same = (lambda v: v * 3.6), (lambda v: v / 1e5), (lambda v: v)
    # (entity, wheel instance) -> (the entity's whole trace as recorded, the documented
    # display conversion, drawn as steps); a per-wheel entity holds fl fr rl rr in order
    checks = {
        ("/vehicle/speed", None): (tr["vehicle_speed_mps"], kmh, False),
        ("/wheel/speed", 0): (tr["wheel_linear_speed_mps"], kmh, False),
        ("/wheel/slip", 2): (tr["slip"], same, False),
        ("/booster/pressure", None): (tr["booster_pressure_pa"], bar, True),  # 200 Hz block
        ("/wheel/pressure", 3): (tr["caliper_pressure_pa"], bar, False),
        ("/wheel/motor_torque", 1): (tr["motor_torque_nm"], same, True),  # N m, as recorded
        ("/controller/mu_est", 0): (ct["mu_est"], same, True),
        ("/controller/abs_phase", 3): (ct["abs_phase"].astype(float), same, True),
        ("/controller/mode", None): (ct["mode"].astype(float), same, True),
        # the car's position: one entity, x y z (z alone changes once)
        ("/vehicle/position", 2): (np.stack([tr["x_m"], tr["y_m"], tr["z_m"]], axis=1), same,
                                   False),
    }
    assert np.max(np.abs(_expected_ns(t) * 1e-9 - t)) < 1e-12
    ns_ref = _expected_ns(t)
    for (entity, inst), (raw, shown, steps) in checks.items():
        raw = np.ascontiguousarray(raw, dtype=np.float64)
        ref = shown(raw if inst is None else raw[:, inst])
        width = raw.shape[1] if raw.ndim == 2 else 1
        stored = assert_round_trip(rrd, entity, t, ref, instance=inst, width=width)
        try:
            mode = _read_static(rrd, entity, "SeriesLines:interpolation_mode")
        except AssertionError:
            mode = None  # not logged: the viewer's default, linear
        assert (mode == [2]) if steps else (mode is None), (entity, mode)  # 2: StepAfter
        # stored: the first and last rows, each row where a series of the entity differs
        # from the row before, and for lines also the row before it
        bits = raw.view(np.int64)
        differs = bits[1:] != bits[:-1]
        change = np.flatnonzero(differs if differs.ndim == 1 else differs.any(axis=1)) + 1
        rows = {0, len(raw) - 1, *change.tolist()}
        if not steps:
            rows |= set((change - 1).tolist())
            ns, vals = _read_series(rrd, entity, instance=inst, width=width)
            # the line through the stored points is the line through every sample
            np.testing.assert_array_equal(np.interp(ns_ref, ns, vals), ref, err_msg=entity)
        assert stored == len(rows), entity
        if entity == "/wheel/slip":
            assert stored == N  # noisy: every sample
        if entity == "/controller/mode":
            assert stored < N / 100  # held: a handful


def test_units_in_series_names(rrd):
    assert _read_static(rrd, "/vehicle/speed", "SeriesLines:names") == ["vehicle speed [km/h]"]
    assert _read_static(rrd, "/booster/pressure", "SeriesLines:names") == ["booster pressure [bar]"]
    assert _read_static(rrd, "/wheel/slip", "SeriesLines:names") == [
        f"{w} slip [-]" for w in WHEELS]
    assert _read_static(rrd, "/controller/t_limit", "SeriesLines:names") == [
        f"{w} T_limit [N·m]" for w in WHEELS]
    assert _read_static(rrd, "/vehicle/position", "SeriesLines:names") == [
        "x [m]", "y [m]", "z [m]"]
    assert _read_static(rrd, "/vehicle/attitude", "SeriesLines:names") == [
        "yaw [rad]", "pitch [rad]", "roll [rad]"]


def test_rrd_verify_cli(rrd):
    assert_rrd_verifies(rrd)


def test_two_prefixes_in_one_file(tmp_path):
    r_abs, r_coop = make_result(seed=1, decel=7.0), make_result(seed=2, decel=9.0)
    path = rerun_log.save_rrd({"abs": r_abs, "coop": r_coop}, tmp_path / "cmp.rrd")
    for name, r in (("abs", r_abs), ("coop", r_coop)):
        t = r.traces["time_s"]
        assert_round_trip(path, f"/{name}/vehicle/speed", t, r.traces["vehicle_speed_mps"] * 3.6)
        assert_round_trip(path, f"/{name}/wheel/slip", t, r.traces["slip"][:, 1], instance=1)
        assert _read_static(path, f"/{name}/vehicle/speed", "SeriesLines:names") == [
            f"{name}: vehicle speed [km/h]"
        ]
    assert not _chunks(path, "/vehicle/speed")  # nothing outside the prefixes
    assert_rrd_verifies(path)


def _views(node):
    if hasattr(node, "class_identifier"):
        yield node
    for child in getattr(node, "contents", None) or []:
        if not isinstance(child, str):
            yield from _views(child)


def test_blueprint_is_in_file_and_points_at_logged_entities(tmp_path):
    path = rerun_log.save_rrd({"abs": make_result(1), "coop": make_result(2)}, tmp_path / "bp.rrd")
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1
    logged = {ch.entity_path for ch in reader.stream()}
    bp = rerun_log.blueprint(["abs/", "coop/"])
    views = list(_views(bp.root_container))
    series = [v for v in views if v.class_identifier == "TimeSeries"]
    assert {v.name for v in series} >= {
        "speeds [km/h]",
        "slip [-]",
        "pressure [bar]",
        "mu est / road mu [-]",
        "T_limit [N·m]",
    }
    for v in series:
        assert any(c.startswith("/abs/") for c in v.contents) and any(
            c.startswith("/coop/") for c in v.contents
        )
        missing = [c for c in v.contents if c not in logged]
        assert not missing, (v.name, missing)
    speeds = next(v for v in series if v.name.startswith("speeds"))
    assert set(speeds.contents) == {
        f"/{p}/{e}" for p in ("abs", "coop") for e in ("vehicle/speed", "wheel/speed")}
    assert any(v.class_identifier == "3D" for v in views)
    # no blueprint when asked not to
    reader2 = RrdReader(rerun_log.save_rrd(make_result(), tmp_path / "nobp.rrd", blueprint=False))
    assert reader2.blueprints() == []


def test_3d_view_frames_the_first_car_s_path(tmp_path):
    """The 3D view's eye looks at the middle of the first run's path (its x_m, y_m) from
    behind the car (it drives along +x) and above, and sees the whole path within 35
    degrees of its axis (any usual field of view is wider): not the whole road strip
    from far away, nor a point the car has left."""
    r = make_result(1)
    x, y = r.traces["x_m"], r.traces["y_m"]
    bp = rerun_log.blueprint(["abs/", "coop/"], rerun_log.path_extent({"abs": r}))
    (view,) = [v for v in _views(bp.root_container) if v.class_identifier == "3D"]
    eye = view.properties["EyeControls3D"]
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0])
    pos = np.asarray(eye.position.as_arrow_array().to_pylist()[0])
    assert target[0] == pytest.approx((x.min() + x.max()) / 2)
    assert target[1] == pytest.approx((y.min() + y.max()) / 2)
    axis = (target - pos) / np.linalg.norm(target - pos)
    assert axis[0] > 0.0 and pos[2] > 2.0  # from behind and above
    for px, py in ((x[0], y[0]), (x[-1], y[-1])):
        ray = np.array([px, py, 0.0]) - pos
        angle = np.degrees(np.arccos(ray @ axis / np.linalg.norm(ray)))
        assert angle < 35.0, (px, py, angle)
    assert eye.tracking_entity.as_arrow_array().to_pylist() == ["/abs/world/vehicle"]


def test_3d_transforms_and_road(rrd, result):
    from scipy.spatial.transform import Rotation

    tr = result.traces
    for ch in _chunks(rrd, "/world/vehicle"):
        if not ch.is_static:
            rb = ch.to_record_batch()
            break
    else:
        raise AssertionError("no vehicle transform")
    ns = rb.column(rerun_log.TIMELINE).cast(pa.int64()).to_numpy()
    idx = np.searchsorted(_expected_ns(tr["time_s"]), ns)
    np.testing.assert_array_equal(_expected_ns(tr["time_s"])[idx], ns)
    assert 250 <= len(ns) <= 400  # ~50 Hz over 6 s
    assert idx[-1] == N - 1
    trans = np.array(rb.column("Transform3D:translation").flatten().to_pylist())
    ref = np.stack([tr["x_m"][idx], tr["y_m"][idx], tr["z_m"][idx]], axis=1)
    np.testing.assert_allclose(trans, ref, rtol=1e-6, atol=1e-5)  # stored as float32
    quat = np.array(rb.column("Transform3D:quaternion").flatten().to_pylist())
    q_ref = Rotation.from_euler(
        "ZY", np.stack([tr["yaw_rad"][idx], tr["pitch_rad"][idx]], axis=1)
    ).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(quat * q_ref, axis=1)), 1.0, atol=1e-6)
    # nose-down pitch positive: the nose (body +x) goes down
    nose = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(nose[:, 2], -np.sin(tr["pitch_rad"][idx]), atol=1e-5)

    # wheels follow wheel_x_m / wheel_y_m
    for i, w in enumerate(WHEELS):
        rbw = next(
            c for c in _chunks(rrd, f"/world/wheel_{w}") if not c.is_static
        ).to_record_batch()
        tw = np.array(rbw.column("Transform3D:translation").flatten().to_pylist())
        np.testing.assert_allclose(tw[:, 0], tr["wheel_x_m"][idx, i], rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(tw[:, 1], tr["wheel_y_m"][idx, i], rtol=1e-6, atol=1e-4)

    # road patches: static, one box each, fixed colour per surface
    colors = _read_static(rrd, "/world/road", "Boxes3D:colors")
    labels = _read_static(rrd, "/world/road", "Boxes3D:labels")
    assert len(colors) == len(result.road_patches) == len(labels)
    by_surface = {}
    for patch, color in zip(result.road_patches, colors):
        by_surface.setdefault(patch["surface"], set()).add(color)
    assert all(len(c) == 1 for c in by_surface.values())
    assert by_surface["ice"] != by_surface["dry_asphalt"]
    assert not any(not c.is_static for c in _chunks(rrd, "/world/road"))


def test_text_documents(rrd, result):
    scen = _read_static(rrd, "/info/scenario", "TextDocument:text")[0]
    assert "split_mu_abs" in scen and "slip_target" in scen and "0.12" in scen
    summ = _read_static(rrd, "/info/summary", "TextDocument:text")[0]
    assert "stopping_distance_m" in summ and f"{result.summary['stopping_distance_m']:.6g}" in summ
    assert _read_static(rrd, "/info/summary", "TextDocument:media_type") == ["text/markdown"]
    road = _read_static(rrd, "/info/road", "TextDocument:text")[0]
    assert "ice" in road and "left" in road


def test_scenario_without_to_dict_uses_repr(tmp_path):
    r = make_result()
    r.scenario = ("plain", 3)
    path = rerun_log.save_rrd(r, tmp_path / "repr.rrd")
    assert "('plain', 3)" in _read_static(path, "/info/scenario", "TextDocument:text")[0]


def test_explicit_stream_does_not_touch_global(tmp_path):
    rr.set_global_data_recording(None) if hasattr(rr, "set_global_data_recording") else None
    rerun_log.save_rrd(make_result(), tmp_path / "g.rrd")
    assert rr.get_global_data_recording() is None
    with pytest.raises(TypeError):
        rerun_log.log_result(make_result(), None)


def test_telemetry_disabled():
    assert os.environ["TELEMETRY_ENABLED"] == "false"
    assert rerun_log.TELEMETRY_ENV == {"TELEMETRY_ENABLED": "false"}


@pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")
def test_save_rrd_opens_no_inet_socket(tmp_path):
    tests_dir, repo_dir = Path(__file__).resolve().parent, Path(__file__).resolve().parents[2]
    script = textwrap.dedent(
        f"""
        import sys; sys.path[:0] = [{str(tests_dir)!r}, {str(repo_dir / "tests")!r}, {str(repo_dir)!r}]
        from test_rerun_log import make_result
        from mjcoop.outputs import rerun as rerun_log
        rerun_log.save_rrd(make_result(n=500), {str(tmp_path / "net.rrd")!r})
        """
    )
    log = tmp_path / "strace.txt"
    env = {k: v for k, v in os.environ.items() if k != "TELEMETRY_ENABLED"}
    proc = subprocess.run(
        [
            "strace",
            "-f",
            "-qq",
            "-e",
            "trace=socket,connect",
            "-o",
            str(log),
            sys.executable,
            "-c",
            script,
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    if proc.returncode != 0 and "ptrace" in proc.stderr:
        pytest.skip("ptrace not permitted")
    assert proc.returncode == 0, proc.stderr
    calls = log.read_text()
    assert "AF_INET" not in calls, calls
    assert (tmp_path / "net.rrd").stat().st_size > 0


def test_stream_argument_handling(monkeypatch):
    r = make_result(n=200)
    with pytest.raises(ValueError):
        rerun_log.stream(r, spawn=True, connect_url="rerun+http://127.0.0.1:9876/proxy")
    with pytest.raises(TypeError):
        rerun_log.stream(r, connect_url=9876)
    with pytest.raises(TypeError):
        rerun_log.stream([r])
    calls = []
    monkeypatch.setattr(
        rr.RecordingStream,
        "connect_grpc",
        lambda self, url=None, *, default_blueprint=None: calls.append(("connect", url)),
    )
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: calls.append(("spawn", kw)))
    rec = rerun_log.stream({"abs": r, "coop": r}, connect_url="rerun+http://127.0.0.1:9/proxy")
    assert calls == [("connect", "rerun+http://127.0.0.1:9/proxy")]
    assert isinstance(rec, rr.RecordingStream)
    rerun_log.stream(r, spawn=True)
    assert calls[-1][0] == "spawn" and "default_blueprint" in calls[-1][1]
    rerun_log.stream(r)
    assert calls[-1] == ("connect", None)


def test_bad_inputs(tmp_path):
    r = make_result(n=100)
    r.controller_traces["weird"] = np.zeros((100, 3))
    with pytest.warns(UserWarning, match="weird"):
        rerun_log.save_rrd(r, tmp_path / "w.rrd")
    with pytest.raises(ValueError):
        rerun_log.save_rrd({}, tmp_path / "e.rrd")
    with pytest.raises(ValueError):
        rerun_log.save_rrd({"a b": r, "a_b": r}, tmp_path / "c.rrd")


def test_open_ended_road_patch_is_drawn_over_the_driven_range(tmp_path):
    r = make_result(n=1000)
    r.road_patches = [
        {"start_m": -np.inf, "end_m": np.inf, "side": "both", "surface": "mu=0.5", "peak_mu": 0.5}
    ]
    path = rerun_log.save_rrd(r, tmp_path / "inf.rrd")
    centers = np.array(_read_static(path, "/world/road", "Boxes3D:centers"))
    halves = np.array(_read_static(path, "/world/road", "Boxes3D:half_sizes"))
    assert centers.shape == (1, 3) and np.isfinite(centers).all() and np.isfinite(halves).all()
    x = r.traces["x_m"]
    assert centers[0, 0] - halves[0, 0] <= x.min() and centers[0, 0] + halves[0, 0] >= x.max()
    ice, asphalt = rerun_log.SURFACE_COLORS["ice"], rerun_log.SURFACE_COLORS["dry_asphalt"]
    (color,) = _read_static(path, "/world/road", "Boxes3D:colors")
    rgb = [(color >> 24) & 255, (color >> 16) & 255, (color >> 8) & 255]
    assert all(min(a, b) <= c <= max(a, b) for a, b, c in zip(ice, asphalt, rgb))


def test_pieces_give_the_same_file_content_as_one_push(tmp_path, result):
    """Rows handed on in pieces of any size (as a run produces them) are stored exactly
    as when all are handed on at once: the change rule looks one row across each cut."""
    n = len(result.traces["time_s"])
    rng = np.random.default_rng(7)
    cuts = np.unique(np.concatenate([[1, 2, 3], rng.integers(1, n, 40)]))
    paths = {}
    for kind, pieces in (("whole", [n]), ("pieces", [*cuts.tolist(), n])):
        rec = _new_recording([("", result)])
        paths[kind] = tmp_path / f"{kind}.rrd"
        rec.save(paths[kind])
        w = SeriesWriter(rec, "", 0, [(result.traces["time_s"],
                                               _result_channels(result, n))])
        w.statics()
        for rows in pieces[:-1]:
            w.push(0, int(rows))
        w.push(0, n, final=True)
        rec.flush()
        rec.disconnect()
    for entity, names in rerun_log.entity_paths(result).items():
        for inst in [None] if len(names) == 1 else range(len(names)):
            a = _read_series(paths["whole"], "/" + entity, instance=inst, width=len(names))
            b = _read_series(paths["pieces"], "/" + entity, instance=inst, width=len(names))
            np.testing.assert_array_equal(a[0], b[0], err_msg=entity)
            np.testing.assert_array_equal(a[1], b[1], err_msg=entity)
    assert len([c for c in _chunks(paths["pieces"], "/vehicle/speed") if not c.is_static]) > 10


# --- a real run, every series --------------------------------------------------------

# docs/rerun.md's entity table: plant trace -> (entity, per wheel)
_DOC_PATHS = {
    "vehicle_speed_mps": ("vehicle/speed", False), "vehicle_accel_mps2": ("vehicle/accel", False),
    "demand_decel_mps2": ("vehicle/demand_decel", False),
    "yaw_rate_rad_s": ("vehicle/yaw_rate", False),
    "ground_speed_mps": ("vehicle/ground_speed", False),
    "handwheel_angle_rad": ("driver/handwheel", False),
    "regen_limit_w": ("battery/regen_limit", False),
    "booster_pressure_cmd_pa": ("booster/pressure_cmd", False),
    "booster_pressure_pa": ("booster/pressure", False),
    "wheel_linear_speed_mps": ("speed", True), "slip": ("slip", True),
    "slip_angle_rad": ("slip_angle", True), "fz_n": ("fz", True), "fx_n": ("fx", True),
    "fy_n": ("fy", True), "road_mu": ("road_mu", True), "caliper_pressure_pa": ("pressure", True),
    "brake_torque_nm": ("brake_torque", True), "motor_torque_cmd_nm": ("motor_torque_cmd", True),
    "motor_torque_nm": ("motor_torque", True),
}
# docs/rerun.md's entities of several scalar traces: entity -> its traces, series in order
_DOC_GROUPS = {"vehicle/position": ("x_m", "y_m", "z_m"),
               "vehicle/attitude": ("yaw_rad", "pitch_rad", "roll_rad")}
_DOC_SUFFIXES = ("_mps2", "_rad_s", "_mps", "_pa", "_nm", "_n")  # dropped from controller paths


def _shown(values: np.ndarray, unit: str) -> np.ndarray:
    """The documented display conversions: m/s in km/h, Pa in bar, the rest as recorded."""
    v = np.asarray(values, dtype=np.float64)
    return v * 3.6 if unit == "m/s" else v / 1e5 if unit == "Pa" else v


def test_every_series_of_a_coop_stop_is_the_run_s_own_trace(tmp_path):
    """A real coop stop saved from its Result: every time series in the file, by the
    documented paths and conversions, read back with latest-at, is the run's trace sample
    by sample; and the file has no others."""
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.sim.loop import run

    res = run(Scenario(speed_kmh=50.0, road="mu=0.5", controller="coop", name="stream"))
    path = rerun_log.save_rrd(res, tmp_path / "coop.rrd")
    t = res.traces["time_s"]
    expected = {}  # entity -> reference (n,) or (n, 4): fl fr rl rr
    for name, (rel, per_wheel) in _DOC_PATHS.items():
        expected[f"/wheel/{rel}" if per_wheel else f"/{rel}"] = _shown(res.traces[name],
                                                                       res.units[name])
    for entity, names in _DOC_GROUPS.items():
        expected[f"/{entity}"] = np.stack([_shown(res.traces[n], res.units[n]) for n in names],
                                          axis=1)
    for name, values in res.controller_traces.items():
        stem = next((name[: -len(s)] for s in _DOC_SUFFIXES if name.endswith(s)), name)
        expected[f"/controller/{stem}"] = _shown(values, res.units[f"controller_{name}"])
    in_file = {ch.entity_path for ch in RrdReader(path).stream()
               if not ch.is_static and "Scalars:scalars" in ch.to_record_batch().schema.names}
    assert in_file == set(expected)
    for entity, ref in expected.items():
        if ref.ndim == 1:
            assert_round_trip(path, entity, t, ref)
        else:
            for i in range(ref.shape[1]):
                assert_round_trip(path, entity, t, ref[:, i], instance=i, width=ref.shape[1])
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary left
