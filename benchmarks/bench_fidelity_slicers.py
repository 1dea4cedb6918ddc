"""How faithfully fabpore, PrusaSlicer and CuraEngine print the built-in designs, from their
G-code files: ``fabpore info DESIGN --gcode FILE`` on each slicer's output.

Run: ``python benchmarks/bench_fidelity_slicers.py [--designs fig3a,fig5] [--keep DIR]
[--detailed [--voxel MM]] [--reuse]``

Same settings for all three (those of ``bench_slicing.py``): 0.2 mm layers, 2 perimeters, no
solid top/bottom layers, no skirt; the designs whose walls are thick (fig1a, fig1c, fig3a,
fig3b) with 100 % rectilinear infill, the thin-walled ones (fig5, fig6) without. fabpore
slices the design directly; PrusaSlicer and CuraEngine slice ``fabpore model``'s STL (one per
part for the cascade fig6, each part compared with its own file). The figures
(:mod:`fabpore.fidelity`): per layer the beads' area (each segment buffered by the half width
its E implies) against the exact section, the share of the section's edges the beads reach,
and the section's pores left open. ``--detailed`` adds the print's voxel figures against the
design's (:mod:`fabpore.printed`: porosity, interconnectivity, the pore space kept, pore and
wall sizes) in a second table; ``--reuse`` takes the files of an earlier ``--keep DIR``. A
measurement of output: no timings.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_slicing import PRUSA, cura_command, find_cura_defs

from fabpore.design import load_design
from fabpore.fileio import part_paths

DESIGNS = ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6")
INFILL = {"fig1a": 1.0, "fig1c": 1.0, "fig3a": 1.0, "fig3b": 1.0}


def run(cmd: list[str]) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} failed: {proc.stderr[-1500:]}")
    return proc.stdout


def slice_all(
    design: str, work: Path, defs: Path | None, reuse: bool = False
) -> dict[str, list[Path]]:
    """Each slicer's G-code files of *design* (one per part); with *reuse*, those already
    in *work*."""
    py = [sys.executable, "-m", "fabpore"]
    infill = INFILL.get(design, 0.0)
    cascade = load_design(design).cascade
    n = len(cascade.intervals) if cascade is not None else 1  # the parts, one file each
    out: dict[str, list[Path]] = {}
    fab = work / f"{design}-fabpore.gcode"
    if reuse:
        for tool, files in (
            ("fabpore", part_paths(fab, n)),
            ("PrusaSlicer", [work / f"{design}-{k}-prusa.gcode" for k in range(1, n + 1)]),
            ("CuraEngine", [work / f"{design}-{k}-cura.gcode" for k in range(1, n + 1)]),
        ):
            if all(f.exists() for f in files):
                out[tool] = files
        if out:
            return out
    run([*py, "gcode", design, "-o", str(fab), "-q", "--layer-height", "0.2", "--perimeters",
         "2", "--infill", str(infill), "--top-layers", "0", "--bottom-layers", "0"])  # fmt: skip
    out["fabpore"] = part_paths(fab, n)
    stl = work / f"{design}.stl"
    run([*py, "model", design, "-o", str(stl), "-q"])
    stls = part_paths(stl, n)
    prusa, cura = [], []
    for k, part in enumerate(stls, 1):
        p = work / f"{design}-{k}-prusa.gcode"
        run(_prusa(part, p, infill))
        prusa.append(p)
        if defs is not None:
            c = work / f"{design}-{k}-cura.gcode"
            run(cura_command(part, c, defs, infill=infill))
            cura.append(c)
    out["PrusaSlicer"] = prusa
    if cura:
        out["CuraEngine"] = cura
    return out


def _prusa(stl: Path, out: Path, infill: float) -> list[str]:
    cmd = list(PRUSA)
    i = cmd.index("--fill-density")
    cmd[i + 1] = f"{100 * infill:g}%"
    if infill > 0:
        cmd += ["--fill-pattern", "rectilinear"]
    return [*cmd, "-o", str(out), str(stl)]


def measure(design: str, gcode: list[Path], voxels: list[str] | None = None) -> list[dict]:
    args = [sys.executable, "-m", "fabpore", "info", design, "--json", *(voxels or [])]
    for g in gcode:
        args += ["--gcode", str(g)]
    return json.loads(run(args))["gcode"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", default=",".join(DESIGNS))
    ap.add_argument("--keep", type=Path, default=None, help="keep the files in this folder")
    ap.add_argument("--reuse", action="store_true", help="take the files already in --keep")
    ap.add_argument("--detailed", action="store_true", help="the print's voxel figures too")
    ap.add_argument("--voxel", type=float, default=None, help="their voxel size, mm")
    a = ap.parse_args()
    voxels = ["--detailed"] if a.detailed else []
    if a.voxel is not None:
        voxels += ["--voxel", str(a.voxel)]
    defs = find_cura_defs()
    work = a.keep or Path(tempfile.mkdtemp(prefix="bench_fidelity_slicers."))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for design in a.designs.split(","):
        for tool, gcode in slice_all(design, work, defs, a.reuse and a.keep is not None).items():
            for entry in measure(design, gcode, voxels):
                rows.append((design, tool, entry))
            print(f"{design} {tool} done", file=sys.stderr)
    print(f"outputs in {work}; infill 1 on {', '.join(sorted(INFILL))}, none on the others\n")
    print("| design | slicer | part | IoU mean (min) | covered % | outside % | walls' edges "
          "reached % | pores open | pore columns open | see-through % design / print | "
          "windows kept % | wall kept % | filament m |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for design, tool, e in rows:
        pores = f"{e['pores_open']:,} / {e['pores']:,}" if e["pores"] else "–"
        cols = (
            f"{e['pore_columns_open']} / {e['pore_columns']} (through "
            f"{e['through_columns_open']} / {e['through_columns']})"
            if e["pores"]
            else "–"
        )
        print(
            f"| {design} | {tool} | {', '.join(e['parts'])} | {e['iou_mean']:.3f} "
            f"({e['iou_min']:.3f}) | {100 * e['covered_share']:.1f} | "
            f"{100 * e['outside_share']:.1f} | {100 * e['outline_share']:.1f} | {pores} | "
            f"{cols} | {_pct(e['see_through_design'])} / {_pct(e['see_through_print'])} | "
            f"{_pct(e['windows_kept'])} | {_pct(e['wall_kept'])} | {e['extruded_mm'] / 1000:.2f} |"
        )

    if a.detailed:
        voxel_table(rows)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def voxel_table(rows: list[tuple[str, str, dict]]) -> None:
    """The second table: each file's voxel figures, the design's beside the print's."""

    def pct(x: float | None) -> str:
        return "–" if x is None else f"{100 * x:.1f}"

    def p50(q: list[float] | None) -> str:
        return "–" if q is None else f"{q[1]:.2f}"

    print("\n| design | slicer | part | voxel mm | porosity % design / print | interconnected % "
          "print | solid IoU | design printed % | pore space kept % | open pores kept % | "
          "pore p50 mm design / print | wall p50 mm design / print | closed pores design / "
          "print |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for design, tool, e in rows:
        v = e["voxels"]
        d, p = v["design"], v["print"]
        print(
            f"| {design} | {tool} | {', '.join(e['parts'])} | {v['voxel']:.3g} | "
            f"{pct(d['voxel_porosity'])} / {pct(p['voxel_porosity'])} | "
            f"{pct(p['interconnectivity'])} | {v['solid_iou']:.3f} | {pct(v['design_covered'])} | "
            f"{pct(v['pore_kept'])} | {pct(v['open_pore_kept'])} | {p50(d['pore_diameter'])} / "
            f"{p50(p['pore_diameter'])} | {p50(d['wall_thickness'])} / "
            f"{p50(p['wall_thickness'])} | {d['closed_pore_components']} / "
            f"{p['closed_pore_components']} |"
        )


if __name__ == "__main__":
    main()
