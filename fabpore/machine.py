"""The Marlin machine a stream of G-code commands sets up, as Marlin's parser reads them.

Pure, no I/O: the command's code and parameters (:func:`split_command`, :func:`parameters`),
the state the commands leave (:class:`MachineState`: position in the job's coordinates and
Marlin's workspace offset, E, modes, temperatures, fan, layer) and what the printer allows
(:class:`Limits`). The safety check (:mod:`fabpore.safety`) and the print host
(:mod:`fabpore.host`) follow commands with the same model, so that they cannot disagree.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from fabpore.constants import PAUSE_PARK_Z, PAUSE_Z_RAISE_MIN

__all__ = [
    "ARC_MIN_TURN",
    "ARC_SAME_POINT",
    "NUMBER",
    "TAU",
    "Limits",
    "MachineState",
    "arc_centre",
    "arc_turn",
    "command_code",
    "fmt",
    "nozzle_park_xy",
    "nozzle_park_z",
    "parameters",
    "radius_centre",
    "split_command",
    "strip_command",
]


def fmt(value: float, decimals: int = 3) -> str:
    """A number written compactly: ``fmt(100.50)`` → ``'100.5'``, ``fmt(-0.0001)`` → ``'0'``
    (G-code words: the writer's, and the host's own commands)."""
    s = f"{round(float(value), decimals) + 0.0:.{decimals}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def nozzle_park_xy(build_volume: tuple[float, ...]) -> tuple[float, float]:
    """Marlin's default ``NOZZLE_PARK_POINT`` in X and Y: 10 mm in from the minimum X and the
    maximum Y of *build_volume* (mm)."""
    return (10.0, build_volume[1] - 10.0)


def nozzle_park_z(z: float, top: float) -> float:
    """The height Marlin's nozzle park lifts to from *z* (mm): :data:`PAUSE_PARK_Z`, at least
    :data:`PAUSE_Z_RAISE_MIN` up, never above *top* (the build height), nor below *z*."""
    return max(min(max(z + PAUSE_Z_RAISE_MIN, PAUSE_PARK_Z), top), z)


def strip_command(line: str) -> str:
    """The command part of a G-code line: ``;`` comment and surrounding blanks removed.

    Marlin drops ``;`` comments before checking the checksum, and blank or comment-only lines
    get no ``ok``: such lines are never sent.
    """
    i = line.find(";")
    if i >= 0:
        line = line[:i]
    return line.strip()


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
    park : (2,) float or None
        Where the head waits in a pause (the profile's ``[printer] park``); None: Marlin's
        ``NOZZLE_PARK_POINT``.
    """

    build_volume: tuple[float, float, float]
    max_hotend: float
    max_bed: float
    min_xy: tuple[float, float] = (0.0, 0.0)
    max_chamber: float = 0.0
    name: str = ""
    park: tuple[float, float] | None = None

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
            park=getattr(printer, "park", None),
        )


#: A value as Marlin's parser reads it: a digit, a sign or a point first, no exponent
#: (``X1E3`` is X 1 and E 3). The pattern's text, for other readers of G-code.
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)"
_WORD_RE = re.compile(rf"([A-Z])\s*({NUMBER})")
_CODE_RE = re.compile(r"([GM])(\d+)")
#: A code as Marlin's parser takes it: letter, blanks, number, and an optional ``.subcode``.
_CODE_AT = re.compile(r"([GM])\s*(\d+)(\.\d+)?")
_AXES = "XYZ"
#: Commands that move to the X Y Z E of their parameters (an arc to its end point).
_MOVE_CODES = frozenset({"G0", "G1", "G2", "G3"})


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

    def copy(self) -> MachineState:
        """An independent copy (the workspace offset too)."""
        other = copy.copy(self)
        other.offset = list(self.offset)
        return other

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


