"""argparse value types shared by the commands: one message for each kind of bad value."""

from __future__ import annotations

import argparse
import math


def nonneg_int(text: str) -> int:
    """An integer ≥ 0 (realizations, seeds, counts, layer numbers)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 0, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0 (lengths in mm)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not v > 0 or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def fraction(text: str) -> float:
    """A number in 0..1 (densities)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in 0..1, got {text!r}") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in 0..1, got {text!r}")
    return v
