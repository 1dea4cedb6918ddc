"""Differences of nearly equal polygonal regions, on Clipper's integer grid.

Why Clipper (pyclipper, Angus Johnson's Clipper 1 — what Cura and PrusaSlicer use): the
toolpath stage needs two differences of nearly identical regions in every layer — the section
minus the reach of its outer loop (what is left for thin walls), and the region outside one
loop minus the region inside the next (the gap). The pair shares most of its boundary, up to
rounding, and GEOS's overlay nodes every such near-coincident edge pair in floating point:
about 3 ms a layer on the 50k-point design, three times as long as converting both regions to
Clipper's integer grid, taking the difference there exactly and converting back. (Clipper's
offsets are no faster than GEOS's buffers — about as fast on 700-vertex sections, slower on
small ones — and square sharp corners off differently, so the buffers stay GEOS's.)

A *region* is a list of closed paths — outer contours counter-clockwise, holes clockwise, no
repeated closing vertex — each a list of ``[x, y]`` integer pairs in units of ``1 / SCALE`` mm
(pyclipper's own format).
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyclipper
import shapely

from fabpore.constants import TOOLPATH_CLIPPER_SCALE
from fabpore.errors import GeometryError

__all__ = [
    "SCALE",
    "Region",
    "difference",
    "from_polygons",
    "path_areas",
    "polygons",
    "split",
    "to_shapely",
]

SCALE = float(TOOLPATH_CLIPPER_SCALE)
#: Clipper 1's largest coordinate (its ``hiRange``), grid units.
CLIPPER_RANGE = float(0x3FFFFFFFFFFFFFFF)
#: Vertices this close (grid units) to a neighbour or to the line through their neighbours
#: are cleaned off a difference (pyclipper.CleanPolygons): 1e-7 mm.
CLEAN_DISTANCE = 1e-7 * SCALE
Region = list[list[list[int]]]


def from_polygons(polys: Sequence[Any] | np.ndarray) -> Region:
    """Shapely polygons (valid, non-empty) → a region, vertices rounded to the grid.

    Parameters
    ----------
    polys : sequence of shapely.Polygon, length n

    Returns
    -------
    Region

    Raises
    ------
    GeometryError
        A coordinate (or NaN) outside Clipper's range.
    """
    if len(polys) == 0:
        return []
    g = shapely.orient_polygons(np.asarray(polys, dtype=object))
    r = shapely.get_rings(g)
    xy = shapely.get_coordinates(r)
    if len(xy) and not np.abs(xy).max() * SCALE < CLIPPER_RANGE:
        raise GeometryError("offset", f"coordinates beyond ±{CLIPPER_RANGE / SCALE:.3g} mm")
    n = shapely.get_num_coordinates(r).tolist()
    flat = np.rint(xy * SCALE).astype(np.int64).tolist()
    out, i = [], 0
    for k in n:
        if k >= 4:
            out.append(flat[i : i + k - 1])
        i += k
    return out


def difference(a: Region, b: Region) -> Region:
    """``a − b`` (non-zero fill): contours counter-clockwise, holes clockwise.

    Polygons of the result may touch each other, or themselves, at a vertex (Clipper's output
    is not *strictly* simple: that costs half as much again), and where the two boundaries run
    within a grid unit of each other a polygon can keep a spike one unit wide (see
    :func:`split`, which cleans them off).
    """
    if not a or not b:
        return list(a)
    c = pyclipper.Pyclipper()
    try:
        c.AddPaths(a, pyclipper.PT_SUBJECT, True)
    except pyclipper.ClipperException:  # no valid subject path
        return []
    with contextlib.suppress(pyclipper.ClipperException):  # no valid clip path: none
        c.AddPaths(b, pyclipper.PT_CLIP, True)
    return c.Execute(pyclipper.CT_DIFFERENCE, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)


def _tree(region: Region) -> Any:
    """A region as a PolyTree (a union)."""
    c = pyclipper.Pyclipper()
    if not region:
        return pyclipper.PyPolyNode()
    try:
        c.AddPaths(region, pyclipper.PT_SUBJECT, True)
    except pyclipper.ClipperException:
        return pyclipper.PyPolyNode()
    return c.Execute2(pyclipper.CT_UNION, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)


def _flat(region: Region) -> tuple[np.ndarray, np.ndarray]:
    """All vertices of a region, (v, 2) float64 grid units; (n,) vertex count of each path."""
    cnt = np.fromiter(map(len, region), dtype=np.int64, count=len(region))
    xy = np.array(list(itertools.chain.from_iterable(region)), dtype=np.float64).reshape(-1, 2)
    return xy, cnt


def path_areas(region: Region) -> np.ndarray:
    """(n,) float64: signed area of each path, mm² (holes negative)."""
    if not region:
        return np.zeros(0)
    xy, cnt = _flat(region)
    starts = np.cumsum(cnt) - cnt
    xy = xy - np.repeat(xy[starts], cnt, axis=0)  # exact in float64, and no cancellation
    nxt = np.arange(1, len(xy) + 1)
    nxt[starts + cnt - 1] = starts
    cross = xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1]
    return np.add.reduceat(cross, starts) / (2.0 * SCALE * SCALE)


def split(region: Region, *, min_area: float = 0.0) -> tuple[list[Region], np.ndarray, float]:
    """The polygons of a region (each a contour followed by its holes), small ones left out.

    Contours and holes of less than ``min_area`` (mm²) are dropped first (a tiny hole is
    filled), then polygons whose area, holes deducted, is below it. The paths kept are cleaned
    of vertices within :data:`CLEAN_DISTANCE` of a neighbour or of the line through their
    neighbours (pyclipper.CleanPolygons): spikes of a grid unit's width go.

    Returns
    -------
    list of Region, length n
    (n,) float64
        Their areas, mm².
    float
        The area of the contours dropped, mm².
    """
    if not region:
        return [], np.zeros(0), 0.0
    a = path_areas(region)
    keep = np.abs(a) >= min_area
    lost = float(a[~keep & (a > 0)].sum())
    paths = [p for p, k in zip(region, keep.tolist(), strict=True) if k]
    paths = pyclipper.CleanPolygons(paths, CLEAN_DISTANCE)
    ok = [len(p) >= 3 for p in paths]
    paths = [p for p, k in zip(paths, ok, strict=True) if k]
    a = a[keep][ok]
    if not (a < 0).any():
        return [[p] for p in paths], a, lost
    polys, areas = polygons(_tree(paths))
    small = areas < min_area
    return (
        [p for p, s in zip(polys, small.tolist(), strict=True) if not s],
        areas[~small],
        (lost + float(areas[small].sum())),
    )


def polygons(tree: Any) -> tuple[list[Region], np.ndarray]:
    """The polygons of a PolyTree: each a contour followed by its holes; and their areas.

    Parameters
    ----------
    tree : pyclipper.PyPolyNode

    Returns
    -------
    list of Region, length n
        Depth-first order (a polygon inside a hole comes after the polygon with the hole).
    (n,) float64
        Their areas, mm².
    """
    out: list[Region] = []
    stack = list(reversed(tree.Childs))
    while stack:
        node = stack.pop()
        out.append([node.Contour] + [h.Contour for h in node.Childs])
        for h in reversed(node.Childs):
            stack.extend(reversed(h.Childs))
    if not out:
        return [], np.zeros(0)
    pa = path_areas([p for poly in out for p in poly])
    return out, np.add.reduceat(pa, np.cumsum([0] + [len(poly) for poly in out])[:-1])


def to_shapely(polys: Sequence[Region]) -> np.ndarray:
    """Polygons (each a contour and its holes, as from :func:`polygons`) → shapely.

    Returns
    -------
    (n,) object
        shapely.Polygon each.
    """
    if len(polys) == 0:
        return np.empty(0, dtype=object)
    xy, counts = _flat([p for poly in polys for p in poly])
    ring = shapely.linearrings(xy / SCALE, indices=np.repeat(np.arange(len(counts)), counts))
    owner = np.repeat(np.arange(len(polys)), [len(poly) for poly in polys])
    return shapely.polygons(ring, indices=owner)
