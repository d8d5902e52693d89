"""The 3D scene of a run: road patches, the path, the chassis and the wheels (with their
spin, so a locked wheel shows), at a viewer's frame rate."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk

from mjcoop.inputs.params import VehicleParams
from mjcoop.outputs.rerun.series import _Index, _static_chunk
from mjcoop.outputs.rerun.style import _WHEEL_RGB, _shade, _surface_rgb
from mjcoop.outputs.rerun.text import _fmt
from mjcoop.sim.result import WHEELS

# --- 3D ----------------------------------------------------------------------------


def _quat_zy(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """xyzw of R_z(yaw) R_y(pitch): heading, then nose-down pitch (+y is left)."""
    sz, cz = np.sin(yaw / 2), np.cos(yaw / 2)
    sy, cy = np.sin(pitch / 2), np.cos(pitch / 2)
    return np.stack([-sz * sy, cz * sy, sz * cy, cz * cy], axis=1)


def _subsample(time_s: np.ndarray, rate_hz: float) -> np.ndarray:
    n = len(time_s)
    if n < 2 or rate_hz <= 0:
        return np.arange(n)
    dt = float(np.median(np.diff(time_s)))
    stride = max(1, round((1.0 / rate_hz) / dt)) if dt > 0 else 1
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _vehicle(result: Any) -> VehicleParams:
    """The car that was run (a Result made by hand: the default car)."""
    veh = getattr(getattr(result, "scenario", None), "vehicle", None)
    return veh if isinstance(veh, VehicleParams) else VehicleParams()


def _rolling_radius(tr: Mapping[str, np.ndarray], veh: VehicleParams) -> float:
    if "wheel_linear_speed_mps" in tr and "wheel_speed_rad_s" in tr:
        v = np.asarray(tr["wheel_linear_speed_mps"], dtype=float).ravel()
        w = np.asarray(tr["wheel_speed_rad_s"], dtype=float).ravel()
        ok = np.abs(w) > 1.0
        if ok.any():
            r = float(np.median(v[ok] / w[ok]))
            if 0.05 < r < 2.0:
                return r
    return veh.tire.radius_m


_F32X3 = pa.list_(pa.field("item", pa.float32(), nullable=False), 3)
_F32X4 = pa.list_(pa.field("item", pa.float32(), nullable=False), 4)
_TRANSLATION = rr.Transform3D.descriptor_translation()
_QUATERNION = rr.Transform3D.descriptor_quaternion()


class _VectorColumn:
    """One fixed-size float32 vector per row (``Transform3D.columns``' layout, built here
    from numpy like :class:`_ScalarColumn`)."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, values: np.ndarray, vtype: pa.DataType):
        inner = pa.FixedSizeListArray.from_arrays(
            pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1)), type=vtype)
        self.descriptor = descriptor
        self.array = pa.ListArray.from_arrays(
            pa.array(np.arange(len(values) + 1, dtype=np.int32)), inner)

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _send_pose(rec, path: str, ns: np.ndarray, translation: np.ndarray,
               quaternion: np.ndarray) -> None:
    rec.send_columns(path, indexes=[_Index(ns)],
                     columns=[_VectorColumn(_TRANSLATION, translation, _F32X3),
                              _VectorColumn(_QUATERNION, quaternion, _F32X4)], strict=True)


_GEOMETRY_CHUNKS: dict[tuple, list] = {}


