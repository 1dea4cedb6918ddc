"""``fabpore model DESIGN -o FILE``: write the solid's boundary mesh (one file per part)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fabpore.argtypes import adhesion_mm
from fabpore.commands.common import add_design_arguments, add_executor_arguments, slab_executor


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "model", help="solid: .stl .3mf .ply .obj (watertight, manifold; one file per part)"
    )
    add_design_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="output mesh file")
    p.add_argument(
        "--realizations",
        metavar="A:B",
        help="realizations A..B-1 (or 0..N-1 for N) side by side in one mesh, on a grid: a "
        "batch of specimens for any slicer (a cascade's parts in place in each cell)",
    )
    p.add_argument(
        "--spacing",
        type=adhesion_mm,
        metavar="MM",
        help="the gap between the realizations of --realizations (default 5)",
    )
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
    if args.realizations is not None:
        solids = [_batch(args, design)]
    else:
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


def _batch(args: argparse.Namespace, design: Any) -> Any:
    """One solid of every realization of ``--realizations`` side by side on the squarest grid
    (:func:`fabpore.pipeline.arrange`; each realization's parts in place in a cell), the grid
    centred where the first realization stands."""
    import numpy as np

    from fabpore.pipeline import BATCH_SPACING, arrange, realization_batch
    from fabpore.solid import Solid

    with slab_executor(args) as ex:
        name, units, _ = realization_batch(
            design,
            args.realizations,
            realization=args.realization,
            seed=args.seed,
            executor=ex,
            together=True,
        )
    gap = BATCH_SPACING if args.spacing is None else args.spacing
    placed = arrange(units, None, gap, where=f"--realizations {args.realizations}")
    lo = np.min([np.asarray(s.points).min(axis=0) for s in units[0]], axis=0)
    hi = np.max([np.asarray(s.points).max(axis=0) for s in units[0]], axis=0)
    shift = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    points, tets, flat, at = [], [], [], 0
    for s in placed:
        points.append(np.asarray(s.points, dtype=np.float64) + shift)
        tets.append(np.asarray(s.tets) + at)
        flat.append(np.asarray(s.flat) + at)
        at += len(s.points)
    first = placed[0]
    return Solid(
        points=np.concatenate(points),
        tets=np.concatenate(tets),
        kind=first.kind,
        alpha=first.alpha,
        name=name,
        flat=np.concatenate(flat).reshape(-1, 4),
    )
