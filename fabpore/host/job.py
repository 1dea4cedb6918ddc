"""Job lines: from a file or an iterator to numbered, checksummed, safety-checked commands.

A :class:`Job` pulls raw G-code lines one at a time (memory stays flat for any job size), drops
comments and blanks, tracks the machine state the commands set up (position, E, temperatures,
fan, layer) in a :class:`MachineState`, and checks every move and temperature against the
printer's :class:`Limits` before the command may be sent.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import reduce
from operator import xor
from pathlib import Path

from fabpore.constants import HOST_MAX_LINE
from fabpore.errors import InputError, SafetyError


def strip_command(line: str) -> str:
    """The command part of a G-code line: ``;`` comment and surrounding blanks removed.

    Marlin drops ``;`` comments before checking the checksum, and blank or comment-only lines
    get no ``ok``: such lines are never sent.
    """
    i = line.find(";")
    if i >= 0:
        line = line[:i]
    return line.strip()


def checksum(data: bytes) -> int:
    """Marlin's checksum: the XOR of every byte (of ``N<n> <command>``)."""
    return reduce(xor, data, 0)


def numbered(number: int, command: str) -> bytes:
    """``N<number> <command>*<checksum>\\n`` as bytes.

    >>> numbered(0, "M110 N0")
    b'N0 M110 N0*125\\n'
    """
    body = f"N{number} {command}".encode("ascii")
    return body + b"*%d\n" % reduce(xor, body, 0)


@dataclass(frozen=True, slots=True)
class Limits:
    """What the printer allows: its volume and maximum temperatures.

    Attributes
    ----------
    build_volume : (3,) float
        X, Y, Z extent in mm from the origin.
    max_hotend, max_bed : float
        Highest allowed target temperatures in °C.
    """

    build_volume: tuple[float, float, float]
    max_hotend: float
    max_bed: float

    @classmethod
    def from_printer(cls, printer: object) -> Limits:
        """Limits from a printer profile (build volume, maximum temperatures)."""
        bv = tuple(float(v) for v in printer.build_volume)  # type: ignore[attr-defined]
        return cls(
            build_volume=(bv[0], bv[1], bv[2]),
            max_hotend=float(printer.max_hotend_temp),  # type: ignore[attr-defined]
            max_bed=float(printer.max_bed_temp),  # type: ignore[attr-defined]
        )


_WORD_RE = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_CODE_RE = re.compile(r"([GM])(\d+)")
_AXES = "XYZ"
#: Commands whose ``ok`` may take seconds to minutes (exempt from the normal timeout).
LONG_CODES = frozenset(
    {
        "G4",
        "G28",
        "G29",
        "G30",
        "G32",
        "G33",
        "G34",
        "M109",
        "M190",
        "M191",
        "M303",
        "M400",
        "M600",
        "M226",
        "M0",
        "M1",
        "M116",
    }
)
#: Commands that wait for a temperature (cancel sends M108 to break the wait).
HEAT_WAIT_CODES = frozenset({"M109", "M190", "M191", "M116"})


def command_code(command: str) -> str:
    """``"G1"`` for ``"G1 X10"``, ``"M109"`` for ``"M109 S200"``; ``""`` for anything else."""
    m = _CODE_RE.match(command)
    if m is None:
        return ""
    return m.group(1) + str(int(m.group(2)))


