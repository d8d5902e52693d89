"""``mjcoop compare`` (the paper's section 4 test) and the results table. References: the
paper's qualitative results (coop faster than ABS, coop slip < 15 %), the issue's
thresholds, and closed-form energy and table checks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mjcoop.cli import main
from mjcoop.compare import compare_metrics, energy_recovered_kj, format_table
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.result import Result
from mjcoop.table import format_rows

try:
    import controllers.abs  # noqa: F401

    HAVE_ABS = True
except ImportError:  # another helper's file; the comparison runs without it
    HAVE_ABS = False

needs_abs = pytest.mark.skipif(not HAVE_ABS, reason="controllers/abs.py is not installed")

SUMMARY_KEYS = ("stopping_time_s", "stopping_distance_m", "efficiency", "max_slip",
                "wheel_locked", "physical_limit_time_s", "real_time_factor")
EXTRA_KEYS = ("mean_mu_est_front", "mean_mu_est_rear", "mean_slip_front", "mean_slip_rear",
              "max_slip_front", "max_slip_rear", "energy_recovered_kj")


@pytest.fixture(scope="module")
def compare_json(tmp_path_factory):
    """One ``mjcoop compare --json --out DIR`` of the default (paper) scenario."""
    out = tmp_path_factory.mktemp("figs")
    cap = pytest.MonkeyPatch()
    import io
    import sys

    buf = io.StringIO()
    cap.setattr(sys, "stdout", buf)
    try:
        rc = main(["compare", "--json", "--out", str(out)])
    finally:
        cap.undo()
    assert rc == 0
    return json.loads(buf.getvalue()), out


def test_json_has_both_controllers_and_every_key(compare_json):
    doc, _ = compare_json
    assert set(doc) == {"abs", "coop"}
    for name in ("abs", "coop") if HAVE_ABS else ("coop",):
        for k in SUMMARY_KEYS + EXTRA_KEYS:
            assert k in doc[name], (name, k)
    c = doc["coop"]
    assert c["initial_speed_kmh"] == 100.0 and c["road"] == "mu=0.5"


@needs_abs
def test_paper_result_coop_stops_sooner_than_abs(compare_json):
    """Paper 4: cooperative 4.9 s against ABS 6.8 s on the wet road: coop must be faster,
    and neither controller may lock a wheel above 15 km/h."""
    doc, _ = compare_json
    assert doc["coop"]["stopping_time_s"] < doc["abs"]["stopping_time_s"]
    for name in ("abs", "coop"):
        assert not any(doc[name]["wheel_locked"].values()), name
    assert doc["abs"]["mean_mu_est_front"] is None and doc["abs"]["energy_recovered_kj"] == 0.0


def test_paper_result_coop_slip_below_15_percent(compare_json):
    """Paper 4.2: slip < 15 % front and rear (above 15 km/h); efficiency >= 0.9."""
    c = compare_json[0]["coop"]
    assert c["max_slip_front"] < 0.15 and c["max_slip_rear"] < 0.15
    assert c["stopping_time_s"] <= c["physical_limit_time_s"] / 0.9
    assert abs(c["mean_mu_est_front"] - 0.5) < 0.1 and abs(c["mean_mu_est_rear"] - 0.5) < 0.1
    assert c["energy_recovered_kj"] > 0.0


def test_out_writes_the_figure_pngs(compare_json):
    _, out = compare_json
    names = {"fig18_coop.png"} | ({"fig17_abs.png", "compare_speeds.png"} if HAVE_ABS else set())
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000, name
    assert not list(out.glob(".*.tmp*")), "temporary files left behind"


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["compare", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


def _synthetic(n=1001, torque=-40.0, w=50.0, dt=0.001):
    t = np.arange(n) * dt
    tr = {
        "time_s": t,
        "vehicle_speed_mps": np.full(n, 20.0),
        "ground_speed_mps": np.full(n, 20.0),
        "slip": np.tile([0.1, 0.1, 0.05, 0.05], (n, 1)),
        "motor_torque_nm": np.full((n, 4), torque),
        "wheel_speed_rad_s": np.full((n, 4), w),
    }
    sc = Scenario(speed_kmh=100.0, brake_start_s=0.0)
    return Result(scenario=sc, traces=tr, summary={"stopping_time_s": 1.0, "outcome": "stopped",
                                                   "valid": True})


def test_energy_is_the_integral_of_regenerative_power():
    """Constant rotor torque -40 N m at rotor speed N w = 250 rad/s on four motors for
    1 s: 4 * 40 * 250 J = 40 kJ. Driving torque recovers nothing."""
    res = _synthetic()
    gear = res.scenario.vehicle.motor.gear_ratio
    assert energy_recovered_kj(res) == pytest.approx(4 * 40.0 * gear * 50.0 * 1.0 / 1e3, rel=1e-9)
    assert energy_recovered_kj(_synthetic(torque=+40.0)) == 0.0


def test_metrics_windows_and_missing_mu():
    res = _synthetic()
    m = compare_metrics(res)
    assert m["max_slip_front"] == pytest.approx(0.1) and m["mean_slip_rear"] == pytest.approx(0.05)
    assert m["mean_mu_est_front"] is None  # no mu_est signal: n/a, as for the ABS
    res.controller_traces["mu_est"] = np.tile([0.5, 0.5, 0.4, 0.4], (len(res.time_s), 1))
    m = compare_metrics(res)
    assert m["mean_mu_est_front"] == pytest.approx(0.5) and m["mean_mu_est_rear"] == pytest.approx(0.4)


def test_table_text_names_the_paper_values():
    res = _synthetic()
    m = compare_metrics(res)
    m.update(stopping_distance_m=10.0, physical_limit_time_s=0.9, efficiency=0.9,
             wheel_locked={w: False for w in ("fl", "fr", "rl", "rr")}, real_time_factor=30.0)
    text = format_table({"abs": None, "coop": m}, res.scenario)
    assert "4.9 s" in text and "< 15 %" in text and "braking time" in text
    assert "abs" not in text.splitlines()[1]  # a missing controller is left out


def test_results_table_markdown_rows():
    rows = [{"surface": "snow", "peak_mu": 0.19, "controller": "coop",
             "physical_limit_time_s": 14.27, "stopping_time_s": 14.5, "stopping_distance_m": 197.5,
             "efficiency": 14.27 / 14.5, "max_slip": 0.18, "wheel_locked": False,
             "outcome": "stopped", "valid": True},
            {"surface": "snow", "peak_mu": 0.19, "controller": "none",
             "physical_limit_time_s": 14.27, "stopping_time_s": math.nan,
             "stopping_distance_m": math.nan, "efficiency": math.nan, "max_slip": 1.0,
             "wheel_locked": True, "outcome": "not_stopped", "valid": True}]
    md = format_rows(rows).splitlines()
    assert md[2].startswith("| surface | peak mu |")
    assert md[4] == "| snow | 0.190 | 14.27 | coop | stopped | 14.50 | 197.5 | 0.984 | 0.18 | no |"
    assert "n/a" in md[5] and md[5].endswith("| yes |")
    plain = format_rows(rows, markdown=False)
    assert "|" not in plain and "coop" in plain


def test_compare_on_a_split_road_shows_the_stability_figures(tmp_path, capsys):
    """A split road (issue 11): the table gives yaw, yaw rate, lateral offset and the
    hand-wheel, each the run's own summary figure; a straight uniform stop does not."""
    f = tmp_path / "split.toml"
    f.write_text('speed_kmh = 30.0\n[[road]]\nleft = "dry_asphalt"\nright = "mu=0.25"\n'
                 '[driver]\nmode = "lane_keep"\n')
    assert main(["compare", "--scenario", str(f), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert main(["compare", "--scenario", str(f)]) == 0
    text = capsys.readouterr().out
    for row in ("max |yaw|", "max |yaw rate|", "max |lateral offset|", "hand-wheel first 2 s"):
        assert row in text
    coop = metrics["coop"]
    assert f"{coop['max_abs_yaw_deg']:.1f} deg" in text
    assert f"{coop['max_abs_lateral_offset_m']:.2f} m" in text
    plain = Scenario(speed_kmh=30.0)
    assert "max |yaw|" not in format_table({"coop": coop}, plain)


@needs_abs
def test_coop_option_reaches_the_coop_run_only(capsys):
    """``--coop-option variant=paper``: the coop column is the paper variant (its summary
    records the option and its stop is the one ``run`` gives that scenario), the ABS
    column is the ABS's own run; a malformed option is one line and exit 2."""
    from mjcoop.sim.loop import run

    rc = main(["compare", "--json", "--coop-option", "variant=paper"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["coop"]["controller_options"] == {"variant": "paper"}
    assert doc["abs"]["controller_options"] == {}
    paper = run(Scenario(controller="coop", controller_options={"variant": "paper"})).summary
    assert doc["coop"]["stopping_time_s"] == pytest.approx(paper["stopping_time_s"], abs=1e-9)
    full = run(Scenario(controller="coop")).summary
    assert doc["coop"]["stopping_time_s"] != pytest.approx(full["stopping_time_s"], abs=1e-3)
    for bad in ("variant", "variant=pap"):
        assert main(["compare", "--coop-option", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("--coop-option" in err[0] or "controller.variant" in err[0])
