"""``fabpore info DESIGN --gcode FILE``: a G-code file's beads against the design's sections.

The files are fabpore's own (written by ``fabpore gcode``) and hand-written ones in Cura's
dialect; the figures must say where a print is faithful and where it is not (pores filled by
solid layers, walls moved or missing), whoever sliced it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fabpore import fidelity
from fabpore.design import load_design
from fabpore.gcodeio import parse_gcode, read_gcode
from fabpore.model import build_solids
from tests.conftest import run_cli

#: fig3a's stochastic ring (r ~ U[20, 40], concave hull), three cloud layers: 10 mm, 50 layers
RING = """name = "ring"
seed = 1

[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 50
radius = { process = "uniform", a = 20.0, b = 40.0 }
heights = { start = 5.0, step = 5.0, count = 3 }
"""


@pytest.fixture(scope="module")
def ring(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("ring")
    (d / "ring.toml").write_text(RING)
    return d


def _gcode(folder: Path, name: str, *flags: str) -> Path:
    out = folder / f"{name}.gcode"
    if not out.exists():
        proc = run_cli("gcode", str(folder / "ring.toml"), "-o", str(out), "-q", *flags)
        assert proc.returncode == 0, proc.stderr
    return out


def _info(*args: str) -> dict:
    proc = run_cli("info", *args, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _code(*args: str) -> tuple[int, str]:
    proc = run_cli("info", *args)
    return proc.returncode, proc.stderr


def test_fabpores_full_infill_print_is_faithful_and_keeps_every_pore(ring: Path) -> None:
    g = _gcode(ring, "full", "--infill", "1")
    doc = _info(str(ring / "ring.toml"), "--gcode", str(g))
    entry = doc["gcode"][0]
    assert entry["parts"] == ["ring"] and entry["layers"] == 50 == len(entry["per_layer"])
    # the acceptance from the file a printer gets: IoU ≥ 0.9 on every layer; and no
    # bare strip inside the last loop (full infill ending a spacing inside it: 0.988)
    assert entry["iou_min"] >= 0.99 and entry["iou_mean"] >= 0.995
    assert entry["covered_share"] >= 0.995 and entry["outside_share"] <= 0.005
    assert entry["outline_share"] >= 0.98
    assert entry["pores"] > 0 and entry["pores_open"] == entry["pores"]
    assert entry["through_columns"] == entry["through_columns_open"] == 1  # the bore
    assert entry["pore_columns"] == entry["pore_columns_open"] >= 1
    assert entry["printed_height"] == pytest.approx(10.0) and entry["height"] == pytest.approx(10)
    # the alignment found fabpore's own placement: the part's middle on the bed's (110, 110)
    (lo, hi) = np.asarray(doc["parts"][0]["bounds"])[:, :2]
    assert entry["shift"] == pytest.approx(110.0 - (lo + hi) / 2, abs=0.01)
    assert entry["excluded_mm"] == 0.0


def _fill_layers(lines: list[str], layers: set[int], w: float = 0.45, h: float = 0.2) -> list[str]:
    """*lines* (absolute E) with, at the end of each of *layers*, lines 0.45 mm apart over the
    whole part's box (80 × 80 mm about (110, 110)) that ignore its holes: a slicer that fills
    the pores there."""
    per_mm = h * (w - h * (1 - math.pi / 4)) / (math.pi * 1.75**2 / 4)
    out: list[str] = []
    e, current = 0.0, -1
    for line in lines:
        if line.startswith(";LAYER:"):
            if current in layers:
                out += ["M83", ";TYPE:solid"]
                for i, y in enumerate(np.arange(70.0, 150.0, w)):
                    x0, x1 = (70.0, 150.0) if i % 2 == 0 else (150.0, 70.0)
                    out += [f"G0 X{x0:.3f} Y{y:.3f}", f"G1 X{x1:.3f} Y{y:.3f} E{80 * per_mm:.5f}"]
                out += ["M82", f"G92 E{e:.5f}"]
            current = int(line[7:])
        words = line.split(";")[0].split()
        if words[:1] in (["G1"], ["G0"]) or words[:1] == ["G92"]:
            for word in words[1:]:
                if word.startswith("E"):
                    e = float(word[1:])
        out.append(line)
    return out


def test_pores_a_slicer_fills_show_as_closed(ring: Path) -> None:
    walls = _gcode(ring, "walls")
    solids = build_solids(load_design(str(ring / "ring.toml")))
    faithful = fidelity.compare(solids, read_gcode(walls), where="w", workers=1)
    filled = parse_gcode(_fill_layers(walls.read_text().splitlines(), {20, 21, 22}))
    f = fidelity.compare(solids, filled, where="f", workers=1)
    assert f.shift == pytest.approx(faithful.shift, abs=0.01)
    for a, b in zip(faithful.layers, f.layers, strict=True):
        assert a.pores == b.pores and a.pores_open == a.pores
        if a.index in (20, 21, 22):
            assert b.pores_open == 0 and b.deposit_area > a.deposit_area
        else:  # the same to the alignment's tolerance (the fill moved its starting point)
            assert b.iou == pytest.approx(a.iou, abs=0.005) and b.pores_open == a.pores_open
    assert f.pores_open < faithful.pores_open == faithful.pores > 0
    # as columns: the ring's bore runs through every layer, open in the faithful print and
    # shut by the three filled layers; every column crossing them is shut too
    cols, cols_open, through, through_open = faithful.columns()
    assert through == through_open == 1 and cols == cols_open >= 1
    assert f.columns()[0] == cols and f.columns()[2:] == (1, 0) and f.columns()[1] < cols
    assert f.pore_volume_open_share < faithful.pore_volume_open_share - 0.01


def test_walls_alone_cover_little_and_the_layer_slicer_misses_the_walls(ring: Path) -> None:
    # two perimeters and no infill: the walls are where they should be, the inside is empty
    w = _info(str(ring / "ring.toml"), "--gcode", str(_gcode(ring, "walls")))["gcode"][0]
    assert w["outline_share"] >= 0.98 and w["pores_open"] == w["pores"]
    assert w["covered_share"] < 0.5 and w["iou_mean"] < 0.5
    # each cloud layer's own 2D alpha shape (slicer = "layers"): not the solid's walls
    lay = _gcode(ring, "layers", "--slicer", "layers")
    s = _info(str(ring / "ring.toml"), "--gcode", str(lay))["gcode"][0]
    assert s["outline_share"] < 0.5 and s["outside_share"] > 0.1


def _cura_rings(
    centre: tuple[float, float], radius: float, layers: int, *, skirt: bool, w: float = 0.45
) -> list[str]:
    """A Cura-dialect file: a purge line, then per layer a skirt (optional) and a 50-gon
    perimeter whose beads' outer edge is the regular 50-gon of *radius* about *centre*."""
    h = 0.2
    area = h * (w - h * (1 - math.pi / 4))  # PrusaSlicer's flow model, as the reader's
    per_mm = area / (math.pi * 1.75**2 / 4)
    t = 2 * math.pi * np.arange(50) / 50
    inset = (radius * math.cos(math.pi / 50) - w / 2) / math.cos(math.pi / 50)
    ring = np.c_[centre[0] + inset * np.cos(t), centre[1] + inset * np.sin(t)]
    out = [";FLAVOR:Marlin", "M83", "G28", "G1 Z0.3 F600", "G1 X5 Y5", "G1 X5 Y100 E10"]
    for k in range(layers):
        z = h * (k + 1)
        out += [f";LAYER:{k}", f"G0 Z{z:.2f}"]
        loops = [("WALL-OUTER", ring)]
        if skirt and k == 0:
            big = np.c_[centre[0] + (radius + 5) * np.cos(t), centre[1] + (radius + 5) * np.sin(t)]
            loops.insert(0, ("SKIRT", big))
        for kind, xy in loops:
            out += [f";TYPE:{kind}", f"G0 X{xy[0, 0]:.3f} Y{xy[0, 1]:.3f}"]
            for a, b in zip(xy, np.roll(xy, -1, axis=0), strict=True):
                e = float(np.hypot(*(b - a))) * per_mm
                out.append(f"G1 X{b[0]:.3f} Y{b[1]:.3f} E{e:.5f}")
    return out


def test_a_cura_file_is_aligned_and_its_skirt_and_purge_left_out() -> None:
    # fig1a: the 50-gon of radius 25 about (100, 100); the file prints it about (150, 80)
    solids = build_solids(load_design("fig1a"))
    read = parse_gcode(_cura_rings((150.0, 80.0), 25.0, 5, skirt=True))
    f = fidelity.compare(solids, read, where="cura.gcode", workers=1)
    assert f.shift == pytest.approx([50.0, -20.0], abs=0.01)
    assert len(f.layers) == 5 and f.printed_height == pytest.approx(1.0)
    skirt = 2 * math.pi * 30 * 0.2 * (0.45 - 0.2 * (1 - math.pi / 4)) / (math.pi * 1.75**2 / 4)
    assert f.excluded_mm == pytest.approx(skirt, rel=0.02)  # the purge is before any layer
    assert f.outline_share >= 0.99 and f.outside_share < 0.01
    # a wall 0.3 mm off the design's edge on a side: those edges are no longer reached
    off = parse_gcode(_cura_rings((150.0, 80.0), 24.6, 5, skirt=False))
    g = fidelity.compare(solids, off, where="off.gcode", workers=1)
    assert g.outline_share < 0.2 and g.covered_share < f.covered_share


def test_the_figures_do_not_depend_on_the_workers(ring: Path) -> None:
    read = read_gcode(_gcode(ring, "walls"))
    solids = build_solids(load_design(str(ring / "ring.toml")))
    one = fidelity.compare(solids, read, where="w", workers=1)
    two = fidelity.compare(solids, read, where="w", workers=2)
    assert one.summary() == two.summary()
    assert [lay.as_dict() for lay in one.layers] == [lay.as_dict() for lay in two.layers]


def test_a_cascade_is_compared_part_by_part_or_nested(tmp_path: Path) -> None:
    out = tmp_path / "c.gcode"
    assert run_cli("gcode", "fig6", "-o", str(out), "-q").returncode == 0
    nested = tmp_path / "n.gcode"
    assert run_cli("gcode", "fig6", "--nested", "-o", str(nested), "-q").returncode == 0
    files = [str(tmp_path / f"c-{k}.gcode") for k in (1, 2, 3)]
    doc = _info("fig6", *[a for f in files for a in ("--gcode", f)])
    assert [e["parts"] for e in doc["gcode"]] == [[p["name"]] for p in doc["parts"]]
    # fig6's rings are walls of one to a few lines: their beads cover them, the thinnest
    # (the inner two rings) with widened single beads that spill over their edges
    for e in doc["gcode"]:
        assert e["covered_share"] > 0.85 and e["iou_mean"] > 0.75 and e["outline_share"] > 0.75
    assert doc["gcode"][0]["outline_share"] > 0.9  # the outer ring, two loops wide
    # each part's file is placed on its own, its middle on the bed's (110, 110): the
    # alignment finds that placement, thin walls and all
    for e, part in zip(doc["gcode"], doc["parts"], strict=True):
        (lo, hi) = np.asarray(part["bounds"])[:, :2]
        assert e["shift"] == pytest.approx(110.0 - (lo + hi) / 2, abs=0.02), e["parts"]
    both = _info("fig6", "--gcode", str(nested))["gcode"]
    assert len(both) == 1 and both[0]["parts"] == [p["name"] for p in doc["parts"]]
    assert both[0]["covered_share"] > 0.85 and both[0]["iou_mean"] > 0.75
    # the nested file is the three parts' beads at once: as much filament as their files
    assert both[0]["extruded_mm"] == pytest.approx(
        sum(e["extruded_mm"] for e in doc["gcode"]), rel=0.02
    )


def test_bad_files_and_options_are_refused_before_any_work(tmp_path: Path) -> None:
    code, err = _code("fig3a", "--gcode", str(tmp_path / "none.gcode"))
    assert code == 2 and "none.gcode: no such file" in err and "Traceback" not in err
    flat = tmp_path / "flat.gcode"
    flat.write_text("G28\nG1 Z0.2\nG1 X10 Y10 E1\nG1 X20 Y10 E2\n")
    code, err = _code("fig3a", "--gcode", str(flat))
    assert code == 2 and "no ;LAYER:" in err
    nothing = tmp_path / "nothing.gcode"
    nothing.write_text(";LAYER:0\nG1 Z0.2\nG0 X10 Y10\n")
    code, err = _code("fig3a", "--gcode", str(nothing))
    assert code == 2 and "extrudes nothing" in err
    code, err = _code("fig6", "--gcode", str(flat), "--gcode", str(flat))
    assert code == 2 and "2 files for 3 parts" in err
    code, err = _code("fig3a", "--gcode", str(flat), "--filament-diameter", "0")
    assert code == 2 and "--filament-diameter" in err
    # another design's print: fig3a's file (80 mm across) is not fig5's (42 mm)
    big = tmp_path / "big.gcode"
    assert run_cli("gcode", "fig3a", "-o", str(big), "-q", "--layer-height", "0.3").returncode == 0
    code, err = _code("fig5", "--gcode", str(big))
    assert code == 2 and "not a print of this design alone" in err
    assert err.count("\n") == 1


def test_the_text_output_says_the_figures(ring: Path) -> None:
    g = _gcode(ring, "walls")
    proc = run_cli("info", str(ring / "ring.toml"), "--gcode", str(g))
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert f"gcode {g} (ring): 50 layers, 10.00 of 10.00 mm printed" in text
    for key in ("IoU", "covered", "walls", "pores", "columns", "filament"):
        assert f"\n  {key} " in text, key
    assert "  pores        125 of 125 open in their layers" in text
    quiet = run_cli("info", str(ring / "ring.toml"), "--gcode", str(g), "-q")
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""


def test_excluded_kinds() -> None:
    for kind in ("SKIRT", "Skirt/Brim", "brim", "Support material", "SUPPORT-INTERFACE",
                 "Wipe tower", "PRIME-TOWER", "Custom"):  # fmt: skip
        assert fidelity.excluded(kind), kind
    for kind in ("", "WALL-OUTER", "External perimeter", "outer", "thin", "Gap fill", "FILL"):
        assert not fidelity.excluded(kind), kind


def test_preview_draws_a_layer_of_the_file_over_the_section(ring: Path, tmp_path: Path) -> None:
    from PIL import Image

    g = _gcode(ring, "walls")
    png = tmp_path / "f.png"
    design = str(ring / "ring.toml")
    proc = run_cli("preview", design, "--gcode", str(g), "--layer", "7", "-o", str(png))
    assert proc.returncode == 0, proc.stderr
    with Image.open(png) as im:
        assert im.size == (1200, 1000)
        colours = {c for _, c in im.convert("RGB").getcolors(1 << 20)}
    # the section covered (green) and bare inside the walls (orange): both drawn
    assert (0x66, 0xBB, 0x6A) in colours and (0xFF, 0xA7, 0x26) in colours
    for args, words in (
        (["--layer", "50"], "prints the design in layers 0..49, not 50"),
        (["--view", "model"], "draws its layers or walls, not --view model"),
    ):
        proc = run_cli("preview", design, "--gcode", str(g), "-o", str(png), *args)
        assert proc.returncode == 2 and words in proc.stderr, proc.stderr
    proc = run_cli("preview", str(g), "--gcode", str(g), "-o", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and "DESIGN is one" in proc.stderr
    assert not (tmp_path / "x.png").exists()
