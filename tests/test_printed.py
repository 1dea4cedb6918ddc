"""``fabpore info DESIGN --gcode FILE --detailed``: the print on the design's voxel grid.

Rasterising (:mod:`fabpore.raster`) against shapely's point-in-polygon, the layers' rows
(:func:`fabpore.printed.print_mask`), and whole files: fabpore's faithful print keeps the
design's porosity and open pores, a print of the convex hull shuts them, a slicer's filled
layers take their share; the design's side is ``info --detailed``'s own figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from fabpore import offset, printed
from fabpore.raster import covered, fill
from tests.conftest import run_cli
from tests.test_fidelity import RING, _fill_layers

VOXEL = "0.5"  # mm: the ring's 80 × 80 × 10 mm on 0.4 M voxels


def _shape() -> shapely.Geometry:
    """Two polygons, one with two holes, one touching a hole's corner region."""
    a = shapely.Point(0, 0).buffer(10, quad_segs=16)
    a = a.difference(shapely.Point(2, 1).buffer(3)).difference(shapely.box(-7, -3, -4, 5))
    return shapely.MultiPolygon(
        [a, shapely.box(12, -2, 17, 9.3).difference(shapely.box(13, 0, 15, 2))]
    )


@pytest.mark.parametrize("origin, h", [((-12.1, -11.7), 0.137), ((-11.03, -10.97), 0.5)])
def test_fill_is_point_in_polygon_at_the_cells_centres(origin: tuple, h: float) -> None:
    g = _shape()
    shape = (int(32 / h), int(24 / h))
    o = np.array(origin)
    i, j = np.indices(shape)
    want = shapely.contains_xy(g, (o[0] + i * h).ravel(), (o[1] + j * h).ravel()).reshape(shape)
    got = fill(offset.ring_paths(g), o, h, shape)
    assert got.shape == shape and want.any()
    # a centre on an edge may fall either way: none here but by round-off
    assert np.count_nonzero(got != want) <= 2
    # shapely's own rings (closed, holes clockwise) give the same cells: orientation and a
    # repeated first vertex do not matter
    rings = [np.asarray(r.coords) for p in g.geoms for r in (p.exterior, *p.interiors)]
    assert np.array_equal(fill(rings, o, h, shape), got)
    assert not fill([], o, h, shape).any()


def test_covered_counts_the_cells_share() -> None:
    # cells of 1 mm centred on integers: the box [0, 2.5] × [-0.5, 0.5] covers cells (1, 0)
    # and (2, 0) whole, (0, 0) half, nothing of the row j = 1
    box = [np.array([[0.0, -0.5], [2.5, -0.5], [2.5, 0.5], [0.0, 0.5]])]
    share = covered(box, np.zeros(2), 1.0, (4, 2), k=4)
    assert share[:, 0] == pytest.approx([0.5, 1.0, 1.0, 0.0])
    assert share[:, 1] == pytest.approx([0.0] * 4)
    # one sample a cell: its centre; on a left edge inside, on a right edge outside
    assert covered(box, np.zeros(2), 1.0, (4, 2), k=1)[:, 0].tolist() == [1.0, 1.0, 1.0, 0.0]
    assert covered(box, np.array([0.5, 0.0]), 1.0, (4, 2), k=1)[:, 0].tolist() == [1, 1, 0, 0]


def test_each_voxel_row_takes_the_layer_whose_thickness_holds_it() -> None:
    grid = printed.VoxelGrid(np.array([0.0, 0.0, 10.05]), (1, 1, 10), 0.1, 0.45)
    # a 0.3 mm first layer, then 0.2 mm ones with a gap between 0.5 and 0.7
    tops, heights = np.array([0.3, 0.5, 0.9]), np.array([0.3, 0.2, 0.2])
    cells = [np.full((1, 1), k % 2 == 0) for k in range(3)]  # layers 0 and 2 printed
    cells[1] = np.ones((1, 1), dtype=bool)
    mask = printed.print_mask(tops, heights, cells, 10.0, grid)[0, 0]
    # row z − base: 0.05 0.15 0.25 | 0.35 0.45 | 0.55 0.65 (gap) | 0.75 0.85 | 0.95 (above)
    assert mask.tolist() == [True] * 5 + [False, False, True, True, False]
    cells[1] = np.zeros((1, 1), dtype=bool)
    assert printed.print_mask(tops, heights, cells, 10.0, grid)[0, 0, 3:5].tolist() == [0, 0]
    assert not printed.print_mask(np.empty(0), np.empty(0), [], 10.0, grid).any()


