"""What the command line tells its user: ``--version``, ``--help`` in option groups with
the common options first, a progress bar on a terminal for the long commands (and
nothing extra under ``--json`` or on a pipe), one ``wrote FILE`` line per output, and
the CAN counters in the readable summary of a HIL run.

The terminal is a pseudo-terminal (:mod:`pty`) standing in for stderr, in this process,
so that the runs share one interpreter's compiled kernels and stay short.
"""

from __future__ import annotations

import json
import tomllib
from importlib.metadata import version

import pytest
from term_helpers import terminal_stderr

from mjcoop.cli import main

pytest.importorskip("tqdm")


def test_version_is_the_package_s(capsys, root):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    expected = tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    assert out == f"mjcoop {version('mjcoop')}\n" == f"mjcoop {expected}\n"


def test_brake_help_lists_groups_with_the_common_options_first(capsys):
    with pytest.raises(SystemExit):
        main(["brake", "--help"])
    text = capsys.readouterr().out
    heads = [line.rstrip(":") for line in text.splitlines()
             if line and not line.startswith(" ") and line.endswith(":")]
    assert heads == ["options", "run", "road and car", "outputs", "HIL (the booster over CAN)"]
    first_hil = text.index("--hil")
    for opt in ("--controller", "--speed", "--road", "--json", "--trace", "--rrd", "--quiet"):
        assert text.index(opt) < first_hil, opt
    assert text.startswith("usage: mjcoop brake [options]\n")


LONG = {
    "compare": (["compare", "--speed", "20"], ["compare abs", "compare coop", "/2 "]),
    "table": (["table", "--speed", "2"], ["snow coop", "ice none", "/21 "]),
    "bench": (["bench", "--controller", "none", "--steps", "1000", "--repeats", "1"],
              ["warm-up none", "none 1/1", "/2 "]),
}


@pytest.mark.parametrize("command", list(LONG))
def test_long_commands_show_progress_on_a_terminal_and_nothing_under_json(
        capsys, monkeypatch, command):
    argv, marks = LONG[command]
    with terminal_stderr(monkeypatch) as shown:
        assert main(argv) == 0
    text = shown.decode("utf-8", "replace")
    out = capsys.readouterr().out
    assert "%|" in text and ("run/s" in text or "s/run" in text), text[-500:]
    for m in marks:
        assert m in text, (m, text[-800:])
    assert text.endswith("\r")  # the bar's line is cleared before the result is printed
    assert out and "%|" not in out  # the bar is on stderr only
    with terminal_stderr(monkeypatch) as shown:
        assert main(argv + ["--json"]) == 0
    assert bytes(shown) == b""
    json.loads(capsys.readouterr().out)  # one JSON document, nothing else


def test_one_wrote_line_per_output_file_and_nothing_else_off_a_terminal_or_quiet(
        capsys, monkeypatch, tmp_path):
    out = tmp_path / "figs"
    rrd = tmp_path / "c.rrd"
    argv = ["compare", "--speed", "20", "--out", str(out), "--rrd", str(rrd)]
    assert main(argv) == 0
    err = capsys.readouterr().err  # pytest's capture is not a terminal: no bar
    files = sorted(out.iterdir()) + [rrd]
    assert len(files) == 4  # fig17, fig18, compare_speeds, the recording
    assert sorted(err.splitlines()) == sorted(f"wrote {p}" for p in files)
    assert all(p.stat().st_size > 0 for p in files)
    rrd.unlink()
    with terminal_stderr(monkeypatch) as shown:  # (no figures this time: they are slow)
        assert main(["compare", "--speed", "20", "--rrd", str(rrd), "--quiet"]) == 0
    assert bytes(shown) == b""  # --quiet: neither the bar nor the wrote line
    assert rrd.is_file()
    assert "braking time" in capsys.readouterr().out


def test_readable_summary_of_a_hil_run_shows_the_can_counters(capsys):
    argv = ["brake", "--speed", "30", "--hil", "lockstep", "--hil-drop-rate", "0.2",
            "--hil-seed", "3", "--demand", "0.4"]
    assert main(argv + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    text = capsys.readouterr().out
    hil = {k: v for k, v in doc.items() if k.startswith("hil_")}
    assert hil and hil["hil_missing"] > 0  # the drops were counted
    assert f"lockstep, 10 ms cycle: {hil['hil_cycles']} cycles" in text
    assert f"{hil['hil_status_ok']} status frames used" in text
    assert f"missing {hil['hil_missing']}," in text
    assert f"E2E {hil['hil_e2e_state']}" in text
    assert f"CAN fallback    {hil['hil_fallback_cycles']} cycles" in text
    # a run without CAN has no such lines
    assert main(["brake", "--speed", "30"]) == 0
    assert "CAN" not in capsys.readouterr().out