class MachineState:
    """The state a stream of commands sets up in the printer, tracked as lines are handed out.

    Position ``x, y, z, e`` in mm (absolute coordinates), modes ``absolute`` (G90/G91) and
    ``e_relative`` (M82/M83), feed rate ``f`` in mm/min, targets ``hotend`` and ``bed`` in °C,
    ``fan`` (0–255), ``filament`` (net mm of filament pushed), ``layer`` (number of ``;LAYER:``
    comments seen). Used for the summary, the disconnect message, resume and the safe shutdown.
    """

    __slots__ = (
        "absolute",
        "bed",
        "e",
        "e_relative",
        "f",
        "fan",
        "filament",
        "hotend",
        "layer",
        "x",
        "y",
        "z",
    )

    def __init__(self) -> None:
        self.x = self.y = self.z = self.e = 0.0
        self.f = 0.0
        self.absolute = True
        self.e_relative = False
        self.hotend = self.bed = 0.0
        self.fan = 0
        self.filament = 0.0
        self.layer = 0

    def apply(self, command: str) -> None:
        """Update the state for one stripped command."""
        c0 = command[:1]
        if c0 != "G" and c0 != "M":
            return
        if command.startswith(("G1 ", "G0 ")):
            self._move(command)
            return
        code = command_code(command)
        if code in ("G0", "G1", "G2", "G3"):
            self._move(command)
        elif code == "G90":
            self.absolute = True
            self.e_relative = False
        elif code == "G91":
            self.absolute = False
            self.e_relative = True
        elif code == "G92":
            words = dict(_WORD_RE.findall(command[3:]))
            if not words:
                self.x = self.y = self.z = self.e = 0.0
            for k, v in words.items():
                if k in _AXES or k == "E":
                    setattr(self, k.lower(), float(v))
        elif code == "G28":
            letters = {k for k in command[3:].upper() if k in _AXES}
            for k in letters or _AXES:
                setattr(self, k.lower(), 0.0)
        elif code == "M82":
            self.e_relative = False
        elif code == "M83":
            self.e_relative = True
        elif code in ("M104", "M109", "M140", "M190"):
            words = dict(_WORD_RE.findall(command[len(code) :]))
            value = words.get("S", words.get("R"))
            if value is not None:
                if code in ("M140", "M190"):
                    self.bed = float(value)
                else:
                    self.hotend = float(value)
        elif code == "M106":
            words = dict(_WORD_RE.findall(command[4:]))
            self.fan = int(float(words.get("S", 255)))
        elif code == "M107":
            self.fan = 0

    def _move(self, command: str) -> None:
        for k, v in _WORD_RE.findall(command, 2):
            value = float(v)
            if k == "E":
                if self.e_relative:
                    self.filament += value
                    self.e += value
                else:
                    self.filament += value - self.e
                    self.e = value
            elif k == "F":
                self.f = value
            elif k == "X":
                self.x = value if self.absolute else self.x + value
            elif k == "Y":
                self.y = value if self.absolute else self.y + value
            elif k == "Z":
                self.z = value if self.absolute else self.z + value


class Job:
    """A job's commands, pulled one at a time with flat memory.

    Parameters
    ----------
    lines
        Raw G-code lines (with or without newlines, comments allowed), consumed lazily.
    check
        Called with each command before it is handed out; raises
        :class:`~fabpore.errors.SafetyError` to refuse it (e.g.
        :meth:`fabpore.safety.LineChecker.check`). ``None`` checks nothing.
    limits
        The printer's volume, for the moves of the safe shutdown and of a resume.
    name
        Shown in messages.
    total_bytes
        Size of the source in bytes, for the progress fraction of a file.
    layers
        Number of layers, when known (``;LAYER:`` comments count them as they pass).

    Attributes
    ----------
    number : int
        Commands handed out so far; the last one handed out is command ``number``.
    state : MachineState
        The state after command ``number``.
    """

    def __init__(
        self,
        lines: Iterable[str],
        *,
        check: Callable[[str], None] | None = None,
        limits: Limits | None = None,
        name: str = "job",
        total_bytes: int | None = None,
        layers: int | None = None,
    ) -> None:
        self._lines: Iterator[str] = iter(lines)
        self.name = name
        self.state = MachineState()
        self.check = check
        self.limits = limits
        self.number = 0
        self.total_bytes = total_bytes
        self.bytes_read = 0
        self.layers = layers
        self.exhausted = False

    def next_command(self) -> str | None:
        """The next command (stripped), or ``None`` at the end of the job.

        Raises
        ------
        SafetyError
            When the command would leave the printer's envelope.
        InputError
            When the command cannot be sent to Marlin (non-ASCII, too long).
        """
        if self.exhausted:
            return None
        state = self.state
        for raw in self._lines:
            self.bytes_read += len(raw) + 1
            i = raw.find(";")
            if i >= 0:
                if raw.startswith(";LAYER:", i):
                    state.layer += 1
                elif raw.startswith(";LAYER_COUNT:", i) and self.layers is None:
                    digits = raw[i + 13 :].strip()
                    if digits.isdigit():
                        self.layers = int(digits)
                raw = raw[:i]
            command = raw.strip()
            if not command:
                continue
            number = self.number + 1
            if not command.isascii():
                raise InputError(self._where(number), f"{command!r} is not ASCII")
            if len(command) + len(str(number)) + 6 > HOST_MAX_LINE:
                raise InputError(
                    self._where(number),
                    f"{command!r} is too long for Marlin (at most {HOST_MAX_LINE} characters "
                    "a line with its number and checksum)",
                )
            if self.check is not None:
                try:
                    self.check(command)
                except SafetyError as e:
                    raise SafetyError(self._where(number), e.what) from e
            state.apply(command)
            self.number = number
            return command
        self.exhausted = True
        return None

    def _where(self, number: int) -> str:
        return f"{self.name}: line {number} (layer {self.state.layer})"

    @property
    def fraction(self) -> float | None:
        """Fraction of the job handed out, from bytes or layers; ``None`` if unknown."""
        if self.exhausted:
            return 1.0
        if self.total_bytes:
            return min(1.0, self.bytes_read / self.total_bytes)
        if self.layers:
            return min(1.0, max(0, self.state.layer - 1) / self.layers)
        return None

    def skip_to(self, line: int) -> None:
        """Consume commands 1 … *line* − 1 without sending them (``--resume-from-line``)."""
        while self.number < line - 1:
            if self.next_command() is None:
                raise InputError(
                    self.name, f"cannot resume from line {line}: the job has {self.number} lines"
                )


