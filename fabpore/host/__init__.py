"""The Marlin host: stream G-code to a printer, fast, without losing a line.

- :mod:`fabpore.host.replies` — pure parsers of the firmware's reply lines.
- :mod:`fabpore.host.job` — job lines from a file or an iterator: stripped, safety-checked.
- the per-command safety check is :class:`fabpore.safety.CommandChecker` (moves and arcs in
  the printer's own coordinates, G92's workspace offset followed, every heater target), over
  the machine model of :mod:`fabpore.machine`.
- :mod:`fabpore.host.protocol` — the protocol as a state machine (no I/O).
- :mod:`fabpore.host.pump` — the thin pump over a pyserial port; :func:`stream` prints a job.
- :mod:`fabpore.host.progress` — progress lines for a terminal or a log.
"""

from __future__ import annotations

from fabpore.host.job import Job, Limits, open_gcode
from fabpore.host.protocol import HostOptions, Protocol, State
from fabpore.host.pump import Summary, open_port, stream
from fabpore.safety import CommandChecker

__all__ = [
    "CommandChecker",
    "HostOptions",
    "Job",
    "Limits",
    "Protocol",
    "State",
    "Summary",
    "open_gcode",
    "open_port",
    "stream",
]
