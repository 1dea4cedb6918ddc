"""pyserial URL handler ``marlinsim://``: a virtual Marlin 2.1 printer as a serial port.

pyserial finds this module through ``serial.protocol_handler_packages`` (``import fabpore``
registers ``fabpore.emulator``), so ``serial.serial_for_url("marlinsim://?baud=0&seed=3")``
returns an open :class:`Serial`. Options: see :mod:`fabpore.emulator`.

Clocks
------
``clock=virtual`` (default): time is simulated. ``write()`` returns at once; ``read(size)``
returns the bytes already due, and when none are, advances the simulated clock to the next
reply byte's due time — but by at most ``timeout`` seconds (``timeout=None``: until something
is due; if nothing can ever come, e.g. after a kill, it returns ``b""`` after advancing by
:data:`IDLE_BOUND`). A host should take its own time from :meth:`Serial.clock`, so that its
timeouts cost no wall time. ``clock=real`` runs the same model against ``time.monotonic()``.

Besides the pyserial API the port offers :meth:`Serial.clock`, :attr:`Serial.executed` and
:meth:`Serial.report`.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from fabpore.emulator.link import Session
from fabpore.emulator.options import EmulatorOptions, OptionError
from fabpore.emulator.options import from_url as _options_from_url
from fabpore.errors import InputError

#: Seconds a virtual-clock read with ``timeout=None`` advances when no reply can ever come.
IDLE_BOUND = 300.0
INF = math.inf


class Serial(SerialBase):
    """A serial port whose other end is a Marlin firmware model (see the module docstring)."""

    BAUDRATES = (*SerialBase.BAUDRATES, 250000)
    is_open: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._cond = threading.Condition()
        self._session: Session | None = None
        self.options: EmulatorOptions | None = None
        self._virtual = True
        self._now = 0.0
        self._t0 = 0.0
        self._faults = False
        super().__init__(*args, **kwargs)

    # ------------------------------------------------------------------ setup

    def from_url(self, url: str) -> EmulatorOptions:
        """Parse a ``marlinsim://?…`` URL.

        Raises
        ------
        SerialException
            For a bad or unknown option (pyserial's error for a port that cannot be opened),
            its message naming the option; its ``__cause__`` is an
            :class:`~fabpore.errors.InputError` whose ``where`` is the URL and ``what`` names
            the option once, which :func:`fabpore.host.open_port` reports as the user's
            mistake (exit 2).
        """
        try:
            return _options_from_url(url)
        except OptionError as e:
            raise SerialException(str(e)) from InputError(url, e.in_url)

    def open(self) -> None:
        """Power on the virtual printer (it prints ``start`` after ``boot`` seconds)."""
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self.options = self.from_url(str(self._port))
        self._virtual = self.options.clock == "virtual"
        self._now = 0.0
        self._t0 = time.monotonic()
        self._session = Session(self.options, start=0.0)
        self._faults = bool(self.options.fault)
        self.is_open = True

    def close(self) -> None:
        """Close the port; writes the ``log=`` file."""
        if self.is_open:
            with self._cond:
                self._now = self.clock()
                self.is_open = False
                session = self._session
                if session is not None and self.options is not None and self.options.log:
                    session.write_log(self.options.log)
                self._cond.notify_all()

    def _reconfigure_port(self) -> None:
        """Nothing to configure: the link speed is the ``baud`` option, not ``baudrate``."""

    # ------------------------------------------------------------------ clock

    def clock(self) -> float:
        """Current time in seconds on the emulator's clock (simulated under ``clock=virtual``)."""
        if self._virtual or not self.is_open:
            return self._now
        return time.monotonic() - self._t0

    def _live(self) -> Session:
        if not self.is_open or self._session is None:
            raise PortNotOpenError()
        return self._session

    # ------------------------------------------------------------------ I/O

    def write(self, data: Any) -> int:
        """Send bytes to the printer; returns at once (the wire model delays their arrival)."""
        s = self._live()
        data = to_bytes(data)
        with self._cond:
            t = self._now if self._virtual else self.clock()
            if self._faults:
                s.advance(t)
                if s.disconnected(t):
                    raise SerialException(
                        "write failed: [Errno 5] Input/output error "
                        "(marlinsim: device disconnected)"
                    )
            s.write(data, t)
            self._cond.notify_all()
        return len(data)

    def _gone(self, s: Session) -> SerialException:
        return SerialException(
            "device reports readiness to read but returned no data "
            "(device disconnected or multiple access on port?)"
        )

    def _wait(self, s: Session) -> bool:
        """Wait (lock held) until reply bytes are due or the timeout passes; True if some are."""
        if s.rx:
            return True
        if self._virtual:
            timeout = self._timeout
            if timeout == 0:
                s.advance(self._now)
                return bool(s.rx)
            limit = INF if timeout is None else self._now + timeout
            due = s.next_due(limit)
            if due is None:
                if timeout is None:  # nothing can ever come: do not hang
                    limit = self._now + IDLE_BOUND
                cut = s.firmware.disconnect_time
                due = max(self._now, cut) if cut <= limit else limit
            if due > self._now:
                self._now = due
            s.deliver(self._now)
            return bool(s.rx)
        timeout = self._timeout
        t = self.clock()
        deadline = t + (IDLE_BOUND if timeout is None else timeout)
        while True:
            s.advance(t)
            if s.rx:
                return True
            if not self.is_open or t >= deadline or s.disconnected(t) or timeout == 0:
                return False
            wake = min(s.next_wakeup(), deadline)
            self._cond.wait(max(0.0, wake - t))
            t = self.clock()

    def read(self, size: int = 1) -> bytes:
        """Up to *size* bytes: those due now, else the first ones to come within ``timeout``."""
        s = self._live()
        if size <= 0:
            return b""
        with self._cond:
            if not self._wait(s) and s.disconnected(self.clock()):
                raise self._gone(s)
            return s.take(size)

    def readline(self, size: int | None = -1) -> bytes:
        """Read up to and including ``b"\\n"`` (or *size* bytes); the timeout applies per wait."""
        s = self._live()
        limit = -1 if size is None else size
        line = bytearray()
        with self._cond:
            rx = s.rx
            while True:
                if not rx and not self._wait(s):
                    if not line and s.disconnected(self.clock()):
                        raise self._gone(s)
                    return bytes(line)
                i = rx.find(b"\n")
                want = i + 1 if i >= 0 else len(rx)
                if limit >= 0:
                    want = min(want, limit - len(line))
                if not line and i >= 0 and want == i + 1:  # the usual case: a whole line
                    data = bytes(rx[:want])
                    del rx[:want]
                    return data
                line += rx[:want]
                del rx[:want]
                if line.endswith(b"\n") or (limit >= 0 and len(line) >= limit):
                    return bytes(line)

    @property
    def in_waiting(self) -> int:
        """Reply bytes already due at the host."""
        s = self._live()
        with self._cond:
            s.advance(self.clock())
            return len(s.rx)

    @property
    def out_waiting(self) -> int:
        """Always 0: written bytes are on the (modelled) wire at once."""
        self._live()
        return 0

    def reset_input_buffer(self) -> None:
        """Discard the reply bytes already due (bytes still in flight keep coming)."""
        s = self._live()
        with self._cond:
            s.advance(self.clock())
            s.rx.clear()

    def reset_output_buffer(self) -> None:
        """Nothing to discard: writes are on the wire at once."""
        self._live()

    def cancel_read(self) -> None:
        """Wake a reader blocked under the real clock."""
        with self._cond:
            self._cond.notify_all()

    # modem lines: nothing to do
    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True

    # ------------------------------------------------------------------ emulator API

    @property
    def session(self) -> Session:
        """The underlying :class:`~fabpore.emulator.link.Session` (firmware + wire)."""
        if self._session is None:
            raise PortNotOpenError()
        return self._session

    @property
    def executed(self) -> list[tuple[int | None, str]]:
        """Every executed command as ``(line number or None, text)``, N and checksum stripped."""
        with self._cond:
            return self.session.executed

    def report(self) -> dict[str, Any]:
        """State and counters: ``lines_executed``, ``seconds``, ``position``, ``e``, ``hotend``,
        ``bed``, ``fan``, ``killed``, ``halt_reason`` and more (see ``Firmware.report``)."""
        with self._cond:
            s = self.session
            t = self.clock()
            if self.is_open:
                s.advance(t)
            rep = s.report(t)
            rep["clock"] = "virtual" if self._virtual else "real"
            return rep