def file_lines(path: str | os.PathLike[str]) -> Iterator[str]:
    """Lines of a G-code file without newlines, read lazily (flat memory)."""
    with open(path, encoding="ascii", errors="replace", newline=None) as f:
        for line in f:
            yield line.rstrip("\n")


def scan_gcode(path: str | os.PathLike[str]) -> tuple[int, int | None]:
    """Size in bytes and number of ``;LAYER:`` comments of a G-code file, read in chunks."""
    p = Path(path)
    size = p.stat().st_size
    layers = 0
    tail = b""
    with p.open("rb") as f:
        while chunk := f.read(1 << 20):
            data = tail + chunk
            layers += data.count(b";LAYER:")
            tail = data[-6:]
            layers -= tail.count(b";LAYER:")
    layers += tail.count(b";LAYER:")
    return size, (layers or None)


def open_gcode(
    path: str | os.PathLike[str],
    *,
    check: Callable[[str], None] | None = None,
    limits: Limits | None = None,
) -> Job:
    """A :class:`Job` streaming a ``.gcode`` file from disk.

    Raises
    ------
    InputError
        When the file cannot be read.
    """
    p = Path(path)
    try:
        size, layers = scan_gcode(p)
    except OSError as e:
        raise InputError(str(p), f"cannot read the G-code file: {e.strerror or e}") from e
    return Job(
        file_lines(p), check=check, limits=limits, name=p.name, total_bytes=size, layers=layers
    )


def resume_commands(state: MachineState, limits: Limits | None) -> list[str]:
    """Commands that bring a reset printer back to *state*: reheat, home X/Y, restore Z and E.

    The nozzle is declared at the job's Z (``G92``), lifted clear of the part, X and Y are
    homed, Z is lowered back, and E is restored with ``G92`` in the job's E mode.
    """
    out: list[str] = []
    if state.bed > 0:
        out.append(f"M140 S{state.bed:g}")
    if state.hotend > 0:
        out.append(f"M104 S{state.hotend:g}")
    if state.bed > 0:
        out.append(f"M190 S{state.bed:g}")
    if state.hotend > 0:
        out.append(f"M109 S{state.hotend:g}")
    z = state.z
    top = limits.build_volume[2] if limits is not None else z + 2.0
    lift = max(0.0, min(2.0, top - z))
    out += ["G90", f"G92 Z{z:.3f}"]
    if lift > 0:
        out.append(f"G1 Z{z + lift:.3f} F600")
    out.append("G28 X Y")
    if lift > 0:
        out.append(f"G1 Z{z:.3f} F600")
    out.append("M83" if state.e_relative else "M82")
    out.append(f"G92 E{state.e:.5f}")
    if state.fan:
        out.append(f"M106 S{state.fan}")
    if state.f > 0:
        out.append(f"G1 F{state.f:g}")
    if not state.absolute:
        out.append("G91")
    return out


def shutdown_commands(state: MachineState, limits: Limits | None) -> list[str]:
    """The safe shutdown after a cancel: heaters off, fan off, lift, park, motors off."""
    z = state.z
    top = limits.build_volume[2] if limits is not None else z + 10.0
    lift = max(0.0, min(10.0, top - z))
    out = ["M104 S0", "M140 S0", "M107", "G91"]
    if lift > 0:
        out.append(f"G1 Z{lift:.3f} F600")
    out.append("G90")
    if limits is not None:
        out.append(f"G1 X0 Y{limits.build_volume[1]:g} F3000")
    out.append("M84")
    return out
