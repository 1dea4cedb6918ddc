"""``fabpore list``: the built-in designs, printers and materials."""

from __future__ import annotations

import argparse
import tomllib

from fabpore import resources


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", help="built-in designs, printers, materials")
    p.set_defaults(handler=run)


def _summary(kind: str, name: str) -> str:
    path = resources.profiles_root() / kind / f"{name}.toml"
    first = ""
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            first = line.lstrip("# ").strip()
            break
    if not first:
        with path.open("rb") as f:
            first = str(tomllib.load(f).get("description", ""))
    return first


def run(args: argparse.Namespace) -> int:
    for kind in resources.KINDS:
        names = resources.builtin_names(kind)
        print(f"{kind}:")
        for name in names:
            print(f"  {name:<18} {_summary(kind, name)}")
    return 0
