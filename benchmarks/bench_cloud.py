"""Cloud generation time: the paper's designs and large clouds (medians of repeated runs).

Run: ``python benchmarks/bench_cloud.py``. Prints a Markdown table.
"""

from __future__ import annotations

import platform
import statistics
import time

import numpy as np

import fabpore
from fabpore.design import design_from_mapping


def big(n: int, layers: int, dz: float) -> fabpore.design.Design:
    raw = {
        "cloud": [
            {
                "center": [100.0, 100.0],
                "n": n,
                "radius": {"process": "uniform", "a": 20.0, "b": 40.0},
                "heights": {"start": dz, "step": dz, "count": layers},
            }
        ]
    }
    return design_from_mapping(raw, f"big_{n}x{layers}")


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    cases = [(name, fabpore.load_design(name)) for name in ("fig1a", "fig3a", "fig3b", "fig6")]
    cases += [("50k (500 × 100)", big(500, 100, 0.5)), ("400k (2000 × 200)", big(2000, 200, 0.25))]
    py = f"{platform.python_implementation()} {platform.python_version()}"
    print(f"machine: {platform.machine()}, {py}, numpy {np.__version__}")
    print("| design | points | median s | points/s |")
    print("|---|---|---|---|")
    for name, d in cases:
        n = len(d.cloud())
        t = median_time(lambda d=d: d.cloud(realization=1), 7)
        print(f"| {name} | {n} | {t:.4f} | {n / t:,.0f} |")


if __name__ == "__main__":
    main()
