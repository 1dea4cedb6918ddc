"""``fabpore info DESIGN [--json] [--detailed]``: metrics of the solid(s)."""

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
        "percentiles, share of walls thinner than the line width",
    )
    p.add_argument(
        "--line-width",
        type=float,
        default=None,
        metavar="MM",
        help="line width for the thin-wall share (default: the design's, else its printer's)",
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
    from fabpore.model import design_info

    if args.line_width is not None and not args.line_width > 0:
        raise InputError("--line-width", f"must be > 0, got {args.line_width}")
    design = load_design(args.design)
    with slab_executor(args) as ex:
        doc = design_info(
            design,
            realization=args.realization,
            seed=args.seed,
            detailed=args.detailed,
            line_width=args.line_width,
            executor=ex,
        )
    if args.json:
        print(json.dumps(doc))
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
    return 0
