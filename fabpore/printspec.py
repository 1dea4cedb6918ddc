"""A design's ``[print]`` table as a value, and the slicers it may name.

Apart from :mod:`fabpore.design` (which imports numpy) so that the command line can build
its parser, whose slicing options mirror these fields (:func:`fabpore.pipeline.
add_slicing_arguments`), without importing numpy: ``fabpore list``, ``ports`` or ``--help``
start 0.14 s sooner.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ADHESION_MAX_MM",
    "ELEPHANT_FOOT_MAX_MM",
    "FAN_BELOW_LAYER_TIME_MAX",
    "LAYER_HEIGHT_MIN",
    "MIN_LAYER_TIME",
    "MIN_LAYER_TIME_MAX",
    "MIN_PRINT_SPEED",
    "PAUSE_MESSAGE_MAX",
    "PERIMETERS_MAX",
    "SKIRT_DISTANCE",
    "SKIRT_MAX_LOOPS",
    "SLICERS",
    "SOLID_LAYERS_MAX",
    "TRAVELS",
    "Pause",
    "PrintSpec",
    "pause_message_problem",
]

#: ``[print] slicer``: ``"solid"`` (the default: exact sections of the 3D solid) or ``"layers"``
#: (each cloud layer's own 2D hull, :mod:`fabpore.layerslice`; does not reproduce the 3D pores).
SLICERS = ("solid", "layers")

#: ``[print] travel``: ``"straight"`` (the default: travels go straight, and retract where they
#: leave the section) or ``"comb"`` (routed inside the part where they would leave it,
#: :mod:`fabpore.comb`).
TRAVELS = ("straight", "comb")


#: ``[print] skirt``: at most this many skirt loops.
SKIRT_MAX_LOOPS = 50

#: ``[print] skirt_distance`` and ``brim``: at most this many mm.
ADHESION_MAX_MM = 100.0

#: ``skirt_distance`` when neither the command line, the design nor the printer's
#: ``[defaults]`` say (mm; CuraEngine's classic skirt distance).
SKIRT_DISTANCE = 3.0

#: Cooling: a layer whose estimated time is below this many seconds has its extruding moves
#: slowed until it takes that long (0: never), when neither the command line, the design nor
#: the material say; PrusaSlicer's ``slowdown_below_layer_time`` and CuraEngine's
#: ``cool_min_layer_time`` default to 5 s too.
MIN_LAYER_TIME = 5.0

#: The cooling slowdown never takes an extruding move below this speed, mm/s (PrusaSlicer's
#: ``min_print_speed``, CuraEngine's ``cool_min_speed``: both 10).
MIN_PRINT_SPEED = 10.0

#: ``elephant_foot``: at most this many mm.
ELEPHANT_FOOT_MAX_MM = 2.0

#: ``min_layer_time``: at most this many seconds.
MIN_LAYER_TIME_MAX = 600.0

#: The thinnest layer printed, mm (``layer_height`` and ``first_layer_height`` at least; a part
#: lower than this has nothing to print).
LAYER_HEIGHT_MIN = 0.02

#: ``perimeters``: at most this many (a printer's ``[defaults]`` too).
PERIMETERS_MAX = 50

#: ``top_layers`` and ``bottom_layers``: at most this many each (a printer's ``[defaults]`` too).
SOLID_LAYERS_MAX = 1000

#: A material's ``fan_below_layer_time``: at most this many seconds.
FAN_BELOW_LAYER_TIME_MAX = 3600.0


#: A pause's message: at most this many characters. Marlin holds a command line in 96 bytes
#: (``MAX_CMD_SIZE``), with the line number and checksum print-now adds and ``M117 ``.
PAUSE_MESSAGE_MAX = 60


def pause_message_problem(text: str) -> str | None:
    """What is wrong with *text* as a pause's message (shown by ``M117``), or None.

    Printable ASCII only (a printer's display has no other characters), at most
    :data:`PAUSE_MESSAGE_MAX` of them, and neither ``;`` (a G-code comment would cut it) nor
    ``*`` (the start of a line's checksum to Marlin).
    """
    if len(text) > PAUSE_MESSAGE_MAX:
        return f"at most {PAUSE_MESSAGE_MAX} characters, got {len(text)}"
    bad = sorted({c for c in text if not " " <= c <= "~" or c in ";*"})
    if bad:
        return f"printable ASCII without ';' or '*' only, got {''.join(bad)!r}"
    return None


@dataclass(frozen=True)
class Pause:
    """A pause of the print (``[print] pause_at``, ``--pause-at``): before the first layer whose
    top is above *z* (mm over the bed), or before layer *layer* (its number as ``;LAYER:`` and
    ``preview --layer`` count them, from 0), the head parks and the printer waits for its user
    (``M0``), showing *message* (``M117``; empty: a default naming where)."""

    z: float | None = None
    message: str = ""
    layer: int | None = None

    @property
    def label(self) -> str:
        """Where, for messages: ``2 mm`` or ``layer 10``."""
        return f"layer {self.layer}" if self.z is None else f"{self.z:g} mm"

    @property
    def shown(self) -> str:
        """The text the printer's display shows: the message, or one naming where."""
        if self.message:
            return self.message
        where = f"before layer {self.layer}" if self.z is None else f"above Z{self.z:g}"
        return f"Paused {where}: press to resume"


@dataclass(frozen=True)
class PrintSpec:
    """``[print]``: overrides of the printer/material profiles (``None`` = from the profile)."""

    printer: str | None = None
    material: str | None = None
    layer_height: float | None = None
    first_layer_height: float | None = None
    line_width: float | None = None
    perimeters: int | None = None
    infill: float | None = None
    infill_angle: float | None = None
    top_layers: int | None = None
    bottom_layers: int | None = None
    seam: str | None = None
    placement: str | tuple[float, float] | None = None
    slicer: str | None = None
    outer_first: bool | None = None
    travel: str | None = None
    skirt: int | None = None
    skirt_distance: float | None = None
    brim: float | None = None
    overhang_speed: float | None = None
    min_layer_time: float | None = None
    min_print_speed: float | None = None
    elephant_foot: float | None = None
    pause_at: tuple[Pause, ...] | None = None
