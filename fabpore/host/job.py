"""Job lines: from a file or an iterator to numbered, checksummed, safety-checked commands.

A :class:`Job` pulls raw G-code lines one at a time (memory stays flat for any job size), drops
comments and blanks, tracks the machine state the commands set up (position, E, temperatures,
fan, layer; the position in the job's coordinates and Marlin's workspace offset) in a
:class:`MachineState`, and has every command checked (:mod:`fabpore.host.checks`: moves, arcs
and heater targets against the printer's :class:`Limits`) before it may be sent.
"""

from __future__ import annotations

import itertools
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
    min_xy : (2,) float
        Lowest reachable X and Y in mm (≤ 0: an intro line may run there); Z's is 0.
    max_chamber : float
        Highest allowed chamber target in °C. Printer profiles declare no heated chamber, so
        this is 0: a chamber may only be switched off (``M141 S0``).
    name : str
        The printer's name, for messages.
    """

    build_volume: tuple[float, float, float]
    max_hotend: float
    max_bed: float
    min_xy: tuple[float, float] = (0.0, 0.0)
    max_chamber: float = 0.0
    name: str = ""

    @classmethod
    def from_printer(cls, printer: object) -> Limits:
        """Limits from a printer profile (build volume, reach, maximum temperatures)."""
        bv = tuple(float(v) for v in printer.build_volume)  # type: ignore[attr-defined]
        lo = tuple(float(v) for v in printer.min_xy)  # type: ignore[attr-defined]
        return cls(
            build_volume=(bv[0], bv[1], bv[2]),
            max_hotend=float(printer.max_hotend_temp),  # type: ignore[attr-defined]
            max_bed=float(printer.max_bed_temp),  # type: ignore[attr-defined]
            min_xy=(lo[0], lo[1]),
            name=str(printer.name),  # type: ignore[attr-defined]
        )


_WORD_RE = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_CODE_RE = re.compile(r"([GM])(\d+)")
#: A code as Marlin's parser takes it: letter, blanks, number, and an optional ``.subcode``.
_CODE_AT = re.compile(r"([GM])\s*(\d+)(\.\d+)?")
_AXES = "XYZ"
#: Commands that move to the X Y Z E of their parameters (an arc to its end point).
_MOVE_CODES = frozenset({"G0", "G1", "G2", "G3"})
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


def parameters(rest: str) -> list[tuple[str, float]]:
    """The lettered values of a command's parameter text, in order, as Marlin reads them.

    A value starts with a digit, a sign or a point (blanks after the letter are skipped) and
    ends where the number does: ``X1E3`` is X 1 and E 3, as in Marlin. Letters without a value
    are left out.

    >>> parameters(" X10 Y-2.5E3 F")
    [('X', 10.0), ('Y', -2.5), ('E', 3.0)]
    """
    return [(k, float(v)) for k, v in _WORD_RE.findall(rest)]


def split_command(command: str) -> tuple[str, str | None, str]:
    """A stripped command's code, subcode and parameter text, as Marlin's parser reads them.

    Letters count whatever their case (Marlin's ``GCODE_CASE_INSENSITIVE``; the text comes
    back upper-cased) and blanks between a code's letter and its number are skipped.

    Returns
    -------
    (str, str or None, str)
        The code (``""`` when the command is not a G or M code), the subcode (``"1"`` for
        ``G92.1``) and the rest of the command.

    Examples
    --------
    >>> split_command("g1 x10 y5")
    ('G1', None, ' X10 Y5')
    >>> split_command("G92.1")
    ('G92', '1', '')
    """
    text = command.upper()
    m = _CODE_AT.match(text)
    if m is None:
        return "", None, text
    sub = m.group(3)
    return m.group(1) + str(int(m.group(2))), (sub[1:] if sub else None), text[m.end() :]


class MachineState:
    """The state a stream of commands sets up in the printer, tracked as lines are handed out.

    Position ``x, y, z`` in mm in the job's (logical) coordinates and ``offset``, Marlin's
    workspace offset of each axis: the nozzle is physically at ``logical + offset``
    (:attr:`physical`). ``G92`` sets the logical position without moving (the offset takes
    the difference; ``G92`` with no value does nothing, as in Marlin), and ``G28`` zeroes the
    position and the offset of the axes it homes. ``e`` is the extruder's position (``G92 E``
    sets it directly). Modes ``absolute`` (G90/G91) and ``e_relative`` (M82/M83), feed rate
    ``f`` in mm/min, targets ``hotend`` and ``bed`` in °C, ``fan`` (0–255), ``filament`` (net
    mm of filament pushed), ``layer`` (number of ``;LAYER:`` comments seen). Used for the
    checks, the summary, the disconnect message, resume and the safe shutdown.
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
        "offset",
        "x",
        "y",
        "z",
    )

    def __init__(self) -> None:
        self.x = self.y = self.z = self.e = 0.0
        self.offset = [0.0, 0.0, 0.0]
        self.f = 0.0
        self.absolute = True
        self.e_relative = False
        self.hotend = self.bed = 0.0
        self.fan = 0
        self.filament = 0.0
        self.layer = 0

    @property
    def logical(self) -> tuple[float, float, float]:
        """``(x, y, z)``: the position in the job's coordinates."""
        return (self.x, self.y, self.z)

    @property
    def physical(self) -> tuple[float, float, float]:
        """The nozzle's position in the printer's own coordinates: logical + workspace offset."""
        o = self.offset
        return (self.x + o[0], self.y + o[1], self.z + o[2])

    def apply(self, command: str) -> None:
        """Update the state for one stripped command."""
        c0 = command[:1]
        if c0 != "G" and c0 != "M" and c0 != "g" and c0 != "m":
            return
        if command.startswith(("G1 ", "G0 ")) and command.isupper():
            self._move(command[3:])
            return
        code, sub, rest = split_command(command)
        if sub is None:  # G92.1 and the like are not followed (the host's checker refuses them)
            self.update(code, rest)

    def update(self, code: str, rest: str) -> None:
        """Update the state for a command split by :func:`split_command`."""
        if code in _MOVE_CODES:
            self._move(rest)
        elif code == "G90":
            self.absolute = True
            self.e_relative = False
        elif code == "G91":
            self.absolute = False
            self.e_relative = True
        elif code == "G92":
            self._set_position(rest)
        elif code == "G28":
            self._home(rest)
        elif code == "M82":
            self.e_relative = False
        elif code == "M83":
            self.e_relative = True
        elif code in ("M104", "M109", "M140", "M190"):
            words = dict(_WORD_RE.findall(rest))
            value = words.get("S", words.get("R"))
            if value is not None:
                if code in ("M140", "M190"):
                    self.bed = float(value)
                else:
                    self.hotend = float(value)
        elif code == "M106":
            words = dict(_WORD_RE.findall(rest))
            self.fan = int(float(words.get("S", 255)))
        elif code == "M107":
            self.fan = 0

    def _axis(self, i: int) -> float:
        return self.x if i == 0 else self.y if i == 1 else self.z

    def _set_axis(self, i: int, value: float) -> None:
        if i == 0:
            self.x = value
        elif i == 1:
            self.y = value
        else:
            self.z = value

    def _set_position(self, rest: str) -> None:
        """``G92``: declare the logical position; X, Y, Z shift the workspace, E is set."""
        for k, v in _WORD_RE.findall(rest):
            value = float(v)
            if k == "E":
                self.e = value
                continue
            i = _AXES.find(k)
            if i >= 0:
                self.offset[i] += self._axis(i) - value
                self._set_axis(i, value)

    def _home(self, rest: str) -> None:
        """``G28``: the axes named (all when none is) at 0, their workspace offset cleared."""
        named = [i for i, k in enumerate(_AXES) if k in rest]
        for i in named or range(3):
            self._set_axis(i, 0.0)
            self.offset[i] = 0.0

    def _move(self, rest: str) -> None:
        self.move(parameters(rest))

    def move(self, params: Iterable[tuple[str, float]]) -> None:
        """Follow a move (``G0``–``G3``) to the X Y Z E F of its parsed *params*."""
        for k, value in params:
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
        :meth:`fabpore.host.checks.CommandChecker.check`). ``None`` checks nothing.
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
        """Consume commands 1 … *line* − 1 without sending them (``--resume-from-line``).

        Raises
        ------
        InputError
            When the job has fewer than *line* commands: nothing would be left to print.
        """
        while self.number < line - 1:
            if self.next_command() is None:
                raise InputError(
                    self.name, f"cannot resume from line {line}: the job has {self.number} lines"
                )
        if not self._has_more():
            raise InputError(
                self.name,
                f"cannot resume from line {line}: the job has {self.number} lines, "
                "nothing is left to print",
            )

    def _has_more(self) -> bool:
        """Whether a command is left, without taking it (the raw lines read are put back)."""
        if self.exhausted:
            return False
        seen: list[str] = []
        found = False
        for raw in self._lines:
            seen.append(raw)
            if strip_command(raw):
                found = True
                break
        self._lines = itertools.chain(seen, self._lines)
        return found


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


