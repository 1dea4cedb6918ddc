"""``fabpore ports``: the serial ports found on this machine (pyserial's ``list_ports``)."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ports", help="serial ports found on this machine")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    if not ports:
        print(
            "no serial ports found (the emulator is always there: --port marlinsim://)",
            file=sys.stderr,
        )
        return 0
    for p in ports:
        print(f"{p.device}\t{p.description or '-'}\t{p.hwid or '-'}")
    return 0