def _geometry_chunks(world: str, ch, bx: dict, by: dict, variant: int, label: str,
                     radius: float, wheels: bool) -> list:
    """The scene's static parts that depend on the car only (the frame, the chassis, the
    tyres and spokes): built once per process and car and reused by later recordings,
    like the series' styles."""
    key = (world, ch.wheelbase_m, ch.track_m, tuple(bx.values()), tuple(by.values()),
           variant, label, radius, wheels)
    chunks = _GEOMETRY_CHUNKS.get(key)
    if chunks is None:
        chunks = [_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
                  _chassis_chunk(f"{world}/vehicle", ch, bx, by, variant, label)]
        for w in WHEELS if wheels else ():
            ent = f"{world}/wheel_{w}"
            chunks.append(_static_chunk(f"{ent}/tyre", rr.Cylinders3D(
                lengths=[0.2],
                radii=[radius],
                centers=[[0.0, 0.0, 0.0]],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=[1, 0, 0], degrees=90.0)],
                colors=[[40, 40, 40, 255]],
                fill_mode=rr.components.FillMode.Solid,
            )))
            chunks.append(_static_chunk(f"{ent}/spoke", rr.Boxes3D(
                half_sizes=[[radius * 0.95, 0.11, 0.04]],
                colors=[_shade(_WHEEL_RGB[w], 0.0, variant)],
                fill_mode=rr.components.FillMode.Solid,
            )))
        if len(_GEOMETRY_CHUNKS) > 64:  # a long batch of different cars: start over
            _GEOMETRY_CHUNKS.clear()
        _GEOMETRY_CHUNKS[key] = chunks
    return chunks


def _log_3d(
    rec: rr.RecordingStream, result: Any, p: str, ns: np.ndarray, variant: int, rate_hz: float,
    body_from: int = 0,
) -> None:
    """The 3D scene of a finished run. ``body_from``: the vehicle's transforms before this
    row were sent already (a live view)."""
    tr = result.traces
    world = f"{p}world"
    road = _road_chunk(world, getattr(result, "road_patches", []) or [], tr)
    statics = [] if road is None else [road]
    if not all(k in tr for k in ("x_m", "y_m", "yaw_rad")) or len(ns) == 0:
        rec.send_chunks([_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP), *statics])
        return
    t = np.asarray(tr["time_s"], dtype=float)
    idx = _subsample(t, rate_hz)
    x = np.asarray(tr["x_m"], dtype=float)
    y = np.asarray(tr["y_m"], dtype=float)
    yaw = np.asarray(tr["yaw_rad"], dtype=float)
    veh = _vehicle(result)
    ch = veh.chassis
    radius = _rolling_radius(tr, veh)
    z = np.asarray(tr["z_m"], dtype=float) if "z_m" in tr else np.full_like(x, radius + 0.25)
    pitch = np.asarray(tr["pitch_rad"], dtype=float) if "pitch_rad" in tr else np.zeros_like(x)

    body = f"{world}/vehicle"
    bidx = idx[idx >= body_from]
    if len(bidx):
        _send_body(rec, body, ns[bidx], x[bidx], y[bidx], z[bidx], yaw[bidx], pitch[bidx])
    # chassis size from the wheel positions in the body frame at the first sample
    bx, by = _chassis_frame(ch)
    has_wheels = "wheel_x_m" in tr and "wheel_y_m" in tr
    if has_wheels:
        wx = np.asarray(tr["wheel_x_m"], dtype=float)
        wy = np.asarray(tr["wheel_y_m"], dtype=float)
        dx, dy = wx[0] - x[0], wy[0] - y[0]
        c, s = math.cos(yaw[0]), math.sin(yaw[0])
        for i, w in enumerate(WHEELS):
            bx[w], by[w] = c * dx[i] + s * dy[i], -s * dx[i] + c * dy[i]
    path_idx = idx if len(idx) <= 2000 else idx[:: math.ceil(len(idx) / 2000)]
    statics.append(_static_chunk(f"{world}/path", rr.LineStrips3D(
        [np.stack([x[path_idx], y[path_idx], np.full(len(path_idx), 0.01)], axis=1)],
        colors=[_shade((70, 110, 170), 0.0, variant)],
        radii=0.03,
    )))
    rec.send_chunks([*_geometry_chunks(world, ch, bx, by, variant, p[:-1] or "vehicle", radius,
                                       has_wheels), *statics])
    if not has_wheels:
        return
    # wheel spin angle (trapezoidal integral of the spin rate), so locking is visible
    if "wheel_speed_rad_s" in tr:
        omega = np.asarray(tr["wheel_speed_rad_s"], dtype=float)
        spin = np.zeros((len(t), 4))
        if len(t) > 1:
            spin[1:] = np.cumsum(0.5 * (omega[1:] + omega[:-1]) * np.diff(t)[:, None], axis=0)
        spin = np.mod(spin[idx], 2 * math.pi)
    else:
        spin = np.zeros((len(idx), 4))
    tns = ns[idx]
    for i, w in enumerate(WHEELS):
        _send_pose(rec, f"{world}/wheel_{w}", tns,
                   np.stack([wx[idx, i], wy[idx, i], np.full(len(idx), radius)], axis=1),
                   _quat_zy(yaw[idx], spin[:, i]))


