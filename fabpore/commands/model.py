"""``fabpore model DESIGN -o FILE``: write the solid's boundary mesh (one file per part)."""

from __future__ import annotations

import argparse
import sys

from fabpore.commands.common import add_design_arguments, add_executor_arguments, slab_executor


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "model", help="solid: .stl .3mf .ply .obj (watertight, manifold; one file per part)"
    )
    add_design_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="output mesh file")
    add_executor_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fabpore.design import load_design
    from fabpore.errors import InputError
    from fabpore.fileio import part_paths
    from fabpore.mesh import FORMATS, export_mesh
    from fabpore.model import build_solids

    if Path(args.output).suffix.lower() not in FORMATS:
        raise InputError(
            args.output, f"unknown mesh format; use one of {', '.join(sorted(FORMATS))}"
        )
    design = load_design(args.design)
    with slab_executor(args) as ex:
        solids = build_solids(design, realization=args.realization, seed=args.seed, executor=ex)
    paths = part_paths(args.output, len(solids))
    for path, solid in zip(paths, solids, strict=True):
        mesh = export_mesh(solid, path)
        if not args.quiet:
            alpha = "" if solid.alpha is None else f", α = {solid.alpha:.4g} mm"
            print(
                f"{path}: {len(mesh.faces)} faces, volume {solid.volume:.6g} mm³ "
                f"({solid.name}, {solid.kind}{alpha})",
                file=sys.stderr,
            )
    return 0
