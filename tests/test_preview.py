"""Previews: picture sizes, where a known toolpath lands in the image, layer choice, G-code reading."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, run_cli
from matplotlib.colors import to_rgb
from PIL import Image

import fabpore
from fabpore import preview as pv
from fabpore.cli import main
from fabpore.errors import InputError
from fabpore.paths import Bead, LayerPlan
from fabpore.solid import Solid

# --------------------------------------------------------------------------- helpers


def png_size(data: bytes) -> tuple[int, int]:
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG"
        return im.size


def png_rgb(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"), dtype=float) / 255.0


def is_background(rgb: np.ndarray) -> bool:
    """White, or the light grey of a grid line."""
    return bool(rgb.min() > 0.85 and np.ptp(rgb) < 0.02)


def alpha_solid(points: np.ndarray, alpha: float, name: str = "") -> Solid:
    """A test solid: Delaunay tets with circumradius ≤ alpha, positively oriented."""
    from scipy.spatial import Delaunay

    t = Delaunay(points).simplices
    p = points[t]
    a = p[:, 1:] - p[:, :1]
    rhs = 0.5 * np.einsum("ijk,ijk->ij", a, a)
    r = np.linalg.norm(np.linalg.solve(a, rhs[..., None])[..., 0], axis=1)
    tets = t[r <= alpha].copy()
    q = points[tets]
    det = np.einsum("ij,ij->i", np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), q[:, 3] - q[:, 0])
    tets[det < 0] = tets[det < 0][:, [1, 0, 2, 3]]
    return Solid(points, tets, "concave", alpha, name)


SQUARE = """\
; a 20 mm square perimeter at (40..60, 40..60), then a diagonal infill line one layer up
G21
G90
M82
G92 E0
G28
G1 Z0.2 F600
G1 X40 Y40 F3000
;TYPE:outer
G1 X60 Y40 E0.665
G1 X60 Y60 E1.330
G1 X40 Y60 E1.995
G1 X40 Y40 E2.660
G92 E0
G1 Z0.4
G1 X45 Y45
;TYPE:infill
G1 X55 Y55 E0.47
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- pure helpers


def test_boundary_faces_single_tet_outward():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = pv.boundary_faces(pts, np.array([[0, 1, 2, 3]]))
    assert faces.shape == (4, 3)
    centre = pts.mean(axis=0)
    for f in faces:
        a, b, c = pts[f]
        n = np.cross(b - a, c - a)
        assert n @ (a - centre) > 0  # right-hand normal points away from the inside


def test_boundary_faces_shared_face_dropped():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    faces = pv.boundary_faces(pts, np.array([[0, 1, 2, 3], [0, 2, 1, 4]]))
    assert len(faces) == 6
    assert not any(set(f) == {0, 1, 2} for f in faces)


def test_boundary_faces_empty():
    assert pv.boundary_faces(np.zeros((0, 3)), np.zeros((0, 4), int)).shape == (0, 3)


@pytest.mark.parametrize(
    ("comment", "kind"),
    [
        ("outer", "outer"),
        ("inner", "inner"),
        ("thin", "thin"),
        ("infill", "infill"),
        ("solid", "solid"),
        ("WALL-OUTER", "outer"),
        ("WALL-INNER", "inner"),
        ("SKIN", "solid"),
        ("FILL", "infill"),
        ("External perimeter", "outer"),
        ("Overhang perimeter", "outer"),
        ("Perimeter", "inner"),
        ("Gap fill", "thin"),
        ("Internal infill", "infill"),
        ("Solid infill", "solid"),
        ("Top solid infill", "solid"),
        ("Skirt/Brim", "skirt"),
        ("SKIRT", "skirt"),
        ("skirt", "skirt"),
        ("brim", "brim"),
        ("SUPPORT", "other"),
        ("", "other"),
    ],
)
def test_gcode_kind(comment, kind):
    assert pv.gcode_kind(comment) == kind


TOPS = np.array([0.2, 0.4, 0.6, 0.8, 1.0])


@pytest.mark.parametrize(
    ("layer", "z", "k"),
    [
        (None, None, 2),  # the middle layer
        (0, None, 0),
        (4, None, 4),
        (None, 0.05, 0),  # inside the first layer
        (None, 0.2, 0),  # a layer's top belongs to it
        (None, 0.21, 1),
        (None, 1.0, 4),
    ],
)
def test_pick_layer(layer, z, k):
    assert pv.pick_layer(TOPS, layer=layer, z=z, where="t") == k


