"""Metrics: exact figures from the tetrahedra, voxel figures against known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import fabpore
from fabpore.hull import convex_hull
from fabpore.metrics import (
    axis_meets_solid,
    detailed_metrics,
    local_thickness,
    part_metrics,
    radial_extent,
    voxelize,
)
from fabpore.model import build_solids
from tests.conftest import run_cli


def test_convex_metrics_of_fig1a():
    m = part_metrics(build_solids(fabpore.load_design("fig1a"))[0])
    assert m["volume"] == pytest.approx(88124.93, rel=1e-6)
    assert m["betti"] == [1, 0, 0] and m["through_pores"] == 0 and m["closed_cells"] == 0
    assert m["porosity"] == pytest.approx(0.0, abs=1e-9)  # its own convex hull
    assert m["envelope"] == "convex" and m["watertight"] is True
    assert m["alpha"] is None and m["hull"] == "convex" and m["layers"] == 10
    lateral = 50 * 2 * 25 * math.sin(math.pi / 50) * 45
    caps = 2 * 0.5 * 50 * 25**2 * math.sin(2 * math.pi / 50)
    assert m["area"] == pytest.approx(lateral + caps, rel=1e-9)


def test_porosity_against_the_annulus():
    design = fabpore.load_design("fig3a")
    solid = build_solids(design)[0]
    m = part_metrics(solid)
    env = math.pi * (40**2 - 20**2) * 45
    assert m["porosity"] == pytest.approx(1 - solid.volume / env, rel=1e-12)
    assert m["through_pores"] == m["betti"][1] - 1  # the bore is open
    assert not axis_meets_solid(solid, (100.0, 100.0))
    # part_metrics also takes the Part (as the preview passes it)
    part = design.parts()[0]
    assert part_metrics(solid, part)["porosity"] == m["porosity"]


def test_radial_extent_is_exact():
    rng = np.random.default_rng(2)
    solid = build_solids(fabpore.load_design("fig5"))[0]
    r_min, r_max = radial_extent(solid, (100.0, 100.0))
    # sample points inside the tetrahedra: none closer / farther than the extent
    w = rng.dirichlet(np.ones(4), size=(len(solid.tets), 50))
    p = np.einsum("tsk,tkd->tsd", w, solid.points[solid.tets]).reshape(-1, 3)
    r = np.hypot(p[:, 0] - 100, p[:, 1] - 100)
    assert r.min() >= r_min - 1e-9 and r.max() <= r_max + 1e-9
    assert r.min() - r_min < 0.05
    used = solid.points[np.unique(solid.tets)]
    assert r_max == np.hypot(used[:, 0] - 100, used[:, 1] - 100).max()  # reached at a vertex


def test_voxelize_matches_the_exact_volume():
    solid = convex_hull(fabpore.load_design("fig1a").cloud().points)
    h = 0.5
    lo = solid.bounds[0]
    shape = tuple(int(x) for x in np.ceil((solid.bounds[1] - lo) / h) + 1)
    vox = voxelize(solid, lo, shape, h)
    assert vox.sum() * h**3 == pytest.approx(solid.volume, rel=0.02)


def test_local_thickness_of_a_plate_and_a_rod():
    h = 0.1
    plate = np.zeros((60, 60, 60), bool)
    plate[:, :, 20:40] = True  # 20 voxels = 2 mm thick
    lt = local_thickness(plate, h)
    assert np.median(lt[plate]) == pytest.approx(2.0, rel=0.1)
    x, y = np.indices((60, 60)) - 29.5
    rod = np.repeat(((x**2 + y**2) <= 15**2)[:, :, None], 10, axis=2)  # 3 mm diameter
    assert np.percentile(local_thickness(rod, h)[rod], 90) == pytest.approx(3.0, rel=0.1)


def test_detailed_figures_of_fig3a():
    solid = build_solids(fabpore.load_design("fig3a"))[0]
    exact = part_metrics(solid)["porosity"]
    d = detailed_metrics(solid, solid.meta["envelope"], line_width=0.45, max_voxels=400_000)
    assert d["voxel_porosity"] == pytest.approx(exact, abs=0.02)
    assert 0.9 < d["interconnectivity"] <= 1.0
    p10, p50, p90 = d["pore_diameter"]
    assert 0 < p10 <= p50 <= p90
    w10, w50, w90 = d["wall_thickness"]
    assert 0 < w10 <= w50 <= w90
    assert 0.0 <= d["thin_wall_share"] <= 1.0


def test_thin_wall_is_flagged():
    solid = build_solids(fabpore.load_design("fig5"))[0]  # r in [20, 21]: walls ≤ 1 mm
    d = detailed_metrics(solid, solid.meta["envelope"], line_width=2.0, voxel=0.2)
    assert d["thin_wall_share"] > 0.5


def test_cli_detailed_json():
    proc = run_cli("info", "fig5", "--json", "--detailed", "--line-width", "0.4")
    assert proc.returncode == 0, proc.stderr
    det = json.loads(proc.stdout)["parts"][0]["detailed"]
    assert det["line_width"] == 0.4
    assert {"interconnectivity", "pore_diameter", "wall_thickness", "thin_wall_share"} <= set(det)


def test_a_solid_that_fills_its_envelope_has_porosity_exactly_zero(tmp_path):
    # a deterministic triangle prism (the same points in every layer) fills its convex
    # envelope: 1 − V/V_env is 1.1e-16 of rounding, reported as 0
    design = tmp_path / "prism.toml"
    design.write_text(
        'name = "prism"\n[[cloud]]\nshape = "polygon"\ncenter = [100.0, 100.0]\nn = 15\n'
        "vertices = [[80, 80], [125, 82], [100, 120]]\n"
        "heights = { start = 0.5, step = 0.5, count = 3 }\n"
        '[hull]\nkind = "concave"\nalpha = { scale = 3 }\n'
    )
    proc = run_cli("info", str(design), "--json")
    assert proc.returncode == 0, proc.stderr
    (part,) = json.loads(proc.stdout)["parts"]
    assert part["volume"] == pytest.approx(880.0) and part["envelope"] == "convex"
    assert part["porosity"] == 0.0 and "e-" not in proc.stdout.split('"porosity":')[1][:12]


def _ring(r: float, z: float, n: int = 48) -> np.ndarray:
    a = 2 * np.pi * np.arange(n) / n
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])


@pytest.mark.parametrize(("r0", "r1", "leans"), [(10.0, 30.0, True), (10.0, 18.0, False)])
def test_overhangs_of_an_inverted_frustum(r0: float, r1: float, leans: bool) -> None:
    """A frustum widening upwards: its flanks lean atan((r1 − r0) / h) from the vertical,
    63° (overhangs, all of them) or 39° (none); the bottom on the bed never counts, the top
    faces up."""
    solid = convex_hull(np.vstack([_ring(r0, 0.0), _ring(r1, 10.0)]))
    m = part_metrics(solid)
    caps = 0.5 * 48 * (r0**2 + r1**2) * math.sin(2 * math.pi / 48)
    flanks = m["area"] - caps
    assert flanks > 0
    assert m["overhang_area"] == pytest.approx(flanks if leans else 0.0, rel=1e-9, abs=1e-9)
    assert m["overhang_share"] == pytest.approx(m["overhang_area"] / m["area"])
    # upside down it stands on its wide end: no overhang at all
    flipped = convex_hull(np.vstack([_ring(r1, 0.0), _ring(r0, 10.0)]))
    assert part_metrics(flipped)["overhang_area"] == 0.0


def test_porous_designs_report_their_overhangs() -> None:
    # fig3a's alpha complex leans over between its cloud layers; fig1a's prism never does
    assert part_metrics(build_solids(fabpore.load_design("fig1a"))[0])["overhang_area"] == 0.0
    m = part_metrics(build_solids(fabpore.load_design("fig3a"))[0])
    assert 0.02 < m["overhang_share"] < 0.3


def test_the_foot_is_the_lowest_face_not_the_lowest_cloud_point() -> None:
    """A cloud point the complex leaves out (below the part) must not lift the foot off the
    bed: the bottom would count as an overhang."""
    import dataclasses

    solid = convex_hull(np.vstack([_ring(20.0, 0.0), _ring(20.0, 10.0)]))
    assert part_metrics(solid)["overhang_area"] == 0.0
    lonely = dataclasses.replace(solid, points=np.vstack([solid.points, [[0.0, 0.0, -5.0]]]))
    assert part_metrics(lonely)["overhang_area"] == 0.0


def test_voxel_centres_keep_off_the_boxs_faces():
    from fabpore.metrics import VOXEL_FACE_GAP, voxel_grid

    pts = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]])
    for h in (0.5, 0.50005, 0.49995, 0.37):
        origin, shape, got = voxel_grid([(pts, None)], voxel=h)
        assert got == h
        centres_lo = origin
        centres_hi = origin + (np.array(shape) - 1) * h
        # the grid is centred on the box, and no centre lies on (or within round-off of) a face
        assert np.allclose(centres_lo + centres_hi, pts[0] + pts[1])
        gap = (pts[0] - centres_lo) / h
        assert np.all(gap >= VOXEL_FACE_GAP - 1e-9) and np.all(gap < 1.0), (h, gap)
