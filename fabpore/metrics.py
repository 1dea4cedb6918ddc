"""Metrics of porous solids: what ``fabpore info`` reports.

Exact figures come from the tetrahedra: volume (sum of tetrahedra), surface area (boundary
faces), bounds, Betti numbers (:mod:`fabpore.topology`), porosity against the part's
declared envelope, and the watertightness of the exported mesh (:mod:`fabpore.mesh`).

``through_pores`` is b1 minus the tunnels of the envelope: the central bore of an annulus
counts as one tunnel when the axis of the annulus does not meet the solid (checked exactly:
no tetrahedron's footprint contains the centre). ``closed_cells`` is b2.

``overhang_area`` is the area of the boundary facing down more steeply than
:data:`~fabpore.constants.INFO_OVERHANG_ANGLE` (45°) from the vertical, the faces on the part's
lowest plane (its foot on the bed) left out: what a printer would have to bridge or support,
exact from the boundary faces. A stochastic cloud's alpha complex leans far over between
its layers (a radius that changes by 10 mm over 5 mm of height is 63° from the vertical), so
this is the first figure to read for printability; ``overhang_share`` is its share of ``area``.
Both come from the complex's own boundary faces (``Solid.boundary_faces``, outward), not the
repaired mesh, whose split vertices move by :data:`~fabpore.constants.MESH_SPLIT_OFFSET` and
could lift the foot off its plane.

The ``--detailed`` figures (ASTM F2450 vocabulary) come from voxels: the solid is rasterised
by exact point-in-tetrahedron tests at voxel centres, the pore space is the envelope minus
the solid.

* interconnectivity = open-pore volume / pore volume, where a pore voxel is *open* when its
  6-connected pore component reaches the outside of the envelope (the ISO 4590 / gas
  pycnometry idea of open cells);
* pore diameter and wall thickness percentiles p10/p50/p90 from the *local thickness* (the
  diameter of the largest ball inside the phase that contains the voxel, from Euclidean
  distance transforms; Hildebrand & Rüegsegger 1997);
* thin_wall_share: the share of solid voxels whose wall thickness is below the line width,
  the printability warning to read before printing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from fabpore.constants import (
    DETAILED_MAX_GIVEN_VOXELS,
    DETAILED_MAX_VOXELS,
    INFO_OVERHANG_ANGLE,
    MESH_VOLUME_RTOL,
)
from fabpore.errors import InputError
from fabpore.solid import Solid, used_vertices

__all__ = [
    "axis_meets_solid",
    "detailed_metrics",
    "envelope_mask",
    "local_thickness",
    "open_pores",
    "overhang_area",
    "overhang_faces",
    "part_metrics",
    "radial_extent",
    "voxel_figures",
    "voxel_grid",
    "voxelize",
]


def _footprint_distance(points: np.ndarray, tets: np.ndarray, center: np.ndarray) -> np.ndarray:
    """(M,) distance in xy from *center* (2,) to each tetrahedron's footprint (0 inside)."""
    p = points[tets][:, :, :2] - center
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    best = np.full(len(tets), np.inf)
    for i, j in pairs:
        a, b = p[:, i], p[:, j]
        ab = b - a
        den = np.einsum("ij,ij->i", ab, ab)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.clip(np.where(den > 0, -np.einsum("ij,ij->i", a, ab) / den, 0.0), 0.0, 1.0)
        q = a + t[:, None] * ab
        best = np.minimum(best, np.hypot(q[:, 0], q[:, 1]))
    inside = np.zeros(len(tets), dtype=bool)
    for i, j, k in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]:
        a, b, c = p[:, i], p[:, j], p[:, k]

        def cr(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

        s1, s2, s3 = cr(a, b), cr(b, c), cr(c, a)  # orientation of the origin w.r.t. edges
        area2 = s1 + s2 + s3  # twice the signed area; ~0 for points on one ray (same θ)
        scale = (a * a).sum(axis=1) + (b * b).sum(axis=1) + (c * c).sum(axis=1)
        sg = np.sign(area2)
        inside |= (np.abs(area2) > 1e-9 * scale) & (s1 * sg >= 0) & (s2 * sg >= 0) & (s3 * sg >= 0)
    best[inside] = 0.0
    return best


def radial_extent(solid: Solid, center: tuple[float, float]) -> tuple[float, float]:
    """Smallest and largest distance from the vertical axis through *center* to the solid (mm).

    Exact: the solid is a union of tetrahedra, a tetrahedron's distance to a vertical line is
    the distance of its footprint (the convex hull of the projected vertices) to the point,
    and the largest distance is reached at a vertex.
    """
    if len(solid.tets) == 0:
        return (math.nan, math.nan)
    c = np.asarray(center, dtype=np.float64)
    r_min = float(_footprint_distance(solid.points, solid.tets, c).min())
    used = solid.points[used_vertices(len(solid.points), solid.tets)][:, :2] - c
    r_max = float(np.hypot(used[:, 0], used[:, 1]).max())
    return r_min, r_max


def axis_meets_solid(solid: Solid, center: tuple[float, float]) -> bool:
    """True when the vertical line through *center* passes through the solid."""
    if len(solid.tets) == 0:
        return False
    d = _footprint_distance(solid.points, solid.tets, np.asarray(center, dtype=np.float64))
    return bool((d == 0.0).any())


def overhang_faces(
    vertices: np.ndarray, faces: np.ndarray, *, angle: float = INFO_OVERHANG_ANGLE
) -> np.ndarray:
    """Which faces of a closed mesh face down more steeply than *angle* from the vertical.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Outward-oriented triangles (counter-clockwise seen from outside).
    angle : float
        Degrees from the vertical: 0 counts every downward face, 90 none.

    Returns
    -------
    (F,) bool
        The faces lying on the faces' lowest plane (the part's foot on the bed) are left out.
    """
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    v = vertices[faces]  # (F, 3, 3)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # outward, twice the face's area long
    size = np.linalg.norm(n, axis=1)
    z = v[:, :, 2]
    tol = 1e-6 * max(float(np.ptp(v.reshape(-1, 3), axis=0).max()), 1.0)
    on_bed = (z <= z.min() + tol).all(axis=1)
    return (n[:, 2] < -math.sin(math.radians(angle)) * size) & ~on_bed


def overhang_area(
    vertices: np.ndarray, faces: np.ndarray, *, angle: float = INFO_OVERHANG_ANGLE
) -> float:
    """Area (mm²) of the faces :func:`overhang_faces` picks."""
    down = overhang_faces(vertices, faces, angle=angle)
    if not down.any():
        return 0.0
    v = vertices[faces[down]]
    return float(0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum())


def part_metrics(solid: Solid, envelope: Any = None, *, layers: int | None = None) -> dict:
    """The ``info --json`` entry of one part (keys as DESIGN.md lists them).

    Parameters
    ----------
    solid : Solid
    envelope : fabpore.design.Envelope, fabpore.design.Part or None
        The part's declared envelope (porosity and the bore), or the part itself (its
        envelope and layer count are used); ``None``: the solid's ``meta["envelope"]``, else
        the convex hull.
    layers
        Number of cloud layers (default: the part's, or ``meta["layers"]``).
    """
    if envelope is not None and hasattr(envelope, "envelope"):
        if layers is None:
            layers = envelope.cloud.n_layers
        envelope = envelope.envelope
    if envelope is None:
        envelope = solid.meta.get("envelope")
    if layers is None:
        layers = solid.meta.get("layers")
    from fabpore.mesh import boundary_arrays, check_arrays
    from fabpore.topology import betti

    b = betti(solid)
    volume = solid.volume
    env_kind = "convex" if envelope is None else envelope.kind
    if envelope is None:
        from scipy.spatial import ConvexHull

        env_volume = float(ConvexHull(solid.points).volume)
    else:
        env_volume = float(envelope.volume(solid.points))
    bore = 0
    if env_kind == "annulus" and not axis_meets_solid(solid, envelope.center):
        bore = 1
    mesh = boundary_arrays(solid)
    chk = check_arrays(mesh.vertices, mesh.faces)
    watertight = bool(
        chk["watertight"]
        and chk["winding_consistent"]
        and chk["edge_use_2"]
        and chk["manifold_vertices"]
        and abs(chk["volume"] - volume) <= MESH_VOLUME_RTOL * volume
    )
    bounds = solid.bounds
    over = overhang_area(solid.points, solid.boundary_faces)
    return {
        "name": solid.name,
        "points": len(solid.points),
        "layers": layers,
        "hull": solid.kind,
        "alpha": solid.alpha,
        "volume": volume,
        "area": solid.area,
        "bounds": bounds.tolist(),
        "betti": list(b),
        "through_pores": max(b[1] - bore, 0),
        "closed_cells": b[2],
        # rounded to 1e-12: a solid that fills its envelope reads 0, not 1.1e-16 of rounding
        "porosity": round(1.0 - volume / env_volume, 12) + 0.0 if env_volume > 0 else None,
        "envelope": env_kind,
        "watertight": watertight,
        "overhang_area": round(over, 6) + 0.0,
        "overhang_share": round(over / solid.area, 6) + 0.0 if solid.area > 0 else None,
    }


# ---------------------------------------------------------------------------------------
# Voxels


def voxelize(solid: Solid, origin: np.ndarray, shape: tuple[int, int, int], h: float) -> np.ndarray:
    """Voxel centres inside the solid, exactly (up to round-off on the faces).

    Scanlines: for every tetrahedron and every voxel row (y, z) its bounding box crosses,
    the x-interval of the row inside the tetrahedron is clipped against its four face planes;
    intervals are accumulated in a difference array along x.

    Parameters
    ----------
    solid : Solid
    origin : (3,) float
        Centre of voxel (0, 0, 0).
    shape : (nx, ny, nz)
    h
        Voxel size (mm).

    Returns
    -------
    (nx, ny, nz) bool
    """
    from fabpore.solid import TET_FACES

    nx, ny, nz = shape
    diff = np.zeros((nx + 1, ny, nz), dtype=np.int32)
    if len(solid.tets) == 0:
        return diff[:nx] > 0
    o = np.asarray(origin, dtype=np.float64)
    p = solid.points[solid.tets] - o
    f = p[:, TET_FACES]  # (M, 4, 3, 3)
    normal = np.cross(f[:, :, 1] - f[:, :, 0], f[:, :, 2] - f[:, :, 0])
    offset = np.einsum("mfi,mfi->mf", normal, f[:, :, 0])
    scale = np.linalg.norm(normal, axis=2) * (np.abs(p).max() + h)
    offset = offset + 1e-12 * scale
    jlo = np.clip(np.ceil(p[:, :, 1].min(axis=1) / h - 1e-9), 0, ny).astype(np.int64)
    jhi = np.clip(np.floor(p[:, :, 1].max(axis=1) / h + 1e-9), -1, ny - 1).astype(np.int64)
    klo = np.clip(np.ceil(p[:, :, 2].min(axis=1) / h - 1e-9), 0, nz).astype(np.int64)
    khi = np.clip(np.floor(p[:, :, 2].max(axis=1) / h + 1e-9), -1, nz - 1).astype(np.int64)
    ey = np.maximum(jhi - jlo + 1, 0)
    ez = np.maximum(khi - klo + 1, 0)
    count = ey * ez
    order = np.flatnonzero(count > 0)
    start = 0
    while start < len(order):
        csum = np.cumsum(count[order[start:]])
        stop = start + max(1, int(np.searchsorted(csum, 2_000_000)))
        idx = order[start:stop]
        start = stop
        c = count[idx]
        tet = np.repeat(idx, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        jj = jlo[tet] + k % ey[tet]
        kk = klo[tet] + k // ey[tet]
        n = normal[tet]  # (R, 4, 3)
        rhs = offset[tet] - n[:, :, 1] * (jj * h)[:, None] - n[:, :, 2] * (kk * h)[:, None]
        nxs = n[:, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = rhs / nxs
        upper = np.where(nxs > 0, bound, np.inf).min(axis=1)
        lower = np.where(nxs < 0, bound, -np.inf).max(axis=1)
        blocked = ((nxs == 0) & (rhs < 0)).any(axis=1)
        ilo = np.clip(np.ceil(lower / h), 0, nx).astype(np.int64)
        ihi = np.clip(np.floor(upper / h), -1, nx - 1).astype(np.int64)
        ok = ~blocked & (ihi >= ilo)
        np.add.at(diff, (ilo[ok], jj[ok], kk[ok]), 1)
        np.add.at(diff, (ihi[ok] + 1, jj[ok], kk[ok]), -1)
    return np.cumsum(diff, axis=0)[:nx] > 0


def local_thickness(mask: np.ndarray, h: float) -> np.ndarray:
    """Local thickness (mm) of each True voxel: the diameter of the largest ball in *mask*
    that contains it (0 outside the mask).

    The balls' radii are taken in levels (every voxel to 8, then 15 % apart): a level's
    centres are the voxels at least r from the phase's edge, and what they reach is where the
    distance to them is at most r (looked for in the centres' box grown by r). Distances are
    compared squared: the voxels' squared distances are integers, exact in the float32 of
    :func:`edt.edtsq` (Felzenszwalb and Huttenlocher's transform, 4-5 × scipy's on these
    grids).

    Parameters
    ----------
    mask : (nx, ny, nz) bool
    h
        Voxel size (mm).
    """
    import edt

    lt = np.zeros(mask.shape, dtype=np.float64)
    if not mask.any():
        return lt
    # the squared distance to the nearest voxel outside the mask; the grid's border is not
    # an edge (black_border=False), as scipy's transform, whose figures these are
    d2 = edt.edtsq(np.ascontiguousarray(mask), black_border=False, parallel=1)
    r_top = math.sqrt(float(d2.max()))
    levels = []
    r = 1.0
    while r <= r_top:
        levels.append(r)
        r = max(r + 1.0, r * 1.15) if r < 8 else r * 1.15
    for r in levels:
        centres = d2 >= r * r
        if not centres.any():
            break
        # the centres' box grown by r: no voxel outside it is within r of a centre
        box = []
        for axis in range(3):
            hit = np.flatnonzero(centres.any(axis=tuple(k for k in range(3) if k != axis)))
            grow = math.ceil(r) + 1
            box.append(slice(max(int(hit[0]) - grow, 0), int(hit[-1]) + grow + 1))
        sub = tuple(box)
        reach = edt.edtsq(~centres[sub], black_border=False, parallel=1) <= r * r
        part = lt[sub]
        part[reach & mask[sub]] = 2.0 * r * h
    lt[mask & (lt == 0)] = h  # phases thinner than one voxel
    return lt


def _percentiles(v: np.ndarray) -> list[float] | None:
    if len(v) == 0:
        return None
    return [float(x) for x in np.percentile(v, [10, 50, 90])]


def voxel_grid(
    parts: Sequence[tuple[np.ndarray, Any]],
    *,
    line_width: float = 0.45,
    voxel: float | None = None,
    max_voxels: int = DETAILED_MAX_VOXELS,
) -> tuple[np.ndarray, tuple[int, int, int], float]:
    """The voxel grid of ``info --detailed`` over *parts*: their envelopes' boxes (an
    annulus's, else the points' extent).

    Parameters
    ----------
    parts : sequence of ((N, 3) float64, Envelope or None)
        Each part's points and envelope (``None`` or ``"convex"``: the points' hull).
    line_width
        The default voxel is half of it (mm).
    voxel
        Voxel size (mm); default half the line width, grown by 10 % steps until the grid has
        at most *max_voxels* voxels.

    Returns
    -------
    origin : (3,) float64
        The centre of voxel (0, 0, 0), mm.
    shape : (nx, ny, nz)
    h : float
        The voxel size, mm.

    Raises
    ------
    InputError
        A given *voxel* makes more than :data:`~fabpore.constants.DETAILED_MAX_GIVEN_VOXELS`
        voxels (exit code 2).
    """
    los, his = [], []
    for points, env in parts:
        if env is not None and env.kind == "annulus":
            cx, cy = env.center
            ro = env.r_outer
            los.append([cx - ro, cy - ro, env.z0])
            his.append([cx + ro, cy + ro, env.z1])
        else:
            los.append(points.min(axis=0))
            his.append(points.max(axis=0))
    lo, hi = np.min(los, axis=0), np.max(his, axis=0)
    size = np.maximum(hi - lo, 1e-9)
    h = voxel if voxel is not None else line_width / 2.0
    while voxel is None and math.prod(_cells(size, h)) > max_voxels:
        h *= 1.1
    shape = _cells(size, h)
    n = math.prod(shape)
    if n > DETAILED_MAX_GIVEN_VOXELS:
        least = float(np.cbrt(np.prod(size) / DETAILED_MAX_GIVEN_VOXELS))
        raise InputError(
            "--voxel",
            f"{h:g} mm makes {n:,} voxels over {size[0]:.1f} × {size[1]:.1f} × {size[2]:.1f} "
            f"mm, more than {DETAILED_MAX_GIVEN_VOXELS:,}: use at least {least:.3g} mm",
        )
    origin = lo + (size - (np.array(shape) - 1) * h) / 2.0
    return origin, shape, float(h)


#: Least gap, in voxels, between the box's faces and the nearest voxel centres: a centre on
#: a face (an extent a whole number of voxels) is inside or outside by round-off (a whole
#: row of the solid's base would be empty and a print's full).
VOXEL_FACE_GAP = 0.01


def _cells(size: np.ndarray, h: float) -> tuple[int, int, int]:
    """Voxels along each axis of a box of *size* (3,) whose centres, the grid centred on the
    box, keep at least :data:`VOXEL_FACE_GAP` voxels from its faces."""
    c = size / h
    short = np.ceil(c) - c  # the centred grid's overhang, voxels (both sides together)
    nx, ny, nz = (int(x) for x in np.ceil(c) + 1 + (short < 2 * VOXEL_FACE_GAP))
    return nx, ny, nz


def envelope_mask(
    solid: Solid, envelope: Any, origin: np.ndarray, shape: tuple[int, int, int], h: float
) -> np.ndarray:
    """(nx, ny, nz) bool: the voxel centres inside *envelope* (an annulus; ``None`` or
    ``"convex"``: the convex hull of *solid*'s points)."""
    grid = np.indices(shape).reshape(3, -1).T * h + origin
    if envelope is not None and envelope.kind == "annulus":
        r = np.hypot(grid[:, 0] - envelope.center[0], grid[:, 1] - envelope.center[1])
        env = (r >= envelope.r_inner) & (r <= envelope.r_outer)
        env &= (grid[:, 2] >= envelope.z0) & (grid[:, 2] <= envelope.z1)
    else:
        from scipy.spatial import Delaunay

        env = Delaunay(solid.points).find_simplex(grid) >= 0
    return env.reshape(shape)


def open_pores(pore: np.ndarray, env: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The pore voxels connected (by faces) to the outside of the envelope or the grid's
    border: ``(open (nx, ny, nz) bool, open components, closed components)``."""
    from scipy import ndimage

    pad = np.pad(~env, 1, constant_values=True)
    touch = ndimage.binary_dilation(pad)[1:-1, 1:-1, 1:-1]
    lab, nlab = ndimage.label(pore)
    open_ids = np.unique(lab[touch & pore])
    open_ids = open_ids[open_ids > 0]
    is_open = np.isin(lab, open_ids) if len(open_ids) else np.zeros(pore.shape, dtype=bool)
    return is_open, len(open_ids), int(nlab - len(open_ids))


def voxel_figures(
    env: np.ndarray, material: np.ndarray, h: float, line_width: float
) -> dict[str, Any]:
    """The voxel figures of a part: *material* (nx, ny, nz) bool in the envelope *env*
    (same shape) on voxels of *h* mm; the pore space is ``env & ~material``.

    Returns
    -------
    dict
        ``voxel`` (mm), ``voxel_porosity``, ``interconnectivity``, ``open_pore_components``,
        ``closed_pore_components``, ``pore_diameter`` [p10, p50, p90], ``wall_thickness``
        [p10, p50, p90], ``thin_wall_share``, ``line_width``.
    """
    pore = env & ~material
    is_open, n_open, n_closed = open_pores(pore, env)
    pore_n = int(pore.sum())
    open_n = int(is_open.sum())
    lt_pore = local_thickness(pore, h)
    lt_wall = local_thickness(material, h)
    walls = lt_wall[material]
    env_n = int(env.sum())
    return {
        "voxel": float(h),
        "voxel_porosity": pore_n / env_n if env_n else None,
        "interconnectivity": open_n / pore_n if pore_n else None,
        "open_pore_components": n_open,
        "closed_pore_components": n_closed,
        "pore_diameter": _percentiles(lt_pore[pore]),
        "wall_thickness": _percentiles(walls),
        "thin_wall_share": float((walls < line_width).mean()) if len(walls) else None,
        "line_width": float(line_width),
    }


def detailed_metrics(
    solid: Solid,
    envelope: Any = None,
    *,
    line_width: float = 0.45,
    voxel: float | None = None,
    max_voxels: int = DETAILED_MAX_VOXELS,
) -> dict:
    """Voxel figures for ``info --detailed``.

    Parameters
    ----------
    solid : Solid
    envelope : fabpore.design.Envelope or None
        The pore space is envelope − solid; ``None`` or ``"convex"``: the convex hull.
    line_width
        The printer's line width (mm): walls thinner than it are counted in
        ``thin_wall_share``.
    voxel
        Voxel size (mm); default half the line width, grown until the grid has at most
        *max_voxels* voxels.

    Returns
    -------
    dict
        :func:`voxel_figures`' keys.
    """
    origin, shape, h = voxel_grid(
        [(solid.points, envelope)], line_width=line_width, voxel=voxel, max_voxels=max_voxels
    )
    env = envelope_mask(solid, envelope, origin, shape, h)
    return voxel_figures(env, voxelize(solid, origin, shape, h), h, line_width)
