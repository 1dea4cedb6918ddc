"""Printer and material profiles: TOML files read into frozen dataclasses.

Profiles are data, like Klipper's ``configfile``: each table has a fixed set of keys, each
key a type and a range. An unknown key, a missing key or a value out of range is a
:class:`~fabpore.errors.ProfileError` naming the file, the table and the key.

A printer profile (``profiles/printers/*.toml``) has the tables ``[printer]`` (build volume,
nozzle, filament, temperature limits, E mode, baud rate), ``[defaults]`` (slicing settings used
when neither the design nor the command line gives them), ``[speed]`` (mm/s), ``[motion]``
(accelerations, junction deviation), ``[retraction]`` and ``[gcode]`` (start and end G-code
templates). A material profile (``profiles/materials/*.toml``) has ``[material]``
(temperatures, fan, flow) and an optional ``[retraction]`` that overrides the printer's.

Templates
---------
The start and end G-code are templates: ``{name}`` or ``{expression}`` with the variables of
:data:`TEMPLATE_VARIABLES`, ``+ - * /``, parentheses, numbers and ``min``/``max``/``round``,
e.g. ``G1 Z{min(print_max_z + 50, max_z)}``. Numbers are written compactly (``210``, ``0.2``).
``{{`` and ``}}`` stand for literal braces. A placeholder that cannot be evaluated (division by
zero, a value that overflows: every G-code number is finite) and a line whose command is longer
than :data:`TEMPLATE_MAX_COMMAND` characters (what ``print-now`` can send to Marlin) are a
:class:`~fabpore.errors.ProfileError`: when the profile loads if it fails with every variable
at 1, else when a job's G-code is rendered, before anything is written or sent.

Examples
--------
>>> from fabpore.profiles import load_printer, load_material
>>> printer = load_printer("prusa-mk3s")
>>> printer.build_volume
(250.0, 210.0, 210.0)
>>> load_material("pla").hotend_temp
210.0
"""

from __future__ import annotations

import ast
import math
import operator
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fabpore import resources
from fabpore.constants import (
    HOST_LINE_FRAMING,
    HOST_MAX_LINE,
    MARLIN_LINE_NUMBER_DIGITS,
    MARLIN_Z_ACCEL,
)
from fabpore.errors import InputError, ProfileError
from fabpore.machine import nozzle_park_xy
from fabpore.printspec import (
    ADHESION_MAX_MM,
    ELEPHANT_FOOT_MAX_MM,
    FAN_BELOW_LAYER_TIME_MAX,
    MIN_LAYER_TIME_MAX,
    SKIRT_MAX_LOOPS,
    TRAVELS,
)

#: Seam placements understood by the toolpath stage.
SEAMS = ("aligned", "nearest", "random", "rear")

#: Baud rates a profile may name.
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 250000, 500000, 1000000)

#: Variables available in start/end G-code templates.
TEMPLATE_VARIABLES = (
    "hotend_temp",
    "bed_temp",
    "first_layer_hotend_temp",
    "first_layer_bed_temp",
    "bed_x",
    "bed_y",
    "max_z",
    "print_max_z",
    "nozzle_diameter",
    "filament_diameter",
    "layer_height",
    "first_layer_height",
    "travel_feed",
    "layers",
)


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class _Key:
    kind: str  # "float", "int", "bool", "str", "vec3", "choice"
    lo: float | None = None
    hi: float | None = None
    choices: tuple[Any, ...] = ()
    required: bool = True


def _f(lo: float, hi: float, *, required: bool = True) -> _Key:
    return _Key("float", lo, hi, required=required)


def _i(lo: int, hi: int, *, required: bool = True) -> _Key:
    return _Key("int", lo, hi, required=required)


