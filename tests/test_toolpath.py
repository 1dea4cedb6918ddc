"""Toolpaths: flow model, perimeters, thin walls, infill, ordering, seams and fidelity."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from alpha_solids import alpha_solid

from fabpore import infill, medial, slicer, toolpath
from fabpore.design import load_design
from fabpore.errors import InputError
from fabpore.paths import BEAD_KINDS, Bead, LayerPlan
from fabpore.solid import Solid

W, H = 0.45, 0.2
S = W - H * (1 - math.pi / 4)


def design_solid(name: str) -> Solid:
    """The built-in design's cloud → alpha complex at α_cover (every point in a kept tet)."""
    return alpha_solid(load_design(name).parts()[0].cloud.points)


_CACHE: dict[str, tuple] = {}


def sliced(name: str):
    if name not in _CACHE:
        s = design_solid(name)
        z0, z1 = s.bounds[:, 2]
        tops, mids = slicer.layer_levels(z0, z1, layer_height=H)
        _CACHE[name] = (tops, slicer.slice_solid(s, mids), z0)
    return _CACHE[name]


def beads_of(plan: LayerPlan):
    return [b for isl in plan.islands for b in isl]


def coverage(plan: LayerPlan):
    return toolpath.bead_coverage(beads_of(plan), cap_style="round")


def iou(a, b) -> float:
    u = shapely.union(a, b).area
    return shapely.intersection(a, b).area / u if u > 0 else 1.0


def plan(region, **kw) -> LayerPlan:
    args = dict(index=0, z=H, height=H, line_width=W)
    args.update(kw)
    return toolpath.plan_layer(region, **args)


def check_contract(p: LayerPlan) -> None:
    for b in beads_of(p):
        assert b.kind in BEAD_KINDS
        assert b.xy.ndim == 2 and b.xy.shape[1] == 2 and len(b.xy) >= 2
        assert len(b.width) == (len(b.xy) if b.closed else len(b.xy) - 1)
        assert np.all(np.isfinite(b.xy)) and np.all(b.width > 0)


# --------------------------------------------------------------------------- flow model


def test_flow_model_matches_prusaslicer():
    assert toolpath.flow_spacing(0.45, 0.2) == pytest.approx(0.407080, abs=1e-6)
    assert toolpath.flow_area(0.45, 0.2) == pytest.approx(0.081416, abs=1e-6)
    # (w − h)·h + π(h/2)²
    assert toolpath.flow_area(0.45, 0.2) == pytest.approx(0.25 * 0.2 + math.pi * 0.01)


# --------------------------------------------------------------------------- perimeters


def test_square_perimeters_offsets_order_and_orientation():
    sq = shapely.box(0, 0, 20, 20)
    p = plan(sq, perimeters=3)
    check_contract(p)
    (island,) = p.islands
    kinds = [b.kind for b in island]
    assert kinds == ["inner", "inner", "outer"]  # inner loops first, outer last
    for b, d in zip(island, [W / 2 + 2 * S, W / 2 + S, W / 2], strict=True):
        assert b.closed
        x0, y0 = b.xy.min(axis=0)
        x1, y1 = b.xy.max(axis=0)
        assert (x0, y0, x1, y1) == pytest.approx((d, d, 20 - d, 20 - d), abs=1e-8)  # grid
        assert shapely.LinearRing(b.xy).is_ccw
        assert np.all(b.width == W)
    assert p.dropped_area == 0.0
    assert p.section_area == pytest.approx(400.0)
    # outer loop first
    p2 = plan(sq, perimeters=2, external_last=False)
    assert [b.kind for b in p2.islands[0]] == ["outer", "inner"]


def test_holes_run_clockwise_and_survive():
    ring = shapely.Point(0, 0).buffer(20, 64).difference(shapely.Point(0, 0).buffer(10, 64))
    p = plan(ring, perimeters=2)
    loops = [b for b in beads_of(p) if b.closed]
    assert len(loops) == 4
    ccw = [shapely.LinearRing(b.xy).is_ccw for b in loops]
    assert sorted(ccw) == [False, False, True, True]
    for b in loops:
        r = np.hypot(*b.xy.T)
        hole = not shapely.LinearRing(b.xy).is_ccw
        assert (r.min() > 10) if hole else (r.max() < 20)
    assert not coverage(p).covers(shapely.Point(0, 0))


def test_seams_aligned_nearest_random():
    sq = shapely.box(0, 0, 20, 20)
    a = plan(sq, perimeters=1, seam="aligned", seam_point=(20.0, 0.0))
    assert a.islands[0][0].xy[0] == pytest.approx([20 - W / 2, W / 2])
    r = plan(sq, perimeters=1, seam="rear")
    assert r.islands[0][0].xy[0][1] == pytest.approx(20 - W / 2)
    n = plan(sq, perimeters=1, seam="nearest", start=(0.0, 0.0))
    assert n.islands[0][0].xy[0] == pytest.approx([W / 2, W / 2])
    g1 = plan(sq, perimeters=1, seam="random", rng=np.random.default_rng(5))
    g2 = plan(sq, perimeters=1, seam="random", rng=np.random.default_rng(5))
    assert np.array_equal(g1.islands[0][0].xy, g2.islands[0][0].xy)


def test_islands_nearest_neighbour_order():
    boxes = shapely.MultiPolygon([shapely.box(x, 0, x + 5, 5) for x in (0, 40, 10, 30, 20)])
    p = plan(boxes, perimeters=1, start=(-5.0, 2.5))
    xs = [isl[0].xy[:, 0].min() for isl in p.islands]
    assert xs == sorted(xs)


