"""Slices: the exact cross-section of a :class:`~fabpore.solid.Solid` at each printer layer.

The solid is a set of tetrahedra; its section by a horizontal plane is the union of the
triangles and quadrilaterals each spanning tetrahedron leaves in the plane. Two ways to get it:

* **faces** (default, fast): cut only the solid's *boundary* triangles (the faces owned by one
  kept tetrahedron, some 20× fewer than the tetrahedra), for every layer at once with numpy,
  and chain the segments into rings. Each segment runs with the solid on its left, so contours
  come out counter-clockwise and holes clockwise. Where a boundary edge is shared by more than
  two boundary faces (a non-manifold edge: two solid wedges meeting along a line), the segment
  ends are keyed by the *wedge* of tetrahedra around the edge instead of by the edge, so each
  ring turns into its own wedge; a ring that still visits one point twice is split there.
  Holes are given to the smallest enclosing contour. Any layer that fails a check (unpaired
  segment, hole without contour, invalid polygon) is redone by the tet method.
* **tets** (reference): cut every spanning tetrahedron and merge the pieces with
  :func:`shapely.coverage_union_all` (they tile the section exactly).

In both, a section vertex is computed on its canonical edge (lower point id first), so pieces
sharing an edge share the vertex bit for bit, and a plane that hits a vertex height is nudged up
by :data:`~fabpore.constants.SLICE_NUDGE_RTOL` × the solid's extent. Results are valid
Polygons/MultiPolygons with holes, also where the boundary mesh is non-manifold.
"""

from __future__ import annotations

import contextlib
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from fabpore.constants import (
    LAST_LAYER_MIN_FRACTION,
    SLICE_AREA_RTOL,
    SLICE_CLOSE_RTOL,
    SLICE_NUDGE_RTOL,
    SLICE_REGION_RTOL,
    SLICE_SUBCOMPLEX_FRACTION,
)
from fabpore.errors import GeometryError, InputError
from fabpore.graph import components
from fabpore.shoelace import signed_areas
from fabpore.solid import Solid, orient_by, signed_det, used_vertices

__all__ = ["layer_levels", "nudge_levels", "slice_regions", "slice_solid"]

# Outward faces of a positively oriented tetrahedron (v0, v1, v2, v3), face i opposite vertex i.
_TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)
# The six edges of a tetrahedron, by local vertex index.
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)


# --------------------------------------------------------------------------- layer heights


