"""A batch of realizations printed side by side in one job (``--realizations``)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, run_cli

from fabpore import load_design
from fabpore.errors import SafetyError
from fabpore.gcodeio import read_gcode
from fabpore.pipeline import BATCH_SPACING, SliceOptions, arrange, gcode_jobs
from fabpore.profiles import load_printer
from fabpore.solid import Solid


def _box(x0: float, y0: float, w: float, d: float, h: float = 5.0) -> Solid:
    """A box-shaped solid (one tetrahedron is enough for its bounds)."""
    pts = np.array([[x0, y0, 1.0], [x0 + w, y0, 1.0], [x0, y0 + d, 1.0], [x0 + w, y0 + d, h]])
    return Solid(points=pts, tets=np.array([[0, 1, 2, 3]]), kind="convex", name="box")


def _footprints(solids: list[Solid]) -> np.ndarray:
    """(n, 4): each solid's x0, y0, x1, y1."""
    xy = [np.asarray(s.points)[:, :2] for s in solids]
    return np.array([np.r_[p.min(axis=0), p.max(axis=0)] for p in xy])


def test_the_grid_keeps_the_gap_and_fits_the_bed_best() -> None:
    printer = load_printer("prusa-mk3s")  # 250 × 210 mm
    units = [[_box(10.0 * i, -3.0 * i, 40.0 + i, 30.0)] for i in range(6)]
    placed = arrange(units, printer, 5.0, where="test")
    f = _footprints(placed)
    # each footprint keeps its size, and stands on z = 0
    assert np.allclose(f[:, 2] - f[:, 0], [40.0 + i for i in range(6)])
    assert all(np.asarray(s.points)[:, 2].min() == 0.0 for s in placed)
    # cells of 50 × 35 mm: 2 columns × 3 rows take the least of the 250 × 210 bed (95 × 100 mm:
    # 48 % of its depth), against 145 × 65 mm for 3 × 2 (58 % of its width); reading order
    # from the back left
    cx, cy = (f[:, 0] + f[:, 2]) / 2, (f[:, 1] + f[:, 3]) / 2
    assert len(set(np.round(cx, 6))) == 2 and len(set(np.round(cy, 6))) == 3
    assert cy[0] == cy[1] > cy[2] == cy[3] > cy[4] and cx[0] < cx[1]
    wide = [[_box(0.0, 0.0, 100.0, 20.0)] for _ in range(6)]  # one column: 100 × 145 mm
    xs = {
        round(float(np.asarray(b.points)[:, 0].min()), 6)
        for b in arrange(wide, printer, 5.0, where="t")
    }
    assert len(xs) == 1
    # centred where the units were (the mean of their footprints' centres)
    ox = np.mean([10.0 * i + (40.0 + i) / 2 for i in range(6)])
    oy = np.mean([-3.0 * i + 15.0 for i in range(6)])
    assert np.isclose(cx.mean(), ox) and np.isclose(cy.mean(), oy)
    for a, b in itertools.combinations(range(6), 2):
        dx = max(f[a, 0] - f[b, 2], f[b, 0] - f[a, 2])
        dy = max(f[a, 1] - f[b, 3], f[b, 1] - f[a, 3])
        assert max(dx, dy) >= 5.0 - 1e-9  # apart by the gap at least, on one axis
    with pytest.raises(SafetyError, match=r"6 parts of 45.0 × 30.0 mm need 3 × 2 cells"):
        arrange(units, printer, 80.0, where="test")


