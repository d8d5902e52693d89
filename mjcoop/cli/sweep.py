"""``mjcoop sweep SPEC.toml``: the command; the engine is :mod:`mjcoop.sweep`'s."""

from __future__ import annotations

from pathlib import Path

from mjcoop.cli.common import Progress, say_wrote
from mjcoop.errors import InputError, Range
from mjcoop.outputs.files import check_out_dir
from mjcoop.outputs.text import dumps
from mjcoop.sweep import load_spec, need_table_libraries, plot, run_sweep


def main_sweep(args) -> int:
    """``mjcoop sweep``: everything is checked before the first run."""
    if args.workers is not None:
        Range(1, 1024, integer=True).check("--workers", args.workers)
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers, --scheduler: give one (Dask's workers are its own)")
    out = args.out if args.out is not None else Path(f"{args.spec.stem}_sweep")
    check_out_dir(out, "--out")
    sweep = load_spec(args.spec)
    need_table_libraries()
    if args.plot is not None and not args.plot.isidentifier():
        raise InputError(f"--plot: must be a column name such as efficiency, got {args.plot!r}")
    stats: dict = {}
    with Progress(args) as progress:
        df = run_sweep(sweep, workers=args.workers, scheduler=args.scheduler, out=out,
                       traces=args.traces, rrd=args.rrd, resume=args.resume,
                       progress=progress, stats=stats)
    files = list(stats["files"])
    if args.plot is not None:
        files.append(str(plot(df, args.plot, out / f"{args.plot}.png", x=args.plot_x,
                              y=args.plot_y, axes=sweep.axes)))
    say_wrote(args, files)
    if args.json:
        print(dumps({"out": str(out), **stats, "files": files}))
    else:
        rate = stats["ran"] / stats["wall_s"] * 60.0 if stats["wall_s"] > 0 else 0.0
        print(f"{stats['rows']} rows in {out}: {stats['ran']} run ({rate:.0f} per minute, "
              f"start-up included), "
              f"{stats['skipped']} kept from before, {stats['failed']} failed")
    return 0
