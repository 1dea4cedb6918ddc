"""``fabpore print-now DESIGN|FILE.gcode``: slice and stream to a Marlin printer."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from fabpore.argtypes import nonneg_int
from fabpore.commands.common import add_executor_arguments, slab_executor
from fabpore.constants import HOST_RX_BUFFER, HOST_TIMEOUT

#: ``--timeout`` at most this many seconds (a day: a heat-up never takes longer).
TIMEOUT_MAX = 86_400.0
#: ``--rx-buffer`` at most this many bytes (Marlin's RX_BUFFER_SIZE is at most 32 KiB).
RX_BUFFER_MAX = 32_768
_GCODE_SUFFIXES = (".gcode", ".gco", ".g", ".nc")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "print-now",
        help="stream a design or a G-code file to a printer (default port: marlinsim://)",
        description=(
            "Stream to a Marlin printer over serial: a design is sliced as it prints, a .gcode "
            "file is streamed from disk. Lines are numbered and checksummed, several are kept "
            "in flight, resends, lost replies and firmware faults are handled."
        ),
    )
    p.add_argument(
        "design",
        metavar="DESIGN|FILE.gcode",
        help="a design (.toml or built-in name) or a G-code file",
    )
    p.add_argument(
        "--port",
        default="marlinsim://",
        metavar="URL|DEVICE",
        help="serial device or pyserial URL (default: the built-in emulator, marlinsim://)",
    )
    p.add_argument(
        "--baud",
        type=int,
        default=None,
        metavar="N",
        help="link speed (default: the printer profile's)",
    )
    p.add_argument(
        "--realization",
        "-t",
        type=nonneg_int,
        default=None,
        metavar="T",
        help="the paper's time t (overrides the design)",
    )
    p.add_argument(
        "--seed", type=nonneg_int, default=None, metavar="S", help="override the design's seed"
    )
    p.add_argument(
        "--part",
        type=int,
        default=None,
        metavar="K",
        help="print only part K (1-based) of a multi-part design",
    )
    p.add_argument(
        "--resume-from-line",
        type=int,
        default=None,
        metavar="N",
        help="continue a job from line N: reheat, home X/Y, restore Z and E",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=HOST_TIMEOUT,
        metavar="S",
        help=f"give up after S seconds without an answer (default {HOST_TIMEOUT:g})",
    )
    p.add_argument(
        "--rx-buffer",
        type=int,
        default=HOST_RX_BUFFER,
        metavar="BYTES",
        help=f"the firmware's serial receive buffer (default {HOST_RX_BUFFER})",
    )
    p.add_argument(
        "--window",
        type=int,
        default=None,
        metavar="N",
        help="at most N lines in flight (1 = ping-pong; default: as the buffers allow)",
    )
    p.add_argument(
        "--cancel-object",
        action="append",
        default=[],
        metavar="NAME",
        help="do not print this object of a batch (repeatable): its moves are not sent, as "
        "OctoPrint's Cancel Objects does; a --realizations batch names its objects "
        "DESIGN-rT or PART-rT; files labelled by PrusaSlicer, CuraEngine (;MESH:) or with "
        "M486 S<index> work too. While printing from a terminal, type 'cancel NAME'",
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress and no summary (what the printer reported and went on from, such as "
        "an unknown command, is still shown)",
    )
    from fabpore.pipeline import add_slicing_arguments

    add_slicing_arguments(p)
    add_executor_arguments(p)
    p.set_defaults(handler=run)


def _gcode_job(args: argparse.Namespace):
    """The job of a G-code file, every line of it checked against the printer first
    (:class:`~fabpore.safety.CommandChecker`), then again as it is sent."""
    from fabpore.host.job import Limits, open_gcode
    from fabpore.profiles import load_printer
    from fabpore.safety import CommandChecker

    printer = load_printer(args.printer or "generic-marlin")
    limits = Limits.from_printer(printer)
    # a 500k-line file takes seconds: say so on a terminal (a log or a pipe gets the verdict:
    # nothing, or the one error line)
    if not args.quiet and sys.stderr.isatty():
        print(f"print-now: checking {args.design} against {printer.name}", file=sys.stderr)
    objects = _prescan(args.design, printer, limits)
    check_cancelled(args.cancel_object, objects, args.design)
    job = open_gcode(
        args.design, check=CommandChecker(limits).check, limits=limits, cancel=args.cancel_object
    )
    return job, printer, objects


def check_cancelled(names: list[str], objects: Any, where: str) -> None:
    """Refuse ``--cancel-object`` names the job has no object of (*objects*: its labels, in
    order), before the port is opened.

    Raises
    ------
    InputError
        Exit code 2, listing the job's objects.
    """
    from fabpore.errors import InputError
    from fabpore.labels import answers

    if not names:
        return
    for name in names:
        if any(answers(label, {name}) for label in objects):
            continue
        if not objects:
            raise InputError(
                f"--cancel-object {name}",
                f"{where} labels no objects (fabpore gcode --realizations A:B labels each "
                "realization; so do PrusaSlicer's label objects, CuraEngine and M486)",
            )
        shown = list(objects)[:12]
        more = f", … ({len(objects)} in all)" if len(objects) > len(shown) else ""
        raise InputError(
            f"--cancel-object {name}",
            f"{where} has no object of that name (its objects: {', '.join(shown)}{more})",
        )


def _prescan(path: str, printer: Any, limits: Any) -> list[str]:
    """Check every line of the file *path* against *printer* before the port is opened: a move
    outside the build volume (arcs included, in the printer's coordinates whatever G92
    shifted) or a heater target over the limits is refused (exit 2) before the printer has
    heated or moved, not hours into the print. The error says which printer the file's header
    was written for when it is another one. Returns the file's objects (their labels)."""
    from fabpore.errors import SafetyError
    from fabpore.host.job import open_gcode
    from fabpore.safety import CommandChecker

    scan = open_gcode(path, check=CommandChecker(limits).check, limits=limits)
    try:
        while scan.next_command() is not None:
            pass
        return list(scan.objects)
    except SafetyError as e:
        made_for = _header_printer(path)
        if made_for and made_for != printer.name:
            raise SafetyError(
                e.where,
                f"{e.what} (the file was written for printer {made_for}: give --printer "
                f"{made_for} if that is the printer attached)",
            ) from e
        raise


