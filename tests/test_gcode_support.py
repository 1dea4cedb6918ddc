"""Hand-made layer plans and solids for the G-code tests (no slicer needed)."""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import Delaunay

from fabpore.paths import Bead, LayerPlan
from fabpore.solid import Solid


def circle(cx: float, cy: float, r: float, n: int = 72) -> np.ndarray:
    """(n, 2) vertices of a CCW circle."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.c_[cx + r * np.cos(t), cy + r * np.sin(t)]


def ring_plans(
    layers: int = 5,
    *,
    h: float = 0.2,
    w: float = 0.45,
    centre: tuple[float, float] = (100.0, 100.0),
    r_in: float = 10.0,
    r_out: float = 20.0,
    islands: int = 1,
) -> list[LayerPlan]:
    """Plans for a stack of rings: outer loop, hole loop and an infill stroke per island.

    With *islands* = 2 a second ring 50 mm to the right (a travel across open space).
    """
    plans = []
    for k in range(layers):
        regions, isl = [], []
        for i in range(islands):
            cx, cy = centre[0] + 50.0 * i, centre[1]
            regions.append(shapely.Polygon(circle(cx, cy, r_out), [circle(cx, cy, r_in)[::-1]]))
            n = 72
            isl.append(
                (
                    Bead("inner", circle(cx, cy, r_in + w / 2)[::-1], True, np.full(n, w)),
                    Bead("outer", circle(cx, cy, r_out - w / 2), True, np.full(n, w)),
                    Bead(
                        "infill",
                        np.array([[cx + 12.0, cy], [cx + 17.0, cy], [cx + 17.0, cy + 1.0]]),
                        False,
                        np.array([w, 0.6 * w]),
                    ),
                )
            )
        region = shapely.union_all(regions)
        plans.append(
            LayerPlan(k, h * (k + 1), h, region, tuple(isl), float(region.area), 0.0 if k else 0.5)
        )
    return plans


def ring_solid(
    *, r_in: float = 10.0, r_out: float = 20.0, z0: float = 5.0, z1: float = 15.0, n: int = 48
) -> Solid:
    """A tetrahedral ring: scipy Delaunay of two cylinders of points, the bore's tets dropped."""
    rng = np.random.default_rng(0)  # a little jitter: no cospherical points, no flat tets
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    pts = []
    for z in (z0, z1):
        for r in (r_in, r_out):
            tt = t + rng.uniform(-1e-3, 1e-3, n)
            pts.append(np.c_[r * np.cos(tt), r * np.sin(tt), z + rng.uniform(-1e-3, 1e-3, n)])
    p = np.vstack(pts)
    tets = Delaunay(p).simplices
    c = p[tets].mean(axis=1)
    keep = np.hypot(c[:, 0], c[:, 1]) > r_in * np.cos(np.pi / n) + 1e-9
    tets = tets[keep]
    q = p[tets]
    det = np.einsum("ij,ij->i", np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), q[:, 3] - q[:, 0])
    tets[det < 0] = tets[det < 0][:, [0, 2, 1, 3]]
    return Solid(
        points=p + np.array([60.0, 70.0, 0.0]), tets=tets, kind="concave", alpha=5.0, name="ring"
    )
