"""A small G-code reader: totals, bounds, layers and per-layer paths with inferred widths.

It understands what fabpore writes and what common slicers write for Marlin: G0/G1 with
X Y Z E F, G90/G91 (absolute/relative XYZ), M82/M83 (absolute/relative E), G92, G28, and the
comments ``;LAYER:k`` (``;LAYER_CHANGE`` too), ``;TYPE:kind`` and ``; key = value`` header
lines. Used by the tests, the print host (totals) and previews.

Widths are inferred from E through PrusaSlicer's flow model: a segment of length *L* at
layer height *h* that feeds *E* mm of filament of diameter *d* has the cross-section
``A = E·π d²/4 / L`` and the width ``A / h + h(1 − π/4)``.

Examples
--------
>>> from fabpore.gcodeio import parse_gcode
>>> g = parse_gcode(["M83", ";LAYER:0", "G1 Z0.2", "G1 X0 Y0", "G1 X10 Y0 E0.3385"])
>>> len(g.layers), round(g.extruded, 4)
(1, 0.3385)
"""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path as _FsPath

import numpy as np

from fabpore.constants import GCODE_MIN_SEGMENT
from fabpore.machine import NUMBER

# values as Marlin's parser reads them (fabpore.machine.NUMBER: no exponent)
_WORD = re.compile(rf"([A-Za-z])\s*({NUMBER})")
_NUMBER = re.compile(NUMBER)
#: A move's X, Y or Z beyond this many mm (a kilometre) is a bad line to the reader: no
#: printer goes there, and a picture of it has no scale.
READ_COORD_LIMIT = 1e6
_HEADER = re.compile(r"^;\s*([^=;]+?)\s*=\s*(.*?)\s*$")
_number = _NUMBER.fullmatch
#: Command words seen (``"G1"``, ``"g01"`` …) and how they are normalised (``"G1"``).
_HEADS: dict[str, str] = {}


@dataclass
class ReadPath:
    """One continuous run of extruding moves.

    Attributes
    ----------
    kind : str
        The ``;TYPE:`` in force ("" when none).
    z : float
        Height of the moves, mm.
    xy : (k, 2) float64
        Vertices, k ≥ 2.
    e : (k − 1,) float64
        Filament fed on each segment, mm.
    width : (k − 1,) float64
        Width inferred from E (NaN where the layer height is unknown).
    """

    kind: str
    z: float
    xy: np.ndarray
    e: np.ndarray
    width: np.ndarray

    @property
    def length(self) -> float:
        """Total length, mm."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum())


@dataclass
class ReadTravel:
    """The moves between two extruding runs that move the nozzle without extruding.

    Attributes
    ----------
    xy : (k, 2) float64
        Where the nozzle went: from the end of the last extrusion (when known), k ≥ 2.
    retracted : bool
        A retraction came between the last extrusion and these moves' end (the filament was
        pulled back for them).
    """

    xy: np.ndarray
    retracted: bool

    @property
    def length(self) -> float:
        """Total length, mm."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum())


@dataclass
class ReadLayer:
    """A layer: the moves after a ``;LAYER:k`` comment.

    Attributes
    ----------
    index : int
    z : float
        Height of its extruding moves (NaN when it extrudes nothing).
    height : float
        z minus the previous layer's z (the first layer: z).
    extruded : float
        Filament fed in this layer, mm.
    paths : list of ReadPath
        Only when read with ``paths=True``.
    travels : list of ReadTravel
        Likewise: the travels that start in this layer, in order.
    """

    index: int
    z: float = math.nan
    height: float = math.nan
    extruded: float = 0.0
    paths: list[ReadPath] = field(default_factory=list)
    travels: list[ReadTravel] = field(default_factory=list)


