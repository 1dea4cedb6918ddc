"""The solid: a set of tetrahedra over the cloud's points. The tetrahedra are the truth.

Meshes, slices and metrics are all derived from a :class:`Solid`. Convex hulls and
alpha complexes (:mod:`fabpore.hull`) both produce one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

#: Outward faces of a positively oriented tetrahedron (0, 1, 2, 3), as corner indices.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)
#: The six edges of a tetrahedron, as vertex positions.
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Solid:
    """A solid as a tetrahedral complex.

    Attributes
    ----------
    points : (N, 3) float64
        Vertex coordinates in mm (the cloud's points, design coordinates).
    tets : (M, 4) int64
        Kept tetrahedra, indices into *points*, positively oriented (det > 0).
    kind : str
        ``"convex"`` or ``"concave"``.
    alpha : float or None
        The α used for a concave hull (mm); ``None`` for a convex hull.
    name : str
        The part's name.
    meta : dict
        Free-form facts about how the solid was built (``alpha_auto``, ``slabs`` …).
    flat : (K, 4) int64
        Kept zero-volume ("flat") tetrahedra of the complex: four cocircular coplanar
        points, as Eq. 1 produces. They carry no volume and are not in *tets*, but they
        belong to the complex: without them a flat gap between two solid tetrahedra would
        be a false cavity. Oriented consistently with their solid neighbours where possible.
    """

    points: np.ndarray
    tets: np.ndarray
    kind: str
    alpha: float | None = None
    name: str = ""
    meta: dict = field(default_factory=dict)
    flat: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.int64))

    @property
    def tet_volumes(self) -> np.ndarray:
        """(M,) float64: volume of each tetrahedron (mm³)."""
        return np.abs(signed_det(self.points, self.tets)) / 6.0

    @property
    def volume(self) -> float:
        """Exact volume: the sum of the tetrahedra (mm³)."""
        return float(self.tet_volumes.sum())

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max corner of the points used by the tetrahedra."""
        if len(self.tets) == 0:
            return np.zeros((2, 3))
        mask = np.zeros(len(self.points), dtype=bool)
        mask[self.tets.ravel()] = True
        used = self.points[mask]
        return np.array([used.min(axis=0), used.max(axis=0)])

    @property
    def complex_tets(self) -> np.ndarray:
        """(M + K, 4) int64: every tetrahedron of the complex, solid ones first, then flat."""
        if len(self.flat) == 0:
            return self.tets
        return np.vstack([self.tets, self.flat])

    @cached_property
    def boundary_faces(self) -> np.ndarray:
        """(F, 3) int64: the faces of the complex owned by exactly one tetrahedron.

        Oriented outward (counter-clockwise seen from outside, normals pointing away from
        the solid). The same triangles may meet along an edge more than twice where the
        complex is non-manifold; :mod:`fabpore.mesh` resolves that for export.
        """
        return boundary_faces(self.complex_tets, len(self.points))

    @property
    def area(self) -> float:
        """Surface area of the boundary faces (mm²)."""
        f = self.boundary_faces
        if len(f) == 0:
            return 0.0
        p = self.points[f]
        return float(
            0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        )


def signed_det(points: np.ndarray, tets: np.ndarray, block: int = 1 << 14) -> np.ndarray:
    """(M,) float64: det(p1 − p0, p2 − p0, p3 − p0), six times each tetrahedron's signed volume.

    Column-wise in blocks of *block* tetrahedra (temporaries stay small and in cache).

    Parameters
    ----------
    points : (N, 3) float64
    tets : (M, 4) int
    """
    X, Y, Z = (np.ascontiguousarray(points[:, k]) for k in range(3))
    out = np.empty(len(tets))
    for lo in range(0, len(tets), block):
        t = tets[lo : lo + block]
        a = t[:, 0]
        ux, uy, uz = X[t[:, 1]] - X[a], Y[t[:, 1]] - Y[a], Z[t[:, 1]] - Z[a]
        vx, vy, vz = X[t[:, 2]] - X[a], Y[t[:, 2]] - Y[a], Z[t[:, 2]] - Z[a]
        wx, wy, wz = X[t[:, 3]] - X[a], Y[t[:, 3]] - Y[a], Z[t[:, 3]] - Z[a]
        out[lo : lo + len(t)] = (
            ux * (vy * wz - vz * wy) + uy * (vz * wx - vx * wz) + uz * (vx * wy - vy * wx)
        )
    return out


def orient_by(tets: np.ndarray, det: np.ndarray) -> np.ndarray:
    """(M, 4) a new array of *tets* (M, 4) with vertices 2 and 3 swapped where *det* (M,) < 0.

    Column by column: boolean row indexing of an (M, 4) array costs ≈ 2.5 × more.
    """
    neg = det < 0
    c2, c3 = tets[:, 2], tets[:, 3]
    return np.stack([tets[:, 0], tets[:, 1], np.where(neg, c3, c2), np.where(neg, c2, c3)], axis=1)


def used_vertices(n_points: int, tets: np.ndarray) -> np.ndarray:
    """(n_points,) bool: the vertices some tetrahedron of *tets* (M, 4) uses.

    A mask, not ``np.unique(tets)``: 15 × faster on a 50k-point solid's 1.2 M indices (the
    sorted ids are ``np.flatnonzero`` of it).
    """
    used = np.zeros(n_points, dtype=bool)
    used[np.asarray(tets).ravel()] = True
    return used


def simplex_keys(rows: np.ndarray, n_points: int) -> np.ndarray:
    """One int64 key per row of vertex ids, equal for equal vertex *sets*.

    Parameters
    ----------
    rows : (K, d) int
        Vertex ids, d ≤ 3 (d = 3 needs ``n_points < 2**21``).
    n_points
        Number of points the ids index.

    Returns
    -------
    (K,) int64
        Keys; when ids are too large to pack, ranks of the sorted rows.
    """
    r = np.asarray(rows, dtype=np.int64)
    d = r.shape[1]
    cols = _sort_network([r[:, j] for j in range(d)]) if d <= 3 else list(np.sort(r, axis=1).T)
    bits = max(int(n_points - 1).bit_length(), 1)
    if bits * d <= 63:
        return _pack(cols, bits)
    _, inv = np.unique(np.column_stack(cols), axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def _pack(cols: list[np.ndarray], bits: int) -> np.ndarray:
    """(K,) int64: the sorted id columns packed *bits* apart."""
    key = cols[0].copy()
    for c in cols[1:]:
        key <<= bits
        key |= c
    return key


def _sort_network(cols: list[np.ndarray]) -> list[np.ndarray]:
    """One to four (K,) columns, sorted element-wise across them (min/max network).

    Several times faster than ``np.sort(axis=1)``, which sorts millions of 2- to 4-element
    rows one at a time.
    """
    if len(cols) == 1:
        return [cols[0]]
    if len(cols) == 4:  # comparators (0 1) (2 3) (0 2) (1 3) (1 2)
        a, b = np.minimum(cols[0], cols[1]), np.maximum(cols[0], cols[1])
        c, d = np.minimum(cols[2], cols[3]), np.maximum(cols[2], cols[3])
        a, c = np.minimum(a, c), np.maximum(a, c)
        b, d = np.minimum(b, d), np.maximum(b, d)
        return [a, np.minimum(b, c), np.maximum(b, c), d]
    lo, hi = np.minimum(cols[0], cols[1]), np.maximum(cols[0], cols[1])
    if len(cols) == 2:
        return [lo, hi]
    mid, top = np.minimum(hi, cols[2]), np.maximum(hi, cols[2])
    return [np.minimum(lo, mid), np.maximum(lo, mid), top]


def sort_rows(rows: np.ndarray) -> np.ndarray:
    """(K, d) int rows, each sorted ascending: ``np.sort(rows, axis=1)`` for d ≤ 4, faster.

    Parameters
    ----------
    rows : (K, d) int

    Returns
    -------
    (K, d) int
        A new array, of the rows' dtype.
    """
    r = np.asarray(rows)
    if r.ndim != 2 or not 1 <= r.shape[1] <= 4:
        return np.sort(r, axis=1)
    return np.stack(_sort_network([r[:, j] for j in range(r.shape[1])]), axis=1)


def sub_simplex_keys(tets: np.ndarray, subsets: np.ndarray, n_points: int) -> np.ndarray:
    """Keys (as :func:`simplex_keys`) of the faces or edges of every tetrahedron.

    Equal to ``simplex_keys(tets[:, subsets].reshape(-1, d), n_points)``, computed from the
    columns without building that (M·k, d) array (for millions of tetrahedra, the copy and
    the row sorts cost more than the keys).

    Parameters
    ----------
    tets : (M, 4) int
    subsets : (k, d) int
        Vertex positions of each sub-simplex (:data:`TET_FACES`: k = 4, d = 3).
    n_points : int

    Returns
    -------
    (M·k,) int64
        Tetrahedron-major: row ``k i + f`` is sub-simplex ``f`` of tetrahedron ``i``.
    """
    tets = np.asarray(tets, dtype=np.int64)
    k, d = subsets.shape
    bits = max(int(n_points - 1).bit_length(), 1)
    if bits * d > 63:
        return simplex_keys(tets[:, subsets].reshape(-1, d), n_points)
    cols = [np.ascontiguousarray(tets[:, j]) for j in range(tets.shape[1])]
    out = np.empty((len(tets), k), dtype=np.int64)
    for f, sub in enumerate(subsets.tolist()):
        out[:, f] = _pack(_sort_network([cols[j] for j in sub]), bits)
    return out.reshape(-1)


def boundary_faces(tets: np.ndarray, n_points: int) -> np.ndarray:
    """Faces of a tetrahedral complex used by exactly one of its tetrahedra.

    Parameters
    ----------
    tets : (M, 4) int
        Positively oriented tetrahedra (flat ones oriented consistently with neighbours).
    n_points
        Number of points the ids index.

    Returns
    -------
    (F, 3) int64
        Outward-oriented boundary triangles.
    """
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    key = sub_simplex_keys(tets, TET_FACES, n_points)
    order = np.argsort(key)
    ks = key[order]
    dup = np.zeros(len(ks), dtype=bool)
    eq = ks[1:] == ks[:-1]
    dup[1:] |= eq
    dup[:-1] |= eq
    idx = np.sort(order[~dup])  # the faces used once, in (tetrahedron, face) order
    return tets[idx // 4][np.arange(len(idx))[:, None], TET_FACES[idx % 4]]
