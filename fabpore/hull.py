"""Convex hulls and 3D alpha complexes of layered clouds, as :class:`~fabpore.solid.Solid`.

The concave hull is the *alpha complex*: the Delaunay tetrahedralisation of the cloud
(scipy/Qhull), keeping the tetrahedra whose circumradius is ≤ α. The kept tetrahedra are the
solid. Three details make it exact and honest:

* **Flat tetrahedra.** Four cocircular coplanar points (every layer of Eq. 1, trapezoids of
  two concentric circles) make zero-volume Delaunay tetrahedra with no finite circumsphere.
  Each gets the largest circumradius of its faces instead, so it enters the complex exactly
  when the triangles it glues together do, and no flat gap between two solid tetrahedra
  becomes a false cavity. They are kept in :attr:`Solid.flat`, not in :attr:`Solid.tets`,
  and only where they seal solid on both of their sides (:func:`_prune_flat`): one with a
  side exposed would add a zero-thickness sheet, and the solid behind it already bounds
  the same triangles.
* **α "auto"** is α_cover, the smallest α at which every point lies in a kept tetrahedron
  (MATLAB ``alphaShape``'s default): ``max`` over points of the smallest radius of the
  tetrahedra around it. ``AlphaScale(k)`` is k × α_cover.
* **Degenerate clouds** (:func:`check_degenerate`). Eq. 1 puts every layer on one circle of
  radius r, so any two adjacent layers lie on one sphere of radius √(r² + (Δh/2)²): every
  Delaunay tetrahedron has that same circumradius. The alpha spectrum then has a single
  value: below it the complex has no volume, at and above it it is the convex hull. No α gives
  a concave or porous solid. The root cause is that Eq. 1 samples a surface, and an alpha
  shape of surface samples has no interior. This is why the paper says the concave hull
  "cannot be applied" to the deterministic cloud; fabpore refuses it with a
  :class:`~fabpore.errors.GeometryError` that points to ``hull.kind = "convex"``.

**Z-slabs.** A tetrahedron with circumradius R ≤ α whose circumcentre lies at height c has its
empty circumball within [c − α, c + α]. So the cloud is cut at layer heights into slabs; slab
k *owns* the tetrahedra whose circumcentre lies in its z-range and triangulates only the
points within a margin ≥ α of that range (plus eight far cap points, so that its end layers
are not degenerate planar hull facets; see :func:`_capped_qhull`). Every owned tetrahedron
of the slab with R ≤ α is then a tetrahedron of the global Delaunay tetrahedralisation and
vice versa: the union over slabs is
exactly the global alpha complex (cospherical groups share one circumcentre, hence one
owner). For α "auto" the margin starts at 1.5 × the α_cover of a pilot slab; coverage of
every point is then checked exactly, and the margin widened if it fails. The slabs are
independent tasks for any ``executor`` with ``.map`` (a process pool, a Dask client's
executor …; Qhull holds the GIL, so a thread pool runs them one at a time). Clouds with flat
tetrahedra or duplicate points fall back to one global tetrahedralisation.
Measured on 400k points (2000 × 200 layers, 2 cores): 24 s CPU by 8 slabs, 26 s as one
capped tetrahedralisation, ≈ 35 s uncapped; identical tetrahedra (``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np

from fabpore.constants import (
    COSPHERE_RTOL,
    DEGENERATE_ALPHA_RTOL,
    FLAT_TET_RTOL,
    SLAB_MIN_POINTS,
    SLAB_POINTS,
)
from fabpore.delaunay import NO_VOLUME, check_volume, hxt_tets, need_points, qhull_tets, use_hxt
from fabpore.errors import GeometryError
from fabpore.solid import TET_FACES, Solid, orient_by, signed_det, simplex_keys, sort_rows

__all__ = [
    "AlphaComplexData",
    "alpha_complex",
    "check_degenerate",
    "convex_hull",
    "delaunay_complex",
    "hull_solid",
    "resolve_alpha",
    "slab_complex",
    "tet_geometry",
]


class Executor(Protocol):
    """Anything with ``map(fn, iterable)`` (concurrent.futures executors, Dask's)."""

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> Iterable[Any]: ...


# ---------------------------------------------------------------------------------------
# Geometry of tetrahedra


def _face_radii(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(K,) circumradius of each triangle (inf for collinear ones). faces : (K, 3) int."""
    p = points[faces]
    a = p[:, 1] - p[:, 0]
    b = p[:, 2] - p[:, 0]
    c = p[:, 2] - p[:, 1]
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    prod = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) * np.linalg.norm(c, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = prod / (2.0 * cross)
    r[~np.isfinite(r)] = np.inf
    return r


def tet_geometry(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circumradius, circumcentre height and flatness of tetrahedra.

    Parameters
    ----------
    points : (N, 3) float64
    tets : (M, 4) int

    Returns
    -------
    radius : (M,) float64
        Circumradius; for a flat tetrahedron the largest circumradius of its faces.
    key_z : (M,) float64
        Height of the circumcentre (of the centroid for flat tetrahedra).
    flat : (M,) bool
        Zero-volume tetrahedra (see :data:`~fabpore.constants.FLAT_TET_RTOL`).
    """
    radius, key_z, flat, _ = _tet_geometry(points, tets)
    return radius, key_z, flat


def _tet_geometry(
    points: np.ndarray, tets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`tet_geometry` and the (M,) orientation determinant (6 × signed volume).

    Coordinates are handled as separate columns, in blocks of :data:`_BLOCK` tetrahedra: the
    temporaries stay in cache and are reused, where (M, 3) arrays with ``np.cross`` over
    millions of tetrahedra spend most of their time faulting in fresh pages (4 × slower).
    """
    m = len(tets)
    radius, key_z, det = np.empty(m), np.empty(m), np.empty(m)
    flat = np.empty(m, dtype=bool)
    X, Y, Z = (np.ascontiguousarray(points[:, k]) for k in range(3))
    for lo in range(0, m, _BLOCK):
        t = tets[lo : lo + _BLOCK]
        sl = slice(lo, lo + len(t))
        t0 = t[:, 0]
        ax, ay, az = X[t0], Y[t0], Z[t0]
        ux, uy, uz = X[t[:, 1]] - ax, Y[t[:, 1]] - ay, Z[t[:, 1]] - az
        vx, vy, vz = X[t[:, 2]] - ax, Y[t[:, 2]] - ay, Z[t[:, 2]] - az
        wx, wy, wz = X[t[:, 3]] - ax, Y[t[:, 3]] - ay, Z[t[:, 3]] - az
        # v × w, w × u, u × v
        p1, p2, p3 = vy * wz - vz * wy, vz * wx - vx * wz, vx * wy - vy * wx
        q1, q2, q3 = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
        r1, r2, r3 = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        d = ux * p1 + uy * p2 + uz * p3
        uu = ux * ux + uy * uy + uz * uz
        vv = vx * vx + vy * vy + vz * vz
        ww = wx * wx + wy * wy + wz * wz
        scale = np.maximum(np.maximum(uu, vv), ww) ** 1.5
        fl = np.abs(d) <= FLAT_TET_RTOL * scale
        den = np.where(fl, 1.0, 2.0 * d)
        ox = (uu * p1 + vv * q1 + ww * r1) / den
        oy = (uu * p2 + vv * q2 + ww * r2) / den
        oz = (uu * p3 + vv * q3 + ww * r3) / den
        radius[sl] = np.sqrt(ox * ox + oy * oy + oz * oz)
        key_z[sl] = az + oz
        flat[sl] = fl
        det[sl] = d
    if flat.any():
        idx = np.flatnonzero(flat)
        faces = tets[idx][:, TET_FACES].reshape(-1, 3)
        radius[idx] = _face_radii(points, faces).reshape(-1, 4).max(axis=1)
        key_z[idx] = points[tets[idx], 2].mean(axis=1)
    return radius, key_z, flat, det


#: Tetrahedra per block in :func:`_tet_geometry`.
_BLOCK = 1 << 14


def _orient(points: np.ndarray, tets: np.ndarray, det: np.ndarray | None = None) -> np.ndarray:
    """(M, 4) the tetrahedra with columns 2, 3 swapped where det < 0 (*det* (M,) if known)."""
    return orient_by(tets, signed_det(points, tets) if det is None else det)


def _face_sign(faces: np.ndarray) -> np.ndarray:
    """(K,) bool: the cyclic orientation class of each oriented triangle (K, 3)."""
    i = np.argmin(faces, axis=1)
    b = faces[np.arange(len(faces)), (i + 1) % 3]
    c = faces[np.arange(len(faces)), (i + 2) % 3]
    return b < c


def _orient_flat(tets: np.ndarray, flat: np.ndarray, n_points: int) -> np.ndarray:
    """Orient flat tetrahedra like a thin solid between their neighbours.

    A flat tetrahedron has no volume sign of its own; it is flipped when a face it shares
    with an already oriented tetrahedron runs the same way in both (it must run opposite).
    """
    flat = flat.copy()
    if len(flat) == 0:
        return flat
    done = np.zeros(len(flat), dtype=bool)
    ref = tets
    for _ in range(8):
        if len(ref):
            rf = ref[:, TET_FACES].reshape(-1, 3)
            rkey = simplex_keys(rf, n_points)
            order = np.argsort(rkey)
            rkey, rsign = rkey[order], _face_sign(rf)[order]
        else:
            rkey, rsign = np.zeros(0, np.int64), np.zeros(0, bool)
        todo = np.flatnonzero(~done)
        if len(todo) == 0 or len(rkey) == 0:
            break
        ff = flat[todo][:, TET_FACES].reshape(-1, 3)
        fkey = simplex_keys(ff, n_points)
        pos = np.clip(np.searchsorted(rkey, fkey), 0, len(rkey) - 1)
        hit = (rkey[pos] == fkey).reshape(-1, 4)
        same = (rsign[pos] == _face_sign(ff)).reshape(-1, 4)
        has = hit.any(axis=1)
        if not has.any():
            break
        first = np.argmax(hit, axis=1)
        flip = has & same[np.arange(len(todo)), first]
        t = todo[flip]
        flat[t, 2], flat[t, 3] = flat[t, 3].copy(), flat[t, 2].copy()
        done[todo[has]] = True
        ref = flat[todo[has]]
    return flat


def _prune_flat(points: np.ndarray, tets: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Drop flat tetrahedra that have one side wholly exposed, until none has.

    A flat tetrahedron's four faces lie in one plane, two facing each way. It belongs in the
    complex where it seals a flat gap between solid on both sides. Where one side touches
    nothing, the solid on the other side already bounds the same triangles, and keeping it
    would only add a zero-thickness sheet (or, touching nothing at all, a flat scrap).
    """
    n = len(points)
    keep = np.ones(len(flat), dtype=bool)
    if len(flat) == 0:
        return flat
    f = flat[:, TET_FACES]  # (K, 4, 3)
    p = points[f]
    nrm = np.cross(p[:, :, 1] - p[:, :, 0], p[:, :, 2] - p[:, :, 0])  # (K, 4, 3)
    ref = nrm[np.arange(len(flat)), np.argmax(np.linalg.norm(nrm, axis=2), axis=1)]
    up = np.einsum("kfi,ki->kf", nrm, ref) > 0  # which side each face looks to
    fkey = simplex_keys(f.reshape(-1, 3), n).reshape(-1, 4)
    tkey = (
        simplex_keys(tets[:, TET_FACES].reshape(-1, 3), n) if len(tets) else np.zeros(0, np.int64)
    )
    for _ in range(16):
        kk = fkey[keep].ravel()
        allk = np.concatenate([tkey, kk])
        srt = np.sort(allk)
        # a face of a kept flat tet is matched when its key appears twice (itself + another)
        lo = np.searchsorted(srt, fkey, side="left")
        hi = np.searchsorted(srt, fkey, side="right")
        own = keep[:, None].astype(np.int64)
        matched = (hi - lo - own) > 0
        side_up = (matched & up).any(axis=1)
        side_dn = (matched & ~up).any(axis=1)
        drop = keep & ~(side_up & side_dn)
        if not drop.any():
            break
        keep &= ~drop
    return flat[keep]


# ---------------------------------------------------------------------------------------
# Delaunay, globally or by slabs


class AlphaComplexData:
    """Tetrahedra of a Delaunay tetrahedralisation with their alpha radii.

    Attributes
    ----------
    points : (N, 3) float64
    tets : (M, 4) int64
        Positively oriented solid tetrahedra (all of them, or those with radius ≤ ``r_max``).
    radius : (M,) float64
    flat : (K, 4) int64
        Flat tetrahedra, with ``flat_radius`` (K,).
    r_max : float
        Tetrahedra with radius > r_max were not computed (inf: the full tetrahedralisation).
    slabs : int
        Number of z-slabs used (1: global).
    backend : {"qhull", "hxt"}
        The tetrahedralisation's backend (:mod:`fabpore.delaunay`).
    """

    def __init__(
        self,
        points: np.ndarray,
        tets: np.ndarray,
        radius: np.ndarray,
        flat: np.ndarray,
        flat_radius: np.ndarray,
        r_max: float,
        slabs: int,
    ) -> None:
        self.points = points
        self.tets = tets
        self.radius = radius
        self.flat = flat
        self.flat_radius = flat_radius
        self.r_max = r_max
        self.slabs = slabs
        self.backend = "qhull"

    def point_min_radius(self) -> np.ndarray:
        """(N,) smallest radius of the tetrahedra (solid or flat) around each point; inf if none."""
        m = np.full(len(self.points), np.inf)
        np.minimum.at(m, self.tets.ravel(), np.repeat(self.radius, 4))
        if len(self.flat):
            np.minimum.at(m, self.flat.ravel(), np.repeat(self.flat_radius, 4))
        return m

    def alpha_cover(self) -> float:
        """α_cover: the smallest α at which every triangulated point lies in a kept tetrahedron."""
        m = self.point_min_radius()
        m = m[np.isfinite(m)]
        if len(m) == 0:
            raise GeometryError("hull", "the tetrahedralisation has no tetrahedron")
        return float(m.max())


def _capped_qhull(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Delaunay simplices of *points* (N, 3) plus eight far cap points, caps dropped.

    The caps (at about 5 × the extent from the cloud) take the cloud's flat end layers off
    the convex hull, where Qhull spends most of its time on their coplanar points (1.5–3 ×
    faster). Every tetrahedron with circumradius ≤ the returned radius (the extent) has an
    empty ball far from the caps, so it is exactly a tetrahedron of the uncapped
    tetrahedralisation, and vice versa.

    Returns
    -------
    simplices : (M, 4) int64
    r_valid : float
    """
    ext = float(np.ptp(points, axis=0).max()) or 1.0
    c = points.mean(axis=0)
    z0, z1 = float(points[:, 2].min()), float(points[:, 2].max())
    caps = np.array(
        [
            [c[0] + sx * 3 * ext, c[1] + sy * 3 * ext, z]
            for sx in (-1.0, 1.0)
            for sy in (-1.0, 1.0)
            for z in (z0 - 3 * ext, z1 + 3 * ext)
        ]
    )
    simp = qhull_tets(np.vstack([points, caps]))
    return simp[(simp < len(points)).all(axis=1)], ext


def delaunay_complex(
    points: np.ndarray,
    *,
    capped: bool = False,
    backend: str | None = None,
    unique: bool = True,
) -> AlphaComplexData:
    """The Delaunay tetrahedralisation with alpha radii (one HXT or Qhull call).

    Parameters
    ----------
    points : (N, 3) float64
    capped
        With Qhull, only the tetrahedra with radius ≤ the cloud's extent, faster (see
        :func:`_capped_qhull`); ``r_max`` says so. Otherwise all of them (``r_max`` = inf).
        HXT needs no caps: it always gives all of them.
    backend : {"auto", "qhull", "hxt"}, optional
        See :mod:`fabpore.delaunay`; ``data.backend`` says which one ran.
    unique
        The caller needs the alpha complex, not just some tetrahedralisation of the hull. Where
        five or more points are cospherical (Eq. 1's layers, fig1c's trapezoids) the Delaunay
        tetrahedralisation is not unique, and so neither is the alpha complex below the
        common radius: fabpore's answer for those clouds is Qhull's (flat tetrahedra with
        their faces' radii, :func:`tet_geometry`), so an HXT result with cospherical
        tetrahedra (:func:`_cospherical`) is replaced by Qhull's. A convex hull
        (``unique=False``) takes any tetrahedralisation.
    """
    points = np.asarray(points, dtype=np.float64)
    simp, r_max, used = None, math.inf, "qhull"
    if use_hxt(len(points), backend):
        simp = hxt_tets(points)
        if simp is not None:
            simp = sort_rows(simp)
            geometry = _tet_geometry(points, simp)
            if unique and _cospherical(points, simp, geometry[0], geometry[2]):
                simp = None
            else:
                used = "hxt"
    if simp is None and capped:
        check_volume(points)
        simp, r_max = _capped_qhull(points)
    elif simp is None:
        simp = qhull_tets(points)
    if used == "qhull":
        # Vertices in index order: a tetrahedron's radius is then the same to the last bit
        # whichever backend (or slab) produced it, and so are α auto and the kept set.
        simp = sort_rows(simp)
        geometry = _tet_geometry(points, simp)
    radius, _, flat, det = geometry
    ok = radius <= r_max
    solid = ~flat & ok
    # np.compress: boolean row indexing of an (M, 4) array costs ≈ 7 × more
    tets = _orient(points, np.compress(solid, simp, axis=0), det[solid])
    fl = flat & ok
    data = AlphaComplexData(points, tets, radius[~flat & ok], simp[fl], radius[fl], r_max, 1)
    data.backend = used
    return data


def _circumcentres(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(M, 3) circumcentres of non-flat tetrahedra (M, 4) (a few: no blocking)."""
    p = points[tets]
    a = p[:, 0]
    u, v, w = p[:, 1] - a, p[:, 2] - a, p[:, 3] - a
    num = (
        np.einsum("ij,ij->i", u, u)[:, None] * np.cross(v, w)
        + np.einsum("ij,ij->i", v, v)[:, None] * np.cross(w, u)
        + np.einsum("ij,ij->i", w, w)[:, None] * np.cross(u, v)
    )
    det = np.einsum("ij,ij->i", u, np.cross(v, w))
    return a + num / (2.0 * det)[:, None]


def _cospherical(
    points: np.ndarray, tets: np.ndarray, radius: np.ndarray, flat: np.ndarray
) -> bool:
    """Whether two tetrahedra share their circumsphere (or one is flat): a non-unique Delaunay.

    In general position no two circumspheres coincide; cospherical groups give several
    tetrahedra with the same sphere. Radii are sorted and each is compared with its next
    :data:`COSPHERE_WINDOW` neighbours, centres checked where radii agree to
    :data:`~fabpore.constants.COSPHERE_RTOL`.
    """
    if flat.any():
        return True
    # any sort: equal radii lie side by side either way (introsort: 0.6 × a stable one here)
    order = np.argsort(radius)
    r = radius[order]
    for k in range(1, COSPHERE_WINDOW + 1):
        close = np.flatnonzero(r[k:] - r[:-k] <= COSPHERE_RTOL * r[k:])
        if len(close) == 0:
            continue
        a, b = order[close], order[close + k]
        gap = np.linalg.norm(
            _circumcentres(points, tets[a]) - _circumcentres(points, tets[b]), axis=1
        )
        if (gap <= COSPHERE_RTOL * r[close + k]).any():
            return True
    return False


#: Sorted neighbours each radius is compared with in :func:`_cospherical`.
COSPHERE_WINDOW = 3


def _slab_task(task: tuple[np.ndarray, np.ndarray, float, float, float]) -> tuple[np.ndarray, ...]:
    """One slab: Delaunay of its points; the owned tetrahedra with radius ≤ r_max.

    Parameters
    ----------
    task
        ``(points (n, 3), ids (n,), own_lo, own_hi, r_max)``: the slab's points and their
        global ids, the z-range it owns, the largest radius wanted.

    Returns
    -------
    tets (m, 4) int64 global ids, radius (m,), flat (k, 4) int64, flat_radius (k,)
    """
    pts, ids, lo, hi, r_max = task
    simp, _ = _capped_qhull(pts)  # r_max ≤ the margin ≪ the slab's extent
    simp = sort_rows(simp)  # as in delaunay_complex
    radius, key_z, flat, det = _tet_geometry(pts, simp)
    keep = (radius <= r_max) & (key_z >= lo) & (key_z < hi)
    solid = keep & ~flat
    fl = keep & flat
    tets = _orient(pts, simp[solid], det[solid])
    return ids[tets], radius[solid], ids[simp[fl]], radius[fl]


def slab_complex(
    points: np.ndarray,
    r_max: float,
    *,
    slabs: int,
    executor: Executor | None = None,
) -> AlphaComplexData:
    """The tetrahedra with radius ≤ *r_max* of the Delaunay tetrahedralisation, by z-slabs.

    Exact (see the module docstring): equal to filtering :func:`delaunay_complex`.

    Parameters
    ----------
    points : (N, 3) float64
        Without duplicates.
    r_max
        Largest circumradius wanted (mm); also the slabs' overlap.
    slabs
        Number of slabs (cut at point heights, equal point counts).
    executor
        Runs the slab tasks (``.map``); ``None``: one after another in this process.
    """
    points = np.asarray(points, dtype=np.float64)
    z = points[:, 2]
    order = np.argsort(z, kind="stable")
    zs = z[order]
    cuts = [-math.inf]
    for k in range(1, slabs):
        cuts.append(float(zs[(k * len(zs)) // slabs]))
    cuts.append(math.inf)
    cuts = sorted(set(cuts))
    tasks = []
    for lo, hi in itertools.pairwise(cuts):
        a = np.searchsorted(zs, lo - r_max, side="left")
        b = np.searchsorted(zs, hi + r_max, side="right")
        ids = np.sort(order[a:b])
        tasks.append((points[ids], ids, lo, hi, r_max))
    runner = executor.map if executor is not None else map
    results = list(runner(_slab_task, tasks))
    tets = np.vstack([r[0] for r in results])
    radius = np.concatenate([r[1] for r in results])
    flat = np.vstack([r[2] for r in results])
    flat_r = np.concatenate([r[3] for r in results])
    return AlphaComplexData(points, tets, radius, flat, flat_r, r_max, len(tasks))


def _auto_slabs(n: int) -> int:
    return max(1, round(n / SLAB_POINTS))


# ---------------------------------------------------------------------------------------
# Solids


def resolve_alpha(alpha: Any, alpha_auto: float) -> float:
    """The α in mm for a design's ``hull.alpha``: "auto", a number, or ``AlphaScale(k)``."""
    if isinstance(alpha, str):
        if alpha != "auto":
            raise GeometryError("hull.alpha", f"must be 'auto', a number or a scale, got {alpha!r}")
        return alpha_auto
    scale = getattr(alpha, "scale", None)
    if scale is not None:
        return float(scale) * alpha_auto
    return float(alpha)


def check_degenerate(data: AlphaComplexData, *, where: str = "hull") -> None:
    """Refuse a cloud whose alpha spectrum has a single value (see the module docstring).

    Raises
    ------
    GeometryError
        When every solid tetrahedron of the full tetrahedralisation has the same
        circumradius: for every α the alpha complex is then empty of volume or the convex hull.
    """
    if data.slabs > 1 or len(data.radius) == 0:
        return
    lo, hi = float(data.radius.min()), float(data.radius.max())
    if hi - lo <= DEGENERATE_ALPHA_RTOL * hi:
        raise GeometryError(
            where,
            f"the concave hull is degenerate for this cloud: all {len(data.radius)} Delaunay "
            f"tetrahedra have the same circumradius {hi:.4f} mm (adjacent layers are cospherical, "
            "as a deterministic circle cloud (Eq. 1) makes them), so every α gives either no "
            'volume or the convex hull; use hull.kind = "convex"',
        )


def convex_hull(points: np.ndarray, *, name: str = "", backend: str | None = None) -> Solid:
    """The convex hull of *points* (N, 3) as a solid.

    Below :data:`~fabpore.constants.SLAB_MIN_POINTS` points, the Delaunay tetrahedralisation
    (well-shaped tetrahedra; flat ones kept in :attr:`Solid.flat`); above, a fan from one
    hull vertex over the triangulated hull facets (zero-volume fan tetrahedra dropped), which
    needs only the hull. Either way the volume is the hull's exactly.
    """
    points = np.asarray(points, dtype=np.float64)
    need_points(points)
    if len(points) < SLAB_MIN_POINTS:
        data = delaunay_complex(points, backend=backend, unique=False)
        flat = _orient_flat(data.tets, _prune_flat(points, data.tets, data.flat), len(points))
        meta = {"alpha_auto": None, "slabs": 1, "delaunay": data.backend}
        return Solid(points, data.tets, "convex", None, name, meta, flat)
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points - points.mean(axis=0))
    except QhullError as e:
        raise GeometryError("hull", NO_VOLUME) from e
    faces = np.asarray(hull.simplices, dtype=np.int64)
    v0 = int(faces[0, 0])
    faces = faces[(faces != v0).all(axis=1)]
    tets = np.column_stack([np.full(len(faces), v0), faces])
    _, _, flat, det = _tet_geometry(points, tets)
    tets = _orient(points, tets[~flat], det[~flat])
    meta = {"alpha_auto": None, "slabs": 1, "delaunay": "qhull"}
    return Solid(points, tets, "convex", None, name, meta)


def alpha_complex(
    points: np.ndarray,
    alpha: Any = "auto",
    *,
    name: str = "",
    executor: Executor | None = None,
    slabs: int | None = None,
    backend: str | None = None,
) -> Solid:
    """The 3D alpha complex of *points*: Delaunay tetrahedra with circumradius ≤ α.

    Parameters
    ----------
    points : (N, 3) float64
        The cloud.
    alpha
        ``"auto"`` (α_cover), a number in mm, or an object with ``.scale`` (k × α_cover).
    name
        The part's name.
    executor
        Runs z-slab tasks in parallel (``.map``); ``None`` runs them here.
    slabs
        Number of z-slabs (Qhull only); ``None`` chooses: one when HXT runs (faster whole
        than Qhull in slabs) or below :data:`~fabpore.constants.SLAB_MIN_POINTS` points;
        1 forces the global method.
    backend : {"auto", "qhull", "hxt"}, optional
        The Delaunay backend (:mod:`fabpore.delaunay`); ``None``: ``$FABPORE_DELAUNAY`` or
        ``"auto"``.

    Returns
    -------
    Solid
        ``kind="concave"``, ``alpha`` the α used; ``meta`` holds ``alpha_auto``, ``slabs``
        and ``delaunay`` (the backend that ran).

    Raises
    ------
    GeometryError
        For a degenerate cloud (:func:`check_degenerate`), a cloud spanning no volume, or an
        α below every tetrahedron's circumradius.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if slabs is None:
        slabs = _auto_slabs(n) if n >= SLAB_MIN_POINTS and not use_hxt(n, backend) else 1
    data = None
    if slabs > 1 and len(np.unique(points, axis=0)) == n:
        data = _slab_alpha(points, alpha, slabs=slabs, executor=executor)
    if data is None:
        data = delaunay_complex(points, capped=True, backend=backend)
        check_degenerate(data)
        a_auto = data.alpha_cover()
        if resolve_alpha(alpha, a_auto) > data.r_max:  # beyond the caps' reach: all of it
            data = delaunay_complex(points, backend="qhull")
            a_auto = data.alpha_cover()
    else:
        a_auto = data.alpha_cover()
    a = resolve_alpha(alpha, a_auto)
    if not (a > 0 and math.isfinite(a)):
        raise GeometryError("hull.alpha", f"α must be a positive number of mm, got {a!r}")
    keep = data.radius <= a
    if not keep.any():
        raise GeometryError(
            "hull.alpha",
            f"α = {a:.4g} mm keeps no tetrahedron (the smallest circumradius is "
            f"{data.radius.min():.4g} mm; α auto = {a_auto:.4g} mm)",
        )
    tets = data.tets if keep.all() else np.compress(keep, data.tets, axis=0)
    flat = _prune_flat(points, tets, data.flat[data.flat_radius <= a])
    flat = _orient_flat(tets, flat, n)
    meta = {"alpha_auto": a_auto, "slabs": data.slabs, "delaunay": data.backend}
    return Solid(points, tets, "concave", a, name, meta, flat)


def _pilot_alpha(points: np.ndarray, slabs: int) -> float:
    """An estimate of α_cover from one slab's worth of points around the median height.

    Only a starting margin: :func:`_slab_alpha` checks coverage exactly and widens it.
    """
    z = points[:, 2]
    order = np.argsort(z, kind="stable")
    k = max(len(z) // (2 * slabs), min(len(z), 4000))
    mid = len(z) // 2
    ids = order[max(0, mid - k // 2) : mid + k // 2]
    zs = z[ids]
    z0, z1 = np.quantile(zs, [1 / 3, 2 / 3])
    data = delaunay_complex(points[ids], capped=True)
    m = data.point_min_radius()
    inner = (zs >= z0) & (zs <= z1) & np.isfinite(m)
    if not inner.any():
        inner = np.isfinite(m)
    return float(m[inner].max())


def _slab_alpha(
    points: np.ndarray, alpha: Any, *, slabs: int, executor: Executor | None
) -> AlphaComplexData | None:
    """Slab-wise tetrahedra up to a radius that covers the α wanted; None: use the global way."""
    fixed = None if isinstance(alpha, str) or hasattr(alpha, "scale") else float(alpha)
    scale = float(getattr(alpha, "scale", 1.0))
    lo, hi = points.min(axis=0), points.max(axis=0)
    height = float(hi[2] - lo[2])
    r = fixed if fixed is not None else 1.5 * _pilot_alpha(points, slabs) * max(scale, 1.0)
    for _ in range(6):
        if r * slabs > height:  # overlaps would more than double the slabs: one piece is cheaper
            return None
        data = slab_complex(points, r, slabs=slabs, executor=executor)
        if len(data.flat):
            return None
        if fixed is not None:
            return data
        m = data.point_min_radius()
        if np.isfinite(m).all():
            want = resolve_alpha(alpha, float(m.max()))
            if want <= r:
                return data
            r = want
        else:
            r *= 1.5
    return None


def hull_solid(
    points: np.ndarray,
    hull: Any,
    *,
    name: str = "",
    executor: Executor | None = None,
    slabs: int | None = None,
    backend: str | None = None,
) -> Solid:
    """The solid a design's ``[hull]`` asks for (``hull.kind``, ``hull.alpha``)."""
    if hull.kind == "convex":
        return convex_hull(points, name=name, backend=backend)
    return alpha_complex(
        points, hull.alpha, name=name, executor=executor, slabs=slabs, backend=backend
    )