@pytest.mark.parametrize(("layer", "z"), [(5, None), (None, 1.01), (None, 0.0), (None, -1.0)])
def test_pick_layer_out_of_range(layer, z):
    with pytest.raises(InputError):
        pv.pick_layer(TOPS, layer=layer, z=z, where="t")


def test_pick_layer_no_layers():
    with pytest.raises(InputError):
        pv.pick_layer(np.zeros(0), layer=None, z=None, where="t")


# --------------------------------------------------------------------------- G-code reading


def test_read_square_absolute_e(tmp_path):
    g = pv.read_gcode_layers(write(tmp_path, "sq.gcode", SQUARE))
    assert [round(layer.z, 6) for layer in g.layers] == [0.2, 0.4]
    (path,) = g.layers[0].paths
    assert pv.gcode_kind(path.kind) == "outer"
    assert np.allclose(path.xy[[0, -1]], [[40, 40], [40, 40]])
    assert 0.4 < g.width < 0.5  # 0.665 mm of 1.75 filament over 20 mm at 0.2 mm: ≈ 0.44 mm


PRUSA = """\
M83
G1 Z.2 F720
G1 X1 Y1 F9000
;LAYER_CHANGE
;Z:0.2
;HEIGHT:0.2
G1 X10 Y10
;TYPE:External perimeter
;WIDTH:0.45
G1 X20 Y10 E.33
G1 E-.8
G1 X10 Y12
G1 E.8
;TYPE:Perimeter
G1 X20 Y12 E.33
;LAYER_CHANGE
;Z:0.4
G1 Z.4
;TYPE:Solid infill
G1 X20 Y14 E.066
"""


def test_read_prusaslicer_style(tmp_path):
    g = pv.read_gcode_layers(write(tmp_path, "p.gcode", PRUSA))
    assert [round(layer.z, 6) for layer in g.layers] == [0.2, 0.4]
    pic = pv.gcode_picture(g, 0)
    assert [s.kind for s in pic.strokes] == ["outer", "inner"]
    assert len(pic.travels) == 1
    assert np.allclose(pic.travels[0], [[20, 10], [10, 12]])
    assert pic.open_travel.tolist() == [True]  # it retracted: drawn as across open space
    assert [s.kind for s in pv.gcode_picture(g, 1).strokes] == ["solid"]


def test_read_relative_e_and_no_layer_comments(tmp_path):
    text = "M83\nG1 Z0.3\nG1 X0 Y0\nG1 X10 Y0 E0.5\nG1 Z0.6\nG1 X10 Y10 E0.5\nG1 Z0.9\nG1 X0 Y0\n"
    g = pv.read_gcode_layers(write(tmp_path, "r.gcode", text))
    assert [round(layer.z, 6) for layer in g.layers] == [0.3, 0.6]  # 0.9 only travels


def test_read_z_hop_layers_merged(tmp_path):
    text = "M83\nG1 Z0.2\nG1 X0 Y0\nG1 X10 Y0 E0.5\nG1 Z0.6\nG1 X0 Y10\nG1 Z0.2\nG1 X10 Y10 E0.5\n"
    g = pv.read_gcode_layers(write(tmp_path, "h.gcode", text))
    assert len(g.layers) == 1 and len(g.layers[0].paths) == 2


@pytest.mark.parametrize("text", ["", "M104 S200\nM140 S60\n", "G1 X10 Y10\nG1 X20 Y20\n"])
def test_read_nothing_printed(tmp_path, text):
    with pytest.raises(InputError):
        pv.read_gcode_layers(write(tmp_path, "e.gcode", text))


def test_read_missing_file(tmp_path):
    with pytest.raises(InputError):
        pv.read_gcode_layers(tmp_path / "missing.gcode")


# --------------------------------------------------------------------------- pixels