_PRINTER_SCHEMA: dict[str, dict[str, _Key]] = {
    "printer": {
        "build_volume": _Key("vec3", 10.0, 2000.0),
        "min_xy": _Key("vec2", -100.0, 0.0),
        "nozzle_diameter": _f(0.1, 2.0),
        "filament_diameter": _f(1.0, 3.5),
        "max_hotend_temp": _f(100.0, 500.0),
        "max_bed_temp": _f(0.0, 150.0),
        "relative_e": _Key("bool"),
        "baud": _Key("choice", choices=BAUD_RATES),
        "progress": _Key("bool", required=False),
        "cancel_objects": _Key("bool", required=False),
        "park": _Key("vec2", -100.0, 2000.0, required=False),
    },
    "defaults": {
        "layer_height": _f(0.02, 1.5),
        "first_layer_height": _f(0.02, 1.5),
        "line_width": _f(0.1, 3.0),
        "perimeters": _i(1, 50),
        "infill": _f(0.0, 1.0),
        "infill_angle": _f(-180.0, 180.0),
        "top_layers": _i(0, 1000),
        "bottom_layers": _i(0, 1000),
        "seam": _Key("choice", choices=SEAMS),
        "skirt": _i(0, SKIRT_MAX_LOOPS, required=False),
        "skirt_distance": _f(0.0, ADHESION_MAX_MM, required=False),
        "brim": _f(0.0, ADHESION_MAX_MM, required=False),
        "travel": _Key("choice", choices=TRAVELS, required=False),
        "elephant_foot": _f(0.0, ELEPHANT_FOOT_MAX_MM, required=False),
    },
    "speed": {
        "outer": _f(1.0, 1000.0),
        "inner": _f(1.0, 1000.0),
        "thin": _f(1.0, 1000.0),
        "infill": _f(1.0, 1000.0),
        "solid": _f(1.0, 1000.0),
        "first_layer": _f(1.0, 1000.0),
        "travel": _f(1.0, 1000.0),
        "z": _f(0.1, 200.0),
        "overhang": _f(1.0, 1000.0, required=False),
    },
    "motion": {
        "accel": _f(10.0, 100000.0),
        "travel_accel": _f(10.0, 100000.0),
        "junction_deviation": _f(0.001, 1.0),
        "retract_accel": _f(10.0, 100000.0, required=False),
        "z_accel": _f(1.0, 100000.0, required=False),
        "emit": _Key("bool", required=False),
    },
    "retraction": {
        "length": _f(0.0, 20.0),
        "speed": _f(1.0, 300.0),
        "deretract_speed": _f(0.0, 300.0),
        "lift": _f(0.0, 10.0),
        "min_travel": _f(0.0, 100.0),
        "on_layer_change": _Key("bool"),
    },
    "gcode": {
        "start": _Key("str"),
        "end": _Key("str"),
    },
}

_MATERIAL_SCHEMA: dict[str, dict[str, _Key]] = {
    "material": {
        "hotend_temp": _f(150.0, 500.0),
        "first_layer_hotend_temp": _f(150.0, 500.0),
        "bed_temp": _f(0.0, 150.0),
        "first_layer_bed_temp": _f(0.0, 150.0),
        "fan": _f(0.0, 1.0),
        "fan_from_layer": _i(0, 1000),
        "fan_max": _f(0.0, 1.0, required=False),
        "fan_below_layer_time": _f(0.0, FAN_BELOW_LAYER_TIME_MAX, required=False),
        "overhang_fan": _f(0.0, 1.0, required=False),
        "flow": _f(0.5, 1.5),
        "travel": _Key("choice", choices=TRAVELS, required=False),
        "min_layer_time": _f(0.0, MIN_LAYER_TIME_MAX, required=False),
        "min_print_speed": _f(1.0, 1000.0, required=False),
    },
    "retraction": {
        "length": _f(0.0, 20.0, required=False),
        "speed": _f(1.0, 300.0, required=False),
    },
}

_OPTIONAL_TABLES = {"material": {"retraction"}, "printer": set()}


