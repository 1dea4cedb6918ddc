"""Clipper 2 offsets and booleans (fabpore.offset), against shapely (GEOS)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from fabpore import offset
from fabpore.errors import GeometryError

GRID = 1e-8  # Clipper 2's grid in manifold3d, mm


def as_shapely(r):
    parts, _ = offset.polygons(r)
    return shapely.union_all(parts)


def test_round_trip_orientation_and_areas():
    sq = shapely.box(0, 0, 20, 20).difference(shapely.box(5, 5, 15, 15))
    cw = shapely.orient_polygons(sq, exterior_cw=True)  # input orientation does not matter
    for g in (sq, cw):
        r = offset.region(g)
        assert r.area() == pytest.approx(300.0)
        assert shapely.symmetric_difference(as_shapely(r), sq).area < 1e-12
        (contour, c_hole), (hole, h_hole) = sorted(offset.rings(r), key=lambda t: t[1])
        assert not c_hole and h_hole
        assert shapely.LinearRing(contour).is_ccw and not shapely.LinearRing(hole).is_ccw
        assert len(contour) == 4 and len(hole) == 4  # no repeated closing vertex
    # several islands, a GeometryCollection with a line in it (left out), empty input
    gc = shapely.GeometryCollection(
        [shapely.box(0, 0, 1, 1), shapely.LineString([(5, 5), (6, 6)]), shapely.box(2, 0, 3, 1)]
    )
    assert offset.region(gc).area() == pytest.approx(2.0)
    assert len(offset.region(gc).decompose()) == 2
    assert offset.region(shapely.Polygon()).is_empty()
    assert offset.polygons(offset.empty())[0].size == 0 and offset.rings(offset.empty()) == []


def test_mitre_and_round_offsets_match_geos():
    sq = shapely.box(0, 0, 20, 10)
    for d in (0.3, -0.3, -2.0):
        got = as_shapely(offset.offset(offset.region(sq), d))
        want = sq.buffer(d, join_style="mitre", mitre_limit=3.0)
        assert shapely.symmetric_difference(got, want).area < 1e-6
    # round joins: 12 segments a turn, as GEOS's quad_segs = 3
    got = as_shapely(offset.offset(offset.region(sq), 1.0, "round"))
    want = sq.buffer(1.0, quad_segs=3)
    assert abs(got.area - want.area) < 0.01 * (want.area - sq.area)
    assert shapely.get_num_coordinates(got) - 1 == shapely.get_num_coordinates(want) - 1
    # an offset that swallows the whole region is empty
    assert offset.offset(offset.region(sq), -5.0).is_empty()


def test_opening_cuts_a_neck_narrower_than_twice_the_radius():
    dumbbell = shapely.union_all(
        [shapely.box(0, 0, 4, 4), shapely.box(4, 1.8, 8, 2.2), shapely.box(8, 0, 12, 4)]
    )  # a neck 0.4 wide
    opened = offset.opening(offset.region(dumbbell), 0.25)
    parts, _ = offset.polygons(opened)
    assert len(parts) == 2
    assert shapely.area(parts) == pytest.approx([16.0, 16.0], abs=1e-6)  # mitre keeps corners
    assert len(offset.polygons(offset.opening(offset.region(dumbbell), 0.15))[0]) == 1


def test_difference_matches_shapely_with_holes_and_islands():
    a = shapely.Point(0, 0).buffer(10, 32).difference(shapely.Point(0, 0).buffer(4, 32))
    a = a.union(shapely.box(20, -2, 30, 2))  # a second island
    b = shapely.box(-12, -1, 12, 1).union(shapely.box(24, -3, 26, 3))
    got = offset.region(a) - offset.region(b)
    want = a.difference(b)
    assert shapely.symmetric_difference(as_shapely(got), want).area < 1e-6
    parts, lost = offset.polygons(got)
    assert len(parts) == len(shapely.get_parts(want)) and lost == 0.0
    assert shapely.area(parts).sum() == pytest.approx(want.area)
    assert shapely.is_valid(parts).all()


def test_polygons_drop_slivers_fill_tiny_holes_and_report_the_area():
    big = shapely.box(0, 0, 10, 10).difference(shapely.box(4, 4, 4.001, 4.001))
    sliver = shapely.box(20, 0, 30, 1e-5)
    parts, lost = offset.polygons(offset.region(shapely.union_all([big, sliver])), min_area=1e-3)
    assert len(parts) == 1 and len(parts[0].interiors) == 0  # the tiny hole is filled
    assert parts[0].area == pytest.approx(100.0)
    assert lost == pytest.approx(1e-4, rel=1e-3)
    # a real hole stays with its contour
    holed = shapely.box(0, 0, 10, 10).difference(shapely.box(2, 2, 8, 8))
    parts, lost = offset.polygons(offset.region(shapely.union_all([holed, sliver])), min_area=1e-3)
    assert len(parts) == 1 and len(parts[0].interiors) == 1
    assert parts[0].area == pytest.approx(64.0)


def test_difference_of_nearly_equal_regions_gives_valid_polygons():
    # A section and a slightly smaller copy that shares most of its boundary, with parts left
    # over that touch at a vertex.
    sec = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    inner = shapely.Polygon([(0, 0), (10, 0), (10, 10), (5, 5), (0, 10)])
    touching = shapely.MultiPolygon([shapely.box(20, 0, 22, 2), shapely.box(22, 2, 24, 4)])
    a = shapely.union_all([sec, touching])
    b = shapely.union_all([inner, shapely.box(20.5, 0.5, 21.5, 1.5)])
    got, lost = offset.polygons(offset.region(a) - offset.region(b), min_area=1e-6)
    assert shapely.is_valid(got).all() and lost == 0.0
    assert shapely.symmetric_difference(shapely.union_all(got), a.difference(b)).area < 1e-6
    # a ring-shaped part whose hole touches its contour: contour less hole, not the contour
    ring = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(5, 0), (9, 5), (5, 9), (1, 5)]])
    got, _ = offset.polygons(offset.region(ring))
    assert shapely.is_valid(got).all()
    assert shapely.union_all(got).area == pytest.approx(ring.area)


def test_rings_are_simplified_within_the_tolerance():
    disc = shapely.Point(0, 0).buffer(10, quad_segs=256)
    ((xy, hole),) = offset.rings(offset.region(disc), 0.0125)
    assert not hole and 16 < len(xy) < shapely.get_num_coordinates(disc) // 4
    # every vertex still on the circle, every edge within the tolerance of it
    r = np.hypot(*xy.T)
    assert np.abs(r - 10.0).max() < 1e-4
    mid = 0.5 * (xy + np.roll(xy, -1, axis=0))
    assert 10.0 - np.hypot(*mid.T).min() < 0.0125 + GRID


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # shapely, on the NaN
@pytest.mark.parametrize("bad", [3e9, np.inf, np.nan])
def test_coordinates_beyond_the_grid_or_not_finite_are_refused(bad):
    poly = shapely.Polygon([(0, 0), (bad, 0), (bad, 1), (0, 1)])
    with pytest.raises(GeometryError, match="offset"):
        offset.region(poly)