def test_square_perimeter_lands_where_it_should(tmp_path):
    """Each side of the square is red in the picture exactly at the axes transform's pixels."""
    fig = pv.gcode_figure(write(tmp_path, "sq.gcode", SQUARE), layer=0, width_px=800, height_px=700)
    png = pv.figure_png(fig)
    assert png_size(png) == (800, 700)
    img = png_rgb(png)
    ax = fig.axes[0]
    red = np.array(to_rgb(pv.COLOURS["outer"]))

    def pixel(x: float, y: float) -> np.ndarray:
        px, py = ax.transData.transform((x, y))
        return img[round(700 - py - 0.5), round(px - 0.5)]

    for x, y in [(50, 40), (60, 50), (50, 60), (40, 50), (45, 40), (60, 57)]:  # on the sides
        assert np.allclose(pixel(x, y), red, atol=0.02), (x, y, pixel(x, y))
    for x, y in [(50, 50), (47, 52), (55, 43), (50, 38.5), (61.3, 50)]:  # inside and outside
        assert is_background(pixel(x, y)), (x, y, pixel(x, y))
    # the bead is drawn to scale: 0.44 mm wide, so 0.5 mm off the line is background
    px_per_mm = ax.transData.transform((1, 0))[0] - ax.transData.transform((0, 0))[0]
    assert px_per_mm > 10
    assert is_background(pixel(50, 40.5))
    assert np.allclose(pixel(50, 40.15), red, atol=0.02)


def _plan() -> LayerPlan:
    ring = shapely.Polygon(
        [(0, 0), (30, 0), (30, 20), (0, 20)], [[(5, 5), (25, 5), (25, 15), (5, 15)]]
    ).union(shapely.box(30, 9.995, 40, 10.005))  # a 0.01 mm sliver: too narrow to print
    ring = ring.union(shapely.box(35, 15, 35.2, 15.2))  # an island too small to print
    outer = Bead(
        "outer",
        np.array([[0.2, 0.2], [29.8, 0.2], [29.8, 19.8], [0.2, 19.8]]),
        True,
        np.full(4, 0.45),
    )
    inner = Bead(
        "inner",
        np.array([[4.8, 4.8], [25.2, 4.8], [25.2, 15.2], [4.8, 15.2]]),
        True,
        np.full(4, 0.45),
    )
    infill = Bead("infill", np.array([[2, 2], [3, 18]]), False, np.array([0.45]))
    thin = Bead("thin", np.array([[27, 6], [27, 14]]), False, np.array([0.3]))
    return LayerPlan(3, 0.8, 0.2, ring, ((outer, inner, infill, thin),), ring.area, 0.14)


def test_layer_picture_colours_and_dropped_area():
    pic = pv.plan_picture(_plan(), title="test", line_width=0.45)
    assert [s.kind for s in pic.strokes] == ["outer", "inner", "infill", "thin"]
    assert len(pic.travels) == 3
    assert np.allclose(pic.strokes[0].xy[0], pic.strokes[0].xy[-1])  # loops are closed
    assert pic.dropped is not None and pic.dropped.area == pytest.approx(0.14, rel=0.05)
    fig = pv.new_figure(900, 600)
    ax = fig.add_subplot(1, 1, 1)
    pv.draw_layer(ax, pic)
    img = png_rgb(pv.figure_png(fig))

    def pixel(x: float, y: float) -> np.ndarray:
        px, py = ax.transData.transform((x, y))
        return img[round(600 - py - 0.5), round(px - 0.5)]

    section = np.array(to_rgb(pv.COLOURS["section"]))
    assert np.allclose(pixel(15, 0.2), to_rgb(pv.COLOURS["outer"]), atol=0.02)
    assert np.allclose(pixel(15, 4.8), to_rgb(pv.COLOURS["inner"]), atol=0.02)
    assert np.allclose(pixel(27, 10), to_rgb(pv.COLOURS["thin"]), atol=0.02)
    assert np.allclose(pixel(15, 2.5), section, atol=0.02)  # between the perimeters
    assert is_background(pixel(15, 10))  # the hole
    pink = np.array(to_rgb(pv.COLOURS["dropped"]))
    assert np.abs(pixel(37, 10) - pink).max() < 0.15  # the sliver is marked
    assert np.abs(pixel(35.1, 15.1) - pink).max() < 0.15  # so is the tiny island
    assert pv.plan_picture(_plan(), line_width=0.45).dropped_area == pytest.approx(0.14)


def test_model_panel_per_part():
    rng = np.random.default_rng(0)
    infos = []
    for i in range(3):
        pts = rng.uniform(0, 10, (60, 3)) + np.array([20.0 * i, 0, 0])
        s = alpha_solid(pts, 6.0, f"p{i}")
        infos.append(pv.SolidInfo(f"p{i}", s, s.volume, 6.0, 2, 0.4))
    fig = pv.new_figure(1200, 500)
    axes = pv.draw_model(fig, fig.add_gridspec(1, 1)[0, 0], infos, title="three")
    assert len(axes) == 3
    assert png_size(pv.figure_png(fig)) == (1200, 500)
    assert "α = 6 mm" in infos[0].caption and "2 through pores" in infos[0].caption


