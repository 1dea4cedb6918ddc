"""Stage timings of the geometry half: solid → layer sections → toolpaths (LayerPlans).

Run: ``python benchmarks/bench_slicer.py [--repeat 3] [--tets] [--only NAME]``

For each built-in design (and the 50k-point design of issue 4: 500 points × 100 layers 0.5 mm
apart, r ~ U[20, 40], α auto — the same design file as ``bench_slicing.py``'s ``big50k``) at
0.2 mm layers:

* ``slice faces`` — :func:`fabpore.slicer.slice_solid` (boundary faces, the default), median
  of ``--repeat`` runs;
* ``slice tets`` — the reference tet method (``--tets``; one run), and the symmetric-difference
  area between the two (should be 0);
* ``toolpath`` — :func:`fabpore.toolpath.plan_layers` with 2 perimeters and no infill (the
  benchmark settings of issue 4), total and per layer (median, p90, max), and again with 20 %
  infill.

Times are CPU seconds of this process (``time.process_time``: the machine is shared).
Prints a Markdown table (for ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import shapely

from fabpore import hull, slicer, toolpath
from fabpore.design import load_design

LAYER = 0.2
WIDTH = 0.45
DESIGNS = ["fig1a", "fig3a", "fig3b", "fig5", "fig6"]


def big_solid(seed: int = 0):
    """Issue 4's 50k design, the very file ``bench_slicing.py`` times (``BIG50K``): 500 points ×
    100 layers 0.5 mm apart, r ~ U[20, 40], α auto; in design coordinates."""
    import tempfile
    from pathlib import Path

    from bench_slicing import BIG50K

    from fabpore.model import build_solids

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big50k.toml"
        path.write_text(BIG50K.replace("{seed}", str(seed)))
        (solid,) = build_solids(load_design(path))
    return solid


def solids(only: str | None):
    for name in [*DESIGNS, "big-50k"]:
        if only and name != only:
            continue
        if name == "big-50k":
            yield name, big_solid()
            continue
        for part in load_design(name).parts():
            yield part.name, hull.hull_solid(part.cloud.points, part.hull, name=part.name)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tets", action="store_true", help="also time the reference tet method")
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores,"
        f" python {platform.python_version()},"
        f" shapely {shapely.__version__} (GEOS {shapely.geos_version_string}),"
        f" date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    head = (
        "| solid | points | tets | boundary faces | layers | slice faces s | ms/layer |"
        " slice tets s | sym. diff mm² | toolpath s (2 per., 0 %) | ms/layer median / p90 / max |"
        " toolpath s (20 %) | beads | dropped % |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for name, s in solids(args.only):
        z0, z1 = s.bounds[:, 2]
        tops, mids = slicer.layer_levels(z0, z1, layer_height=LAYER)
        L = len(mids)
        t_faces = []
        for _ in range(args.repeat):
            t = time.process_time()
            secs = slicer.slice_solid(s, mids)
            t_faces.append(time.process_time() - t)
        tf = statistics.median(t_faces)
        nb = _boundary_faces(s)
        tt, sym = "–", "–"
        if args.tets:
            t = time.process_time()
            ref = slicer.slice_solid(s, mids, method="tets")
            tt = f"{time.process_time() - t:.2f}"
            a, b = np.array(secs, dtype=object), np.array(ref, dtype=object)
            d = shapely.symmetric_difference(a, b)
            sym = f"{shapely.area(d).sum():.1e}"
        per = []
        plans = []
        t0 = time.process_time()
        gen = toolpath.plan_layers(secs, tops, z0=z0, line_width=WIDTH, perimeters=2)
        while True:
            t = time.process_time()
            try:
                p = next(gen)
            except StopIteration:
                break
            per.append(time.process_time() - t)
            plans.append(p)
        tp = time.process_time() - t0
        t = time.process_time()
        for _ in toolpath.plan_layers(secs, tops, z0=z0, line_width=WIDTH, infill=0.2):
            pass
        tp20 = time.process_time() - t
        ms = 1e3 * np.array(per)
        beads = sum(len(isl) for p in plans for isl in p.islands)
        area = sum(p.section_area for p in plans)
        drop = sum(p.dropped_area for p in plans)
        print(
            f"| {name} | {len(s.points)} | {len(s.tets)} | {nb} | {L} | {tf:.3f} |"
            f" {1e3 * tf / L:.2f} | {tt} | {sym} | {tp:.2f} |"
            f" {np.median(ms):.1f} / {np.percentile(ms, 90):.1f} / {ms.max():.1f} |"
            f" {tp20:.2f} | {beads} | {100 * drop / max(area, 1e-12):.2f} |",
            flush=True,
        )


def _boundary_faces(s) -> int:
    f = np.sort(s.tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3), axis=1)
    _, c = np.unique(f, axis=0, return_counts=True)
    return int((c == 1).sum())


if __name__ == "__main__":
    main()
