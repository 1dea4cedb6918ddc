"""Betti numbers, checked against independent computations.

* GF(2) simplicial homology by column reduction of the boundary matrices of the closure of
  the tetrahedra (b_k = dim C_k − rank ∂_k − rank ∂_{k+1}), on known shapes;
* b2 by counting the bounded components of the complement in the full Delaunay
  tetrahedralisation (non-kept tetrahedra joined across shared faces), on random clouds.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

import fabpore
from fabpore.hull import alpha_complex, tet_geometry
from fabpore.solid import TET_FACES
from fabpore.topology import betti, betti_of


def _rank_gf2(columns: list[int]) -> int:
    """Rank over GF(2) of a matrix given as one int bitmask per column (pivot reduction)."""
    pivots: dict[int, int] = {}
    rank = 0
    for col in columns:
        while col:
            low = col.bit_length() - 1
            if low not in pivots:
                pivots[low] = col
                rank += 1
                break
            col ^= pivots[low]
    return rank


def gf2_betti(tets: np.ndarray) -> tuple[int, int, int]:
    """(b0, b1, b2) of the closure of *tets* by linear algebra over GF(2)."""
    tets = [tuple(sorted(t)) for t in tets.tolist()]
    faces = sorted({f for t in tets for f in itertools.combinations(t, 3)})
    edges = sorted({e for f in faces for e in itertools.combinations(f, 2)})
    verts = sorted({v for e in edges for v in e})
    vi = {v: i for i, v in enumerate(verts)}
    ei = {e: i for i, e in enumerate(edges)}
    fi = {f: i for i, f in enumerate(faces)}
    d1 = [(1 << vi[a]) | (1 << vi[b]) for a, b in edges]
    d2 = [sum(1 << ei[e] for e in itertools.combinations(f, 2)) for f in faces]
    d3 = [sum(1 << fi[f] for f in itertools.combinations(t, 3)) for t in tets]
    r1, r2, r3 = _rank_gf2(d1), _rank_gf2(d2), _rank_gf2(d3)
    return (len(verts) - r1, len(edges) - r1 - r2, len(faces) - r2 - r3)


def complement_b2(points: np.ndarray, alpha: float) -> int:
    """Bounded components of R³ minus the alpha complex, from the full Delaunay."""
    d = Delaunay(points - points.mean(axis=0))
    s, nb = d.simplices, d.neighbors
    radius, _, _ = tet_geometry(points, s)
    kept = radius <= alpha
    m = len(s)
    rows, cols = [], []
    for j in range(4):
        a = np.flatnonzero(~kept & (nb[:, j] >= 0))
        a = a[~kept[nb[a, j]]]
        rows.append(a)
        cols.append(nb[a, j])
        h = np.flatnonzero(~kept & (nb[:, j] < 0))
        rows.append(h)
        cols.append(np.full(len(h), m))
    r, c = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(len(r)), (r, c)), shape=(m + 1, m + 1))
    _, lab = connected_components(g, directed=False)
    return len(np.unique(np.r_[lab[:m][~kept], lab[m]])) - 1


def _sphere_points(rng, n, r0, r1):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    r = (rng.uniform(r0**3, r1**3, n)) ** (1 / 3)
    return v * r[:, None]


def _torus_points(rng, n, big=10.0, small=3.0):
    out = []
    while len(out) < n:
        p = rng.uniform([-13, -13, -3], [13, 13, 3])
        if (np.hypot(p[0], p[1]) - big) ** 2 + p[2] ** 2 <= small**2:
            out.append(p)
    return np.array(out)


@pytest.mark.parametrize(
    ("shape", "expected"),
    [("ball", (1, 0, 0)), ("ring", (1, 1, 0)), ("shell", (1, 0, 1))],
)
def test_known_shapes_against_gf2_homology(shape, expected):
    rng = np.random.default_rng(7)
    if shape == "ball":
        pts, alpha = _sphere_points(rng, 150, 0.0, 10.0), 30.0
    elif shape == "ring":
        pts, alpha = _torus_points(rng, 300), 3.0
    else:
        pts, alpha = _sphere_points(rng, 300, 6.0, 10.0), 4.0
    solid = alpha_complex(pts, alpha, slabs=1)
    got = betti(solid)
    assert got == gf2_betti(solid.complex_tets)
    assert got == expected


def test_random_clouds_against_complement_and_gf2():
    for name in ("fig3a", "fig3b", "fig5"):
        design = fabpore.load_design(name)
        for t in range(4):
            pts = design.cloud(realization=t).points
            solid = alpha_complex(pts)
            b = betti(solid)
            assert b[2] == complement_b2(pts, solid.alpha), (name, t)
            if t < 2:
                assert b == gf2_betti(solid.complex_tets), (name, t)


def test_pinches_edge_and_vertex():
    pts = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]],
        dtype=float,
    )
    # two tetrahedra meeting at one vertex (0)
    t = np.array([[0, 1, 2, 3], [0, 4, 5, 6]])
    t[1, 2], t[1, 3] = t[1, 3], t[1, 2]  # positively oriented
    from fabpore.hull import _orient

    t = _orient(pts, t)
    assert betti_of(pts, t) == (1, 0, 0) == gf2_betti(t)
    # a ring of tetrahedra closing on itself makes a tunnel
    ring_pts = []
    for k in range(8):
        a = 2 * np.pi * k / 8
        ring_pts += [[5 * np.cos(a), 5 * np.sin(a), 0], [6 * np.cos(a), 6 * np.sin(a), 0]]
        ring_pts += [[5.5 * np.cos(a), 5.5 * np.sin(a), 1]]
    rp = np.array(ring_pts)
    tets = []
    for k in range(8):
        i, j = 3 * k, 3 * ((k + 1) % 8)
        tets += [[i, i + 1, i + 2, j], [i + 1, i + 2, j, j + 1], [i + 2, j, j + 1, j + 2]]
    tt = _orient(rp, np.array(tets))
    assert betti_of(rp, tt) == gf2_betti(tt) == (1, 1, 0)


def test_tet_faces_are_outward():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    f = np.array([0, 1, 2, 3])[TET_FACES]
    p = pts[f]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    centroid = pts.mean(axis=0)
    assert (np.einsum("ij,ij->i", normals, p[:, 0] - centroid) > 0).all()


def test_betti_and_umbrellas_are_the_same_on_either_graph_code(monkeypatch):
    """Small graphs go to fabpore.graph (no scipy.sparse import), large ones to scipy: the
    labels, and so the Betti numbers and the fans of the mesh repair, must not depend on it."""
    from fabpore import topology
    from fabpore.mesh import manifold_surface
    from fabpore.model import build_solids

    solids = [s for name in ("fig3a", "fig6") for s in build_solids(fabpore.load_design(name))]

    def run() -> list:
        out = []
        for s in solids:
            verts, faces, split = manifold_surface(s.points, s.boundary_faces)
            out.append((betti(s), split, verts.tobytes(), faces.tobytes()))
        return out

    used: list[bool] = []

    def choose(numpy: bool):
        def decide(edges: int) -> bool:
            used.append(numpy)
            return numpy

        return decide

    monkeypatch.setattr(topology, "_numpy_graph", choose(True))
    with_numpy = run()
    monkeypatch.setattr(topology, "_numpy_graph", choose(False))
    with_scipy = run()
    assert with_numpy == with_scipy
    assert True in used and False in used  # both ran
