"""argparse value types shared by the commands: one message for each kind of bad value."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T", int, float)


def _checked(text: str, parse: Callable[[str], T], ok: Callable[[T], bool], what: str) -> T:
    """``parse(text)`` if it parses and passes *ok*; else the one-line ``must be WHAT`` error."""
    try:
        v = parse(text)
    except ValueError:
        v = None
    if v is None or not ok(v):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    """An integer ≥ 0 (realizations, seeds, counts, layer numbers)."""
    return _checked(text, int, lambda v: v >= 0, "an integer ≥ 0")


def positive_float(text: str) -> float:
    """A finite number > 0 (lengths in mm)."""
    return _checked(text, float, lambda v: v > 0 and math.isfinite(v), "a number > 0")


def finite_float(text: str) -> float:
    """Any finite number (angles in degrees)."""
    return _checked(text, float, math.isfinite, "a finite number")


def fraction(text: str) -> float:
    """A number in 0..1 (densities)."""
    return _checked(text, float, lambda v: 0.0 <= v <= 1.0, "a number in 0..1")


def height_mm(text: str) -> float:
    """A finite height > 0, mm (preview's ``--z``)."""
    return _checked(text, float, lambda v: v > 0 and math.isfinite(v), "a height > 0 in mm")


def dpi(text: str) -> float:
    """A text scale in 10..1000 (preview's ``--dpi``)."""
    return _checked(text, float, lambda v: 10 <= v <= 1000, "a number 10..1000")


def _zero_to(text: str, top: float, unit: str) -> float:
    """A number in 0..*top* (``must be a number 0..TOP (UNIT)`` otherwise)."""
    return _checked(text, float, lambda v: 0.0 <= v <= top, f"a number 0..{top:g} ({unit})")


def adhesion_mm(text: str) -> float:
    """A skirt distance or brim width, mm: 0..:data:`~fabpore.printspec.ADHESION_MAX_MM`."""
    from fabpore.printspec import ADHESION_MAX_MM

    return _zero_to(text, ADHESION_MAX_MM, "mm")


def skirt_loops(text: str) -> int:
    """A skirt loop count: 0..:data:`~fabpore.printspec.SKIRT_MAX_LOOPS`."""
    from fabpore.printspec import SKIRT_MAX_LOOPS

    return _checked(
        text, int, lambda v: 0 <= v <= SKIRT_MAX_LOOPS, f"an integer 0..{SKIRT_MAX_LOOPS}"
    )


def layer_time(text: str) -> float:
    """A minimum layer time, s: 0..:data:`~fabpore.printspec.MIN_LAYER_TIME_MAX` (0: off)."""
    from fabpore.printspec import MIN_LAYER_TIME_MAX

    return _zero_to(text, MIN_LAYER_TIME_MAX, "seconds")


def print_speed(text: str) -> float:
    """A print speed, mm/s: above 0, at most 1000."""
    return _checked(text, float, lambda v: 0.0 < v <= 1000.0, "a number in (0, 1000] (mm/s)")


def elephant_mm(text: str) -> float:
    """An elephant-foot compensation, mm: 0..:data:`~fabpore.printspec.ELEPHANT_FOOT_MAX_MM`."""
    from fabpore.printspec import ELEPHANT_FOOT_MAX_MM

    return _zero_to(text, ELEPHANT_FOOT_MAX_MM, "mm")


def pause_at(text: str) -> object:
    """``Z``, ``LK`` or either with ``:MESSAGE``: a :class:`~fabpore.printspec.Pause` above Z mm
    (> 0), or before layer K (≥ 1, as ``;LAYER:`` counts)."""
    from fabpore.printspec import Pause, pause_message_problem

    where, _, message = text.partition(":")
    z = layer = None
    try:
        if where[:1] in ("L", "l"):
            layer = int(where[1:])
        else:
            z = float(where)
    except ValueError:
        pass
    if not ((z is not None and z > 0 and math.isfinite(z)) or (layer is not None and layer >= 1)):
        raise argparse.ArgumentTypeError(
            "must be Z or LK, and :MESSAGE if need be (Z > 0 in mm, or K ≥ 1 a layer's number "
            f"as ;LAYER: counts), got {text!r}"
        )
    problem = pause_message_problem(message)
    if problem:
        raise argparse.ArgumentTypeError(f"the message must be {problem}")
    return Pause(z, message.strip(), layer)
