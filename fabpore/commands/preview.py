"""``fabpore preview DESIGN|FILE.gcode -o FILE.png``: pictures of clouds, solids and toolpaths."""

from __future__ import annotations

import argparse
import sys

from fabpore.argtypes import dpi, height_mm, nonneg_int
from fabpore.commands.common import add_design_arguments

_VIEWS = ("cloud", "model", "layers", "all", "walls")

_SIZES_HELP = (
    "cloud 1600x800, model 1400x1000, layers 1200x1000, all 1800x1500; "
    "for G-code: layers 1200x1000, all 1800x900"
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "preview",
        help="PNG picture of a design (cloud, model, a layer's toolpath) or of a G-code file",
        description=(
            "Draw a design's point cloud (3D orthogonal + top view), its solid(s) shaded with "
            "their metrics, a printer layer's section and toolpath, or all three on one sheet; "
            "or one layer of any Marlin G-code file (DESIGN ending in .gcode/.gco/.g; "
            "its 'all' view adds a 3D overview of every layer). "
            f"The PNG is exactly --size pixels (default per view: {_SIZES_HELP}); "
            "--dpi scales text and lines only."
        ),
    )
    add_design_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE.png", help="output PNG")
    p.add_argument(
        "--view",
        choices=_VIEWS,
        default=None,
        help="what to draw (default: all for a design, layers for G-code; G-code: layers|all; "
        "with --gcode: layers, or walls: the print seen from the design's axis, unrolled — "
        "its wall and the design's windows, kept or shut)",
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--layer",
        type=nonneg_int,
        default=None,
        metavar="K",
        help="printer layer to draw, 0-based (default: the middle layer)",
    )
    which.add_argument(
        "--z",
        type=height_mm,
        default=None,
        metavar="Z",
        help="draw the layer printing height Z (mm above the bed)",
    )
    p.add_argument(
        "--size",
        type=_size,
        default=None,
        metavar="WxH",
        help=f"picture size in pixels (default: {_SIZES_HELP})",
    )
    p.add_argument("--dpi", type=dpi, default=100.0, metavar="D", help="text scale (default 100)")
    p.add_argument(
        "--palette",
        action="store_true",
        help="256-colour PNG: about a third of the size (for documents); default 24-bit RGB",
    )
    p.add_argument(
        "--overhangs",
        action="store_true",
        help="model view: shade in orange the boundary that faces down more than 45° from the "
        "vertical (what would need bridging or support) and give its share",
    )
    p.add_argument(
        "--gcode",
        default=None,
        metavar="FILE.gcode",
        help="draw how a G-code file (any slicer's) prints the design: one of its layers "
        "over the exact section, covered, bare and outside (--layer: the file's layer "
        "number; the figures of info --gcode)",
    )
    from fabpore.pipeline import add_slicing_arguments

    add_slicing_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fabpore.errors import InputError
    from fabpore.fileio import atomic_write, check_writable

    out = Path(args.output)
    if out.suffix.lower() != ".png":
        raise InputError(str(out), f"a preview is a .png file, got {out.suffix or 'no suffix'!r}")
    check_writable(out)  # before the figure is drawn
    width, height = args.size if args.size else (None, None)
    common = dict(layer=args.layer, z=args.z, width_px=width, height_px=height, dpi=args.dpi)

    import matplotlib

    matplotlib.use("Agg")
    from fabpore import preview

    if args.view == "walls" and args.gcode is None:
        raise InputError(
            "--view walls", "draws a G-code file's print against the design: give --gcode FILE"
        )
    if args.gcode is not None:
        from fabpore.design import load_design

        if preview.is_gcode_path(args.design):
            raise InputError("--gcode", "compares a G-code file with a design: DESIGN is one")
        if args.view not in (None, "layers", "walls"):
            raise InputError("--gcode", f"draws its layers or walls, not --view {args.view}")
        design = load_design(args.design)
        if args.view == "walls":
            if args.layer is not None or args.z is not None:
                raise InputError("--view walls", "draws every layer: no --layer or --z")
            fig = preview.windows_figure(
                design,
                args.gcode,
                realization=args.realization,
                seed=args.seed,
                width_px=width,
                height_px=height,
                dpi=args.dpi,
            )
            what = f"walls of {Path(args.gcode).name} against {design.name}"
        else:
            fig = preview.fidelity_figure(
                design,
                args.gcode,
                realization=args.realization,
                seed=args.seed,
                **common,
            )
            what = f"layer of {Path(args.gcode).name} over {design.name}"
    elif preview.is_gcode_path(args.design):
        fig = preview.gcode_figure(args.design, view=args.view or "layers", **common)
        what = f"{args.view or 'layers'} view of {Path(args.design).name}"
    else:
        from fabpore.design import load_design
        from fabpore.pipeline import slice_options_from_args

        design = load_design(args.design)
        fig = preview.design_figure(
            design,
            view=args.view or "all",
            realization=args.realization,
            seed=args.seed,
            options=slice_options_from_args(args),
            overhangs=args.overhangs,
            **common,
        )
        what = f"{args.view or 'all'} view of {design.name}"
    png = preview.figure_png(fig, palette=args.palette)
    with atomic_write(out, "wb") as f:
        f.write(png)
    if not args.quiet:
        w, h = fig.canvas.get_width_height()
        print(f"{out}: {what}, {w}x{h} px, {len(png) // 1024} KiB", file=sys.stderr)
    return 0


def _size(text: str) -> tuple[int, int]:
    a, sep, b = text.lower().partition("x")
    try:
        w, h = int(a), int(b)
    except ValueError:
        w = h = 0
    if not sep or w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT in pixels, e.g. 1600x800, got {text!r}"
        )
    return w, h