@dataclass
class GcodeRead:
    """What :func:`parse_gcode` found.

    Attributes
    ----------
    lines : int
        Lines read.
    moves : int
        G0/G1 lines.
    extruded : float
        Filament fed by extruding moves (XY motion with positive E), mm: start-G-code purge
        lines included. ``sum(layer.extruded)`` leaves them out.
    retractions : int
        E-only moves with negative E.
    bounds : (2, 3) float64
        Min/max of every position the tool reached (axes known only after a move names them).
    extrusion_bounds : (2, 3) float64
        Min/max of the endpoints of extruding moves inside layers (purge lines of the start
        G-code left out).
    layers : list of ReadLayer
    header : dict of str to str
        ``; key = value`` comments.
    temperatures : list of (str, float)
        (M-code, S value) of M104/M109/M140/M190 in order.
    bad_lines : list of (int, str)
        Lines that could not be parsed (1-based number, text).
    """

    lines: int = 0
    moves: int = 0
    extruded: float = 0.0
    retractions: int = 0
    bounds: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    extrusion_bounds: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    layers: list[ReadLayer] = field(default_factory=list)
    header: dict[str, str] = field(default_factory=dict)
    temperatures: list[tuple[str, float]] = field(default_factory=list)
    bad_lines: list[tuple[int, str]] = field(default_factory=list)

    @property
    def layer_extruded(self) -> float:
        """Filament fed inside layers (start G-code excluded), mm."""
        return float(sum(layer.extruded for layer in self.layers))

    def deposited_volume(self, filament_diameter: float) -> float:
        """Volume of filament fed inside layers, mm³."""
        return self.layer_extruded * math.pi * filament_diameter**2 / 4.0


def parse_words(line: str) -> tuple[str, dict[str, float]]:
    """Split one line into its command and parameters, comments removed.

    Returns
    -------
    (str, dict)
        ``("G1", {"X": 10.0, "E": 0.5})``; ``("", {})`` for a blank or comment line.

    Raises
    ------
    ValueError
        When the line holds something that is not a G-code word.

    Examples
    --------
    >>> parse_words("G1 X10.5 Y-2 E0.03 ; move")
    ('G1', {'X': 10.5, 'Y': -2.0, 'E': 0.03})
    """
    code = line.split(";", 1)[0].strip()
    if not code:
        return "", {}
    if code[0] in "Nn":  # line number and checksum from a host
        code = code.split(None, 1)[1] if " " in code else ""
        code = code.split("*", 1)[0].strip()
        if not code:
            return "", {}
    tokens = code.split()
    head = tokens[0]
    # the common case: space-separated words, each a letter and a plain number (one pass)
    cmd = _HEADS.get(head)
    if cmd is None and len(head) > 1 and head[0] in "GMTgmt" and head[1:].isdigit():
        cmd = head[0].upper() + str(int(head[1:]))
        if len(_HEADS) < 4096:
            _HEADS[head] = cmd
    if cmd is not None:
        params: dict[str, float] = {}
        for t in tokens[1:]:
            if not (t[0].isalpha() and _number(t, 1)):
                break
            params[t[0].upper()] = float(t[1:])
        else:
            if all(map(math.isfinite, params.values())):
                return cmd, params
    words = _WORD.findall(code)
    if not words:
        raise ValueError(code)
    letter, num = words[0]
    cmd = letter.upper() + (num if "." in num else str(int(num)))  # M862.3 keeps its dot
    params = {k.upper(): float(v) for k, v in words[1:]}
    for k, v in params.items():
        if not math.isfinite(v):  # a number too large for a float: no move the reader draws
            raise ValueError(f"{k} is not a finite number in {code!r}")
    return cmd, params


#: The longest chord an arc is read as, mm (Marlin's ``MAX_ARC_SEGMENT_MM``).
ARC_CHORD = 1.0


