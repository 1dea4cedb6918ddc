"""The safety envelope: refuse a job before a single line is written or sent.

Two kinds of check:

- **Up front** (:func:`check_job`): from the placed solid's points and the layer heights, every
  printed position lies in the printer's build volume (beads lie inside the sections, and the
  sections inside the solid), z-hops included; every temperature of the material is within the
  printer's limits; and the start G-code (from power-on) and the end G-code (from the top of
  the part) pass :class:`CommandChecker`. This needs no slicing, so streaming can start at once.
- **Per command** (:class:`CommandChecker`): what a Marlin 2.1 printer will physically do with
  each command, for a print host to check every line before it sends it (``print-now`` runs it
  over a whole file before the port is opened, then again as it streams). It follows the
  commands with a :class:`~fabpore.machine.MachineState` of its own (Marlin's workspace offset
  included) and raises :class:`~fabpore.errors.SafetyError` for:

  - **a move** (``G0``/``G1``) whose end, in the printer's own (physical) coordinates, lies
    outside the build volume ``[min_xy, build_volume]`` (Z from 0). ``G92`` sets the logical
    position without moving (physical = logical + offset) and ``G28`` clears the offset of the
    axes it homes, as Marlin does. Where a ``G28`` that homes Z leaves X and Y depends on the
    build: at their endstops (0), or at the bed's centre with ``Z_SAFE_HOMING`` (on in most
    configurations with a probe); until an absolute X and Y move puts the head in one place,
    every move is checked from both (:attr:`CommandChecker.safe_homed`), so that a relative
    move from the centre cannot leave the bed unnoticed.
  - **an arc** (``G2`` clockwise, ``G3`` counter-clockwise; Marlin 2.1 builds ``ARC_SUPPORT`` by
    default) any part of which leaves the volume: the centre from ``I``/``J``, or from ``R`` when
    ``R`` has a value (Marlin's rule: the shorter arc for R > 0, the longer for R < 0, the chord's
    midpoint when |R| is less than half the chord); a full circle when the arc ends where it
    starts (or ``P`` asks for circles); the axis-aligned extremes it passes; a helix's Z from
    start to end. An arc with neither ``I``/``J`` nor ``R``, ``I0 J0``, ``R0`` or ``R`` ending at
    its start is refused: Marlin reports bad arc parameters and does not move.
  - **what the checker could not follow**, so that no later move could be checked: ``G5``
    (Bézier curves: ``BEZIER_CURVE_SUPPORT`` is off by default, so whether and where the head
    goes depends on the build), ``G6``, ``G20`` (inches), ``G38``, ``G53``–``G59``, ``G61``,
    ``M290``, ``M428``, ``M92`` and ``M206`` with an axis, a subcode of a checked command
    (``G92.1``), an arc after ``G18``/``G19`` (another plane), a parameter given twice (Marlin
    builds differ on which one counts).
  - **a heater target over the printer's limit** (:class:`~fabpore.machine.Limits`), each from
    Marlin 2.1's G-codes that set one: the hotend's from ``M104``/``M109`` ``S``, ``R`` and
    ``B`` (AUTOTEMP's maximum), ``M303 E0``… (PID autotune; ``S``, by default Marlin's 180 °C),
    ``M145 H`` (a material preset), ``M86 E`` (the idle temperature), ``G26 H``; the bed's from
    ``M140``/``M190`` ``S`` and ``R``, ``M303 E-1`` (default 70 °C), ``M145 B``, ``M86 B``,
    ``G26 B``; a chamber's from ``M141``/``M191`` ``S`` and ``R`` and ``M303 E-2`` (default
    35 °C). Printer profiles declare no heated chamber, so its limit is 0: only switching it off
    passes. The bed's limit is not used for it: a bed's rating says nothing of what an
    enclosure, its frame and electronics stand. ``M42`` and ``M43 T`` with ``I`` (Marlin's pin
    protection off: a heater pin driven directly) are refused too.

  Temperatures are read as °C; under ``M149 F`` or ``K`` (``TEMPERATURE_UNITS_SUPPORT``, off by
  default) the same number is a lower temperature, so the check errs on the safe side.

Both raise :class:`~fabpore.errors.SafetyError` naming the layer or line and by how much.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence
from typing import NoReturn

import numpy as np

from fabpore.constants import SAFETY_SLACK
from fabpore.errors import SafetyError
from fabpore.machine import (
    TAU,
    Limits,
    MachineState,
    arc_centre,
    arc_turn,
    parameters,
    split_command,
    strip_command,
)
from fabpore.profiles import MaterialProfile, PrinterProfile


def check_temperatures(printer: PrinterProfile, material: MaterialProfile) -> None:
    """Refuse a material hotter than the printer allows.

    Raises
    ------
    SafetyError
        Naming the material key, the value and the excess in °C.
    """
    for key, limit in (
        ("hotend_temp", printer.max_hotend_temp),
        ("first_layer_hotend_temp", printer.max_hotend_temp),
        ("bed_temp", printer.max_bed_temp),
        ("first_layer_bed_temp", printer.max_bed_temp),
    ):
        value = getattr(material, key)
        if value > limit:
            what = "hotend" if "hotend" in key else "bed"
            raise SafetyError(
                f"material {material.name}: {key}",
                f"{value:g} °C exceeds printer {printer.name}'s maximum {what} temperature "
                f"{limit:g} °C by {value - limit:g} °C",
            )


def _mm(v: float) -> str:
    """A length for a message: µm precision, or 4 significant digits when it is absurd."""
    return f"{v:.3f}" if abs(v) < 1e9 else f"{v:.4g}"


def check_placement(
    points: np.ndarray,
    layer_tops: np.ndarray,
    printer: PrinterProfile,
    *,
    lift: float = 0.0,
    where: str = "part",
) -> None:
    """Refuse a placed solid that reaches outside the build volume.

    Parameters
    ----------
    points : (N, 3) float
        The placed solid's points (bed coordinates, z ≥ 0 on the bed).
    layer_tops : (L,) float
        Nozzle height of each layer, ascending.
    printer : PrinterProfile
    lift : float
        Z-hop, mm (the nozzle rises this much above the top layer).
    where : str
        Named in the error (the part).

    Raises
    ------
    SafetyError
        Naming the first layer that leaves the volume, the axis and by how much.
    """
    bx, by, bz = printer.build_volume
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tops = np.asarray(layer_tops, dtype=np.float64)
    if not (np.isfinite(pts).all() and np.isfinite(tops).all()):
        raise SafetyError(where, "the placed part has coordinates that are not finite (NaN or ∞)")
    worst: tuple[int, str] | None = None
    if len(tops) and tops[-1] + lift > bz + SAFETY_SLACK:
        k = int(np.searchsorted(tops + lift, bz + SAFETY_SLACK, side="right"))
        z = tops[k] + lift
        worst = (
            k,
            f"Z {z:.3f} is above the build height {bz:g} mm by {z - bz:.3f} mm "
            f"(the top layer by {tops[-1] + lift - bz:.3f} mm)",
        )
    slack = SAFETY_SLACK
    for axis, hi in ((0, bx), (1, by)):
        c = pts[:, axis]
        for bad, text in (
            (c < -slack, lambda v, a=axis: f"{'XY'[a]} {_mm(v)} is below 0 by {_mm(-v)} mm"),
            (
                c > hi + slack,
                lambda v, a=axis, h=hi: (
                    f"{'XY'[a]} {_mm(v)} is beyond the bed's {h:g} mm by {_mm(v - h)} mm"
                ),
            ),
        ):
            if not bad.any():
                continue
            # the first layer whose section reaches the offending region
            z_bad = pts[bad, 2].min()
            k = min(int(np.searchsorted(tops, z_bad, side="left")), max(len(tops) - 1, 0))
            vals = c[bad]
            extreme = float(vals.min() if vals.min() < 0 else vals.max())
            msg = text(extreme)
            if worst is None or k < worst[0]:
                worst = (k, msg)
    if worst is not None:
        k, msg = worst
        raise SafetyError(
            f"{where}: layer {k}",
            f"{msg} (build volume {bx:g} × {by:g} × {bz:g} mm of printer {printer.name})",
        )


def check_job(
    points: np.ndarray,
    layer_tops: np.ndarray,
    printer: PrinterProfile,
    material: MaterialProfile,
    *,
    lift: float = 0.0,
    fixed_lines: Sequence[str] = (),
    end_lines: Sequence[str] = (),
    where: str = "part",
) -> None:
    """Every up-front check: temperatures, placement, and the fixed (start/end) G-code.

    Parameters
    ----------
    points : (N, 3) float
        The placed solid's points.
    layer_tops : (L,) float
        Nozzle height of each layer.
    printer, material : profiles
    lift : float
        Z-hop, mm.
    fixed_lines : sequence of str
        The rendered start G-code (checked from power-on, the position unknown).
    end_lines : sequence of str
        The rendered end G-code, checked from where the print leaves the head: absolute
        positioning at the top layer's height over the middle of the part (a relative lift
        at the end of a part that reaches the build height goes past it).
    where : str
        The part, named in errors.
    """
    check_temperatures(printer, material)
    check_placement(points, layer_tops, printer, lift=lift, where=where)
    for name, lines in (("start", fixed_lines), ("end", end_lines)):
        checker = CommandChecker.for_printer(printer)
        if name == "end":
            pts = np.asarray(points, dtype=np.float64)
            c = (pts[:, :2].min(axis=0) + pts[:, :2].max(axis=0)) / 2 if len(pts) else (0, 0)
            top = float(layer_tops[-1]) if len(layer_tops) else 0.0
            checker.check_all(["G90", f"G1 X{c[0]:.6f} Y{c[1]:.6f} Z{top:.6f}"])
            checker.line = 0
        try:
            checker.check_all(lines)
        except SafetyError as e:
            raise SafetyError(f"{where}: {name} G-code {e.where}", e.what) from None


#: Marlin 2.1's default targets of ``M303`` without ``S`` (``PREHEAT_1_TEMP_*``): heater id
#: (``E``) → (heater, °C); every id from 0 up is a hotend.
_AUTOTUNE = {-2: ("chamber", 35.0), -1: ("bed", 70.0)}
_AUTOTUNE_HOTEND = 180.0

_HOTEND_TARGETS = (
    ("S", "hotend", ""),
    ("R", "hotend", ""),
    ("B", "hotend", " (AUTOTEMP's maximum)"),
)
_BED_TARGETS = (("S", "bed", ""), ("R", "bed", ""))
_CHAMBER_TARGETS = (("S", "chamber", ""), ("R", "chamber", ""))
#: Command → (parameter, heater, what the parameter is) of every heater target it sets.
_TARGETS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "M104": _HOTEND_TARGETS,
    "M109": _HOTEND_TARGETS,
    "M140": _BED_TARGETS,
    "M190": _BED_TARGETS,
    "M141": _CHAMBER_TARGETS,
    "M191": _CHAMBER_TARGETS,
    "M145": (("H", "hotend", " (a material preset)"), ("B", "bed", " (a material preset)")),
    "M86": (("E", "hotend", " (the idle temperature)"), ("B", "bed", " (the idle temperature)")),
    "G26": (("H", "hotend", " (mesh validation)"), ("B", "bed", " (mesh validation)")),
}

_CNC_SYSTEM = "(a CNC coordinate system) is refused: fabpore follows G92's workspace offset only"
#: Commands after which the checker would no longer know where the head is → why.
_UNFOLLOWED: dict[str, str] = {
    "G5": (
        "(a Bézier curve) is refused: Marlin's BEZIER_CURVE_SUPPORT is off by default, so "
        "whether and where the head moves depends on the firmware build"
    ),
    "G6": "(direct stepping) is refused: it moves by raw steps, which fabpore cannot check",
    "G20": "(inch units) is refused: fabpore checks millimetre G-code only",
    "G38": "(a probe move) is refused: the head stops wherever the probe triggers",
    **{f"G{n}": _CNC_SYSTEM for n in range(53, 60)},
    "G61": "(return to a saved position) is refused: fabpore does not follow saved positions",
    "M290": "(babystepping) is refused: it shifts the nozzle where fabpore cannot follow it",
    "M428": "(home offsets from the position) is refused: set home offsets on the printer",
}
#: Commands refused when they name an axis → why.
_AXIS_SETTINGS: dict[str, str] = {
    "M92": "(steps per mm) is refused: it changes how far every later move goes",
    "M206": "(home offsets) is refused: set home offsets on the printer, not in a job",
}
_PLANES = {"G17": "XY", "G18": "ZX", "G19": "YZ"}
_LETTER = re.compile(r"[A-Z]")
#: ``N<number> <command>*<checksum>`` as a file may carry it: the command.
_NUMBERED = re.compile(r"[Nn]\s*\d+\s*(.*?)\s*(?:\*\d*)?$")

Handler = Callable[["CommandChecker", str, dict[str, float], str], None]


def arc_extent(
    start: tuple[float, float],
    end: tuple[float, float],
    centre: tuple[float, float],
    clockwise: bool,
    *,
    full: bool = False,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The X and Y ranges ``(lo, hi)`` an arc covers, as Marlin moves along it.

    Marlin keeps the radius from the centre to the start and turns (:func:`arc_turn`; a
    whole circle when *full*) until it faces the end, then goes straight to the end, which may
    lie off the circle. The ranges hold the start, the end, the arc's last point on the circle
    and every axis-aligned extreme the turn passes; Marlin's chords lie within them.

    Examples
    --------
    >>> (xlo, xhi), (ylo, yhi) = arc_extent((5.0, 100.0), (5.0, 120.0), (5.0, 110.0), True)
    >>> round(xlo, 6), round(xhi, 6), round(ylo, 6), round(yhi, 6)
    (-5.0, 5.0, 100.0, 120.0)
    """
    cx, cy = centre
    r = math.hypot(start[0] - cx, start[1] - cy)
    a0 = math.atan2(start[1] - cy, start[0] - cx)
    turn = TAU if full else arc_turn(start, end, centre, clockwise)
    a1 = a0 + turn
    angles = [a1]
    quarter = math.pi / 2
    k = math.ceil(min(a0, a1) / quarter)
    while k * quarter <= max(a0, a1):
        angles.append(k * quarter)
        k += 1
    xs = [start[0], end[0], *(cx + r * math.cos(a) for a in angles)]
    ys = [start[1], end[1], *(cy + r * math.sin(a) for a in angles)]
    return (min(xs), max(xs)), (min(ys), max(ys))


