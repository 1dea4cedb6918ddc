"""The toolpath stage's own geometric searches, against scipy's: GEOS Delaunay triangles for the
medial axis (``medial._delaunay``) and the fixed-radius pair search that chains infill
lines (``infill._close_pairs``). Both replace ``scipy.spatial`` in the planning workers."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import Delaunay, cKDTree

from fabpore import infill, medial


def triangle_set(simplices: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(t) for t in np.sort(simplices, axis=1).tolist()}


def delaunay_ids(geom: shapely.Geometry, pts: np.ndarray) -> np.ndarray:
    """GEOS's triangles as indices into pts, the way medial_axis finds them."""
    return medial._Vertices(pts).ids(medial._delaunay(geom))


@pytest.mark.parametrize("seed", range(6))
def test_delaunay_is_qhulls_on_points_in_general_position(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.random((int(rng.integers(4, 600)), 2)) * rng.uniform(0.1, 50)
    simplices = delaunay_ids(shapely.multipoints(pts), pts)
    pairs = medial._neighbours(simplices, len(pts))
    q = Delaunay(pts)
    assert triangle_set(simplices) == triangle_set(q.simplices)
    # neighbours: the same pairs of triangles as Qhull's, once each, sorted
    index = {t: i for i, t in enumerate(map(tuple, np.sort(simplices, axis=1).tolist()))}
    qi = np.array([index[t] for t in map(tuple, np.sort(q.simplices, axis=1).tolist())])
    want = {
        (min(qi[t], qi[u]), max(qi[t], qi[u]))
        for t, row in enumerate(q.neighbors.tolist())
        for u in row
        if u >= 0
    }
    assert {tuple(p) for p in pairs.tolist()} == want
    assert len(pairs) == len(want)
    assert (pairs[:, 0] < pairs[:, 1]).all()
    assert (np.lexsort((pairs[:, 1], pairs[:, 0])) == np.arange(len(pairs))).all()
    # among a subset of the triangles: the pairs of that subset, in its own indices
    sub = np.nonzero(rng.random(len(simplices)) < 0.5)[0]
    got = {tuple(sub[p]) for p in medial._neighbours(simplices[sub], len(pts)).tolist()}
    assert got == {p for p in want if p[0] in set(sub) and p[1] in set(sub)}


def test_delaunay_maps_repeated_points_to_the_first_and_refuses_no_area() -> None:
    square = shapely.Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    pts = shapely.get_coordinates(square.exterior)  # the first vertex twice (closed ring)
    simplices = delaunay_ids(square, pts)
    assert len(simplices) == 2 and simplices.max() <= 3
    assert medial._neighbours(simplices, len(pts)).tolist() == [[0, 1]]
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    assert medial._delaunay(shapely.multipoints(line)).shape == (0, 3, 2)
    assert medial._neighbours(np.empty((0, 3), dtype=np.int64), 4).shape == (0, 2)


def test_medial_axis_of_a_strip_runs_along_its_centre() -> None:
    strip = shapely.box(0.0, 0.0, 10.0, 0.4)
    paths = medial.medial_axis(strip, step=0.1, prune=0.45)
    assert len(paths) == 1
    xy, width = paths[0]
    assert np.ptp(xy[:, 0]) > 9.0
    assert np.allclose(xy[:, 1], 0.2, atol=1e-9)
    assert np.allclose(width[1:-1], 0.4, rtol=0.05)


@pytest.mark.parametrize("seed", range(8))
def test_close_pairs_are_cKDTrees(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 400))
    pts = rng.random((n, 2)) * rng.uniform(0.1, 20)
    if seed % 2:
        pts = np.round(pts, 1)  # repeated points and ties
    r = float(rng.uniform(0.05, 3.0))
    got = infill._close_pairs(pts, r)
    want = cKDTree(pts).query_pairs(r, output_type="ndarray") if n else np.empty((0, 2))
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)) if n else None

    def clear(pairs: np.ndarray) -> set[tuple[int, int]]:  # away from the rounding at r
        return {(i, j) for i, j in pairs.tolist() if abs(d[i, j] - r) > 1e-12}

    assert len({tuple(p) for p in got.tolist()}) == len(got)
    assert (got[:, 0] < got[:, 1]).all()
    if n:
        assert clear(got) == clear(want)
        brute = np.argwhere(np.triu(d <= r - 1e-12, k=1))
        assert clear(brute) <= clear(got)
