"""The standard procedures (mjcoop.procedures): their evaluation against hand-computed
synthetic traces, and real runs that must pass or fail what the regulation says."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mjcoop.procedures import measures as ms
from mjcoop.procedures.base import Requirement

G = 9.81
KMH = 1 / 3.6


def _linear_stop(v0_kmh: float, a_mps2: float, dt: float = 1e-3, t_brake: float = 0.2):
    """Speed trace: constant v0 until t_brake, then a constant deceleration to 0."""
    t = np.arange(0.0, t_brake + v0_kmh * KMH / a_mps2 + 0.5, dt)
    v = np.clip(v0_kmh * KMH - a_mps2 * np.clip(t - t_brake, 0.0, None), 0.0, None)
    return t, v


# --- UN R13-H: z_AL, k, k_M, z_MALS ---------------------------------------------------

def test_z_al_from_a_known_time_45_to_15():
    # 7 m/s^2 from 55 km/h: 45 -> 15 km/h is (30 / 3.6) / 7 = 1.190476 s
    t, v = _linear_stop(55.0, 7.0)
    t45 = ms.time_between(t, v, 45 * KMH, 15 * KMH)
    assert t45 == pytest.approx((30 / 3.6) / 7.0, abs=1e-9)
    assert ms.z_al([t45]) == pytest.approx(0.849 / 1.1904762, rel=1e-6)  # 0.71316
    assert ms.z_al([1.0, 1.2, 1.4]) == pytest.approx(0.849 / 1.2)  # the mean of three tests


def test_k_front_and_rear_from_a_synthetic_rig_trace():
    # the car of Appendix 2's formulas: P = 1400 kg, E = 2.55 m, h = 0.55 m, front static
    # load 1400 g 1.43 / 2.55, rear 1400 g 1.12 / 2.55
    m, e, h = 1400.0, 2.55, 0.55
    ff, fr = m * G * 1.43 / e, m * G * 1.12 / e
    # a rig run whose t(40 -> 20) gives z = 0.5 exactly: t = 0.566 / 0.5
    t_run = 0.566 / 0.5
    t, v = _linear_stop(50.0, (20 / 3.6) / t_run)
    t40 = ms.time_between(t, v, 40 * KMH, 20 * KMH)
    assert t40 == pytest.approx(t_run, abs=1e-9)
    z = ms.z_k(ms.rig_time([t40, t40 * 1.01, t40 * 1.02]))
    assert z == pytest.approx(0.5 / 1.01, rel=1e-9)  # the mean of the three times
    z = ms.z_k(t40)
    # by hand: k_f = (0.5 * 13734 - 0.015 * 6032.19) / (7701.81 + 0.55 / 2.55 * 0.5 * 13734)
    k_f_hand = (0.5 * 13734.0 - 0.015 * 6032.1882) / (7701.8118 + 0.55 / 2.55 * 0.5 * 13734.0)
    assert ms.k_front(z, m, ff, fr, h, e) == pytest.approx(k_f_hand, rel=1e-6)
    assert k_f_hand == pytest.approx(0.737947, abs=1e-5)
    k_r_hand = (0.5 * 13734.0 - 0.015 * 7701.8118) / (6032.1882 - 0.55 / 2.55 * 0.5 * 13734.0)
    assert ms.k_rear(z, m, ff, fr, h, e) == pytest.approx(k_r_hand, rel=1e-6)
    # a non-driven unbraked axle rolls with 0.010 of its load
    assert ms.k_front(z, m, ff, fr, h, e, ms.RR_NON_DRIVEN) == pytest.approx(
        (0.5 * 13734.0 - 0.010 * 6032.1882) / (7701.8118 + 0.55 / 2.55 * 0.5 * 13734.0), rel=1e-6)


def test_rig_time_selects_three_times_within_5_percent_of_the_shortest():
    assert ms.rig_time([1.30, 1.04, 1.00, 1.06, 1.02]) == pytest.approx((1.00 + 1.02 + 1.04) / 3)
    # fewer than three within 1.05 t_min: t_min itself
    assert ms.rig_time([1.00, 1.04, 1.2, 1.3]) == pytest.approx(1.00)
    assert math.isnan(ms.rig_time([]))


def test_k_m_weights_the_axles_by_their_dynamic_loads():
    m, e, h = 1400.0, 2.55, 0.55
    ff, fr = m * G * 1.43 / e, m * G * 1.12 / e
    # equal axle values: k_M is that value whatever z_AL (the dynamic loads sum to P g)
    assert ms.k_vehicle(0.7, 0.7, m, ff, fr, h, e, 0.6) == pytest.approx(0.7, rel=1e-12)
    # by hand at z_AL = 0.6: F_fdyn = 7701.81 + 0.2157 * 0.6 * 13734 = 9479.2
    shift = 0.55 / 2.55 * 0.6 * 13734.0
    hand = (0.8 * (7701.8118 + shift) + 0.6 * (6032.1882 - shift)) / 13734.0
    assert ms.k_vehicle(0.8, 0.6, m, ff, fr, h, e, 0.6) == pytest.approx(hand, rel=1e-6)


def test_z_mals_threshold_from_the_formula():
    assert ms.z_mals_threshold(0.8, 0.3) == pytest.approx(0.75 * (4 * 0.3 + 0.8) / 5)  # 0.3
    assert ms.z_mals_threshold(0.8, 0.3) == pytest.approx(0.3)
    assert ms.z_mals_threshold(1.0, 0.2) == pytest.approx(0.27)


def test_wheel_lock_rule_brief_and_slow_locks_are_allowed():
    t = np.arange(0.0, 3.0, 1e-3)
    v_car = np.where(t < 2.0, 20.0, 2.0)  # above 15 km/h until 2 s
    w = np.tile(v_car[:, None], (1, 4))
    w[(t >= 0.5) & (t < 0.65), 0] = 0.0  # 0.15 s locked above 15 km/h: a lock
    w[(t >= 0.5) & (t < 0.55), 1] = 0.0  # 0.05 s: brief, allowed
    w[t >= 2.0, 2] = 0.0  # locked below 15 km/h only: allowed
    assert ms.locked_wheels(t, v_car, w) == [True, False, False, False]
    assert ms.locked_wheels(t, v_car, w, after_s=0.7) == [False] * 4


# --- ISO quantities at time points ----------------------------------------------------

def test_iso14512_quantities_at_the_time_points():
    from mjcoop.procedures.iso14512 import split_quantities

    t = np.arange(0.0, 4.0, 1e-3)
    t0 = 0.5
    s = np.clip(t - t0, 0.0, None)
    tr = {"time_s": t,
          "yaw_rad": 0.02 + 0.05 * s ** 2,  # yaw rate 0.1 s (rad/s)
          "yaw_rate_rad_s": 0.1 * s,
          "y_m": 1.0 + 0.2 * s ** 3,
          "ground_speed_mps": 25.0 - 6.0 * s}
    q = split_quantities(tr, t0, (1.0, 2.0))
    assert q["1"]["yaw_deg"] == pytest.approx(math.degrees(0.05), abs=1e-9)
    assert q["2"]["yaw_deg"] == pytest.approx(math.degrees(0.2), abs=1e-9)
    assert q["2"]["yaw_rate_deg_s"] == pytest.approx(math.degrees(0.2), abs=1e-9)
    assert q["1"]["lateral_m"] == pytest.approx(0.2, abs=1e-6)
    assert q["2"]["lateral_m"] == pytest.approx(1.6, abs=1e-5)
    assert q["2"]["decel_mps2"] == pytest.approx(6.0, abs=1e-9)


def _circle_trace(radius, speed, t0, tn_offset=None, dt=1e-3, t_end=3.0):
    t = np.arange(0.0, t_end, dt)
    phi = speed / radius * t  # the car on a left-hand circle centred at (0, radius)
    r = np.full_like(t, radius)
    if tn_offset is not None:  # after t0 the radius grows by tn_offset (t - t0)^2
        r = radius + tn_offset * np.clip(t - t0, 0.0, None) ** 2
    x, y = r * np.sin(phi), radius - r * np.cos(phi)
    return {"time_s": t, "x_m": x, "y_m": y, "yaw_rad": phi,
            "yaw_rate_rad_s": np.full_like(t, speed / radius),
            "ground_speed_mps": np.hypot(np.gradient(x, t), np.gradient(y, t))}


def test_iso7975_quantities_on_a_steady_circle():
    from mjcoop.procedures.iso7975 import turn_quantities

    v = math.sqrt(500.0)  # 5 m/s^2 on 100 m
    q = turn_quantities(_circle_trace(100.0, v, 1.5), 1.5, 1.0)
    assert q["radius_m"] == pytest.approx(100.0, rel=1e-6)  # (a chord's speed: 1e-8 short)
    assert q["ay0_mps2"] == pytest.approx(5.0, rel=1e-4)
    assert q["yaw_rate_ratio"] == pytest.approx(1.0, abs=1e-12)
    assert q["ay_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert q["yaw_dev_deg"] == pytest.approx(0.0, abs=1e-9)
    assert q["path_dev_m"] == pytest.approx(0.0, abs=1e-6)
    assert q["decel_mps2"] == pytest.approx(0.0, abs=1e-6)


def test_iso7975_path_deviation_of_a_car_running_wide():
    # after t0 the distance from the circle's centre grows by 0.3 m (t - t0)^2: 0.3 m at
    # t0 + 1 s
    assert ms.circle_deviation_m(0.0, 0.0, 0.0, 100.0, 0.0, -0.3) == pytest.approx(0.3)
    from mjcoop.procedures.iso7975 import turn_quantities

    tr = _circle_trace(100.0, 20.0, 1.5, tn_offset=0.3)
    tr["yaw_rate_rad_s"][:] = 0.2  # the yaw rate the radius 100 m gives at t0
    q = turn_quantities(tr, 1.5, 1.0)
    assert q["path_dev_m"] == pytest.approx(0.3, abs=2e-3)


def test_iso21994_distance_correction():
    # 40 m from 98 km/h is (100 / 98)^2 40 = 41.649 m from 100 km/h at the same deceleration
    assert ms.corrected_distance_m(40.0, 98 * KMH, 100 * KMH) == pytest.approx(41.6493, abs=1e-4)
    # on a constant deceleration the corrected distance is the one from 100 km/h exactly
    a = 9.0
    s98 = (98 * KMH) ** 2 / (2 * a)
    assert ms.corrected_distance_m(s98, 98 * KMH, 100 * KMH) == pytest.approx((100 * KMH) ** 2 / (2 * a))


def test_requirement_checks():
    assert Requirement("a", "c", "t", ">=", 0.75, 0.8).passed is True
    assert Requirement("a", "c", "t", ">=", 0.75, 0.7).passed is False
    assert Requirement("a", "c", "t", "<=", 0, 1).status == "FAIL"
    assert Requirement("a", "c", "t", ">=", 0.75, math.nan).passed is False
    assert Requirement("a", "c", "t", "info", None, 3.0).status == "INFO"
    assert Requirement("a", "c", "t", "==", True, False).passed is False


# --- real runs ------------------------------------------------------------------------

def test_results_do_not_depend_on_the_worker_count():
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.procedures.pool import run_many

    scs = [Scenario(speed_kmh=30.0, road="mu=0.8", controller="abs", name="a"),
           Scenario(speed_kmh=25.0, road="mu=0.3", controller="none", name="b", max_time_s=5.0)]
    one = run_many(scs, workers=1)
    two = run_many(scs, workers=2)
    for r1, r2 in zip(one, two):
        assert r1.scenario.name == r2.scenario.name
        for k in ("ground_speed_mps", "wheel_linear_speed_mps", "x_m"):
            np.testing.assert_array_equal(r1.traces[k], r2.traces[k])


def _r13h_subset(controller, groups):
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.procedures.pool import run_many
    from mjcoop.procedures.r13h import PROCEDURE

    mans = [m for m in PROCEDURE.plan(0, {}, Scenario(), controller) if m.group in groups]
    return {m.name: (m, r) for m, r in zip(mans, run_many([m.scenario for m in mans]))}


def test_r13h_locked_wheel_car_fails_the_lock_and_split_mu_requirements():
    """``--controller none`` locks its wheels: Annex 6 5.3.1 and 5.3.4 must fail."""
    from mjcoop.procedures.r13h import _lock_req

    done = _r13h_subset("none", {"lock", "split"})
    for name, (m, r) in done.items():
        req = _lock_req(r, m, "5.3", name)
        assert req.passed is False, (name, req.note)
        assert req.measured == 4  # every wheel: none is directly controlled
    # split-mu: the car also turns away from its course beyond mjcoop's 15 deg
    from mjcoop.procedures import common

    assert common.yaw_max_deg(done["split"][1]) > 15.0


def test_r13h_abs_keeps_the_wheels_turning_on_split_mu():
    from mjcoop.procedures.r13h import _lock_req

    done = _r13h_subset("abs", {"split"})
    m, r = done["split"]
    assert _lock_req(r, m, "5.3.4", "split").passed is True


def test_cli_procedure_list_and_bad_name(capsys):
    from mjcoop.cli import main

    assert main(["procedure", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("r13h", "iso21994", "iso14512", "iso7975"):
        assert name in out
    assert main(["procedure", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "NAME: unknown procedure 'nosuch'" in err and len(err.strip().splitlines()) == 1
    assert main(["procedure", "iso14512", "--workers", "0"]) == 2


def test_cli_iso14512_json_and_figures(tmp_path, capsys):
    from mjcoop.cli import main

    code = main(["procedure", "iso14512", "--controller", "abs", "--json", "--quiet",
                 "--out", str(tmp_path / "out")])
    doc = json.loads(capsys.readouterr().out)
    assert code == (0 if doc["passed"] else 1)
    assert doc["procedure"] == "iso14512" and doc["runs"] == 3
    ids = {r["id"]: r for r in doc["requirements"]}
    # the quantities at t0 + 1 s of the mildest level: it barely yaws (0.2 g is below
    # even the low side's limit, so both sides brake alike)
    assert abs(ids["z0.2_yaw_deg_1"]["measured"]) < 0.5
    assert ids["z0.2_decel_mps2_1"]["measured"] == pytest.approx(0.2 * 9.81, rel=0.1)
    assert (tmp_path / "out" / "iso14512.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "iso14512.json").read_text())["procedure"] == "iso14512"


@pytest.fixture(scope="module")
def r13h_abs():
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.procedures import registry, run_procedure

    return run_procedure(registry()["r13h"], Scenario(), "abs")


def test_r13h_abs_utilisation_of_adhesion(r13h_abs):
    """The pytest example of docs/procedures.md: Annex 6, 5.2.1 pinned."""
    req = {r.id: r for r in r13h_abs.requirements}
    assert req["epsilon_high"].passed, req["epsilon_high"].note
    assert req["epsilon_low"].passed, req["epsilon_low"].note
    # k measured on the rig comes out near the surfaces' nominal peak mu (0.8, 0.3): the
    # rig finds the road, not the controller
    k = r13h_abs.extra["k"]
    assert k["high"]["k_M"] == pytest.approx(0.8, abs=0.06)
    assert k["low"]["k_M"] == pytest.approx(0.3, abs=0.03)
    for name in ("lock_lock_high_40", "lock_lock_low_120", "lock_split", "split_z_mals"):
        assert req[name].passed, (name, req[name].note)


# --- the figures: what they mark is what the report scored ------------------------------

def _artists(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def _span_x(patch) -> tuple[float, float]:
    """Data x extent of an ``axvspan`` (a Rectangle, or a Polygon before matplotlib 3.9)."""
    if hasattr(patch, "get_width"):
        return patch.get_x(), patch.get_x() + patch.get_width()
    xs = np.asarray(patch.get_xy())[:, 0]
    return float(xs.min()), float(xs.max())


def _check_figure_dress(fig):
    """Every panel has a unit on its y axis, and every legend lies outside its axes."""
    import re

    fig.canvas.draw()  # the layout: legends placed
    for ax in fig.axes:
        assert re.search(r"\[.+\]", ax.get_ylabel()), ax.get_title()
        leg = ax.get_legend()
        if leg is not None:
            lb, ab = leg.get_window_extent(), ax.get_window_extent()
            assert lb.x0 >= ab.x1, ax.get_title()  # beside, not over the data


def test_r13h_figure_marks_the_regulation_s_limits_and_windows(r13h_abs):
    from mjcoop.procedures.plots import draw_r13h

    res = r13h_abs
    fig = draw_r13h(res.done, res.requirements, res.extra)
    _check_figure_dress(fig)
    # Annex 6 5.3.5: 120 deg of hand-wheel within the first 2 s, 240 deg in all
    lines = _artists(fig, "split_handwheel_2s")
    assert sorted(float(ln.get_ydata()[0]) for ln in lines) == [-120.0, 120.0]
    for ln in lines:
        assert tuple(ln.get_xdata()) == (0.0, 2.0)
    assert sorted(float(ln.get_ydata()[0]) for ln in _artists(fig, "split_handwheel_total")) \
        == [-240.0, 240.0]
    assert sorted(float(ln.get_ydata()[0]) for ln in _artists(fig, "split_lane")) == [-1.75, 1.75]
    # the z_AL window runs from 45 to 15 km/h of the car's speed (Appendix 2, 1.2.1), and
    # is as long as the time the report divides 0.849 by
    for surf in ("high", "low"):
        r = res.done[f"zal_{surf}"][1]
        (patch,) = _artists(fig, f"t_45_15_{surf}")
        x0, x1 = _span_x(patch)
        t = r.traces["time_s"] - r.scenario.brake_start_s
        v = r.traces["ground_speed_mps"] * 3.6
        assert np.interp(x0, t, v) == pytest.approx(45.0, abs=0.05)
        assert np.interp(x1, t, v) == pytest.approx(15.0, abs=0.05)
        assert x1 - x0 == pytest.approx(res.extra["k"][surf]["t_45_15_s"], abs=1e-9)
    # z_m of each rig is the line 0.566 / t_m (Appendix 2, 1.1.3)
    for key, rig in res.extra["rig"].items():
        (ln,) = _artists(fig, f"z_m_{key}")
        assert float(ln.get_ydata()[0]) == pytest.approx(0.566 / rig["t_m_s"])


@pytest.fixture(scope="module")
def iso14512_abs():
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.procedures import registry, run_procedure

    return run_procedure(registry()["iso14512"], Scenario(), "abs")


def test_iso14512_figure_marks_the_time_points_and_the_reported_values(iso14512_abs):
    from mjcoop.procedures.plots import draw_iso14512

    res = iso14512_abs
    fig = draw_iso14512(res.done, res.requirements, res.extra, "ISO 14512")
    _check_figure_dress(fig)
    yaw_ax = next(ax for ax in fig.axes if ax.get_ylabel().startswith("yaw angle"))
    times = sorted(float(ln.get_xdata()[0]) for ln in yaw_ax.lines if ln.get_linestyle() == ":")
    from mjcoop.procedures.iso14512 import TIME_POINTS_S

    assert times == sorted(TIME_POINTS_S)  # each read-out instant, once
    rows = {r.id: r.measured for r in res.requirements}
    for m, r in res.done.values():
        (marker,) = [ln for ln in yaw_ax.lines if ln.get_gid() == f"{m.name}_yaw_deg"]
        for tp, y in zip(marker.get_xdata(), marker.get_ydata()):
            assert y == pytest.approx(rows[f"{m.name}_yaw_deg_{tp:g}"])  # the report's row
            # ...and on the drawn curve: the yaw from the heading at t0, read from the trace
            t = r.traces["time_s"] - r.scenario.brake_start_s
            yaw = np.degrees(np.unwrap(r.traces["yaw_rad"]))
            assert y == pytest.approx(np.interp(tp, t, yaw) - np.interp(0.0, t, yaw), abs=1e-6)


def test_iso7975_figure_marks_the_averaging_windows_and_the_circle_condition():
    from mjcoop.inputs.scenario import Scenario
    from mjcoop.procedures import iso7975, registry, run_procedure
    from mjcoop.procedures.plots import draw_iso7975

    res = run_procedure(registry()["iso7975"], Scenario(), "abs")
    fig = draw_iso7975(res.done, res.requirements, res.extra, "ISO 7975")
    _check_figure_dress(fig)
    # the quantities are 0.1 s means centred on t0 and t0 + 1 s (iso7975._avg)
    for tc in (0.0, iso7975.EVAL_AFTER_S):
        spans = {_span_x(p) for p in _artists(fig, f"average_{tc:g}")}
        assert spans and all(x0 == pytest.approx(tc - 0.05) and x1 == pytest.approx(tc + 0.05)
                             for x0, x1 in spans)
    # the circle condition at t0: 5 m/s^2 +- the rows' 0.5 m/s^2
    levels = sorted(float(ln.get_ydata()[0]) for ln in _artists(fig, "ay0"))
    assert levels == pytest.approx([4.5, 5.5])
    # the path deviation's marker is the report's number
    rows = {r.id: r.measured for r in res.requirements}
    ax = next(a for a in fig.axes if a.get_ylabel().startswith("path deviation"))
    for name in ("ax2", "full"):
        (marker,) = [ln for ln in ax.lines if ln.get_gid() == f"{name}_path_dev_m"]
        assert marker.get_ydata()[0] == pytest.approx(rows[f"{name}_path_dev_m"])