class CommandChecker:
    """A per-command safety check for a print host (see the module docstring).

    Parameters
    ----------
    limits
        The printer's build volume, reach and temperature limits.

    Attributes
    ----------
    state : MachineState
        The state after the commands checked so far (refused ones are not applied).
    plane : str
        The arc plane ``G17``/``G18``/``G19`` chose: ``"XY"``, ``"ZX"`` or ``"YZ"``.
    line : int
        Commands checked so far (named in errors; a :class:`~fabpore.host.job.Job` puts its
        own line and layer instead).

    Examples
    --------
    >>> c = CommandChecker(Limits((220.0, 220.0, 250.0), 275.0, 110.0))
    >>> c.check_all(["G28", "G1 Z5", "G92 Z0", "G1 Z240"])
    >>> c.check("G1 Z249")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fabpore.errors.SafetyError: line 5: Z 254 is beyond the build volume's 250 by 4 mm ...
    """

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.state = MachineState()
        self.plane = "XY"
        self.line = 0
        self._lo = (limits.min_xy[0], limits.min_xy[1], 0.0)
        self._hi = limits.build_volume
        #: The state on a printer that homes Z at the bed's centre (``Z_SAFE_HOMING``: a
        #: ``G28`` that homes Z leaves X and Y there, not at 0), while it differs from
        #: :attr:`state`; every move is checked in both.
        self.safe_homed: MachineState | None = None

    @classmethod
    def for_printer(cls, printer: object) -> CommandChecker:
        """The checker of a printer profile (:meth:`Limits.from_printer`)."""
        return cls(Limits.from_printer(printer))

    def check(self, command: str) -> None:
        """Check one command (a raw line is stripped of its comment first), then follow it.

        Raises
        ------
        SafetyError
            When the command could take the head out of the build volume, set a heater above
            its limit, or leave the checker unable to follow what comes next.
        """
        self.line += 1
        text = strip_command(command)
        if text[:1] in ("N", "n"):  # a line number (and checksum) the file carried: its command
            m = _NUMBERED.match(text)
            if m is not None:
                text = m.group(1)
        alt = self.safe_homed
        if text.startswith(("G1 ", "G0 ")) and text.isupper():  # most of a job
            pairs = parameters(text[3:])
            p = self._unique(text[:2], pairs)
            self._check_end(p)
            self.state.move(pairs)
            if alt is not None:
                self._check_end(p, alt)
                alt.move(pairs)
                self._merge()
            return
        if text[:1] not in ("G", "M", "g", "m"):
            return
        code, sub, rest = split_command(text)
        handler = _HANDLERS.get(code)
        if handler is not None:
            if sub is not None and code not in _UNFOLLOWED:
                self._refuse(f"{code}.{sub} is refused: fabpore does not follow {code}'s subcodes")
            handler(self, code, self._params(code, rest), rest)
        if sub is None:
            self.state.update(code, rest)
            if alt is not None:
                alt.update(code, rest)
            if code == "G28":
                self._home_safely(rest)
            if self.safe_homed is not None:
                self._merge()

    def check_all(self, lines: Iterable[str]) -> None:
        """Check every line of *lines*."""
        for line in lines:
            self.check(line)

    # ------------------------------------------------------------------ helpers

    def _states(self) -> Iterable[MachineState]:
        """The states a move is checked in: :attr:`state`, and :attr:`safe_homed` if any."""
        return (self.state,) if self.safe_homed is None else (self.state, self.safe_homed)

    def _home_safely(self, rest: str) -> None:
        """After a ``G28`` that homes Z: the state where X and Y are at the bed's centre."""
        if "Z" not in rest and any(k in rest for k in "XY"):
            return  # X and/or Y alone: homed where they are homed anyway
        alt = self.state.copy()
        cx, cy = self._safe_point()
        alt.x, alt.y = cx - alt.offset[0], cy - alt.offset[1]
        self.safe_homed = alt

    def _safe_point(self) -> tuple[float, float]:
        """Marlin's default ``Z_SAFE_HOMING_X_POINT`` / ``Y_POINT``: the bed's centre."""
        return self._hi[0] / 2, self._hi[1] / 2

    def _merge(self) -> None:
        """Forget :attr:`safe_homed` once both states have the head in the same place."""
        a, b = self.state, self.safe_homed
        if b is not None and a.x == b.x and a.y == b.y and a.offset == b.offset:
            self.safe_homed = None

    def _refuse(self, what: str) -> NoReturn:
        raise SafetyError(f"line {self.line}", what)

    def _params(self, code: str, rest: str) -> dict[str, float]:
        return self._unique(code, parameters(rest))

    def _unique(self, code: str, pairs: list[tuple[str, float]]) -> dict[str, float]:
        """The parameters as a mapping; a letter given twice is refused."""
        p = dict(pairs)
        if len(p) < len(pairs):
            letters = [k for k, _ in pairs]
            twice = sorted({k for k in letters if letters.count(k) > 1})
            self._refuse(
                f"{code} gives {' and '.join(twice)} more than once (Marlin builds differ on "
                "which value counts)"
            )
        return p

    def _outside(self, i: int, v: float) -> str | None:
        """Why physical coordinate *v* of axis *i* is out of the volume, or ``None``."""
        k = "XYZ"[i]
        lo, hi = self._lo[i], self._hi[i]
        if not math.isfinite(v):
            return f"{k} {v:g} is not a finite number"
        if v < lo - SAFETY_SLACK:
            return f"{k} {v:g} is below the build volume's {lo:g} by {lo - v:g} mm"
        if v > hi + SAFETY_SLACK:
            return f"{k} {v:g} is beyond the build volume's {hi:g} by {v - hi:g} mm"
        return None

    def _check_end(self, p: dict[str, float], st: MachineState | None = None) -> list[float]:
        """Refuse a move whose end leaves the volume; its physical end (X, Y, Z) otherwise.

        Only the axes the move names are checked: the others stay where they were. *st*: the
        state to check it in (default :attr:`state`).
        """
        st = self.state if st is None else st
        offset = st.offset
        logical = st.logical
        end = list(st.physical)
        lo, hi = self._lo, self._hi
        for i, k in enumerate("XYZ"):
            v = p.get(k)
            if v is None:
                continue
            if not st.absolute:
                v += logical[i]
            x = v + offset[i]
            end[i] = x
            if not lo[i] - SAFETY_SLACK <= x <= hi[i] + SAFETY_SLACK:  # NaN too
                self._refuse_end(i, x, v, st)
        return end

    def _refuse_end(self, i: int, x: float, logical: float, st: MachineState) -> NoReturn:
        why = self._outside(i, x) or f"{'XYZ'[i]} {x:g} is outside the build volume"
        off = st.offset[i]
        if off:
            why += f" (the job's {'XYZ'[i]}{logical:g}, shifted {off:+g} mm by G92)"
        self._refuse(why + self._safe_note(st))

    def _safe_note(self, st: MachineState) -> str:
        """What a refusal in :attr:`safe_homed` adds to the reason (nothing in :attr:`state`)."""
        if st is self.state:
            return ""
        cx, cy = self._safe_point()
        return (
            f" on a printer that homes Z at the bed's centre (Z_SAFE_HOMING: G28 leaves the "
            f"head at X{cx:g} Y{cy:g}); give an absolute X and Y after G28"
        )

    def _limit(self, heater: str) -> float:
        lim = self.limits
        if heater == "hotend":
            return lim.max_hotend
        return lim.max_bed if heater == "bed" else lim.max_chamber

    def _check_target(self, shown: str, value: float, heater: str) -> None:
        """Refuse a heater target (*shown* as the command gave it) over the heater's limit."""
        limit = self._limit(heater)
        if not math.isfinite(value):
            self._refuse(f"{shown} is not a finite temperature")
        if value <= limit:
            return
        if heater == "chamber" and limit <= 0:
            name = f"printer {self.limits.name}'s" if self.limits.name else "the printer's"
            self._refuse(
                f"{shown} heats a chamber, and {name} profile sets no chamber temperature "
                "limit: only 0 (off) is allowed"
            )
        self._refuse(
            f"{shown} exceeds the maximum {heater} temperature {limit:g} °C by {value - limit:g} °C"
        )

    # ------------------------------------------------------------------ handlers

    def _move(self, code: str, p: dict[str, float], rest: str) -> None:
        for st in self._states():
            self._check_end(p, st)

    def _arc(self, code: str, p: dict[str, float], rest: str) -> None:
        if self.plane != "XY":
            self._refuse(
                f"{code} in the {self.plane} plane (G18/G19) is refused: fabpore checks arcs "
                "in the XY plane only"
            )
        for st in self._states():
            self._check_arc(code, p, st)

    def _check_arc(self, code: str, p: dict[str, float], st: MachineState) -> None:
        clockwise = code == "G2"
        sx, sy, _ = st.physical
        ex, ey, _ = self._check_end(p, st)  # the end, and a helix's Z, which moves linearly
        try:
            centre = arc_centre(p, (sx, sy), (ex, ey), clockwise)
        except ValueError as e:
            self._refuse(f"{code} {e}")
        full = p.get("P", 0.0) >= 1  # ARC_P_CIRCLES: whole turns first
        extent = arc_extent((sx, sy), (ex, ey), centre, clockwise, full=full)
        radius = math.hypot(sx - centre[0], sy - centre[1])
        for i, (lo, hi) in enumerate(extent):
            for v in (lo, hi):
                why = self._outside(i, v)
                if why is not None:
                    self._refuse(
                        f"{code} arc leaves the build volume: {why} (centre X{centre[0]:g} "
                        f"Y{centre[1]:g}, radius {radius:g} mm)" + self._safe_note(st)
                    )

    def _targets(self, code: str, p: dict[str, float], rest: str) -> None:
        for letter, heater, what in _TARGETS[code]:
            if letter in p:
                self._check_target(f"{code} {letter}{p[letter]:g}{what}", p[letter], heater)

    def _autotune(self, code: str, p: dict[str, float], rest: str) -> None:
        e = p.get("E", 0.0)
        index = int(e)  # Marlin's intval: the integer part
        if index >= 0:
            heater, default, name = "hotend", _AUTOTUNE_HOTEND, f"hotend {index}"
        elif index in _AUTOTUNE:
            heater, default = _AUTOTUNE[index]
            name = f"the {heater}"
        else:
            self._refuse(
                f"{code} E{e:g} is not a heater Marlin tunes (E0… hotends, E-1 the bed, "
                "E-2 the chamber)"
            )
        value = p.get("S", default)
        note = "" if "S" in p else ", at Marlin's default target"
        self._check_target(
            f"{code} E{index} S{value:g} (PID autotune of {name}{note})", value, heater
        )

    def _pins(self, code: str, p: dict[str, float], rest: str) -> None:
        letters = set(_LETTER.findall(rest))
        unprotected = "I" in letters and p.get("I", 1.0) != 0
        if unprotected and (code == "M42" or "T" in letters):
            self._refuse(
                f"{code} with I is refused: it turns Marlin's pin protection off and could "
                "drive a heater directly"
            )

    def _unfollowed(self, code: str, p: dict[str, float], rest: str) -> None:
        self._refuse(f"{code} {_UNFOLLOWED[code]}")

    def _axis_setting(self, code: str, p: dict[str, float], rest: str) -> None:
        if any(k in rest for k in "XYZ"):
            self._refuse(f"{code} {_AXIS_SETTINGS[code]}")

    def _set_plane(self, code: str, p: dict[str, float], rest: str) -> None:
        self.plane = _PLANES[code]

    def _set_position(self, code: str, p: dict[str, float], rest: str) -> None:
        """``G92``: nothing moves; its parameters were checked for repeats."""


_HANDLERS: dict[str, Handler] = {
    "G0": CommandChecker._move,
    "G1": CommandChecker._move,
    "G2": CommandChecker._arc,
    "G3": CommandChecker._arc,
    "G92": CommandChecker._set_position,
    "M303": CommandChecker._autotune,
    "M42": CommandChecker._pins,
    "M43": CommandChecker._pins,
    **dict.fromkeys(_TARGETS, CommandChecker._targets),
    **dict.fromkeys(_UNFOLLOWED, CommandChecker._unfollowed),
    **dict.fromkeys(_AXIS_SETTINGS, CommandChecker._axis_setting),
    **dict.fromkeys(_PLANES, CommandChecker._set_plane),
}
