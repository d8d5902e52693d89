"""``mjcoop procedure``: run a standard's procedure, print its pass/fail report.

Exit status: 0 when every requirement passes, 1 when one fails (like a test runner; the
report says which), 2 for bad input, 3 for a diverging run (mjcoop.cli's contract).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("procedure", help="standard test procedures (UN R13-H, ISO 21994, "
                       "ISO 14512, ISO 7975), scored", usage="%(prog)s NAME|all [options]")
    p.add_argument("name", nargs="?", default=None, metavar="NAME",
                   help="r13h, iso21994, iso14512, iso7975, or all (see --list)")
    p.add_argument("--list", action="store_true", help="list the procedures and exit")
    g = p.add_argument_group("run")
    g.add_argument("--controller", default=None, metavar="NAME|FILE.fmu",
                   help="none, abs, coop, or an FMU (default: the scenario's, else abs)")
    g.add_argument("--scenario", type=Path, default=None, metavar="FILE.toml",
                   help="scenario file for the car (its vehicle and sensor noise); the "
                        "procedure sets speeds, roads and pedal")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes for the independent runs (default: the cores)")
    g = p.add_argument_group("outputs")
    g.add_argument("--json", action="store_true", help="print the report as one JSON object")
    g.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write the procedure's figures (PNG) and report (JSON) here")
    g.add_argument("--rrd", type=Path, default=None, metavar="PATH.rrd",
                   help="write every run of the procedure to a rerun recording")
    g.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bar and no \"wrote FILE\" lines on stderr")


def _fmt(x, unit: str = "") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        s = "n/a" if not math.isfinite(x) else f"{x:.4g}"
    else:
        s = str(x)
    return f"{s} {unit}".rstrip() if unit and s != "n/a" else s


def format_report(res) -> str:
    p = res.procedure
    reqs = res.requirements
    lines = [f"{p.name}: {p.title}",
             f"  controller {res.controller}; {len(res.done)} runs in {res.wall_time_s:.1f} s; "
             f"{sum(r.passed is True for r in reqs)} pass, {len(res.failed)} fail, "
             f"{sum(r.passed is None for r in reqs)} info"]
    rows = []
    for r in reqs:
        thr = "-" if r.check == "info" else (
            ("must be " + _fmt(r.threshold)) if r.check == "==" else f"{r.check} {_fmt(r.threshold, r.unit)}")
        rows.append((r.status, r.clause, r.text, thr, _fmt(r.measured, r.unit), r.note))
    w = [max(len(x[i]) for x in rows + [("status", "clause", "requirement", "threshold",
                                          "measured", "")]) for i in range(5)]
    w[2] = min(w[2], 70)
    head = ("status", "clause", "requirement", "threshold", "measured")
    lines.append("  " + "  ".join(h.ljust(w[i]) for i, h in enumerate(head)).rstrip())
    for row in rows:
        text = row[2] if len(row[2]) <= w[2] else row[2][: w[2] - 3] + "..."
        cells = (row[0], row[1], text, row[3], row[4])
        lines.append("  " + "  ".join(c.ljust(w[i]) for i, c in enumerate(cells)).rstrip())
        if row[5] and row[0] != "INFO":
            lines.append("  " + " " * (w[0] + w[1] + 4) + "note: " + row[5])
    verdict = "PASSED" if res.passed else ("FAILED: " + ", ".join(r.id for r in res.failed))
    lines.append(f"  {p.name} {res.controller}: {verdict}")
    return "\n".join(lines)


def list_text() -> str:
    # lazy: start-up time (the parser is built from this module)
    from mjcoop.procedures import registry

    return "\n".join(f"{n:10} {p.title}" for n, p in registry().items())


def main(args: argparse.Namespace) -> int:
    from mjcoop.cli.common import Progress, check_out_dir, say_wrote  # lazy: start-up time

    # lazy: start-up time (the parser is built from this module)
    from mjcoop.errors import InputError, Range

    # lazy: start-up time (the parser is built from this module)
    from mjcoop.inputs.scenario import Scenario, load_toml
    from mjcoop.outputs.text import dumps  # lazy: start-up time

    # lazy: start-up time (the parser is built from this module)
    from mjcoop.procedures import registry, run_procedure

    if args.list:
        print(list_text())
        return 0
    procs = registry()
    if args.name is None:
        raise InputError("NAME: give a procedure (" + ", ".join(procs) + ", all) or --list")
    if args.name != "all" and args.name not in procs:
        raise InputError(f"NAME: unknown procedure {args.name!r}; allowed: "
                         f"{', '.join(procs)}, all")
    if args.workers is not None:
        Range(1, 256, integer=True).check("--workers", args.workers)
    check_out_dir(args.out)
    if args.rrd is not None:
        # lazy: start-up time (the parser is built from this module)
        from mjcoop.outputs.files import check_target

        check_target(args.rrd, "--rrd", ".rrd")
    base = load_toml(args.scenario) if args.scenario else Scenario()
    controller = args.controller or (base.controller if args.scenario else "abs")
    base = Scenario(vehicle=base.vehicle, sensors=base.sensors, controller=controller)
    chosen = list(procs.values()) if args.name == "all" else [procs[args.name]]
    # lazy: start-up time (the parser is built from this module)
    from mjcoop.procedures.pool import worker_pool

    results = []
    # the workers start before the progress bar's thread does (forked from one thread)
    with worker_pool(args.workers) as pool, Progress(args) as progress:
        for proc in chosen:
            results.append(run_procedure(proc, base, controller, args.workers, progress,
                                         pool))
        wrote = []
        if args.out is not None:
            # lazy: start-up time (the parser is built from this module)
            from mjcoop.outputs.files import atomic_open, make_out_dir

            out = make_out_dir(args.out)
            for res in results:
                progress(0, 1, f"figures {res.procedure.name}")
                wrote += res.procedure.figures(res.done, res.requirements, res.extra, out)
                target = out / f"{res.procedure.name}.json"
                with atomic_open(target) as fh:
                    fh.write(dumps(res.to_dict()) + "\n")
                wrote.append(target)
        if args.rrd is not None:
            import os

            os.environ.setdefault("RUST_LOG", "off")
            # lazy: start-up time (the parser is built from this module)
            from mjcoop.outputs import rerun as rerun_log

            progress(0, 1, f"writing {args.rrd.name}")
            named = {f"{res.procedure.name}/{name}": r for res in results
                     for name, (_, r) in res.done.items()}
            rerun_log.save_rrd(named, args.rrd)
            wrote.append(args.rrd)
    say_wrote(args, wrote)
    if args.json:
        obj = results[0].to_dict() if len(results) == 1 else {
            "procedures": [r.to_dict() for r in results],
            "passed": all(r.passed for r in results)}
        print(dumps(obj))
    else:
        print("\n\n".join(format_report(r) for r in results))
    return 0 if all(r.passed for r in results) else 1