def test_overhanging_faces_are_those_info_counts() -> None:
    from fabpore.metrics import part_metrics
    from fabpore.model import build_solids

    solid = build_solids(fabpore.load_design("fig3a"))[0]
    faces = pv.boundary_faces(solid.points, solid.tets)
    from fabpore.metrics import overhang_faces

    over = overhang_faces(solid.points, faces)
    v = solid.points[faces[over]]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum()
    assert over.any() and not over.all()
    assert area == pytest.approx(part_metrics(solid)["overhang_area"], rel=1e-4)


def test_model_view_marks_overhangs_on_request(tmp_path: Path) -> None:
    orange = np.array(pv.OVERHANG_COLOUR)

    def orange_share(png: Path) -> float:
        with Image.open(png) as im:
            px = np.asarray(im.convert("RGB"), dtype=float) / 255
        hue = px / np.maximum(px.max(axis=2, keepdims=True), 1e-9)  # shading scales the colour
        return float((np.abs(hue - orange / orange.max()).max(axis=2) < 0.08).mean())

    plain, marked = tmp_path / "p.png", tmp_path / "m.png"
    for out, extra in ((plain, []), (marked, ["--overhangs"])):
        args = ["preview", "fig3a", "-o", str(out), "--view", "model", "-q", *extra]
        assert main(args) == 0
    assert orange_share(plain) < 1e-4 < 0.005 < orange_share(marked)


# --------------------------------------------------------------------------- views


def test_cloud_view_size():
    png = pv.render_design(fabpore.load_design("fig3a"), view="cloud", width_px=640, height_px=320)
    assert png_size(png) == (640, 320)


@pytest.mark.parametrize("view", ["model", "layers", "all"])
def test_view_sizes(view, tmp_path):
    pytest.importorskip("fabpore.model")
    out = tmp_path / f"{view}.png"
    assert (
        main(["preview", "fig3a", "-o", str(out), "--view", view, "--size", "700x500", "-q"]) == 0
    )
    assert png_size(out.read_bytes()) == (700, 500)


def test_palette_png_same_size_smaller(tmp_path):
    fig = pv.design_figure(fabpore.load_design("fig3a"), view="cloud", width_px=500, height_px=300)
    rgb, pal = pv.figure_png(fig), pv.figure_png(fig, palette=True)
    assert png_size(pal) == (500, 300) and len(pal) < len(rgb)
    with Image.open(io.BytesIO(pal)) as im:
        assert im.mode == "P"
    out = tmp_path / "p.png"
    assert main(["preview", "fig3a", "-o", str(out), "--view", "cloud", "--palette", "-q"]) == 0
    assert png_size(out.read_bytes()) == pv.PREVIEW_SIZES["cloud"]


def test_default_size_multi_part(tmp_path):
    out = tmp_path / "fig6.png"
    assert main(["preview", "fig6", "-o", str(out), "--view", "cloud", "-q"]) == 0
    assert png_size(out.read_bytes()) == pv.PREVIEW_SIZES["cloud"]


def test_gcode_default_size_and_z(tmp_path):
    src = write(tmp_path, "sq.gcode", SQUARE)
    out = tmp_path / "sq.png"
    assert main(["preview", str(src), "-o", str(out), "--z", "0.4", "-q"]) == 0
    assert png_size(out.read_bytes()) == pv.PREVIEW_SIZES["layers"]


def test_gcode_all_view(tmp_path):
    src = write(tmp_path, "sq.gcode", SQUARE)
    out = tmp_path / "sq.png"
    assert main(["preview", str(src), "-o", str(out), "--view", "all", "-q"]) == 0
    assert png_size(out.read_bytes()) == pv.GCODE_SIZES["all"]
    fig = pv.gcode_figure(src, view="all", layer=1, width_px=900, height_px=450)
    assert len([a for a in fig.axes if a.name == "3d"]) == 1
    assert png_size(pv.figure_png(fig)) == (900, 450)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "extra",
    [
        ["--view", "sideways"],
        ["--layer", "-1"],
        ["--z", "abc"],
        ["--size", "100"],
        ["--size", "0x100"],
        ["--dpi", "0"],
        ["--layer", "1", "--z", "1"],
    ],
)
def test_usage_errors(tmp_path, extra):
    out = tmp_path / "x.png"
    with pytest.raises(SystemExit) as e:
        main(["preview", "fig3a", "-o", str(out), *extra])
    assert e.value.code == 2
    assert not out.exists()


