"""Sections from the cloud layers alone: the optional ``[print] slicer = "layers"`` mode.

Each cloud layer (the points sharing one height) gets a 2D region built from its own points:

* a **convex** design: the layer's 2D convex hull;
* a **concave** design: the layer's 2D alpha shape at the part's α (the resolved value the 3D
  solid used, :attr:`fabpore.solid.Solid.alpha`), or at the layer's own 2D α_cover when that
  is larger (every point of the layer in a kept triangle: thin rings are not left empty): the
  union of the layer's 2D Delaunay triangles whose circumradius is at most that α.

A printer layer sliced at mid-height *m* takes the region of the cloud layer nearest to *m*
(the "nearest-layer band"; a tie goes to the lower layer), and nothing outside the cloud's
height range.

This does **not** reproduce the 3D pores: the through-pores and closed cells of the alpha
complex come from tetrahedra spanning several cloud layers, which no per-layer construction
sees (``notes/geometry.md`` §3 measures IoU 0.0–0.7 against the exact sections). It is there
for comparison, previews and non-porous (deterministic, convex) designs, where it agrees with
the solid's sections. The default, ``slicer = "solid"``, is :func:`fabpore.slicer.slice_solid`.
"""

from __future__ import annotations

import contextlib
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from fabpore.errors import InputError

__all__ = [
    "alpha_shape_2d",
    "cloud_layers",
    "convex_region",
    "layer_region",
    "nearest_layers",
    "slice_layers",
    "triangle_circumradii",
]


