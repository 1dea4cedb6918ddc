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
        p = self.points[self.tets]
        d = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
        return np.abs(d) / 6.0

    @property
    def volume(self) -> float:
        """Exact volume: the sum of the tetrahedra (mm³)."""
        return float(self.tet_volumes.sum())

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max corner of the points used by the tetrahedra."""
        if len(self.tets) == 0:
            return np.zeros((2, 3))
        used = self.points[np.unique(self.tets)]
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
    s = np.sort(np.asarray(rows, dtype=np.int64), axis=1)
    d = s.shape[1]
    bits = max(int(n_points - 1).bit_length(), 1)
    if bits * d <= 63:
        key = s[:, 0].copy()
        for j in range(1, d):
            key = (key << bits) | s[:, j]
        return key
    _, inv = np.unique(s, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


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
    faces = tets[:, TET_FACES].reshape(-1, 3)
    key = simplex_keys(faces, n_points)
    order = np.argsort(key)
    ks = key[order]
    dup = np.zeros(len(ks), dtype=bool)
    eq = ks[1:] == ks[:-1]
    dup[1:] |= eq
    dup[:-1] |= eq
    once = np.zeros(len(ks), dtype=bool)
    once[order] = ~dup
    return faces[once]