def _check_value(where: str, key: _Key, value: Any) -> Any:
    """Check one value against its key spec; returns it normalised (floats as float)."""

    def bad(what: str) -> ProfileError:
        return ProfileError(where, what)

    if key.kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad(f"expected a number, got {value!r}")
        if key.kind == "int" and not isinstance(value, int):
            raise bad(f"expected an integer, got {value!r}")
        if key.lo is not None and key.hi is not None and not key.lo <= value <= key.hi:
            raise bad(f"{value!r} is outside [{_num(key.lo)}, {_num(key.hi)}]")
        return float(value) if key.kind == "float" else int(value)
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise bad(f"expected true or false, got {value!r}")
        return value
    if key.kind == "str":
        if not isinstance(value, str):
            raise bad(f"expected a string, got {value!r}")
        return value
    if key.kind == "choice":
        if isinstance(value, bool) or value not in key.choices:
            raise bad(f"{value!r} is not one of {', '.join(map(str, key.choices))}")
        return value
    if key.kind in ("vec2", "vec3"):
        n = int(key.kind[-1])
        if not isinstance(value, list) or len(value) != n:
            raise bad(f"expected [{', '.join('xyz'[:n])}], got {value!r}")
        return tuple(_check_value(where, _f(key.lo or 0.0, key.hi or 0.0), v) for v in value)
    raise AssertionError(key.kind)  # pragma: no cover


def _validate(
    path: Path, data: Mapping[str, Any], schema: dict[str, dict[str, _Key]], optional: set[str]
) -> dict[str, dict[str, Any]]:
    """Every table and key of *schema*, checked; unknown and missing keys refused."""
    out: dict[str, dict[str, Any]] = {}
    for table in data:
        if table not in schema:
            raise ProfileError(
                f"{path}: [{table}]",
                f"unknown table (expected {', '.join(f'[{t}]' for t in schema)})",
            )
    for table, keys in schema.items():
        raw = data.get(table)
        if raw is None:
            if table in optional:
                out[table] = {}
                continue
            raise ProfileError(f"{path}: [{table}]", "missing table")
        if not isinstance(raw, dict):
            raise ProfileError(f"{path}: [{table}]", "expected a table")
        for k in raw:
            if k not in keys:
                raise ProfileError(
                    f"{path}: [{table}] {k}",
                    f"unknown key (valid: {', '.join(keys)})",
                )
        values: dict[str, Any] = {}
        for k, spec in keys.items():
            if k not in raw:
                if spec.required:
                    raise ProfileError(f"{path}: [{table}] {k}", "missing key")
                continue
            values[k] = _check_value(f"{path}: [{table}] {k}", spec, raw[k])
        out[table] = values
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ProfileError(str(path), f"not valid TOML: {e}") from e
    except UnicodeDecodeError as e:  # TOML is UTF-8
        raise ProfileError(str(path), f"not UTF-8 text (byte {e.start}): not a TOML file") from e
    except OSError as e:
        raise ProfileError(str(path), f"cannot read: {e.strerror}") from e


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class Retraction:
    """Retraction settings.

    Attributes
    ----------
    length : float
        Filament pulled back before a travel, mm (0 disables retraction).
    speed : float
        Retraction speed, mm/s.
    deretract_speed : float
        Speed of the priming move after a travel, mm/s (0: the retraction speed).
    lift : float
        Z-hop during retracted travels, mm (0: none).
    min_travel : float
        Travels shorter than this never retract, mm.
    on_layer_change : bool
        Retract at every layer change.
    """

    length: float
    speed: float
    deretract_speed: float
    lift: float
    min_travel: float
    on_layer_change: bool