def _num(v: float) -> str:
    """A coordinate for a command, ``%g`` style (``-0`` written as ``0``)."""
    return f"{v + 0.0:g}"


def resume_commands(state: MachineState, limits: Limits | None) -> list[str]:
    """Commands that bring a reset printer back to *state*: reheat, home X/Y, restore Z and E.

    The nozzle is declared at the job's (logical) Z with ``G92``, lifted clear of the part
    (at most to the build height, from its physical Z), X and Y are homed and their workspace
    offsets restored with ``G92`` where the job had shifted them, Z is lowered back, and E is
    restored with ``G92`` in the job's E mode. The printer's coordinates then match the job's
    whether it was reset or not.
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
    zp = state.physical[2]
    top = limits.build_volume[2] if limits is not None else zp + 2.0
    lift = max(0.0, min(2.0, top - zp))
    out += ["G90", f"G92 Z{z:.3f}"]
    if lift > 0:
        out.append(f"G1 Z{z + lift:.3f} F600")
    out.append("G28 X Y")
    shifted = [f"{k}{0.0 - o:.3f}" for k, o in zip("XY", state.offset[:2], strict=True) if o]
    if shifted:  # homing cleared the job's G92 shift of X/Y: at home (0) the job reads -offset
        out.append("G92 " + " ".join(shifted))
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
    """The safe shutdown after a cancel: heaters off, fan off, lift, park, motors off.

    The lift stops at the build height and the head parks at physical X 0, Y at the back
    (the job's coordinates less its workspace offset), whatever ``G92`` shifted.
    """
    pz = state.physical[2]
    top = limits.build_volume[2] if limits is not None else pz + 10.0
    lift = max(0.0, min(10.0, top - pz))
    out = ["M104 S0", "M140 S0", "M107", "G91"]
    if lift > 0:
        out.append(f"G1 Z{lift:.3f} F600")
    out.append("G90")
    if limits is not None:
        ox, oy = state.offset[0], state.offset[1]
        out.append(f"G1 X{_num(0.0 - ox)} Y{_num(limits.build_volume[1] - oy)} F3000")
    out.append("M84")
    return out
