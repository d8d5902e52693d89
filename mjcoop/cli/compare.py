"""``mjcoop compare``: the command (both runs, their outputs); the figures and the table are
:mod:`mjcoop.compare`'s."""

from __future__ import annotations

import sys

from mjcoop.cli.common import (
    Progress,
    check_out_dir,
    check_output,
    check_viewer,
    hil_config,
    live_view,
    rerun_outputs,
    say_wrote,
    scenario_from_args,
)
from mjcoop.compare import CONTROLLERS, compare_metrics, figures, format_table
from mjcoop.errors import InputError
from mjcoop.outputs.text import dumps
from mjcoop.sim.loop import RunOptions, run
from mjcoop.sim.result import Result


def _run_one(args, controller: str, live=None):
    sc = scenario_from_args(args, controller=controller)
    opts = RunOptions(observer=live.observer(controller)) if live is not None else None
    cfg = hil_config(args, sc, tag=controller)
    if cfg is not None:
        from hil.runner import run_hil  # lazy: only a HIL run loads python-can

        if args.model is not None:
            raise InputError("--model: not supported together with --hil")
        res, _report = run_hil(sc, cfg, opts)
        return res
    return run(sc, opts, model_xml=args.model)


def run_compare(args) -> int:
    """``mjcoop compare``: run ABS and coop on the scenario, print, write what is asked."""

    out = getattr(args, "out", None)
    check_out_dir(out)
    if getattr(args, "rrd", None) is not None:
        check_output(args.rrd, ".rrd", "--rrd")
    logs: dict[str, list] = {}
    cfgs = []
    for name in CONTROLLERS:  # every input of both runs, before the first one starts
        sc = scenario_from_args(args, controller=name)
        cfg = hil_config(args, sc, tag=name)
        cfgs.append(cfg)
        logs[name] = list(cfg.log) if cfg is not None else []
        if cfg is not None:
            if args.model is not None:
                raise InputError("--model: not supported together with --hil")
            cfg.check_log_targets()
    viewer = check_viewer(args)
    live = live_view(viewer, cfgs, list(CONTROLLERS), scenario=sc)
    results: dict[str, Result | None] = {}
    wrote: list = []
    with Progress(args) as progress:
        for i, name in enumerate(CONTROLLERS):
            progress(i, len(CONTROLLERS), f"compare {name}")
            try:
                results[name] = _run_one(args, name, live)
            except InputError as exc:
                if "not available" not in str(exc):
                    raise
                progress.close()
                sys.stderr.write(f"mjcoop compare: {name} skipped: {exc}\n")
                results[name] = None
            else:
                wrote += logs[name]
        progress(len(CONTROLLERS), len(CONTROLLERS), "compare: outputs")
        present = {k: v for k, v in results.items() if v is not None}
        if not present:
            raise InputError("controller: neither abs nor coop is available in this installation")
        metrics = {k: (compare_metrics(v) if v is not None else None) for k, v in results.items()}
        if out is not None:
            wrote += figures(present, out)
        rerun_outputs(args, viewer, present, live)
    if getattr(args, "rrd", None) is not None:
        wrote.append(args.rrd)
    say_wrote(args, wrote)
    sc = next(iter(present.values())).scenario
    print(dumps(metrics) if args.json else format_table(metrics, sc))
    return 0
