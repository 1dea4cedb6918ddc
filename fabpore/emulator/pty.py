"""Serve the emulated printer on a pseudo-terminal, for host programs that open a device path.

One thread, one ``poll`` loop, real clock. Each time a client opens the pty the printer
"resets" as an AVR board does when DTR toggles: a fresh firmware that prints ``start``
``boot`` seconds later (bytes arriving before then are lost). While no client has the pty
open, the loop checks for one every :data:`IDLE_POLL` seconds (Linux reports POLLHUP on the
master until the slave is opened, so there is nothing to block on).
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from fabpore.emulator.link import Session
from fabpore.emulator.options import EmulatorOptions

#: Seconds between checks for a client while none is connected.
IDLE_POLL = 0.05
#: Longest single wait of the loop while a client is connected (seconds).
MAX_WAIT = 0.5


class PtyServer:
    """A :class:`~fabpore.emulator.link.Session` served on a pty (see the module docstring).

    Parameters
    ----------
    options : EmulatorOptions
        Emulator options (``clock`` is ignored: a pty runs on the real clock).
    """

    def __init__(self, options: EmulatorOptions) -> None:
        self.options = replace(options, clock="real")
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)  # so that POLLHUP tells whether a client has the pty open
        os.set_blocking(self.master, False)
        self.session: Session | None = None
        self._t0 = 0.0
        self.connections = 0
        self._executed: list[str] = []
        self._lines = 0
        self._out = bytearray()

    def _clock(self) -> float:
        return time.monotonic() - self._t0

    def _connect(self) -> None:
        self._retire()
        self.connections += 1
        self._t0 = time.monotonic()
        self.session = Session(self.options, start=0.0)
        self._out.clear()

    def _retire(self) -> None:
        if self.session is not None:
            fw = self.session.firmware
            self._executed.extend(fw.exec_texts)
            self._lines += fw.lines_executed
            fw.exec_texts.clear()

    def serve(self, stop: Callable[[], bool] | None = None) -> None:
        """Run until *stop* returns True or a KeyboardInterrupt (SIGINT/SIGTERM) arrives."""
        poller = select.poll()
        poller.register(self.master, select.POLLIN)
        connected = False
        try:
            while stop is None or not stop():
                s = self.session
                wait = IDLE_POLL
                if connected and s is not None:
                    t = self._clock()
                    s.advance(t)
                    if s.rx:
                        self._out += s.take(len(s.rx))
                    if self._out:
                        try:
                            n = os.write(self.master, self._out)
                            del self._out[:n]
                        except BlockingIOError:
                            pass
                        except OSError as e:
                            if e.errno != errno.EIO:
                                raise
                    if s.disconnected(t):  # fault=disconnect@L: the device goes away
                        self._unplug(stop)
                        return
                    wait = min(max(s.next_wakeup() - t, 0.0), MAX_WAIT)
                    if self._out:
                        wait = min(wait, 0.01)
                events = poller.poll(wait * 1000.0)
                ev = events[0][1] if events else 0
                if ev & select.POLLHUP and not ev & select.POLLIN:
                    connected = False  # no client has the pty open: nothing to block on
                    time.sleep(IDLE_POLL)
                    continue
                if not connected:  # POLLHUP has cleared: a client opened the pty
                    connected = True
                    self._connect()
                if ev & select.POLLIN:
                    try:
                        data = os.read(self.master, 65536)
                    except BlockingIOError:
                        data = b""
                    except OSError as e:
                        if e.errno != errno.EIO:
                            raise
                        data = b""
                    if data and self.session is not None:
                        self.session.write(data, self._clock())
        except KeyboardInterrupt:
            return

    def _unplug(self, stop: Callable[[], bool] | None) -> None:
        """Close the pty (the client's reads and writes fail) and idle until stopped."""
        self._close_master()
        while stop is None or not stop():
            time.sleep(MAX_WAIT)  # nothing left to serve: wait for SIGINT/SIGTERM

    def report(self) -> dict[str, Any]:
        """The last session's report, with totals over all connections."""
        if self.session is None:
            from fabpore.emulator.firmware import Firmware

            rep = Firmware().report(0.0)
            rep["lines_executed"] = 0
        else:
            rep = self.session.report(self._clock())
        rep["lines_executed"] = self._lines + (
            self.session.firmware.lines_executed if self.session else 0
        )
        rep["connections"] = self.connections
        rep["pty"] = self.path
        rep["clock"] = "real"
        return rep

    def executed_texts(self) -> list[str]:
        """Every executed command over all connections, in order."""
        extra = self.session.firmware.exec_texts if self.session else []
        return [*self._executed, *extra]

    def close(self) -> None:
        """Close the pty and write the ``log=`` file, if any."""
        if self.options.log:
            from fabpore.fileio import atomic_write

            with atomic_write(self.options.log, "w", encoding="latin-1", newline="\n") as f:
                for text in self.executed_texts():
                    f.write(text + "\n")
        self._close_master()

    def _close_master(self) -> None:
        """Close the pty's master once: forgotten before it is closed, so that a SIGTERM landing
        right after the close cannot leave it to be closed again (EBADF, exit 1)."""
        if self.master >= 0:
            fd, self.master = self.master, -1
            os.close(fd)