def arc_moves(
    p: dict[str, float],
    pos: list[float],
    e: float,
    rel_xyz: bool,
    rel_e: bool,
    *,
    clockwise: bool,
) -> list[dict[str, float]] | None:
    """A ``G2``/``G3`` arc as the ``G1`` moves of its chords, as Marlin cuts it (chords of at
    most :data:`ARC_CHORD` mm; the centre from ``I``/``J`` or ``R``, by
    :func:`fabpore.machine.arc_centre`), in the modes in force; None where Marlin would not
    move (no centre, ``R`` ending at the start) or the start is unknown.

    Parameters
    ----------
    p : dict
        The arc's parameters.
    pos : (3,) list
        Where the head is (NaN: unknown).
    e : float
        The absolute E before it.
    rel_xyz, rel_e : bool
        Relative positioning and relative E.
    """
    from fabpore.machine import arc_centre, arc_turn

    x0, y0, z0 = pos
    if x0 != x0 or y0 != y0:
        return None
    x1 = x0 + p.get("X", 0.0) if rel_xyz else p.get("X", x0)
    y1 = y0 + p.get("Y", 0.0) if rel_xyz else p.get("Y", y0)
    z1 = (z0 + p.get("Z", 0.0) if rel_xyz else p.get("Z", z0)) if z0 == z0 else p.get("Z", z0)
    try:
        centre = arc_centre(p, (x0, y0), (x1, y1), clockwise)
    except ValueError:  # Marlin would not move
        return None
    turn = arc_turn((x0, y0), (x1, y1), centre, clockwise)
    r = math.hypot(x0 - centre[0], y0 - centre[1])
    n = max(1, min(3600, math.ceil(abs(turn) * r / ARC_CHORD)))
    a0 = math.atan2(y0 - centre[1], x0 - centre[0])
    pts = [
        (centre[0] + r * math.cos(a0 + turn * k / n), centre[1] + r * math.sin(a0 + turn * k / n))
        for k in range(1, n)
    ]
    pts.append((x1, y1))
    de = (p["E"] if rel_e else p["E"] - e) if "E" in p else 0.0
    out: list[dict[str, float]] = []
    px, py, pz, pe = x0, y0, z0, e
    for k, (x, y) in enumerate(pts, 1):
        z = z0 + (z1 - z0) * k / n if z0 == z0 else z1
        move = {"X": x - px, "Y": y - py} if rel_xyz else {"X": x, "Y": y}
        if z == z:
            move["Z"] = z - pz if rel_xyz and pz == pz else z
        if "E" in p:
            step = de / n
            move["E"] = step if rel_e else pe + step
            pe += step
        if "F" in p:
            move["F"] = p["F"]
        out.append(move)
        px, py, pz = x, y, z
    return out