def _header_printer(path: str) -> str | None:
    """The ``; printer = NAME`` of a fabpore G-code file's header, if it has one."""
    from fabpore.gcodeio import read_header

    try:
        return read_header(path).get("printer") or None
    except OSError:
        return None


def _design_job(args: argparse.Namespace):
    from fabpore.design import load_design
    from fabpore.errors import InputError
    from fabpore.host.job import Job, Limits
    from fabpore.pipeline import gcode_jobs, slice_options_from_args
    from fabpore.safety import CommandChecker

    design = load_design(args.design)
    with slab_executor(args) as ex:
        jobs = gcode_jobs(
            design,
            slice_options_from_args(args),
            realization=args.realization,
            seed=args.seed,
            executor=ex,
        )
    if args.part is not None:
        if not 1 <= args.part <= len(jobs):
            raise InputError("--part", f"the design has {len(jobs)} part(s), not {args.part}")
        jobs = [jobs[args.part - 1]]
    elif len(jobs) > 1:
        raise InputError(
            str(args.design),
            f"the design has {len(jobs)} parts: print them together with --nested, "
            "or one at a time with --part K",
        )
    g = jobs[0]
    objects = [o[0] for o in g.gcode_settings.objects] if len(g.gcode_settings.objects) > 1 else []
    check_cancelled(args.cancel_object, objects, g.name)
    limits = Limits.from_printer(g.printer)
    job = Job(
        g.lines,
        check=CommandChecker(limits).check,
        limits=limits,
        name=g.name,
        layers=g.layers,
        cancel=args.cancel_object,
    )
    return job, g.printer, objects


