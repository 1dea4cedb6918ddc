"""Commands typed at the terminal while a print runs: cancel an object as OctoPrint's button does.

``print-now`` reads its standard input when it is a terminal: ``cancel NAME`` (or
``c NAME``) stops sending that object's moves from the next line on
(:meth:`fabpore.host.job.Job.request_cancel`: the lines already in the send-ahead window
still print), ``objects`` lists the job's objects and which are cancelled, ``pause`` parks
the head once the lines already sent have printed and holds the rest
(:meth:`fabpore.host.job.Job.request_pause`), ``resume`` (or ``continue``) brings it back and
goes on, or answers a printer that waits for its user (an ``M0``: a bare ``M108``, which
Marlin's emergency parser takes), ``help`` says so.
The reader is a daemon thread on the raw file descriptor (no lock of Python's ``sys.stdin``
held at exit), and every reply starts on a clean line under the progress line.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Sequence
from typing import Any, TextIO

from fabpore.labels import answers

__all__ = ["Console"]

HELP = "commands: cancel NAME (or c NAME), objects, pause, resume, continue, help"


class Console:
    """Reads commands from file descriptor *fd* and acts on *job*.

    Parameters
    ----------
    job : fabpore.host.job.Job
    objects : sequence of str
        The job's objects (their labels) as known before it starts; the ones the job has
        seen so far are added.
    stream
        Where replies go (the progress line's stream).
    tty
        Whether *stream* shows a rewritten progress line (replies clear it first).
    """

    def __init__(
        self, job: Any, objects: Sequence[str], *, stream: TextIO, tty: bool, fd: int = 0
    ) -> None:
        self.job = job
        self.objects = list(objects)
        self.stream = stream
        self.tty = tty
        self.fd = fd
        #: the print's protocol, once it runs (set by the progress hook): for ``continue``
        self.protocol: Any = None

    def known(self) -> list[str]:
        """The job's objects: those known up front, then those its labels named since."""
        return list(dict.fromkeys([*self.objects, *self.job.objects]))

    def handle(self, line: str) -> str | None:
        """The reply to one typed *line* (None for a blank one), having acted on it."""
        words = line.strip().split(None, 1)
        if not words:
            return None
        verb = words[0].lower()
        if verb in ("cancel", "c"):
            if len(words) < 2:
                return "cancel what? " + self._listing()
            name = words[1].strip()
            if not any(answers(label, {name}) for label in self.known()):
                return f"no object {name}; " + self._listing()
            if name in self.job.cancel:
                return f"{name} is cancelled already"
            self.job.request_cancel(name)
            return f"cancelling {name}: its moves are not sent from the next line on"
        if verb in ("objects", "list", "ls"):
            return self._listing()
        if verb in ("pause", "p"):
            if self.protocol is None:
                return "the print has not started"
            if self.job.pause_wanted:
                return "paused already: 'resume' goes on"
            if self.job.exhausted:
                return "every line has been sent: nothing left to pause"
            if not self.job.homed:
                return "the printer has not homed yet (no G28 sent): nothing to park from"
            self.job.request_pause()
            return (
                "pausing: once the lines already sent have printed, the head retracts, lifts "
                "and parks; 'resume' brings it back and goes on"
            )
        if verb in ("continue", "resume", "go"):
            protocol = self.protocol
            if protocol is None:
                return "the print has not started"
            if self.job.pause_wanted:
                self.job.request_resume()
                return "resuming: the head goes back, primes and the print goes on"
            protocol.press_continue()
            waiting = getattr(protocol, "waiting_for_user", None)
            note = "" if waiting is not None else " (the printer was not waiting for you)"
            return "sent M108: the printer goes on once it takes it" + note
        if verb in ("help", "?", "h"):
            return HELP
        return f"unknown command {verb!r}; {HELP}"

    def _listing(self) -> str:
        known = self.known()
        if not known:
            return "the job labels no objects (so far)"
        cancelled = set(self.job.cancel)  # a copy: the print's thread adds to it
        shown = [f"{n} (cancelled)" if answers(n, cancelled) else n for n in known]
        return "objects: " + ", ".join(shown)

    def say(self, text: str) -> None:
        """Write *text* on a line of its own (clearing a progress line first)."""
        self.stream.write(("\r\x1b[K" if self.tty else "") + f"print-now: {text}\n")
        self.stream.flush()

    def start(self) -> threading.Thread:
        """Read and answer lines on a daemon thread until end of input."""
        t = threading.Thread(target=self._run, name="fabpore-console", daemon=True)
        t.start()
        return t

    def _run(self) -> None:
        buf = b""
        while True:
            try:
                data = os.read(self.fd, 1024)
            except OSError:
                return
            if not data:
                return
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                reply = self.handle(raw.decode("utf-8", "replace"))
                if reply is not None:
                    self.say(reply)


def stdin_is_terminal() -> bool:
    """Whether standard input is a terminal (where a person may type)."""
    try:
        return sys.stdin is not None and os.isatty(sys.stdin.fileno())
    except (OSError, ValueError):
        return False
