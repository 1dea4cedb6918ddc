"""Polygon offsets and booleans for toolpaths, by Clipper 2 (manifold3d's ``CrossSection``).

Why Clipper 2: the toolpath stage offsets every section several times (each loop is an
opening: an erosion and a dilation; then the reach of the outer loop, the inside of the next
loop, the gaps' openings) and takes two differences of nearly equal regions (the section less
the reach of its outer loop, and a gap's outside less its inside). On the 50k-point design's
sections (about 1000 vertices and 50 holes each) Clipper 2 offsets a section 2.7 × faster
than GEOS's buffer, and its differences of such pairs, exact on its integer grid, beat
GEOS's floating-point overlay (which nodes every near-coincident edge pair) by more still.
Clipper is what Cura and PrusaSlicer offset with; manifold3d (Apache-2.0) ships Clipper 2 with
numpy in and out.

A *region* is a :class:`manifold3d.CrossSection`: contours counter-clockwise, holes
clockwise, free of self-intersections, coordinates on Clipper 2's grid of 1e-8 mm
(manifold's precision). Shapely geometry goes in through :func:`region` and comes back out
through :func:`polygons` (valid polygons), :func:`loops` (closed paths, for beads) or
:func:`rings` (those paths with whether each is a hole).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely
from manifold3d import CrossSection, FillRule, JoinType

from fabpore.constants import TOOLPATH_ARC_SEGMENTS, TOOLPATH_MITRE_LIMIT
from fabpore.errors import GeometryError
from fabpore.shoelace import signed_areas

__all__ = [
    "COORD_LIMIT",
    "arc_segments",
    "as_region",
    "elephant_foot",
    "empty",
    "from_paths",
    "loops",
    "offset",
    "opening",
    "polygons",
    "region",
    "ring_paths",
    "rings",
    "union_paths",
]

#: Largest coordinate a region takes (mm): Clipper 2 keeps coordinates as 64-bit integers in
#: units of 1e-8 mm; a thousand kilometres leaves ample headroom for the offsets.
COORD_LIMIT = 1e9

_JOINS = {"mitre": JoinType.Miter, "round": JoinType.Round}

if hasattr(CrossSection, "even_odd"):  # manifold3d ≥ 4: a constructor of its own
    _even_odd = CrossSection.even_odd
else:  # manifold3d 3.x: a fill rule given to the constructor
    import manifold3d

    def _even_odd(paths: list[np.ndarray]) -> CrossSection:
        return CrossSection(paths, manifold3d.FillRule.EvenOdd)


def empty() -> CrossSection:
    """The empty region."""
    return CrossSection()


def region(geom: Any) -> CrossSection:
    """Shapely polygons → a region (their union, even-odd: the rings' orientation is ignored).

    Parameters
    ----------
    geom : shapely geometry, or (n,) array of geometries
        Its polygons (anything else is left out), valid; they may touch but not overlap.

    Returns
    -------
    CrossSection

    Raises
    ------
    GeometryError
        A coordinate beyond :data:`COORD_LIMIT` (or not finite).
    """
    return from_paths(ring_paths(geom))


def ring_paths(geom: Any) -> list[np.ndarray]:
    """Every ring of the polygons of *geom* (as :func:`region` takes it) as a closed path,
    (k, 2) float64 without its repeated last vertex, in the ring's own orientation; rings of
    fewer than three vertices left out.

    Raises
    ------
    GeometryError
        A coordinate beyond :data:`COORD_LIMIT` (or not finite).
    """
    parts = shapely.get_parts(np.asarray(geom, dtype=object).reshape(-1))
    while np.isin(shapely.get_type_id(parts), (6, 7)).any():  # collections of collections
        parts = shapely.get_parts(parts)
    parts = parts[(shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)]
    if len(parts) == 0:
        return []
    rings_ = shapely.get_rings(parts)
    xy = shapely.get_coordinates(rings_)
    if len(xy) == 0:
        return []
    if not np.abs(xy).max() < COORD_LIMIT:  # NaN fails too
        raise GeometryError("offset", f"coordinates beyond ±{COORD_LIMIT:.3g} mm")
    n = shapely.get_num_coordinates(rings_)
    ends = np.cumsum(n)
    return [xy[e - k : e - 1] for e, k in zip(ends.tolist(), n.tolist(), strict=True) if k >= 4]


def from_paths(paths: list[np.ndarray]) -> CrossSection:
    """Closed paths ((k, 2) float64 each, not repeating their first vertex) → their region,
    even-odd (orientation ignored); coordinates within :data:`COORD_LIMIT` (unchecked)."""
    return _even_odd(paths) if paths else CrossSection()


def union_paths(paths: list[np.ndarray]) -> CrossSection:
    """Closed paths ((k, 2) float64 each, counter-clockwise) → the union of what they enclose
    (Clipper's positive fill rule: overlapping paths merge, one inside another is absorbed)."""
    return CrossSection(paths, FillRule.Positive) if paths else CrossSection()


def as_region(geom: Any) -> CrossSection:
    """*geom* itself if it is a region already, else :func:`region` of it."""
    return geom if isinstance(geom, CrossSection) else region(geom)


def offset(
    r: CrossSection, delta: float, join: str = "mitre", *, segments: int | None = None
) -> CrossSection:
    """*r* grown by *delta* (mm; negative: shrunk), mitre joins limited at
    :data:`~fabpore.constants.TOOLPATH_MITRE_LIMIT` × delta, or round ones of *segments* a
    turn (default 4 × :data:`~fabpore.constants.TOOLPATH_ARC_SEGMENTS`, GEOS's
    ``quad_segs``; see :func:`arc_segments`)."""
    if r.is_empty():
        return r
    n = 4 * TOOLPATH_ARC_SEGMENTS if segments is None else int(segments)
    return r.offset(float(delta), _JOINS[join], TOOLPATH_MITRE_LIMIT, n)


def arc_segments(radius: float, tol: float) -> int:
    """Segments a full turn for round joins of *radius* whose chords stray at most *tol*
    inside the arc (mm): ⌈π / acos(1 − tol / radius)⌉, 4 × TOOLPATH_ARC_SEGMENTS at least."""
    r = abs(float(radius))
    if r <= tol:
        return 4 * TOOLPATH_ARC_SEGMENTS
    return max(4 * TOOLPATH_ARC_SEGMENTS, math.ceil(math.pi / math.acos(1.0 - tol / r)))


def _signed_areas(paths: list[np.ndarray]) -> np.ndarray:
    """(p,) float64: signed area of each closed path (counter-clockwise positive), mm²."""
    cnt = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    return signed_areas(np.concatenate(paths), cnt)


def polygons(r: CrossSection, *, min_area: float = 0.0) -> tuple[np.ndarray, float]:
    """The polygons of a region as valid shapely Polygons, small ones left out.

    Holes smaller than *min_area* (mm²) are filled; then polygons whose area (holes deducted)
    is below it are dropped, and their area returned. A polygon Clipper returns touching
    itself at a vertex, or with a spike of zero width, is made valid by shapely (its contour
    less its holes, as Clipper means).

    Returns
    -------
    (n,) object
        shapely.Polygon each.
    float
        The area dropped, mm².
    """
    if r.is_empty():
        return np.empty(0, dtype=object), 0.0
    paths: list[np.ndarray] = r.to_polygons()
    cnt = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    xy = np.concatenate(paths)
    a = signed_areas(xy, cnt)
    if (a > 0).all():  # no holes (thin walls and gaps, nearly always): a polygon per path
        small = a < min_area
        lost = float(a[small].sum())
        if small.all():
            return np.empty(0, dtype=object), lost
        if small.any():
            xy, cnt = xy[np.repeat(~small, cnt)], cnt[~small]
        ring = shapely.linearrings(xy, indices=np.repeat(np.arange(len(cnt)), cnt))
        geoms = shapely.polygons(ring)
    else:
        geoms, lost = _nested_polygons(r, min_area)
        if len(geoms) == 0:
            return geoms, lost
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        fixed = shapely.make_valid(geoms[bad], method="structure", keep_collapsed=False)
        fixed = shapely.get_parts(fixed)
        fixed = fixed[(shapely.get_type_id(fixed) == 3) & (shapely.area(fixed) >= min_area)]
        geoms = np.concatenate([geoms[~bad], fixed])
    return geoms, lost


def _nested_polygons(r: CrossSection, min_area: float) -> tuple[np.ndarray, float]:
    """:func:`polygons` of a region with holes, before the validity fix: each hole goes to
    its contour by Clipper's own nesting (``decompose``)."""
    paths, owner = [], []
    for k, part in enumerate(r.decompose()):
        ps = part.to_polygons()
        paths.extend(ps)
        owner.extend([k] * len(ps))
    own = np.asarray(owner)
    a = _signed_areas(paths)
    keep = (a > 0) | (-a >= min_area)  # contours, and the holes that stay
    net = np.bincount(own[keep], weights=a[keep], minlength=int(own.max()) + 1)
    small = net < min_area
    lost = float(net[small].sum())
    keep &= ~small[own]
    idx = np.flatnonzero(keep)
    idx = idx[np.lexsort((a[idx] < 0, own[idx]))]  # by polygon, its contour first
    if len(idx) == 0:
        return np.empty(0, dtype=object), lost
    cnt = [len(paths[i]) for i in idx.tolist()]
    ring = shapely.linearrings(
        np.concatenate([paths[i] for i in idx.tolist()]),
        indices=np.repeat(np.arange(len(idx)), cnt),
    )
    own_s = own[idx]  # sorted: each polygon's rank is a count of changes (np.unique's inverse)
    return shapely.polygons(ring, indices=np.cumsum(np.r_[False, own_s[1:] != own_s[:-1]])), lost


def loops(r: CrossSection, res: float = 0.0) -> list[np.ndarray]:
    """The closed paths of a region, simplified to *res* (mm): (k, 2) float64 each.

    Contours run counter-clockwise, holes clockwise; no repeated closing vertex; paths of
    fewer than 3 vertices left out.
    """
    if r.is_empty():
        return []
    paths = [p for p in r.to_polygons() if len(p) >= 3]
    if res <= 0 or not paths:
        return paths
    # Douglas-Peucker by GEOS, ring by ring: 0.2 ms for a 50k-design loop against 0.5 ms for
    # Clipper 2's simplify, which rebuilds (unions) the region; the same vertices within 0.1 %.
    cnt = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    ring = shapely.linearrings(np.concatenate(paths), indices=np.repeat(np.arange(len(paths)), cnt))
    xy, which = shapely.get_coordinates(
        shapely.simplify(ring, res, preserve_topology=False), return_index=True
    )
    n = np.bincount(which, minlength=len(paths))  # closed: the first vertex repeated last
    ends = np.cumsum(n).tolist()
    return [xy[e - k : e - 1] for e, k in zip(ends, n.tolist(), strict=True) if k >= 4]


def rings(r: CrossSection, res: float = 0.0) -> list[tuple[np.ndarray, bool]]:
    """:func:`loops`, each with whether it is a hole: ``(xy (k, 2), is_hole)``."""
    paths = loops(r, res)
    if not paths:
        return []
    a = _signed_areas(paths)
    return [(p, bool(h)) for p, h in zip(paths, (a < 0).tolist(), strict=True)]


def opening(r: CrossSection, radius: float, join: str = "mitre") -> CrossSection:
    """*r* shrunk by *radius* and grown back (:func:`offset`): what is narrower than twice
    *radius* goes."""
    return offset(offset(r, -radius, join), radius, join)


def elephant_foot(r: CrossSection, x: float, w: float) -> CrossSection:
    """The first layer's elephant-foot compensation: *r* shrunk by *x* where it is wide.

    The first layer is squashed onto the bed and spreads; printing its outlines *x* further in
    keeps the part's foot to size and a porous part's bottom pores open (their holes grow by
    *x*). Features narrower than ``2x + w`` (*w* the line width) are kept as they are, so no
    wall comes out narrower than a line or vanishes: what the opening at ``x + w/2`` takes off
    is put back, grown by *x* within *r* (round joins: mitred, the strips it then adds along
    the edge end in wedges whose loops stray past the section), where it joins the shrunk rest.

    Parameters
    ----------
    r : CrossSection
    x : float
        The compensation, mm (≤ 0: *r* itself).
    w : float
        The line width, mm.
    """
    if x <= 0 or r.is_empty():
        return r
    core = offset(r, -x)
    thin = r - opening(r, x + w / 2)
    if thin.is_empty():
        return core
    out = core + (offset(thin, x, "round") ^ r)
    # The round patches meet the shrunk edge at a slant: slivers of r between them close into
    # holes that r does not have. What the compensation takes off touches r's edge; those do not.
    cut, _ = polygons(r - out)
    if len(cut) == 0:
        return out
    edge = shapely.boundary(shapely.union_all(polygons(r)[0]))
    shut = cut[shapely.distance(cut, edge) > 1e-6]
    return out + region(shut) if len(shut) else out