def layer_levels(
    z_min: float,
    z_max: float,
    *,
    layer_height: float,
    first_layer_height: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Printer layers for a part that sits on ``z_min`` and reaches ``z_max``.

    Layer 0 is ``first_layer_height`` thick, the others ``layer_height``. The part's height is
    kept exactly: the last layer's top is ``z_max``. A remainder of at least
    :data:`~fabpore.constants.LAST_LAYER_MIN_FRACTION` × ``layer_height`` becomes its own,
    thinner, last layer; a smaller remainder is added to the last layer (which is then at most
    1.5 × ``layer_height`` thick). A part lower than the first layer is one layer of its own
    height.

    Parameters
    ----------
    z_min, z_max : float
        Bottom and top of the part (mm), in any frame (usually the bed's: ``z_min = 0``).
    layer_height : float
        Nominal layer thickness (mm), > 0.
    first_layer_height : float, optional
        Thickness of layer 0 (mm), > 0; defaults to ``layer_height``.

    Returns
    -------
    tops : (L,) float64
        Top of each layer (the nozzle height), ascending, in the frame of ``z_min``.
    mids : (L,) float64
        Mid-height of each layer: where the solid is sliced for it. Layer thickness is
        ``np.diff(tops, prepend=z_min)``. L = 0 when ``z_max <= z_min``.
    """
    h = float(layer_height)
    h1 = h if first_layer_height is None else float(first_layer_height)
    if not (np.isfinite(h) and h > 0 and np.isfinite(h1) and h1 > 0):
        raise InputError("layer_height", f"layer heights must be > 0, got {h!r} and {h1!r}")
    z0, z1 = float(z_min), float(z_max)
    if not (np.isfinite(z0) and np.isfinite(z1)):
        raise InputError("layer_levels", f"z range must be finite, got {z0!r}..{z1!r}")
    total = z1 - z0
    empty = np.zeros(0, dtype=np.float64)
    if total <= 0:
        return empty, empty.copy()
    tol = 1e-9 * max(1.0, abs(z0), abs(z1))
    if total <= h1 + tol:
        tops = np.array([z1])
    else:
        rest = total - h1
        n_full = int(np.floor(rest / h + 1e-9))
        rem = rest - n_full * h
        tops = z0 + h1 + h * np.arange(n_full + 1, dtype=np.float64)
        if rem > tol:
            if rem >= LAST_LAYER_MIN_FRACTION * h or n_full == 0:
                tops = np.append(tops, z1)
            else:
                tops[-1] = z1
        else:
            tops[-1] = z1
    bottoms = np.concatenate([[z0], tops[:-1]])
    mids = 0.5 * (bottoms + tops)
    return tops, mids


def nudge_levels(z: np.ndarray, vertex_z: np.ndarray, eps: float) -> np.ndarray:
    """Move slicing heights that lie within ``eps`` of a vertex height up, off it.

    Parameters
    ----------
    z : (L,) float64
        Slicing heights.
    vertex_z : (n,) float64
        Heights of the solid's vertices.
    eps : float
        Minimal distance to keep from any vertex height (mm).

    Returns
    -------
    (L,) float64
        The heights, each at least ``eps`` from every vertex height.
    """
    z = np.array(z, dtype=np.float64, copy=True)
    vz = np.sort(np.asarray(vertex_z, dtype=np.float64).ravel())  # repeats do no harm
    if len(vz) == 0 or len(z) == 0:
        return z
    for _ in range(64):
        i = np.clip(np.searchsorted(vz, z), 1, len(vz)) - 1
        j = np.minimum(i + 1, len(vz) - 1)
        d = np.minimum(np.abs(z - vz[i]), np.abs(z - vz[j]))
        hit = d < eps
        if not hit.any():
            break
        z[hit] += eps
    return z


# --------------------------------------------------------------------------- public entry


def slice_solid(
    solid: Solid,
    z_mids: Sequence[float] | np.ndarray,
    *,
    method: str = "faces",
    check: bool = True,
) -> list[Any]:
    """The exact cross-section of ``solid`` at each height.

    Parameters
    ----------
    solid : Solid
        The solid (points (N, 3), tets (M, 4)), in the frame of ``z_mids``.
    z_mids : (L,) float
        Slicing heights (mm), usually the ``mids`` of :func:`layer_levels`; any order.
    method : {"faces", "tets"}
        ``"faces"``: cut the boundary triangles and chain segments (fast); layers that fail a
        check are redone by ``"tets"``: cut every tetrahedron and merge with
        :func:`shapely.coverage_union_all` (the reference).
    check : bool
        Run :func:`shapely.is_valid` on the faces method's layers (and redo invalid ones).

    Returns
    -------
    list of shapely.Polygon or shapely.MultiPolygon, length L
        Valid, contours counter-clockwise and holes clockwise (faces method); an empty
        Polygon where the plane misses the solid.
    """
    return _slice(solid, z_mids, method, check, None)


def slice_regions(
    solid: Solid, z_mids: Sequence[float] | np.ndarray
) -> tuple[list[Any], list[Any]]:
    """:func:`slice_solid`'s sections for planning, with each layer's Clipper region.

    The faces method's layers are checked by Clipper instead of GEOS (see
    :func:`_region_check`): a layer passes when its rings, as an even-odd region, have their
    signed area. That is what the planning needs (it offsets the regions); such a section may
    still fail :func:`shapely.is_valid` (a ring touching itself at a vertex, say).

    Returns
    -------
    sections : list of shapely geometry, length L
    regions : list of manifold3d.CrossSection or None, length L
        None where the plane misses the solid or the layer was redone by the tets method (its
        region is then made from the section when needed).
    """
    regions: list[Any] = [None] * len(np.asarray(z_mids).reshape(-1))
    return _slice(solid, z_mids, "faces", True, regions), regions


def _slice(
    solid: Solid,
    z_mids: Sequence[float] | np.ndarray,
    method: str,
    check: bool,
    regions: list | None,
) -> list[Any]:
    """:func:`slice_solid`; with *regions*, :func:`slice_regions`'s (filling *regions*)."""
    z = np.asarray(z_mids, dtype=np.float64).reshape(-1)
    if method not in ("faces", "tets"):
        raise InputError("slice_solid", f"method must be 'faces' or 'tets', got {method!r}")
    if len(z) == 0:
        return []
    if not np.all(np.isfinite(z)):
        raise InputError("slice_solid", "slicing heights must be finite")
    prep = _prepared(solid)
    points, tets = prep.points, prep.tets
    if len(tets) == 0:
        return [shapely.Polygon() for _ in z]
    zs = nudge_levels(z, prep.used_z, SLICE_NUDGE_RTOL * prep.extent)
    area_eps = SLICE_AREA_RTOL * prep.extent * prep.extent
    if method == "tets":
        return _slice_tets(points, tets, zs, area_eps, SLICE_CLOSE_RTOL * prep.extent)
    out, bad = _slice_faces(points, zs, area_eps, check, _structure(prep, zs), regions)
    if bad:
        idx = np.array(sorted(bad))
        redo = _slice_tets(points, tets, zs[idx], area_eps, SLICE_CLOSE_RTOL * prep.extent)
        for i, g in zip(idx, redo, strict=True):
            out[int(i)] = g
    return out


# --------------------------------------------------------------------------- helpers


@dataclass
class _Prepared:
    """What slicing a solid needs whatever the heights (kept with the solid: see _prepared)."""

    points: np.ndarray  # (N, 3) float64
    tets: np.ndarray  # (M', 4) int64, positively oriented, no zero volume
    used_z: np.ndarray  # (U,) float64: z of the points the tetrahedra use
    extent: float  # largest side of their bounding box (1 if 0)
    tet_zmin: np.ndarray  # (M',) float64: lowest z of each tetrahedron
    tet_zmax: np.ndarray  # (M',) float64: highest
    structure: Any = None  # _boundary_structure's of all the tetrahedra, once computed
    has_structure: bool = False


#: Per solid, its :class:`_Prepared` (a solid is immutable; entries go with their solid).
_PREPARED: weakref.WeakKeyDictionary[Any, _Prepared] = weakref.WeakKeyDictionary()


def _prepared(solid: Solid) -> _Prepared:
    """The height-independent part of slicing *solid*, computed once per solid and process.

    A G-code job slices its solid in many calls (chunks of layers, tasks of the planning
    workers): orienting the tetrahedra, which each call would otherwise repeat.
    """
    try:
        prep = _PREPARED.get(solid)
    except TypeError:  # not weak-referenceable: not kept
        prep = None
    if prep is None:
        points = np.asarray(solid.points, dtype=np.float64)
        tets = _oriented_tets(points, np.asarray(solid.tets, dtype=np.int64))
        used = points[used_vertices(len(points), tets)]
        extent = float(np.max(used.max(axis=0) - used.min(axis=0))) if len(used) else 1.0
        tzmin, tzmax = _tet_z_range(points[:, 2], tets)
        prep = _Prepared(
            points, tets, used[:, 2].copy(), extent if extent > 0 else 1.0, tzmin, tzmax
        )
        with contextlib.suppress(TypeError):
            _PREPARED[solid] = prep
    return prep


def _structure(prep: _Prepared, zs: np.ndarray) -> tuple[Any, ...] | None:
    """The boundary structure (:func:`_boundary_structure`) that slicing at *zs* needs.

    When the heights span most of the solid, that of the whole solid, computed once and kept;
    otherwise that of the tetrahedra reaching into ``[min zs, max zs]`` alone (a planning
    task's layers: finding the faces and edges of the whole 50k-point solid takes about 0.5 s,
    which every worker would repeat). The sub-complex's boundary has the solid's boundary
    faces in that range and faces shared with the tetrahedra left out; those lie wholly above
    or below every plane, and slicing cuts only faces that span a plane strictly.
    """
    sel = (prep.tet_zmax >= zs.min()) & (prep.tet_zmin <= zs.max())
    if sel.mean() < SLICE_SUBCOMPLEX_FRACTION:
        return _boundary_structure(prep.points, np.compress(sel, prep.tets, axis=0))
    if not prep.has_structure:
        prep.structure = _boundary_structure(prep.points, prep.tets)
        prep.has_structure = True
    return prep.structure


def _oriented_tets(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(M', 4) tets made positively oriented; zero-volume ones dropped."""
    if tets.ndim != 2 or (len(tets) and tets.shape[1] != 4):
        raise GeometryError("solid.tets", f"expected shape (M, 4), got {tets.shape}")
    if len(tets) == 0:
        return tets.reshape(0, 4)
    if tets.min() < 0 or tets.max() >= len(points):
        raise GeometryError("solid.tets", "tetrahedron index out of range")
    det = signed_det(points, tets)
    live = det != 0
    if not live.all():
        tets, det = tets[live], det[live]
    if not (det < 0).any():  # a hull's tetrahedra come oriented
        return tets
    return orient_by(tets, det)


def _tet_z_range(z: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M,) lowest and (M,) highest z of each tetrahedron (M, 4), *z* (N,) the points' heights.

    Column by column: ``min(axis=1)`` over rows of four costs ≈ 4 × more.
    """
    if len(tets) == 0:
        return np.zeros(0), np.zeros(0)
    c = [z[tets[:, k]] for k in range(4)]
    lo01, lo23 = np.minimum(c[0], c[1]), np.minimum(c[2], c[3])
    hi01, hi23 = np.maximum(c[0], c[1]), np.maximum(c[2], c[3])
    return np.minimum(lo01, lo23), np.maximum(hi01, hi23)


def _edge_points(
    points: np.ndarray, a: np.ndarray, b: np.ndarray, zs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Crossing of edges (a, b) with planes zs, computed on the canonical edge.

    Parameters
    ----------
    a, b : (S,) int64
        Edge end point ids, any order.
    zs : (S,) float64
        Plane height per edge.

    Returns
    -------
    x, y : (S,) float64
        Bit-identical for the same edge and plane whatever the order of a and b.
    """
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    plo, phi = points[lo], points[hi]
    t = (zs - plo[:, 2]) / (phi[:, 2] - plo[:, 2])
    x = plo[:, 0] + t * (phi[:, 0] - plo[:, 0])
    y = plo[:, 1] + t * (phi[:, 1] - plo[:, 1])
    return x, y


def _expand(zmin: np.ndarray, zmax: np.ndarray, zs_sorted: np.ndarray) -> tuple:
    """(item, layer) pairs for items spanning each sorted plane strictly.

    Returns
    -------
    item : (S,) int64
    layer : (S,) int64
        Index into ``zs_sorted``.
    """
    lo = np.searchsorted(zs_sorted, zmin, side="right")
    hi = np.searchsorted(zs_sorted, zmax, side="left")
    cnt = np.maximum(hi - lo, 0)
    item = np.repeat(np.arange(len(zmin), dtype=np.int64), cnt)
    start = np.cumsum(cnt) - cnt
    layer = lo[item] + (np.arange(len(item), dtype=np.int64) - start[item])
    return item, layer


def _empty() -> Any:
    return shapely.Polygon()


def _as_single(g: Any) -> Any:
    """A MultiPolygon of one part as its Polygon."""
    if isinstance(g, shapely.MultiPolygon) and len(g.geoms) == 1:
        return g.geoms[0]
    if g.is_empty:
        return _empty()
    return g


# --------------------------------------------------------------------------- tet method


def _slice_tets(
    points: np.ndarray, tets: np.ndarray, zs: np.ndarray, area_eps: float, close: float = 0.0
) -> list:
    """Reference: section every spanning tet, merge per layer with coverage_union_all.

    Pieces below ``area_eps`` (mm²) are dropped; ``close`` (mm) is the closing that seals the
    slits of a layer whose pieces do not tile (see :func:`_merge_pieces`).
    """
    L = len(zs)
    order = np.argsort(zs, kind="stable")
    zsort = zs[order]
    tz = points[tets, 2]
    item, lay = _expand(tz.min(axis=1), tz.max(axis=1), zsort)
    out: list = [_empty() for _ in range(L)]
    if len(item) == 0:
        return out
    T = tets[item]
    zz = zsort[lay]
    above = points[T, 2] > zz[:, None]
    na = above.sum(axis=1)
    # Sort each row: lone vertex first for triangles; below pair then above pair for quads.
    key = np.where(na[:, None] == 1, ~above, above).astype(np.int8)
    perm = np.argsort(key, axis=1, kind="stable")
    V = np.take_along_axis(T, perm, axis=1)
    tri = na != 2
    # Triangles: lone V0 with V1, V2, V3. Quads: below V0, V1; above V2, V3.
    ea = np.where(tri[:, None], V[:, [0, 0, 0, 0]], V[:, [0, 0, 1, 1]])
    eb = np.where(tri[:, None], V[:, [1, 2, 3, 3]], V[:, [2, 3, 3, 2]])
    x, y = _edge_points(points, ea.ravel(), eb.ravel(), np.repeat(zz, 4))
    xy = np.stack([x, y], axis=1).reshape(-1, 4, 2)
    nv = np.where(tri, 3, 4)
    # Signed area (the triangle's 4th vertex repeats its 3rd: a zero-length edge).
    sa = 0.5 * np.sum(
        xy[:, :, 0] * np.roll(xy[:, :, 1], -1, axis=1)
        - np.roll(xy[:, :, 0], -1, axis=1) * xy[:, :, 1],
        axis=1,
    )
    keep = np.abs(sa) > area_eps
    xy = np.where((sa < 0)[:, None, None], xy[:, ::-1], xy)
    idx = np.nonzero(keep)[0]
    if len(idx) == 0:
        return out
    mask = np.arange(4)[None, :] < nv[idx, None]
    # Reversed triangles have the repeated vertex first: keep the last three then.
    rev = (sa[idx] < 0) & tri[idx]
    mask = np.where(rev[:, None], np.arange(4)[None, :] >= 1, mask)
    coords = xy[idx][mask]
    ring_id = np.repeat(np.arange(len(idx)), mask.sum(axis=1))
    pieces = shapely.polygons(shapely.linearrings(coords, indices=ring_id))
    layer_of = lay[idx]
    srt = np.argsort(layer_of, kind="stable")
    bounds = np.searchsorted(layer_of[srt], np.arange(L + 1))
    for k in range(L):
        sel = srt[bounds[k] : bounds[k + 1]]
        if len(sel):
            g = _merge_pieces(pieces[sel], close)
            out[int(order[k])] = (
                shapely.orient_polygons(_as_single(g)) if not g.is_empty else _empty()
            )
    return out


def _merge_pieces(pieces: np.ndarray, close: float) -> Any:
    """One layer's tet sections merged: a coverage union, or an overlay where they do not tile.

    The pieces tile the section, sharing edges vertex for vertex, except where rounding puts
    a shared vertex a hair off its neighbours' common edge. That happens on degenerate clouds,
    e.g. a deterministic polygon cloud (the same points in every layer, many of them on one
    straight edge): :func:`shapely.coverage_union_all` then refuses the pieces ("incorrectly
    noded"). GEOS's overlay union takes them, but leaves the section cut into parts along
    zero-width slits; a closing by ``close`` (a nanometre-scale distance) seals those. Only
    such layers pay for the overlay.

    Parameters
    ----------
    pieces : (p,) shapely.Polygon
    close : float
        mm.

    Returns
    -------
    shapely geometry
        Valid.
    """
    try:
        return shapely.coverage_union_all(pieces)
    except shapely.errors.GEOSException:
        g = shapely.union_all(pieces)
        if close > 0:
            g = g.buffer(close, join_style="mitre").buffer(-close, join_style="mitre")
        return g if g.is_valid else shapely.make_valid(g)


# --------------------------------------------------------------------------- faces method


def _boundary_structure(points: np.ndarray, tets: np.ndarray) -> tuple[Any, ...] | None:
    """The boundary triangles of a solid and the nodes their edges chain through.

    Independent of the slicing heights: :func:`slice_solid` keeps it with the solid.

    Parameters
    ----------
    points : (N, 3) float64
    tets : (M, 4) int64
        Positively oriented.

    Returns
    -------
    tuple or None
        ``(F, eid, n_edges, node, n_nodes)``: (nf, 3) outward boundary triangles, (nf, 3) the
        id of each of their edges (``F[:, j]`` → ``F[:, j + 1]``), the number of edges, (nf, 3)
        the node each edge chains through (the edge itself, or one wedge of a non-manifold
        edge), the number of nodes. None when the faces method cannot run (too many points for
        the face keys, a face of three tetrahedra, an edge on an odd number of faces).
    """
    N = len(points)
    if N >= 2**20:  # face keys a·N² + b·N + c must fit in int64
        return None
    if len(tets) == 0:  # no boundary (heights no tetrahedron reaches)
        e = np.zeros((0, 3), dtype=np.int64)
        return e, e, 0, e, 0
    faces = tets[:, _TET_FACES].reshape(-1, 3)  # (4M, 3), outward
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    fkey = (lo * N + (a + b + c - lo - hi)) * N + hi  # sorted vertices (3 × faster than np.sort)
    forder = np.argsort(fkey, kind="stable")
    ks = fkey[forder]
    neq = ks[1:] != ks[:-1]
    first = np.r_[True, neq]
    last = np.r_[neq, True]
    single = first & last
    if np.any(~first[1:] & ~last[1:]):  # a face shared by three tets: not a complex
        return None
    bidx = forder[single]  # boundary face ids in [0, 4M)
    F = np.take(faces, bidx, axis=0)  # (nf, 3) outward triangles (take: ≈ 5 × a row index)
    ftet = bidx // 4
    nf = len(F)
    if nf == 0:
        e = np.zeros((0, 3), dtype=np.int64)
        return F, e, 0, e, 0

    # Boundary edges, local edge j = (F[:, j], F[:, j+1]).
    ea = F
    eb = np.roll(F, -1, axis=1)
    ekey = np.minimum(ea, eb) * N + np.maximum(ea, eb)  # (nf, 3)
    uek, einv, ecnt = np.unique(ekey.ravel(), return_inverse=True, return_counts=True)
    eid = einv.reshape(nf, 3)
    n_edges = len(uek)
    node = eid.copy()
    n_nodes = n_edges
    if np.any(ecnt % 2):
        return None
    nm = ecnt > 2
    if nm.any():
        node, n_nodes = _wedge_nodes(tets, fkey, forder, first, last, bidx, ftet, ekey, uek, nm, N)
        node = np.where(nm[eid], node, eid)
    return F, eid, n_edges, node, n_nodes


def _slice_faces(
    points: np.ndarray,
    zs: np.ndarray,
    area_eps: float,
    check: bool,
    structure: tuple[Any, ...] | None,
    regions: list | None = None,
) -> tuple[list, set[int]]:
    """Boundary-face slicing. Returns (sections, set of layer indices to redo).

    *structure* is :func:`_boundary_structure`'s (None: every layer is to be redone). With
    *regions* (a list of L None), each layer's Clipper region is put there, and *check* is
    :func:`_region_check`'s instead of :func:`shapely.is_valid`.
    """
    L = len(zs)
    out: list = [_empty() for _ in range(L)]
    if structure is None:
        return out, set(range(L))
    F, eid, n_edges, node, n_nodes = structure
    if len(F) == 0:
        return out, set()

    # Segments of every (face, layer) pair.
    order = np.argsort(zs, kind="stable")
    zsort = zs[order]
    # Corner by corner (columns): numpy's reductions over rows of three and its row indexing
    # of (S, 3) arrays cost several times the same work on columns.
    pz = points[:, 2]
    f0, f1, f2 = F[:, 0], F[:, 1], F[:, 2]
    z0, z1, z2 = pz[f0], pz[f1], pz[f2]
    item, lay = _expand(
        np.minimum(np.minimum(z0, z1), z2), np.maximum(np.maximum(z0, z1), z2), zsort
    )
    S = len(item)
    if S == 0:
        return out, set()
    zz = zsort[lay]
    a0, a1, a2 = z0[item] > zz, z1[item] > zz, z2[item] > zz  # corners above the plane
    up = (a0.astype(np.int8) + a1 + a2) == 1
    # the lone corner: the one above (up) or the one below, the first such (as argmax/argmin)
    lone = np.where(up, np.where(a0, 0, np.where(a1, 1, 2)), np.where(~a0, 0, np.where(~a1, 1, 2)))
    prev = (lone + 2) % 3
    s_loc = np.where(up, lone, prev)
    e_loc = np.where(up, prev, lone)
    c0, c1, c2 = f0[item], f1[item], f2[item]
    s_a = np.where(s_loc == 0, c0, np.where(s_loc == 1, c1, c2))
    s_next = (s_loc + 1) % 3
    s_b = np.where(s_next == 0, c0, np.where(s_next == 1, c1, c2))
    x, y = _edge_points(points, s_a, s_b, zz)
    node_flat = node.reshape(-1)  # (nf·3,): entry (f, j) at 3f + j
    skey = lay * n_nodes + node_flat[3 * item + s_loc]
    tkey = lay * n_nodes + node_flat[3 * item + e_loc]

    bad_sorted: set[int] = set()
    so = np.argsort(skey, kind="stable")
    sk = skey[so]
    dup = np.nonzero(sk[1:] == sk[:-1])[0]
    pos = np.minimum(np.searchsorted(sk, tkey), S - 1)
    ok = sk[pos] == tkey
    if len(dup):
        bad_sorted.update(np.unique(lay[so[dup]]).tolist())
    if not ok.all():
        bad_sorted.update(np.unique(lay[~ok]).tolist())
    nxt = so[pos]
    if bad_sorted:
        badl = np.zeros(L, dtype=bool)
        badl[list(bad_sorted)] = True
        keep_seg = ~badl[lay] & ~badl[lay[nxt]]
        # Segments of bad layers become loops of one, dropped below.
        nxt = np.where(keep_seg, nxt, np.arange(S))
    else:
        keep_seg = np.ones(S, dtype=bool)
    bad = {int(order[k]) for k in bad_sorted}

    # Rings: cycles of the successor permutation.
    n_rings, label = components(S, np.arange(S), nxt)
    area = 0.5 * np.bincount(label, weights=x * y[nxt] - x[nxt] * y, minlength=n_rings)
    rlen = np.bincount(label, minlength=n_rings)
    rlayer = np.zeros(n_rings, dtype=np.int64)
    rlayer[label] = lay
    rgood = np.zeros(n_rings, dtype=bool)
    rgood[label] = keep_seg
    rgood &= (rlen >= 3) & (np.abs(area) > area_eps)
    rank = _ring_rank(nxt, label, n_rings)
    seq = np.lexsort((rank, label))
    seq = seq[rgood[label[seq]]]
    if len(seq) == 0:
        return out, bad
    # Rings that pass twice through one point (both wedges of a non-manifold edge).
    pkey = lay * n_edges + eid.reshape(-1)[3 * item + s_loc]
    srt = np.lexsort((pkey, label))
    rep = srt[1:][(label[srt[1:]] == label[srt[:-1]]) & (pkey[srt[1:]] == pkey[srt[:-1]])]
    split_set = set(label[rep].tolist())

    lab_seq = label[seq]
    cut = np.nonzero(np.r_[True, lab_seq[1:] != lab_seq[:-1], True])[0]
    rids = lab_seq[cut[:-1]]
    xy = np.stack([x[seq], y[seq]], axis=1)
    if split_set:
        keys_seq = pkey[seq]
        parts: list[np.ndarray] = []
        p_layer: list[int] = []
        for a, b, r in zip(cut[:-1], cut[1:], rids.tolist(), strict=True):
            if r in split_set:
                split = _split_walk(xy[a:b], keys_seq[a:b])
                parts.extend(split)
                p_layer.extend([int(rlayer[r])] * len(split))
            else:
                parts.append(xy[a:b])
                p_layer.append(int(rlayer[r]))
        lens = np.array([len(c) for c in parts], dtype=np.int64)
        coords = np.concatenate(parts) if parts else np.zeros((0, 2))
        ra = signed_areas(coords, lens)
        rl = np.array(p_layer, dtype=np.int64)
        keep = (np.abs(ra) > area_eps) & (lens >= 3)
        if not keep.any():
            return out, bad
        if not keep.all():
            coords = coords[np.repeat(keep, lens)]
        ra, rl, lens = ra[keep], rl[keep], lens[keep]
        ring_index = np.repeat(np.arange(len(lens)), lens)
    else:
        coords = xy
        lens = np.diff(cut)
        ring_index = np.repeat(np.arange(len(rids)), lens)
        ra, rl = area[rids], rlayer[rids]
    rings = shapely.linearrings(coords, indices=ring_index)
    _assemble(rings, rl, ra, order, out, bad)
    if regions is not None:
        _region_check(coords, lens, ra, rl, order, bad, regions, check)
    elif check:
        idx = [k for k in range(L) if k not in bad and not out[k].is_empty]
        if idx:
            valid = shapely.is_valid(np.array([out[k] for k in idx], dtype=object))
            bad.update(k for k, v in zip(idx, valid, strict=True) if not v)
    return out, bad


def _region_check(
    coords: np.ndarray,
    lens: np.ndarray,
    ra: np.ndarray,
    rl: np.ndarray,
    order: np.ndarray,
    bad: set[int],
    regions: list,
    check: bool,
) -> None:
    """Each layer's rings as a Clipper region (:mod:`fabpore.offset`, even-odd), into *regions*.

    The check (with *check*): a layer whose region's area is not its rings' signed area (a
    hole outside its contour, rings that cross) goes to *bad*. It stands in for
    :func:`shapely.is_valid` where the sections are planned: the planning offsets the regions,
    and builds its own shapely polygons from what Clipper returns. At 50k it costs about 0.4 ms
    a layer (the region is built anyway) against 0.45 ms for GEOS's check and 0.7 ms for the
    conversion of a checked layer.

    Parameters
    ----------
    coords : (n, 2) float64
        The kept rings' vertices, ring after ring (not closed).
    lens : (r,) int64
        Vertices of each ring.
    ra, rl : (r,) float64, (r,) int64
        Each ring's signed area and layer (index into the sorted planes).
    order : (L,) int64
        The original index of each sorted plane.
    """
    from fabpore import offset

    if len(coords) and not np.abs(coords).max() < offset.COORD_LIMIT:
        bad.update(int(k) for k in order.tolist())
        return
    cum = np.cumsum(lens)
    ends, starts = cum.tolist(), (cum - lens).tolist()
    by = np.argsort(rl, kind="stable")
    cuts = np.searchsorted(rl[by], np.arange(len(order) + 1)).tolist()
    mag = np.bincount(rl, weights=np.abs(ra), minlength=len(order))
    net = np.bincount(rl, weights=ra, minlength=len(order))
    for k, orig in enumerate(order.tolist()):
        sel = by[cuts[k] : cuts[k + 1]].tolist()
        if orig in bad or not sel:
            continue
        reg = offset.from_paths([coords[starts[i] : ends[i]] for i in sel])
        if check and abs(reg.area() - net[k]) > SLICE_REGION_RTOL * max(mag[k], 1.0):
            bad.add(orig)
        else:
            regions[orig] = reg


def _ring_rank(nxt: np.ndarray, label: np.ndarray, n_rings: int) -> np.ndarray:
    """Position of each segment along its ring, from the ring's lowest segment id.

    Pointer jumping (list ranking): O(S log S) with numpy, no Python loop per segment.
    """
    S = len(nxt)
    root = np.full(n_rings, S, dtype=np.int64)
    np.minimum.at(root, label, np.arange(S))
    term = nxt == root[label]
    succ = np.where(term, -1, nxt)
    d = np.where(term, 0, 1).astype(np.int64)
    act = np.nonzero(succ >= 0)[0]
    while len(act):
        s = succ[act]
        d[act] += d[s]
        succ[act] = succ[s]
        act = act[succ[act] >= 0]
    # d = steps to the ring's last segment; rank = length - 1 - d.
    return -d


def _split_walk(xy: np.ndarray, keys: np.ndarray) -> list[np.ndarray]:
    """Split a closed walk that passes a point twice into simple closed loops.

    Walking the points in order onto a stack, a point whose key is already on the stack closes
    a loop: the stack from that key's point to the top comes off as one loop (the point stays,
    the repeat is not pushed); what is left at the end is the last loop. Only the points of
    repeated keys change the stack other than by a push, so the walk visits those alone and
    the stack is a list of index ranges.

    Parameters
    ----------
    xy : (n, 2) float64
    keys : (n,) int64
        The point each vertex is (equal keys: the same point).

    Returns
    -------
    list of (k, 2) float64
        The loops of 3 or more points, in the order they close.
    """
    n = len(keys)
    o = np.argsort(keys, kind="stable")
    ks = keys[o]
    same = ks[1:] == ks[:-1]
    rep = np.zeros(n, dtype=bool)
    rep[o[1:][same]] = True
    rep[o[:-1][same]] = True
    events = np.flatnonzero(rep).tolist()
    keyl = keys[events].tolist()
    runs: list[list[int]] = []  # the stack: ranges [a, b) of point indices, increasing
    where: dict[int, int] = {}  # key → index of its point on the stack
    loops: list[np.ndarray] = []
    top = 0  # points top … below the next event are pushed when it comes
    for q, k in zip(events, keyl, strict=True):
        if top < q:
            runs.append([top, q])
        p = where.get(k)
        if p is None:
            where[k] = q
            top = q
            continue
        # pop everything from p to the top: one loop; p itself stays on the stack
        taken: list[np.ndarray] = []
        while runs and runs[-1][1] > p:
            a, b = runs.pop()
            if a <= p:
                taken.append(xy[p:b])
                if a < p:
                    runs.append([a, p])
                break
            taken.append(xy[a:b])
        loops.append(np.concatenate(taken[::-1]))
        runs.append([p, p + 1])
        for kk in [kk for kk, i in where.items() if i > p]:
            del where[kk]
        top = q + 1
    if top < n:
        runs.append([top, n])
    if runs:
        loops.append(np.concatenate([xy[a:b] for a, b in runs]))
    return [lp for lp in loops if len(lp) >= 3]


def _wedge_nodes(
    tets: np.ndarray,
    fkey: np.ndarray,
    forder: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    bidx: np.ndarray,
    ftet: np.ndarray,
    ekey: np.ndarray,
    uek: np.ndarray,
    nm: np.ndarray,
    N: int,
) -> tuple[np.ndarray, int]:
    """Node ids of (boundary face, local edge) at non-manifold edges: the wedge of tets.

    Around a non-manifold edge the kept tets form several wedges, each a fan of tets joined by
    interior faces through the edge and bounded by two boundary faces. A segment end on such an
    edge is keyed by its wedge, so rings pair the two boundary faces of one wedge.

    Returns
    -------
    node : (nf, 3) int64
        Node id for entries on non-manifold edges (≥ number of boundary edges); others are
        meaningless and replaced by the caller.
    n_nodes : int
    """
    n_edges = len(uek)
    nm_keys = uek[nm]
    # Only tetrahedra with both ends of a non-manifold edge can hold one: their rows alone.
    ends = np.zeros(N, dtype=bool)
    ends[nm_keys // N] = True
    ends[nm_keys % N] = True
    cand = np.nonzero(ends[tets].sum(axis=1) >= 2)[0]
    row = np.full(len(tets), -1, dtype=np.int64)  # tet → its row of tk (−1: no candidate)
    row[cand] = np.arange(len(cand))
    tc = tets[cand]
    tk = np.minimum(tc[:, _TET_EDGES[:, 0]], tc[:, _TET_EDGES[:, 1]]) * N + np.maximum(
        tc[:, _TET_EDGES[:, 0]], tc[:, _TET_EDGES[:, 1]]
    )  # (C, 6)
    pos = np.minimum(np.searchsorted(nm_keys, tk), len(nm_keys) - 1)
    on = nm_keys[pos] == tk
    nid = np.full(tk.shape, -1, dtype=np.int64)
    nid[on] = np.arange(int(on.sum()))
    n_loc = int(on.sum())
    # Interior faces: consecutive equal keys in the sort; both tets candidates (a face holding
    # a non-manifold edge has its two ends).
    pair = np.nonzero(~last)[0]  # forder[pair], forder[pair+1] share a face
    fa, fb = forder[pair], forder[pair + 1]
    both = (row[fa // 4] >= 0) & (row[fb // 4] >= 0)
    fa, fb = fa[both], fb[both]
    ta, tb = row[fa // 4], row[fb // 4]
    rows_a, rows_b = [], []
    for loc in range(6):
        # Edges of tet a on nm edges that also belong to the shared face.
        on_a = on[ta, loc]
        if not on_a.any():
            continue
        ia = np.nonzero(on_a)[0]
        # Face opposite local vertex (fa % 4) contains edge loc iff edge avoids that vertex.
        opp = fa[ia] % 4
        has = (_TET_EDGES[loc, 0] != opp) & (_TET_EDGES[loc, 1] != opp)
        ia = ia[has]
        k = tk[ta[ia], loc]
        match = tk[tb[ia]] == k[:, None]
        lb = np.argmax(match, axis=1)
        rows_a.append(nid[ta[ia], loc])
        rows_b.append(nid[tb[ia], lb])
    if rows_a:
        ra = np.concatenate(rows_a)
        rb = np.concatenate(rows_b)
    else:
        ra = rb = np.zeros(0, dtype=np.int64)
    _, comp = components(n_loc, ra, rb)
    # Boundary face entries: tet ftet, edge key ekey[f, j] → local edge of that tet.
    nf = len(bidx)
    node = np.full((nf, 3), -1, dtype=np.int64)
    fc = np.nonzero(row[ftet] >= 0)[0]  # boundary faces of candidate tets
    rf = row[ftet[fc]]
    tkf = tk[rf]  # (nfc, 6)
    for j in range(3):
        loc = np.argmax(tkf == ekey[fc, j : j + 1], axis=1)
        n_ = nid[rf, loc]
        node[fc, j] = np.where(n_ >= 0, n_edges + comp[np.maximum(n_, 0)], -1)
    return node, n_edges + int(comp.max(initial=-1)) + 1


def _hole_owners(
    rings: np.ndarray, rl: np.ndarray, ra: np.ndarray, hole_ids: np.ndarray, L: int
) -> np.ndarray:
    """The shell each hole belongs to: the smallest of its layer that contains it (−1: none).

    A hole goes to the only shell of its layer without a test; otherwise each (hole, shell)
    pair of a layer is a candidate when the shell is larger than the hole and its bounding box
    holds a point of the hole, and the smallest candidate that contains the point wins (the
    lowest ring index among equal areas). All pairs at once: a layer has tens of shells and
    holes, not thousands.

    Parameters
    ----------
    rings : (r,) shapely.LinearRing
    rl : (r,) int64
        Layer of each ring (0 … L − 1).
    ra : (r,) float64
        Signed area of each ring (shells positive).
    hole_ids : (h,) int64
        The holes, indices into *rings*.
    L : int

    Returns
    -------
    (h,) int64
        Index into *rings* of each hole's shell, or −1.
    """
    sid = np.nonzero(ra > 0)[0]
    per = np.bincount(rl[sid], minlength=L)  # shells per layer
    first = np.cumsum(per) - per
    by_layer = sid[np.argsort(rl[sid], kind="stable")]  # shells layer by layer, ids increasing
    hl = rl[hole_ids]
    owner = np.full(len(hole_ids), -1, dtype=np.int64)
    alone = per[hl] == 1
    owner[alone] = by_layer[first[hl[alone]]]
    multi = np.flatnonzero(per[hl] > 1)
    if len(multi) == 0:
        return owner
    hpts = shapely.point_on_surface(shapely.polygons(rings[hole_ids[multi]]))
    hx, hy = shapely.get_x(hpts), shapely.get_y(hpts)
    cnt = per[hl[multi]]
    pair_h = np.repeat(np.arange(len(multi)), cnt)  # index into multi
    start = np.cumsum(cnt) - cnt
    pair_c = by_layer[first[hl[multi]][pair_h] + np.arange(len(pair_h)) - start[pair_h]]
    sb = shapely.bounds(rings[pair_c])
    px, py = hx[pair_h], hy[pair_h]
    ok = (
        (ra[pair_c] > -ra[hole_ids[multi]][pair_h])
        & (sb[:, 0] <= px)
        & (sb[:, 2] >= px)
        & (sb[:, 1] <= py)
        & (sb[:, 3] >= py)
    )
    pair_h, pair_c, px, py = pair_h[ok], pair_c[ok], px[ok], py[ok]
    if len(pair_h) == 0:
        return owner
    shells, inv = np.unique(pair_c, return_inverse=True)
    polys = shapely.polygons(rings[shells])
    shapely.prepare(polys)
    inside = shapely.contains_xy(polys[inv.reshape(-1)], px, py)
    pair_h, pair_c = pair_h[inside], pair_c[inside]
    o = np.lexsort((pair_c, ra[pair_c], pair_h))  # by hole, then area, then ring index
    pick = o[np.r_[True, pair_h[o][1:] != pair_h[o][:-1]]] if len(o) else o
    owner[multi[pair_h[pick]]] = pair_c[pick]
    return owner


def _assemble(
    rings: np.ndarray,
    rl: np.ndarray,
    ra: np.ndarray,
    order: np.ndarray,
    out: list,
    bad: set[int],
) -> None:
    """Build each layer's (Multi)Polygon from its rings; holes to the smallest enclosing shell.

    ``rl`` indexes the sorted planes; ``out`` and ``bad`` are filled by original layer index
    ``order[rl]``.
    """
    L = len(order)
    shell = ra > 0
    owner = np.full(len(rings), -1, dtype=np.int64)
    owner[shell] = np.nonzero(shell)[0]
    hole_ids = np.nonzero(~shell)[0]
    if len(hole_ids):
        owner[hole_ids] = _hole_owners(rings, rl, ra, hole_ids, L)
    orphan = owner < 0
    if orphan.any():
        bad.update(int(order[k]) for k in np.unique(rl[orphan]))
    ok = ~orphan
    idx = np.nonzero(ok)[0]
    # Sort rings: by owner shell, shell first then its holes.
    o = idx[np.lexsort((~shell[idx], owner[idx]))]
    own = owner[o]
    starts = np.r_[True, own[1:] != own[:-1]]
    poly_id = np.cumsum(starts) - 1
    polys = shapely.polygons(rings[o], indices=poly_id)
    play = rl[own[starts]]
    srt = np.argsort(play, kind="stable")
    cuts = np.searchsorted(play[srt], np.arange(L + 1))
    for k in range(L):
        orig = int(order[k])
        if orig in bad:
            continue
        sel = srt[cuts[k] : cuts[k + 1]]
        if len(sel) == 1:
            out[orig] = polys[sel[0]]
        elif len(sel) > 1:
            out[orig] = shapely.MultiPolygon(list(polys[sel]))
