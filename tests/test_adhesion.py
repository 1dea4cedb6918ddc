"""Skirt and brim: loops round the first layer, outside the part, never in its pores."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from fabpore import load_design
from fabpore.adhesion import (
    ADHESION_ARC_TOL,
    adhesion_loops,
    brim_loop_count,
    envelope,
    footprint_margin,
)
from fabpore.errors import ProfileError
from fabpore.gcodeio import read_gcode
from fabpore.pipeline import SliceOptions, gcode_jobs, sections_at
from fabpore.profiles import load_printer
from fabpore.toolpath import flow_spacing

W, H = 0.45, 0.2
S = flow_spacing(W, H)
RING = shapely.Point(0, 0).buffer(20, 64).difference(shapely.Point(0, 0).buffer(15, 64))


def rings(loops: list[np.ndarray]) -> list[shapely.LinearRing]:
    return [shapely.LinearRing(xy) for xy in loops]


def test_brim_loops_lie_a_spacing_apart_outward_from_the_edge() -> None:
    skirt, brim = adhesion_loops([RING], w=W, s=S, brim=2.0)
    assert skirt == []
    n = brim_loop_count(2.0, S)
    assert n == math.floor(2.0 / S) == len(brim)
    # outermost first; loop k's centreline (k + 1)·s − w/2 from the part's edge
    d = [shapely.distance(r, RING) for r in rings(brim)]
    want = [(k + 1) * S - W / 2 for k in reversed(range(n))]
    assert np.allclose(d, want, atol=0.01)
    # round the outside only: no brim in the bore
    assert all(shapely.Polygon(xy).contains(shapely.Point(0, 0)) for xy in brim)
    assert min(np.hypot(*xy.T).min() for xy in brim) > 20


def test_skirt_goes_round_the_hull_of_part_and_brim_at_its_distance() -> None:
    two = [shapely.box(0, 0, 10, 10), shapely.box(30, 0, 40, 10)]
    skirt, brim = adhesion_loops(two, w=W, s=S, skirt=2, skirt_distance=3.0, brim=1.0)
    assert len(skirt) == 2  # one loop round both islands each time
    n = brim_loop_count(1.0, S)
    assert len(brim) == 2 * n  # far apart: a brim each
    hull = shapely.MultiPolygon(two).convex_hull.buffer(n * S)
    got = sorted(shapely.distance(r, hull) for r in rings(skirt))
    # inner edge 3 mm out: centrelines 3 + w/2 and one spacing more (round joins' chords
    # cut a little inside)
    assert np.allclose(got, [3 + W / 2, 3 + W / 2 + S], atol=0.05)
    for r in rings(skirt):
        assert shapely.Polygon(r).contains(hull)


def test_a_porous_first_layer_gets_no_brim_in_its_pores() -> None:
    # a lace: 24 blocks round a circle with 1 mm gaps, and a nested inner ring 0.3 mm inside
    blocks = []
    for k in range(24):
        a0, a1 = 2 * math.pi * k / 24, 2 * math.pi * (k + 0.85) / 24
        arc = [(r * math.cos(a), r * math.sin(a)) for r in (18, 20) for a in (a0, a1)]
        blocks.append(shapely.Polygon([arc[0], arc[1], arc[3], arc[2]]))
    inner = shapely.Point(0, 0).buffer(17.7, 64).difference(shapely.Point(0, 0).buffer(15, 64))
    skirt, brim = adhesion_loops([*blocks, inner], w=W, s=S, brim=3.0)
    assert brim and not skirt
    part = shapely.union_all([*blocks, inner])
    for r in rings(brim):
        # every brim vertex outside the outer ring, none between blocks or in the clearance
        assert np.hypot(*np.asarray(r.coords).T).min() > 19.9
        assert shapely.distance(r, part) >= S - W / 2 - 0.01
    env = envelope([*blocks, inner], 4 * S)
    assert env.area() > math.pi * 19.5**2  # the pores and the bore are inside


def test_footprint_margin_bounds_the_loops() -> None:
    skirt, brim = adhesion_loops([RING], w=W, s=S, skirt=3, skirt_distance=2.0, brim=2.5)
    m = footprint_margin(w=W, s=S, skirt=3, skirt_distance=2.0, brim=2.5)
    reach = max(np.hypot(*xy.T).max() for xy in skirt + brim) + W / 2
    assert 20 + m - 0.05 <= reach <= 20 + m + 1e-9


def test_nothing_without_skirt_or_brim() -> None:
    assert adhesion_loops([RING], w=W, s=S) == ([], [])
    assert adhesion_loops([], w=W, s=S, skirt=2, brim=2) == ([], [])
    assert brim_loop_count(0.0, S) == 0 and brim_loop_count(0.1, S) == 1


def test_gcode_prints_skirt_then_brim_on_the_first_layer_only(tmp_path: Path) -> None:
    design = load_design("fig3a")
    job = gcode_jobs(design, SliceOptions(skirt=1, brim=2.0))[0]
    first = sections_at(job.solids, job.mids[:1])[0]
    job.write(tmp_path / "a.gcode", workers=2)
    g = read_gcode(tmp_path / "a.gcode")
    kinds = [p.kind for p in g.layers[0].paths]
    assert kinds[0] == "skirt" and "brim" in kinds
    # the skirt and the brim come before the part, each loop closed
    n_ad = kinds.index(next(k for k in kinds if k not in ("skirt", "brim")))
    assert set(kinds[:n_ad]) == {"skirt", "brim"} and kinds[:n_ad].count("skirt") == 1
    assert all(
        k not in ("skirt", "brim") for lay in g.layers[1:] for k in (p.kind for p in lay.paths)
    )
    n = brim_loop_count(2.0, flow_spacing(job.settings.line_width, job.settings.first_layer_height))
    assert kinds.count("brim") >= n
    outer = [p for p in g.layers[0].paths if p.kind == "outer"]
    outer_per_mm = sum(p.e.sum() for p in outer) / sum(
        np.hypot(*np.diff(p.xy, axis=0).T).sum() for p in outer
    )
    for p in g.layers[0].paths[:n_ad]:
        assert np.allclose(p.xy[0], p.xy[-1], atol=2e-3)
        d = shapely.distance(first, shapely.points(p.xy))
        assert d.min() > 0.1  # outside the part: a brim centreline s − w/2 ≈ 0.18 mm out
        # fed like any bead a line wide: the filament per mm of the part's outer perimeter
        per_mm = p.e.sum() / np.hypot(*np.diff(p.xy, axis=0).T).sum()
        assert per_mm == pytest.approx(outer_per_mm, rel=2e-3)


def test_nested_cascade_brim_stays_out_of_the_clearances(tmp_path: Path) -> None:
    out = tmp_path / "n.gcode"
    job = gcode_jobs(load_design("fig6"), SliceOptions(nested=True, brim=3.0))[0]
    job.write(out, workers=1)
    first = sections_at(job.solids, job.mids[:1])[0]
    outer = shapely.get_parts(first)
    radius = np.hypot(*(shapely.get_coordinates(outer) - job_centre(first)).T).max()
    brim = [p for p in read_gcode(out).layers[0].paths if p.kind == "brim"]
    assert brim
    c = job_centre(first)
    for p in brim:
        r = np.hypot(*(p.xy - c).T)
        # round the outermost ring only (its envelope), never inside it
        assert r.min() > 0.8 * radius
        assert shapely.distance(first, shapely.points(p.xy)).min() > 0.1


def job_centre(geom) -> np.ndarray:
    b = shapely.bounds(geom)
    return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2])


def test_a_brim_off_the_bed_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "e.gcode"
    # fig3a centred 45 mm from the bed's edge fits (its widest layer 5.4 mm from the edge), and
    # so does a 3 mm brim round its first layer (16.7 mm from the edge); a 20 mm one does not
    ok = run_cli("gcode", "fig3a", "-o", str(out), "--placement", "45,110", "-q", "--brim", "3")
    assert ok.returncode == 0, ok.stderr
    out.unlink()
    bad = run_cli("gcode", "fig3a", "-o", str(out), "--placement", "45,110", "--brim", "20")
    line = assert_clean_error(bad)
    assert "skirt and brim" in line and "layer 0" in line and "below 0" in line
    assert not out.exists()
    bad = run_cli(
        "gcode", "fig3a", "-o", str(out), "--placement", "45,110", "--skirt", "1",
        "--skirt-distance", "20",
    )  # fmt: skip
    assert "skirt and brim" in assert_clean_error(bad)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--skirt", "51"], "--skirt: must be an integer 0..50"),
        (["--skirt", "-1"], "--skirt"),
        (["--brim", "-1"], "--brim: must be a number 0..100"),
        (["--skirt-distance", "nan"], "--skirt-distance"),
    ],
)
def test_bad_adhesion_options_are_refused(tmp_path: Path, args: list[str], says: str) -> None:
    proc = run_cli("gcode", "fig3a", "-o", str(tmp_path / "x.gcode"), *args)
    assert says in assert_clean_error(proc)
    assert not (tmp_path / "x.gcode").exists()


@pytest.mark.parametrize(
    ("line", "says"),
    [
        ("brim = -1", "print.brim: must be ≥ 0"),
        ("skirt = 60", "print.skirt: must be ≤ 50"),
        ("skirt = 1.5", "print.skirt: must be an integer"),
        ("skirt_distance = 1000", "print.skirt_distance: must be ≤ 100"),
    ],
)
def test_bad_adhesion_in_a_design_is_refused(write_design, line: str, says: str) -> None:
    text = (Path(__file__).parents[1] / "profiles" / "designs" / "fig3a.toml").read_text()
    path = write_design(f"{text}\n[print]\n{line}\n")
    proc = run_cli("gcode", str(path), "-o", str(path.with_suffix(".gcode")))
    assert says in assert_clean_error(proc)


def test_a_printer_profile_may_default_to_a_skirt(tmp_path: Path) -> None:
    src = Path(__file__).parents[1] / "profiles" / "printers" / "generic-marlin.toml"
    text = src.read_text().replace(
        "\nlayer_height = 0.2\n", "\nlayer_height = 0.2\nskirt = 2\nskirt_distance = 4.0\n", 1
    )
    assert "skirt = 2" in text
    prof = tmp_path / "skirted.toml"
    prof.write_text(text)
    p = load_printer(str(prof))
    assert p.defaults["skirt"] == 2 and p.defaults["skirt_distance"] == 4.0
    job = gcode_jobs(load_design("fig1a"), SliceOptions(printer=str(prof)))[0]
    assert (job.settings.skirt, job.settings.skirt_distance, job.settings.brim) == (2, 4.0, 0.0)
    # the command line wins over the profile
    job = gcode_jobs(load_design("fig1a"), SliceOptions(printer=str(prof), skirt=0))[0]
    assert job.settings.adhesion() is None
    prof.write_text(text.replace("skirt = 2", "skirt = 99"))
    with pytest.raises(ProfileError, match=r"\[defaults\] skirt"):
        load_printer(str(prof))


@pytest.mark.parametrize("opts", [{"travel": "comb"}, {"slicer": "layers"}, {"nested": True}])
def test_brim_with_combing_the_layers_slicer_and_cascades(tmp_path: Path, opts: dict) -> None:
    jobs = gcode_jobs(load_design("fig6"), SliceOptions(brim=1.0, skirt=1, **opts))
    for k, job in enumerate(jobs):
        stats = job.write(tmp_path / f"{k}.gcode", workers=2)
        g = read_gcode(tmp_path / f"{k}.gcode")
        kinds = [p.kind for p in g.layers[0].paths]
        assert kinds[0] == "skirt" and "brim" in kinds
        if opts.get("travel") == "comb":
            assert stats.combed > 0
        # every move inside the printer's bed
        b = g.bounds
        assert (b[0, :2] >= 0).all() and (b[1, :2] <= job.printer.build_volume[:2]).all()


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        # positions no finer than a nanometre: a subnormal one (8.7e-185 mm) makes GEOS's
        # distance in the check below divide by zero (a RuntimeWarning, the answer right)
        st.tuples(
            *(st.floats(0, 60).map(lambda v: round(v, 9)) for _ in range(2)),
            st.floats(0.3, 8),
            st.floats(0.3, 8),
        ),
        min_size=1,
        max_size=8,
    ),
    st.floats(0.0, 6.0),
    st.integers(0, 3),
)
def test_adhesion_never_touches_the_part(boxes, brim: float, skirt: int) -> None:
    """Random islands (boxes, some overlapping, some nested in others' holes): every brim and
    skirt centreline keeps at least s − w/2 from the part, and the skirt encloses it all."""
    geoms = [shapely.box(x, y, x + a, y + b) for x, y, a, b in boxes]
    part = shapely.union_all(geoms)
    polys = list(shapely.get_parts(part))
    sk, br = adhesion_loops(polys, w=W, s=S, skirt=skirt, skirt_distance=2.0, brim=brim)
    assert len(br) >= (brim_loop_count(brim, S) if brim > 0 else 0)
    for xy in sk + br:
        assert len(xy) >= 3
        # the nominal s − w/2, less the round joins' chords at convex corners (ADHESION_ARC_TOL
        # about twice: the envelope's closing, then the loop's own arc; 4.4 µm measured)
        assert shapely.distance(shapely.LinearRing(xy), part) >= S - W / 2 - 3 * ADHESION_ARC_TOL
    if skirt:
        assert len(sk) == skirt
        assert shapely.Polygon(sk[-1]).contains(part)  # the innermost skirt loop: last
