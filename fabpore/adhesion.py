"""Skirt and brim: loops round the first layer, to prime the nozzle and hold the part down.

A porous part stands on little: the first layer of a thin-walled design (fig5, fig6) is a
lace of walls a line or two wide, and its pores reach the bed when ``bottom_layers = 0``.
Every slicer offers the two remedies; fabpore plans them as beads of the first layer:

- **Brim** (``brim`` mm wide): loops outward from the first layer's *envelope*, the first
  one spacing ``s`` from it (where the envelope is the part's edge, its bead overlaps the
  part's outer bead as two perimeters overlap), *n* = ⌊brim / s⌋ of them, so that the brim's
  outer edge lies ``n·s`` from the part. The envelope is the first layer's islands with their
  holes filled, closed by the brim's reach and its holes filled again: a porous first layer is
  a lace of small islands, and a brim round each (PrusaSlicer's "outer brim only") would fill
  its pores, and weld a nested cascade across its clearances. So the brim goes round the
  outside alone: pores, the bore of a ring and the clearances stay free. Islands farther
  apart than twice that reach each get a brim of their own.
- **Skirt** (``skirt`` loops, ``skirt_distance`` mm away): loops round the convex hull of the
  first layer and its brim, their inner edge ``skirt_distance`` from it (PrusaSlicer's skirt;
  Cura's ``skirt_gap``). Printed first, it primes the nozzle and shows the bed's level before
  the part begins.

Outward offsets are round (Clipper 2, :mod:`fabpore.offset`), their arcs' chords within
:data:`ADHESION_ARC_TOL` of the arcs. Pure geometry: no print order, no G-code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from fabpore import offset

__all__ = ["ADHESION_ARC_TOL", "adhesion_loops", "brim_loop_count", "envelope", "footprint_margin"]

#: Largest distance (mm) a round offset's chords stray inside its arcs: a skirt 3 mm out
#: with the toolpaths' 12 segments a turn would come 0.1–0.2 mm closer at the corners. The
#: envelope's closing cuts a convex corner by about as much again (its erosion's lines
#: follow the dilation's chords), so a brim comes about twice this closer than its nominal
#: distance there (4.4 µm at a square's corner).
ADHESION_ARC_TOL = 0.002


def _grow(r: Any, d: float) -> Any:
    """*r* grown by *d* (mm; negative: shrunk) with round joins within ADHESION_ARC_TOL."""
    return offset.offset(r, d, "round", segments=offset.arc_segments(d, ADHESION_ARC_TOL))


def brim_loop_count(brim: float, s: float) -> int:
    """Loops in a brim *brim* mm wide at spacing *s*: ⌊brim / s⌋, at least one (0: none)."""
    if brim <= 0:
        return 0
    return max(1, int(brim / s + 1e-9))


def footprint_margin(
    *, w: float, s: float, skirt: int, skirt_distance: float, brim: float
) -> float:
    """How far (mm) the skirt and brim's beads reach beyond the first layer's outline.

    The outermost bead's outer edge: a brim's ``n·s``, then a skirt's gap and its loops. An
    upper bound for the safety envelope: the skirt follows the convex hull, which lies
    inside the outline's bounding box.
    """
    reach = brim_loop_count(brim, s) * s
    if skirt > 0:
        reach += skirt_distance + w + (skirt - 1) * s
    return reach


def envelope(polys: list[Any], reach: float) -> Any:
    """The region a brim goes round: the islands' exteriors, closed by *reach* (mm, round
    joins), holes filled (see the module docstring); a Clipper region."""
    outline = _outline(polys)
    if outline.is_empty() or reach <= 0:
        return outline
    closed = _grow(_grow(outline, reach), -reach)
    return offset.union_paths([p for p, hole in offset.rings(closed) if not hole])


def _outline(polys: list[Any]) -> Any:
    """The union of the polygons' exteriors (holes filled), as a Clipper region (a nested
    cascade's outer ring, filled, holds the inner parts whole)."""
    parts = shapely.get_parts(np.asarray(polys, dtype=object))
    parts = parts[(shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)]
    if len(parts) == 0:
        return offset.empty()
    return offset.region(shapely.union_all(shapely.polygons(shapely.get_exterior_ring(parts))))


def adhesion_loops(
    polys: list[Any],
    *,
    w: float,
    s: float,
    skirt: int = 0,
    skirt_distance: float = 3.0,
    brim: float = 0.0,
    res: float = 0.0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The skirt's and the brim's loops round a first layer.

    Parameters
    ----------
    polys : list of shapely.Polygon
        The first layer's islands (valid), bed coordinates.
    w, s : float
        Line width and bead spacing (``w − h(1 − π/4)``), mm.
    skirt : int
        Skirt loops, ≥ 0.
    skirt_distance : float
        Gap between the part (or its brim) and the skirt's inner edge, mm, ≥ 0.
    brim : float
        Brim width, mm, ≥ 0 (0: none).
    res : float
        Path simplification tolerance, mm.

    Returns
    -------
    skirt : list of (k, 2) float64
        Closed paths (no repeated vertex), outermost first.
    brim : list of (k, 2) float64
        Closed paths, outermost first; a level with several islands apart has a ring each.
    """
    n_brim = brim_loop_count(brim, s)
    if not polys or (skirt <= 0 and n_brim == 0):
        return [], []
    # closed by the brim's reach and a spacing more: brims that would meet merge
    outline = envelope(polys, (n_brim + 1) * s) if n_brim else _outline(polys)
    if outline.is_empty():
        return [], []
    brim_loops: list[np.ndarray] = []
    for k in reversed(range(n_brim)):  # outermost first: the brim ends next to the part
        brim_loops += offset.loops(_grow(outline, (k + 1) * s - w / 2), res)
    skirt_loops: list[np.ndarray] = []
    if skirt > 0:
        base = _grow(outline, n_brim * s) if n_brim else outline
        hull = base.hull()
        for k in reversed(range(skirt)):
            d = skirt_distance + w / 2 + k * s
            skirt_loops += offset.loops(_grow(hull, d), res)
    return skirt_loops, brim_loops
