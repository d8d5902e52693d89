"""The default blueprint: the time-series panels (the paper's Figs 17/18 and more), the
3D view framed on the path, the info documents."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from mjcoop.outputs.rerun.style import TIMELINE, _as_named, _norm_prefix


# panel name -> relative entity paths (a wheel entity holds the four wheels' series)
def _panels() -> tuple[list[tuple[str, list[str]]], list[tuple[str, list[str]]]]:
    main = [
        ("speeds [km/h]", ["vehicle/speed", "wheel/speed"]),
        ("slip [-]", ["wheel/slip"]),
        ("pressure [bar]", ["booster/pressure_cmd", "booster/pressure", "wheel/pressure"]),
        ("brake torque [N·m]", ["wheel/brake_torque"]),
        ("motor torque [N·m]", ["wheel/motor_torque_cmd", "wheel/motor_torque"]),
        ("mu est / road mu [-]", ["controller/mu_est", "wheel/road_mu"]),
        ("T_limit [N·m]", ["controller/t_limit"]),
        ("ABS phase / mode", ["controller/abs_phase", "controller/mode"]),
    ]
    more = [
        ("accel / demand [m/s²]", ["vehicle/accel", "vehicle/demand_decel"]),
        ("Fz [N]", ["wheel/fz"]),
        ("Fx [N]", ["wheel/fx"]),
        ("Fy [N]", ["wheel/fy"]),
        ("yaw rate [rad/s]", ["vehicle/yaw_rate"]),
        ("ground speed [km/h]", ["vehicle/ground_speed"]),
        ("regen limit [W]", ["battery/regen_limit"]),
    ]
    return main, more


LEGEND_CORNERS = {"speeds [km/h]": "RightTop", "ground speed [km/h]": "RightTop"}
"""A panel's legend sits in a corner of its plot (rerun has no legend beside it): where a
stop leaves room. Speeds fall to zero, so their top right is empty; the other panels'
quantities rise to a plateau or cycle, and the bottom right (rerun's default) covers
least of them in the screenshots checked."""


EYE_DIRECTION = (-0.35, -0.8, 0.5)
"""From the framed point toward the 3D view's eye: behind the car (it drives along +x),
to its right and above (about 30 degrees down)."""


def blueprint(prefixes: Iterable[str] = ("",),
              path_extent_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
              ) -> rrb.Blueprint:
    """Time-series panels like the paper's Figs 17/18 (each overlays every prefix), 3D beside.

    The 3D view frames the path of the first run's car, ``path_extent_m`` = (x min,
    x max, y min, y max): its eye looks at the middle of it from :data:`EYE_DIRECTION`, far
    enough to see the whole path (at least 12 m: a short stop fills the view with the car),
    and tracks the car where the viewer does."""
    ps = [_norm_prefix(p) for p in prefixes] or [""]
    x_lo, x_hi, y_lo, y_hi = (float(v) for v in path_extent_m)
    cx, cy = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
    span = max(x_hi - x_lo, y_hi - y_lo) + 10.0  # the car's length and a margin
    dist = max(12.0, 0.75 * span)  # the path seen within +-34 degrees
    u = np.asarray(EYE_DIRECTION) / np.linalg.norm(EYE_DIRECTION)
    eye_pos = [cx + dist * u[0], cy + dist * u[1], dist * u[2]]
    main, more = _panels()

    def view(name: str, rel: list[str]) -> rrb.TimeSeriesView:
        # a legend property only where it is not the viewer's default (shown, bottom
        # right): each property is one more message in every file
        corner = LEGEND_CORNERS.get(name)
        return rrb.TimeSeriesView(
            name=name,
            origin="/",
            contents=[f"/{p}{r}" for p in ps for r in rel],
            plot_legend=None if corner is None else rrb.PlotLegend(corner=corner, visible=True),
            axis_x=rrb.TimeAxis(link="LinkToGlobal"),
        )

    fig = rrb.Grid(*[view(n, r) for n, r in main], grid_columns=2, name="Fig 17/18")
    extra = rrb.Grid(*[view(n, r) for n, r in more], grid_columns=2, name="more")
    scene = rrb.Spatial3DView(
        name="3D",
        origin="/",
        contents=[f"/{p}world/**" for p in ps],
        # without a position the viewer fits the whole scene (a road strip tens of metres
        # longer than the stop, seen from far away); rerun 0.41's viewer did not move the
        # eye with the tracked entity in a headless screenshot, hence the framing
        eye_controls=rrb.EyeControls3D(
            kind="Orbital",
            position=eye_pos,
            look_target=[cx, cy, 0.0],
            eye_up=[0.0, 0.0, 1.0],
            tracking_entity=f"/{ps[0]}world/vehicle",
        ),
    )
    docs = rrb.Tabs(
        *[
            rrb.TextDocumentView(
                name=f"{(p[:-1] + ' ') if p else ''}{doc}", origin=f"/{p}info/{doc}"
            )
            for doc in ("summary", "scenario", "road", "channels")
            for p in ps
        ],
        name="info",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(fig, extra, name="plots"),
            rrb.Vertical(scene, docs, row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )


_BLUEPRINTS: dict[tuple, rrb.Blueprint] = {}


def _make_blueprint(prefixes: list[str], extent: tuple[float, float, float, float]
                    ) -> rrb.Blueprint:
    """:func:`blueprint`, built once per process for each layout (prefixes and path
    extent; a Blueprint is not changed by writing it) and reused by later files."""
    key = (tuple(prefixes), tuple(float(v) for v in extent))
    bp = _BLUEPRINTS.get(key)
    if bp is None:
        if len(_BLUEPRINTS) > 64:  # a long batch of different stops: start over
            _BLUEPRINTS.clear()
        bp = _BLUEPRINTS[key] = blueprint(prefixes, extent)
    return bp


def path_extent(results: Any) -> tuple[float, float, float, float]:
    """(x min, x max, y min, y max) of the first run's path (zeros if its traces lack it)."""
    tr = _as_named(results)[0][1].traces
    try:
        x, y = np.asarray(tr["x_m"], dtype=float), np.asarray(tr["y_m"], dtype=float)
        ext = (float(np.nanmin(x)), float(np.nanmax(x)), float(np.nanmin(y)), float(np.nanmax(y)))
    except (KeyError, IndexError, TypeError, ValueError):
        return 0.0, 0.0, 0.0, 0.0
    return ext if all(math.isfinite(v) for v in ext) else (0.0, 0.0, 0.0, 0.0)


def expected_extent(scenario: Any) -> tuple[float, float, float, float]:
    """The path extent a straight stop of ``scenario`` is expected to have, for a live view
    (made before the run): from the start, ``v0 t_brake + v0^2 / (2 a)`` along x, ``a`` the
    demand or the least road peak mu times g, whichever is less."""
    try:
        v0 = float(scenario.speed_mps)
        a = float(scenario.demand_decel_mps2)
        mus = [float(p["peak_mu"]) for p in scenario.road.to_dicts()]
        a = min([a] + [m * 9.81 for m in mus if m > 0])
        length = v0 * float(scenario.brake_start_s) + v0 * v0 / (2.0 * a)
    except (AttributeError, KeyError, TypeError, ValueError, ZeroDivisionError):
        return 0.0, 0.0, 0.0, 0.0
    return (0.0, length, 0.0, 0.0) if math.isfinite(length) and length > 0 else (0.0,) * 4