@dataclass(frozen=True)
class PrinterProfile:
    """A printer: machine limits, speeds, retraction and start/end G-code.

    Attributes
    ----------
    name : str
        The profile's name (its file stem).
    path : pathlib.Path
        Where it was read from.
    build_volume : (3,) tuple of float
        Printable x, y, z extent from the origin, mm.
    min_xy : (2,) tuple of float
        Lowest reachable x and y, mm (≤ 0; start G-code such as an intro line may go there).
    nozzle_diameter, filament_diameter : float
        mm.
    max_hotend_temp, max_bed_temp : float
        Temperature limits, °C.
    relative_e : bool
        M83 (relative E) when true, M82 (absolute E) otherwise.
    baud : int
        Serial link speed.
    progress : bool
        The firmware shows ``M73 P<percent> R<minutes left>`` on its display (Prusa's, or
        Marlin's ``LCD_SET_PROGRESS_MANUALLY``): written G-code files carry one before each
        layer. Optional, default false.
    cancel_objects : bool
        The firmware was built with Marlin's ``CANCEL_OBJECTS`` (``[printer] cancel_objects``,
        optional, default false as in Marlin's default build): a job of several objects
        (``--realizations``) also says each object's start and end with ``M486 T<count>``,
        ``M486 S<index>`` and ``M486 S-1``, so that the printer's own menu can cancel one (the
        OctoPrint comments stay). A firmware without it answers M486 as an unknown command.
    park : (2,) tuple of float or None
        Where the head waits during a pause (``--pause-at``), mm: ``[printer] park``,
        optional, inside the reachable area; None: :attr:`park_xy`'s default.
    defaults : dict
        Slicing defaults: layer_height, first_layer_height, line_width, perimeters, infill,
        infill_angle, top_layers, bottom_layers, seam; and, where the profile sets them, skirt,
        skirt_distance, brim (none, :data:`~fabpore.printspec.SKIRT_DISTANCE` and none
        otherwise), travel (a material's wins; else ``"straight"``) and elephant_foot (the
        first layer's compensation, mm; else none).
    speeds : dict
        mm/s per move kind: outer, inner, thin, infill, solid, first_layer, travel, z; and
        overhang where the profile sets it (perimeters over air at most this fast).
    accel, travel_accel : float
        mm/s².
    retract_accel : float
        mm/s², retractions and primings (E alone), ``[motion] retract_accel``; 0 when not
        given (:attr:`retraction_accel` is then ``accel``).
    junction_deviation : float
        Marlin's junction deviation, mm (used by the time estimate).
    z_accel : float
        The firmware's most Z may accelerate, mm/s² (its ``M201 Z``; ``[motion] z_accel``,
        default Marlin's 100): a move along Z (the layer change, a hop) accelerates no faster
        than that, whatever ``M204`` says. For the estimate only: it is not written.
    emit_motion : bool
        Write ``accel``, ``travel_accel`` and ``junction_deviation`` into the G-code
        (``M204``/``M205`` before the start G-code), so that the printer runs what the time
        estimate and the cooling assume (``[motion] emit``, default true; false leaves the
        firmware's own settings, PrusaSlicer's "use for time estimate only").
    retraction : Retraction
    start_gcode, end_gcode : str
        Templates (see the module docstring).
    """

    name: str
    path: Path
    build_volume: tuple[float, float, float]
    min_xy: tuple[float, float]
    nozzle_diameter: float
    filament_diameter: float
    max_hotend_temp: float
    max_bed_temp: float
    relative_e: bool
    baud: int
    defaults: Mapping[str, Any]
    speeds: Mapping[str, float]
    accel: float
    travel_accel: float
    junction_deviation: float
    retraction: Retraction
    start_gcode: str
    end_gcode: str
    progress: bool = False
    cancel_objects: bool = False
    emit_motion: bool = True
    retract_accel: float = 0.0  # 0: not given (``accel``; see :attr:`retraction_accel`)
    z_accel: float = MARLIN_Z_ACCEL
    park: tuple[float, float] | None = None

    @property
    def retraction_accel(self) -> float:
        """mm/s² of a retraction or priming: ``retract_accel``, else ``accel``."""
        return self.retract_accel or self.accel

    @property
    def park_xy(self) -> tuple[float, float]:
        """Where the head parks for a pause: ``park``, else Marlin's default
        ``NOZZLE_PARK_POINT`` (10 mm in from the minimum X and the maximum Y)."""
        return self.park if self.park is not None else nozzle_park_xy(self.build_volume)


