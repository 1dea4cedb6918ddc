"""The optional ``slicer = "layers"`` mode: per-cloud-layer 2D hulls, nearest layer per printer layer.

It agrees with the exact sections on a prism (fig1a), differs from them on a porous design
(fig3a: the point of the documentation's warning), and leaves the default G-code untouched.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import REPO, assert_clean_error, run_cli

import fabpore
from fabpore.errors import InputError
from fabpore.gcodeio import read_gcode
from fabpore.layerslice import (
    alpha_shape_2d,
    cloud_layers,
    convex_region,
    nearest_layers,
    slice_layers,
    triangle_circumradii,
)
from fabpore.pipeline import SliceOptions, gcode_jobs, resolve_settings, sections_at


def iou(a, b) -> float:
    u = shapely.union(a, b).area
    return 1.0 if u == 0 else shapely.intersection(a, b).area / u


def grid(n: int) -> np.ndarray:
    """(n², 2) points of an n × n grid of spacing 1."""
    return np.stack(np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float)), -1).reshape(
        -1, 2
    )


# --------------------------------------------------------------------------- 2D regions


def test_alpha_shape_of_a_grid_is_the_filled_square_or_nothing():
    pts = grid(6)  # the cells' triangles have circumradius √2/2 ≈ 0.707
    full = alpha_shape_2d(pts, 0.75)
    assert isinstance(full, shapely.Polygon) and full.is_valid
    assert full.area == 25.0
    assert len(full.interiors) == 0
    assert full.exterior.is_ccw
    assert shapely.equals(full, shapely.box(0, 0, 5, 5))
    assert alpha_shape_2d(pts, 0.4).is_empty
    assert alpha_shape_2d(pts, 0.7).is_empty  # just below √2/2
    assert alpha_shape_2d(pts, 100.0).area == 25.0
    # cover: at least the α at which every point lies in a kept triangle (√2/2 here)
    assert alpha_shape_2d(pts, 0.4, cover=True).area == 25.0
    ring = np.c_[np.cos(np.arange(12) * np.pi / 6), np.sin(np.arange(12) * np.pi / 6)]
    assert alpha_shape_2d(ring, 0.01, cover=True).area > 0  # a 12-gon: never empty


def test_alpha_shape_keeps_holes():
    pts = grid(6)
    pts = pts[~((pts[:, 0] == 2) & (pts[:, 1] == 2))]  # the diamond around (2, 2) has R = 1
    g = alpha_shape_2d(pts, 0.75)
    assert isinstance(g, shapely.Polygon) and g.is_valid
    assert len(g.interiors) == 1
    assert not g.interiors[0].is_ccw
    assert g.area == 23.0
    assert alpha_shape_2d(pts, 1.01).area == 25.0


def test_alpha_shape_of_two_clusters_is_a_multipolygon():
    pts = np.vstack([grid(3), grid(3) + np.array([10.0, 0.0])])
    g = alpha_shape_2d(pts, 0.75)
    assert isinstance(g, shapely.MultiPolygon) and g.is_valid
    assert len(g.geoms) == 2 and g.area == 8.0


def test_alpha_shape_degenerate_inputs():
    assert alpha_shape_2d(np.zeros((2, 2)), 1.0).is_empty
    assert alpha_shape_2d(np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]]), 10.0).is_empty
    with pytest.raises(InputError):
        alpha_shape_2d(grid(3), 0.0)
    with pytest.raises(InputError):
        alpha_shape_2d(grid(3), float("nan"))


def test_circumradii():
    tri = np.array([[[0.0, 0], [1, 0], [0, 1]], [[0.0, 0], [2, 0], [1, np.sqrt(3)]]])
    r = triangle_circumradii(tri)
    assert r[0] == pytest.approx(np.sqrt(2) / 2, rel=1e-12)
    assert r[1] == pytest.approx(2 / np.sqrt(3), rel=1e-12)
    assert triangle_circumradii(np.array([[[0.0, 0], [1, 0], [2, 0]]]))[0] == np.inf


def test_convex_region():
    g = convex_region(np.array([[0.0, 0], [4, 0], [4, 3], [0, 3], [2, 1]]))
    assert g.area == 12.0 and g.exterior.is_ccw
    assert convex_region(np.array([[0.0, 0], [1, 1], [2, 2]])).is_empty


def test_cloud_layers_and_nearest_band():
    pts = np.array([[0, 0, 5.0], [1, 0, 10.0], [0, 1, 5.0], [2, 2, 15.0], [3, 3, 10.0]])
    z, xy = cloud_layers(pts)
    assert z.tolist() == [5.0, 10.0, 15.0]
    assert [a.tolist() for a in xy] == [[[0, 0], [0, 1]], [[1, 0], [3, 3]], [[2, 2]]]
    zs = np.array([4.9, 5.0, 7.5, 7.6, 12.4, 15.0, 15.1])
    # a tie (7.5) goes to the lower layer; nothing outside the cloud's height range
    assert nearest_layers(z, zs).tolist() == [-1, 0, 0, 1, 1, 2, -1]


# --------------------------------------------------------------------------- settings


class Spec:
    """A stand-in for fabpore.design.PrintSpec."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def __getattr__(self, name):
        return None


