"""Figures (issue 18): trace files read back sample for sample, robust axis limits, the
``plot`` command and ``brake --out``."""

from __future__ import annotations

import numpy as np
import pytest

from mjcoop.cli import main
from mjcoop.inputs.scenario import Scenario
from mjcoop.outputs.export import read_trace, write_trace
from mjcoop.outputs.figures import OKABE_ITO, WHEEL_COLORS, default_panels, robust_limits
from mjcoop.sim.loop import run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def coop_run():
    return run(Scenario(speed_kmh=40, road="mu=0.5", controller="coop"))


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mf4", ".mat"])
def test_a_trace_file_reads_back_as_the_run_s_traces(coop_run, tmp_path, suffix):
    path = write_trace(coop_run, tmp_path / f"run{suffix}")
    back = read_trace(path)
    for name, ref in coop_run.traces.items():
        np.testing.assert_array_equal(back.traces[name], ref, err_msg=name)
        assert back.units[name] == coop_run.units[name]
    for name, ref in coop_run.controller_traces.items():
        np.testing.assert_array_equal(back.controller_traces[name], ref, err_msg=name)
    if suffix in (".parquet", ".mf4", ".mat"):  # the formats that carry the scenario
        assert back.scenario["brake_start_s"] == coop_run.scenario.brake_start_s


def test_robust_limits_leave_out_a_one_sample_spike_and_say_so():
    t = np.linspace(0.0, 1.0, 1001)
    y = np.sin(2 * np.pi * t)  # within [-1, 1]
    lo, hi, clipped = robust_limits([y])
    assert not clipped and lo < -1.0 and hi > 1.0 and hi < 1.2
    spiky = y.copy()
    spiky[500] = 50.0  # a hand-back spike, one sample
    lo, hi, clipped = robust_limits([spiky])
    assert clipped and hi < 1.5  # the scale is the signal's, not the spike's
    lo, hi, clipped = robust_limits([np.zeros(10)])
    assert (lo, hi) == (-1.0, 1.0) and not clipped


def test_the_palette_is_okabe_ito_and_wheels_are_told_apart():
    # Okabe & Ito (2008), "Color Universal Design": the eight colours
    assert set(OKABE_ITO) == {"#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442",
                              "#0072B2", "#D55E00", "#CC79A7"}
    assert len(set(WHEEL_COLORS.values())) == 4


def test_a_split_road_gets_the_lateral_panels(coop_run):
    import dataclasses
    from pathlib import Path

    from mjcoop.inputs.scenario import load_toml

    assert "yaw" not in default_panels({"coop": coop_run})  # straight, uniform: none
    examples = Path(__file__).resolve().parents[2] / "examples"
    split = load_toml(examples / "split_mu.toml")
    res = run(dataclasses.replace(split, max_time_s=3.0))  # onto the split patch at 40 m
    names = set(default_panels({"split": res}))
    assert {"yaw", "lateral"} <= names
    # nobody steers and no motor brakes (controller none): those panels would be zero lines
    assert not np.any(res.traces["handwheel_angle_rad"]) and "handwheel" not in names
    assert not np.any(res.traces["motor_torque_nm"]) and "motor_torque" not in names
    keep = load_toml(examples / "split_mu_lane_keep.toml")  # the driver corrects
    res = run(dataclasses.replace(keep, max_time_s=2.0))
    assert np.any(res.traces["handwheel_angle_rad"])
    assert {"yaw", "lateral", "handwheel"} <= set(default_panels({"keep": res}))


def test_plot_overlays_files_and_scenarios(coop_run, tmp_path, capsys):
    a = write_trace(coop_run, tmp_path / "coop.parquet")
    sc = tmp_path / "stop.toml"
    sc.write_text('speed_kmh = 30\ncontroller = "none"\n')
    out = tmp_path / "fig.png"
    assert main(["plot", str(a), str(sc), "--out", str(out), "--signals", "speed,slip"]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert f"wrote {out}" in capsys.readouterr().err
    for argv, match in ((["plot", str(a), "--signals", "speed,bogus"], "--signals: unknown panel"),
                        (["plot", str(tmp_path / "nope.csv")], "does not exist"),
                        (["plot", str(tmp_path / "x.txt")], "RUN: x.txt")):
        assert main(argv + ["--out", str(tmp_path / "never.png")]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "never.png").exists()


def test_brake_out_writes_the_run_s_figure(tmp_path, capsys):
    assert main(["brake", "--speed", "30", "--out", str(tmp_path / "figs"), "--quiet"]) == 0
    assert (tmp_path / "figs" / "brake.png").read_bytes()[:8] == PNG_MAGIC


def test_thresholds_stay_on_the_scale_and_a_spike_still_does_not_set_it():
    from mjcoop.outputs.figures import mark_threshold, new_figure, set_robust_ylim

    fig, axs = new_figure(1, 1, 4.0, 3.0)
    ax = axs[0, 0]
    t = np.linspace(0.0, 3.0, 3001)
    y = 40.0 * np.sin(t)  # a hand-wheel trace within +-40 deg
    y[1500] = 5000.0  # one sample's spike
    ax.plot(t, y)
    line = mark_threshold(ax, 240.0, "limit", gid="limit")
    set_robust_ylim(ax, [y], keep=(240.0, -240.0))
    lo, hi = ax.get_ylim()
    assert lo < -240.0 and 240.0 < hi < 300.0  # both limits shown, the spike not
    assert tuple(line.get_ydata()) == (240.0, 240.0) and line.get_gid() == "limit"
    assert any("scale clipped" in x.get_text() for x in ax.texts)


def test_plot_runs_labels_units_and_keeps_legends_off_the_data(coop_run):
    import re

    from mjcoop.outputs.figures import plot_runs

    fig = plot_runs({"coop": coop_run})
    fig.canvas.draw()
    for ax in fig.axes:
        assert re.search(r"\[.+\]", ax.get_ylabel())
        leg = ax.get_legend()
        assert leg is not None and leg.get_window_extent().x0 >= ax.get_window_extent().x1