def run(args: argparse.Namespace) -> int:
    from fabpore.errors import InputError
    from fabpore.host import HostOptions, stream
    from fabpore.host.console import Console, stdin_is_terminal
    from fabpore.host.progress import Reporter, hms

    if not (0 < args.timeout <= TIMEOUT_MAX):  # NaN too
        raise InputError(
            "--timeout", f"must be > 0 and at most {TIMEOUT_MAX:g} seconds, not {args.timeout:g}"
        )
    if not 32 <= args.rx_buffer <= RX_BUFFER_MAX:
        raise InputError("--rx-buffer", f"must be 32..{RX_BUFFER_MAX} bytes, not {args.rx_buffer}")
    if args.window is not None and args.window < 1:
        raise InputError("--window", f"must be ≥ 1, not {args.window}")
    if str(args.design).lower().endswith(_GCODE_SUFFIXES):
        job, printer, objects = _gcode_job(args)
    else:
        job, printer, objects = _design_job(args)
    baud = args.baud
    if baud is None and not str(args.port).startswith("marlinsim:"):
        baud = printer.baud  # a real port: the profile's speed; the emulator takes its URL's
    options = HostOptions(timeout=args.timeout, rx_buffer=args.rx_buffer, window=args.window)
    reporter = None
    if not args.quiet:
        reporter = Reporter(sys.stderr, tty=sys.stderr.isatty())
    progress = reporter
    if stdin_is_terminal():  # someone at the terminal may type "cancel NAME" meanwhile
        console = Console(job, objects, stream=sys.stderr, tty=sys.stderr.isatty())
        if objects and not args.quiet:
            console.say(f"type 'cancel NAME' to stop printing an object ({len(objects)} in all)")
        console.start()

        def progress(protocol: Any, now: float) -> None:
            console.protocol = protocol
            if reporter is not None:
                reporter(protocol, now)

    try:
        summary = stream(
            job,
            url=args.port,
            baud=baud,
            options=options,
            resume_from=args.resume_from_line,
            progress=progress,
        )
    finally:
        if reporter is not None:
            reporter.close()
    if args.json:
        doc = summary.as_json()
        doc["cancelled_objects"] = sorted(job.cancel)
        doc["skipped_lines"] = job.skipped
        print(json.dumps(doc))
    _report_warnings(job.name, summary)
    if not args.quiet:
        print(
            f"printed {job.name}: {summary.lines} lines in {hms(summary.seconds)} "
            f"(printer time), {summary.resends} resends, {summary.timeouts} timeouts, "
            f"{summary.filament_mm / 1000:.2f} m filament, on {summary.port}"
            + (
                f"; paused {summary.pauses}× on the printer for {hms(summary.paused_s)}"
                if summary.pauses
                else ""
            )
            + (
                f"; waited {summary.user_waits}× for you ({hms(summary.user_wait_s)})"
                if summary.user_waits
                else ""
            )
            + (f"; paused {summary.host_pauses}× by you" if summary.host_pauses else "")
            + (
                f"; cancelled {', '.join(sorted(job.cancel))} ({job.skipped} moves not sent)"
                if job.cancel
                else ""
            ),
            file=sys.stderr,
        )
    return 0


#: Kinds of printer message print-now lists after a print (the rest are counted; --json
#: has the first 50 messages).
WARNINGS_SHOWN = 5


def _warning_kind(command: str, message: str) -> str:
    """Messages of one kind are listed once: an unknown command by its code (every ``M73``),
    anything else by its text."""
    if "Unknown command" in message and command:
        return "unknown " + command.split(maxsplit=1)[0]
    return message


def _report_warnings(name: str, summary: Any) -> None:
    """What the firmware reported and went on from, on stderr: a command it does not know
    runs as nothing, a refused one (bad arc parameters) leaves the head where it was. Each
    kind once, at its first line, with how often and to which layer it recurred."""
    n = summary.warning_count
    if not n:
        return
    print(
        f"fabpore: warning: {name}: the printer reported {n} "
        f"message{'s' if n != 1 else ''} while printing:",
        file=sys.stderr,
    )
    kinds: dict[str, list[Any]] = {}  # kind → [first (layer, command, message), count, last layer]
    for w in summary.warnings:
        k = kinds.setdefault(_warning_kind(w[1], w[2]), [w, 0, w[0]])
        k[1] += 1
        k[2] = w[0]
    for (layer, command, message), count, last in list(kinds.values())[:WARNINGS_SHOWN]:
        at = [f"layer {layer}"] if layer is not None else []
        if command:
            at.append(command)
        more = ""
        if count > 1:
            more = f" ({count} times" + (f", to layer {last})" if last != layer else ")")
        print(f"  {', '.join(at) or 'the printer'}: {message}{more}", file=sys.stderr)
    listed = sum(c for _, c, _ in list(kinds.values())[:WARNINGS_SHOWN])
    if n > listed:
        print(f"  … and {n - listed} more (--json lists the first 50)", file=sys.stderr)