def test_a_batch_prints_every_realization_as_it_prints_alone(tmp_path: Path) -> None:
    design = load_design("fig3a")
    (batch,) = gcode_jobs(design, SliceOptions(realizations="0:4"))
    assert batch.name == "fig3a-r0-3" and len(batch.solids) == 4
    stats = batch.write(tmp_path / "b.gcode")
    singles = [gcode_jobs(design, SliceOptions(), realization=t)[0] for t in range(4)]
    alone = [j.write(tmp_path / f"s{t}.gcode") for t, j in enumerate(singles)]
    assert batch.layers == max(j.layers for j in singles)
    # the sections are the realizations' own, side by side (their areas add up); so are the
    # beads, but for the travels between the parts
    assert stats.section_area == pytest.approx(sum(s.section_area for s in alone), rel=1e-9)
    assert stats.filament_mm == pytest.approx(sum(s.filament_mm for s in alone), rel=2e-3)
    g = read_gcode(tmp_path / "b.gcode", paths=False)
    bed = batch.printer.build_volume
    assert (g.extrusion_bounds[0] >= 0).all() and (g.extrusion_bounds[1] <= bed).all()
    # the four footprints: apart by the default gap
    (lo, hi) = g.extrusion_bounds[:, :2]
    width = [float(np.ptp(np.asarray(j.solids[0].points)[:, 0])) for j in singles]
    assert hi[0] - lo[0] >= 2 * min(width) + BATCH_SPACING - 1.0
    assert "; title = fig3a / fig3a-r0-3" in (tmp_path / "b.gcode").read_text()[:600]


def test_a_cascade_batches_part_by_part_or_nested() -> None:
    design = load_design("fig6")
    (apart,) = gcode_jobs(design, SliceOptions(realizations="2"))
    (nested,) = gcode_jobs(design, SliceOptions(realizations="2", nested=True))
    assert len(apart.solids) == len(nested.solids) == 6
    centres = [np.asarray(s.points)[:, :2].mean(0) for s in nested.solids]
    # nested: each realization's three rings share a centre; apart: six cells
    assert np.allclose(centres[0], centres[1], atol=0.5)
    assert np.allclose(centres[3], centres[5], atol=0.5)
    assert not np.allclose(centres[0], centres[3], atol=5.0)
    cells = {tuple(np.round(np.asarray(s.points)[:, :2].mean(0) / 10)) for s in apart.solids}
    assert len(cells) == 6


def test_bad_batches_are_refused(tmp_path: Path) -> None:
    out = tmp_path / "x.gcode"
    for args, says in [
        (["--realizations", "0:9"], "--realizations 0:9: 9 parts of"),
        (["--realizations", "4:2"], "--realizations 4:2: empty range"),
        (["--realizations", "a"], "--realizations a: expected START:STOP"),
        (["--realizations", "0:2", "--realization", "1"], "give it or --realization, not both"),
        (["--realizations", "0:2", "--spacing", "-1"], "--spacing: must be a number 0..100"),
    ]:
        proc = run_cli("gcode", "fig3a", "-o", str(out), *args)
        assert says in assert_clean_error(proc), args
        assert not out.exists()


def test_model_writes_a_batch_as_one_mesh(tmp_path: Path) -> None:
    import trimesh

    out = tmp_path / "b.stl"
    proc = run_cli("model", "fig3a", "--realizations", "0:4", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "fig3a-r0-3" in proc.stderr
    batch = trimesh.load(out)
    singles = []
    for t in range(4):
        path = tmp_path / f"s{t}.stl"
        assert run_cli("model", "fig3a", "-t", str(t), "-o", str(path), "-q").returncode == 0
        singles.append(trimesh.load(path))
    # the four meshes, side by side: the same faces and volumes, watertight, on one plane
    assert batch.is_watertight and len(batch.faces) == sum(len(m.faces) for m in singles)
    # (float32 STL vertices, shifted: the volumes agree to 1e-8)
    assert batch.volume == pytest.approx(sum(m.volume for m in singles), rel=1e-7)
    assert batch.bounds[0, 2] == pytest.approx(min(m.bounds[0, 2] for m in singles))
    widths = [m.bounds[1, 0] - m.bounds[0, 0] for m in singles]
    assert batch.bounds[1, 0] - batch.bounds[0, 0] >= 2 * min(widths) + BATCH_SPACING - 1e-6
    proc = run_cli("model", "fig3a", "--realizations", "2", "-t", "1", "-o", str(out))
    assert "give it or --realization, not both" in assert_clean_error(proc)
