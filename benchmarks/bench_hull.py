"""Hull + metrics timings: the paper's clouds, 50k and 400k points (issue 3).

Usage: ``python benchmarks/bench_hull.py [--quick] [--big]``. Prints a Markdown table.
Each figure is the median of ``--repeat`` runs (default 3; 1 for the 400k cloud).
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
from fabpore.mesh import boundary_mesh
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


def timed(fn, repeat: int):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def paper(repeat: int) -> list[str]:
    rows = []
    for name in ("fig3a", "fig3b", "fig5", "fig6"):
        design = fabpore.load_design(name)
        t_hull, solids = timed(lambda d=design: build_solids(d), repeat)
        t_met, ms = timed(lambda s=solids: [part_metrics(x) for x in s], repeat)
        pts = sum(len(s.points) for s in solids)
        tets = sum(len(s.tets) for s in solids)
        pores = [m["through_pores"] for m in ms]
        rows.append(
            f"| {name} | {pts} | {tets} | {t_hull:.3f} | {t_met:.3f} | "
            f"{', '.join(f'{s.alpha:.2f}' for s in solids)} | {pores} |"
        )
    return rows


def big(n: int, p: int, h0: float, repeat: int, modes: list[str]) -> list[str]:
    pts = layered(n, p, h0, 50.0)
    rows = []
    ref = None
    for mode in modes:
        if mode == "global":
            fn = lambda: alpha_complex(pts, slabs=1)  # noqa: E731
        else:
            kind, k = mode.split(":")
            k = int(k)
            if kind == "serial":
                fn = lambda k=k: alpha_complex(pts, slabs=k)  # noqa: E731
            else:
                pool = (ThreadPoolExecutor if kind == "threads" else ProcessPoolExecutor)(2)
                fn = lambda k=k, pool=pool: alpha_complex(pts, slabs=k, executor=pool)  # noqa: E731
        t_hull, solid = timed(fn, repeat)
        same = ""
        if ref is None:
            ref = solid
        else:
            a = {tuple(t) for t in np.sort(solid.tets, 1).tolist()}
            b_ = {tuple(t) for t in np.sort(ref.tets, 1).tolist()}
            ok = a == b_ and abs(solid.alpha - ref.alpha) <= 1e-12 * ref.alpha
            same = "same tets as row 1" if ok else "DIFFERS"
        t_b, b = timed(lambda s=solid: betti(s), 1)
        t_m, _ = timed(lambda s=solid: boundary_mesh(s), 1)
        rows.append(
            f"| {len(pts)} | {mode} | {solid.meta['slabs']} | {len(solid.tets)} | {t_hull:.2f} | "
            f"{t_b:.2f} | {t_m:.2f} | {solid.alpha:.3f} | {list(b)} | {same} |"
        )
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--big", action="store_true", help="also the 400k-point cloud")
    ap.add_argument("--only-big", action="store_true")
    args = ap.parse_args()
    print(f"cpus: {os.cpu_count()}, numpy {np.__version__}")
    if not args.only_big:
        print("| design | points | tets | hull s | metrics s | α | through-pores |")
        print("|---|---|---|---|---|---|---|")
        for r in paper(args.repeat):
            print(r)
        print()
        print("| points | mode | slabs | tets | hull s | betti s | mesh s | α | betti | check |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        big(500, 100, 0.5, args.repeat, ["global", "serial:2", "threads:4", "processes:4"])
    if args.big or args.only_big:
        big(2000, 200, 0.25, 1, ["global", "threads:8", "processes:8", "threads:16"])


if __name__ == "__main__":
    main()
