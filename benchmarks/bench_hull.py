"""Hull + metrics timings: the paper's clouds, 50k and 400k points (issue 3).

Usage: ``python benchmarks/bench_hull.py [--repeat N] [--big | --only-big]``.
Prints Markdown tables: wall seconds and CPU seconds of the process (``time.process_time``,
all threads), so runs on a shared machine stay comparable. The 400k cloud runs once.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np

import fabpore
from fabpore.hull import alpha_complex
from fabpore.metrics import part_metrics
from fabpore.model import build_solids
from fabpore.topology import betti


def layered(n: int, p: int, h0: float, h1: float, seed: int = 0) -> np.ndarray:
    """Eq. 2 cloud: n points per layer, r ~ U[20, 40], p layers from h0 to h1."""
    rng = np.random.default_rng(seed)
    th = 2 * np.pi * np.arange(n) / n
    r = rng.uniform(20.0, 40.0, (p, n))
    z = np.repeat(np.linspace(h0, h1, p), n)
    return np.column_stack([(100 + r * np.cos(th)).ravel(), (100 + r * np.sin(th)).ravel(), z])


def timed(fn, repeat: int = 1):
    """(median wall s, median CPU s, result)."""
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus), out


def load() -> str:
    with open("/proc/loadavg") as f:
        return f.read().split()[0]


def paper(repeat: int) -> None:
    print(
        "| design | points | tets | hull wall / CPU s | metrics wall / CPU s | α | through-pores |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"):
        design = fabpore.load_design(name)
        wh, ch, solids = timed(lambda d=design: build_solids(d), repeat)
        wm, cm, ms = timed(lambda s=solids: [part_metrics(x) for x in s], repeat)
        alpha = ", ".join("—" if s.alpha is None else f"{s.alpha:.2f}" for s in solids)
        print(
            f"| {name} | {sum(len(s.points) for s in solids)} | "
            f"{sum(len(s.tets) for s in solids)} | {wh:.3f} / {ch:.3f} | {wm:.3f} / {cm:.3f} | "
            f"{alpha} | {[m['through_pores'] for m in ms]} |",
            flush=True,
        )


def big(n: int, p: int, h0: float, modes: list[str]) -> None:
    pts = layered(n, p, h0, 50.0)
    ref = None
    for mode in modes:
        if mode == "hxt":
            fn = lambda: alpha_complex(pts, backend="hxt")  # noqa: E731
        elif mode == "global":
            fn = lambda: alpha_complex(pts, slabs=1, backend="qhull")  # noqa: E731
        elif mode == "slabs-serial":
            fn = lambda: alpha_complex(pts, backend="qhull")  # noqa: E731
        else:
            pool_cls = ThreadPoolExecutor if mode == "slabs-threads" else ProcessPoolExecutor

            def fn(pool_cls=pool_cls):
                with pool_cls(os.cpu_count() or 1) as ex:
                    return alpha_complex(pts, executor=ex, backend="qhull")

        wh, ch, solid = timed(fn)
        wb, cb, b = timed(lambda s=solid: betti(s))
        wm, cm, _ = timed(lambda s=solid: part_metrics(s))
        check = ""
        if ref is None:
            ref = solid
        else:
            ta = np.unique(np.sort(solid.tets, 1), axis=0)
            tb = np.unique(np.sort(ref.tets, 1), axis=0)
            same = ta.shape == tb.shape and bool((ta == tb).all())
            check = "same tets" if same and solid.alpha == ref.alpha else "DIFFERS"
        print(
            f"| {len(pts)} | {mode} ({solid.meta['delaunay']}) | {solid.meta['slabs']} | "
            f"{len(solid.tets)} | "
            f"{wh:.1f} / {ch:.1f} | {wb:.2f} / {cb:.2f} | {wm:.2f} / {cm:.2f} | "
            f"{solid.alpha:.3f} | {list(b)} | {check} | {load()} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--big", action="store_true", help="also the 400k-point cloud")
    ap.add_argument("--only-big", action="store_true")
    ap.add_argument(
        "--modes",
        default="hxt,slabs-processes,slabs-threads,slabs-serial,global",
        help="comma-separated: hxt (the default backend for big clouds), and with Qhull: "
        "slabs-processes, slabs-threads, slabs-serial, global",
    )
    args = ap.parse_args()
    print(f"cpus: {os.cpu_count()}, numpy {np.__version__}, load {load()}")
    if not args.only_big:
        paper(args.repeat)
        print()
    print(
        "| points | mode | slabs | tets | hull wall / CPU s | betti wall / CPU s | "
        "all metrics wall / CPU s | α | betti | check | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    modes = args.modes.split(",")
    if not args.only_big:
        big(500, 100, 0.5, modes)
    if args.big or args.only_big:
        big(2000, 200, 0.25, modes)


if __name__ == "__main__":
    main()
