"""The solid: a set of tetrahedra over the cloud's points. The tetrahedra are the truth.

Meshes, slices and metrics are all derived from a :class:`Solid`. Convex hulls and
alpha complexes (:mod:`fabpore.hull`) both produce one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
    """

    points: np.ndarray
    tets: np.ndarray
    kind: str
    alpha: float | None = None
    name: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def tet_volumes(self) -> np.ndarray:
        """(M,) float64: volume of each tetrahedron (mm³)."""
        p = self.points[self.tets]
        d = np.einsum(
            "ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]
        )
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