# --------------------------------------------------------------------------- thin walls


@pytest.mark.parametrize("width", [0.3, 0.6, 0.8])
def test_thin_strip_is_one_bead_that_deposits_its_area(width):
    strip = shapely.box(0, 0, 20, width)
    p = plan(strip, perimeters=2)
    check_contract(p)
    thin = [b for b in beads_of(p) if b.kind == "thin"]
    assert len(thin) == 1 and not thin[0].closed
    lw = thin[0].segment_lengths
    # as wide as the strip plus what the bead's rounded sides leave out: h(1 − π/4)
    assert np.sum(lw * thin[0].width) / np.sum(lw) == pytest.approx(width + W - S, abs=0.02)
    assert np.sum(lw * toolpath.flow_area(thin[0].width, H)) == pytest.approx(
        strip.area * H, rel=0.02
    )
    assert np.sum(lw) == pytest.approx(20.0, abs=0.5)
    assert p.dropped_area == pytest.approx(0.0, abs=1e-9)
    # the rectangle of the bead's cross-section (its width less h(1 − π/4)) is the strip
    flat = [Bead(b.kind, b.xy, b.closed, b.width - (W - S)) for b in thin]
    assert iou(toolpath.bead_coverage(flat, cap_style="round"), strip) > 0.9


def test_narrower_than_bead_is_widened_and_narrower_than_min_width_dropped():
    wall = shapely.box(0, 0, 10, 0.05)
    p = plan(wall, perimeters=2)
    (b,) = beads_of(p)
    assert b.kind == "thin" and np.all(b.width == pytest.approx(0.3 * W))
    assert p.dropped_area == 0.0
    # shortened (at both ends alike) so as not to deposit more than the wall's volume
    deposit = np.sum(b.segment_lengths * toolpath.flow_area(b.width, H))
    assert deposit == pytest.approx(wall.area * H, rel=1e-6)
    assert wall.centroid.distance(shapely.LineString(b.xy).centroid) < 1e-6
    zigzag = shapely.LineString([(0, 0), (2, 1), (4, 0), (6, 1), (8, 0), (10, 1), (12, 0)])
    wall = zigzag.buffer(0.025, cap_style="flat", join_style="mitre")
    (b,) = beads_of(plan(wall, perimeters=2))  # whole segments cut at both ends alike
    deposit = np.sum(b.segment_lengths * toolpath.flow_area(b.width, H))
    assert deposit == pytest.approx(wall.area * H, rel=1e-6)
    ends = b.xy[[0, -1]]  # the mirror images of each other (x → 12 − x)
    assert ends[:, 0].sum() == pytest.approx(12, abs=0.05) and np.ptp(ends[:, 1]) < 0.05
    # a wall narrower than min_bead but wide enough for the bead's rounded sides: no cut
    wall = shapely.box(0, 0, 10, 0.1)
    (b,) = beads_of(plan(wall, perimeters=2))
    assert np.all(b.width >= 0.3 * W) and np.sum(b.segment_lengths) == pytest.approx(10, abs=0.1)
    deposit = np.sum(b.segment_lengths * toolpath.flow_area(b.width, H))
    assert deposit == pytest.approx(wall.area * H, rel=0.02)
    sliver = shapely.box(0, 0, 10, 0.01)
    p = plan(sliver, perimeters=2)
    assert p.islands == () and p.dropped_area == pytest.approx(sliver.area)
    p = plan(sliver, perimeters=2, min_width=0.005)
    assert len(beads_of(p)) == 1 and p.dropped_area == 0.0


def test_thin_walls_deposit_their_area_and_stay_on_the_wall():
    ring = (
        shapely.Point(0, 0)
        .buffer(5, quad_segs=32)
        .difference(shapely.Point(0, 0).buffer(4.5, quad_segs=32))
    )  # one bead without ends
    tee = shapely.union_all([shapely.box(-5, 0, 5, 0.5), shapely.box(-0.25, -6, 0.25, 0.25)])
    slack = (0.3 - 0.05) * W  # min_bead − min_width: what min_bead adds to the narrowest wall
    for wall in (ring, tee):  # ends and a junction
        p = plan(wall, perimeters=2)
        check_contract(p)
        beads = beads_of(p)
        assert {b.kind for b in beads} == {"thin"} and p.dropped_area == 0.0
        deposit = sum(np.sum(b.segment_lengths * toolpath.flow_area(b.width, H)) for b in beads)
        assert deposit == pytest.approx(wall.area * H, rel=0.01)
        widths = np.concatenate([b.width for b in beads])
        assert widths.min() >= 0.3 * W and widths.max() <= W + S
    cover = toolpath.bead_coverage(beads_of(plan(ring, perimeters=2)), cap_style="round")
    assert cover.difference(ring.buffer(slack / 2)).area < 1e-9


def test_a_tapering_wall_gets_a_tapering_bead():
    # straight medial axis: one simplified segment, as wide as the middle, unless split
    lens = shapely.Polygon([(0, 0), (4, 0.35), (8, 0), (4, -0.35)])
    p = plan(lens, perimeters=2)
    (b,) = beads_of(p)
    assert b.width.min() < 0.5 * b.width.max()
    deposit = np.sum(b.segment_lengths * toolpath.flow_area(b.width, H))
    assert deposit == pytest.approx(lens.area * H, rel=0.01)
    cover = toolpath.bead_coverage([b], cap_style="round")
    assert cover.difference(lens.buffer((0.3 - 0.05) * W / 2)).area < 1e-3 * lens.area


