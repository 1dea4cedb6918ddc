"""The floor under issue 4's "3 × at 50k" target: the pipeline with a loops-only planner.

Run: ``python benchmarks/bench_floor.py [--seed 0] [--rounds 3]``

Takes the 50k-point design that ``bench_slicing.py`` times (``BIG50K``: 500 points × 100
layers 0.5 mm apart, r ~ U[20, 40], α auto) through fabpore's own pipeline, in one process,
with the real design loading, solid, slicer and G-code writer, but a planner that only makes
the two loops of each layer (an opening each: two Clipper 2 mitre offsets per loop, the
planner's own :mod:`fabpore.offset`) — no thin walls, no gap fill, no ordering, no seams.
It reports CPU seconds per stage and the wall time an ideal two-core run would take (start-up
with imports, and the solid, serial; slicing, loops and G-code writing split evenly over two
cores, with no inter-process cost).

That is a lower bound for any planner built on Clipper 2's offsets (2–3 × GEOS's on these
sections) that still prints the loops issue 4 asks for. Compare it with a third of the fastest
workflow's time (``fabpore model`` + CuraEngine, ``bench_slicing.py``). Medians of
``--rounds``; CPU time (``time.process_time``) because the machine is shared.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from bench_slicing import BIG50K

from fabpore import offset
from fabpore.design import load_design
from fabpore.model import build_solids
from fabpore.paths import Bead, LayerPlan
from fabpore.pipeline import SliceOptions, make_jobs, resolve_settings
from fabpore.slicer import slice_solid


def loops_only(times: dict[str, float]):
    """A planner (``make_jobs(planner=…)``) making two opened loops a layer, timing itself."""

    def planner(solids: list[Any], tops: np.ndarray, mids: np.ndarray, cfg: Any) -> Iterator:
        w = cfg.line_width
        h = float(tops[1] - tops[0])
        s = w - h * (1 - np.pi / 4)
        t = time.process_time()
        secs = slice_solid(solids[0], mids)
        times["slice"] = time.process_time() - t
        times["loops"] = 0.0
        for k, sec in enumerate(secs):
            t = time.process_time()
            beads = []
            e = offset.region(sec)
            for d in (w / 2 + s / 2, s):
                e = offset.offset(e, -d)
                loop = offset.offset(e, s / 2)
                for xy, _hole in offset.rings(loop):
                    beads.append(Bead("outer", xy, True, np.full(len(xy), w)))
            times["loops"] += time.process_time() - t
            yield LayerPlan(k, float(tops[k]), h, sec, (tuple(beads),), sec.area, 0.0)

    return planner


def one_round(design: Path, out: Path) -> dict[str, float]:
    times: dict[str, float] = {}
    t = time.process_time()
    d = load_design(design)
    opts = SliceOptions(layer_height=0.2, perimeters=2, infill=0.0, top_layers=0, bottom_layers=0)
    settings = resolve_settings(d.print, opts)
    solids = build_solids(d)
    times["solid"] = time.process_time() - t
    (job,) = make_jobs(solids, settings, title="floor", planner=loops_only(times))
    t = time.process_time()
    job.write(out, workers=1)
    times["gcode"] = time.process_time() - t - times["slice"] - times["loops"]
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    startup = time.process_time()  # this process so far: the interpreter and its imports
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(tmp) / "big50k.toml"
        design.write_text(BIG50K.replace("{seed}", str(args.seed)))
        rounds = [one_round(design, Path(tmp) / "floor.gcode") for _ in range(args.rounds)]
    med = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    parallel = med["slice"] + med["loops"] + med["gcode"]
    ideal = startup + med["solid"] + parallel / 2
    print(
        f"machine: {platform.machine()}, python {platform.python_version()}, shapely "
        f"{shapely.__version__} (GEOS {shapely.geos_version_string}), "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; 50k design, seed {args.seed}; "
        f"median of {args.rounds}"
    )
    print("| start-up s | solid s | slice s | two loops s | G-code s | ideal two-core wall s |")
    print("|---|---|---|---|---|---|")
    print(
        f"| {startup:.2f} | {med['solid']:.2f} | {med['slice']:.2f} | {med['loops']:.2f} |"
        f" {med['gcode']:.2f} | {ideal:.2f} |"
    )


if __name__ == "__main__":
    main()