def test_slicer_setting_precedence():
    assert resolve_settings(None, SliceOptions()).slicer == "solid"
    assert resolve_settings(Spec(slicer="layers"), SliceOptions()).slicer == "layers"
    s = resolve_settings(Spec(slicer="layers"), SliceOptions(slicer="solid"))
    assert s.slicer == "solid"
    with pytest.raises(InputError) as e:
        resolve_settings(None, SliceOptions(slicer="tets"))
    assert e.value.where == "--slicer"


def test_design_file_slicer_is_read(write_design):
    text = (REPO / "profiles" / "designs" / "fig1a.toml").read_text(encoding="utf-8")
    d = fabpore.load_design(write_design(text + '\n[print]\nslicer = "layers"\n'))
    assert d.print.slicer == "layers"
    assert fabpore.load_design("fig1a").print.slicer is None


# --------------------------------------------------------------------------- fig1a: a prism


def test_fig1a_layers_sections_equal_the_solid_sections():
    (job,) = gcode_jobs(fabpore.load_design("fig1a"), SliceOptions(slicer="layers"))
    assert job.settings.slicer == "layers"
    solid = sections_at(job.solids, job.mids, "solid")
    layers = sections_at(job.solids, job.mids, "layers")
    assert len(layers) == len(solid) == job.layers == 225
    ious = [iou(a, b) for a, b in zip(solid, layers, strict=True)]
    assert min(ious) >= 0.99
    assert all(g.is_valid and not g.is_empty for g in layers)


