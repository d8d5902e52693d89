"""coop's additions beyond the paper, each switched off from a scenario file, and the
ablation table that `mjcoop table --ablation` makes of them (issue 16: "each coop
addition can be switched off from a scenario file, and the ablation table is produced by
a command").

References: what each switch is documented to do (the slip PI off: no slip trim at all;
the probe off: every wheel starts at mu_max; the cap off: the line pressure is the
largest need, so never below what the capped controller commands at the same instant of
the same run), the scenario file's own text for what the summary records, and a direct
run for the table's "full" row.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.coop import ABLATIONS, CoopController, CoopTuning
from mjcoop.cli import main
from mjcoop.inputs.scenario import Scenario, load_toml
from mjcoop.sim.loop import run
from mjcoop.table import ablation_rows, ablation_variants


def _toml(opts: dict) -> str:
    lines = ['speed_kmh = 60.0', 'road = "mu=0.5"', "max_time_s = 0.6", "[controller]",
             'name = "coop"']
    for k, v in opts.items():
        lines.append(f"{k} = {('true' if v else 'false') if isinstance(v, bool) else repr(v)}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("name", [n for n, _ in ABLATIONS])
def test_each_addition_is_switched_off_from_a_scenario_file(tmp_path, name):
    opts = dict(ABLATIONS)[name][1]
    path = tmp_path / "s.toml"
    path.write_text(_toml(opts))
    res = run(load_toml(path))
    assert res.summary["controller_options"] == opts
    assert all(getattr(CoopTuning(), k) != v for k, v in opts.items())  # not the default


def _stop(**opts):
    return run(Scenario(speed_kmh=100.0, road="dry_asphalt", controller="coop",
                        controller_options=opts))


def test_slip_pi_off_leaves_no_slip_trim():
    on, off = _stop(), _stop(slip_pi=False)
    assert np.abs(on.controller_traces["slip_trim_nm"]).max() > 100.0
    assert np.all(off.controller_traces["slip_trim_nm"] == 0.0)


def test_probe_off_starts_every_wheel_at_mu_max():
    res = _stop(mu_probe=False)
    ct = res.controller_traces
    first = int(np.argmax(ct["p_cmd_pa"] > 0.0))  # the first braking period
    assert ct["mu_est"][first] == pytest.approx([CoopTuning().mu_max] * 4, abs=1e-9)
    on = _stop().controller_traces
    k = int(np.argmax(on["p_cmd_pa"] > 0.0))
    assert np.all(on["mu_est"][k] < 0.5)  # the probe's cautious start


def test_pressure_cap_off_never_commands_less_than_the_cap():
    """The two runs are the same until the cap first binds (on dry asphalt: the rear line
    above the ideal curve); at that period the uncapped controller commands more."""
    on = _stop().controller_traces["p_cmd_pa"]
    off = _stop(pressure_cap=False).controller_traces["p_cmd_pa"]
    n = min(len(on), len(off))
    diff = np.nonzero(on[:n] != off[:n])[0]
    assert diff.size, "the cap never bound"
    k = diff[0]
    assert off[k] > on[k]


def test_the_ablation_table_has_every_variant_on_every_surface():
    rows = ablation_rows("coop", speed_kmh=30.0)
    variants = ablation_variants("coop")
    assert [v[0] for v in variants] == (["full"] + [f"{n} off" for n, _ in ABLATIONS]
                                        + ["all off", "paper"])
    every = {}
    for _n, (_w, o) in ABLATIONS:
        every.update(o)
    assert variants[-2][2] == every
    assert variants[-1][2] == {"variant": "paper"}
    assert len(rows) == 3 * len(variants)
    full = {r["surface"]: r for r in rows if r["variant"] == "full"}
    for road, r in full.items():
        s = run(Scenario(speed_kmh=30.0, road=road, controller="coop")).summary
        assert r["efficiency"] == s["efficiency"]
        assert r["stopping_distance_m"] == s["stopping_distance_m"]


def test_table_ablation_command(capsys):
    assert main(["table", "--ablation", "--speed", "30", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["controller"] == "coop" and doc["speed_kmh"] == 30.0
    assert {r["variant"] for r in doc["rows"]} >= {"full", "all off", "slip PI off"}
    assert main(["table", "--ablation", "--speed", "30", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| slip PI off | `slip_pi = false` |" in out


def test_a_controller_without_additions_is_refused_in_one_line(capsys):
    assert main(["table", "--ablation", "--controller", "abs"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ablation" in err[0] and "coop" in err[0]
    assert CoopController.ablations()  # the one that has some
