"""``fabpore gcode DESIGN -o FILE.gcode``: slice a design straight to Marlin G-code."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from fabpore.commands.common import (
    add_design_arguments,
    add_executor_arguments,
    progress_bar,
    slab_executor,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gcode",
        help="G-code export (one file per part: FILE-1.gcode …, or --nested)",
        description="Slice a design's solid(s) directly into Marlin G-code: no STL, no slicer.",
    )
    add_design_arguments(p)
    p.add_argument(
        "-o",
        "--output",
        metavar="FILE.gcode",
        help="output file (default: DESIGN-NAME.gcode in the current folder)",
    )
    from fabpore.pipeline import add_slicing_arguments

    add_slicing_arguments(p)
    p.add_argument(
        "--json",
        action="store_true",
        help="one JSON document on stdout: each part's file, layers, time estimate, filament "
        "and areas",
    )
    add_executor_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from fabpore.design import load_design
    from fabpore.fileio import file_stem, part_paths
    from fabpore.pipeline import PlanningPool, gcode_jobs, plan_workers, slice_options_from_args

    design = load_design(args.design)
    if args.output is not None:
        check_output(args.output, design.source)
    options = slice_options_from_args(args)
    with slab_executor(args) as ex:
        jobs = gcode_jobs(
            design, options, realization=args.realization, seed=args.seed, executor=ex
        )
    paths = part_paths(args.output or f"{file_stem(design.name)}.gcode", len(jobs))
    workers = plan_workers(args.workers)
    with contextlib.ExitStack() as stack:
        # one pool for all the parts of a cascade: its workers start (and import) once
        pool = stack.enter_context(PlanningPool(jobs, workers)) if workers > 1 else None
        done = _write_all(args, jobs, paths, pool)
    if getattr(args, "json", False):
        import json

        doc = {"design": design.name, "parts": [summary(j, p, st) for j, p, st in done]}
        print(json.dumps(doc))
    return 0


#: What ``gcode -o`` writes: the extensions slicers and hosts use for G-code (OctoPrint takes
#: the first three; print-now reads all four as G-code).
GCODE_SUFFIXES = (".gcode", ".gco", ".g", ".nc")


def check_output(path: str, source: Any) -> None:
    """Refuse ``-o PATH`` before any work unless it is a G-code file (or a character device
    or FIFO, written in place) and not the design file itself.

    Raises
    ------
    InputError
        Exit code 2.
    """
    import os

    from fabpore.errors import InputError
    from fabpore.fileio import check_writable

    target = check_writable(path)
    if not target.exists() or target.is_file():
        if target.suffix.lower() not in GCODE_SUFFIXES:
            got = repr(target.suffix) if target.suffix else "no suffix"
            raise InputError(path, f"G-code goes to a {', '.join(GCODE_SUFFIXES)} file, got {got}")
        try:
            same = source is not None and target.exists() and os.path.samefile(target, source)
        except OSError:  # a built-in design's source is no file here
            same = False
        if same:
            raise InputError(path, "is the design file itself")


def summary(job: Any, path: Any, stats: Any) -> dict[str, Any]:
    """``gcode --json``'s entry for one part (*job*'s file *path*, its :class:`GcodeStats`):
    times in s, lengths in mm, areas in mm², volumes in cm³."""
    from pathlib import Path

    sliced = stats.section_area
    return {
        "name": job.name,
        "file": str(path),
        "bytes": Path(path).stat().st_size,
        "layers": stats.layers,
        "lines": stats.lines,
        "time_s": round(stats.time_s, 3),
        "filament_mm": round(stats.filament_mm, 3),
        "filament_cm3": round(stats.filament_cm3(job.printer.filament_diameter), 6),
        "extrusion_mm": round(stats.extrusion_length_mm, 3),
        "travel_mm": round(stats.travel_mm, 3),
        "retractions": stats.retractions,
        "combed": stats.combed,
        "section_area": round(sliced, 4),
        "dropped_area": round(stats.dropped_area, 4),
        "dropped_share": round(stats.dropped_area / sliced, 6) if sliced > 0 else 0.0,
        "overhang_mm": round(stats.overhang_mm, 3),
        "slowed_layers": stats.slowed_layers,
        "slowed_s": round(stats.slowed_s, 3),
        "fan_layers": stats.fan_layers,
        "overhang_fan_runs": stats.overhang_fan_runs,
        # a batch's objects (its realizations), for print-now --cancel-object: name and XY
        # footprint (mm, the beads' extent), in the order of their M486 index
        "objects": [
            {"name": o[0], "footprint": [round(v, 3) for v in o[1:]]}
            for o in job.gcode_settings.objects
        ]
        if len(job.gcode_settings.objects) > 1
        else [],
        # the pauses for the user (--pause-at): the height asked, the layer it comes before
        # (0-based, as ;LAYER:) and that layer's top, mm; the message the display shows
        "pauses": [
            {
                "z": q.z,
                "layer": k,
                "layer_top": round(float(job.tops[k]), 6),
                "message": q.shown,
            }
            for k, q in job.gcode_settings.pauses
        ],
        "printer": job.printer.name,
        "material": job.material.name,
    }


def _write_all(
    args: argparse.Namespace, jobs: list, paths: list, pool: object
) -> list[tuple[Any, Any, Any]]:
    """Write each job to its path (a progress bar on a TTY, a summary line on stderr);
    ``(job, path, stats)`` each."""
    from fabpore.gcode import format_hms

    done = []
    show_bar = not args.quiet and sys.stderr.isatty()
    for path, job in zip(paths, jobs, strict=True):
        bar = None
        if show_bar:
            bar = progress_bar(total=job.layers, desc=job.name, unit="layer", leave=False)

        def on_line(line: str, bar: object = bar) -> None:
            if line.startswith(";LAYER:"):
                bar.update(1)  # type: ignore[attr-defined]

        try:
            stats = job.write(
                path,
                on_line=on_line if bar is not None else None,
                workers=args.workers,
                pool=pool,  # type: ignore[arg-type]
            )
        finally:
            if bar is not None:
                bar.close()
        if not args.quiet:
            sliced = stats.section_area
            dropped = stats.dropped_area
            share = f" ({100 * dropped / sliced:.2f} %)" if sliced > 0 else ""
            combed = (
                f", {stats.combed} travels combed, {stats.retractions} retractions"
                if job.gcode_settings.travel == "comb"
                else ""
            )
            over = job.gcode_settings.overhang_speed
            slowed = (
                f", {stats.overhang_mm / 1000:.2f} m overhanging at {over:g} mm/s"
                if over is not None
                else ""
            )
            if stats.slowed_layers:
                slowed += (
                    f", {stats.slowed_layers} layers slowed for cooling (to "
                    f"{job.gcode_settings.min_layer_time:g} s, or "
                    f"{job.gcode_settings.min_print_speed:g} mm/s)"
                )
            if stats.fan_layers:
                slowed += f", {stats.fan_layers} layers with more fan"
            if stats.overhang_fan_runs:
                slowed += f", {stats.overhang_fan_runs} overhangs with more fan"
            if stats.pauses:
                at = ", ".join(f"before layer {k}" for k, _ in job.gcode_settings.pauses)
                slowed += f", {stats.pauses} pause{'s' * (stats.pauses > 1)} ({at})"
            print(
                f"{path}: {stats.layers} layers, {format_hms(stats.time_s)}, "
                f"{stats.filament_mm / 1000:.2f} m filament "
                f"({stats.filament_cm3(job.printer.filament_diameter):.1f} cm³), "
                f"dropped {dropped:.2f} mm²{share}{combed}{slowed} ({job.name})",
                file=sys.stderr,
            )
        done.append((job, path, stats))
    return done
