"""Alpha complexes built in the tests themselves, independently of :mod:`fabpore.hull`, so the
slicer and toolpath tests do not rest on the code the solids tests check."""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from fabpore.solid import Solid


def circumradii(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(M,) circumradius of each tet (inf for flat ones)."""
    p = P[T]
    a = p[:, 1:] - p[:, :1]
    rhs = 0.5 * np.sum(a * a, axis=2)
    det = np.linalg.det(a)
    ok = np.abs(det) > 1e-12
    c = np.zeros((len(T), 3))
    c[ok] = np.linalg.solve(a[ok], rhs[ok][..., None])[..., 0]
    R = np.linalg.norm(c, axis=1)
    R[~ok] = np.inf
    return R


def alpha_solid(P: np.ndarray, alpha: float | None = None) -> Solid:
    """Delaunay tets of *P* (N, 3) with circumradius ≤ α; α None = α_cover (every point covered)."""
    T = Delaunay(P).simplices.astype(np.int64)
    rad = circumradii(P, T)
    if alpha is None:
        mins = np.full(len(P), np.inf)
        for k in range(4):
            np.minimum.at(mins, T[:, k], rad)
        alpha = float(mins.max())
    return Solid(P, T[rad <= alpha], "concave", alpha)
