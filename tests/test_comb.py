"""Combing (``travel = "comb"``): travels routed inside the part instead of across its pores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from fabpore.comb import CombRegion, comb_travels
from fabpore.gcodeio import parse_gcode, read_gcode

W = 0.45


def comb_region(section, margin: float = 0.25 * W) -> CombRegion:
    parts = np.asarray(shapely.get_parts(section.buffer(-margin, join_style="mitre")))
    return CombRegion(parts, section)


def route(section, p, q, **kw):
    """The full route p → q (with its ends), or None."""
    got = comb_travels(
        section, comb_region(section), np.array([p], float), np.array([q], float),
        reach=kw.get("reach", W), tol=kw.get("tol", 0.05),
    )[0]  # fmt: skip
    return None if got is None else np.vstack([p, got, q])


def length(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


SQUARE_HOLE = shapely.Polygon(
    [(0, 0), (30, 0), (30, 30), (0, 30)], [[(10, 10), (10, 20), (20, 20), (20, 10)]]
)


def test_a_travel_across_a_hole_goes_round_it_taut() -> None:
    p, q = (5.0, 14.0), (25.0, 16.0)  # the straight line crosses the hole
    assert not SQUARE_HOLE.covers(shapely.LineString([p, q]))
    r = route(SQUARE_HOLE, p, q)
    assert r is not None
    assert SQUARE_HOLE.covers(shapely.LineString(r))
    # round the hole's nearer side (y < 10 or y > 20): over two of its corners, pulled taut
    m = 0.25 * W
    assert np.all((r[1:-1, 1] <= 10 - m + 0.06) | (r[1:-1, 1] >= 20 + m - 0.06))
    assert 2 <= len(r) - 2 <= 3
    taut = np.hypot(5, 4) + 10 + np.hypot(5, 6)  # the shortest way round (margin aside)
    assert taut < length(r) < taut + 1.0
    # every route vertex keeps the margin's half clear of the hole
    assert shapely.distance(SQUARE_HOLE.interiors[0], shapely.points(r[1:-1])).min() >= m / 2


def test_routes_keep_inside_a_concave_outline() -> None:
    u = shapely.Polygon(
        [(0, 0), (30, 0), (30, 30), (20, 30), (20, 10), (10, 10), (10, 30), (0, 30)]
    )
    p, q = (5.0, 25.0), (25.0, 25.0)  # from one arm of the U to the other
    r = route(u, p, q)
    assert r is not None and u.covers(shapely.LineString(r))
    assert r[1:-1, 1].min() < 10  # down round the bottom of the U
    assert length(r) < 20 + 2 * 15 + 1.0


def test_no_route_between_parts_or_from_too_far_away() -> None:
    two = shapely.MultiPolygon([shapely.box(0, 0, 10, 10), shapely.box(12, 0, 22, 10)])
    assert route(two, (5.0, 5.0), (17.0, 5.0)) is None
    # an end further outside the comb region than the reach: no route
    box = shapely.box(0, 0, 10, 10)
    assert route(box, (5.0, 5.0), (20.0, 5.0)) is None


def test_an_end_in_a_thin_wall_joins_the_comb_region() -> None:
    # a 0.2 mm wall on the side of a box: its centre line is outside the comb region
    shape = shapely.union_all(
        [shapely.box(0, 0, 10, 10), shapely.box(10, 4.9, 14, 5.1), shapely.box(14, 0, 24, 10)]
    ).difference(shapely.box(3, 3, 7, 7))
    p, q = (2.0, 5.0), (10.3, 5.0)  # q in the wall, 0.41 mm from the comb region
    r = route(shape, p, q)
    assert r is not None and shape.covers(shapely.LineString(r))


def test_many_travels_at_once_match_one_by_one() -> None:
    rng = np.random.default_rng(3)
    holes = [shapely.Point(x, y).buffer(1.5, 8) for x in (8, 16, 24) for y in (8, 16, 24)]
    sec = shapely.box(0, 0, 32, 32).difference(shapely.union_all(holes))
    a = rng.uniform(1, 31, (40, 2))
    b = rng.uniform(1, 31, (40, 2))
    inside = shapely.covers(sec, shapely.points(a)) & shapely.covers(sec, shapely.points(b))
    a, b = a[inside], b[inside]
    region = comb_region(sec)
    together = comb_travels(sec, region, a, b, reach=W, tol=0.05)
    for i in range(len(a)):
        alone = comb_travels(sec, region, a[i : i + 1], b[i : i + 1], reach=W, tol=0.05)[0]
        assert (alone is None) == (together[i] is None)
        if alone is not None:
            assert np.array_equal(alone, together[i])
            assert sec.covers(shapely.LineString(np.vstack([a[i], alone, b[i]])))
    assert sum(r is not None for r in together) >= 0.8 * len(a)


def test_the_reader_returns_travels_and_whether_they_retracted() -> None:
    g = parse_gcode(
        [
            "M83", ";LAYER:0", "G1 Z0.2", "G0 X0 Y0", "G1 X10 Y0 E0.4",
            "G0 X10 Y5", "G0 X0 Y5", "G1 X0 Y10 E0.2",  # combed: no retraction
            "G1 E-0.8 F2400", "G0 X30 Y30", "G1 E0.8", "G1 X31 Y30 E0.05",
        ]
    )  # fmt: skip
    t = g.layers[0].travels  # the first G0 starts from nowhere known: not a travel
    assert [x.retracted for x in t] == [False, True]
    assert np.array_equal(t[0].xy, [[10, 0], [10, 5], [0, 5]])
    assert t[0].length == pytest.approx(15.0)
    assert np.array_equal(t[1].xy, [[0, 10], [30, 30]])


def _jobs(design: str, travel: str):
    from fabpore import pipeline
    from fabpore.design import load_design

    return pipeline.gcode_jobs(load_design(design), pipeline.SliceOptions(travel=travel))


@pytest.fixture(scope="module")
def fig3a_pair(tmp_path_factory) -> dict:
    out = {}
    d = tmp_path_factory.mktemp("comb")
    for travel in ("straight", "comb"):
        (job,) = _jobs("fig3a", travel)
        path = d / f"{travel}.gcode"
        stats = job.write(path)
        out[travel] = (job, path, stats)
    return out


def test_combed_gcode_prints_the_same_beads_with_fewer_retractions(fig3a_pair: dict) -> None:
    _, s_path, s_stats = fig3a_pair["straight"]
    job, c_path, c_stats = fig3a_pair["comb"]
    straight, combed = s_path.read_text().splitlines(), c_path.read_text().splitlines()

    def extrusions(lines: list[str]) -> list[str]:
        return [ln for ln in lines if ln.startswith("G1 X")]

    assert extrusions(combed) == extrusions(straight)  # the same beads, the same E
    assert "; travel = comb" in combed and "; travel = comb" not in straight
    assert c_stats.filament_mm == s_stats.filament_mm
    assert c_stats.combed > 500 and c_stats.retractions + c_stats.combed == s_stats.retractions
    assert c_stats.retractions < 0.6 * s_stats.retractions
    g = read_gcode(c_path)
    assert g.bad_lines == [] and g.retractions == c_stats.retractions
    # every travel that leaves the section retracts still, or is short (no retraction)
    r = job.gcode_settings.retraction
    plans = list(job.plans(workers=1))
    assert len(plans) == len(g.layers)
    checked = 0
    for layer, plan in zip(g.layers, plans, strict=True):
        sec = plan.region.buffer(2e-3)  # the G-code's 3 decimals
        for t in layer.travels[1:] if layer.index == 0 else layer.travels:  # not from start
            if not t.retracted and t.length >= r.min_travel:
                checked += 1
                assert sec.covers(shapely.LineString(t.xy)), (layer.index, t.xy)
    assert checked > c_stats.combed
    # the combed routes are the plans' own
    assert sum(int((p.n_via > 0).sum()) for p in plans) >= c_stats.combed


def test_a_layers_first_travel_combs_from_where_the_layer_below_ended(fig3a_pair: dict) -> None:
    from fabpore.pipeline import task_bounds

    job, c_path, _ = fig3a_pair["comb"]
    straight, combed = read_gcode(fig3a_pair["straight"][1]), read_gcode(c_path)
    task_first = {a for a, _ in task_bounds(job.layers)}
    routed = 0
    for s_layer, c_layer in zip(straight.layers[1:], combed.layers[1:], strict=True):
        t_s, t_c = s_layer.travels[0], c_layer.travels[0]
        assert np.array_equal(t_s.xy[[0, -1]], t_c.xy[[0, -1]])  # the same ends
        if len(t_c.xy) > 2:  # a route, planned where the layer below ended
            routed += 1
            assert t_s.retracted and not t_c.retracted
            assert c_layer.index not in task_first  # a task's first layer starts from nowhere
    assert routed > 50  # of 224 layers


def test_combing_through_the_planning_pool_is_the_same(fig3a_pair: dict, tmp_path: Path) -> None:
    job, path, _ = fig3a_pair["comb"]  # written by the default pool of workers
    job.write(tmp_path / "one.gcode", workers=1)
    assert (tmp_path / "one.gcode").read_bytes() == path.read_bytes()


def test_packed_plans_keep_their_routes(fig3a_pair: dict) -> None:
    import pickle

    from fabpore.gcode import GcodeStats, body_blocks
    from fabpore.paths import flat_beads, pack_plans, unpack_plans

    job = fig3a_pair["comb"][0]
    plans = list(job.plans(workers=1))[80:120]
    back = unpack_plans(pickle.loads(pickle.dumps(pack_plans(plans))))
    for a, b in zip(plans, back, strict=True):
        assert np.array_equal(a.n_via, b.n_via) and np.array_equal(a.via, b.via)
        fa, fb = flat_beads(a), flat_beads(b)
        assert np.array_equal(fa.n_via, fb.n_via) and np.array_equal(fa.via, fb.via)
    sa, sb = GcodeStats(), GcodeStats()
    la = [x for blk in body_blocks(iter(plans), job.gcode_settings, sa) for x in blk]
    lb = [x for blk in body_blocks(iter(back), job.gcode_settings, sb) for x in blk]
    assert la == lb and sa == sb and sa.combed > 0


def test_the_preview_draws_the_routes(fig3a_pair: dict) -> None:
    from fabpore.preview import gcode_picture, plan_picture, read_gcode_layers

    job, path, _ = fig3a_pair["comb"]
    plans = list(job.plans(workers=1))
    k = max(range(len(plans)), key=lambda i: int((plans[i].n_via > 0).sum()))
    pic = plan_picture(plans[k])
    region = plans[k].region.buffer(1e-6)
    beads = [b for isl in plans[k].islands for b in isl]
    # as many segments more than beads as the routes have vertices
    assert len(pic.travels) > len(beads) - 1
    inside = shapely.covers(region, shapely.linestrings(pic.travels))
    assert inside.sum() >= int(plans[k].n_via.astype(bool).sum())
    read = gcode_picture(read_gcode_layers(path), k)
    assert len(read.travels) >= len(pic.travels) - 1
    # travels across open space are told apart: fewer with combing, in the plan and as read
    straight = list(fig3a_pair["straight"][0].plans(workers=1))[k]
    s_pic = plan_picture(straight)
    s_read = gcode_picture(read_gcode_layers(fig3a_pair["straight"][1]), k)
    assert pic.open_travel.sum() < s_pic.open_travel.sum()
    assert read.open_travel.sum() < s_read.open_travel.sum()
    assert not pic.open_travel[shapely.covers(region, shapely.linestrings(pic.travels))].any()


def test_travel_from_the_cli_and_the_design(tmp_path: Path, write_design) -> None:
    assert (
        run_cli("gcode", "fig6", "-q", "--travel", "comb", "-o", "a.gcode", cwd=tmp_path).returncode
        == 0
    )
    for k in (1, 2, 3):
        assert "; travel = comb" in (tmp_path / f"a-{k}.gcode").read_text()
    text = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1c.toml").read_text()
    design = write_design(text + '\n[print]\ntravel = "comb"\n')
    proc = run_cli("gcode", str(design), "-o", "b.gcode", cwd=tmp_path)
    assert proc.returncode == 0 and "; travel = comb" in (tmp_path / "b.gcode").read_text()
    assert " travels combed, " in proc.stderr and " retractions (" in proc.stderr
    proc = run_cli(
        "gcode", str(design), "-q", "--travel", "straight", "-o", "c.gcode", cwd=tmp_path
    )
    assert proc.returncode == 0 and "; travel" not in (tmp_path / "c.gcode").read_text()
    bad = write_design(text + '\n[print]\ntravel = "zigzag"\n', "bad.toml")
    line = assert_clean_error(run_cli("gcode", str(bad), "-o", "d.gcode", cwd=tmp_path))
    assert "print.travel" in line and "zigzag" in line
    assert not (tmp_path / "d.gcode").exists()
    proc = run_cli("gcode", "fig1a", "--travel", "zigzag", "-o", "e.gcode", cwd=tmp_path)
    assert proc.returncode == 2 and "--travel" in proc.stderr
    assert not (tmp_path / "e.gcode").exists()


def test_plan_layer_combs_between_beads_of_one_island() -> None:
    from fabpore.toolpath import plan_layer

    holes = [shapely.Point(x, y).buffer(3, 16) for x in (8, 16, 24) for y in (8, 16, 24)]
    region = shapely.box(0, 0, 32, 32).difference(shapely.union_all(holes))
    # an invalid copy (a bow-tie spike on the outline): planned from its repaired polygons
    outline = [(0, 0), (16, 0), (17, -3), (17, 0.5), (16.5, -3), (32, 0), (32, 32), (0, 32)]
    bad = shapely.Polygon(outline, [h.exterior.coords[::-1] for h in holes])
    assert not bad.is_valid
    for reg in (region, bad):
        # random seams: many travels from loop to loop cross holes
        kw = dict(index=3, z=0.8, height=0.2, line_width=W, perimeters=2, seam="random")
        straight = plan_layer(reg, **kw)
        plan = plan_layer(reg, **kw, comb=True)
        assert straight.via is None and straight.n_via is None
        beads = [b for isl in plan.islands for b in isl]
        assert [b.xy.tolist() for b in beads] == [
            b.xy.tolist() for isl in straight.islands for b in isl
        ]
        assert plan.n_via.shape == (len(beads),) and plan.n_via.sum() == len(plan.via)
        combed = np.flatnonzero(plan.n_via)
        assert len(combed) >= 8
        at = np.cumsum(plan.n_via) - plan.n_via
        valid = shapely.make_valid(reg)
        for i in combed.tolist():
            prev = beads[i - 1]
            r = np.vstack(
                [
                    prev.xy[0] if prev.closed else prev.xy[-1],
                    plan.via[at[i] : at[i] + plan.n_via[i]],
                    beads[i].xy[0],
                ]
            )
            assert valid.covers(shapely.LineString(r))
            assert not valid.covers(shapely.LineString([r[0], r[-1]]))


def test_a_layer_with_nothing_to_print_combs_nothing() -> None:
    from fabpore.toolpath import plan_layer

    for region in (shapely.box(0, 0, 0.01, 0.01), shapely.Polygon()):
        plan = plan_layer(region, index=0, z=0.2, height=0.2, line_width=W, comb=True)
        assert plan.islands == ()
        assert plan.n_via is None or len(plan.n_via) == 0
    # thin walls only (0.2 mm): beads, but no comb region at w/4; the narrow one combs
    walls = shapely.union_all(
        [shapely.box(0, 0, 20, 0.2), shapely.box(0, 0, 0.2, 20), shapely.box(19.8, 0, 20, 20)]
    )
    plan = plan_layer(walls, index=0, z=0.2, height=0.2, line_width=W, comb=True)
    assert len(plan.islands) == 1 and len(plan.n_via) == len(plan.islands[0])
    assert comb_travels(walls, CombRegion(np.array([], dtype=object), walls),
                        np.zeros((2, 2)), np.ones((2, 2)), reach=W, tol=0.05) == [None, None]  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    holes=st.integers(1, 12),
    hole_r=st.floats(0.3, 4.0),
    sides=st.integers(3, 24),
)
def test_every_route_stays_inside_the_section(seed: int, holes: int, hole_r: float, sides: int):
    # random pores (polygons of 3-24 sides, merging where they overlap) in a ring-like part
    rng = np.random.default_rng(seed)
    outer = shapely.Point(0, 0).buffer(20.0, 16).difference(shapely.Point(0, 0).buffer(6.0, 8))
    pores = []
    radii = rng.uniform(0.3, 1.0, holes) * hole_r
    for c, r in zip(rng.uniform(-16, 16, (holes, 2)), radii, strict=True):
        t = np.sort(rng.uniform(0, 2 * np.pi, sides))
        pores.append(shapely.Polygon(c + r * np.c_[np.cos(t), np.sin(t)]).buffer(0))
    section = outer.difference(shapely.union_all(pores))
    pts = rng.uniform(-20, 20, (400, 2))
    pts = pts[shapely.contains_xy(section, pts[:, 0], pts[:, 1])][:60]
    a, b = pts[: len(pts) // 2], pts[len(pts) // 2 : 2 * (len(pts) // 2)]
    region = comb_region(section)
    routes = comb_travels(section, region, a, b, reach=W, tol=0.05)
    assert len(routes) == len(a)
    one = region.parts[0] if len(region.parts) == 1 else None
    for p, q, r in zip(a, b, routes, strict=True):
        if r is not None:
            assert section.covers(shapely.LineString(np.vstack([p, r, q])))
        elif one is not None:  # both ends in the one comb polygon: a route always exists
            assert not (one.covers(shapely.Point(p)) and one.covers(shapely.Point(q)))
