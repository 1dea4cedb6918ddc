"""Progress of a print: one rewritten line on a terminal, plain periodic lines in a log.

A reporter is a callable ``reporter(protocol, now)`` that the pump calls after every read; it
decides for itself when to write (wall-clock throttling, so a fast emulator print does not flood
the terminal). Times shown are the printer's (``now`` is the port's clock).
"""

from __future__ import annotations

import time
from typing import TextIO

from fabpore.host.protocol import Protocol


def hms(seconds: float) -> str:
    """``3725.0`` → ``"1:02:05"``."""
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _temp(label: str, t: tuple[float, float | None] | None) -> str:
    if t is None:
        return ""
    cur, target = t
    return f"{label} {cur:.0f}/{target:.0f}°C" if target is not None else f"{label} {cur:.0f}°C"


def status_line(protocol: Protocol, now: float) -> str:
    """One line: percent, layer k/N, lines, elapsed and ETA, temperatures, resends."""
    job, s = protocol.job, protocol.stats
    parts = []
    fraction = job.fraction
    if fraction is not None:
        parts.append(f"{100 * fraction:5.1f}%")
    layer = s.acked_layer
    parts.append(f"layer {layer}/{job.layers}" if job.layers else f"layer {layer}")
    parts.append(f"line {s.acked}")
    if s.started is not None:
        elapsed = now - s.started
        eta = ""
        left = job.remaining(s.acked)  # the file's own estimate, where it has one
        if left is not None and fraction != 1.0:
            eta = f", ETA {hms(left)}"
        elif fraction and 0.01 < fraction < 1.0:
            eta = f", ETA {hms(elapsed * (1 - fraction) / fraction)}"
        parts.append(f"{hms(elapsed)} elapsed{eta}")
    else:
        parts.append(protocol.state.value)
    if protocol.paused:
        parts.append("paused on the printer")
    job = getattr(protocol, "job", None)
    if getattr(job, "pausing", False):
        parked = job.holding
        parts.append(
            "paused by you, parked: type 'resume'" if parked else "pausing: the head will park"
        )
    waiting = getattr(protocol, "waiting_for_user", None)
    if waiting is not None:
        # the prompt (HOST_PROMPT_SUPPORT), and what the job last put on the display (M117)
        said = "; ".join(t for t in (waiting, s.display) if t)
        what = f" ({said})" if said else ""
        parts.append(f"the printer waits for you{what}: press its button or type 'continue'")
    temps = " ".join(t for t in (_temp("hotend", s.hotend), _temp("bed", s.bed)) if t)
    if temps:
        parts.append(temps)
    if s.resends or s.timeouts:
        parts.append(f"{s.resends} resends, {s.timeouts} timeouts")
    return "  ".join(parts)


class Reporter:
    """Writes progress to *stream*: a rewritten line on a TTY, else a line every 10 % or minute.

    Parameters
    ----------
    stream
        Usually ``sys.stderr``.
    tty
        Rewrite one line (``\\r``) at most every *interval* s; else plain lines.
    interval
        Seconds (wall clock) between TTY updates.
    plain_every
        Seconds (wall clock) between plain lines at the latest.
    """

    def __init__(
        self, stream: TextIO, *, tty: bool, interval: float = 0.25, plain_every: float = 60.0
    ) -> None:
        self.stream = stream
        self.tty = tty
        self.interval = interval
        self.plain_every = plain_every
        self._next_wall = 0.0
        self._last_decile = -1
        self._shown = False

    def __call__(self, protocol: Protocol, now: float) -> None:
        wall = time.monotonic()
        if self.tty:
            if wall < self._next_wall:
                return
            self._next_wall = wall + self.interval
            self.stream.write("\r\x1b[K" + status_line(protocol, now))
            self.stream.flush()
            self._shown = True
            return
        fraction = protocol.job.fraction
        decile = int(10 * fraction) if fraction is not None else -1
        if decile > self._last_decile or wall >= self._next_wall:
            if protocol.stats.started is None:
                return
            self._last_decile = max(decile, self._last_decile)
            self._next_wall = wall + self.plain_every
            self.stream.write("print-now: " + status_line(protocol, now) + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the rewritten line (TTY)."""
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