def cloud_layers(points: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Group a layered cloud's points by height.

    Parameters
    ----------
    points : (N, 3) float64
        The cloud (every point of a layer has the layer's z exactly).

    Returns
    -------
    z : (p,) float64
        The distinct heights, ascending.
    xy : list of (n_j, 2) float64, length p
        The points of each layer, in their order in *points*.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0), []
    z, inv = np.unique(pts[:, 2], return_inverse=True)
    order = np.argsort(inv, kind="stable")
    cuts = np.cumsum(np.bincount(inv, minlength=len(z)))[:-1]
    return z, [np.ascontiguousarray(a[:, :2]) for a in np.split(pts[order], cuts)]


def _polygonal(g: Any) -> Any:
    """*g*'s polygonal part, oriented (contours counter-clockwise, holes clockwise).

    Returns a Polygon, a MultiPolygon, or an empty Polygon (points, lines: no area).
    """
    if g.is_empty:
        return shapely.Polygon()
    if isinstance(g, shapely.GeometryCollection | shapely.MultiLineString | shapely.MultiPoint):
        polys = [p for p in shapely.get_parts(g) if isinstance(p, shapely.Polygon)]
        if not polys:
            return shapely.Polygon()
        g = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    if not isinstance(g, shapely.Polygon | shapely.MultiPolygon):
        return shapely.Polygon()
    if isinstance(g, shapely.MultiPolygon) and len(g.geoms) == 1:
        g = g.geoms[0]
    return shapely.orient_polygons(g)


def convex_region(xy: np.ndarray) -> Any:
    """The 2D convex hull of one layer's points.

    Parameters
    ----------
    xy : (n, 2) float64

    Returns
    -------
    shapely.Polygon
        Counter-clockwise; empty when the points span no area (fewer than 3, or collinear).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 3:
        return shapely.Polygon()
    return _polygonal(shapely.convex_hull(shapely.multipoints(xy)))


def triangle_circumradii(tri: np.ndarray) -> np.ndarray:
    """Circumradius of each triangle, ``abc / (4 · area)``.

    Parameters
    ----------
    tri : (T, 3, 2) float64
        Corner coordinates.

    Returns
    -------
    (T,) float64
        ``inf`` for a degenerate (zero-area) triangle.
    """
    tri = np.asarray(tri, dtype=np.float64).reshape(-1, 3, 2)
    p0, p1, p2 = tri[:, 0], tri[:, 1], tri[:, 2]
    a = np.hypot(*(p1 - p2).T)
    b = np.hypot(*(p2 - p0).T)
    c = np.hypot(*(p0 - p1).T)
    u, v = p1 - p0, p2 - p0
    twice_area = np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = a * b * c / (2.0 * twice_area)
    return np.where(twice_area > 0, r, np.inf)


def alpha_shape_2d(xy: np.ndarray, alpha: float, *, cover: bool = False) -> Any:
    """The 2D alpha shape of one layer's points: Delaunay triangles with circumradius ≤ α.

    The same rule as the 3D alpha complex (:func:`fabpore.hull.alpha_complex`), one dimension
    down. The kept triangles tile their union, which :func:`shapely.coverage_union_all` merges
    exactly.

    Parameters
    ----------
    xy : (n, 2) float64
        The layer's points.
    alpha : float
        α in mm (> 0).
    cover : bool
        Use at least the layer's own 2D α_cover: the smallest α for which every point lies in
        a kept triangle (the 2D analogue of α auto), so that no point is left out.

    Returns
    -------
    shapely.Polygon or shapely.MultiPolygon
        Valid, possibly with holes, contours counter-clockwise and holes clockwise; an empty
        Polygon when no triangle is kept.

    Raises
    ------
    InputError
        α not a positive finite number.
    """
    a = float(alpha)
    if not (a > 0 and np.isfinite(a)):
        raise InputError("alpha_shape_2d", f"α must be a positive number of mm, got {alpha!r}")
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 3:
        return shapely.Polygon()
    tris = shapely.get_parts(shapely.delaunay_triangles(shapely.multipoints(xy)))
    if len(tris) == 0:
        return shapely.Polygon()
    corners = shapely.get_coordinates(tris).reshape(len(tris), 4, 2)[:, :3]
    radii = triangle_circumradii(corners)
    if cover:
        a = max(a, _alpha_cover(corners, radii))
    keep = radii <= a
    if not keep.any():
        return shapely.Polygon()
    g = shapely.coverage_union_all(tris[keep])
    if not g.is_valid:  # a hole touching its contour at a vertex: let GEOS rebuild it
        g = shapely.union_all(tris[keep])
    return _polygonal(g)


def _alpha_cover(corners: np.ndarray, radii: np.ndarray) -> float:
    """The smallest α for which every corner lies in a triangle of circumradius ≤ α.

    Parameters
    ----------
    corners : (T, 3, 2) float64
        Delaunay triangles by their corners (the input points exactly).
    radii : (T,) float64
        Their circumradii.
    """
    key = (corners[..., 0] + 1j * corners[..., 1]).ravel()  # exact: the points themselves
    _, inv = np.unique(key, return_inverse=True)
    best = np.full(inv.max() + 1, np.inf)
    np.minimum.at(best, inv, np.repeat(radii, 3))
    finite = best[np.isfinite(best)]
    return float(finite.max()) if len(finite) else 0.0


def layer_region(xy: np.ndarray, kind: str, alpha: float | None) -> Any:
    """One cloud layer's region: the convex hull (``kind="convex"``) or the 2D alpha shape.

    The alpha shape is taken at the larger of the part's α and the layer's own 2D α_cover
    (``alpha_shape_2d(..., cover=True)``): the 3D α is often smaller than a thin ring's
    in-plane spacing, and would leave such layers empty.

    Parameters
    ----------
    xy : (n, 2) float64
    kind : {"convex", "concave"}
    alpha : float or None
        The part's α (concave only).
    """
    if kind == "convex" or alpha is None:
        return convex_region(xy)
    return alpha_shape_2d(xy, alpha, cover=True)


def nearest_layers(z_layers: np.ndarray, zs: np.ndarray) -> np.ndarray:
    """The cloud layer nearest to each slicing height (a tie goes to the lower layer).

    Parameters
    ----------
    z_layers : (p,) float64
        Cloud layer heights, ascending.
    zs : (L,) float64
        Slicing heights.

    Returns
    -------
    (L,) int64
        Indices into *z_layers*; −1 for a height below the lowest or above the highest layer.
    """
    zl = np.asarray(z_layers, dtype=np.float64).reshape(-1)
    z = np.asarray(zs, dtype=np.float64).reshape(-1)
    if len(zl) == 0:
        return np.full(len(z), -1, dtype=np.int64)
    hi = np.clip(np.searchsorted(zl, z, side="left"), 0, len(zl) - 1)
    lo = np.clip(hi - 1, 0, len(zl) - 1)
    pick = np.where(np.abs(z - zl[lo]) <= np.abs(zl[hi] - z), lo, hi).astype(np.int64)
    pick[(z < zl[0]) | (z > zl[-1])] = -1
    return pick


@dataclass
class _Layers:
    """A solid's cloud layers and the regions computed so far (kept with the solid)."""

    z: np.ndarray  # (p,) float64
    xy: list[np.ndarray]  # p × (n_j, 2)
    regions: dict[int, Any] = field(default_factory=dict)


#: Per solid, its :class:`_Layers` (a solid is immutable; entries go with their solid).
_LAYERS: weakref.WeakKeyDictionary[Any, _Layers] = weakref.WeakKeyDictionary()


def _layers(solid: Any) -> _Layers:
    try:
        got = _LAYERS.get(solid)
    except TypeError:  # not weak-referenceable: not kept
        got = None
    if got is None:
        got = _Layers(*cloud_layers(solid.points))
        with contextlib.suppress(TypeError):
            _LAYERS[solid] = got
    return got


def slice_layers(solid: Any, z_mids: Sequence[float] | np.ndarray) -> list[Any]:
    """The "layers" sections of *solid*: the nearest cloud layer's 2D region at each height.

    Parameters
    ----------
    solid : fabpore.solid.Solid
        Its points (N, 3) are the cloud's (in the frame of *z_mids*); ``kind`` and ``alpha``
        choose the region (:func:`layer_region`).
    z_mids : (L,) float
        Slicing heights (mm), any order.

    Returns
    -------
    list of shapely.Polygon or shapely.MultiPolygon, length L
        An empty Polygon outside the cloud's height range. Each region is computed once per
        solid and process, however many printer layers share it.
    """
    z = np.asarray(z_mids, dtype=np.float64).reshape(-1)
    if len(z) == 0:
        return []
    if not np.all(np.isfinite(z)):
        raise InputError("slice_layers", "slicing heights must be finite")
    lay = _layers(solid)
    pick = nearest_layers(lay.z, z)
    out = []
    for j in pick.tolist():
        if j < 0:
            out.append(shapely.Polygon())
            continue
        if j not in lay.regions:
            lay.regions[j] = layer_region(lay.xy[j], solid.kind, solid.alpha)
        out.append(lay.regions[j])
    return out