TAU = 2.0 * math.pi
#: mm: an arc ending this close to its start is checked as a full circle (Marlin's own test,
#: 1e-6 mm on its float32 position, could go either way: the full turn covers both).
ARC_SAME_POINT = 1e-3
#: rad: an arc turning less than this is checked as a full circle (Marlin's float32 angle
#: could come out on the other side of zero, which makes it turn the long way round).
ARC_MIN_TURN = 1e-4


def radius_centre(
    start: tuple[float, float], end: tuple[float, float], r: float, clockwise: bool
) -> tuple[float, float]:
    """The centre of an ``R`` arc, by Marlin's rule.

    The centre lies on the chord's perpendicular bisector, on the side that makes the arc
    shorter than a half circle when *r* > 0 and longer when *r* < 0; when |*r*| is less than
    half the chord, at the chord's midpoint. *start* and *end* must differ.

    Examples
    --------
    >>> radius_centre((0.0, 0.0), (10.0, 0.0), 5.0, True)
    (5.0, 0.0)
    >>> radius_centre((0.0, 0.0), (10.0, 0.0), 13.0, False)
    (5.0, 12.0)
    """
    dx, dy = (end[0] - start[0]) / 2, (end[1] - start[1]) / 2
    side = -1.0 if clockwise != (r < 0) else 1.0
    half = math.hypot(dx, dy)
    h2 = (r - half) * (r + half)
    h = math.sqrt(h2) if h2 >= 0 else 0.0
    return start[0] + dx - dy / half * side * h, start[1] + dy + dx / half * side * h


def arc_turn(
    start: tuple[float, float],
    end: tuple[float, float],
    centre: tuple[float, float],
    clockwise: bool,
) -> float:
    """The angle an arc turns through, radians, negative clockwise, as Marlin plans it.

    ±2π (a full circle) when the end is the start, and when Marlin's float32 arithmetic
    could read the arc as one (:data:`ARC_SAME_POINT`, :data:`ARC_MIN_TURN`).

    Examples
    --------
    >>> round(arc_turn((5.0, 100.0), (5.0, 120.0), (5.0, 110.0), True), 6)
    -3.141593
    >>> arc_turn((1.0, 0.0), (1.0, 0.0), (0.0, 0.0), False) == TAU
    True
    """
    full = -TAU if clockwise else TAU
    if math.hypot(end[0] - start[0], end[1] - start[1]) < ARC_SAME_POINT:
        return full
    ax, ay = start[0] - centre[0], start[1] - centre[1]
    bx, by = end[0] - centre[0], end[1] - centre[1]
    turn = math.atan2(ax * by - ay * bx, ax * bx + ay * by)
    if abs(turn) < ARC_MIN_TURN:
        return full
    if clockwise and turn > 0:
        turn -= TAU
    elif not clockwise and turn < 0:
        turn += TAU
    return turn


def arc_centre(
    p: dict[str, float], start: tuple[float, float], end: tuple[float, float], clockwise: bool
) -> tuple[float, float]:
    """The centre of an arc of parameters *p* from *start* to *end*, by Marlin's rules: ``R``
    with a value wins (:func:`radius_centre`), else ``I``/``J`` relative to the start.

    Raises
    ------
    ValueError
        Where Marlin reports bad arc parameters and does not move; the message says why
        (after the command's code: ``G2 R0 is refused …``).
    """
    if "R" in p:
        if p["R"] == 0:
            raise ValueError("R0 is refused: Marlin reports bad arc parameters")
        if start == end:
            raise ValueError(
                "with R ends where it starts: Marlin reports bad arc parameters "
                "(give I and J for a full circle)"
            )
        return radius_centre(start, end, p["R"], clockwise)
    if "I" not in p and "J" not in p:
        raise ValueError(
            "has neither I/J nor R: Marlin reports bad arc parameters and does not move"
        )
    i, j = p.get("I", 0.0), p.get("J", 0.0)
    if i == 0 and j == 0:
        raise ValueError("I0 J0 puts the centre at the start: Marlin refuses it")
    return start[0] + i, start[1] + j
