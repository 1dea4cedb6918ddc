"""Elephant-foot compensation: the first layer's outlines further in where the part is wide,
its thin walls kept whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, run_cli

from fabpore import load_design, offset
from fabpore.gcodeio import read_gcode
from fabpore.pipeline import SliceOptions, gcode_jobs, sections_at

W = 0.45


def _plate() -> shapely.Polygon:
    """A 20 mm square with a 4 mm square hole and a 0.6 mm fin, 5 mm long, on its right."""
    body = shapely.Polygon(
        [(0, 0), (20, 0), (20, 9.7), (25, 9.7), (25, 10.3), (20, 10.3), (20, 20), (0, 20)],
        holes=[[(8, 8), (8, 12), (12, 12), (12, 8)]],
    )
    assert body.is_valid
    return body


def test_wide_parts_shrink_holes_grow_thin_walls_stay() -> None:
    got = offset.polygons(offset.elephant_foot(offset.region(_plate()), 0.2, W))[0]
    assert len(got) == 1  # the fin stays joined to the body
    c = got[0]

    def inside(x: float, y: float) -> bool:
        return bool(c.covers(shapely.Point(x, y)))

    # the outline 0.2 in: 0.1 from the edge is out, 0.3 in; the hole 0.2 wider likewise
    assert not inside(0.1, 5) and inside(0.3, 5) and not inside(10, 0.1) and inside(10, 0.3)
    assert not inside(7.9, 10) and inside(7.7, 10) and not inside(12.1, 10) and inside(12.3, 10)
    # the fin (0.6 < 2 × 0.2 + 0.45) whole, to its tip and edges
    assert all(inside(x, y) for x in (20.5, 22.5, 24.9) for y in (9.72, 10.0, 10.28))
    assert c.area == pytest.approx(_plate().area - 0.2 * (4 * 20 - 0.6 + 16), rel=0.01)
    assert offset.elephant_foot(offset.region(_plate()), 0.0, W).area() == pytest.approx(
        _plate().area
    )


def test_fig3a_first_layer_is_compensated_and_the_rest_unchanged(tmp_path: Path) -> None:
    d = load_design("fig3a")
    (job,) = gcode_jobs(d, SliceOptions(elephant_foot=0.2))
    (base,) = gcode_jobs(d, SliceOptions())
    job.write(tmp_path / "e.gcode")
    base.write(tmp_path / "b.gcode")
    plan0 = next(iter(job.plans(workers=1)))
    sec = sections_at(job.solids, job.mids[:1])[0]
    assert sec.buffer(1e-6).covers(plan0.region)
    lost = sec.area - plan0.region.area
    assert 0.5 * 0.2 * sec.length < lost < 0.2 * sec.length  # its edge 0.2 in, mostly
    # the outer perimeter's vertices 0.2 + w/2 from the section's edge where it is wide, w/2
    # where a part narrower than 2 × 0.2 + w was kept (fig3a's lacy foot: 42 % of them)
    outer = np.concatenate([b.xy for isl in plan0.islands for b in isl if b.kind == "outer"])
    dist = shapely.distance(sec.boundary, shapely.points(outer))
    assert dist.min() > W / 2 - 0.01 and np.mean(dist > 0.2 + W / 2 - 0.01) > 0.5
    e, b = read_gcode(tmp_path / "e.gcode"), read_gcode(tmp_path / "b.gcode")
    assert e.layers[0].extruded < b.layers[0].extruded
    # the layers above print the same (absolute E: to its 5 printed decimals)
    above_e, above_b = [x.extruded for x in e.layers[1:]], [x.extruded for x in b.layers[1:]]
    assert np.allclose(above_e, above_b, rtol=0, atol=3e-5)
    assert "; elephant_foot = 0.2" in (tmp_path / "e.gcode").read_text()[:800]
    assert "elephant_foot" not in (tmp_path / "b.gcode").read_text()[:800]


def test_fig5_keeps_its_thin_walls() -> None:
    d = load_design("fig5")
    plans = {}
    for ef in (0.0, 0.3):
        (job,) = gcode_jobs(d, SliceOptions(elephant_foot=ef))
        plans[ef] = next(iter(job.plans(workers=1)))

    def length(plan) -> float:
        return sum(
            float(np.hypot(*np.diff(b.xy, axis=0).T).sum()) for isl in plan.islands for b in isl
        )

    # nearly all of fig5's first layer is thin wall: it prints as before, none of it dropped
    assert length(plans[0.3]) > 0.95 * length(plans[0.0])
    assert plans[0.3].dropped_area <= plans[0.0].dropped_area + 0.05


def test_the_printer_default_and_the_command_line(tmp_path: Path) -> None:
    d = load_design("fig1a")
    assert gcode_jobs(d, SliceOptions(printer="prusa-mk3s"))[0].settings.elephant_foot == 0.2
    got = gcode_jobs(d, SliceOptions(printer="prusa-mk3s", elephant_foot=0.0))[0]
    assert got.settings.elephant_foot == 0.0
    assert gcode_jobs(d, SliceOptions())[0].settings.elephant_foot == 0.0


def test_bad_compensations_are_refused(tmp_path: Path, write_design) -> None:
    proc = run_cli("gcode", "fig1a", "-o", str(tmp_path / "a.gcode"), "--elephant-foot", "3")
    assert "--elephant-foot: must be a number 0..2 (mm)" in assert_clean_error(proc)
    text = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1a.toml").read_text()
    path = write_design(f"{text}\n[print]\nelephant_foot = -1\n")
    proc = run_cli("gcode", str(path), "-o", str(tmp_path / "b.gcode"))
    assert "print.elephant_foot: must be ≥ 0" in assert_clean_error(proc)
    assert not (tmp_path / "a.gcode").exists() and not (tmp_path / "b.gcode").exists()
