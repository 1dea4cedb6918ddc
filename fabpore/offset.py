"""Polygon offsets and booleans of the toolpath stage, on Clipper's integer grid.

Why Clipper (pyclipper, Angus Johnson's Clipper 1 — what Cura and PrusaSlicer use for the same
job): a layer's perimeters, thin walls and gap fill are a chain of offsets and differences of
nearly identical polygons (the reach of the outer loop equals the section almost everywhere,
and so do the regions either side of a gap). GEOS nodes every near-coincident edge pair of
such an overlay in floating point, which is slow (about 3 ms a layer on the 50k-point design,
four times Clipper's) and occasionally fails (a TopologyException); Clipper works exactly on
integers. Its offsets are only slightly faster than GEOS's buffers, but keeping the whole chain
in Clipper's coordinates saves the conversions in between. Its mitre limit is PrusaSlicer's: a
corner whose mitre would reach beyond ``limit × delta`` is squared off at ``delta`` (GEOS cuts
it at ``limit × delta``), a difference confined to corners sharper than 39° at limit 3.

A *region* is a list of closed paths — outer contours counter-clockwise, holes clockwise, no
repeated closing vertex — each a list of ``[x, y]`` integer pairs in units of
``1 / SCALE`` mm (pyclipper's own format, so a result goes back in without conversion). Every
result of :func:`offset`, :func:`difference`, :func:`intersection` is oriented that way.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyclipper
import shapely

from fabpore.constants import TOOLPATH_ARC_SEGMENTS, TOOLPATH_CLIPPER_SCALE, TOOLPATH_MITRE_LIMIT

__all__ = [
    "SCALE",
    "Region",
    "area",
    "difference",
    "from_polygons",
    "intersection",
    "offset",
    "path_areas",
    "polygons",
    "rings",
    "split",
    "to_shapely",
]

SCALE = float(TOOLPATH_CLIPPER_SCALE)
Region = list[list[list[int]]]


def from_polygons(polys: Sequence[Any] | np.ndarray) -> Region:
    """Shapely polygons (valid, non-empty) → a region, vertices rounded to the grid.

    Parameters
    ----------
    polys : sequence of shapely.Polygon, length n

    Returns
    -------
    Region
    """
    if len(polys) == 0:
        return []
    g = shapely.orient_polygons(np.asarray(polys, dtype=object))
    r = shapely.get_rings(g)
    xy = shapely.get_coordinates(r)
    n = shapely.get_num_coordinates(r).tolist()
    flat = np.rint(xy * SCALE).astype(np.int64).tolist()
    out, i = [], 0
    for k in n:
        if k >= 4:
            out.append(flat[i : i + k - 1])
        i += k
    return out


def offset(
    region: Region,
    delta: float,
    *,
    join: str = "miter",
    limit: float = TOOLPATH_MITRE_LIMIT,
    quad_segs: int = TOOLPATH_ARC_SEGMENTS,
    tree: bool = False,
) -> Any:
    """Offset a region by ``delta`` mm (< 0 shrinks it).

    Parameters
    ----------
    region : Region
    delta : float
        Offset distance, mm.
    join : {"miter", "round"}
        Corner joins: mitred up to ``limit`` × delta (then squared), or arcs of ``quad_segs``
        segments per quarter circle (as shapely's ``quad_segs``).
    tree : bool
        Return pyclipper's PolyTree (holes under their contours) instead of a region.

    Returns
    -------
    Region, or pyclipper.PyPolyNode with ``tree``
    """
    if not region or (delta == 0 and not tree):
        return list(region) if not tree else _tree(region)
    d = float(delta) * SCALE
    if join == "round":
        # Clipper's arc tolerance is the sagitta of one arc step: quad_segs steps per 90°.
        arc = abs(d) * (1.0 - math.cos(math.pi / (4.0 * quad_segs)))
        o = pyclipper.PyclipperOffset(2.0, arc)
        o.AddPaths(region, pyclipper.JT_ROUND, pyclipper.ET_CLOSEDPOLYGON)
    else:
        o = pyclipper.PyclipperOffset(float(limit), 0.25)
        o.AddPaths(region, pyclipper.JT_MITER, pyclipper.ET_CLOSEDPOLYGON)
    return o.Execute2(d) if tree else o.Execute(d)


def _boolean(a: Region, b: Region, op: int, tree: bool) -> Any:
    c = pyclipper.Pyclipper()
    try:
        c.AddPaths(a, pyclipper.PT_SUBJECT, True)
    except pyclipper.ClipperException:  # no valid subject path
        return _tree([]) if tree else []
    if b:
        with contextlib.suppress(pyclipper.ClipperException):  # no valid clip path: none
            c.AddPaths(b, pyclipper.PT_CLIP, True)
    if tree:
        return c.Execute2(op, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)
    return c.Execute(op, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)


def difference(a: Region, b: Region, *, tree: bool = False) -> Any:
    """``a − b``; a region, or a PolyTree with ``tree``."""
    if not a:
        return _tree([]) if tree else []
    if not b and not tree:
        return list(a)
    return _boolean(a, b, pyclipper.CT_DIFFERENCE, tree)


def intersection(a: Region, b: Region, *, tree: bool = False) -> Any:
    """``a ∩ b``; a region, or a PolyTree with ``tree``."""
    if not a or not b:
        return _tree([]) if tree else []
    return _boolean(a, b, pyclipper.CT_INTERSECTION, tree)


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


def area(region: Region) -> float:
    """Area of a region, mm² (contours minus holes)."""
    return float(path_areas(region).sum())


def split(region: Region, *, min_area: float = 0.0) -> tuple[list[Region], np.ndarray, float]:
    """The polygons of a region (each a contour followed by its holes), small ones left out.

    Contours and holes of less than ``min_area`` (mm²) are dropped first (a tiny hole is
    filled), then polygons whose area, holes deducted, is below it.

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
    a = a[keep]
    if not (a < 0).any():
        return [[p] for p in paths], a, lost
    polys, areas = polygons(_tree(paths))
    small = areas < min_area
    return (
        [p for p, s in zip(polys, small.tolist(), strict=True) if not s],
        areas[~small],
        (lost + float(areas[small].sum())),
    )


def polygons(tree: Any, *, min_area: float = 0.0) -> tuple[list[Region], np.ndarray]:
    """The polygons of a PolyTree: each a contour followed by its holes; and their areas.

    Parameters
    ----------
    tree : pyclipper.PyPolyNode
    min_area : float
        Polygons of a smaller area (mm², holes deducted) are left out.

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
    areas = np.add.reduceat(pa, np.cumsum([0] + [len(poly) for poly in out])[:-1])
    if min_area > 0:
        big = areas >= min_area
        out = [p for p, b in zip(out, big.tolist(), strict=True) if b]
        areas = areas[big]
    return out, areas


def to_shapely(polys: Sequence[Region]) -> np.ndarray:
    """Polygons (each a contour and its holes, as from :func:`polygons`) → shapely.

    Returns
    -------
    (n,) object
        shapely.Polygon each.
    """
    if len(polys) == 0:
        return np.empty(0, dtype=object)
    paths = [p for poly in polys for p in poly]
    counts = [len(p) for p in paths]
    xy = np.array([v for p in paths for v in p], dtype=np.float64) / SCALE
    ring = shapely.linearrings(xy, indices=np.repeat(np.arange(len(paths)), counts))
    owner = np.repeat(np.arange(len(polys)), [len(poly) for poly in polys])
    return shapely.polygons(ring, indices=owner)


def rings(region: Region) -> list[tuple[np.ndarray, bool]]:
    """The paths of a region as float rings: ((k, 2) float64 mm, is_hole) each."""
    out = []
    for p in region:
        if len(p) >= 3:
            out.append((np.array(p, dtype=np.float64) / SCALE, pyclipper.Area(p) < 0))
    return out