def test_wall_between_one_and_two_lines_has_one_loop_and_gap_fill():
    wall = shapely.box(0, 0, 30, 1.2)  # loop 0 fits, loop 1 does not: a gap in the middle
    p = plan(wall, perimeters=2)
    kinds = [b.kind for b in beads_of(p)]
    assert kinds.count("outer") == 1 and "thin" in kinds
    assert iou(coverage(p), wall) > 0.95


# --------------------------------------------------------------------------- degenerate


def test_degenerate_regions():
    for g in (shapely.Polygon(), shapely.MultiPolygon(), shapely.GeometryCollection()):
        p = plan(g)
        assert p.islands == () and p.section_area == 0.0 and p.dropped_area == 0.0
    tiny = shapely.box(5, 5, 5.1, 5.1)
    p = plan(tiny)
    check_contract(p)
    assert p.section_area == pytest.approx(0.01)
    assert p.dropped_area + coverage(p).intersection(tiny).area >= 0.0099
    # a zero-area triangle and an invalid bow-tie
    flat = shapely.Polygon([(0, 0), (1, 0), (2, 0)])
    assert plan(flat).islands == ()
    bow = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])
    check_contract(plan(bow, infill=0.5))
    with pytest.raises(InputError):
        plan(tiny, height=0.0)
    with pytest.raises(InputError):
        plan(tiny, infill=1.5)
    with pytest.raises(InputError):
        plan(tiny, seam="front")


# --------------------------------------------------------------------------- infill


def test_full_infill_covers_and_alternates():
    sq = shapely.box(0, 0, 20, 20)
    a = plan(sq, infill=1.0, infill_angle=45.0)
    b = plan(sq, infill=1.0, infill_angle=135.0)
    for p in (a, b):
        check_contract(p)
        assert iou(coverage(p), sq) > 0.98
    da = next(b_ for b_ in beads_of(a) if b_.kind == "infill")
    db = next(b_ for b_ in beads_of(b) if b_.kind == "infill")
    va = da.xy[1] - da.xy[0]
    vb = db.xy[1] - db.xy[0]
    assert abs(np.dot(va, vb)) < 1e-6 * np.linalg.norm(va) * np.linalg.norm(vb)
    # zigzag: a 20 mm square is one or two infill beads, not one per line
    assert len([b_ for b_ in beads_of(a) if b_.kind == "infill"]) <= 2
    # sparse infill: line count scales with density
    c = plan(sq, infill=0.25, infill_angle=0.0)
    ys = {round(float(y), 6) for b_ in beads_of(c) if b_.kind == "infill" for y in b_.xy[:, 1]}
    assert len(ys) == pytest.approx(18.0 / (S / 0.25), abs=2)


def test_solid_layers_top_and_bottom():
    sq = shapely.box(0, 0, 10, 10)
    secs = [sq] * 6
    tops = H * np.arange(1, 7)
    plans = list(
        toolpath.plan_layers(secs, tops, line_width=W, top_layers=2, bottom_layers=1, infill=0.0)
    )
    solid = ["solid" in {b.kind for b in beads_of(p)} for p in plans]
    assert solid == [True, False, False, False, True, True]
    assert [p.index for p in plans] == list(range(6))
    assert [p.height for p in plans] == pytest.approx([H] * 6)
    # pore ceilings are solid too: a hole that closes above layer 2
    holed = sq.difference(shapely.box(3, 3, 7, 7))
    secs = [holed, holed, holed, sq, sq, sq]
    plans = list(toolpath.plan_layers(secs, tops, line_width=W, top_layers=0, bottom_layers=1))
    assert "solid" in {b.kind for b in beads_of(plans[3])}
    assert "solid" not in {b.kind for b in beads_of(plans[4])}


def test_plan_layers_is_lazy():
    gen = toolpath.plan_layers([shapely.box(0, 0, 5, 5)] * 3, [0.2, 0.4, 0.6], line_width=W)
    assert next(gen).index == 0
    with pytest.raises(InputError):
        list(toolpath.plan_layers([shapely.box(0, 0, 1, 1)], [0.2, 0.4], line_width=W))


# --------------------------------------------------------------------------- fidelity


@pytest.mark.parametrize("name", ["fig3a", "fig3b"])
def test_bead_coverage_matches_section_and_keeps_pores(name):
    tops, secs, _z0 = sliced(name)
    idx = range(3, len(secs), 37)
    plans = [
        toolpath.plan_layer(secs[i], index=i, z=tops[i], height=H, line_width=W, infill=1.0)
        for i in idx
    ]
    for i, p in zip(idx, plans, strict=True):
        cov = coverage(p)
        region = secs[i]
        assert iou(cov, region) >= 0.9, (name, i)
        # every pore (hole) big enough to print around is still open in the print
        for poly in getattr(region, "geoms", [region]):
            for ring in poly.interiors:
                hole = shapely.Polygon(ring)
                if hole.buffer(-W).is_empty:
                    continue
                assert not cov.covers(hole.point_on_surface()), (name, i)
        assert p.dropped_area <= 0.01 * p.section_area


def test_thin_walled_fig5_drops_under_five_percent():
    tops, secs, z0 = sliced("fig5")
    plans = list(toolpath.plan_layers(secs, tops, z0=z0, line_width=W, perimeters=2))
    area = sum(p.section_area for p in plans)
    dropped = sum(p.dropped_area for p in plans)
    assert area > 0
    assert dropped < 0.05 * area
    assert sum(len(beads_of(p)) for p in plans) > 0
    for p in plans:
        check_contract(p)


# --------------------------------------------------------------------------- medial graph pruning