@dataclass(frozen=True)
class MaterialProfile:
    """A filament: temperatures, fan, flow and retraction overrides.

    Attributes
    ----------
    name : str
    path : pathlib.Path
    hotend_temp, first_layer_hotend_temp, bed_temp, first_layer_bed_temp : float
        °C.
    fan : float
        Part-cooling fan duty 0..1.
    fan_from_layer : int
        First layer index (0-based) with the fan on.
    fan_max : float or None
        The fan's duty for short layers (0..1, at least *fan*); None: *fan*.
    fan_below_layer_time : float
        Layers estimated shorter than this (s) run the fan faster than *fan*: at *fan_max*
        below the minimum layer time, in proportion between the two (PrusaSlicer's
        ``fan_below_layer_time``; :func:`fabpore.gcode.fan_duty`); 0: always *fan*.
    overhang_fan : float or None
        The fan's duty (0..1) while perimeters, thin walls and solid infill print over air
        (PrusaSlicer's ``bridge_fan_speed``: bridges and overhangs), where it is above the
        layer's own duty, from *fan_from_layer* on; None: the layer's duty throughout.
    flow : float
        Extrusion multiplier.
    retraction_length, retraction_speed : float or None
        Overrides of the printer's retraction, or None.
    travel : {"straight", "comb"} or None
        The travel mode this material prints best with (PETG strings across pores: it
        combs), over the printer's ``[defaults]``; None: the printer's.
    min_layer_time, min_print_speed : float or None
        Cooling: a layer shorter than *min_layer_time* s has its extruding moves slowed, never
        below *min_print_speed* mm/s; None: :data:`~fabpore.printspec.MIN_LAYER_TIME` and
        :data:`~fabpore.printspec.MIN_PRINT_SPEED`.
    """

    name: str
    path: Path
    hotend_temp: float
    first_layer_hotend_temp: float
    bed_temp: float
    first_layer_bed_temp: float
    fan: float
    fan_from_layer: int
    flow: float
    retraction_length: float | None = None
    retraction_speed: float | None = None
    travel: str | None = None
    min_layer_time: float | None = None
    min_print_speed: float | None = None
    fan_max: float | None = None
    fan_below_layer_time: float = 0.0
    overhang_fan: float | None = None

    @property
    def short_layer_fan(self) -> float:
        """The fan's duty for the shortest layers: *fan_max*, or *fan* if not given."""
        return self.fan if self.fan_max is None else self.fan_max


def _locate(kind: str, name_or_path: str | Path) -> Path:
    try:
        return resources.resolve(kind, name_or_path)
    except InputError as e:
        raise ProfileError(e.where, e.what) from e


def load_printer(name_or_path: str | Path) -> PrinterProfile:
    """Read a printer profile by built-in name or path.

    Raises
    ------
    ProfileError
        On a missing file, bad TOML, an unknown/missing key or a value out of range.
    """
    path = _locate("printers", name_or_path)
    t = _validate(path, _read_toml(path), _PRINTER_SCHEMA, _OPTIONAL_TABLES["printer"])
    p, d = t["printer"], t["defaults"]
    if d["line_width"] < 0.6 * p["nozzle_diameter"] or d["line_width"] > 3 * p["nozzle_diameter"]:
        raise ProfileError(
            f"{path}: [defaults] line_width",
            f"{_num(d['line_width'])} mm is not printable with a {_num(p['nozzle_diameter'])} "
            "mm nozzle (0.6..3 × the nozzle)",
        )
    for key in ("layer_height", "first_layer_height"):
        if d[key] > d["line_width"]:
            raise ProfileError(
                f"{path}: [defaults] {key}",
                f"{_num(d[key])} mm exceeds the line width {_num(d['line_width'])} mm",
            )
    if "park" in p:
        for k, (v, lo, hi) in enumerate(
            zip(p["park"], p["min_xy"], p["build_volume"][:2], strict=False)
        ):
            if not lo <= v <= hi:
                raise ProfileError(
                    f"{path}: [printer] park",
                    f"{'xy'[k]} = {_num(v)} mm is outside the reachable {_num(lo)}..{_num(hi)} mm",
                )
    for which in ("start", "end"):
        check_template(t["gcode"][which], f"{path}: [gcode] {which}")
    r = t["retraction"]
    return PrinterProfile(
        name=path.stem,
        path=path,
        build_volume=p["build_volume"],
        min_xy=p["min_xy"],
        nozzle_diameter=p["nozzle_diameter"],
        filament_diameter=p["filament_diameter"],
        max_hotend_temp=p["max_hotend_temp"],
        max_bed_temp=p["max_bed_temp"],
        relative_e=p["relative_e"],
        baud=p["baud"],
        defaults=dict(d),
        speeds=dict(t["speed"]),
        accel=t["motion"]["accel"],
        travel_accel=t["motion"]["travel_accel"],
        junction_deviation=t["motion"]["junction_deviation"],
        retraction=Retraction(**r),
        start_gcode=t["gcode"]["start"],
        end_gcode=t["gcode"]["end"],
        progress=bool(p.get("progress", False)),
        cancel_objects=bool(p.get("cancel_objects", False)),
        emit_motion=bool(t["motion"].get("emit", True)),
        retract_accel=t["motion"].get("retract_accel", 0.0),
        z_accel=t["motion"].get("z_accel", MARLIN_Z_ACCEL),
        park=p.get("park"),
    )