@pytest.fixture(scope="module")
def ring(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("ringvox")
    (d / "ring.toml").write_text(RING)
    (d / "hull.toml").write_text(
        RING.replace('name = "ring"', 'name = "hull"') + '\n[hull]\nkind = "convex"\n'
    )
    for name, design, flags in (
        ("full", "ring", ("--infill", "1")),
        ("hull", "hull", ("--infill", "1")),
    ):
        out = d / f"{name}.gcode"
        proc = run_cli("gcode", str(d / f"{design}.toml"), "-o", str(out), "-q", *flags)
        assert proc.returncode == 0, proc.stderr
    return d


def _voxels(ring: Path, gcode: Path, *more: str) -> tuple[dict, dict]:
    proc = run_cli(
        "info", str(ring / "ring.toml"), "--gcode", str(gcode), "--detailed", "--voxel", VOXEL,
        "--json", *more,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    return doc["gcode"][0]["voxels"], doc["parts"][0]["detailed"]


def test_a_faithful_print_keeps_the_designs_porosity_and_open_pores(ring: Path) -> None:
    v, detailed = _voxels(ring, ring / "full.gcode")
    assert v["voxel"] == pytest.approx(0.5) and v["line_width"] == detailed["line_width"]
    # the design's side is info --detailed's own figures on the same grid
    assert v["design"] == {k: x for k, x in detailed.items() if k not in ("voxel", "line_width")}
    d, p = v["design"], v["print"]
    assert 0.2 < d["voxel_porosity"] < 0.8
    assert p["voxel_porosity"] == pytest.approx(d["voxel_porosity"], abs=0.02)
    assert p["interconnectivity"] > 0.97
    assert v["solid_iou"] > 0.95 and v["design_covered"] > 0.97
    assert v["pore_kept"] > 0.97 and v["open_pore_kept"] > 0.97
    assert p["wall_thickness"][1] == pytest.approx(d["wall_thickness"][1], rel=0.15)


def test_a_print_of_the_convex_hull_shuts_the_pores(ring: Path) -> None:
    v, _ = _voxels(ring, ring / "hull.gcode")
    d, p = v["design"], v["print"]
    # the hull fills every pore inside it; what stays empty of the annulus (the envelope,
    # radii 20 to 40) is outside the hull's polygon, open to the outside
    assert v["design_covered"] > 0.99 and v["solid_iou"] < 0.6
    assert v["pore_kept"] < 0.6 and p["voxel_porosity"] < 0.6 * d["voxel_porosity"]
    assert v["open_pore_kept"] == pytest.approx(v["pore_kept"], abs=0.01)
    assert p["wall_thickness"][1] > d["wall_thickness"][1]  # one slab, 10 mm thick


def test_layers_a_slicer_fills_take_their_share_of_the_pore_space(
    ring: Path, tmp_path: Path
) -> None:
    faithful, _ = _voxels(ring, ring / "full.gcode")
    lines = (ring / "full.gcode").read_text().splitlines()
    filled = tmp_path / "filled.gcode"
    filled.write_text("\n".join(_fill_layers(lines, set(range(20, 30)))) + "\n")
    v, _ = _voxels(ring, filled)
    # ten layers of fifty filled across: a fifth of the pore space gone, the rest as before
    lost = faithful["pore_kept"] - v["pore_kept"]
    assert 0.12 < lost < 0.28
    assert v["print"]["voxel_porosity"] < faithful["print"]["voxel_porosity"] - 0.05
    assert v["design"] == faithful["design"]


def test_text_output_and_bad_voxel_sizes(ring: Path) -> None:
    g = str(ring / "full.gcode")
    proc = run_cli("info", str(ring / "ring.toml"), "--gcode", g, "--detailed", "--voxel", VOXEL)
    assert proc.returncode == 0, proc.stderr
    for key in ("voxels", "porosity", "pore space", "pore comps", "sizes (p50)"):
        assert f"\n  {key} " in proc.stdout, key
    plain = run_cli("info", str(ring / "ring.toml"), "--gcode", g, "--json")
    assert "voxels" not in json.loads(plain.stdout)["gcode"][0]
    for args, says in (
        (("--voxel", "0.002"), "--voxel: 0.002 mm makes"),
        (("--voxel", "-1"), "--voxel: must be in (0, 1000) mm"),
    ):
        proc = run_cli("info", str(ring / "ring.toml"), "--gcode", g, "--detailed", *args)
        assert proc.returncode == 2 and says in proc.stderr, proc.stderr
        assert proc.stderr.count("\n") == 1 and proc.stdout == ""
    proc = run_cli("info", str(ring / "ring.toml"), "--voxel", "0.5")
    assert proc.returncode == 2 and "give --detailed too" in proc.stderr


def test_a_nested_cascade_is_one_grid_over_its_parts(tmp_path: Path) -> None:
    nested = tmp_path / "n.gcode"
    assert run_cli("gcode", "fig6", "--nested", "-o", str(nested), "-q").returncode == 0
    proc = run_cli("info", "fig6", "--gcode", str(nested), "--detailed", "--voxel", "0.3", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    v = doc["gcode"][0]["voxels"]
    # the three rings' pore spaces together (each its own annulus), not any one part's
    parts = [p["detailed"]["voxel_porosity"] for p in doc["parts"]]
    assert min(parts) < v["design"]["voxel_porosity"] < max(parts)
    assert v["print"]["voxel_porosity"] == pytest.approx(v["design"]["voxel_porosity"], abs=0.08)
    assert v["open_pore_kept"] > 0.8 and v["design_covered"] > 0.85


def test_the_rays_see_a_window_through_a_tube() -> None:
    from fabpore import fidelity

    # a tube of radii 8 to 10 about (0, 0) with a window from 30° to 90°, a strip of wall
    # 0.05 mm thick across the window at 60° (a voxel would miss it; the ray does not), and
    # a sliver 0.01 mm thick at 45°, thinner than any print: a window still
    axis = (np.zeros(2), 7.0, 11.0)
    tube = shapely.Point(0, 0).buffer(10, quad_segs=64).difference(shapely.Point(0, 0).buffer(8))

    def wedge(a0: float, a1: float) -> shapely.Polygon:
        t = np.radians(np.linspace(a0, a1, 32))
        return shapely.Polygon(np.vstack([[0.0, 0.0], 20 * np.c_[np.cos(t), np.sin(t)]]))

    section = tube.difference(wedge(30, 90))
    t60 = np.radians(60)
    sliver = shapely.LineString([(0, 0), (12 * np.cos(t60), 12 * np.sin(t60))])
    section = section.union(sliver.buffer(0.025).intersection(tube))
    t45 = np.radians(45)
    thin = shapely.LineString([(0, 0), (12 * np.cos(t45), 12 * np.sin(t45))])
    section = section.union(thin.buffer(0.005).intersection(tube))
    lines = fidelity.rays(axis)
    assert len(lines) == int(np.ceil(2 * np.pi * 11 / fidelity.WINDOW_STEP))
    angle = 360 * (np.arange(len(lines)) + 0.5) / len(lines)
    # a print of the tube without the sliver, and one with the window half shut (30° to 60°)
    dep = section.difference(sliver.buffer(0.05)).difference(thin.buffer(0.02))
    shut = dep.union(tube.intersection(wedge(30, 60)))
    lay = fidelity._layer(0, 0.2, 0.2, section, offset.region(dep), lines)
    window = (angle > 30.5) & (angle < 89.5)
    assert not lay.ray_design[window & (np.abs(angle - 60) > 0.5)].any()
    assert lay.ray_design[~window & ((angle < 29.5) | (angle > 90.5))].all()
    assert lay.ray_design[np.abs(angle - 60) < 0.1].any()  # the strip stops its ray
    assert not lay.ray_design[np.abs(angle - 45) < 0.5].any()  # the sliver does not
    assert not lay.ray_print[window].any()  # the print leaves the sliver out
    f = fidelity.Fidelity([lay], np.zeros(2), 0.2, 0.0, 1.0)
    w = f.windows()
    assert w["see_through_design"] == pytest.approx(59 / 360, abs=0.01)
    assert w["windows_kept"] == 1.0 and w["wall_kept"] < 1.0
    half = fidelity._layer(0, 0.2, 0.2, section, offset.region(shut), lines)
    w2 = fidelity.Fidelity([half], np.zeros(2), 0.2, 0.0, 1.0).windows()
    assert w2["windows_kept"] == pytest.approx(0.5, abs=0.03)


@pytest.fixture(scope="module")
def fig5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fabpore's fig5 for a printer with relative E (its moves can be cut without
    touching the others' widths)."""
    out = tmp_path_factory.mktemp("fig5vox") / "fig5.gcode"
    proc = run_cli("gcode", "fig5", "--printer", "prusa-mk3s", "-o", str(out), "-q")
    assert proc.returncode == 0, proc.stderr
    return out


def _fig5_windows(path: Path) -> dict:
    proc = run_cli("info", "fig5", "--gcode", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)["gcode"][0]


def _edited(src: Path, dst: Path, centre: np.ndarray, *, cut: bool, band: range = range(0)) -> Path:
    """*src* with its extrusions in the quarter 0°–90° about *centre* made travels (*cut*),
    and a bead round the wall's middle (radius 20.5 mm) added at the end of the *band*
    layers: a slicer that drops a stretch of wall, and one that fills the windows."""
    out, layer = [], -1
    for line in src.read_text().splitlines():
        if line.startswith(";LAYER:"):
            if layer in band:
                k = 720
                a = 2 * np.pi * np.arange(k + 1) / k
                pts = centre + 20.5 * np.c_[np.cos(a), np.sin(a)]
                per_mm = 0.2 * (0.45 - 0.2 * (1 - np.pi / 4)) / (np.pi * 1.75**2 / 4)
                step = float(np.hypot(*(pts[1] - pts[0])))
                out += [";TYPE:band", f"G0 X{pts[0, 0]:.3f} Y{pts[0, 1]:.3f}"]
                out += [f"G1 X{x:.3f} Y{y:.3f} E{step * per_mm:.5f}" for x, y in pts[1:]]
            layer = int(line[7:])
        words = line.split(";")[0].split()
        if cut and words[:1] == ["G1"] and any(w[0] == "E" for w in words[1:]):
            xy = {w[0]: float(w[1:]) for w in words[1:] if w[0] in "XY"}
            if len(xy) == 2:
                ang = np.degrees(np.arctan2(xy["Y"] - centre[1], xy["X"] - centre[0])) % 360
                if ang < 90:
                    line = f"G0 X{xy['X']:.3f} Y{xy['Y']:.3f}"
        out.append(line)
    dst.write_text("\n".join(out) + "\n")
    return dst


def test_fig5s_windows_the_walls_a_slicer_drops_and_the_windows_it_fills(
    fig5: Path, tmp_path: Path
) -> None:
    v = _fig5_windows(fig5)
    # the design: its wall, slivers and all, stops nine rays of ten from the axis; fabpore's
    # widened single beads keep the windows open and print most of the wall
    assert 0.03 < v["see_through_design"] < 0.3
    assert v["windows_kept"] > 0.9 and v["wall_kept"] > 0.5
    centre = 100.0 + np.array(v["shift"])  # the design's axis (100, 100) where the file has it
    cut = _fig5_windows(_edited(fig5, tmp_path / "cut.gcode", centre, cut=True))
    lost = v["wall_kept"] - cut["wall_kept"]
    assert 0.1 < lost < 0.3  # a quarter of the wall gone
    assert cut["windows_kept"] >= v["windows_kept"] - 0.005
    assert cut["see_through_print"] > v["see_through_print"] + 0.1
    band = _fig5_windows(
        _edited(fig5, tmp_path / "band.gcode", centre, cut=False, band=range(10, 15))
    )
    shut = v["windows_kept"] - band["windows_kept"]
    assert 0.12 < shut < 0.28  # five layers of 25 closed all round
    assert band["wall_kept"] >= v["wall_kept"]


def test_preview_draws_the_walls_seen_from_the_axis(fig5: Path, tmp_path: Path) -> None:
    from PIL import Image

    from fabpore.preview import WINDOWS_COLOURS

    out = tmp_path / "walls.png"
    proc = run_cli("preview", "fig5", "--gcode", str(fig5), "--view", "walls", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (560, 1400, 3)
    # every kind of pixel is there: fabpore's fig5 keeps most of the wall and the windows,
    # shuts some, misses some
    counts = {}
    for name, colour in WINDOWS_COLOURS.items():
        rgb = np.array([int(colour[k : k + 2], 16) for k in (1, 3, 5)])
        counts[name] = int(np.all(img == rgb, axis=2).sum())
    assert counts["wall"] > 2 * counts["missing"] > 0
    assert counts["open"] > 3 * counts["closed"] > 0
    for args, says in (
        (["--view", "walls"], "--view walls: draws a G-code file's print"),
        (["--view", "walls", "--gcode", str(fig5), "--layer", "3"], "no --layer or --z"),
    ):
        proc = run_cli("preview", "fig5", *args, "-o", str(tmp_path / "x.png"))
        assert proc.returncode == 2 and says in proc.stderr, proc.stderr
        assert not (tmp_path / "x.png").exists()