def _bad(tmp_path: Path, *args: str, capsys) -> str:
    out = tmp_path / "x.png"
    code = main(["preview", *args, "-o", str(out)] if "-o" not in args else ["preview", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("fabpore: error: "), err
    assert not out.exists()
    assert not list(tmp_path.glob("*.png*"))
    return err[0]


def test_layer_out_of_range(tmp_path, capsys):
    src = write(tmp_path, "sq.gcode", SQUARE)
    assert "--layer" in _bad(tmp_path, str(src), "--layer", "2", capsys=capsys)
    assert "--z" in _bad(tmp_path, str(src), "--z", "0.5", capsys=capsys)


def test_unreadable_gcode(tmp_path, capsys):
    (tmp_path / "bin.gcode").write_bytes(bytes(range(256)) * 8)
    _bad(tmp_path, str(tmp_path / "bin.gcode"), capsys=capsys)
    _bad(tmp_path, str(tmp_path / "missing.gcode"), capsys=capsys)


def test_gcode_has_only_the_layers_view(tmp_path, capsys):
    src = write(tmp_path, "sq.gcode", SQUARE)
    assert "--view" in _bad(tmp_path, str(src), "--view", "cloud", capsys=capsys)


def test_wrong_suffix(tmp_path, capsys):
    out = tmp_path / "x.jpg"
    _bad(tmp_path, "fig3a", "-o", str(out), capsys=capsys)
    assert not out.exists()


def test_unknown_design(tmp_path, capsys):
    _bad(tmp_path, "no-such-design", capsys=capsys)


def test_cli_subprocess_error_is_one_line(tmp_path):
    proc = run_cli("preview", "fig3a", "-o", str(tmp_path / "x.png"), "--view", "nope")
    assert_clean_error(proc)
    assert not (tmp_path / "x.png").exists()


def test_a_batch_s_objects_are_boxed_and_named(tmp_path: Path) -> None:
    # the names print-now --cancel-object takes, where their specimens are on the bed
    from fabpore import load_design
    from fabpore.labels import object_footprints
    from fabpore.pipeline import SliceOptions

    path = tmp_path / "b.gcode"
    assert main(["gcode", "fig5", "--realizations", "0:3", "-o", str(path), "-q"]) == 0
    boxes = object_footprints(path.read_text().splitlines())
    assert sorted(b[0] for b in boxes) == ["fig5-r0", "fig5-r1", "fig5-r2"]  # in print order
    fig = pv.gcode_figure(path, layer=10, width_px=900, height_px=800)
    ax = fig.axes[0]
    assert sorted(t.get_text() for t in ax.texts) == ["fig5-r0", "fig5-r1", "fig5-r2"]
    rects = [p for p in ax.patches if type(p).__name__ == "Rectangle" and p.get_linestyle() == "--"]
    got = sorted((round(r.get_x(), 3), round(r.get_y(), 3)) for r in rects)
    assert got == sorted((round(b[1], 3), round(b[2], 3)) for b in boxes)
    # every extruding move of the layer lies in its object's box (the reader's paths)
    g = pv.read_gcode_layers(path)
    xy = np.concatenate([p.xy for p in g.layers[10].paths])
    inside = np.zeros(len(xy), dtype=bool)
    for _, x0, y0, x1, y1 in boxes:
        inside |= (
            (xy[:, 0] >= x0 - 1e-9)
            & (xy[:, 0] <= x1 + 1e-9)
            & (xy[:, 1] >= y0 - 1e-9)
            & (xy[:, 1] <= y1 + 1e-9)
        )
    assert inside.all()
    # a design's batch is named from its job; one object is not
    fig = pv.design_figure(
        load_design("fig5"), view="layers", options=SliceOptions(realizations="0:2")
    )
    assert sorted(t.get_text() for t in fig.axes[0].texts) == ["fig5-r0", "fig5-r1"]
    fig = pv.design_figure(load_design("fig5"), view="layers")
    assert len(fig.axes[0].texts) == 0
