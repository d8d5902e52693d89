"""``mjcoop plot RUN... [--signals ...] [--out FILE.png]``: runs overlaid as panels.

A RUN is a trace file (``.csv``, ``.parquet``, ``.mf4``, ``.mat``, as ``--trace`` writes
them) or a scenario file (``.toml``), which is run first. The panels are
:mod:`mjcoop.outputs.figures`' (the paper-style set by default)."""

from __future__ import annotations

from pathlib import Path

from mjcoop.cli.common import Progress, check_output, say_wrote
from mjcoop.errors import InputError
from mjcoop.inputs.scenario import load_toml
from mjcoop.outputs.export import FORMATS, read_trace
from mjcoop.outputs.figures import PANELS, plot_runs, save_png, title_of
from mjcoop.sim.loop import run

DEFAULT_OUT = Path("mjcoop-plot.png")


def run_plot(args) -> int:
    out = args.out or DEFAULT_OUT
    check_output(out, ".png", "--out")
    panels = None
    if args.signals:
        panels = [s.strip() for s in args.signals.split(",") if s.strip()]
        bad = [p for p in panels if p not in PANELS]
        if bad or not panels:
            raise InputError(f"--signals: unknown panel {bad[0] if bad else args.signals!r}; "
                             f"allowed: {', '.join(PANELS)}")
    for p in args.runs:  # every input checked before the first run
        suffix = p.suffix.lower()
        if suffix != ".toml" and suffix not in FORMATS:
            raise InputError(f"RUN: {p.name}: a trace file (.csv, .parquet, .mf4, .mat) or a "
                             f"scenario file (.toml)")
        if not p.is_file():
            raise InputError(f"RUN: {p} does not exist")
    scenarios = {p: load_toml(p) for p in args.runs if p.suffix.lower() == ".toml"}
    runs: dict[str, object] = {}
    with Progress(args) as progress:
        for i, p in enumerate(args.runs):
            progress(i, len(args.runs), f"plot {p.name}")
            label = p.stem if p.stem not in runs else f"{p.stem} ({i + 1})"
            runs[label] = run(scenarios[p]) if p in scenarios else read_trace(p)
        progress(len(args.runs), len(args.runs), "plot: drawing")
        fig = plot_runs(runs, panels, title=title_of(runs))
        save_png(fig, out)
    say_wrote(args, [out])
    return 0
