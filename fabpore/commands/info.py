"""``fabpore info DESIGN [--json] [--detailed] [--gcode FILE.gcode …]``: metrics of the
solid(s), and how faithfully a G-code file (any slicer's) prints them."""

from __future__ import annotations

import argparse
import json

from fabpore.commands.common import add_design_arguments, add_executor_arguments, slab_executor


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="metrics of the solid(s): volume, pores, porosity …")
    add_design_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--detailed",
        action="store_true",
        help="add voxel figures: interconnectivity, pore diameter and wall thickness "
        "percentiles, share of walls thinner than the line width; with --gcode, the same "
        "figures of the print, side by side",
    )
    p.add_argument(
        "--voxel",
        type=float,
        default=None,
        metavar="MM",
        help="voxel size of --detailed (default: half the line width, grown until the grid "
        "has at most 3 million voxels)",
    )
    p.add_argument(
        "--line-width",
        type=float,
        default=None,
        metavar="MM",
        help="line width for the thin-wall share (default: the design's, else its printer's)",
    )
    p.add_argument(
        "--gcode",
        action="append",
        default=None,
        metavar="FILE.gcode",
        help="compare a G-code file (fabpore's, PrusaSlicer's, Cura's) with the design: per "
        "layer, the area its beads cover against the exact section (IoU) and the pores left "
        "open; one file for all the parts (a nested print), or one per part, in order "
        "(its layers measured by --workers processes)",
    )
    p.add_argument(
        "--filament-diameter",
        type=float,
        default=None,
        metavar="MM",
        help="the --gcode files' filament, for their beads' widths (default: the file's "
        "header, else 1.75)",
    )
    add_executor_arguments(p)
    p.set_defaults(handler=run)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def run(args: argparse.Namespace) -> int:
    from fabpore.design import load_design
    from fabpore.errors import InputError
    from fabpore.fileio import check_readable
    from fabpore.model import build_solids, design_info, detailed_line_width

    if args.line_width is not None and not args.line_width > 0:
        raise InputError("--line-width", f"must be > 0, got {args.line_width}")
    if args.voxel is not None and not (args.voxel > 0 and args.voxel < 1e3):
        raise InputError("--voxel", f"must be in (0, 1000) mm, got {args.voxel}")
    if args.voxel is not None and not args.detailed:
        raise InputError("--voxel", "sizes --detailed's voxels: give --detailed too")
    fd = args.filament_diameter
    if fd is not None and not (fd > 0 and fd < 10):
        raise InputError("--filament-diameter", f"must be in (0, 10) mm, got {fd}")
    design = load_design(args.design)
    files = list(args.gcode or [])
    for path in files:
        check_readable(path)
    with slab_executor(args) as ex:
        solids = build_solids(design, realization=args.realization, seed=args.seed, executor=ex)
        grids = None
        if files and args.detailed:  # the print's voxels: refused before the work if too many
            lw = detailed_line_width(design, args.line_width)
            grids = _grids(files, solids, lw, args.voxel)
        doc = design_info(
            design,
            realization=args.realization,
            seed=args.seed,
            detailed=args.detailed,
            line_width=args.line_width,
            executor=ex,
            solids=solids,
            voxel=args.voxel,
        )
    known = None
    if grids is not None and len(files) == len(solids):  # a file a part: its own figures
        known = [part["detailed"] for part in doc["parts"]]
    compared = _compare(files, solids, fd, args.workers, grids, known) if files else []
    if compared:
        doc["gcode"] = [entry for entry, _ in compared]
    if args.json:
        print(json.dumps(doc))
        return 0
    if args.quiet:  # -q: the checks ran (exit 2 on bad input), nothing to say
        return 0
    print(f"design: {doc['design']}")
    for part in doc["parts"]:
        print(f"part {part['name']}:")
        for k, v in part.items():
            if k in ("name", "detailed"):
                continue
            print(f"  {k:<14} {_fmt(v)}")
        for k, v in (part.get("detailed") or {}).items():
            print(f"  {k:<14} {_fmt(v)}")
    if "clearance" in doc:
        print(f"clearance: {_fmt(doc['clearance'])} mm (declared {doc['declared_clearance']})")
    from fabpore.fidelity import describe

    for entry, fid in compared:
        for line in describe(fid, entry, entry["file"], ", ".join(entry["parts"])):
            print(line)
    return 0


def _pairs(files: list[str], solids: list) -> list[tuple[str, list]]:
    """Each ``--gcode`` file with the part(s) it prints: one file for all, or one a part."""
    from fabpore.errors import InputError

    if len(files) == 1:
        return [(files[0], list(solids))]
    if len(files) == len(solids):
        return [(f, [s]) for f, s in zip(files, solids, strict=True)]
    raise InputError(
        "--gcode",
        f"{len(files)} files for {len(solids)} part{'s' if len(solids) > 1 else ''}: give "
        "one file for all the parts (a nested print) or one per part, in the design's order",
    )


def _grids(files: list[str], solids: list, line_width: float, voxel: float | None) -> list:
    """The voxel grid of each ``--gcode`` file's part(s) (:func:`fabpore.printed.grid_for`)."""
    from fabpore.printed import grid_for

    pairs = _pairs(files, solids)
    return [grid_for(parts, line_width=line_width, voxel=voxel) for _, parts in pairs]


def _compare(
    files: list[str],
    solids: list,
    filament_diameter: float | None,
    workers: int | None,
    grids: list | None = None,
    known: list | None = None,
) -> list[tuple]:
    """Each ``--gcode`` file against its part(s): ``(its info --json entry, Fidelity)``;
    with *grids* (one a file), the print's voxel figures too (*known*: each file's part's
    ``info --detailed`` figures on that grid, when a file prints one part)."""
    from fabpore.errors import InputError
    from fabpore.fidelity import compare
    from fabpore.gcodeio import read_gcode

    pairs = _pairs(files, solids)
    out = []
    for i, (path, parts) in enumerate(pairs):
        try:
            read = read_gcode(path, paths=True, filament_diameter=filament_diameter)
        except OSError as exc:
            raise InputError(path, exc.strerror or str(exc)) from None
        grid = None if grids is None else grids[i]
        mine = None if known is None else known[i]
        fid = compare(parts, read, where=path, workers=workers, grid=grid, design_figures=mine)
        entry = {
            "file": path,
            "parts": [s.name for s in parts],
            **fid.summary(),
            "per_layer": [lay.as_dict() for lay in fid.layers],
        }
        out.append((entry, fid))
    return out
