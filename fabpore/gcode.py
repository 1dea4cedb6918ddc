"""Marlin G-code from layer plans: a pure generator of lines, no file I/O.

The writer turns :class:`~fabpore.paths.LayerPlan` objects into lines (without newlines):
absolute XYZ (G90), relative (M83) or absolute (M82) E as the printer profile says,
``;LAYER:k`` and ``;Z:z`` before each layer (and ``;DROPPED:a mm2`` when the toolpath stage
dropped features narrower than the printable width), ``;TYPE:kind`` before each run of beads
of one kind (kinds of :data:`fabpore.paths.BEAD_KINDS`). Between beads it travels; a travel
that leaves the layer's region (the straight segment is not covered by the region, a shapely
test) and is at least ``retraction.min_travel`` long retracts, and hops by ``retraction.lift``
when that is set; a travel inside the part never retracts. A plan made with
``travel = "comb"`` carries routes inside the part for the travels between beads of one island
(:attr:`~fabpore.paths.LayerPlan.via`): such a travel that would retract follows its route
instead (a ``G0`` to each of its vertices, the first with the travel feed rate), without
retraction or hop; its time is that of the route's segments (junction deviation at its
turns).

Extrusion follows PrusaSlicer's flow model: a bead of width *w* and height *h* has the
cross-section ``h · (w − h(1 − π/4))`` mm², so a segment of length *L* feeds
``L · area · flow / (π d²/4)`` mm of filament of diameter *d*.

The writer's position, feed rate, E and retraction state live in one local
:class:`_Head` inside :func:`body_lines`; the only thing shared with the caller is the
:class:`GcodeStats` it passes in, which the writer fills in as it goes (totals for the header
or footer). Output is deterministic: the same plans and profiles give the same bytes.

Numbers are compact: X/Y/Z with 3 decimals, E with 5, F as integers, trailing zeros removed
(``X100.5``, ``Z0.2``, ``E0.03385``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from fabpore._version import __version__
from fabpore.constants import GCODE_FAN_JOIN, GCODE_MIN_SEGMENT
from fabpore.machine import fmt, nozzle_park_z
from fabpore.paths import BEAD_KINDS, FlatBeads, LayerPlan, flat_beads
from fabpore.printspec import MIN_PRINT_SPEED, Pause
from fabpore.profiles import (
    MaterialProfile,
    PrinterProfile,
    Retraction,
    effective_retraction,
    render_template,
)

#: The junction deviation ``M205 J`` Marlin takes (mm; outside, ``Error:?J out of range``).
JD_MIN, JD_MAX = 0.01, 0.3

#: Cross-section shape factor of PrusaSlicer's flow model: area = h (w − h · FLOW_SHAPE).
FLOW_SHAPE = 1.0 - math.pi / 4.0

#: Header keys written as ``; key = value`` (read back by :mod:`fabpore.gcodeio`).
HEADER_KEYS = (
    "layers",
    "layer_height",
    "first_layer_height",
    "line_width",
    "filament_diameter",
    "relative_e",
    "estimated printing time",
    "estimated printing time [s]",
    "filament used [mm]",
    "filament used [cm3]",
    "sliced area [mm2]",
    "dropped area [mm2]",
)

_INT_TABLE = 4096


def cross_section(height: float, width: np.ndarray | float) -> np.ndarray | float:
    """Bead cross-section in mm²: ``h · (w − h(1 − π/4))`` (a rectangle with round ends).

    Parameters
    ----------
    height : float
        Layer height h, mm.
    width : float or (s,) float
        Bead width(s) w, mm.
    """
    return height * (width - height * FLOW_SHAPE)


def width_from_area(height: float, area: np.ndarray | float) -> np.ndarray | float:
    """Inverse of :func:`cross_section`: the width that gives *area* at *height*."""
    return area / height + height * FLOW_SHAPE


def fan_duty(layer_time: float, fan: float, fan_max: float, below: float, slowdown: float) -> float:
    """The part-cooling fan's duty (0..1) for a layer of *layer_time* s (PrusaSlicer's rule).

    A layer at least *below* s long runs at *fan*; one shorter than *slowdown* s (the minimum
    layer time, which slows it down too) at *fan_max*; in between, in proportion, *fan_max* at
    *slowdown* to *fan* at *below*. *below* = 0: always *fan*.

    Examples
    --------
    >>> fan_duty(30.0, 0.3, 0.5, 20.0, 5.0), fan_duty(2.0, 0.3, 0.5, 20.0, 5.0)
    (0.3, 0.5)
    >>> round(fan_duty(12.5, 0.3, 0.5, 20.0, 5.0), 6)
    0.4
    """
    if below <= 0 or layer_time >= below:
        return fan
    if layer_time < slowdown:
        return fan_max
    t = (layer_time - slowdown) / (below - slowdown)
    return t * fan + (1.0 - t) * fan_max


def format_hms(seconds: float) -> str:
    """``5025`` → ``'1h23m45s'``; ``59`` → ``'59s'``."""
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    if h:
        return f"{h}h{m:02d}m{sec:02d}s"
    if m:
        return f"{m}m{sec:02d}s"
    return f"{sec}s"


@dataclass(frozen=True)
class GcodeSettings:
    """What the writer needs besides the plans.

    Attributes
    ----------
    printer, material : profiles
    layers : int
        Number of layers that will be printed (written in the header).
    layer_height, first_layer_height, line_width : float
        The slicing settings (for the header and templates), mm.
    print_max_z : float
        Top of the print, mm (for end G-code templates).
    title : str
        Named in the header (design and part).
    slicer : {"solid", "layers"}
        Where the sections came from; the header names ``layers`` (the default, solid,
        leaves the header as it always was).
    travel : {"straight", "comb"}
        The plans' travels; the header names ``comb`` (the default leaves it as it was).
    overhang_speed : float or None
        Perimeter and thin-wall segments that overhang the layer below (their mid-point
        outside its section: more than half the bead over air) print at most this fast,
        mm/s; None: as any other.
    min_layer_time : float
        Cooling: a layer whose estimated time is shorter than this (s) has its extruding moves
        slowed by one factor until it takes that long (0: never; see :func:`body_blocks`).
    min_print_speed : float
        The slowdown takes no move below this speed, mm/s (slower ones stay as they are).
    elephant_foot : float
        The first layer's compensation the plans were made with, mm (the header names it).
    objects : tuple of (str, float, float, float, float)
        The job's objects when it prints several (``--realizations``): each one's name and XY
        footprint ``(xmin, ymin, xmax, ymax)`` on the bed. Each layer's beads of an object are
        labelled as PrusaSlicer labels them for OctoPrint's Cancel Objects (``; printing
        object NAME`` before, ``; stop printing object NAME`` after); none: no labels. With
        the printer's ``cancel_objects`` (Marlin's ``CANCEL_OBJECTS``) the firmware is told
        too (see :attr:`firmware_labels`).
    pauses : tuple of (int, Pause)
        Pauses for the printer's user (``--pause-at``), each before the layer of that index
        (:func:`fabpore.pipeline.pause_layers`): see :func:`body_blocks`.
    """

    printer: PrinterProfile
    material: MaterialProfile
    layers: int
    layer_height: float
    first_layer_height: float
    line_width: float
    print_max_z: float
    title: str = ""
    slicer: str = "solid"
    travel: str = "straight"
    overhang_speed: float | None = None
    min_layer_time: float = 0.0
    min_print_speed: float = MIN_PRINT_SPEED
    elephant_foot: float = 0.0
    objects: tuple[tuple[str, float, float, float, float], ...] = ()
    pauses: tuple[tuple[int, Pause], ...] = ()

    @property
    def firmware_labels(self) -> bool:
        """Whether the objects are labelled for the firmware as well (Marlin's ``M486``):
        several objects and a printer built with ``CANCEL_OBJECTS``. Then the start G-code
        ends with ``M486 T<count>``, each label ``; printing object NAME`` comes after
        ``M486 S<its index in objects>`` and each ``; stop printing object NAME`` before
        ``M486 S-1`` (a non-object: travels, the skirt and brim, the end G-code)."""
        return len(self.objects) > 1 and self.printer.cancel_objects

    @property
    def retraction(self) -> Retraction:
        """The printer's retraction with the material's overrides."""
        return effective_retraction(self.printer, self.material)

    def template_env(self) -> dict[str, float]:
        """Variables for the start/end G-code templates."""
        p, m = self.printer, self.material
        return {
            "hotend_temp": m.hotend_temp,
            "bed_temp": m.bed_temp,
            "first_layer_hotend_temp": m.first_layer_hotend_temp,
            "first_layer_bed_temp": m.first_layer_bed_temp,
            "bed_x": p.build_volume[0],
            "bed_y": p.build_volume[1],
            "max_z": p.build_volume[2],
            "print_max_z": self.print_max_z,
            "nozzle_diameter": p.nozzle_diameter,
            "filament_diameter": p.filament_diameter,
            "layer_height": self.layer_height,
            "first_layer_height": self.first_layer_height,
            "travel_feed": p.speeds["travel"] * 60.0,
            "layers": float(self.layers),
        }


@dataclass
class GcodeStats:
    """Totals the writer accumulates; read them once the lines are consumed.

    Attributes
    ----------
    layers : int
        Layers written.
    filament_mm : float
        Filament fed by extruding moves, mm (retractions excluded: they cancel).
    time_s : float
        Estimated printing time, s (acceleration-aware; heating and homing excluded).
    extrusion_length_mm : float
        Length of all extruding moves, mm.
    travel_mm : float
        Length of all travels, mm.
    retractions : int
    combed : int
        Travels routed inside the part (that would have retracted).
    overhang_mm : float
        Extrusion slowed down as overhanging (``overhang_speed``), mm.
    slowed_layers : int
        Layers slowed down for cooling (``min_layer_time``).
    slowed_s : float
        The time that slowdown added, s.
    fan_layers : int
        Layers whose fan ran faster than the material's ``fan`` for being short
        (``fan_below_layer_time``).
    overhang_fan_runs : int
        Runs of extrusion over air printed with the material's ``overhang_fan``.
    lines : int
        Body lines written.
    pauses : int
        Pauses written (``--pause-at``).
    section_area, dropped_area : float
        Sums over layers, mm².
    dropped_per_layer : list of (int, float)
        Layers that dropped area: (index, mm²).
    """

    layers: int = 0
    filament_mm: float = 0.0
    time_s: float = 0.0
    extrusion_length_mm: float = 0.0
    travel_mm: float = 0.0
    retractions: int = 0
    combed: int = 0
    overhang_mm: float = 0.0
    slowed_layers: int = 0
    slowed_s: float = 0.0
    fan_layers: int = 0
    overhang_fan_runs: int = 0
    lines: int = 0
    pauses: int = 0
    section_area: float = 0.0
    dropped_area: float = 0.0
    dropped_per_layer: list[tuple[int, float]] = field(default_factory=list)

    def filament_cm3(self, filament_diameter: float) -> float:
        """Filament volume, cm³."""
        return self.filament_mm * math.pi * filament_diameter**2 / 4.0 / 1000.0


# --------------------------------------------------------------------------- time estimate


def _move_times(
    lengths: np.ndarray, v: np.ndarray | float, a: float, v_in: np.ndarray, v_out: np.ndarray
) -> np.ndarray:
    """Trapezoidal time of each move, s.

    Parameters
    ----------
    lengths : (s,) float
        Move lengths, mm.
    v : float or (s,) float
        Cruise speed, mm/s.
    a : float
        Acceleration, mm/s².
    v_in, v_out : (s,) float
        Entry and exit speeds, mm/s (each clipped to what the move can reach).
    """
    lo = np.minimum(v_in, v_out)
    hi = np.minimum(np.maximum(v_in, v_out), np.sqrt(lo * lo + 2.0 * a * lengths))
    vin = np.where(v_in <= v_out, lo, hi)
    vout = np.where(v_in <= v_out, hi, lo)
    vp = np.minimum(v, np.sqrt(a * lengths + 0.5 * (vin * vin + vout * vout)))
    vp = np.maximum(vp, 1e-9)
    ramp = (2.0 * vp * vp - vin * vin - vout * vout) / (2.0 * a)
    cruise = np.maximum(lengths - ramp, 0.0)
    return (2.0 * vp - vin - vout) / a + cruise / vp


def junction_speeds(u0: np.ndarray, u1: np.ndarray, a: float, jd: float) -> np.ndarray:
    """Marlin's junction-deviation speed from unit directions *u0* to *u1* ((n, 2) each), mm/s:
    ``v² = a·jd·sin(θ/2) / (1 − sin(θ/2))``, θ the angle between −u0 and u1."""
    cos_theta = -np.einsum("ij,ij->i", u0, u1)
    sin_half = np.sqrt(np.clip(0.5 * (1.0 - cos_theta), 0.0, 1.0))
    with np.errstate(divide="ignore"):
        return np.sqrt(a * jd * sin_half / np.maximum(1.0 - sin_half, 1e-12))


def segment_times(
    d: np.ndarray,
    lengths: np.ndarray,
    v: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    a: float,
    jd: float,
    v_start: np.ndarray | None = None,
    v_end: np.ndarray | None = None,
) -> np.ndarray:
    """Estimated time of each segment of many polylines, each run from a stop to a stop (or
    from *v_start* to *v_end*), s.

    Junction speeds follow Marlin's junction deviation, ``v² = a·jd·sin(θ/2) / (1 − sin(θ/2))``
    at a turn θ, capped by both segments' speeds; each segment is a trapezoid (or triangle)
    between its entry and exit speeds. No look-ahead beyond neighbouring segments.

    Parameters
    ----------
    d : (s, 2) float
        Segment vectors, polylines one after another.
    lengths : (s,) float
        Their lengths (> 0), mm.
    v : (s,) float
        Cruise speed of each segment, mm/s.
    first, last : (s,) bool
        Segments that start / end a polyline (the tool stops there, unless *v_start* /
        *v_end* say otherwise).
    a, jd : float
        Acceleration (mm/s²) and junction deviation (mm).
    v_start, v_end : (s,) float, optional
        The speed at a polyline's start (read at its first segment) and end (at its last):
        where it flows on from a move before it or into one after it. Default 0.

    Returns
    -------
    (s,) float64
        The polylines' time is their sum.
    """
    if len(lengths) == 0:
        return np.zeros(0)
    u = d / lengths[:, None]
    vj = junction_speeds(u[:-1], u[1:], a, jd)
    vj = np.minimum(vj, np.minimum(v[:-1], v[1:]))  # junction before segment i+1
    v_in = np.concatenate([[0.0], vj])
    v_in[first] = 0.0 if v_start is None else np.minimum(v_start[first], v[first])
    v_out = np.concatenate([vj, [0.0]])
    v_out[last] = 0.0 if v_end is None else np.minimum(v_end[last], v[last])
    return _move_times(lengths, v, a, v_in, v_out)


def stop_to_stop_time(length: np.ndarray, v: float, a: float) -> np.ndarray:
    """Time of each straight move from a stop to a stop (trapezoid or triangle), s.

    Parameters
    ----------
    length : (n,) float
        Move lengths, mm.
    v, a : float
        Cruise speed (mm/s) and acceleration (mm/s²).

    Returns
    -------
    (n,) float64
    """
    length = np.asarray(length, dtype=np.float64)
    # a triangle where the move never reaches v
    return np.where(length <= v * v / a, 2.0 * np.sqrt(length / a), length / v + v / a)


def path_time(xy: np.ndarray, v: float, a: float, jd: float) -> float:
    """Estimated time to run one polyline from a stop to a stop, s.

    Parameters
    ----------
    xy : (k, 2) float
        Vertices, k ≥ 2 (no zero-length segments).
    v, a, jd : float
        Cruise speed (mm/s), acceleration (mm/s²), junction deviation (mm).
    """
    d = np.diff(np.asarray(xy, dtype=np.float64), axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    s = len(lengths)
    first = np.zeros(s, bool)
    last = np.zeros(s, bool)
    if s:
        first[0] = last[-1] = True
    return float(segment_times(d, lengths, np.full(s, float(v)), first, last, a, jd).sum())


# --------------------------------------------------------------------------- the writer


def _segment_index(keep: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """Index into the concatenated per-bead widths of each kept segment.

    Parameters
    ----------
    keep : (V − 1,) bool
        Kept segments among the consecutive vertex pairs of the concatenated beads.
    owner : (V,) int
        Bead of each vertex.

    Returns
    -------
    (kept,) int
        For each kept segment, its index among the real segments (pairs within one bead).
    """
    within = owner[1:] == owner[:-1]
    rank = np.cumsum(within) - 1
    return rank[keep]


@dataclass
class _Head:
    """The writer's view of the machine: position, feed, E and retraction (local state)."""

    x: float = math.nan
    y: float = math.nan
    z: float = math.nan
    e: float = 0.0  # absolute E position (absolute mode only)
    f: float = math.nan  # last feed rate, mm/min
    # the head stopped where the last plan's last bead ends (the next plan's first combed
    # travel starts there)
    at_plan_end: bool = False
    retracted: bool = False
    kind: str = ""
    fan: int = 0  # the fan's last M106 S value (0: off, M107)


#: Bead kinds printed at another kind's speed: a skirt and a brim at the outer perimeter's
#: (on the first layer, where they are, the first-layer speed caps it anyway).
_SPEED_OF = {"skirt": "outer", "brim": "outer"}


def _kind_speed(printer: PrinterProfile, kind: str, layer_index: int) -> float:
    v = printer.speeds[_SPEED_OF.get(kind, kind)]
    if layer_index == 0:
        v = min(v, printer.speeds["first_layer"])
    return v


@functools.cache
def _tables(decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """Strings of the integer parts 0..4095 and of the fractional parts at *decimals*."""
    ints = np.arange(_INT_TABLE).astype("U4")
    # ".000123" → ".000123", ".12300" → ".123", 0 → "": vectorised (3 × faster than a loop)
    digits = np.strings.zfill(np.arange(1, 10**decimals).astype(f"U{decimals}"), decimals)
    fracs = np.strings.add(".", np.strings.rstrip(digits, "0"))
    return ints, np.concatenate([np.array([""], dtype=fracs.dtype), fracs])


@functools.cache
def _padded_thousandths() -> np.ndarray:
    """``"000"`` … ``"999"``: the last three digits of an integer part of 1000 or more."""
    return np.strings.zfill(np.arange(1000).astype("U3"), 3)


def warm_number_tables() -> None:
    """Build the tables :func:`numbers` formats with (≈ 25–50 ms, 5 decimals the most).

    :func:`fabpore.pipeline.gcode_jobs` has them built on its warm-up thread while HXT
    tetrahedralises and the other core is idle, not by the writer beside the planning
    workers.
    """
    _tables(3)
    _tables(5)
    _padded_thousandths()


def numbers(values: np.ndarray, decimals: int, *, text: bool = True) -> list[str] | np.ndarray:
    """Compact decimal strings of many values at once (the vectorised :func:`fmt`).

    Parameters
    ----------
    values : (n,) float
    decimals : int
        3 for coordinates, 5 for E (fractional parts come from a table of 10**decimals).
    text : bool
        Return a list of str (default), or the (n,) numpy string array (to be joined further).

    Returns
    -------
    list of str, length n; or (n,) str_ array
    """
    scale = 10**decimals
    q = np.rint(np.asarray(values, dtype=np.float64) * scale).astype(np.int64)
    a = np.abs(q)
    ip = a // scale
    ints, fracs = _tables(decimals)
    top = int(ip.max()) if len(ip) else 0
    if top < _INT_TABLE:
        istr = ints[ip]
    elif top < 1000 * _INT_TABLE:  # absolute E: thousands and the three digits after them
        hi, lo = np.divmod(ip, 1000)
        istr = np.where(hi > 0, np.strings.add(ints[hi], _padded_thousandths()[lo]), ints[lo])
    else:
        istr = ip.astype(str)
    out = np.char.add(istr, fracs[a % scale])
    neg = q < 0
    if neg.any():
        out = np.where(neg, np.char.add("-", out), out)
    return out.tolist() if text else out


def _g0_words(xy: np.ndarray) -> np.ndarray:
    """(n,) strings ``"G0 X… Y…"`` to the points *xy* (n, 2), formatted at once."""
    xs, ys = numbers(xy[:, 0], 3, text=False), numbers(xy[:, 1], 3, text=False)
    return np.strings.add(np.strings.add(np.strings.add("G0 X", xs), " Y"), ys)


def motion_lines(printer: PrinterProfile) -> list[str]:
    """The accelerations and junction deviation the time estimate assumes, set on the printer
    (as PrusaSlicer emits its machine limits): ``M204 P… R… T…`` (print, retraction, travel;
    Marlin ≥ 1.1 and Prusa's firmware read them alike; ``S`` is not written: Prusa's firmware
    reads ``S … T …`` as print and retraction), and
    ``M205 J…`` where Marlin takes it (0.01–0.3 mm; a classic-jerk build ignores J). The
    printer's start G-code comes after: its own M204 wins. None when the profile says
    ``[motion] emit = false``."""
    if not printer.emit_motion:
        return []
    a, a_r, a_t = printer.accel, printer.retraction_accel, printer.travel_accel
    out = [f"M204 P{fmt(a)} R{fmt(a_r)} T{fmt(a_t)}"]
    if JD_MIN <= printer.junction_deviation <= JD_MAX:
        out.append(f"M205 J{fmt(printer.junction_deviation, 4)}")
    return out


def fixed_time(
    lines: Iterable[str],
    printer: PrinterProfile,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> float:
    """The time of the start or end G-code's moves and dwells, s, as the body's is estimated.

    Each move runs from a stop to a stop at its feed rate (E alone at the retraction's
    acceleration, a move that extrudes at the print's, the others at the travel's; one along
    Z no faster than ``z_accel`` allows its share of the move), ``G4``
    dwells its ``S`` or ``P``; heating waits, homing and probing are not timed (the estimate
    leaves them out, as PrusaSlicer's does: they depend on the printer's state). *start*: where
    the head is (the end G-code starts at the top of the part).
    """
    from fabpore.machine import MachineState, parameters, split_command, strip_command

    st = MachineState()
    st.x, st.y, st.z = (0.0 if c != c else float(c) for c in start)  # NaN: not known
    a_r = printer.retraction_accel
    total = 0.0
    for raw in lines:
        command = strip_command(raw)
        if not command:
            continue
        code, sub, rest = split_command(command)
        if code == "G4" and sub is None:
            words = dict(parameters(rest))
            total += words.get("S", words.get("P", 0.0) / 1000.0)
            continue
        before = (st.x, st.y, st.z, st.e)
        st.apply(command)
        if code not in ("G0", "G1") or st.f <= 0:
            continue
        dx, dy, dz = st.x - before[0], st.y - before[1], st.z - before[2]
        de = st.e - before[3]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0:
            a = printer.accel if de > 0 else printer.travel_accel
            if dz:  # Z's share within its maximum, as the firmware holds it
                a = min(a, printer.z_accel * length / abs(dz))
        elif de:
            length, a = abs(de), a_r
        else:
            continue
        total += float(stop_to_stop_time(np.array([length]), st.f / 60.0, a)[0])
    return total


def start_lines(settings: GcodeSettings) -> list[str]:
    """:func:`motion_lines`, the printer's start G-code, rendered, then G90, the E mode and
    ``G92 E0``; and ``M486 T<objects>`` when the firmware is told the objects
    (:attr:`GcodeSettings.firmware_labels`)."""
    p = settings.printer
    lines = render_template(
        p.start_gcode, settings.template_env(), where=f"{p.path}: [gcode] start"
    )
    out = [*motion_lines(p), *lines, "G90", "M83" if p.relative_e else "M82", "G92 E0"]
    if settings.firmware_labels:
        out.append(f"M486 T{len(settings.objects)}")
    return out


def object_label_events(
    settings: GcodeSettings, which: np.ndarray, first_line: np.ndarray, last_line: np.ndarray
) -> list[tuple[np.ndarray, int, list[str]]]:
    """A layer's object labels, as :func:`spliced` events.

    Parameters
    ----------
    settings : GcodeSettings
        Its ``objects`` (names, in index order) and :attr:`~GcodeSettings.firmware_labels`.
    which : (r,) int
        Each run's object (an index into ``settings.objects``), in print order.
    first_line, last_line : (r,) int
        Each run's first and last line in the layer's lines.

    Returns
    -------
    list of (positions, priority, lines)
        ``; printing object NAME`` before each run's first line (priority 2), ``; stop
        printing object NAME`` after its last (priority 1); with firmware labels ``M486 S<i>``
        just before the first and ``M486 S-1`` just after the second (the same priorities,
        later in the list or earlier, so that :func:`spliced` keeps each pair together).
    """
    names = [settings.objects[i][0] for i in which.tolist()]
    starts = (first_line, 2, [f"; printing object {n}" for n in names])
    stops = (last_line + 1, 1, [f"; stop printing object {n}" for n in names])
    if not settings.firmware_labels:
        return [starts, stops]
    begin = (first_line, 2, [f"M486 S{i}" for i in which.tolist()])
    end = (last_line + 1, 1, ["M486 S-1"] * len(names))
    return [begin, starts, stops, end]


def end_lines(settings: GcodeSettings) -> list[str]:
    """The printer's end G-code, rendered."""
    p = settings.printer
    return render_template(p.end_gcode, settings.template_env(), where=f"{p.path}: [gcode] end")


def _one_line(text: str) -> str:
    """*text* for a comment: control characters (a newline would start a G-code line) → space."""
    return "".join(" " if ord(c) < 32 or ord(c) == 127 else c for c in str(text))


def header_lines(settings: GcodeSettings, stats: GcodeStats | None) -> list[str]:
    """Header comments. With *stats* None (a streamed job) the totals are said to follow at the end.

    Parameters
    ----------
    settings : GcodeSettings
    stats : GcodeStats or None
        Totals of the finished body.
    """
    p, m = settings.printer, settings.material
    out = [
        f"; generated by fabpore {__version__}",
        f"; title = {_one_line(settings.title)}",
        f"; printer = {_one_line(p.name)}",
        f"; material = {_one_line(m.name)}",
        "; flavor = marlin",
        f"; layers = {settings.layers}",
        f"; layer_height = {fmt(settings.layer_height)}",
        f"; first_layer_height = {fmt(settings.first_layer_height)}",
        f"; line_width = {fmt(settings.line_width)}",
        f"; filament_diameter = {fmt(p.filament_diameter)}",
        f"; relative_e = {int(p.relative_e)}",
    ]
    if settings.slicer != "solid":
        out.append(f"; slicer = {settings.slicer}")
    if settings.travel != "straight":
        out.append(f"; travel = {settings.travel}")
    if settings.firmware_labels:
        out.append("; label_objects = firmware")
    if settings.overhang_speed is not None:
        out.append(f"; overhang_speed = {fmt(settings.overhang_speed)}")
    if m.overhang_fan is not None:
        out.append(f"; overhang_fan = {fmt(m.overhang_fan, 3)}")
    if settings.elephant_foot > 0:
        out.append(f"; elephant_foot = {fmt(settings.elephant_foot)}")
    if settings.min_layer_time > 0:
        out.append(f"; min_layer_time = {fmt(settings.min_layer_time)}")
        out.append(f"; min_print_speed = {fmt(settings.min_print_speed)}")
    if m.fan_below_layer_time > 0:
        out.append(f"; fan_below_layer_time = {fmt(m.fan_below_layer_time)}")
        out.append(f"; fan_max = {fmt(m.short_layer_fan, 3)}")
    if settings.pauses:  # heights asked for, and the layer each comes before
        where = ", ".join(
            f"layer {k}" if q.z is None else f"{q.z:g} (layer {k})" for k, q in settings.pauses
        )
        out.append(f"; pause_at = {where}")
    if stats is None:
        out.append("; totals (time, filament, dropped area) = at the end of the file (streamed)")
    else:
        out += _totals(settings, stats)
    return out


def _totals(settings: GcodeSettings, stats: GcodeStats) -> list[str]:
    return [
        f"; estimated printing time = {format_hms(stats.time_s)}",
        f"; estimated printing time [s] = {fmt(stats.time_s, 0)}",
        f"; filament used [mm] = {fmt(stats.filament_mm, 2)}",
        f"; filament used [cm3] = {fmt(stats.filament_cm3(settings.printer.filament_diameter), 3)}",
        *(
            [f"; layers slowed for cooling = {stats.slowed_layers}"]
            if settings.min_layer_time > 0
            else []
        ),
        *(
            [f"; layers with more fan = {stats.fan_layers}"]
            if settings.material.fan_below_layer_time > 0
            else []
        ),
        *(
            [f"; overhangs with more fan = {stats.overhang_fan_runs}"]
            if settings.material.overhang_fan is not None
            else []
        ),
        f"; sliced area [mm2] = {fmt(stats.section_area, 2)}",
        f"; dropped area [mm2] = {fmt(stats.dropped_area, 3)}",
    ]


def footer_lines(settings: GcodeSettings, stats: GcodeStats) -> list[str]:
    """Totals as comments, for the end of a streamed file."""
    return ["; end of print", *_totals(settings, stats)]


def body_lines(
    plans: Iterable[LayerPlan], settings: GcodeSettings, stats: GcodeStats
) -> Iterator[str]:
    """The printing moves of every layer, as G-code lines (no newline).

    Parameters
    ----------
    plans : iterable of LayerPlan
        In print order (ascending z). Consumed lazily.
    settings : GcodeSettings
    stats : GcodeStats
        Filled in as lines are produced.

    Yields
    ------
    str
        One G-code line.
    """
    for block in body_blocks(plans, settings, stats):
        yield from block


def body_blocks(
    plans: Iterable[LayerPlan], settings: GcodeSettings, stats: GcodeStats
) -> Iterator[list[str]]:
    """The lines of :func:`body_lines` a layer at a time (and the closing retraction last).

    For writers that join a layer's lines at once: half a million lines passed one by one
    through generators cost about half a second at 50k points.

    Yields
    ------
    list of str
        A layer's lines; *stats* covers them when the list is yielded.
    """
    p, m = settings.printer, settings.material
    r = settings.retraction
    jd = p.junction_deviation
    e_per_area = m.flow / (math.pi * p.filament_diameter**2 / 4.0)
    z_feed = p.speeds["z"] * 60.0
    travel_v = p.speeds["travel"]
    travel_feed = travel_v * 60.0
    retract_feed = r.speed * 60.0
    deretract_feed = (r.deretract_speed or r.speed) * 60.0
    head = _Head()
    rel = p.relative_e
    z_f, travel_f = fmt(z_feed, 0), fmt(travel_feed, 0)

    retract_f, deretract_f = fmt(retract_feed, 0), fmt(deretract_feed, 0)

    def retract_line(e_text: str) -> str:
        return f"G1 E{e_text} F{retract_f}"

    def deretract_line(e_text: str) -> str:
        return f"G1 E{e_text} F{deretract_f}"

    # relative E: every retraction (and priming) is the same line
    retract_rel = retract_line(fmt(-r.length, 5))
    deretract_rel = deretract_line(fmt(r.length, 5))
    feed_texts: dict[float, str] = {}  # print feed (mm/min) → its text
    v_over = settings.overhang_speed
    # the layer below's section for the overhang test: "bed" before the first layer
    below: list[Any] = ["bed"]
    slow_kinds = np.array([BEAD_KINDS.index(k) for k in ("outer", "inner", "thin")])
    # the overhang fan: perimeters, thin walls and solid infill (bridges) over air
    fan_kinds = np.array([BEAD_KINDS.index(k) for k in ("outer", "inner", "thin", "solid")])
    s_over = -1 if m.overhang_fan is None else round(255 * m.overhang_fan)
    # only where it can be above a layer's own duty (at least the material's fan)
    fan_over = s_over > round(255 * m.fan)
    fan_runs: list[tuple[np.ndarray, np.ndarray]] = []  # the layer's: first and last lines
    objects = settings.objects
    boxes = np.array([o[1:] for o in objects], dtype=np.float64).reshape(-1, 4)
    adhesion = np.array([BEAD_KINDS.index(k) for k in ("skirt", "brim")])
    # the layer's runs of one object: objects, first lines, last lines, and the object of the
    # layer's first bead (-1: none, or a skirt)
    object_runs: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
    t_min, v_min = settings.min_layer_time, settings.min_print_speed
    layer_t0 = [0.0]  # stats.time_s when the current layer began
    ramp = m.fan_below_layer_time > 0 and m.short_layer_fan > m.fan

    def feed_text(v: float) -> str:
        if v not in feed_texts:
            feed_texts[v] = fmt(v * 60.0, 0)
        return feed_texts[v]

    def retract_text(e: float) -> str:
        """The retraction from E = *e* (absolute E; relative: always the same line)."""
        return retract_rel if rel else retract_line(fmt(e - r.length, 5))

    def deretract_text(e: float) -> str:
        """The priming back to E = *e*."""
        return deretract_rel if rel else deretract_line(fmt(e, 5))

    def retract(out: list[str]) -> None:
        if r.length > 0 and not head.retracted:
            head.retracted = True
            stats.retractions += 1
            stats.time_s += rt
            # absolute E: a retraction goes to head.e − length, the priming back to head.e
            out.append(retract_text(head.e))

    def deretract(out: list[str]) -> None:
        if head.retracted:
            head.retracted = False
            stats.time_s += dt
            out.append(deretract_text(head.e))

    def _assemble_beads(
        out: list[str],
        names: list[str],
        printed: np.ndarray,
        counts: np.ndarray,
        starts: np.ndarray,
        dist: np.ndarray,
        moves: list[str],
        feeds: list[str],
        evals_end: np.ndarray,
        pre: tuple[np.ndarray, ...],
        routes: tuple[np.ndarray, list[str], np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A layer's beads in print order, each after its travel, all at once; the index in
        *out* of each move (in the order of *moves*), and of each printed bead's first line
        (its travel's, or its first move) and last.

        Before bead *t* (in ``printed``): if the travel to it is at least 1e-6 mm, a retraction
        when it leaves the part (unless the head is retracted already), a hop up when it leaves
        and ``lift`` is set, the ``G0``, the hop down; then the priming when retracted; a
        ``;TYPE:`` line when the kind changes; then its moves, the first with its feed rate.
        Only the first bead can find the head retracted (the layer change's retraction):
        every bead primes. Times are added to *stats* in that order, one by one, as the
        writer always did (the same sums to the last bit).

        *routes* = ``(n_v (n,), lines, times (n,))``: a combed travel's ``G0`` lines to the
        vertices of its route before its own ``G0`` (*dist* is then the route's length, and
        its time is given). *pre*: :func:`prefix` of the travels (which of them retract, hop,
        prime, and their times).
        """
        moved, has_r, hop, has_dr, fin, tt = pre
        n = len(printed)
        kinds = [names[b] for b in printed.tolist()]
        has_type = np.array([k != q for k, q in zip(kinds, [head.kind, *kinds[:-1]], strict=True)])
        c = counts[printed]
        n_v = routes[0] if routes is not None else np.zeros(n, dtype=np.int64)
        # (n, 7) lines: retraction, hop, the route's vertices, G0, hop down, priming, ;TYPE:
        flags = np.stack([has_r, hop, n_v, moved, hop, has_dr, has_type], axis=1)
        pre = flags.sum(axis=1)
        size = pre + c
        off = np.cumsum(size) - size
        lines = np.empty(int(size.sum()), dtype=object)
        cum = np.cumsum(flags, axis=1)
        slot = off[:, None] + cum - 1  # each prefix line's (a route's last) position
        if routes is not None:
            first_v = np.cumsum(n_v) - n_v
            lines[np.repeat(off + cum[:, 1] - first_v, n_v) + np.arange(int(n_v.sum()))] = routes[1]
        if rel:
            lines[slot[has_r, 0]] = retract_rel
            lines[slot[has_dr, 5]] = deretract_rel
        else:  # the head's E before each bead: a retraction pulls back from it
            e_before = np.r_[head.e, evals_end[:-1]]
            # as retract_text / deretract_text, the numbers formatted at once (as the moves' E)
            e_r = numbers(e_before[has_r] - r.length, 5)
            e_dr = numbers(e_before[has_dr], 5)
            lines[slot[has_r, 0]] = [retract_line(t) for t in e_r]
            lines[slot[has_dr, 5]] = [deretract_line(t) for t in e_dr]
        if hop.any():
            lines[slot[hop, 1]] = f"G1 Z{fmt(head.z + r.lift)} F{z_f}"
            lines[slot[hop, 4]] = f"G1 Z{fmt(head.z)} F{z_f}"
        lines[slot[moved, 3]] = np.strings.add(_g0_words(starts[moved]), f" F{travel_f}").tolist()
        lines[slot[has_type, 6]] = [f";TYPE:{k}" for k, t in zip(kinds, has_type, strict=True) if t]
        # the moves: bead t's at off + pre … off + size − 1, its first with " F…"
        mv = np.empty(len(moves), dtype=object)
        mv[:] = moves
        mfirst = np.cumsum(c) - c
        mv[mfirst] = [
            m + " F" + feeds[b] for m, b in zip(mv[mfirst].tolist(), printed.tolist(), strict=True)
        ]
        where = np.repeat(off + pre - mfirst, c) + np.arange(len(moves))
        lines[where] = mv
        base = len(out)
        out += lines.tolist()
        # the time and length of each bead's prefix, added in the order of its lines
        if routes is not None:
            stats.combed += int((n_v > 0).sum())
        some = np.flatnonzero(has_r | hop | fin | has_dr)
        rows = zip(
            has_r[some].tolist(),
            hop[some].tolist(),
            fin[some].tolist(),
            dist[some].tolist(),
            tt[some].tolist(),
            has_dr[some].tolist(),
            strict=True,
        )
        for r_, h_, f_, d_, t_, dr_ in rows:
            if r_:
                stats.time_s += rt
            if h_:
                stats.time_s += ht
            if f_:
                stats.travel_mm += d_
                stats.time_s += t_
            if dr_:
                stats.time_s += dt
        stats.retractions += int(has_r.sum())
        head.retracted = False
        return where + base, off + base, off + size - 1 + base

    # a retraction and its priming, each E alone from a stop to a stop at the retraction
    # acceleration (motion_lines sets it on the printer)
    a_r = p.retraction_accel
    rt = float(stop_to_stop_time(np.array([r.length]), r.speed, a_r)[0])
    dt = float(stop_to_stop_time(np.array([r.length]), r.deretract_speed or r.speed, a_r)[0])
    # a hop up and down, and the layer change: Z alone, at the travel's acceleration held
    # within Z's maximum (the firmware's M201 Z)
    z_v, z_a = p.speeds["z"], min(p.travel_accel, p.z_accel)

    def z_time(dz: float) -> float:
        """A move of Z alone by *dz* mm, from a stop to a stop."""
        return float(stop_to_stop_time(np.array([abs(dz)]), z_v, z_a)[0])

    ht = 2 * z_time(r.lift)

    def prefix(
        dist: np.ndarray,
        leaves: np.ndarray,
        routes: tuple[np.ndarray, list[str], np.ndarray] | None,
    ) -> tuple[np.ndarray, ...]:
        """What comes before each bead: ``(moved, retracts, hops, primes, timed, travel
        times)``, (n,) each, from the travels' lengths *dist* and whether they *leave*."""
        n = len(dist)
        moved = dist >= 1e-6
        go = moved & leaves
        was = np.zeros(n, dtype=bool)
        was[0] = head.retracted
        has_r = go & ~was & (r.length > 0)
        hop = go & (r.lift > 0) & (not math.isnan(head.z))
        has_dr = was | has_r
        fin = moved & np.isfinite(dist)
        tt = np.zeros(n)
        tt[fin] = stop_to_stop_time(dist[fin], travel_v, p.travel_accel)
        if routes is not None:
            tt[routes[0] > 0] = routes[2][routes[0] > 0]
        return moved, has_r, hop, has_dr, fin, tt

    def flows(
        d: np.ndarray,
        lengths: np.ndarray,
        v: np.ndarray,
        n_seg: np.ndarray,
        starts: np.ndarray,
        froms: np.ndarray,
        dist: np.ndarray,
        pre: tuple[np.ndarray, ...],
        routes: tuple[np.ndarray, list[str], np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where the head does not stop between two beads: a travel that neither retracts nor
        hops nor is combed, or none at all (the next bead starts where one ended). Marlin
        carries the speed through such junctions (junction deviation, the travel's own
        acceleration into it, the print's out of it): the speeds each bead starts (*v_start*)
        and ends (*v_end*) at, (s,) read at its first and last segment, and the travel's time
        from one to the other (``pre``'s travel times, updated). Else a stop, as before."""
        s = len(lengths)
        v_start, v_end = np.zeros(s), np.zeros(s)
        moved, has_r, hop, has_dr, _, tt = pre
        if len(n_seg) < 2:
            return v_start, v_end
        i_last = np.cumsum(n_seg) - 1  # each printed bead's last segment
        i_first = i_last - n_seg + 1
        a_j, b_j = i_last[:-1], i_first[1:]  # the junction before printed bead j ≥ 1
        free = ~(has_r | hop | has_dr)[1:] & np.isfinite(dist[1:])
        if routes is not None:  # a combed route: timed on its own, from a stop to a stop
            free &= routes[0][1:] == 0
        if not free.any():
            return v_start, v_end
        j = np.flatnonzero(free)
        a_j, b_j = a_j[j], b_j[j]
        u0 = d[a_j] / lengths[a_j, None]
        u1 = d[b_j] / lengths[b_j, None]
        go = moved[1:][j]
        va, vb = np.zeros(len(j)), np.zeros(len(j))
        if (~go).any():  # no travel: one bead's end is the next one's start
            k = ~go
            vd = junction_speeds(u0[k], u1[k], p.accel, jd)
            va[k] = vb[k] = np.minimum(vd, np.minimum(v[a_j[k]], v[b_j[k]]))
        if go.any():
            t = j[go] + 1
            ut = (starts[t] - froms[t]) / dist[t, None]
            va[go] = np.minimum(
                junction_speeds(u0[go], ut, p.travel_accel, jd), np.minimum(v[a_j[go]], travel_v)
            )
            vb[go] = np.minimum(
                junction_speeds(ut, u1[go], p.accel, jd), np.minimum(travel_v, v[b_j[go]])
            )
            tt[t] = _move_times(dist[t], travel_v, p.travel_accel, va[go], vb[go])
        v_end[a_j], v_start[b_j] = va, vb
        return v_start, v_end

    def prefix_time(pre: tuple[np.ndarray, ...]) -> float:
        """The time of :func:`prefix`'s retractions, hops, travels and primings, s."""
        _, has_r, hop, has_dr, fin, tt = pre
        return float(rt * has_r.sum() + ht * hop.sum() + tt[fin].sum() + dt * has_dr.sum())

    def cooled(
        d: np.ndarray,
        lengths: np.ndarray,
        v: np.ndarray,
        first: np.ndarray,
        last: np.ndarray,
        target: float,
        v_start: np.ndarray | None = None,
        v_end: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The speeds *v* (s,) slowed by one factor k so that the moves take *target* s.

        A speed above the minimum becomes ``max(k·v, v_min)``, rounded down to a whole mm/min
        (the feed rate written, so that the estimate is the printer's); slower ones stay. k
        is the largest (by bisection, to 1e-4) whose time reaches *target*; 0 when none does.
        Returns the speeds and the segments' times (s,).
        """
        fast = v > v_min

        def at(k: float) -> tuple[np.ndarray, np.ndarray]:
            vk = v.copy()
            vk[fast] = np.maximum(np.floor(v[fast] * (60.0 * k)) / 60.0, v_min)
            return vk, segment_times(d, lengths, vk, first, last, p.accel, jd, v_start, v_end)

        best = at(0.0)
        if float(best[1].sum()) <= target:
            return best
        lo, hi = 0.0, 1.0  # T(lo) > target > T(hi)
        while hi - lo > 1e-4:
            mid = 0.5 * (lo + hi)
            trial = at(mid)
            if float(trial[1].sum()) >= target:
                lo, best = mid, trial
            else:
                hi = mid
        return best

    def overhanging(
        region: Any, mid: np.ndarray, kind: np.ndarray, kinds: np.ndarray
    ) -> np.ndarray:
        """(s,) bool: the segments of the *kinds* (codes; *kind* (s,) each segment's) whose
        mid-points *mid* (s, 2) lie outside the layer below's section *region* (None: there
        is none)."""
        out = np.isin(kind, kinds)
        if region is not None and out.any():
            idx = np.flatnonzero(out)
            out[idx] = ~shapely.contains_xy(region, mid[idx, 0], mid[idx, 1])
        return out

    def leaving(region: object, a: np.ndarray, b: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(m,) bool: travels a → b that retract (long enough, and not inside the region)."""
        out = np.isfinite(d) & (d >= r.min_travel) & (r.length > 0)
        if region is not None and out.any():
            idx = np.flatnonzero(out)
            lines = shapely.linestrings(np.stack([a[idx], b[idx]], axis=1))
            out[idx] = ~shapely.covers(region, lines)
        return out

    def combed(
        fb: FlatBeads,
        printed: np.ndarray,
        froms: np.ndarray,
        starts: np.ndarray,
        dist: np.ndarray,
        leaves: np.ndarray,
    ) -> tuple[np.ndarray, list[str], np.ndarray] | None:
        """The travels that would retract and have a route inside the part (the plan's
        ``via``): no longer *leaves*, *dist* their route's length; ``(n_v (n,), the routes'
        G0 lines, their times (n,))`` for :func:`_assemble_beads`, or None if there is none.

        A route was planned from the previous bead's end: it is taken only when that bead
        printed (a bead with no segment longer than the minimum is left out); the first
        bead's, from where the layer below ended, only when the head stopped there.
        """
        nv_all = fb.n_via
        assert nv_all is not None and fb.via is not None
        nv = nv_all[printed]
        after_prev = np.r_[head.at_plan_end and printed[0] == 0, printed[1:] == printed[:-1] + 1]
        use = leaves & (nv > 0) & after_prev
        if not use.any():
            return None
        u = np.flatnonzero(use)
        first = (np.cumsum(nv_all) - nv_all)[printed[u]]
        k = nv[u]
        # each route: from, its vertices, the bead's start
        pts = np.empty((int(k.sum()) + 2 * len(u), 2))
        at = np.cumsum(k + 2) - (k + 2)
        pts[at] = froms[u]
        pts[at + k + 1] = starts[u]
        inner = np.repeat(at + 1 - (np.cumsum(k) - k), k) + np.arange(int(k.sum()))
        pts[inner] = fb.via[np.repeat(first - (np.cumsum(k) - k), k) + np.arange(int(k.sum()))]
        route = np.repeat(np.arange(len(u)), k + 2)
        d = np.diff(pts, axis=0)
        length = np.hypot(d[:, 0], d[:, 1])
        keep = (route[1:] == route[:-1]) & (length > GCODE_MIN_SEGMENT)
        seg_route, d, length = route[1:][keep], d[keep], length[keep]
        first_seg = np.r_[True, seg_route[1:] != seg_route[:-1]]
        last_seg = np.r_[seg_route[1:] != seg_route[:-1], True]
        v = np.full(len(length), travel_v)
        t = segment_times(d, length, v, first_seg, last_seg, p.travel_accel, jd)
        leaves[u] = False
        dist[u] = np.bincount(seg_route, weights=length, minlength=len(u))
        times = np.zeros(len(printed))
        times[u] = np.bincount(seg_route, weights=t, minlength=len(u))
        # the G0 lines to the route's vertices (not its start or end), the first with the
        # travel feed rate (the bead's own G0 keeps it too)
        g0 = _g0_words(pts[inner]).tolist()
        for j in (np.cumsum(k) - k).tolist():
            g0[j] += f" F{travel_f}"
        n_v = np.zeros(len(printed), dtype=np.int64)
        n_v[u] = k
        return n_v, g0, times

    def beads_lines(out: list[str], fb: FlatBeads, plan: LayerPlan, region: object) -> None:
        """Every bead of a layer: numbers, flow and time computed for the layer at once."""
        # every bead's vertices (a loop's first once more at its end), concatenated at once
        k, loop, xy_all = fb.n_xy, fb.closed, fb.xy
        first_v = np.cumsum(k) - k  # each bead's first vertex in xy_all
        m_b = k + loop  # its vertices in vv
        end_v = np.cumsum(m_b)  # one past each bead's last vertex in vv
        ob = np.repeat(np.arange(len(fb)), m_b)
        src = np.arange(len(ob)) - np.repeat(end_v - m_b - first_v, m_b)
        src[(end_v - 1)[loop]] = first_v[loop]  # a loop closes on its first vertex
        vv = np.take(xy_all, src, axis=0)  # take / compress: ≈ 4 × a row index here
        d = np.diff(vv, axis=0)
        lengths = np.hypot(d[:, 0], d[:, 1])
        keep = (ob[1:] == ob[:-1]) & (lengths > GCODE_MIN_SEGMENT)
        # the last segment kept: the head will stop at the plan's end (plan_end)
        head.at_plan_end = bool(len(keep)) and bool(keep[-1])
        if not keep.any():
            return
        seg_bead = ob[1:][keep]
        d, lengths = np.compress(keep, d, axis=0), lengths[keep]
        ends = np.compress(keep, vv[1:], axis=0)
        # one per raw segment of each bead, in the same order as the kept mask's segments
        width = fb.width[_segment_index(keep, ob)]
        counts = np.bincount(seg_bead, minlength=len(fb))
        names = fb.kind_names()
        kind_v = {kd: _kind_speed(p, kd, plan.index) for kd in set(names)}
        speeds = np.array([kind_v[kd] for kd in names])
        kind_f = {kd: feed_text(float(v)) for kd, v in kind_v.items()}
        feeds = [kind_f[kd] for kd in names]
        v = speeds[seg_bead]
        first = np.r_[True, seg_bead[1:] != seg_bead[:-1]]
        last = np.r_[seg_bead[1:] != seg_bead[:-1], True]
        over = hang = None
        fan_here = fan_over and plan.index >= m.fan_from_layer
        if (v_over is not None or fan_here) and not isinstance(below[0], str):
            kind_s = fb.kind[seg_bead]
            hang = overhanging(
                below[0], ends - 0.5 * d, kind_s, fan_kinds if fan_here else slow_kinds
            )
            if v_over is not None:
                over = hang & np.isin(kind_s, slow_kinds) if fan_here else hang
                if over.any():
                    v = np.where(over, np.minimum(v, v_over), v)
                else:
                    over = None
            if not fan_here or not hang.any():
                hang = None
        # travels: from where the head is (then each bead's end) to each bead's start
        printed = np.flatnonzero(counts)
        starts = xy_all[first_v[printed]]
        last_end = ends[np.cumsum(counts[printed]) - 1]
        froms = np.vstack([[head.x, head.y], last_end[:-1]])
        with np.errstate(invalid="ignore"):
            dist = np.hypot(*(starts - froms).T)
        dist[np.isnan(dist)] = math.inf  # the very first move: from wherever the start G-code left
        leaves = leaving(region, froms, starts, dist)
        routes = None
        if fb.n_via is not None and leaves.any():
            routes = combed(fb, printed, froms, starts, dist, leaves)
        pre = prefix(dist, leaves, routes)
        v_start, v_end = flows(d, lengths, v, counts[printed], starts, froms, dist, pre, routes)
        seg_t = segment_times(d, lengths, v, first, last, p.accel, jd, v_start, v_end)
        de = lengths * cross_section(plan.height, width) * e_per_area
        evals = de if rel else head.e + np.cumsum(de)
        # every extruding move of the layer, "G1 X… Y… E…", built at once
        moves = np.strings.add(
            np.strings.add(np.strings.add("G1 X", numbers(ends[:, 0], 3, text=False)), " Y"),
            np.strings.add(
                np.strings.add(numbers(ends[:, 1], 3, text=False), " E"),
                numbers(evals, 5, text=False),
            ),
        ).tolist()
        # cooling: a layer shorter than t_min has its extruding moves slowed (travels,
        # retractions and the layer change keep their speeds, and count)
        slowed = False
        if t_min > 0:
            other = stats.time_s - layer_t0[0]  # the layer change so far
            t_ext = float(seg_t.sum())
            if other + t_ext < t_min:
                other += prefix_time(pre)
                if other + t_ext < t_min:
                    v_c, t_c = cooled(d, lengths, v, first, last, t_min - other, v_start, v_end)
                    if (v_c != v).any():  # none faster than the minimum speed: unchanged
                        v, seg_t, slowed = v_c, t_c, True
                        stats.slowed_layers += 1
                        stats.slowed_s += float(seg_t.sum()) - t_ext
        stats.time_s += float(seg_t.sum())
        if over is not None or slowed:  # each bead's first move at its first segment's
            # speed, and a feed rate wherever the speed changes inside a bead
            for b, i in zip(printed.tolist(), np.flatnonzero(first).tolist(), strict=True):
                feeds[b] = feed_text(float(v[i]))
            change = np.flatnonzero(~first & (v != np.r_[v[:1], v[:-1]]))
            for i in change.tolist():
                moves[i] += " F" + feed_text(float(v[i]))
        if over is not None:
            stats.overhang_mm += float(lengths[over].sum())
        evals_end = evals[np.cumsum(counts[printed]) - 1]  # E at each bead's end (absolute)
        at, block_first, block_last = _assemble_beads(
            out, names, printed, counts, starts, dist, moves, feeds, evals_end, pre, routes
        )
        if len(objects) > 1:
            # each printed bead's object: the footprint holding its start (none for a skirt
            # or brim, which go round them all); runs of one object in print order
            xy = starts
            inside = (
                (xy[:, None, 0] >= boxes[None, :, 0])
                & (xy[:, None, 0] <= boxes[None, :, 2])
                & (xy[:, None, 1] >= boxes[None, :, 1])
                & (xy[:, None, 1] <= boxes[None, :, 3])
            )
            obj = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
            obj[np.isin(fb.kind[printed], adhesion)] = -1
            cut = np.flatnonzero(np.r_[True, obj[1:] != obj[:-1]])
            run_last = np.r_[cut[1:], len(obj)] - 1
            keep = obj[cut] >= 0
            runs = (obj[cut][keep], block_first[cut][keep], block_last[run_last][keep])
            object_runs.append((*runs, int(obj[0])))
        if hang is not None:
            first_seg, last_seg = overhang_runs(hang, lengths, GCODE_FAN_JOIN)
            fan_runs.append((at[first_seg], at[last_seg]))
        last = int(printed[-1])
        head.kind = names[last]
        head.f = speeds[last] * 60.0
        head.x, head.y = float(ends[-1, 0]), float(ends[-1, 1])
        if not rel:
            head.e = float(evals[-1])
        stats.filament_mm += float(de.sum())
        stats.extrusion_length_mm += float(lengths.sum())

    pauses = dict(settings.pauses)
    park_x, park_y = p.park_xy
    park_xy = f"X{fmt(park_x)} Y{fmt(park_y)}"

    def travel_time(x0: float, y0: float, x1: float, y1: float) -> float:
        d = math.hypot(x1 - x0, y1 - y0)
        return float(stop_to_stop_time(np.array([d]), travel_v, p.travel_accel)[0])

    def pause_lines(out: list[str], k: int, pause: Pause) -> None:
        """A pause before layer *k*, where the last one ended: retract (unless retracted),
        lift, park, show the message, wait for the user (``M0``, which lets the moves run out
        first), and travel back over the last layer's end, still lifted and retracted: the
        layer change then comes down, and the layer's first bead primes, as after any
        retracted travel. Where the firmware cancels objects (``M486``), whose skipping would
        take that priming with a cancelled first object, the pause comes down and primes
        itself. Its moves count in the estimate, the wait does not."""
        z0 = head.z
        if math.isnan(z0):  # no layer yet: nothing to pause after (pause_layers refuses it)
            return
        stats.pauses += 1
        above = "" if pause.z is None else f", above Z{pause.z:g}"
        out += [";PAUSE_PRINT", f"; pause before layer {k}{above}"]
        was = head.retracted
        retract(out)
        # Marlin's nozzle park: up to the park height, at least NOZZLE_PARK_Z_RAISE_MIN up
        zp = nozzle_park_z(z0, p.build_volume[2])
        out.append(f"G1 Z{fmt(zp)} F{z_f}")
        stats.time_s += z_time(zp - z0)
        out += [f"G0 {park_xy} F{travel_f}", f"M117 {pause.shown}", "M0"]
        if not (math.isnan(head.x) or math.isnan(head.y)):
            stats.time_s += 2 * travel_time(head.x, head.y, park_x, park_y)
            out.append(f"G0 X{fmt(head.x)} Y{fmt(head.y)} F{travel_f}")
        head.z = zp
        if settings.firmware_labels and not was:
            out.append(f"G1 Z{fmt(z0)} F{z_f}")
            stats.time_s += z_time(zp - z0)
            head.z = z0
            deretract(out)

    def layer_lines(plan: LayerPlan) -> list[str]:
        out: list[str] = []
        k = plan.index
        layer_t0[0] = stats.time_s
        fan_runs.clear()
        object_runs.clear()
        stats.layers += 1
        stats.section_area += float(plan.section_area)
        if plan.dropped_area > 0:
            stats.dropped_area += float(plan.dropped_area)
            stats.dropped_per_layer.append((k, float(plan.dropped_area)))
        out += [f";LAYER:{k}", f";Z:{fmt(plan.z)}"]
        if plan.dropped_area >= 1e-4:  # thin features below the printable width: say so
            out.append(f";DROPPED:{fmt(plan.dropped_area, 4)} mm2")
        if k in pauses:
            pause_lines(out, k, pauses[k])
        if stats.layers == 2:  # back to the normal temperatures after the first layer
            if m.hotend_temp != m.first_layer_hotend_temp:
                out.append(f"M104 S{fmt(m.hotend_temp, 0)}")
            if m.bed_temp != m.first_layer_bed_temp:
                out.append(f"M140 S{fmt(m.bed_temp, 0)}")
        # the fan's line goes here, once the layer's time says how fast (see fan_duty)
        fan_at = len(out) if k >= m.fan_from_layer else -1
        # lines to put in once the layer is assembled: (positions, priority, lines)
        events: list[tuple[np.ndarray, int, list[str]]] = []
        slowed_before = stats.slowed_s
        change_at = len(out)
        if r.on_layer_change and not math.isnan(head.z):
            retract(out)
        change_end = len(out)  # the layer change's retraction, if any: lines change_at…
        if not math.isnan(head.z):
            stats.time_s += z_time(plan.z - head.z)
        head.z = float(plan.z)
        out.append(f"G1 Z{fmt(plan.z)} F{fmt(z_feed, 0)}")
        region = plan.region
        if region is not None and not region.is_empty:
            shapely.prepare(region)
        else:
            region = None
        fb = flat_beads(plan)
        if len(fb):
            beads_lines(out, fb, plan, region)
        if v_over is not None or fan_over:
            below[0] = region  # prepared (or None: an empty section, nothing holds the next)
        if object_runs:
            *runs, first_object = object_runs[0]
            events += object_label_events(settings, *runs)
            if settings.firmware_labels and change_end > change_at and first_object >= 0:
                # the layer change's retraction in the scope of the object that primes after
                # it (the layer's first): Marlin skips a cancelled object's moves, the prime
                # with them, and would otherwise still retract, a retraction a layer behind
                events += [
                    (np.array([change_at]), 2, [f"M486 S{first_object}"]),
                    (np.array([change_end]), 1, ["M486 S-1"]),
                ]
        if fan_at >= 0:
            duty = m.fan
            if ramp:  # by the layer's time before any cooling slowdown
                plain = stats.time_s - layer_t0[0] - (stats.slowed_s - slowed_before)
                duty = fan_duty(plain, m.fan, m.short_layer_fan, m.fan_below_layer_time, t_min)
            s = round(255 * duty)
            if fan_runs and s_over > s:  # over air the overhang fan, then the layer's again
                a, b = fan_runs[0]
                on, off = f"M106 S{s_over}", f"M106 S{s}" if s else "M107"
                # the layer's duty back before an object's label ends (priority 0), the
                # overhang fan after one begins (3)
                events += [(a, 3, [on] * len(a)), (b + 1, 0, [off] * len(a))]
                stats.overhang_fan_runs += len(a)
            if events:
                out = spliced(out, events)
                events = []
            if s != head.fan:
                head.fan = s
                out.insert(fan_at, f"M106 S{s}" if s > 0 else "M107")
            if s > round(255 * m.fan):
                stats.fan_layers += 1
        if events:  # a layer before the fan starts: its labels
            out = spliced(out, events)
        out.append(f";TIME_ELAPSED:{fmt(stats.time_s, 2)}")  # Cura's: the estimate so far, s
        return out

    # the start G-code's moves and dwells (its heating is not timed) come first; the end
    # G-code's, from the top of the part, with the closing retraction
    stats.time_s += fixed_time(start_lines(settings), p)
    for plan in plans:
        out = layer_lines(plan)
        stats.lines += len(out)
        yield out
    out = []
    retract(out)
    stats.lines += len(out)
    stats.time_s += fixed_time(end_lines(settings), p, (head.x, head.y, head.z))
    yield out


def overhang_runs(
    hang: np.ndarray, lengths: np.ndarray, join: float
) -> tuple[np.ndarray, np.ndarray]:
    """The runs of overhanging segments: each one's first and last segment, (r,) each.

    Parameters
    ----------
    hang : (s,) bool
        The layer's extruding segments in print order that lie over air.
    lengths : (s,) float
        Their lengths, mm.
    join : float
        Runs less than this far apart (mm of extrusion between them) are one run: the fan is
        not switched back for a moment.
    """
    edges = np.diff(np.r_[0, hang.astype(np.int8), 0])
    first = np.flatnonzero(edges == 1)
    last = np.flatnonzero(edges == -1) - 1
    if len(first) > 1:
        cum = np.r_[0.0, np.cumsum(lengths)]
        apart = cum[first[1:]] - cum[last[:-1] + 1] >= join
        first, last = first[np.r_[True, apart]], last[np.r_[apart, True]]
    return first, last


def spliced(lines: list[str], events: list[tuple[np.ndarray, int, list[str]]]) -> list[str]:
    """*lines* with more put in: each event ``(positions (k,), priority, texts (k,))`` puts
    ``texts[j]`` before ``lines[positions[j]]`` (``len(lines)``: at the end). Lines put at one
    position come in order of priority, then in the order given."""
    pos = np.concatenate([e[0] for e in events]).astype(np.int64)
    prio = np.concatenate([np.full(len(e[0]), e[1]) for e in events])
    texts = [t for e in events for t in e[2]]
    order = np.lexsort((np.arange(len(pos)), prio, pos))
    out: list[str] = []
    at = 0
    for j in order.tolist():
        p = int(pos[j])
        out += lines[at:p]
        out.append(texts[j])
        at = p
    out += lines[at:]
    return out


def kind_names() -> tuple[str, ...]:
    """The ``;TYPE:`` vocabulary (the bead kinds)."""
    return BEAD_KINDS