def test_fig1a_layers_gcode_parses_back_inside_the_build_volume(tmp_path):
    out = tmp_path / "a.gcode"
    proc = run_cli("gcode", "fig1a", "--slicer", "layers", "-q", "-o", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    g = read_gcode(out)
    assert not g.bad_lines
    assert g.header["slicer"] == "layers"
    (job,) = gcode_jobs(fabpore.load_design("fig1a"), SliceOptions())
    assert int(g.header["layers"]) == len(g.layers) == job.layers
    bx, by, bz = job.printer.build_volume
    lo, hi = g.extrusion_bounds
    assert (lo >= 0).all() and (hi <= [bx, by, bz]).all()
    # placed as in solid mode: the prism r = 25 centred on the bed, on the bed, 45 mm tall
    assert (lo[0] + hi[0]) / 2 == pytest.approx(bx / 2, abs=0.5)
    assert (lo[1] + hi[1]) / 2 == pytest.approx(by / 2, abs=0.5)
    assert hi[0] - lo[0] == pytest.approx(50.0 - 0.45, abs=0.5)
    assert g.layers[0].z == pytest.approx(0.2)
    assert hi[2] == pytest.approx(45.0, abs=0.01)


def test_default_gcode_is_unchanged_by_slicer_solid(tmp_path):
    a, b = tmp_path / "a.gcode", tmp_path / "b.gcode"
    assert run_cli("gcode", "fig1a", "-q", "-o", str(a), cwd=tmp_path).returncode == 0
    proc = run_cli("gcode", "fig1a", "--slicer", "solid", "-q", "-o", str(b), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert a.read_bytes() == b.read_bytes()
    assert b"slicer" not in a.read_bytes()


# --------------------------------------------------------------------------- fig3a: porous


def test_fig3a_layers_mode_end_to_end_differs_from_the_solid(tmp_path):
    out = tmp_path / "b.gcode"
    proc = run_cli("gcode", "fig3a", "--slicer", "layers", "-q", "-o", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    g = read_gcode(out)
    assert not g.bad_lines and g.header["slicer"] == "layers"
    (job,) = gcode_jobs(fabpore.load_design("fig3a"), SliceOptions())
    assert len(g.layers) == int(g.header["layers"]) == job.layers
    assert all(layer.extruded > 0 for layer in g.layers)
    bx, by, bz = job.printer.build_volume
    lo, hi = g.extrusion_bounds
    assert (lo >= 0).all() and (hi <= [bx, by, bz]).all()
    # placed and shifted as the solid: inside its placed bounds, as tall
    slo, shi = np.asarray(job.solids[0].bounds)
    assert (lo[:2] >= slo[:2] - 1e-6).all() and (hi[:2] <= shi[:2] + 1e-6).all()
    assert hi[2] == pytest.approx(float(job.tops[-1]), abs=1e-3)
    # the sections are not the solid's: no 3D pores
    solid = sections_at(job.solids, job.mids, "solid")
    layers = sections_at(job.solids, job.mids, "layers")
    ious = np.array([iou(a, b) for a, b in zip(solid, layers, strict=True)])
    assert ious.mean() < 0.9
    assert (ious < 0.8).sum() > len(ious) // 2
    assert all(g.is_valid for g in layers)
    # and the file was printed from them: it is not the solid mode's program
    ref = tmp_path / "solid.gcode"
    job.write(ref, workers=1)
    r = read_gcode(ref)
    assert len(r.layers) == len(g.layers)
    assert abs(g.layer_extruded / r.layer_extruded - 1) > 0.05


def test_fig3a_layers_serial_and_pool_write_the_same_bytes(tmp_path):
    (job,) = gcode_jobs(fabpore.load_design("fig3a"), SliceOptions(slicer="layers"))
    a, b = tmp_path / "serial.gcode", tmp_path / "pool.gcode"
    job.write(a, workers=1)
    job.write(b, workers=2)
    assert a.read_bytes() == b.read_bytes()
    assert b"; slicer = layers\n" in a.read_bytes()
    streamed = "\n".join(job.lines)
    assert "; slicer = layers" in streamed


def test_concave_regions_use_the_solids_resolved_alpha():
    (job,) = gcode_jobs(fabpore.load_design("fig3a"), SliceOptions(slicer="layers"))
    s = job.solids[0]
    assert s.kind == "concave" and s.alpha == pytest.approx(s.meta["alpha_auto"])
    z, xy = cloud_layers(s.points)
    assert len(z) == 10
    got = slice_layers(s, z)  # at each cloud layer's own height: that layer's region
    for g, pts in zip(got, xy, strict=True):
        assert shapely.equals(g, alpha_shape_2d(pts, s.alpha, cover=True))
    # fig3a's 3D α covers every point of most layers: there the region is the 2D alpha shape at α
    same = [shapely.equals(g, alpha_shape_2d(p, s.alpha)) for g, p in zip(got, xy, strict=True)]
    assert sum(same) >= 5


# --------------------------------------------------------------------------- cascades


def test_cascade_parts_each_from_their_own_layers_and_nested_is_refused(tmp_path):
    design = fabpore.load_design("fig6")
    jobs = gcode_jobs(design, SliceOptions(slicer="layers"))
    assert len(jobs) == 3
    for job in jobs:
        (solid,) = job.solids
        z, xy = cloud_layers(solid.points)
        assert all(not g.is_empty for g in slice_layers(solid, job.mids))
        # at α auto the thin rings' 2D alpha shapes would be empty: each layer's own α_cover
        # is used, and every point of the layer lies in its region
        for pts, g in zip(xy, slice_layers(solid, z), strict=True):
            assert shapely.covers(g, shapely.points(pts)).all()
    # --nested needs the clearance, which per-layer regions do not keep: refused, nothing written
    out = tmp_path / "n.gcode"
    line = assert_clean_error(
        run_cli("gcode", "fig6", "--slicer", "layers", "--nested", "-o", str(out), cwd=tmp_path)
    )
    assert line.startswith("fabpore: error: --nested: needs the solid slicer")
    assert not out.exists()


# --------------------------------------------------------------------------- errors


def test_bad_slicer_in_the_design_file(tmp_path):
    text = (REPO / "profiles" / "designs" / "fig1a.toml").read_text(encoding="utf-8")
    design = tmp_path / "bad.toml"
    design.write_text(text + '\n[print]\nslicer = "tets"\n', encoding="utf-8")
    out = tmp_path / "bad.gcode"
    line = assert_clean_error(run_cli("gcode", str(design), "-o", str(out), cwd=tmp_path))
    assert line.startswith("fabpore: error: bad.toml: print.slicer: ")
    assert "solid, layers" in line and "'tets'" in line
    assert not out.exists()


def test_bad_slicer_on_the_command_line(tmp_path):
    out = tmp_path / "bad.gcode"
    line = assert_clean_error(
        run_cli("gcode", "fig1a", "--slicer", "tets", "-o", str(out), cwd=tmp_path)
    )
    assert "--slicer" in line and "'tets'" in line
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
