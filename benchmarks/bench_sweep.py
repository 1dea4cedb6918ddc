"""Benchmarks of ``fabpore sweep``: rows/s on 1 and 2 workers, per-task overhead, and the
uniform-vs-normal study (paper Fig. 4) over many realizations.

    python benchmarks/bench_sweep.py speed   [--realizations 200] [--repeat 3]
    python benchmarks/bench_sweep.py overhead [--tasks 400]
    python benchmarks/bench_sweep.py compare [--realizations 200] [-o DIR]

``speed`` sweeps fig3a (500 points, α auto, the real metrics) serially, on a LocalCluster
of 1 worker and of 2 workers (cluster start-up excluded; the timing covers the driver's
whole run: batching, submission, CSV writes and summary). ``overhead`` runs a row function
that does nothing, one realization a task, so the time per task is the engine's and
Dask's cost of a task. ``compare`` is ``fabpore sweep fig3a fig3b`` with a Mann–Whitney
test per metric.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from fabpore.design import load_design
from fabpore.sweep import MetricsRow, local_cluster, make_plan, run_sweep


def noop(mapping: dict, params: dict, realization: int) -> dict:
    """A row function with no work: measures the per-task cost of the engine."""
    return {"x": realization}


def _timed(plan, row, client, batch=None) -> float:
    return _timed_cpu(plan, row, client, batch)[0]


def _cpu(client) -> dict:
    return client.run(time.process_time) if client is not None else {"": time.process_time()}


def _timed_cpu(plan, row, client, batch=None) -> tuple[float, float]:
    """Wall seconds of the sweep, and the CPU seconds its workers (or this process) used."""
    with tempfile.TemporaryDirectory() as d:
        c0 = _cpu(client)
        t0 = time.perf_counter()
        run_sweep(plan, Path(d) / "r.csv", row=row, client=client, batch_size=batch)
        wall = time.perf_counter() - t0
        c1 = _cpu(client)
        return wall, sum(c1[k] - c0[k] for k in c1 if k in c0)


def speed(args: argparse.Namespace) -> None:
    design = load_design("fig3a")
    plan = make_plan([design], [], range(args.realizations))
    row = MetricsRow()
    n = plan.n_tasks
    print("load average (1, 5, 15 min) before: {:.1f} {:.1f} {:.1f}".format(*os.getloadavg()))
    clusters = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        clusters[workers] = local_cluster(workers)
        print(f"LocalCluster({workers}) start-up: {time.perf_counter() - t0:.2f} s")
        warm = make_plan([design], [], range(8))
        _timed(warm, row, clusters[workers][1], batch=1)  # every worker has imported
    _timed(make_plan([design], [], range(2)), row, None)
    runs: dict[str, list[float]] = {"serial": [], "1 worker": [], "2 workers": []}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    try:
        for _ in range(args.repeat):  # interleaved, so that a change of load hits all three
            for name, client in (
                ("serial", None),
                ("1 worker", clusters[1][1]),
                ("2 workers", clusters[2][1]),
            ):
                wall, used = _timed_cpu(plan, row, client)
                runs[name].append(wall)
                cpu[name].append(used)
    finally:
        for cluster, client in reversed(list(clusters.values())):  # LIFO: log levels restore
            client.close()
            cluster.close()
    print("load average (1, 5, 15 min) after: {:.1f} {:.1f} {:.1f}".format(*os.getloadavg()))
    med = {k: statistics.median(v) for k, v in runs.items()}
    for name, t in med.items():
        all_runs = " ".join(f"{x:.2f}" for x in runs[name])
        c = statistics.median(cpu[name])
        share = statistics.median(u / w for u, w in zip(cpu[name], runs[name], strict=True))
        print(
            f"{name:>9}: {n} rows in {t:.2f} s (runs {all_runs}) = {n / t:.2f} rows/s; "
            f"worker CPU {c:.2f} s = {1e3 * c / n:.1f} ms/row; cores obtained {share:.2f}"
        )
    pairs = [a / b for a, b in zip(runs["1 worker"], runs["2 workers"], strict=True)]
    print(
        f"speed-up 2 workers / 1 worker: {med['1 worker'] / med['2 workers']:.2f}× "
        f"(per interleaved pair: {' '.join(f'{x:.2f}' for x in pairs)})"
    )


def overhead(args: argparse.Namespace) -> None:
    design = load_design("fig3a")
    plan = make_plan([design], [], range(args.tasks), row_name="noop")
    serial = _timed(plan, noop, None, batch=1)
    print(f"serial engine, no Dask: {1e3 * serial / args.tasks:.3f} ms/task")
    for workers in (1, 2):
        cluster, client = local_cluster(workers)
        _timed(make_plan([design], [], range(4), row_name="noop"), noop, client, batch=1)
        t = statistics.median(_timed(plan, noop, client, batch=1) for _ in range(3))
        client.close()
        cluster.close()
        print(f"{workers} worker(s), 1 row a task: {1e3 * t / args.tasks:.2f} ms/task")


def compare(args: argparse.Namespace) -> None:
    from scipy.stats import mannwhitneyu

    designs = [load_design("fig3a"), load_design("fig3b")]
    plan = make_plan(designs, [], range(args.realizations))
    out = Path(args.output or tempfile.mkdtemp()) / "uniform_vs_normal.csv"
    cluster, client = local_cluster(2)
    t0 = time.perf_counter()
    try:
        outcome = run_sweep(plan, out, client=client)
    finally:
        client.close()
        cluster.close()
    dt = time.perf_counter() - t0
    print(f"{outcome.total} rows ({outcome.computed} computed) in {dt:.1f} s → {out}")
    metrics = ["through_pores", "closed_cells", "betti1", "betti2", "porosity", "volume"]
    print(outcome.summary.table(metrics))
    import csv

    with open(out, encoding="utf-8") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    for m in metrics:
        a = [float(r[m]) for r in rows if r["design"] == "fig3a" and r[m] != ""]
        b = [float(r[m]) for r in rows if r["design"] == "fig3b" and r[m] != ""]
        if a and b:
            p = mannwhitneyu(a, b).pvalue
            print(
                f"{m:>14}: uniform {statistics.mean(a):.3f} vs normal "
                f"{statistics.mean(b):.3f}, Mann–Whitney p = {p:.2g}"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--realizations", type=int, default=200)
    s.add_argument("--repeat", type=int, default=3)
    o = sub.add_parser("overhead")
    o.add_argument("--tasks", type=int, default=400)
    c = sub.add_parser("compare")
    c.add_argument("--realizations", type=int, default=200)
    c.add_argument("-o", "--output", help="directory for the CSV (default: a temporary one)")
    args = ap.parse_args()
    {"speed": speed, "overhead": overhead, "compare": compare}[args.what](args)


if __name__ == "__main__":
    main()
