"""``fabpore cloud DESIGN -o FILE``: write the layered point cloud."""

from __future__ import annotations

import argparse
import sys

from fabpore.commands.common import add_design_arguments


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cloud", help="point cloud: .csv .xyz .ply .npy (one file per part)")
    add_design_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="output file")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from fabpore.cloudio import check_format, encode
    from fabpore.design import load_design
    from fabpore.fileio import atomic_write, part_paths

    suffix = check_format(args.output)
    design = load_design(args.design)
    parts = design.parts(realization=args.realization, seed=args.seed)
    paths = part_paths(args.output, len(parts))
    blobs = [encode(p.cloud.points, suffix) for p in parts]  # everything made before writing
    for path, blob, part in zip(paths, blobs, parts, strict=True):
        with atomic_write(path, "wb") as f:
            f.write(blob)
        if not args.quiet:
            print(
                f"{path}: {len(part.cloud)} points, {part.cloud.n_layers} layers ({part.name})",
                file=sys.stderr,
            )
    return 0
