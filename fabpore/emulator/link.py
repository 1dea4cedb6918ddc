"""The wire between host and firmware, and a session that ties both to one clock.

Pure like the firmware model: every call takes the time explicitly. The two transports (the
pyserial URL handler and the pty server) own a clock and call a :class:`Session`.

Link model: 8N1, 10 bits a byte at ``baud`` (0 = no wire limit) and a fixed one-way
``latency``. A write starts on the wire when the wire is free; byte *k* of it arrives
``latency + (k + 1) * 10 / baud`` after that. Replies travel back the same way.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

from fabpore.constants import EMULATOR_BYTE_SLACK
from fabpore.emulator.firmware import Firmware, MarlinConfig
from fabpore.emulator.options import EmulatorOptions

INF = math.inf


def config_from(options: EmulatorOptions) -> MarlinConfig:
    """The firmware configuration for a set of emulator options.

    Every option that names a firmware setting is passed on under the same name (the URL's
    ``fault`` is the firmware's ``faults``); the link options (clock, baud, latency, log)
    stay with the port.
    """
    own = {f.name for f in dataclasses.fields(MarlinConfig)}
    given = {f.name: getattr(options, f.name) for f in dataclasses.fields(options) if f.name in own}
    return MarlinConfig(**given, faults=options.fault)


class Link:
    """One direction of the wire: when do the bytes of a write arrive?"""

    def __init__(self, baud: int, latency: float) -> None:
        self.tb = 10.0 / baud if baud > 0 else 0.0
        self.latency = latency
        self.free = -INF
        self.bytes = 0

    def send(self, n: int, t: float) -> tuple[float, float]:
        """Send *n* bytes at *t*; returns ``(t0, tb)``: byte *k* arrives at t0 + (k + 1) tb."""
        start = t if t >= self.free else self.free
        self.free = start + n * self.tb
        self.bytes += n
        return start + self.latency, self.tb


class Session:
    """Firmware plus wire in both directions, driven by the host's clock.

    Parameters
    ----------
    options : EmulatorOptions
        Link and firmware options.
    start : float
        The host time at power-on.
    """

    def __init__(self, options: EmulatorOptions, *, start: float = 0.0) -> None:
        self.options = options
        self.firmware = Firmware(config_from(options), start=start)
        self.up = Link(options.baud, options.latency)
        self.down = Link(options.baud, options.latency)
        #: Reply bytes that have reached the host and not been read yet.
        self.rx = bytearray()
        self._pending: deque[list[Any]] = deque()
        self._executed: list[tuple[int | None, str]] = []

    # host → firmware
    def write(self, data: bytes, t: float) -> None:
        """The host writes *data* at time *t*."""
        t0, tb = self.up.send(len(data), t)
        self.firmware.receive(data, t0, tb)

    # firmware → host
    def _collect(self) -> None:
        out = self.firmware.out
        if out:
            pend = self._pending
            down = self.down
            if down.tb == 0:  # no wire limit: each line is due one latency after it is sent
                lat = down.latency
                for te, line in out:
                    pend.append([te + lat, 0.0, line])
                    down.bytes += len(line)
            else:
                send = down.send
                for te, line in out:
                    t0, tb = send(len(line), te)
                    pend.append([t0 + tb, tb, line])
            out.clear()

    def deliver(self, t: float) -> None:
        """Move the replies due at the host by *t* into :attr:`rx` (the firmware is not run)."""
        pend = self._pending
        rx = self.rx
        cut = self.firmware.disconnect_time
        while pend:
            d = pend[0]
            if d[0] > t:
                break
            if d[0] > cut:  # the port is gone: nothing more reaches the host
                pend.clear()
                break
            tb = d[1]
            if tb == 0:
                rx += d[2]
                pend.popleft()
                continue
            data = d[2]
            k = int((min(t, cut) - d[0]) / tb + EMULATOR_BYTE_SLACK) + 1
            if k >= len(data):
                rx += data
                pend.popleft()
            else:
                rx += data[:k]
                d[2] = data[k:]
                d[0] += k * tb
                break

    def advance(self, t: float) -> None:
        """Run the firmware up to host time *t* and move the replies due by then into :attr:`rx`."""
        self.firmware.run_until(t)
        self._collect()
        if self._pending:
            self.deliver(t)

    def next_due(self, limit: float) -> float | None:
        """The host time (≤ *limit*) at which the next reply byte is due, or None.

        Simulates the firmware only as far as needed and never past *limit*, so the host may
        still write at any time ≥ the returned time (or ≥ *limit* when None is returned).
        """
        fw = self.firmware
        while True:
            if self._pending:
                d = self._pending[0][0]
                if d > fw.disconnect_time:
                    return None
                return d if d <= limit else None
            fw.run_until(limit, stop_on_output=True)
            self._collect()
            if not self._pending:
                return None

    def next_wakeup(self) -> float:
        """The earliest time anything could change (for a real-clock transport to sleep until)."""
        d = self._pending[0][0] if self._pending else INF
        return min(d, self.firmware.next_event_time())

    def idle_forever(self) -> bool:
        """True when no reply can ever come again without new input from the host."""
        return not self._pending and self.firmware.next_event_time() == INF

    def take(self, size: int) -> bytes:
        """Remove and return up to *size* bytes of :attr:`rx`."""
        rx = self.rx
        if size >= len(rx):
            data = bytes(rx)
            rx.clear()
        else:
            data = bytes(rx[:size])
            del rx[:size]
        return data

    def disconnected(self, t: float) -> bool:
        """True once the port has gone away (``fault=disconnect@L``) at host time *t*."""
        return self.firmware.disconnect_time <= t

    @property
    def executed(self) -> list[tuple[int | None, str]]:
        """Every executed command ``(line number or None, text)``, in order."""
        ex = self._executed
        fw = self.firmware
        n = len(ex)
        if n < fw.lines_executed:
            ex.extend(zip(fw.exec_numbers[n:], fw.exec_texts[n:], strict=True))
        return ex

    def report(self, t: float) -> dict[str, Any]:
        """The firmware's state and counters at host time *t*, plus link figures."""
        rep = self.firmware.report(max(t, self.firmware.now))
        rep["seconds"] = t
        rep["bytes_to_printer"] = self.up.bytes
        rep["bytes_from_printer"] = self.down.bytes
        return rep

    def write_log(self, path: str) -> None:
        """Write the executed commands to *path*, one a line (atomically)."""
        from fabpore.fileio import atomic_write

        with atomic_write(path, "w", encoding="latin-1", newline="\n") as f:
            texts = self.firmware.exec_texts
            for i in range(0, len(texts), 10000):
                f.write("\n".join(texts[i : i + 10000]))
                f.write("\n")
