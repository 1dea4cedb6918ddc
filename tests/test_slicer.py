"""Slicing: layer heights and exact sections of tetrahedral solids (faces method vs tets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from alpha_solids import alpha_solid
from scipy.spatial import Delaunay

from fabpore import slicer
from fabpore.errors import InputError
from fabpore.solid import Solid

# --------------------------------------------------------------------------- builders


def ring_solid(seed=0, *, n=50, heights=None, r=(20.0, 40.0), alpha=None, center=(100.0, 100.0)):
    """Stochastic layered rings → alpha complex (alpha None: α_cover, every point covered)."""
    rng = np.random.default_rng(seed)
    heights = np.arange(5.0, 51.0, 5.0) if heights is None else np.asarray(heights, float)
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = []
    for z in heights:
        rr = rng.uniform(*r, n)
        pts.append(np.c_[center[0] + rr * np.cos(th), center[1] + rr * np.sin(th), np.full(n, z)])
    return alpha_solid(np.vstack(pts), alpha)


def extrude(xy: np.ndarray, tris: np.ndarray, zs) -> Solid:
    """Extrude a 2D triangulation through heights zs; conforming 3-tet split of each prism."""
    zs = np.asarray(zs, float)
    n = len(xy)
    P = np.vstack([np.c_[xy, np.full(n, z)] for z in zs])
    tets = []
    for k in range(len(zs) - 1):
        for t in np.sort(tris, axis=1):
            a, b, c = t + k * n
            a2, b2, c2 = a + n, b + n, c + n
            tets += [[a, b, c, c2], [a, b, b2, c2], [a, a2, b2, c2]]
    return Solid(P, np.array(tets, dtype=np.int64), "concave")


def grid_solid(cells, zs=(0.0, 1.0, 2.0)) -> Solid:
    """Unit cells (i, j) of a 2D grid, extruded: shares vertices so edges can be non-manifold."""
    m = 1 + max(max(i, j) for i, j in cells)
    gx, gy = np.meshgrid(np.arange(m + 1.0), np.arange(m + 1.0), indexing="ij")
    xy = np.c_[gx.ravel(), gy.ravel()]

    def vid(i, j):
        return i * (m + 1) + j

    tris = []
    for i, j in cells:
        a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
        tris += [[a, b, c], [a, c, d]]
    return extrude(xy, np.array(tris), zs)


def annulus_solid(r_in=10.0, r_out=20.0, n=32, zs=(0.0, 4.0, 10.0)) -> Solid:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    xy = np.vstack(
        [np.c_[r_in * np.cos(th), r_in * np.sin(th)], np.c_[r_out * np.cos(th), r_out * np.sin(th)]]
    )
    tris = []
    for i in range(n):
        j = (i + 1) % n
        tris += [[i, j, n + j], [i, n + j, n + i]]
    return extrude(xy, np.array(tris), zs)


def ngon_area(r, n):
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def holes(g) -> int:
    return sum(len(p.interiors) for p in getattr(g, "geoms", [g]))


def parts(g) -> int:
    return 0 if g.is_empty else len(getattr(g, "geoms", [g]))


# --------------------------------------------------------------------------- layer_levels


def test_levels_exact_count_and_mids():
    tops, mids = slicer.layer_levels(0.0, 45.0, layer_height=0.2)
    assert len(tops) == 225
    assert tops[-1] == 45.0
    assert np.allclose(np.diff(tops), 0.2)
    assert np.allclose(mids, tops - 0.1)


def test_levels_first_layer_and_partial_top():
    tops, mids = slicer.layer_levels(5.0, 6.0, layer_height=0.3, first_layer_height=0.25)
    # 0.25 + 0.3·2 = 0.85, remainder 0.15 ≥ half a layer: own layer of 0.15.
    assert np.allclose(tops, [5.25, 5.55, 5.85, 6.0])
    assert np.allclose(np.diff(tops, prepend=5.0), [0.25, 0.3, 0.3, 0.15])
    assert np.allclose(mids, [5.125, 5.4, 5.7, 5.925])
    # remainder 0.05 < half a layer: merged into the last layer.
    tops, _ = slicer.layer_levels(0.0, 0.65, layer_height=0.2)
    assert np.allclose(tops, [0.2, 0.4, 0.65])


def test_levels_degenerate():
    t, m = slicer.layer_levels(1.0, 1.0, layer_height=0.2)
    assert len(t) == len(m) == 0
    t, m = slicer.layer_levels(0.0, 0.05, layer_height=0.2, first_layer_height=0.3)
    assert np.allclose(t, [0.05]) and np.allclose(m, [0.025])
    with pytest.raises(InputError):
        slicer.layer_levels(0.0, 1.0, layer_height=0.0)


def test_nudge_moves_off_vertex_heights():
    z = slicer.nudge_levels(np.array([1.0, 1.5, 2.0]), np.array([1.0, 2.0]), 1e-6)
    assert z[1] == 1.5
    assert abs(z[0] - 1.0) >= 1e-6 and abs(z[2] - 2.0) >= 1e-6


# --------------------------------------------------------------------------- known shapes


@pytest.mark.parametrize("method", ["faces", "tets"])
def test_cube_convex_hull_section_is_the_square(method):
    rng = np.random.default_rng(3)
    corners = np.array([[x, y, z] for x in (0, 10) for y in (0, 10) for z in (0, 10)], float)
    P = np.vstack([corners, rng.uniform(0.5, 9.5, (40, 3))])
    s = Solid(P, Delaunay(P).simplices.astype(np.int64), "convex")
    secs = slicer.slice_solid(s, [0.1, 3.3, 5.0, 9.9], method=method)
    for g in secs:
        assert g.geom_type == "Polygon" and g.is_valid
        assert g.area == pytest.approx(100.0, rel=1e-12)
        assert g.exterior.is_ccw
        assert shapely.equals(g, shapely.box(0, 0, 10, 10))


@pytest.mark.parametrize("method", ["faces", "tets"])
def test_annulus_has_its_bore(method):
    s = annulus_solid()
    secs = slicer.slice_solid(s, [0.5, 4.0, 9.0], method=method)  # 4.0 is a vertex height
    want = ngon_area(20, 32) - ngon_area(10, 32)
    for g in secs:
        assert g.geom_type == "Polygon" and g.is_valid
        assert holes(g) == 1
        assert g.area == pytest.approx(want, rel=1e-12)
        if method == "faces":
            assert g.exterior.is_ccw and not g.interiors[0].is_ccw


def test_outside_the_solid_is_empty():
    s = annulus_solid()
    secs = slicer.slice_solid(s, [-1.0, 11.0])
    assert all(g.is_empty and g.geom_type == "Polygon" for g in secs)
    # heights that no tetrahedron reaches (a planning task's, above the part): an empty
    # sub-complex, not a crash
    for zs in ([11.0], [11.0, 12.0], [-2.0, -1.0]):
        assert all(g.is_empty for g in slicer.slice_solid(s, zs))
    assert slicer.slice_solid(s, []) == []
    empty = Solid(np.zeros((0, 3)), np.zeros((0, 4), dtype=np.int64), "concave")
    assert slicer.slice_solid(empty, [1.0])[0].is_empty


# --------------------------------------------------------------------------- non-manifold


NON_MANIFOLD = {
    # two squares touching at a corner (a vertical edge shared by 4 boundary faces)
    "corner": [(0, 0), (1, 1)],
    # a ring of cells whose bore touches the outside at one point (pinched annulus)
    "pinched": [(0, 0), (1, 0), (2, 0), (0, 1), (0, 2), (1, 2), (2, 1)],
    # a 3x3 block minus two diagonal cells: a hole touching the outside corner-to-corner
    "band": [(0, 0), (1, 0), (2, 0), (0, 1), (2, 1), (0, 2), (1, 2), (3, 3), (3, 2), (2, 3)],
    # a checkerboard: many non-manifold edges at once
    "checker": [(i, j) for i in range(4) for j in range(4) if (i + j) % 2 == 0],
}


@pytest.mark.parametrize("name", sorted(NON_MANIFOLD))
def test_non_manifold_edges_give_valid_exact_sections(name):
    cells = NON_MANIFOLD[name]
    s = grid_solid(cells)
    faces = slicer.slice_solid(s, [0.5, 1.5], method="faces")
    tets = slicer.slice_solid(s, [0.5, 1.5], method="tets")
    for f, t in zip(faces, tets, strict=True):
        assert f.is_valid and t.is_valid
        assert f.area == pytest.approx(len(cells), rel=1e-12)
        assert shapely.symmetric_difference(f, t).area < 1e-9
    if name == "corner":
        assert parts(faces[0]) == 2
    if name == "pinched":
        # the bore survives: the union of the cells does not cover the centre cell
        assert not faces[0].covers(shapely.Point(1.5, 1.5))


# --------------------------------------------------------------------------- stochastic rings


@pytest.mark.parametrize(
    "kw",
    [
        dict(seed=0),  # fig3a-like, α_cover
        dict(seed=1, alpha=7.4),
        dict(seed=2, r=(20.0, 21.0), heights=np.arange(10.0, 15.5, 1.0)),  # fig5-like thin ring
    ],
    ids=["fig3a-cover", "fig3a-7.4", "fig5"],
)
def test_faces_method_equals_tet_method(kw):
    s = ring_solid(**kw)
    z0, z1 = s.bounds[:, 2]
    _, mids = slicer.layer_levels(z0, z1, layer_height=0.2)
    faces = slicer.slice_solid(s, mids, method="faces")
    tets = slicer.slice_solid(s, mids, method="tets")
    total = sum(t.area for t in tets)
    assert total > 0
    sym = sum(shapely.symmetric_difference(f, t).area for f, t in zip(faces, tets, strict=True))
    assert sym <= 1e-9 * total
    assert all(f.is_valid for f in faces)
    # Σ section area × layer height ≈ the exact volume (midpoint rule)
    dz = np.diff(np.r_[z0, mids + 0.1])
    assert np.sum([f.area for f in faces] * dz) == pytest.approx(s.volume, rel=0.02)


def test_pores_show_as_holes():
    s = ring_solid(seed=0)
    z0, z1 = s.bounds[:, 2]
    _, mids = slicer.layer_levels(z0, z1, layer_height=0.2)
    secs = slicer.slice_solid(s, mids)
    # the central axis stays hollow; most layers have the bore (and pores) as holes
    assert not any(g.covers(shapely.Point(100.0, 100.0)) for g in secs)
    assert sum(holes(g) >= 1 for g in secs) >= len(secs) // 2


def test_unsorted_heights_keep_their_order():
    s = annulus_solid()
    a = slicer.slice_solid(s, [9.0, 0.5, -3.0])
    assert not a[0].is_empty and not a[1].is_empty and a[2].is_empty


def test_slicing_in_chunks_reuses_the_solid_and_gives_the_same_sections():
    s = ring_solid(seed=0)
    z0, z1 = s.bounds[:, 2]
    _, mids = slicer.layer_levels(z0, z1, layer_height=0.2)
    whole = slicer.slice_solid(s, mids)
    prep = slicer._PREPARED[s]
    assert prep.has_structure and prep.structure is not None
    parts = [g for k in range(0, len(mids), 7) for g in slicer.slice_solid(s, mids[k : k + 7])]
    assert slicer._PREPARED[s] is prep  # computed once for the solid
    assert len(parts) == len(whole)
    assert all(shapely.equals_exact(a, b, 0.0) for a, b in zip(parts, whole, strict=True))
    # a chunk's layers reach few of the tetrahedra: their own boundary is cut, not the solid's
    sel = (prep.tet_zmax >= mids[7:14].min()) & (prep.tet_zmin <= mids[7:14].max())
    assert sel.mean() < slicer.SLICE_SUBCOMPLEX_FRACTION
    # another solid with the same arrays' values is prepared on its own, and goes with it
    other = Solid(s.points.copy(), s.tets.copy(), kind=s.kind)
    slicer.slice_solid(other, mids[:3])
    assert slicer._PREPARED[other] is not prep
    n = len(slicer._PREPARED)
    del other
    import gc

    gc.collect()
    assert len(slicer._PREPARED) == n - 1


@pytest.mark.parametrize("name", sorted(NON_MANIFOLD))
def test_a_sub_complex_boundary_slices_like_the_whole_at_non_manifold_edges(name):
    # layer by layer, each slice cuts only the tetrahedra of its own storey (and those of the
    # neighbouring storeys, touching at the shared vertices' heights)
    s = grid_solid(NON_MANIFOLD[name], zs=np.arange(7.0))
    mids = np.arange(0.25, 6.0, 0.5)
    whole = slicer.slice_solid(s, mids)
    for z, w in zip(mids, whole, strict=True):
        (one,) = slicer.slice_solid(s, [z])
        assert shapely.equals_exact(one, w, 0.0)
        # cut by the faces method on the sub-complex (not redone by the tets method)
        sub = slicer._structure(slicer._PREPARED[s], np.array([z]))
        assert sub is not None and len(sub[0]) < len(slicer._PREPARED[s].structure[0])
        assert one.area == pytest.approx(len(NON_MANIFOLD[name]), rel=1e-12)


PRISM = """name = "prism"
[[cloud]]
shape = "polygon"
center = [100.0, 100.0]
n = 15
vertices = [[80, 80], [125, 82], [100, 120]]
heights = { start = 0.5, step = 0.5, count = 3 }
[hull]
kind = "concave"
alpha = { scale = 3 }
"""


def test_degenerate_cloud_whose_tet_sections_do_not_tile_slices_to_the_whole_triangle(tmp_path):
    # A deterministic polygon cloud (the same 45 points, 15 on each straight edge, in every
    # layer): rounding leaves its tet sections "incorrectly noded" for GEOS's coverage union,
    # and the faces method's rings self-intersect. The section is still the triangle.
    from fabpore.design import load_design
    from fabpore.model import build_solids

    path = tmp_path / "prism.toml"
    path.write_text(PRISM)
    (solid,) = build_solids(load_design(path))
    z0, z1 = solid.bounds[:, 2]
    _, mids = slicer.layer_levels(z0, z1, layer_height=0.2)
    assert len(mids) == 5
    for method in ("faces", "tets"):
        for g in slicer.slice_solid(solid, mids, method=method):
            assert g.is_valid and g.geom_type == "Polygon" and not g.interiors
            assert g.area == pytest.approx(880.0, abs=1e-6)  # |(45, 2) × (20, 40)| / 2


# --------------------------------------------------------------------------- rings to polygons


def _split_walk_reference(xy, keys):
    """The split point by point: a stack, and a loop off it at each key seen on it."""
    loops, stack, stack_k, where = [], [], [], {}
    for p, k in zip(xy, keys.tolist(), strict=True):
        if k in where:
            i = where[k]
            loops.append(np.array(stack[i:]))
            for kk in stack_k[i + 1 :]:
                where.pop(kk, None)
            del stack[i + 1 :], stack_k[i + 1 :]
        else:
            where[k] = len(stack)
            stack.append(p)
            stack_k.append(k)
    if stack:
        loops.append(np.array(stack))
    return [lp for lp in loops if len(lp) >= 3]


@pytest.mark.parametrize("seed", range(40))
def test_split_walk_is_the_point_by_point_stack(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    keys = rng.integers(0, max(1, n // int(rng.integers(1, 5))), n)  # many repeats, or few
    xy = rng.random((n, 2))
    got = slicer._split_walk(xy, keys)
    want = _split_walk_reference(xy, keys)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(g, w)


def nested_annuli() -> Solid:
    """Two tubes, the small one standing in the bore of the large one (and a third beside)."""
    parts_ = [annulus_solid(10.0, 20.0), annulus_solid(3.0, 6.0)]
    far = annulus_solid(2.0, 4.0)
    parts_.append(Solid(far.points + np.array([50.0, 0.0, 0.0]), far.tets, "concave"))
    pts, tets, n = [], [], 0
    for p in parts_:
        pts.append(p.points)
        tets.append(p.tets + n)
        n += len(p.points)
    return Solid(np.vstack(pts), np.vstack(tets), "concave")


def test_holes_go_to_the_smallest_shell_that_holds_them():
    s = nested_annuli()
    # check=False: a wrong owner must show here, not be mended by the tets method
    (sec,) = slicer.slice_solid(s, [2.0], method="faces", check=False)
    (ref,) = slicer.slice_solid(s, [2.0], method="tets")
    assert sec.is_valid and parts(sec) == 3 and holes(sec) == 3
    assert shapely.symmetric_difference(sec, ref).area < 1e-9
    want = ngon_area(20, 32) - ngon_area(10, 32) + ngon_area(6, 32) - ngon_area(3, 32)
    want += ngon_area(4, 32) - ngon_area(2, 32)
    assert sec.area == pytest.approx(want, rel=1e-12)
    for p in sec.geoms:  # each part is a tube: one hole, centred in it
        assert len(p.interiors) == 1
        c = shapely.Polygon(p.interiors[0]).centroid
        assert p.exterior.centroid.distance(c) < 1e-9


# --------------------------------------------------------------------------- regions for planning


@pytest.mark.parametrize("name", ["fig3a", "nonmanifold"])
def test_slice_regions_are_the_sections_as_clipper_regions(name):
    # the planning's sections: the same polygons as slice_solid's, each with its Clipper region
    # (the same area, no symmetric difference), or None where the plane misses the solid
    s = ring_solid(seed=0) if name == "fig3a" else grid_solid(NON_MANIFOLD["checker"])
    z0, z1 = s.bounds[:, 2]
    _, mids = slicer.layer_levels(z0 - 1.0, z1 + 1.0, layer_height=0.2)
    plain = slicer.slice_solid(s, mids)
    secs, regs = slicer.slice_regions(s, mids)
    assert len(secs) == len(regs) == len(mids)
    assert sum(r is not None for r in regs) >= len(mids) - 12  # all but the planes outside
    for g, p, r in zip(secs, plain, regs, strict=True):
        assert shapely.equals_exact(g, p, tolerance=0.0)
        if r is None:
            assert g.is_empty
            continue
        from fabpore import offset

        back = shapely.union_all(offset.polygons(r)[0])
        assert r.area() == pytest.approx(g.area, rel=1e-9)
        assert shapely.symmetric_difference(back, g).area <= 1e-8 * g.area  # Clipper's grid


def test_region_check_redoes_a_layer_with_a_hole_outside_its_contour_or_crossing_rings():
    # layer 0: a square with a hole inside (good); layer 1: the hole outside its contour (an
    # orphan: even-odd makes it a second filled square); layer 2: two squares that cross
    sq = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    hole = np.array([[1, 1], [1, 2], [2, 2], [2, 1]], dtype=float)  # clockwise
    far = hole + 10.0
    moved = sq + 2.0
    rings = [sq, hole, sq, far, sq, moved]
    lens = np.array([len(r) for r in rings])
    coords = np.concatenate(rings)
    ra = np.array([16.0, -1.0, 16.0, -1.0, 16.0, 16.0])
    rl = np.array([0, 0, 1, 1, 2, 2])
    order = np.array([2, 0, 1])  # sorted plane k is original layer order[k]
    bad: set[int] = set()
    regions = [None, None, None]
    slicer._region_check(coords, lens, ra, rl, order, bad, regions, True)
    assert bad == {0, 1}  # sorted planes 1 and 2 are original layers 0 and 1
    assert regions[2] is not None and regions[2].area() == pytest.approx(15.0)
    assert regions[0] is None and regions[1] is None
    # without the check every layer gets its region
    bad2: set[int] = set()
    regions2 = [None, None, None]
    slicer._region_check(coords, lens, ra, rl, order, bad2, regions2, False)
    assert not bad2 and all(r is not None for r in regions2)


def test_prepared_orients_drops_flat_and_ranges_every_tetrahedron():
    """Mixed orientations and a flat tetrahedron: the kept ones positive, in order, with their
    z range; an already oriented array comes back as it is (no copy)."""
    from fabpore.solid import signed_det

    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 10, (40, 3))
    tets = Delaunay(pts).simplices.astype(np.int64)
    flip = rng.random(len(tets)) < 0.5
    mixed = tets.copy()
    mixed[flip, 2], mixed[flip, 3] = tets[flip, 3], tets[flip, 2]
    pts = np.vstack([pts, [[0, 0, 5], [1, 0, 5], [0, 1, 5], [1, 1, 5]]])  # a flat one
    mixed = np.vstack([mixed, [[40, 41, 42, 43]]])
    out = slicer._oriented_tets(pts, mixed)
    assert len(out) == len(tets)
    assert (signed_det(pts, out) > 0).all()
    assert (np.sort(out, axis=1) == np.sort(tets, axis=1)).all()  # same tetrahedra, same order
    assert slicer._oriented_tets(pts, out) is out
    lo, hi = slicer._tet_z_range(pts[:, 2], out)
    assert (lo == pts[out, 2].min(axis=1)).all() and (hi == pts[out, 2].max(axis=1)).all()


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_sort_rows_is_numpys_row_sort(d):
    from fabpore.solid import sort_rows

    rows = np.random.default_rng(d).integers(0, 9, (500, d))  # ties included
    assert (sort_rows(rows) == np.sort(rows, axis=1)).all()