def parse_gcode(
    lines: Iterable[str],
    *,
    paths: bool = True,
    filament_diameter: float | None = None,
) -> GcodeRead:
    """Read G-code lines.

    Parameters
    ----------
    lines : iterable of str
        The program, with or without newlines.
    paths : bool
        Keep each layer's paths (memory grows with the file); totals are always kept.
    filament_diameter : float, optional
        For widths; default: the header's ``filament_diameter``, else 1.75.

    Returns
    -------
    GcodeRead
    """
    out = GcodeRead()
    pos = [math.nan, math.nan, math.nan]
    inf = math.inf
    lo, hi = [inf, inf, inf], [-inf, -inf, -inf]
    elo, ehi = [inf, inf, inf], [-inf, -inf, -inf]
    e_abs = 0.0
    rel_xyz = False
    rel_e = False
    kind = ""
    layer: ReadLayer | None = None
    prev_z = 0.0
    run_xy: list[tuple[float, float]] = []
    run_e: list[float] = []
    run_z = math.nan
    run_kind = ""
    area_f = 0.0
    trip: list[tuple[float, float]] = []  # the travel under way
    trip_layer: ReadLayer | None = None
    pulled = False  # a retraction since the last extrusion

    def arrive() -> None:
        nonlocal trip
        if trip_layer is not None and len(trip) >= 2:
            trip_layer.travels.append(ReadTravel(np.array(trip), pulled))
        trip = []

    def flush() -> None:
        nonlocal run_xy, run_e
        if layer is not None and len(run_xy) >= 2 and paths:
            xy = np.array(run_xy)
            e = np.array(run_e)
            d = xy[1:] - xy[:-1]
            seg = np.hypot(d[:, 0], d[:, 1])  # > 0: a run's moves move (GCODE_MIN_SEGMENT)
            h = layer.height
            if h > 0:
                width = e * area_f / seg / h + h * (1 - math.pi / 4)
            else:
                width = np.full(len(e), np.nan)
            layer.paths.append(ReadPath(run_kind, run_z, xy, e, width))
        run_xy, run_e = [], []

    number = moves = retractions = 0  # counted in locals, set on *out* at the end
    extruded = 0.0
    for number, raw in enumerate(lines, 1):
        line = raw.strip()
        if line.startswith(";"):
            c = line[1:].strip()
            if c.startswith("LAYER:"):
                flush()
                if layer is not None and not math.isnan(layer.z):
                    prev_z = layer.z
                try:
                    layer = ReadLayer(int(c[6:]))
                except ValueError:
                    layer = ReadLayer(len(out.layers))
                out.layers.append(layer)
            elif c == "LAYER_CHANGE":
                flush()
                if layer is not None and not math.isnan(layer.z):
                    prev_z = layer.z
                layer = ReadLayer(len(out.layers))
                out.layers.append(layer)
            elif c.startswith("TYPE:"):
                flush()
                kind = c[5:].strip()
            else:
                m = _HEADER.match(line)
                if m and m.group(1) not in out.header:
                    out.header[m.group(1)] = m.group(2)
                    if m.group(1) == "filament_diameter" and filament_diameter is None:
                        with contextlib.suppress(ValueError):
                            filament_diameter = float(m.group(2))
            continue
        try:
            cmd, p = parse_words(line)
        except ValueError:
            out.bad_lines.append((number, line))
            continue
        if not cmd:
            continue
        if cmd in ("G2", "G3"):  # an arc: the chords Marlin moves along, as G1 moves
            chords = arc_moves(p, pos, e_abs, rel_xyz, rel_e, clockwise=cmd == "G2")
            if chords is None:
                out.bad_lines.append((number, line))
                continue
        else:
            chords = [p] if cmd in ("G0", "G1") else []
        for p in chords:  # a G1 is its own only chord
            px, py, pz, pe = p.get("X"), p.get("Y"), p.get("Z"), p.get("E")
            if (
                (px is not None and abs(px) > READ_COORD_LIMIT)
                or (py is not None and abs(py) > READ_COORD_LIMIT)
                or (pz is not None and abs(pz) > READ_COORD_LIMIT)
            ):
                out.bad_lines.append((number, line))  # a kilometre off: no printer's move
                break
            moves += 1
            x0, y0, z0 = pos
            x1 = x0 if px is None else ((x0 if x0 == x0 else 0.0) + px if rel_xyz else px)
            y1 = y0 if py is None else ((y0 if y0 == y0 else 0.0) + py if rel_xyz else py)
            z1 = z0 if pz is None else ((z0 if z0 == z0 else 0.0) + pz if rel_xyz else pz)
            de = 0.0
            if pe is not None:
                de = pe if rel_e else pe - e_abs
                e_abs = e_abs + pe if rel_e else pe
            moved_xy = (x1 != x0 or y1 != y0) and (
                abs(x1 - x0) > GCODE_MIN_SEGMENT or abs(y1 - y0) > GCODE_MIN_SEGMENT
            )  # NaN compares unequal, so a first move counts as moved; E needs a known start
            known = x0 == x0 and y0 == y0
            # the bounds of every position (NaN: an axis not known yet), compared inline
            if x1 == x1:
                if not x1 >= lo[0]:
                    lo[0] = x1
                if not x1 <= hi[0]:
                    hi[0] = x1
            if y1 == y1:
                if not y1 >= lo[1]:
                    lo[1] = y1
                if not y1 <= hi[1]:
                    hi[1] = y1
            if z1 == z1:
                if not z1 >= lo[2]:
                    lo[2] = z1
                if not z1 <= hi[2]:
                    hi[2] = z1
            if de > 0 and moved_xy and known:
                if paths:
                    arrive()
                pulled = False
                extruded += de
                if layer is not None:
                    # min(e, a, b) and max(e, a, b) of each axis, as Python's min and max
                    # compare (a NaN z0 is passed over), inline
                    for i, a, b in ((0, x0, x1), (1, y0, y1), (2, z0, z1)):
                        m = elo[i]
                        if a < m:
                            m = a
                        if b < m:
                            m = b
                        elo[i] = m
                        m = ehi[i]
                        if a > m:
                            m = a
                        if b > m:
                            m = b
                        ehi[i] = m
                    layer.extruded += de
                    if math.isnan(layer.z):
                        layer.z = float(z1)
                        layer.height = layer.z - prev_z
                        area_f = math.pi * (filament_diameter or 1.75) ** 2 / 4.0
                    if paths:
                        if not run_xy or run_kind != kind or run_z != z1 or run_xy[-1] != (x0, y0):
                            flush()
                            run_xy = [(x0, y0)]
                            run_kind, run_z = kind, z1
                        run_xy.append((x1, y1))
                        run_e.append(de)
            elif moved_xy or de < 0 or z1 != z0:
                if de < 0 and not moved_xy:
                    retractions += 1
                    pulled = True
                if paths and moved_xy and layer is not None:
                    if not trip:
                        trip = [(x0, y0)] if known else []
                        trip_layer = layer
                    trip.append((x1, y1))
                flush()
            pos = [x1, y1, z1]
        if cmd == "G1" or cmd == "G0":
            continue
        if cmd == "G90":
            rel_xyz = False
        elif cmd == "G91":
            rel_xyz = True
        elif cmd == "M82":
            rel_e = False
        elif cmd == "M83":
            rel_e = True
        elif cmd == "G92":
            if "E" in p:
                e_abs = p["E"]
            for i, axis in enumerate("XYZ"):
                if axis in p:
                    pos[i] = p[axis]
        elif cmd == "G28":
            axes = [i for i, a in enumerate("XYZ") if a in p] or [0, 1, 2]
            for i in axes:
                pos[i] = 0.0
        elif cmd in ("M104", "M109", "M140", "M190") and ("S" in p or "R" in p):
            out.temperatures.append((cmd, p.get("S", p.get("R", 0.0))))
    out.lines, out.moves, out.retractions, out.extruded = number, moves, retractions, extruded
    flush()
    if paths:
        arrive()
    nan = math.nan
    out.bounds = np.array([lo, hi]) if lo[0] != math.inf else np.full((2, 3), nan)
    out.bounds[np.isinf(out.bounds)] = nan
    out.extrusion_bounds = np.array([elo, ehi])
    out.extrusion_bounds[np.isinf(out.extrusion_bounds)] = nan
    return out


def read_gcode(
    path: str | _FsPath, *, paths: bool = True, filament_diameter: float | None = None
) -> GcodeRead:
    """Read a G-code file (see :func:`parse_gcode`)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        return parse_gcode(f, paths=paths, filament_diameter=filament_diameter)


def read_header(path: str | _FsPath, *, lines: int = 40) -> dict[str, str]:
    """The ``; key = value`` comments among the first *lines* lines of a G-code file (as
    :attr:`GcodeRead.header`: the first of a key wins), without reading the rest."""
    out: dict[str, str] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for _, line in zip(range(lines), f, strict=False):
            m = _HEADER.match(line)
            if m and m.group(1) not in out:
                out[m.group(1)] = m.group(2)
    return out
