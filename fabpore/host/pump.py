"""The thin pump: moves bytes between a pyserial port and the protocol state machine.

All decisions live in the protocol; the pump only writes what it returns, reads what arrives
(with the port's read timeout, never a sleep), splits it into lines and passes the time. Its
clock is the port's own (``port.clock``, the emulator's virtual time) when the port has one,
else :func:`time.monotonic`, so timeouts cost no wall time under the emulator.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from fabpore.errors import Cancelled, DisconnectError, InputError, PrinterError
from fabpore.host.job import Job, resume_commands
from fabpore.host.protocol import HostOptions, Protocol, State

#: Read timeout of the port (s): the pump's tick when nothing arrives.
READ_TIMEOUT = 0.05

ProgressHook = Callable[[Protocol, float], None]


@dataclass(frozen=True)
class Summary:
    """What a finished print reports (the ``print-now --json`` object).

    Attributes
    ----------
    lines
        Job lines sent (each once).
    resends
        Resend requests acted upon.
    timeouts
        M105 pokes after a silence.
    seconds
        Printer time from the first job line to the last acknowledgement (the emulator's
        virtual time under the emulator).
    filament_mm
        Net filament pushed by the lines sent (mm).
    port
        The port's URL or device.
    warnings
        What the firmware reported and went on from (``echo:Unknown command``, an ``Error:``
        that was not a resend), the first :data:`~fabpore.host.protocol.MAX_WARNINGS`:
        ``(layer, command being executed, message)``.
    warning_count
        All of them.
    pauses, paused_s
        Times the printer asked to pause (its own Pause button: ``//action:pause``), and the
        time spent paused (within *seconds*).
    user_waits, user_wait_s
        Times the printer waited for its user (an ``M0``/``M1`` of the file, a
        ``--pause-at``), and the time it waited (within *seconds*), from the first sign of each
        wait (its ``busy: paused for user``, every ``M113`` seconds, or its host prompt).
    host_pauses
        Times the user paused the print at print-now's console (``pause``: parked, held).
    """

    lines: int
    resends: int
    timeouts: int
    seconds: float
    filament_mm: float
    port: str
    warnings: tuple[tuple[int | None, str, str], ...] = ()
    warning_count: int = 0
    pauses: int = 0
    paused_s: float = 0.0
    user_waits: int = 0
    user_wait_s: float = 0.0
    host_pauses: int = 0

    def as_json(self) -> dict[str, Any]:
        """The DESIGN.md ``print-now --json`` keys."""
        return {
            "lines": self.lines,
            "resends": self.resends,
            "timeouts": self.timeouts,
            "seconds": round(self.seconds, 6),
            "filament_mm": round(self.filament_mm, 3),
            "port": self.port,
            "pauses": self.pauses,
            "paused_seconds": round(self.paused_s, 6),
            "user_waits": self.user_waits,
            "user_wait_seconds": round(self.user_wait_s, 6),
            "host_pauses": self.host_pauses,
            "warning_count": self.warning_count,
            "warnings": [
                {"layer": layer, "command": command, "message": message}
                for layer, command, message in self.warnings
            ],
        }


def open_port(url: str, *, baud: int | None = None) -> serial.SerialBase:
    """Open a port by URL (``marlinsim://…``, ``loop://``) or device path (``/dev/ttyUSB0``).

    Raises
    ------
    InputError
        For a URL pyserial does not understand or options it refuses, and for options a URL
        handler refuses (its ``SerialException`` caused by an :class:`InputError`, as the
        ``marlinsim://`` handler raises: that error is reported as it is, the option named
        once).
    PrinterError
        When the device cannot be opened (no such device, permission denied, not a serial
        port): the system's reason.
    """
    import fabpore  # noqa: F401  (registers the marlinsim:// handler)

    kwargs: dict[str, Any] = {"timeout": READ_TIMEOUT, "write_timeout": 10.0}
    if baud:
        kwargs["baudrate"] = baud
    try:
        return serial.serial_for_url(url, **kwargs)
    except ValueError as e:
        raise InputError(url, f"cannot open the port: {e}") from e
    except serial.SerialException as e:
        cause = e.__cause__
        if isinstance(cause, InputError):  # the user's options, refused by the URL handler
            raise InputError(cause.where, cause.what) from e
        raise PrinterError(url, f"cannot open the port: {_reason(e)}") from e


def _reason(e: serial.SerialException) -> str:
    """The system's reason a port did not open, without pyserial's repetitions.

    pyserial's ``[Errno 2] could not open port /dev/x: [Errno 2] No such file or directory:
    '/dev/x'`` becomes ``No such file or directory``; other messages are kept.
    """
    if isinstance(e.errno, int) and e.errno > 0:
        return os.strerror(e.errno)
    return str(e)


def pump(port: Any, protocol: Protocol, *, progress: ProgressHook | None = None) -> None:
    """Run *protocol* over *port* until it is done.

    Raises
    ------
    PrinterError
        From the protocol (firmware halt, stuck link, silence).
    serial.SerialException, OSError
        When the port goes away (the caller names the line).
    """
    clock = getattr(port, "clock", time.monotonic)
    buf = b""
    out = protocol.start(clock())
    receive = protocol.receive
    while not protocol.done:
        if out:
            port.write(out)
        waiting = port.in_waiting
        data = port.read(waiting if waiting > 0 else 1)
        now = clock()
        if data:
            buf += data
            if b"\n" in buf or b"\r" in buf:
                lines = buf.replace(b"\r", b"\n").split(b"\n")
                buf = lines.pop()
                for raw in lines:
                    if raw:
                        receive(raw.decode("ascii", "replace"), now)
                        if protocol.done:
                            break
        out = protocol.poll(now) if not protocol.done else b""
        if progress is not None:
            progress(protocol, now)


def _where(protocol: Protocol) -> str:
    """Where the job stands, and the line to resume from: the one after the last acknowledged,
    or, before any line of the job was (a resume failing in its reheat and homing), the line
    this stream started from."""
    s = protocol.stats
    if s.acked < protocol.first_line:
        return (
            f"no line of the job from line {protocol.first_line} was acknowledged; continue "
            f"with --resume-from-line {protocol.first_line}"
        )
    layer = protocol.job.layer_text(s.acked_layer)
    return (
        f"last line acknowledged: {s.acked} ({layer + ', ' if layer else ''}"
        f"z {s.acked_z:.2f} mm); "
        f"continue with --resume-from-line {s.acked + 1}"
    )


def stream(
    job: Job,
    *,
    port: Any = None,
    url: str = "marlinsim://",
    baud: int | None = None,
    options: HostOptions | None = None,
    resume_from: int | None = None,
    progress: ProgressHook | None = None,
) -> Summary:
    """Print *job* on a Marlin printer: handshake, stream, and report.

    Parameters
    ----------
    job
        The commands (from :func:`~fabpore.host.job.open_gcode` or a :class:`Job` over an
        iterator of lines).
    port
        An open pyserial port; when ``None`` one is opened from *url* and *baud* (and closed).
    resume_from
        Continue a job from this line: reheat, home X/Y, restore Z and E, then send line
        *resume_from* onwards with its own number.
    progress
        Called as ``progress(protocol, now)`` after every read.

    Raises
    ------
    PrinterError
        The firmware halted (kill, thermal runaway …), reset, or stopped answering.
    DisconnectError
        The port went away; the message names the last acknowledged line, its layer and z.
    Cancelled
        Ctrl-C / SIGTERM: the safe shutdown has been sent.
    SafetyError, InputError
        A line was refused before it was sent (the safe shutdown has been sent).
    """
    resume = None
    if resume_from is not None:
        if resume_from < 1:
            raise InputError("--resume-from-line", f"must be ≥ 1, not {resume_from}")
        job.skip_to(resume_from)
        resume = resume_commands(job.state, job.limits)
    own = port is None
    if own:
        port = open_port(url, baud=baud)
    name = str(getattr(port, "portstr", None) or getattr(port, "port", None) or url)
    protocol = Protocol(job, options=options, resume=resume, where=name)
    clock = getattr(port, "clock", time.monotonic)
    try:
        try:
            pump(port, protocol, progress=progress)
        except KeyboardInterrupt:
            note = _shutdown(port, protocol, clock, progress)
            raise Cancelled(name, f"print cancelled{note}; {_where(protocol)}") from None
        if protocol.failure is not None:
            raise protocol.failure
        if protocol.state is not State.DONE:
            raise PrinterError(name, f"the print ended in state {protocol.state.value}")
    except (serial.SerialException, OSError) as e:
        if protocol.state in (State.CONNECTING, State.HANDSHAKE):
            raise DisconnectError(name, f"the port went away during the handshake: {e}") from e
        raise DisconnectError(name, f"the port went away: {e}; {_where(protocol)}") from e
    finally:
        if own:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()
    s = protocol.stats
    start = s.started if s.started is not None else (s.finished or 0.0)
    seconds = (s.finished or start) - start
    return Summary(
        lines=s.lines,
        resends=s.resends,
        timeouts=s.timeouts,
        seconds=seconds,
        filament_mm=job.state.filament,
        port=name,
        warnings=tuple(s.warnings),
        warning_count=s.warning_count,
        pauses=s.pauses,
        paused_s=s.paused_s,
        user_waits=s.user_waits,
        user_wait_s=s.user_wait_s,
        host_pauses=getattr(job, "pauses", 0),
    )


def _shutdown(port: Any, protocol: Protocol, clock: Callable[[], float], progress: Any) -> str:
    """After a cancel: send the safe-shutdown sequence; a second Ctrl-C sends M112 at once.

    Returns a note for the message when the shutdown could not complete.
    """
    try:
        protocol.cancel(clock())
        pump(port, protocol, progress=progress)
    except KeyboardInterrupt:
        try:
            port.write(b"M112\n")  # emergency stop, bare, jumping the queue
        except (serial.SerialException, OSError) as e:
            return f" (emergency stop M112 could not be sent: {e})"
        return " (emergency stop M112 sent)"
    except PrinterError as e:
        return f" (the safe shutdown did not complete: {e.what})"
    except (serial.SerialException, OSError) as e:
        return f" (the port went away during the safe shutdown: {e})"
    return " (heaters off, head parked, motors off)"