def _send_body(rec, body: str, ns, x, y, z, yaw, pitch) -> None:
    _send_pose(rec, body, ns, np.stack([x, y, z], axis=1), _quat_zy(yaw, pitch))


def _chassis_frame(ch) -> tuple[dict, dict]:
    """The wheel centres in the body frame (x forward, y left) from the car's geometry."""
    a, b, half = ch.cg_to_front_m, ch.wheelbase_m - ch.cg_to_front_m, ch.track_m / 2
    return ({"fl": a, "fr": a, "rl": -b, "rr": -b},
            {"fl": half, "fr": -half, "rl": half, "rr": -half})


def _chassis_chunk(body: str, ch, bx: dict, by: dict, variant: int, label: str) -> Chunk:
    wheelbase = abs((bx["fl"] + bx["fr"]) / 2 - (bx["rl"] + bx["rr"]) / 2) or ch.wheelbase_m
    track = abs((by["fl"] + by["rl"]) / 2 - (by["fr"] + by["rr"]) / 2) or ch.track_m
    cx = sum(bx.values()) / 4
    return _static_chunk(
        f"{body}/chassis",
        rr.Boxes3D(
            centers=[[cx, 0.0, 0.05]],
            half_sizes=[[(wheelbase + 1.6) / 2, (track + 0.2) / 2, 0.35]],
            colors=[_shade((70, 110, 170), 0.0, variant)[:3] + [150]],
            fill_mode=rr.components.FillMode.Solid,
            labels=[label],
            show_labels=label != "vehicle",  # a run's name only where several share the view
        ),
    )


def _road_chunk(world: str, patches: list[Mapping[str, Any]], tr: Mapping[str, Any]
                ) -> Chunk | None:
    if not patches:
        return None
    half_w = 2.0
    if "wheel_y_m" in tr and len(tr["wheel_y_m"]):
        half_w = max(
            2.0, float(np.nanmax(np.abs(np.asarray(tr["wheel_y_m"], dtype=float)[0]))) + 1.0
        )
    # patches may be open-ended (start_m=-inf / end_m=inf): draw them over the driven range
    if "x_m" in tr and len(tr["x_m"]) and np.isfinite(tr["x_m"]).any():
        xs = np.asarray(tr["x_m"], dtype=float)
        lo, hi = float(np.nanmin(xs)) - 30.0, float(np.nanmax(xs)) + 30.0
    else:
        lo, hi = -50.0, 250.0
    centers, halves, colors, labels = [], [], [], []
    for p in patches:
        x0 = min(max(float(p["start_m"]), lo), hi)
        x1 = min(max(float(p["end_m"]), lo), hi)
        if not x1 > x0:
            continue
        side = str(p.get("side", "both")).lower()
        y0, y1 = {"left": (0.0, half_w), "right": (-half_w, 0.0)}.get(side, (-half_w, half_w))
        centers.append([(x0 + x1) / 2, (y0 + y1) / 2, -0.01])
        halves.append([abs(x1 - x0) / 2, (y1 - y0) / 2, 0.01])
        colors.append(list(_surface_rgb(p.get("surface", ""))) + [255])
        labels.append(f"{p.get('surface', '?')} mu={_fmt(float(p.get('peak_mu', float('nan'))))}")
    if not centers:
        return None
    return _static_chunk(
        f"{world}/road",
        rr.Boxes3D(
            centers=centers,
            half_sizes=halves,
            colors=colors,
            labels=labels,
            show_labels=False,  # side by side on a split road they overlap; see info/road
            fill_mode=rr.components.FillMode.Solid,
        ),
    )