def load_material(name_or_path: str | Path) -> MaterialProfile:
    """Read a material profile by built-in name or path.

    Raises
    ------
    ProfileError
        On a missing file, bad TOML, an unknown/missing key or a value out of range.
    """
    path = _locate("materials", name_or_path)
    t = _validate(path, _read_toml(path), _MATERIAL_SCHEMA, _OPTIONAL_TABLES["material"])
    m, r = t["material"], t["retraction"]
    if m.get("fan_max") is not None and m["fan_max"] < m["fan"]:
        raise ProfileError(
            f"{path}: [material] fan_max",
            f"{_num(m['fan_max'])} is below fan {_num(m['fan'])} (the short layers' duty is "
            "the higher one)",
        )
    return MaterialProfile(
        name=path.stem,
        path=path,
        **m,
        retraction_length=r.get("length"),
        retraction_speed=r.get("speed"),
    )


def effective_retraction(printer: PrinterProfile, material: MaterialProfile) -> Retraction:
    """The printer's retraction with the material's overrides applied."""
    r = printer.retraction
    return Retraction(
        length=r.length if material.retraction_length is None else material.retraction_length,
        speed=r.speed if material.retraction_speed is None else material.retraction_speed,
        deretract_speed=r.deretract_speed,
        lift=r.lift,
        min_travel=r.min_travel,
        on_layer_change=r.on_layer_change,
    )


# --------------------------------------------------------------------------- templates

_PLACEHOLDER = re.compile(r"\{\{|\}\}|\{([^{}]*)\}")
_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}
_FUNCS: dict[str, Callable[..., Any]] = {"min": min, "max": max, "round": round}

#: Longest command (comment and blanks left out) a rendered start/end G-code line may have:
#: what ``print-now`` can send to Marlin with any line number the firmware takes
#: (:data:`~fabpore.constants.HOST_MAX_LINE` less the number and checksum), wherever in a
#: job the line falls. 79 characters.
TEMPLATE_MAX_COMMAND = HOST_MAX_LINE - HOST_LINE_FRAMING - MARLIN_LINE_NUMBER_DIGITS

#: Characters of a placeholder or a line quoted in an error message.
_SHOWN = 40


class _NotFinite(ArithmeticError):
    """A template value overflowed to ±inf or became NaN."""


def _num(v: float) -> str:
    """A number written compactly: ``210``, ``0.2``, ``-1.5`` (at most 4 decimals)."""
    s = f"{float(v):.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise _NotFinite(v)
    return v


def _eval(node: ast.AST, env: Mapping[str, float]) -> float:
    """The value of an expression's syntax tree; every intermediate value must be finite."""
    if isinstance(node, ast.Expression):
        return _eval(node.body, env)
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return _finite(float(node.value))
    if isinstance(node, ast.Name):
        if node.id not in env:
            raise KeyError(node.id)
        return _finite(float(env[node.id]))
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _finite(_BINOPS[type(node.op)](_eval(node.left, env), _eval(node.right, env)))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_eval(node.operand, env)
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id in _FUNCS
        and not node.keywords
    ):
        return _finite(float(_FUNCS[node.func.id](*(_eval(a, env) for a in node.args))))
    raise ValueError(ast.dump(node))


