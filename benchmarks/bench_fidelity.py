"""How faithful and how smooth the toolpaths are: the figures behind issue 4's fidelity tables.

Run: ``python benchmarks/bench_fidelity.py [--designs fig3a,fig3b,fig5,fig6]``

For each design (0.2 mm layers, 2 perimeters, no solid layers; fig3a/fig3b with infill 1,
the thin-walled fig5/fig6 without), every layer of every part is sliced and planned in this
process, with the settings ``fabpore gcode`` resolves from the design and the profiles:

- **IoU**: the area the beads cover (each segment buffered by half its width, round caps:
  :func:`fabpore.toolpath.bead_coverage`) against the exact section, per layer; mean and min;
- **dropped**: the area reported dropped (narrower than ``min_width``), % of the sections;
- **thin beads**: the single beads of thin walls and gap fill — moves, length, and how much
  they turn per mm printed (the sum of the angles between consecutive segments over the
  length, rad/mm; a wall of radius R turns 1/R: fig5's ≈ 0.05). Zigzagging medial axes show
  up here first.

No timings: this is a measurement of output, deterministic for a given code and design.
"""

from __future__ import annotations

import argparse

import numpy as np
import shapely

from fabpore import toolpath
from fabpore.design import load_design
from fabpore.model import build_solids
from fabpore.pipeline import SliceOptions, make_jobs, resolve_settings, sections_at

INFILL = {"fig3a": 1.0, "fig3b": 1.0}


def turning(xy: np.ndarray) -> float:
    """Sum of the turning angles along an open path (k, 2), rad."""
    d = np.diff(xy, axis=0)
    n = np.hypot(d[:, 0], d[:, 1])
    d = d[n > 0] / n[n > 0, None]
    if len(d) < 2:
        return 0.0
    return float(np.sum(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1.0, 1.0))))


def measure(name: str) -> dict[str, float]:
    infill = INFILL.get(name, 0.0)
    design = load_design(name)
    opts = SliceOptions(
        layer_height=0.2, perimeters=2, infill=infill, top_layers=0, bottom_layers=0
    )
    cfg = resolve_settings(design.print, opts)
    ious: list[float] = []
    dropped = area = turn = length = 0.0
    moves = 0
    for job in make_jobs(build_solids(design), cfg, title=name):
        secs = sections_at(list(job.solids), job.mids, cfg.slicer)
        plans = toolpath.plan_layers(
            secs, job.tops, line_width=cfg.line_width, perimeters=2, infill=infill, valid=True
        )
        for plan, sec in zip(plans, secs, strict=True):
            dropped += plan.dropped_area
            area += sec.area
            beads = [b for island in plan.islands for b in island]
            if sec.is_empty:
                continue
            cov = toolpath.bead_coverage(beads, cap_style="round")
            union = shapely.union(cov, sec).area
            ious.append(shapely.intersection(cov, sec).area / union if union > 0 else 1.0)
            for b in beads:
                if b.kind == "thin":
                    turn += turning(b.xy)
                    length += float(np.sum(b.segment_lengths))
                    moves += len(b.xy) - 1
    return {
        "iou_mean": float(np.mean(ious)),
        "iou_min": float(np.min(ious)),
        "dropped_pct": 100.0 * dropped / area if area > 0 else 0.0,
        "thin_moves": moves,
        "thin_mm": length,
        "thin_rad_per_mm": turn / length if length > 0 else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", default="fig3a,fig3b,fig5,fig6")
    args = ap.parse_args()
    print("| design | infill | IoU mean | IoU min | dropped % | thin moves | thin mm | rad/mm |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.designs.split(","):
        m = measure(name)
        print(
            f"| {name} | {INFILL.get(name, 0.0):g} | {m['iou_mean']:.4f} | {m['iou_min']:.4f} | "
            f"{m['dropped_pct']:.2f} | {m['thin_moves']:,} | {m['thin_mm']:,.0f} | "
            f"{m['thin_rad_per_mm']:.3f} |"
        )


if __name__ == "__main__":
    main()
