"""``fabpore emulate --pty``: a virtual Marlin printer on a pseudo-terminal."""

from __future__ import annotations

import argparse

from fabpore.emulator.options import OPTIONS, EmulatorOptions

_EPILOG = """\
The first line on stdout is "PTY <path>"; connect any host program to that path. The printer
resets each time a client opens it and prints "start" --boot seconds later (default 0.5 on a
pty). Stop with Ctrl-C or SIGTERM; the report (JSON) is then printed on stdout.

faults (--fault, repeatable or comma-separated; L counts executed commands):
  kill@L        "Error:Printer halted. kill() called!" instead of command L, then silence
  thermal@L     "Error:Thermal Runaway, system stopped! Heater_ID: 0", then the kill line
  disconnect@L  the printer goes away (the pty stops answering)
  stall@L:S     no answer and no reading for S seconds before command L
random faults, each from its own stream seeded by --seed:
  --noise-in P (a received line corrupted), --noise-out P (a reply garbled), --drop-ok P,
  --spurious-resend P (a good line refused as a checksum mismatch),
  --busy P with --busy-time S (a command's ok S seconds late, "echo:busy: processing" every 2 s)
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "emulate",
        help="virtual Marlin on a pseudo-terminal",
        description="Serve a virtual Marlin 2.1 printer (the marlinsim:// emulator) on a pty.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal (required)")
    default = EmulatorOptions()
    for name, (kind, text) in OPTIONS.items():
        flag = "--" + name.replace("_", "-")
        d = getattr(default, name)
        shown = "none" if name in ("fault", "log") else (int(d) if isinstance(d, bool) else d)
        if name == "clock":
            shown = "real (a pty always runs on the real clock)"
        if name == "boot":
            shown = "0.5 on a pty"
        kwargs: dict = {"dest": "opt_" + name, "metavar": kind.split(">")[0].upper()}
        if name == "fault":
            kwargs["action"] = "append"
            kwargs["metavar"] = "SPEC"
        p.add_argument(flag, help=f"{text} (default: {shown})", **kwargs)
    p.set_defaults(handler=run)


def options_from_args(args: argparse.Namespace) -> EmulatorOptions:
    """The emulator options given as flags (checked exactly as URL options are)."""
    from fabpore.emulator.options import from_pairs
    from fabpore.errors import InputError

    pairs: list[tuple[str, str]] = []
    for name in OPTIONS:
        value = getattr(args, "opt_" + name)
        if value is None:
            continue
        for v in value if isinstance(value, list) else [value]:
            pairs.append((name, v))
    try:
        options = from_pairs(pairs)
    except InputError as e:
        raise InputError("emulate", str(e)) from e
    if options.clock == "virtual" and args.opt_clock is not None:
        raise InputError(
            "emulate", "--clock virtual is not possible on a pty (it runs in real time)"
        )
    if args.opt_boot is None:
        from dataclasses import replace

        options = replace(options, boot=0.5)
    return options


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from fabpore.errors import InputError

    if not args.pty:
        raise InputError("emulate", "--pty is required (the pty is the only transport)")
    options = options_from_args(args)
    from fabpore.emulator.pty import PtyServer

    server = PtyServer(options)
    try:
        sys.stdout.write(f"PTY {server.path}\n")
        sys.stdout.flush()
        server.serve()
    finally:
        server.close()
    sys.stdout.write(json.dumps(server.report(), sort_keys=True) + "\n")
    sys.stdout.flush()
    return 0