def _shown(text: str) -> str:
    """*text* on one line (blanks collapsed), cut to :data:`_SHOWN` characters."""
    one = " ".join(text.split())
    return one if len(one) <= _SHOWN else one[: _SHOWN - 1] + "…"


def _placeholder_value(expr: str, env: Mapping[str, float], where: str) -> str:
    """The text of the placeholder ``{expr}``, or a :class:`ProfileError` naming it."""
    shown = f"{{{_shown(expr)}}}"
    try:
        try:
            tree = ast.parse(expr, mode="eval")
        except MemoryError:  # the parser's stack, not the machine's memory: nested too deep
            raise RecursionError from None
        return _num(_eval(tree, env))
    except KeyError as e:
        raise ProfileError(
            where,
            f"unknown variable {e.args[0]!r} in {shown} (known: {', '.join(TEMPLATE_VARIABLES)})",
        ) from e
    except ZeroDivisionError as e:
        raise ProfileError(where, f"{shown} divides by zero") from e
    except (OverflowError, _NotFinite) as e:
        raise ProfileError(where, f"{shown} overflows: a G-code number must be finite") from e
    except RecursionError as e:
        raise ProfileError(where, f"{shown} is nested too deeply") from e
    except (SyntaxError, ValueError, TypeError, ArithmeticError) as e:
        raise ProfileError(where, f"{shown} is not simple arithmetic") from e


def render_template(text: str, env: Mapping[str, float], *, where: str = "template") -> list[str]:
    """Expand a start/end G-code template into lines.

    Every line's command (its ``;`` comment and blanks left out, as ``print-now`` counts it)
    must fit Marlin's line buffer with any line number: at most
    :data:`TEMPLATE_MAX_COMMAND` characters.

    Parameters
    ----------
    text
        The template.
    env
        Values of the variables (:data:`TEMPLATE_VARIABLES`).
    where
        Named in errors.

    Returns
    -------
    list of str
        The G-code lines, without newlines, blank lines removed.

    Raises
    ------
    ProfileError
        On an unknown variable, an expression that is not simple arithmetic or cannot be
        evaluated (division by zero, a value that is not finite, too deep), or a line too
        long for Marlin.
    """

    def sub(m: re.Match[str]) -> str:
        if m.group(0) == "{{":
            return "{"
        if m.group(0) == "}}":
            return "}"
        return _placeholder_value(m.group(1).strip(), env, where)

    out = _PLACEHOLDER.sub(sub, text)
    lines = [ln.strip() for ln in out.splitlines() if ln.strip()]
    for ln in lines:
        command = ln.split(";", 1)[0].strip()  # the host's strip_command
        if not command.isascii():  # print-now sends ASCII only (a comment may be anything)
            raise ProfileError(
                where, f"the line {_shown(command)!r} is not ASCII: print-now could not send it"
            )
        if len(command) > TEMPLATE_MAX_COMMAND:
            raise ProfileError(
                where,
                f"the line {_shown(command)!r} is {len(command)} characters without its comment: "
                f"too long for Marlin (at most {TEMPLATE_MAX_COMMAND}; {HOST_MAX_LINE} with the "
                "line number and checksum print-now adds)",
            )
    return lines


def check_template(text: str, where: str) -> None:
    """Refuse a template with unknown variables, bad expressions or lines too long for Marlin.

    It is rendered with every variable at 1: what fails whatever the values (a constant that
    overflows, a line too long without its placeholders) is refused when the profile loads;
    what depends on the values is refused when the job's G-code is rendered, before a line is
    written or sent (:func:`render_template`).
    """
    render_template(text, dict.fromkeys(TEMPLATE_VARIABLES, 1.0), where=where)
