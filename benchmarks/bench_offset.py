"""Clipper 2's offsets and booleans through manifold3d, on the sections of the 50k design.

Run: ``python benchmarks/bench_offset.py [--seed 0] [--rounds 3]``

The toolpath stage makes about ten offsets and booleans a layer (:mod:`fabpore.offset`), a
quarter of its time; this times the ones it makes most, on every layer's section of the
50k-point design ``bench_slicing.py`` slices (``BIG50K``, 247 layers of 0.2 mm): a mitre
offset, a round one, a difference and the region's construction. It prints one Markdown row,
with manifold3d's version, CPU seconds (``time.process_time``, all threads) and wall seconds.

To compare two manifold3d releases, install the other beside the project's and run the script
once with each::

    pip install --no-deps --target /tmp/m4 manifold3d==4.0.0
    python benchmarks/bench_offset.py
    PYTHONPATH=/tmp/m4 python benchmarks/bench_offset.py

(``taskset -c 0`` in front holds each to one core, as a planning worker on a busy machine is.)
Medians of ``--rounds``.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import manifold3d
from bench_slicing import BIG50K

from fabpore import offset
from fabpore.design import load_design
from fabpore.model import build_solids
from fabpore.pipeline import SliceOptions, make_jobs, resolve_settings, sections_at


def sections(seed: int) -> list[Any]:
    """The 50k design's layer sections (shapely), as ``fabpore gcode`` cuts them."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big50k.toml"
        path.write_text(BIG50K.replace("{seed}", str(seed)))
        d = load_design(path)
    opts = SliceOptions(layer_height=0.2, perimeters=2, infill=0.0, top_layers=0, bottom_layers=0)
    (job,) = make_jobs(build_solids(d), resolve_settings(d.print, opts), title="bench")
    return sections_at(job.solids, job.mids)


def timed(fn: Callable[[], object], rounds: int) -> tuple[float, float]:
    """Median (CPU s, wall s) of *rounds* calls of *fn*."""
    cpu, wall = [], []
    for _ in range(rounds):
        c, w = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return statistics.median(cpu), statistics.median(wall)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    secs = sections(args.seed)
    regions = [offset.region(s) for s in secs]
    shrunk = [offset.offset(r, -0.2) for r in regions]
    cases = {
        "region": lambda: [offset.region(s) for s in secs],
        "mitre −0.4": lambda: [offset.offset(r, -0.4) for r in regions],
        "round +0.1": lambda: [offset.offset(r, 0.1, "round") for r in regions],
        "difference": lambda: [r - a for r, a in zip(regions, shrunk, strict=True)],
    }
    cells = {name: timed(fn, args.rounds) for name, fn in cases.items()}
    version = importlib.metadata.version("manifold3d")  # the first on sys.path, as imported
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, python "
        f"{platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{len(secs)} sections of the 50k design (seed {args.seed}); median of {args.rounds}"
    )
    print("| manifold3d | " + " | ".join(f"{n} CPU / wall s" for n in cells) + " | total CPU s |")
    print("|---|" + "---|" * (len(cells) + 1))
    total = sum(c for c, _ in cells.values())
    row = " | ".join(f"{c:.3f} / {w:.3f}" for c, w in cells.values())
    print(f"| {version} ({Path(manifold3d.__file__).parent}) | {row} | {total:.3f} |")


if __name__ == "__main__":
    main()