def reference_prune_and_chain(
    nodes: np.ndarray, edges: np.ndarray, prune: float, width: np.ndarray
) -> list[np.ndarray]:
    """The former implementation (scipy connected components, three passes), kept as the
    reference the segment-wise one must match exactly.

    Chain medial edges into polylines between junctions, leaf spurs removed.

    A leaf branch is a spur (to a corner) when it is shorter than ``prune`` or than the local
    width at its junction (a corner of ≥ 60° throws a spur shorter than that); three passes.

    Parameters
    ----------
    nodes : (n, 2) float64
    edges : (m, 2) int64
        Undirected, each once.
    prune : float
    width : (n,) float64

    Returns
    -------
    list of (k,) int64
        Node indices along each polyline.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(nodes)
    alive = np.ones(len(edges), dtype=bool)
    elen = np.hypot(*(nodes[edges[:, 0]] - nodes[edges[:, 1]]).T)
    for _ in range(3):
        e = edges[alive]
        deg = np.bincount(e.ravel(), minlength=n)
        chain = deg <= 2
        inner = chain[e[:, 0]] & chain[e[:, 1]]
        g = coo_matrix((np.ones(int(inner.sum())), (e[inner, 0], e[inner, 1])), shape=(n, n))
        _, comp = connected_components(g, directed=False)
        # Component stats: has a leaf, touches a junction, length, junction width.
        leaf = np.zeros(n, dtype=bool)
        np.logical_or.at(leaf, comp[deg == 1], True)
        ln = np.bincount(comp[e[inner, 0]], weights=elen[alive][inner], minlength=n)
        att = ~inner & (chain[e[:, 0]] | chain[e[:, 1]])  # chain node – junction node edges
        an = np.where(chain[e[att, 0]], e[att, 0], e[att, 1])  # the chain end
        jn = np.where(chain[e[att, 0]], e[att, 1], e[att, 0])  # the junction
        n_att = np.bincount(comp[an], minlength=n)
        ln += np.bincount(comp[an], weights=elen[alive][att], minlength=n)
        jw = np.zeros(n)
        np.maximum.at(jw, comp[an], width[jn])
        spur = leaf & (n_att == 1) & (ln < np.maximum(prune, jw))
        dead = chain & spur[comp] & (deg > 0)
        if not dead.any():
            break
        idx = np.nonzero(alive)[0]
        kill = dead[edges[idx, 0]] | dead[edges[idx, 1]]
        alive[idx[kill]] = False
    e = edges[alive]
    if len(e) == 0:
        return []
    deg = np.bincount(e.ravel(), minlength=n)
    # CSR adjacency for the walk.
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    eid = np.concatenate([np.arange(len(e)), np.arange(len(e))])
    o = np.argsort(src, kind="stable")
    src, dst, eid = src[o], dst[o], eid[o]
    ptr = np.searchsorted(src, np.arange(n + 1)).tolist()
    dstl, eidl, degl = dst.tolist(), eid.tolist(), deg.tolist()
    used = [False] * len(e)
    out: list[np.ndarray] = []

    def walk(a: int, k: int) -> list[int]:
        path = [a]
        cur = a
        while True:
            used[eidl[k]] = True
            cur = dstl[k]
            path.append(cur)
            if degl[cur] != 2:
                return path
            nk = -1
            for kk in range(ptr[cur], ptr[cur + 1]):
                if not used[eidl[kk]]:
                    nk = kk
                    break
            if nk < 0:
                return path
            k = nk

    starts = np.nonzero((deg > 0) & (deg != 2))[0].tolist()
    for a in starts:
        for k in range(ptr[a], ptr[a + 1]):
            if not used[eidl[k]]:
                out.append(np.array(walk(a, k)))
    # pure cycles
    for k0 in range(len(src)):
        if not used[eidl[k0]]:
            out.append(np.array(walk(int(src[k0]), k0)))
    return out


def medial_like_graph(rng, n_nodes: int):
    """A random graph like a medial axis: trees of degree ≤ 3 with a few cycles."""
    edges = []
    for v in range(1, n_nodes):
        u = int(rng.integers(max(0, v - 6), v))  # mostly chains, branching now and then
        edges.append((u, v))
    for _ in range(int(rng.integers(0, 4))):  # close a few cycles
        a, b = sorted(rng.choice(n_nodes, 2, replace=False).tolist())
        if (a, b) not in edges and b - a > 2:
            edges.append((a, b))
    e = np.array(edges, dtype=np.int64)
    e = e[rng.permutation(len(e))]
    flip = rng.random(len(e)) < 0.5
    e[flip] = e[flip][:, ::-1]
    perm = rng.permutation(n_nodes)  # node numbers in no particular order
    nodes = np.cumsum(rng.normal(0, 0.1, (n_nodes, 2)), axis=0)[perm]
    return nodes, perm[e], rng.uniform(0.05, 0.6, n_nodes)


@pytest.mark.parametrize("seed", range(40))
def test_prune_and_chain_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    nodes, edges, width = medial_like_graph(rng, int(rng.integers(3, 400)))
    for prune in (0.0, 0.2, 0.45, 5.0):
        got = medial._prune_and_chain(nodes, edges, prune, width)
        want = reference_prune_and_chain(nodes, edges, prune, width)
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b)


def test_prune_and_chain_medial_axes_of_shapes(monkeypatch):
    shapes = [
        shapely.box(0, 0, 20, 0.4),
        shapely.box(0, 0, 20, 0.4).union(shapely.box(9.8, 0, 10.2, 6)),  # a T
        shapely.Point(0, 0).buffer(5, 32).difference(shapely.Point(0, 0).buffer(4.6, 32)),
        shapely.Polygon([(0, 0), (10, 0.3), (20, 0), (20, 0.5), (10, 0.8), (0, 0.5)]),
    ]
    calls = []
    real = medial._prune_and_chain

    def spy(nodes, edges, prune, width):
        calls.append((nodes, edges, prune, width))
        return real(nodes, edges, prune, width)

    monkeypatch.setattr(medial, "_prune_and_chain", spy)
    for poly in shapes:
        paths = medial.medial_axis(poly, step=W / 4, prune=W, min_width=0.01)
        assert paths and all(len(xy) >= 2 and len(wd) == len(xy) for xy, wd in paths)
    monkeypatch.undo()
    for nodes, edges, prune, width in calls:
        got = real(nodes, edges, prune, width)
        want = reference_prune_and_chain(nodes, edges, prune, width)
        assert [p.tolist() for p in got] == [p.tolist() for p in want]
    # the ring's axis comes out as one closed polyline (a cycle: first node = last)
    ring_paths = medial.medial_axis(shapes[2], step=W / 4, prune=W)
    assert len(ring_paths) == 1
    xy, _ = ring_paths[0]
    assert np.allclose(xy[0], xy[-1])
    assert np.hypot(*xy.T) == pytest.approx(4.8, abs=0.02)


def test_smoothing_cancels_the_alternation_of_medial_nodes():
    zig = np.array([[0, 0], [1, 0.1], [2, -0.1], [3, 0.1], [4, -0.1], [5, 0]], dtype=float)
    ring = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 65)[:-1]])
    ring[::2] *= 1.01  # every other node out: alternates
    nodes = np.vstack([zig, ring])
    cyc = np.r_[np.arange(6, 6 + 64), 6]
    a, b = medial._smooth(nodes, [np.arange(6), cyc])
    assert np.array_equal(a[[0, -1]], zig[[0, -1]])  # open ends (and junctions) stay
    assert np.allclose(a[2:4, 1], 0.0)  # an alternation between fixed ends is cancelled
    assert np.array_equal(b[0], b[-1])  # a cycle stays closed, its closing node smoothed too
    r = np.hypot(*b.T)
    assert np.ptp(r) < 1e-4 and 1.0 < r.mean() < 1.005  # round (was 0.01), a little inside


def test_a_medial_cycle_smaller_than_the_resolution_is_no_error():
    # a ring 0.02 mm wide around a 0.01 mm hole: its medial axis is a cycle 0.03 mm across,
    # which simplification at 0.05 mm collapsed to one point twice — GEOS's segmentize raised
    from fabpore.paths import PlanContext
    from fabpore.thinwall import medial_beads

    w = 0.45
    s = toolpath.flow_spacing(w, H)
    ctx = PlanContext(
        w=w, h=H, s=s, wmin=0.0225, wbead=0.135, wmax=w + s, seam="aligned", seam_point=None,
        rng=np.random.default_rng(0), res=0.05, external_last=True,
    )  # fmt: skip
    ring = shapely.Point(0, 0).buffer(0.025, 16).difference(shapely.Point(0, 0).buffer(0.005, 16))
    assert medial_beads(shapely.multipolygons([ring]), ctx, widen=0.0, kind="thin") == []
    strip = shapely.box(0, 0, 5, 0.3)  # and a part beside it still gets its bead
    (b,) = medial_beads(shapely.multipolygons([ring, strip]), ctx, widen=0.0, kind="thin")
    assert np.sum(b.segment_lengths) > 4.0


def test_sliver_far_thinner_than_the_line_is_one_bead_along_it():
    # a part of fig5's layer 10 (2.4 mm × 0.047 mm): sampled at w/4 its medial axis came in
    # seven pieces, two of them printed as 0.15 mm specks
    sliver = shapely.from_wkt(
        "POLYGON ((128.82049 117.0877, 130.16215 115.08997, 130.0601 115.32598,"
        " 128.71845 117.32371, 128.82049 117.0877))"
    )
    p = plan(sliver, perimeters=2)
    (b,) = beads_of(p)
    assert b.kind == "thin" and p.dropped_area == 0.0
    deposit = np.sum(b.segment_lengths * toolpath.flow_area(b.width, H))
    assert deposit == pytest.approx(sliver.area * H, rel=1e-6)  # shortened to its volume
    assert np.sum(b.segment_lengths) > 1.0  # along the sliver, not a speck
    axis = shapely.LineString([(128.77, 117.21), (130.11, 115.21)])  # the sliver's centre line
    assert shapely.hausdorff_distance(shapely.LineString(b.xy), axis) < 0.7


def test_thin_wall_beads_are_smooth():
    tops, secs, _z0 = sliced("fig5")
    turn = length = 0.0
    for i in range(2, len(secs), 5):
        p = plan(secs[i], index=i, z=tops[i])
        for b in beads_of(p):
            if b.kind != "thin" or len(b.xy) < 3:
                continue
            d = np.diff(b.xy, axis=0)
            seg = np.hypot(*d.T)
            u = d / seg[:, None]
            turn += float(np.sum(np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1, 1))))
            length += float(seg.sum())
    # fig5's walls bend gently (r ≈ 20 mm): zigzagging medial nodes turned them 6.9 rad/mm
    assert length > 100 and turn / length < 0.5


# --------------------------------------------------------------------------- infill chaining


def reference_chain_lines(
    a: np.ndarray,
    b: np.ndarray,
    line: np.ndarray,
    spacing: float,
    width: float,
    kind: str,
    inside: object,
) -> list[Bead]:
    """The former implementation (distances to every free end of three scan lines per step),
    kept as the reference the candidate lists must match exactly.

    Chain segments (a_i → b_i) on scan lines ``line_i`` into zigzag beads.

    From the end of the current bead, the nearest free segment end on the same or a
    neighbouring scan line is appended when it is within two spacings and the connector stays
    inside the region; otherwise a new bead starts at the nearest free segment.
    """
    n = len(a)
    used = np.zeros(n, dtype=bool)
    by_line: dict[int, list[int]] = {}
    for i, k in enumerate(line.tolist()):
        by_line.setdefault(k, []).append(i)
    beads = []
    link = 2.0 * spacing
    cur = 0
    while True:
        path = [a[cur], b[cur]]
        used[cur] = True
        k = int(line[cur])
        while True:
            cand = [i for kk in (k - 1, k, k + 1) for i in by_line.get(kk, ()) if not used[i]]
            if not cand:
                break
            c = np.array(cand)
            end = path[-1]
            da = np.hypot(*(a[c] - end).T)
            db = np.hypot(*(b[c] - end).T)
            ia, ib = int(np.argmin(da)), int(np.argmin(db))
            if da[ia] <= db[ib]:
                j, dist, flip = int(c[ia]), da[ia], False
            else:
                j, dist, flip = int(c[ib]), db[ib], True
            if dist > link:
                break
            p, q = (b[j], a[j]) if flip else (a[j], b[j])
            if dist > 1e-9 and not inside.covers(shapely.LineString([end, p])):
                break
            path += [p, q]
            used[j] = True
            k = int(line[j])
        xy = np.array(path)
        beads.append(Bead(kind, xy, False, np.full(len(xy) - 1, width)))
        free = np.nonzero(~used)[0]
        if len(free) == 0:
            break
        end = path[-1]
        dist = np.minimum(np.hypot(*(a[free] - end).T), np.hypot(*(b[free] - end).T))
        cur = int(free[np.argmin(dist)])
    return beads


@pytest.mark.parametrize("seed", range(6))
def test_chain_lines_matches_the_reference(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    r = rng.uniform(6, 12, len(th))
    star = shapely.Polygon(np.c_[r * np.cos(th), r * np.sin(th)])
    holes = shapely.union_all([shapely.Point(rng.uniform(-4, 4, 2)).buffer(1.2) for _ in range(3)])
    region = star.difference(holes)
    calls = []
    real = infill._chain_lines

    def spy(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(infill, "_chain_lines", spy)
    plan(
        region, infill=float(rng.choice([0.15, 0.5, 1.0])), infill_angle=float(rng.uniform(0, 180))
    )
    monkeypatch.undo()
    assert calls
    for args in calls:
        got, want = real(*args), reference_chain_lines(*args)
        assert len(got) == len(want)
        for g, w_ in zip(got, want, strict=True):
            assert np.array_equal(g.xy, w_.xy) and np.array_equal(g.width, w_.width)


def test_beads_go_to_the_island_holding_them_or_the_nearest():
    a, b = shapely.box(0, 0, 10, 10), shapely.box(20, 0, 30, 10)
    xy = np.array([[25.0, 5.0], [5.0, 5.0], [10.0, 5.0], [14.0, 5.0], [16.0, 5.0], [50.0, 0.0]])
    # inside b, inside a, on a's edge, outside both (nearer a, nearer b, far right)
    assert toolpath._owners([a, b], xy).tolist() == [1, 0, 0, 0, 1, 1]
    assert toolpath._owners([a, b], np.zeros((0, 2))).tolist() == []


@pytest.mark.parametrize("seam", ["aligned", "rear"])
@pytest.mark.parametrize("seed", range(6))
def test_ordering_by_table_is_the_stepwise_walk(seam, seed):
    from fabpore import ordering
    from fabpore.paths import PlanContext

    rng = np.random.default_rng(seed)
    group = []
    for _ in range(int(rng.integers(2, 40))):
        c = rng.uniform(0, 50, 2)
        if rng.random() < 0.5:  # a loop (a jittered polygon), else an open path
            k = int(rng.integers(3, 30))
            t = np.sort(rng.uniform(0, 2 * np.pi, k))
            xy = c + rng.uniform(0.5, 3, (k, 1)) * np.c_[np.cos(t), np.sin(t)]
            group.append(Bead("inner", xy, True, rng.uniform(0.3, 0.6, k)))
        else:
            k = int(rng.integers(2, 8))
            xy = c + np.cumsum(rng.normal(0, 1, (k, 2)), axis=0)
            group.append(Bead("thin", xy, False, rng.uniform(0.1, 0.8, k - 1)))
    ctx = PlanContext(
        w=W, h=H, s=toolpath.flow_spacing(W, H), wmin=0.02, wbead=0.13, wmax=0.85, seam=seam,
        seam_point=(25.0, 80.0) if seam == "aligned" else None, rng=np.random.default_rng(0),
        res=0.0125, external_last=True,
    )  # fmt: skip
    pos = rng.uniform(0, 50, 2)
    fast, end_fast = ordering._order_by_table(group, pos, ctx)
    slow, end_slow = ordering._order_stepwise(group, pos, ctx)
    assert len(fast) == len(slow) == len(group)
    for a, b in zip(fast, slow, strict=True):
        assert a.kind == b.kind and a.closed == b.closed
        assert np.array_equal(a.xy, b.xy) and np.array_equal(a.width, b.width)
    assert np.array_equal(end_fast, end_slow)
    placed, _ = ordering.order_group(group, pos, ctx)  # which takes the table
    assert all(np.array_equal(a.xy, b.xy) for a, b in zip(placed, fast, strict=True))


@pytest.mark.parametrize("seam", ["aligned", "rear", "nearest", "random"])
@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("start", [None, (3.0, -40.0)])
def test_a_group_of_one_bead_is_ordered_as_the_stepwise_walk_orders_it(seam, closed, start):
    from fabpore import ordering
    from fabpore.paths import PlanContext

    rng = np.random.default_rng(7)
    k = 17
    if closed:
        t = np.sort(rng.uniform(0, 2 * np.pi, k))
        xy = rng.uniform(0.5, 3, (k, 1)) * np.c_[np.cos(t), np.sin(t)]
        bead = Bead("outer", xy, True, rng.uniform(0.3, 0.6, k))
    else:
        xy = np.cumsum(rng.normal(0, 1, (k, 2)), axis=0)
        bead = Bead("thin", xy, False, rng.uniform(0.1, 0.8, k - 1))

    def ctx():  # a fresh generator each: random seams draw from it
        return PlanContext(
            w=W, h=H, s=toolpath.flow_spacing(W, H), wmin=0.02, wbead=0.13, wmax=0.85,
            seam=seam, seam_point=(25.0, 80.0) if seam != "rear" else None,
            rng=np.random.default_rng(1), res=0.0125, external_last=True,
        )  # fmt: skip

    pos = None if start is None else np.array(start)
    got, end = ordering.order_group([bead], pos, ctx())
    want, end_want = ordering._order_stepwise([bead], pos, ctx())
    assert len(got) == 1 and got[0].closed == closed
    assert np.array_equal(got[0].xy, want[0].xy) and np.array_equal(got[0].width, want[0].width)
    assert np.array_equal(end, end_want)
    if closed and seam in ("aligned", "rear"):  # the seam moved the loop's start
        assert not np.array_equal(got[0].xy, bead.xy)


# --------------------------------------------------------------------------- batches of layers


def same_plans(a: LayerPlan, b: LayerPlan) -> bool:
    """Bit for bit: the same beads (kind, vertices, widths) in the same order, same totals."""
    if (a.index, a.z, a.height, a.section_area, a.dropped_area) != (
        b.index,
        b.z,
        b.height,
        b.section_area,
        b.dropped_area,
    ):
        return False
    if len(a.islands) != len(b.islands):
        return False
    for ia, ib in zip(a.islands, b.islands, strict=True):
        if len(ia) != len(ib):
            return False
        for x, y in zip(ia, ib, strict=True):
            if (x.kind, x.closed) != (y.kind, y.closed):
                return False
            if not (np.array_equal(x.xy, y.xy) and np.array_equal(x.width, y.width)):
                return False
    return True


def one_layer_at_a_time(secs, tops, z0, kw, first, last=None):
    """Layers first … last − 1 planned with plan_layer in turn, as plan_layers did before it
    batched the narrow features (the first from no position; the solid look-ups see all)."""
    # the thicknesses plan_layers gives its layers (rounded: see LAYER_HEIGHT_DECIMALS)
    heights = np.round(np.diff(tops, prepend=z0), toolpath.LAYER_HEIGHT_DECIMALS)
    rng = np.random.default_rng(3)
    pos = None
    tb = (kw.get("top_layers", 0), kw.get("bottom_layers", 0))
    regions = toolpath._Regions(secs)
    out = []
    for i in range(first, len(secs) if last is None else last):
        solid = None
        if any(tb) and not secs[i].is_empty:
            solid = toolpath._solid_region(regions, i, *tb)
        full = solid is not None and solid.area() >= regions[i].area() * (1 - 1e-9)
        want = toolpath.plan_layer(
            secs[i],
            index=i,
            z=float(tops[i]),
            height=float(heights[i]),
            line_width=W,
            perimeters=kw.get("perimeters", 2),
            infill=kw.get("infill", 0.0),
            infill_angle=45.0 + 90.0 * (i % 2),
            solid_infill=bool(full),
            solid_region=None if full else solid,
            seam=kw.get("seam", "aligned"),
            rng=rng,
            start=pos,
        )
        out.append(want)
        end = toolpath.plan_end(want)
        pos = end if end is not None else pos
    return out


def test_plan_layers_from_start_to_stop_plans_those_and_looks_at_the_others():
    tops, secs, z0 = sliced("fig3a")
    secs, tops = list(secs[:40]), tops[:40]
    kw = dict(infill=0.3, top_layers=2, bottom_layers=2)
    got = list(
        toolpath.plan_layers(secs, tops, z0=z0, line_width=W, seed=3, start=9, stop=33, **kw)
    )
    assert [p.index for p in got] == list(range(9, 33))
    want = one_layer_at_a_time(secs, tops, z0, kw, 9, 33)
    assert all(same_plans(a, b) for a, b in zip(got, want, strict=True))
    with pytest.raises(InputError, match="start"):
        list(toolpath.plan_layers(secs, tops, line_width=W, start=-1))


@pytest.mark.parametrize(
    ("name", "kw"),
    [
        ("fig5", dict(perimeters=3)),  # thin walls everywhere, two gaps per layer
        ("fig6", dict(seam="random")),
        ("fig3a", dict(infill=0.3, top_layers=2, bottom_layers=2)),
    ],
)
def test_plan_layers_in_batches_is_plan_layer_one_at_a_time(name, kw):
    tops, secs, z0 = sliced(name)
    secs = list(secs[:40])
    tops = tops[:40]
    secs[5] = shapely.Polygon()  # an empty layer inside a batch
    got = list(toolpath.plan_layers(secs, tops, z0=z0, line_width=W, seed=3, **kw))
    assert len(secs) > toolpath.TOOLPATH_BATCH_LAYERS  # several batches, one partial
    want = one_layer_at_a_time(secs, tops, z0, kw, 0)
    assert len(got) == len(want) and all(same_plans(a, b) for a, b in zip(got, want, strict=True))
    assert sum(b.kind == "thin" for p in got for b in beads_of(p)) > 0
    # stop: the first layers alone, the same as in the whole run
    part = list(toolpath.plan_layers(secs, tops, z0=z0, line_width=W, seed=3, stop=7, **kw))
    assert len(part) == 7 and all(same_plans(a, b) for a, b in zip(part, got, strict=False))


def test_medial_axes_of_groups_are_each_groups_own_even_where_they_coincide():
    strip = shapely.box(0, 0, 5, 0.3)
    ring = shapely.Point(0, 0).buffer(2.0, 32).difference(shapely.Point(0, 0).buffer(1.7, 32))
    tee = shapely.union(shapely.box(0, 0, 4, 0.4), shapely.box(1.8, 0, 2.2, 3))
    # the same polygon in two groups (a deterministic cloud's identical layers), an empty group
    groups = [strip, shapely.multipolygons([ring, strip]), strip, shapely.Polygon(), tee]
    got = medial.medial_axes(np.array(groups, dtype=object), step=W / 4, prune=W)
    for g, paths in zip(groups, got, strict=True):
        want = medial.medial_axis(g, step=W / 4, prune=W) if not g.is_empty else []
        assert len(paths) == len(want)
        for (x, wx), (y, wy) in zip(paths, want, strict=True):
            assert np.array_equal(x, y) and np.array_equal(wx, wy)
    assert got[0] and got[4]


def test_thin_walls_of_coinciding_groups_are_each_groups_own():
    from fabpore.paths import PlanContext
    from fabpore.thinwall import thin_walls, thin_walls_groups

    ctx = PlanContext(
        w=W, h=H, s=S, wmin=0.0225, wbead=0.135, wmax=W + S, seam="aligned", seam_point=None,
        rng=np.random.default_rng(0), res=0.0125, external_last=True,
    )  # fmt: skip
    a = np.array(
        [shapely.box(0, 0, 5, 0.3), shapely.box(0, 1, 0.8, 1.1), shapely.box(3, 3, 3.01, 9)]
    )
    b = np.array([shapely.box(0, 0, 5, 0.25), shapely.box(6, 0, 6.6, 2)])  # overlaps a's first
    groups = [a, b, np.empty(0, dtype=object), a]
    got = thin_walls_groups(groups, ctx, opened=[False, True, False, False])
    for g, opened, (beads, dropped) in zip(groups, [False, True, False, False], got, strict=True):
        want, want_drop = thin_walls(g, ctx, opened=opened)
        assert dropped == want_drop and len(beads) == len(want)
        for x, y in zip(beads, want, strict=True):
            assert np.array_equal(x.xy, y.xy) and np.array_equal(x.width, y.width)
    assert got[0][0] and got[0][1] > 0  # beads, and the 0.01 mm sliver dropped


@pytest.mark.parametrize("where", ["prepare", "narrow"])
def test_a_geos_failure_in_a_batch_comes_after_the_layers_before_it(monkeypatch, where):
    # the pipeline names the layer planning failed on by the plans it received before the
    # error: a batch must not swallow them, whichever phase fails
    import shapely.errors

    tops, secs, z0 = sliced("fig5")
    bad = toolpath.TOOLPATH_BATCH_LAYERS // 2 + 1  # inside the first batch
    real_prepare, real_narrow = toolpath._prepare_layer, toolpath._narrow_beads

    def prepare(region, **kw):
        if where == "prepare" and kw["index"] == bad:
            raise shapely.errors.GEOSException("TopologyException: side location conflict")
        return real_prepare(region, **kw)

    def narrow(layers):
        if where == "narrow" and any(lay.index == bad for lay in layers):
            raise shapely.errors.GEOSException("TopologyException: side location conflict")
        return real_narrow(layers)

    monkeypatch.setattr(toolpath, "_prepare_layer", prepare)
    monkeypatch.setattr(toolpath, "_narrow_beads", narrow)
    got = []
    with pytest.raises(shapely.errors.GEOSException):
        for p in toolpath.plan_layers(secs, tops, z0=z0, line_width=W):
            got.append(p)
    assert [p.index for p in got] == list(range(bad))
    monkeypatch.undo()
    want = list(toolpath.plan_layers(secs, tops, z0=z0, line_width=W, stop=bad))
    assert all(same_plans(a, b) for a, b in zip(got, want, strict=True))


def test_layers_of_one_nominal_height_share_one_narrow_feature_pass(monkeypatch):
    # tops a layer height apart differ by that height to an ulp or two; rounded to the
    # picometre, the thicknesses (and so the layers' settings) are equal, and a batch's thin
    # walls and gaps are one pass, not one per ulp
    tops = 0.2 + 0.2 * np.arange(20)
    raw = np.diff(tops, prepend=0.0)
    assert len(np.unique(raw[1:])) > 1  # the noise this is about
    calls = []
    real = toolpath.thin_walls_groups

    def counting(groups, ctx, **kw):
        calls.append(len(groups))
        return real(groups, ctx, **kw)

    monkeypatch.setattr(toolpath, "thin_walls_groups", counting)
    ring = shapely.Point(0, 0).buffer(5.0, 64).difference(shapely.Point(0, 0).buffer(4.3, 64))
    plans = list(toolpath.plan_layers([ring] * len(tops), tops, line_width=W))
    assert calls == [len(tops)]  # one pass for the batch (the first layer is 0.2 thick too)
    assert {p.height for p in plans} == {0.2}
