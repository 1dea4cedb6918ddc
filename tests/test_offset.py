"""Clipper differences (fabpore.offset) and the toolpath's use of them, against shapely."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from fabpore import offset, toolpath
from fabpore.errors import GeometryError


def region(*geoms):
    return offset.from_polygons([p for g in geoms for p in shapely.get_parts(g)])


def as_shapely(reg):
    parts, _, _ = offset.split(reg)
    return shapely.union_all(offset.to_shapely(parts))


def test_round_trip_orientation_and_areas():
    sq = shapely.box(0, 0, 20, 20).difference(shapely.box(5, 5, 15, 15))
    cw = shapely.orient_polygons(sq, exterior_cw=True)  # input orientation does not matter
    for g in (sq, cw):
        r = region(g)
        a = offset.path_areas(r)
        assert sorted(a) == pytest.approx([-100.0, 400.0])
        back = as_shapely(r)
        assert back.equals(sq)
    # coordinates land on the grid: 1/SCALE mm
    (p,) = region(shapely.box(0.1, 0.2, 0.3, 0.4))
    assert np.array(p).max() / offset.SCALE == pytest.approx(0.4, abs=1 / offset.SCALE)


def test_difference_matches_shapely_with_holes_and_islands():
    a = shapely.Point(0, 0).buffer(10, 32).difference(shapely.Point(0, 0).buffer(4, 32))
    a = a.union(shapely.box(20, -2, 30, 2))  # a second island
    b = shapely.box(-12, -1, 12, 1).union(shapely.box(24, -3, 26, 3))
    got = as_shapely(offset.difference(region(a), region(b)))
    want = a.difference(b)
    assert shapely.symmetric_difference(got, want).area < 1e-7  # the grid: 2.3e-10 mm
    parts, areas, _ = offset.split(offset.difference(region(a), region(b)))
    assert len(parts) == len(shapely.get_parts(want))
    assert areas.sum() == pytest.approx(want.area)
    assert offset.difference(region(a), []) == region(a)
    assert offset.difference([], region(b)) == []


def test_split_drops_slivers_and_tiny_holes_and_reports_them():
    big = shapely.box(0, 0, 10, 10).difference(shapely.box(4, 4, 4.001, 4.001))
    sliver = shapely.box(20, 0, 30, 1e-5)
    parts, areas, lost = offset.split(region(big, sliver), min_area=1e-3)
    assert len(parts) == 1 and len(parts[0]) == 1  # the tiny hole is filled
    assert areas == pytest.approx([100.0])
    assert lost == pytest.approx(1e-4, rel=1e-4)  # 1e-5 mm wide: rounding shows
    # a real hole stays with its contour
    holed = shapely.box(0, 0, 10, 10).difference(shapely.box(2, 2, 8, 8))
    parts, areas, lost = offset.split(region(holed, sliver), min_area=1e-3)
    assert [len(p) for p in parts] == [2] and areas == pytest.approx([64.0])


def test_out_of_range_coordinates_are_refused():
    with pytest.raises(GeometryError):
        offset.from_polygons([shapely.box(0, 0, 3e9, 1)])


def test_toolpath_difference_of_nearly_equal_regions_is_valid_and_exact():
    # A section and a slightly smaller copy that shares most of its boundary, with a part left
    # over that touches itself at a vertex (Clipper's output is not strictly simple).
    sec = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    inner = shapely.Polygon([(0, 0), (10, 0), (10, 10), (5, 5), (0, 10)])
    touching = shapely.MultiPolygon(
        [shapely.box(20, 0, 22, 2), shapely.box(22, 2, 24, 4)]
    )  # two squares meeting at a corner
    a = shapely.union_all([sec, touching])
    b = shapely.union_all([inner, shapely.box(20.5, 0.5, 21.5, 1.5)])
    got, lost = toolpath._difference(a, b, 1e-6)
    assert shapely.is_valid(got).all()
    assert shapely.symmetric_difference(shapely.union_all(got), a.difference(b)).area < 1e-9
    assert lost == 0.0
    # a ring-shaped part whose hole touches its contour: contour less hole, not the contour
    ring = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(5, 0), (9, 5), (5, 9), (1, 5)]])
    got, _ = toolpath._difference(ring, shapely.Polygon(), 1e-6)
    assert shapely.union_all(got).area == pytest.approx(ring.area)


def test_toolpath_difference_falls_back_to_shapely_beyond_clippers_range():
    a = shapely.box(0, 0, 3e9, 10)
    b = shapely.box(0, 0, 3e9, 5)
    got, _ = toolpath._difference(a, b, 1e-6)
    assert shapely.union_all(got).area == pytest.approx(a.difference(b).area)
