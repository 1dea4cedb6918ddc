"""``fabpore sweep DESIGN… --realizations A:B [--vary KEY=START:STOP:STEP …] -o FILE.csv``.

Monte Carlo study over realizations and a grid of design parameters, on Dask: an embedded
``LocalCluster`` (one single-threaded worker process per core) by default, or an existing
cluster with ``--scheduler``. Several DESIGN arguments are compared side by side (the
``design`` column; e.g. ``fabpore sweep fig3a fig3b`` for uniform against normal radii).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from fabpore.argtypes import nonneg_int
from fabpore.constants import SWEEP_MAX_POINTS, SWEEP_MAX_ROWS, SWEEP_MAX_VALUES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo study: metrics over realizations × a parameter grid, on Dask",
        description=(
            "Measure the solid of every realization at every grid point, write one CSV row "
            "per realization (and part), a summary per grid point (mean, std, 95 % "
            "t-interval of the mean, 2.5–97.5 % percentiles) beside it, and resume an "
            "interrupted sweep when re-run."
        ),
    )
    p.add_argument(
        "designs",
        nargs="+",
        metavar="DESIGN",
        help="design .toml files or built-in names; several are compared (a 'design' column)",
    )
    p.add_argument(
        "--realizations",
        "-r",
        required=True,
        metavar="A:B",
        help="realizations A..B-1 (the paper's t; STOP excluded, like range), or N for 0:N",
    )
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="KEY=START:STOP:STEP",
        help="vary a dotted design key over START..STOP (included), or KEY=V1,V2,…; "
        "several make a grid (e.g. cloud.0.radius.b=22:40:2, hull.alpha.scale=1:1.2:0.05); "
        f"at most {SWEEP_MAX_VALUES:,} values a key, {SWEEP_MAX_POINTS:,} grid points and "
        f"{SWEEP_MAX_ROWS:,} rows (grid points × realizations)",
    )
    p.add_argument("-o", "--output", required=True, metavar="FILE.csv", help="the rows (CSV)")
    p.add_argument(
        "--workers",
        type=nonneg_int,
        default=None,
        metavar="N",
        help="worker processes of the embedded cluster (default: one per core; "
        "0 = run in this process, without Dask)",
    )
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="use an existing Dask cluster (tcp://host:8786)"
    )
    p.add_argument(
        "--batch", type=nonneg_int, default=None, metavar="K", help="realizations a task"
    )
    p.add_argument("--detailed", action="store_true", help="add the voxel figures to the rows")
    p.add_argument(
        "--print",
        dest="print_rows",
        action="store_true",
        help="also slice every part with the design's [print] settings and add how faithfully "
        "the G-code prints it (info --gcode's figures as print_* columns; with --detailed the "
        "print's voxel figures: porosity, pore space and windows kept), the time estimate and "
        "the share of thin features dropped",
    )
    p.add_argument("--plot", metavar="FILE.png", help="draw metric against parameter")
    p.add_argument("--seed", type=nonneg_int, default=None, metavar="S", help="override the seed")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(handler=run)


class _Bar:
    """tqdm progress on stderr (a TTY only), created on the first report."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar: Any = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from fabpore.commands.common import progress_bar

            self.bar = progress_bar(total=total, initial=done, unit="row", dynamic_ncols=True)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def run(args: argparse.Namespace) -> int:
    from fabpore.design import load_design
    from fabpore.errors import InputError
    from fabpore.fileio import check_writable
    from fabpore.sweep import (
        MetricsRow,
        PrintRow,
        RowStore,
        connect,
        local_cluster,
        make_plan,
        parse_realizations,
        parse_vary,
        plot_summary,
        run_sweep,
        summary_path,
    )

    # everything is checked before a cluster starts
    realizations = parse_realizations(args.realizations)
    axes = [parse_vary(v) for v in args.vary]
    designs = [load_design(d) for d in args.designs]
    row = (PrintRow if args.print_rows else MetricsRow)(detailed=args.detailed)
    plan = make_plan(
        designs, axes, realizations, detailed=args.detailed, seed=args.seed, row_name=row.name
    )
    if args.scheduler and args.workers is not None:
        raise InputError("--workers", "does not apply with --scheduler (the cluster has its own)")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise InputError(f"--plot {args.plot}", "must be a .png file")
    for out in (args.output, summary_path(args.output), args.plot):
        if out:
            check_writable(out)
    RowStore(Path(args.output), plan).close()  # refuse a foreign CSV now

    bar = _Bar(enabled=not args.quiet and sys.stderr.isatty())
    cluster = client = None
    try:
        if args.scheduler:
            client = connect(args.scheduler)
        elif args.workers != 0:
            cluster, client = local_cluster(args.workers or _cores())
        outcome = run_sweep(
            plan, args.output, row=row, client=client, batch_size=args.batch, progress=bar
        )
    finally:
        bar.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    if args.plot and outcome.summary.rows:
        plot_summary(outcome.summary, args.plot)
    if not args.quiet:
        if outcome.summary.rows:
            print(outcome.summary.table())
        note = f", {outcome.errors} failed (see the error column)" if outcome.errors else ""
        print(
            f"{args.output}: {outcome.total} rows ({outcome.computed} computed, "
            f"{outcome.reused} resumed{note}); summary in {summary_path(args.output)}",
            file=sys.stderr,
        )
    return 0
