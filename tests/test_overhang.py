"""Overhang speed: perimeters over air slow down, exactly where the layer below ends."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, run_cli

from fabpore import load_design
from fabpore.gcode import overhang_runs, spliced
from fabpore.gcodeio import parse_words
from fabpore.pipeline import SliceOptions, gcode_jobs, sections_at
from fabpore.profiles import load_printer


def _segments(path: Path) -> list[tuple[int, str, np.ndarray, np.ndarray, float, int]]:
    """Every extruding XY move: (layer, ;TYPE:, start, end, feed mm/min, fan duty 0..255)."""
    out = []
    layer, kind, f, fan = -1, "", float("nan"), 0
    x = y = float("nan")
    e_last = 0.0
    for line in path.read_text().splitlines():
        if line.startswith(";LAYER:"):
            layer = int(line[7:])
        elif line.startswith(";TYPE:"):
            kind = line[6:]
        cmd, w = parse_words(line)
        if cmd == "M106":
            fan = int(w.get("S", 255))
        elif cmd == "M107":
            fan = 0
        if cmd not in ("G0", "G1"):
            continue
        f = w.get("F", f)
        nx, ny = w.get("X", x), w.get("Y", y)
        if cmd == "G1" and "E" in w and ("X" in w or "Y" in w) and w["E"] > e_last:
            out.append((layer, kind, np.array([x, y]), np.array([nx, ny]), f, fan))
        if "E" in w:
            e_last = w["E"]
        x, y = nx, ny
    return out


def test_overhanging_perimeters_and_only_they_slow_down(tmp_path: Path) -> None:
    out, plain = tmp_path / "o.gcode", tmp_path / "p.gcode"
    design = load_design("fig3a")
    job = gcode_jobs(design, SliceOptions(overhang_speed=15.0))[0]
    stats = job.write(out, workers=2)
    base = gcode_jobs(design, SliceOptions())[0]
    base_stats = base.write(plain, workers=2)
    sections = sections_at(job.solids, job.mids)
    speeds = job.printer.speeds
    checked = slow = 0
    for layer, kind, a, b, f, _ in _segments(out):
        mid = 0.5 * (a + b)
        if layer < 1 or kind not in ("outer", "inner", "thin"):
            assert f == 60 * min(speeds[kind], speeds["first_layer"] if layer == 0 else 1e9)
            continue
        below = sections[layer - 1]
        over = not shapely.contains_xy(below, mid[0], mid[1])
        if abs(shapely.distance(below.boundary, shapely.Point(mid))) < 1e-3:
            continue  # at the edge to rounding of the printed coordinates
        checked += 1
        slow += over
        assert f == (15.0 * 60 if over else speeds[kind] * 60), (layer, kind, mid, f)
    assert checked > 1000 and 0.01 * checked < slow < 0.2 * checked

    # the same moves, E and all: only feeds differ, and the estimate grows
    def moves(p: Path) -> list[str]:
        return [ln.split(" F")[0] for ln in p.read_text().splitlines() if not ln.startswith(";")]

    assert moves(out) == moves(plain)
    assert stats.filament_mm == pytest.approx(base_stats.filament_mm)
    assert stats.time_s > base_stats.time_s and stats.overhang_mm > 1000
    assert "; overhang_speed = 15" in out.read_text()[:2000]
    assert "overhang_speed" not in plain.read_text()[:2000]


def test_a_prism_has_no_overhang(tmp_path: Path) -> None:
    job = gcode_jobs(load_design("fig1a"), SliceOptions(overhang_speed=10.0))[0]
    assert job.write(tmp_path / "a.gcode", workers=1).overhang_mm == 0.0


def test_the_printer_profile_may_set_it_and_the_command_line_wins(tmp_path: Path) -> None:
    src = Path(__file__).parents[1] / "profiles" / "printers" / "generic-marlin.toml"
    text = src.read_text().replace("\nz = ", "\noverhang = 12.0\nz = ", 1)
    assert "overhang = 12.0" in text
    prof = tmp_path / "slow.toml"
    prof.write_text(text)
    assert load_printer(str(prof)).speeds["overhang"] == 12.0
    d = load_design("fig1a")
    assert gcode_jobs(d, SliceOptions(printer=str(prof)))[0].settings.overhang_speed == 12.0
    got = gcode_jobs(d, SliceOptions(printer=str(prof), overhang_speed=20.0))[0]
    assert got.settings.overhang_speed == 20.0
    assert gcode_jobs(d, SliceOptions())[0].settings.overhang_speed is None


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--overhang-speed", "0"], "--overhang-speed: must be a number > 0"),
        (["--overhang-speed", "x"], "--overhang-speed"),
    ],
)
def test_bad_overhang_speeds_are_refused(tmp_path: Path, args: list[str], says: str) -> None:
    proc = run_cli("gcode", "fig1a", "-o", str(tmp_path / "x.gcode"), *args)
    assert says in assert_clean_error(proc)


def test_bad_overhang_speed_in_a_design_is_refused(write_design) -> None:
    text = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1a.toml").read_text()
    path = write_design(f"{text}\n[print]\noverhang_speed = 5000\n")
    proc = run_cli("gcode", str(path), "-o", str(path.with_suffix(".gcode")))
    assert "print.overhang_speed: must be ≤ 1000" in assert_clean_error(proc)


@pytest.mark.parametrize("solid", [0, 3])
def test_the_overhang_fan_runs_over_air_and_only_there(tmp_path: Path, solid: int) -> None:
    # PETG: the layers at half fan (128), over air 0.7 (178) — PrusaSlicer's bridge fan; with
    # solid layers, their infill over the pores below too (bridges)
    petg = Path(__file__).parents[1] / "profiles" / "materials" / "petg.toml"
    plain_petg = tmp_path / "petg-plain.toml"
    plain_petg.write_text(
        "\n".join(ln for ln in petg.read_text().splitlines() if "overhang_fan" not in ln)
    )
    design = load_design("fig3a")
    opts = {"top_layers": solid, "bottom_layers": solid}
    job = gcode_jobs(design, SliceOptions(material="petg", **opts))[0]
    out, plain = tmp_path / "o.gcode", tmp_path / "p.gcode"
    stats = job.write(out, workers=2)
    base = gcode_jobs(design, SliceOptions(material=str(plain_petg), **opts))[0]
    base_stats = base.write(plain)
    sections = sections_at(job.solids, job.mids)
    over_len = inside_len = 0.0
    hung = Counter()
    for layer, kind, a, b, _, fan in _segments(out):
        if layer < 2 or kind not in ("outer", "inner", "thin", "solid"):
            assert fan in (0, 128), (layer, kind, fan)  # the fan starts at layer 2
            continue
        mid = 0.5 * (a + b)
        below = sections[layer - 1]
        if abs(shapely.distance(below.boundary, shapely.Point(mid))) < 1e-3:
            continue  # at the edge to rounding of the printed coordinates
        length = float(np.hypot(*(b - a)))
        if not shapely.contains_xy(below, mid[0], mid[1]):
            assert fan == 178, (layer, kind, mid)
            over_len += length
            hung[kind] += 1
        else:
            assert fan in (128, 178)
            inside_len += length * (fan == 178)
    assert hung.total() > 500 and stats.overhang_fan_runs > 200
    assert (hung["solid"] > 50) == (solid > 0)
    # on the part below, the fan only stays up between runs closer than GCODE_FAN_JOIN
    assert inside_len <= 2.0 * stats.overhang_fan_runs
    # the same moves, E and times: only the fan's lines are added, each run's two
    text = out.read_text()
    assert "; overhang_fan = 0.7" in text[:3000]
    assert f"; overhangs with more fan = {stats.overhang_fan_runs}" in text[:3000]

    def moves(p: Path) -> list[str]:
        return [ln for ln in p.read_text().splitlines() if not ln.startswith((";", "M106"))]

    assert moves(out) == moves(plain)
    assert stats.time_s == base_stats.time_s and stats.filament_mm == base_stats.filament_mm
    extra = sum(ln.startswith("M106") for ln in out.read_text().splitlines()) - sum(
        ln.startswith("M106") for ln in plain.read_text().splitlines()
    )
    assert extra == 2 * stats.overhang_fan_runs and base_stats.overhang_fan_runs == 0


def test_no_overhang_fan_where_the_layer_runs_as_fast(tmp_path: Path) -> None:
    # PLA runs at full fan: its overhang fan (1.0) is never above a layer's duty
    job = gcode_jobs(load_design("fig3a"), SliceOptions(material="pla"))[0]
    assert job.settings.material.overhang_fan == 1.0
    out = tmp_path / "pla.gcode"
    assert job.write(out, workers=1).overhang_fan_runs == 0
    assert [ln for ln in out.read_text().splitlines() if ln.startswith("M106")] == ["M106 S255"]


@pytest.mark.parametrize(
    ("hang", "lengths", "first", "last"),
    [
        ([0, 1, 1, 0, 1, 0, 0, 1], [1, 1, 1, 1.5, 1, 1, 1, 1], [1, 7], [4, 7]),  # 1.5 mm: joined
        ([1, 0, 0, 1], [1, 1, 1, 1], [0, 3], [0, 3]),  # 2 mm apart: not joined
        ([0, 0], [1, 1], [], []),
        ([1], [3], [0], [0]),
    ],
)
def test_runs_over_air_closer_than_the_join_are_one(
    hang: list[int], lengths: list[float], first: list[int], last: list[int]
) -> None:
    a, b = overhang_runs(np.array(hang, dtype=bool), np.array(lengths, dtype=float), 2.0)
    assert a.tolist() == first and b.tolist() == last
    lines = [f"L{i}" for i in range(len(hang))]
    got = spliced(lines, [(a, 1, ["ON"] * len(a)), (b + 1, 0, ["OFF"] * len(b))])
    assert [ln for ln in got if ln.startswith("L")] == lines
    assert got.count("ON") == got.count("OFF") == len(first)


def test_gcode_says_how_many_overhangs_ran_with_more_fan(tmp_path: Path) -> None:
    out = tmp_path / "f.gcode"
    proc = run_cli("gcode", "fig3a", "--material", "petg", "-o", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    runs = json.loads(proc.stdout)["parts"][0]["overhang_fan_runs"]
    assert runs > 200 and f", {runs} overhangs with more fan" in proc.stderr
    proc = run_cli("gcode", "fig3a", "-o", str(out), "--json")  # PLA: at full fan anyway
    assert json.loads(proc.stdout)["parts"][0]["overhang_fan_runs"] == 0
    assert "overhangs with more fan" not in proc.stderr


def test_a_bad_overhang_fan_is_refused(tmp_path: Path) -> None:
    petg = Path(__file__).parents[1] / "profiles" / "materials" / "petg.toml"
    bad = tmp_path / "hot.toml"
    bad.write_text(petg.read_text().replace("overhang_fan = 0.7", "overhang_fan = 1.5"))
    proc = run_cli("gcode", "fig1a", "--material", str(bad), "-o", str(tmp_path / "x.gcode"))
    msg = assert_clean_error(proc)
    assert "[material] overhang_fan" in msg and "hot.toml" in msg
    assert not (tmp_path / "x.gcode").exists()
