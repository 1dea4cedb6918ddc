"""The command-line tool: ``fabpore <command> …``.

Thin by design: each command lives in :mod:`fabpore.commands` as a module with
``register(subparsers)``, which adds its parser and sets ``handler``; the handler parses
its arguments into a call of one library function and returns an exit code. This is the
only place that turns a :class:`~fabpore.errors.FabporeError` into a message and an exit
code.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from fabpore._version import __version__
from fabpore.errors import FabporeError

#: Command modules under :mod:`fabpore.commands`, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "list",
    "cloud",
    "model",
    "info",
    "gcode",
    "preview",
    "sweep",
    "print-now",
    "emulate",
    "ports",
)


#: The environment variable :func:`main` sets to 1 (unless set) before numpy is imported.
BLAS_THREADS_VAR = "OPENBLAS_NUM_THREADS"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"fabpore: error: {self.prog}: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Build the full argument parser with every command registered."""
    parser = _Parser(
        prog="fabpore",
        description="Design porous structures from stochastic layered point clouds and print them.",
    )
    parser.add_argument("--version", action="version", version=f"fabpore {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"fabpore.commands.{name.replace('-', '_')}")
        module.register(sub)
    return parser


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run() -> NoReturn:
    """The ``fabpore`` console script (and ``python -m fabpore``): :func:`main`, then exit.

    When a command has done its work (files closed, worker pools joined), CPython's own exit
    would still free every object and tear down every imported module one by one: 0.1 s after
    ``fabpore gcode`` of the 50k design, 0.27 s after ``fabpore model`` (scipy, trimesh),
    for nothing. :func:`exit_now` ends the process without it. Usage errors, ``--help`` and
    ``--version`` (argparse's ``SystemExit``) and ``--debug`` tracebacks exit as ever.
    """
    exit_now(main())


def exit_now(code: int) -> NoReturn:
    """End the process with *code*, past the interpreter's teardown, nothing left unwritten.

    Python's standard streams are flushed, the :mod:`atexit` handlers run (logging,
    multiprocessing's finalizers, temporary directories), C's stdio buffers are flushed
    (``fflush(NULL)``: a library's ``printf`` into a pipe), then ``os._exit``. Where a
    non-daemon thread is still alive, or C's library cannot be loaded (not POSIX), the exit is
    the ordinary ``sys.exit``, which waits for such threads.
    """
    import atexit
    import threading

    run_exitfuncs = getattr(atexit, "_run_exitfuncs", None)  # CPython's; not on every Python
    try:
        import ctypes

        fflush = ctypes.CDLL(None).fflush
    except (OSError, AttributeError, ImportError, TypeError):  # TypeError: CDLL(None), Windows
        fflush = None
    main_thread = threading.main_thread()
    working = any(t is not main_thread and not t.daemon for t in threading.enumerate())
    if fflush is None or run_exitfuncs is None or working:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``) or stream: the work is done
            code = code or 1
    run_exitfuncs()
    fflush(None)
    os._exit(code)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the tool; returns the exit code (0 ok, 1 work failed, 2 bad input, 130 cancelled)."""
    # Before numpy loads OpenBLAS (the command modules import it): fabpore's linear algebra is
    # small (3 × 3 systems, one SVD of a 20,000 × 3 sample before HXT), and OpenBLAS's worker
    # threads then spin for ≈ 0.1 s after each call, on the core that HXT's warm-up imports
    # and the planning workers need (0.13 s of CPU and ≈ 40 ms before the workers fork at
    # 50k). A user's own setting stays.
    os.environ.setdefault(BLAS_THREADS_VAR, "1")
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    debug = args.debug
    if args.command is None:
        parser.print_help()
        return 2
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm)
    try:
        return int(args.handler(args) or 0)
    except FabporeError as e:
        if debug:
            raise
        sys.stderr.write(f"fabpore: error: {e}\n")
        return e.exit_code
    except KeyboardInterrupt:
        if debug:
            raise
        sys.stderr.write("fabpore: cancelled\n")
        return 130
    except BrokenPipeError:
        return 1
    except OSError as e:  # the system failed the work (a full disk under stdout, say)
        if debug:
            raise
        where = e.filename if e.filename is not None else "output"
        sys.stderr.write(f"fabpore: error: {where}: {e.strerror or e}\n")
        return 1
    except MemoryError:  # the work failed; a traceback would say no more
        if debug:
            raise
        msg = "out of memory: the design is too large for this machine"
        sys.stderr.write(f"fabpore: error: {msg}\n")
        return 1
