"""Options shared by several commands."""

from __future__ import annotations

import argparse

from fabpore.argtypes import nonneg_int


def add_design_arguments(p: argparse.ArgumentParser) -> None:
    """DESIGN plus the common ``--realization``, ``--seed`` and ``-q`` options."""
    p.add_argument("design", metavar="DESIGN", help="a design .toml file or a built-in name")
    p.add_argument(
        "--realization",
        "-t",
        type=nonneg_int,
        default=None,
        metavar="T",
        help="the paper's time t: selects the random stream (overrides the design)",
    )
    p.add_argument("--seed", type=nonneg_int, default=None, metavar="S", help="override the seed")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")

