"""Design → G-code jobs: settings precedence, placement, safety before writing, file and stream.

The first half runs on a hand-made ring solid with a minimal test planner (one loop per
contour); the second half runs the real command on every built-in design once the model and
toolpath stages are installed.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import assert_clean_error, python_output, run_cli
from test_gcode_support import ring_solid

from fabpore.errors import GeometryError, InputError, ProfileError, SafetyError
from fabpore.gcodeio import parse_gcode, read_gcode
from fabpore.paths import Bead, LayerPlan
from fabpore.pipeline import (
    PLAN_CHUNK,
    SliceOptions,
    add_slicing_arguments,
    gcode_jobs,
    make_jobs,
    placement_offset,
    resolve_settings,
    slice_options_from_args,
    task_bounds,
)
from fabpore.profiles import load_printer


class Spec:
    """A stand-in for fabpore.design.PrintSpec."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def __getattr__(self, name):
        return None


def loops_planner(solids, tops, mids, cfg, calls=None):
    """Slice with fabpore.slicer and print one loop w/2 inside every ring of the section."""
    from fabpore.slicer import slice_solid

    heights = np.diff(tops, prepend=0.0)
    sections = [slice_solid(s, mids) for s in solids]
    for k in range(len(tops)):
        if calls is not None:
            calls.append(k)
        region = shapely.union_all([sec[k] for sec in sections])
        inner = region.buffer(-cfg.line_width / 2)
        beads = []
        for poly in getattr(inner, "geoms", [inner]):
            if poly.is_empty:
                continue
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords)[:-1]
                beads.append(Bead("outer", xy, True, np.full(len(xy), cfg.line_width)))
        yield LayerPlan(
            k, float(tops[k]), float(heights[k]), region, (tuple(beads),), region.area, 0.0
        )


def test_options_from_the_command_line() -> None:
    p = argparse.ArgumentParser()
    add_slicing_arguments(p)
    args = p.parse_args(["--layer-height", "0.3", "--printer", "prusa-mk3s", "--nested"])
    o = slice_options_from_args(args)
    assert o.layer_height == 0.3 and o.printer == "prusa-mk3s" and o.nested
    assert o.line_width is None and o.perimeters is None
    assert slice_options_from_args(p.parse_args(["--placement", "50,60"])).placement == (50, 60)
    with pytest.raises(SystemExit):
        p.parse_args(["--infill", "1.5"])


def test_precedence_profile_design_cli() -> None:
    s = resolve_settings(None, SliceOptions())
    assert (s.printer.name, s.material.name, s.layer_height, s.perimeters) == (
        "generic-marlin",
        "pla",
        0.2,
        2,
    )
    spec = Spec(printer="prusa-mk3s", layer_height=0.3, perimeters=3, material="petg")
    s = resolve_settings(spec, SliceOptions())
    assert (s.printer.name, s.material.name, s.layer_height, s.first_layer_height) == (
        "prusa-mk3s",
        "petg",
        0.3,
        0.3,
    )
    s = resolve_settings(spec, SliceOptions(layer_height=0.1, printer="creality-ender3"))
    assert (s.printer.name, s.layer_height, s.perimeters) == ("creality-ender3", 0.1, 3)


def test_unprintable_settings_name_their_source() -> None:
    with pytest.raises(InputError, match="--line-width: 2 mm is not printable"):
        resolve_settings(None, SliceOptions(line_width=2.0))
    with pytest.raises(InputError, match=r"fig: \[print\] layer_height"):
        resolve_settings(Spec(layer_height=0.9), SliceOptions(), design="fig")
    with pytest.raises(ProfileError, match="no-such"):
        resolve_settings(None, SliceOptions(material="no-such"))


def test_placement_offset() -> None:
    printer = load_printer("prusa-mk3s")
    b = np.array([[40.0, 50.0, 5.0], [80.0, 70.0, 15.0]])
    assert placement_offset(b, printer, "center").tolist() == [65.0, 45.0, -5.0]
    assert placement_offset(b, printer, "design").tolist() == [0.0, 0.0, -5.0]
    assert placement_offset(b, printer, (10.0, 20.0)).tolist() == [-50.0, -40.0, -5.0]


def test_job_is_placed_and_written_with_totals(tmp_path: Path) -> None:
    solid = ring_solid()
    settings = resolve_settings(None, SliceOptions(printer="prusa-mk3s"))
    (job,) = make_jobs([solid], settings, title="ring", planner=loops_planner)
    lo, hi = job.solids[0].bounds
    assert np.allclose((lo[:2] + hi[:2]) / 2, [125.0, 105.0]) and lo[2] == 0.0
    assert job.layers == 50 and job.printer.baud == 115200
    stats = job.write(tmp_path / "ring.gcode")
    g = read_gcode(tmp_path / "ring.gcode")
    assert g.bad_lines == [] and len(g.layers) == 50
    assert float(g.header["filament used [mm]"]) == pytest.approx(stats.filament_mm, abs=0.01)
    assert g.layer_extruded == pytest.approx(stats.filament_mm, rel=1e-4)
    assert float(g.header["estimated printing time [s]"]) == pytest.approx(stats.time_s, abs=1)
    bx, by, bz = job.printer.build_volume
    assert (g.extrusion_bounds[0] >= 0).all()
    assert (g.extrusion_bounds[1] <= [bx, by, bz]).all()
    assert g.extrusion_bounds[1, 2] == pytest.approx(10.0, abs=0.01)
    # the streamed program: same body, totals in a footer
    streamed = list(job.lines)
    assert job.stats.filament_mm == pytest.approx(stats.filament_mm)
    assert streamed[-1].startswith("; dropped area")
    assert parse_gcode(streamed).layer_extruded == pytest.approx(g.layer_extruded)
    assert "; totals (time, filament, dropped area) = at the end of the file (streamed)" in streamed


def test_streamed_job_slices_as_it_goes() -> None:
    calls: list[int] = []

    def planner(*a):
        return loops_planner(*a, calls=calls)

    settings = resolve_settings(None, SliceOptions())
    (job,) = make_jobs([ring_solid()], settings, planner=planner)
    for line in job.lines:
        if line == ";LAYER:2":
            break
    assert calls == [0, 1, 2]


def test_off_the_bed_is_refused_before_slicing() -> None:
    calls: list[int] = []
    settings = resolve_settings(Spec(placement="design"), SliceOptions())
    solid = ring_solid()  # design x in 40..80
    far = type(solid)(solid.points - [50.0, 0.0, 0.0], solid.tets, "concave", 5.0, "ring")
    with pytest.raises(SafetyError, match=r"ring: layer 0: X -10.000 is below 0 by 10.000 mm"):
        make_jobs([far], settings, planner=lambda *a: loops_planner(*a, calls=calls))
    assert calls == []


def test_hot_material_is_refused(tmp_path: Path) -> None:
    hot = tmp_path / "hot.toml"
    text = (Path(__file__).parent.parent / "profiles/materials/petg.toml").read_text()
    hot.write_text(text.replace("hotend_temp = 245.0", "hotend_temp = 280.0"))
    settings = resolve_settings(None, SliceOptions(printer="creality-ender3", material=str(hot)))
    with pytest.raises(SafetyError, match=r"hotend_temp: 280 °C exceeds .* 260 °C by 20 °C"):
        make_jobs([ring_solid()], settings, planner=loops_planner)


def test_nested_prints_all_parts_in_one_job() -> None:
    outer = ring_solid(r_in=15.0, r_out=20.0)
    inner = ring_solid(r_in=8.0, r_out=14.0, z1=12.0)
    inner = type(inner)(inner.points, inner.tets, "concave", 5.0, "ring-2")
    settings = resolve_settings(None, SliceOptions(nested=True))
    (job,) = make_jobs([outer, inner], settings, title="rings", planner=loops_planner)
    assert job.layers == 50
    g = parse_gcode(job.lines)
    loops = [len(layer.paths) for layer in g.layers]
    assert loops[0] == 4 and loops[-1] == 2  # both rings low down, the outer one alone on top
    jobs = make_jobs([outer, inner], resolve_settings(None, SliceOptions()), planner=loops_planner)
    assert [j.layers for j in jobs] == [50, 35]


# --------------------------------------------------------------------------- the real pipeline

_STAGES = all(importlib.util.find_spec(m) for m in ("fabpore.model", "fabpore.toolpath"))
needs_stages = pytest.mark.skipif(not _STAGES, reason="model/toolpath stages not installed yet")
BUILTIN = ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6")


def _teed_jobs(name: str, options: SliceOptions):
    """The design's jobs, each keeping the plans it streams (to check the G-code against)."""
    import fabpore
    from fabpore import model
    from fabpore.pipeline import _geometry_planner

    design = fabpore.load_design(name)
    settings = resolve_settings(design.print, options, design=name)
    kept: list[list[LayerPlan]] = []

    def planner(*a):
        mine: list[LayerPlan] = []
        kept.append(mine)
        for plan in _geometry_planner(*a):
            mine.append(plan)
            yield plan

    jobs = make_jobs(model.build_solids(design), settings, title=design.name, planner=planner)
    return jobs, kept


@needs_stages
@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_designs_slice_and_parse_back(name: str) -> None:
    from fabpore.gcode import cross_section

    jobs, kept = _teed_jobs(name, SliceOptions())
    for job in jobs:
        g = parse_gcode(job.lines)
        plans = kept[-1]
        assert g.bad_lines == []
        bx, by, bz = job.printer.build_volume
        lo, hi = g.bounds
        assert (lo >= np.array([*job.printer.min_xy, 0.0]) - 1e-6).all() and (
            hi <= [bx, by, bz]
        ).all()
        assert (g.extrusion_bounds[0] >= 0).all() and (g.extrusion_bounds[1] <= [bx, by, bz]).all()
        height = float(np.ptp(np.asarray(job.solids[0].bounds)[:, 2]))
        assert abs(len(g.layers) - height / job.settings.layer_height) <= 1
        assert len(plans) == len(g.layers) == job.layers
        # E = Σ segment length × h(w − h(1 − π/4)) / filament area, layer by layer
        area_f = math.pi * job.printer.filament_diameter**2 / 4
        for plan, layer in zip(plans, g.layers, strict=True):
            want = sum(
                float((b.segment_lengths * cross_section(plan.height, b.width)).sum())
                for island in plan.islands
                for b in island
            )
            want *= job.material.flow / area_f
            assert layer.extruded == pytest.approx(want, rel=1e-3, abs=1e-4)
            assert layer.z == pytest.approx(plan.z) or not plan.islands


@needs_stages
@pytest.mark.parametrize("name", BUILTIN)
def test_full_infill_deposits_the_solids_volume(name: str) -> None:
    import fabpore

    design = fabpore.load_design(name)
    # The thick parts at coarse layers (fig1a: 150 layers, fig3a/fig3b: 150 instead of 225,
    # for the run time); the thin-walled fig5 and fig6 (25 layers each) at their own.
    thick = name in ("fig1a", "fig1c", "fig3a", "fig3b")
    coarse = {"layer_height": 0.3, "line_width": 0.5} if thick else {}
    options = SliceOptions(infill=1.0, top_layers=1000, bottom_layers=1000, **coarse)
    jobs = gcode_jobs(design, options)
    assert len(jobs) == (3 if name == "fig6" else 1)  # each part of the cascade on its own
    for job in jobs:
        g = parse_gcode(job.lines, paths=False)
        deposited = g.deposited_volume(job.printer.filament_diameter)
        assert deposited == pytest.approx(job.volume, rel=0.05), job.name


@needs_stages
def test_cli_writes_one_file_per_part(tmp_path: Path) -> None:
    out = tmp_path / "fig6.gcode"
    proc = run_cli("gcode", "fig6", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["fig6-1.gcode", "fig6-2.gcode", "fig6-3.gcode"]
    assert "layers" in proc.stderr and "filament" in proc.stderr and "dropped" in proc.stderr
    for path in tmp_path.iterdir():
        assert int(read_gcode(path, paths=False).header["layers"]) > 0
    import fabpore

    (nested,) = gcode_jobs(fabpore.load_design("fig6"), SliceOptions(nested=True))
    assert len(nested.solids) == 3 and nested.name == "fig6"


def test_cli_json_summarises_every_part(tmp_path: Path) -> None:
    import json

    proc = run_cli("gcode", "fig6", "-o", "f.gcode", "--json", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # -q: no summary lines; the JSON alone on stdout
    doc = json.loads(proc.stdout)
    assert doc["design"] == "fig6"
    assert [p["name"] for p in doc["parts"]] == ["fig6-1", "fig6-2", "fig6-3"]
    for part in doc["parts"]:
        path = tmp_path / part["file"]
        assert part["bytes"] == path.stat().st_size
        g = read_gcode(path, paths=False)
        assert part["layers"] == int(g.header["layers"]) == len(g.layers)
        assert part["time_s"] == pytest.approx(
            float(g.header["estimated printing time [s]"]), abs=1
        )
        assert part["filament_mm"] == pytest.approx(g.layer_extruded, rel=1e-4)
        assert part["dropped_area"] == pytest.approx(
            float(g.header["dropped area [mm2]"]), abs=1e-3
        )
        assert 0 < part["dropped_share"] < 0.05 and part["retractions"] > 0
        assert (part["printer"], part["material"]) == ("generic-marlin", "pla")


@needs_stages
def test_cli_refuses_off_the_bed_and_too_hot(tmp_path: Path, write_design) -> None:
    text = (Path(__file__).parent.parent / "profiles/designs/fig3a.toml").read_text()
    off = write_design(
        text.replace("center = [100.0, 100.0]", "center = [20.0, 100.0]")
        + '\n[print]\nplacement = "design"\n'
    )
    out = tmp_path / "off.gcode"
    msg = assert_clean_error(run_cli("gcode", str(off), "-o", str(out)))
    assert "below 0 by" in msg and "layer" in msg
    assert not out.exists() and not list(tmp_path.glob(".off.gcode*"))
    hot = tmp_path / "hot.toml"
    pla = (Path(__file__).parent.parent / "profiles/materials/pla.toml").read_text()
    hot.write_text(pla.replace("hotend_temp = 210.0", "hotend_temp = 290.0"))
    args = (
        "gcode",
        "fig3a",
        "--material",
        str(hot),
        "--printer",
        "creality-ender3",
        "-o",
        str(out),
    )
    msg = assert_clean_error(run_cli(*args))
    assert "exceeds" in msg and "260" in msg
    assert not out.exists()


@needs_stages
def test_parallel_planning_writes_the_same_bytes_as_the_stream(tmp_path: Path) -> None:
    import fabpore
    from fabpore.gcode import GcodeStats

    options = SliceOptions(
        infill=0.2, top_layers=3, bottom_layers=3, seam="random", layer_height=0.4, line_width=0.5
    )
    (job,) = gcode_jobs(fabpore.load_design("fig1a"), options)
    assert job.layers > 2 * PLAN_CHUNK
    job.write(tmp_path / "a.gcode", workers=2)
    body = list(job.body(GcodeStats()))  # serial
    text = (tmp_path / "a.gcode").read_text().split("\n")
    i = text.index(";LAYER:0")
    assert text[i : i + len(body)] == body
    assert len({ln for ln in body if ln.startswith(";TYPE:")}) >= 3  # inner/outer/infill/solid


def test_task_bounds_cover_every_layer_once_and_shrink_towards_the_end() -> None:
    for n in range(300):
        bounds = task_bounds(n)
        sizes = [b - a for a, b in bounds]
        assert [a for a, _ in bounds] == [0, *[b for _, b in bounds[:-1]]][: len(bounds)]
        assert sum(sizes) == n and all(0 < k <= PLAN_CHUNK for k in sizes)
        assert sizes == sorted(sizes, reverse=True) or n < 2 * PLAN_CHUNK
    sizes = [b - a for a, b in task_bounds(247)]  # the 50k design at 0.2 mm
    assert sizes[0] >= 19 and sizes[-2:] == [2, 2] and len(sizes) == 16


def test_the_pool_submits_a_parts_top_cap_before_the_rest_of_its_tail() -> None:
    # The last task (the top cap, a part's dearest layers) starts right after the whole
    # chunks: in FIFO order it started last and the other worker waited for it (0.16-0.24 s
    # at 50k against 0.00-0.09 s). Every task once, whole chunks in order first.
    from fabpore.pipeline import submission_order, task_tail

    for n in range(300):
        order, k = submission_order(n), len(task_bounds(n))
        assert sorted(order) == list(range(k))
        head = k - len(task_tail(n))
        assert order[:head] == list(range(head))
    assert submission_order(247) == [*range(12), 15, 12, 13, 14]  # the 50k design
    assert submission_order(20) == list(range(len(task_bounds(20))))  # one tail task


@needs_stages
def test_a_pool_reads_reordered_tasks_back_in_layer_order(tmp_path: Path) -> None:
    from fabpore.gcode import GcodeStats
    from fabpore.pipeline import PlanningPool, submission_order

    solid = ring_solid()
    (job,) = make_jobs([solid], resolve_settings(None, SliceOptions()))
    assert submission_order(job.layers) != sorted(submission_order(job.layers))
    with PlanningPool([job], 2) as pool:
        assert [i for _, i, _ in pool._stream] == submission_order(job.layers)
        job.write(tmp_path / "p.gcode", pool=pool)
    body = list(job.body(GcodeStats()))  # serial, in this process
    text = (tmp_path / "p.gcode").read_text().split("\n")
    i = text.index(";LAYER:0")
    assert text[i : i + len(body)] == body


@needs_stages
def test_one_planning_pool_serves_every_part_of_a_cascade(tmp_path: Path) -> None:
    import fabpore
    from fabpore.gcode import GcodeStats
    from fabpore.pipeline import PlanningPool

    jobs = gcode_jobs(fabpore.load_design("fig6"), SliceOptions())
    assert len(jobs) == 3
    with PlanningPool(jobs, 2) as pool:
        for k, job in enumerate(jobs):
            job.write(tmp_path / f"{k}.gcode", pool=pool)
    for k, job in enumerate(jobs):
        body = list(job.body(GcodeStats()))  # serial, in this process
        text = (tmp_path / f"{k}.gcode").read_text().split("\n")
        i = text.index(";LAYER:0")
        assert text[i : i + len(body)] == body


@needs_stages
def test_a_geos_failure_is_retried_on_snapped_sections_then_named(monkeypatch) -> None:
    import shapely.errors

    from fabpore import toolpath

    real = toolpath.plan_layers
    calls = []

    def flaky(sections, *a, **kw):
        calls.append(len(sections))
        if len(calls) == 1:
            raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")
        yield from real(sections, *a, **kw)

    monkeypatch.setattr(toolpath, "plan_layers", flaky)
    (job,) = make_jobs([ring_solid()], resolve_settings(None, SliceOptions()))
    tasks = len(task_bounds(50))
    assert len(list(job.plans())) == 50 and len(calls) == tasks + 1  # the first task twice

    def broken(sections, *a, **kw):
        yield from itertools.islice(real(sections, *a, **kw), 3)
        raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")

    monkeypatch.setattr(toolpath, "plan_layers", broken)
    with pytest.raises(GeometryError, match=r"layer 3 \(z = 0.800 mm\): planning the toolpath"):
        list(job.plans())


@pytest.mark.parametrize("workers", [1, 2])
def test_a_geos_failure_in_slicing_is_a_geometry_error_naming_the_layers(
    tmp_path: Path, monkeypatch, workers: int
) -> None:
    # Fault injection: GEOS giving up on a layer's sections (as coverage_union_all did on a
    # degenerate cloud) must reach the user as one GeometryError (exit 2), from the serial
    # path and from the forked workers alike, and leave no file.
    import shapely.errors

    import fabpore.pipeline as pipeline

    def failing(solids, zs, slicer="solid", *, regions=False):
        raise shapely.errors.GEOSException("TopologyException: injected")

    monkeypatch.setattr(pipeline, "sections_at", failing)
    (job,) = make_jobs([ring_solid()], resolve_settings(None, SliceOptions()), title="ring")
    out = tmp_path / "ring.gcode"
    with pytest.raises(GeometryError) as e:
        job.write(out, workers=workers)
    assert e.value.where.startswith("layers 0–")
    assert "slicing the solid failed in GEOS: TopologyException: injected" in e.value.what
    assert not out.exists()


def _run_on_a_pty(args: list[str], cwd: Path, size: tuple[int, int] | None) -> bytes:
    """Run ``python -m fabpore *args`` with stdout and stderr on a pseudo-terminal; its output."""
    import fcntl
    import os
    import pty
    import struct
    import subprocess
    import sys
    import termios

    master, slave = pty.openpty()
    if size is not None:
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", size[1], size[0], 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "fabpore", *args], stdout=slave, stderr=slave, cwd=cwd
    )
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 1 << 16)
        except OSError:  # the child closed its side
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    assert proc.wait(timeout=120) == 0, out
    return out


@pytest.mark.parametrize("size", [(100, 30), (0, 0)])
def test_gcode_shows_a_progress_bar_on_a_terminal(tmp_path: Path, size) -> None:
    # (0, 0): a pseudo-terminal without a size (script(1), IDE consoles), where tqdm alone
    # would draw nothing
    out = _run_on_a_pty(["gcode", "fig5", "-o", "f.gcode"], tmp_path, size)
    frames = out.split(b"\r")
    bars = [f for f in frames if f.startswith(b"fig5:") and b"/25 [" in f and b"layer/s" in f]
    assert len(bars) >= 2, out  # drawn at 0/25, then updated
    assert b"f.gcode: 25 layers" in out
    # not on a pipe
    piped = run_cli("gcode", "fig5", "-o", "g.gcode", cwd=tmp_path)
    assert piped.returncode == 0 and "layer/s" not in piped.stderr and "\r" not in piped.stderr


def _first_types(path: Path) -> list[str]:
    """The first ``;TYPE:`` of every layer of a G-code file."""
    out, want = [], False
    for line in path.read_text().splitlines():
        if line.startswith(";LAYER:"):
            want = True
        elif want and line.startswith(";TYPE:"):
            out.append(line[6:])
            want = False
    return out


def test_outer_first_from_the_cli_and_the_design(tmp_path: Path, write_design) -> None:
    # fig1a: one island a layer, two loops; the outer loop is printed last by default
    base = ["gcode", "fig1a", "-q", "--perimeters", "2"]
    assert run_cli(*base, "-o", "a.gcode", cwd=tmp_path).returncode == 0
    assert set(_first_types(tmp_path / "a.gcode")) == {"inner"}
    assert run_cli(*base, "--outer-first", "-o", "b.gcode", cwd=tmp_path).returncode == 0
    first = _first_types(tmp_path / "b.gcode")
    assert len(first) == 225 and set(first) == {"outer"}
    text = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1a.toml").read_text()
    design = write_design(text + "\n[print]\nouter_first = true\n")
    assert run_cli("gcode", str(design), "-q", "-o", "c.gcode", cwd=tmp_path).returncode == 0
    assert set(_first_types(tmp_path / "c.gcode")) == {"outer"}
    # the command line overrides the design
    proc = run_cli("gcode", str(design), "-q", "--no-outer-first", "-o", "d.gcode", cwd=tmp_path)
    assert proc.returncode == 0 and set(_first_types(tmp_path / "d.gcode")) == {"inner"}
    bad = write_design(text + '\n[print]\nouter_first = "yes"\n', "bad.toml")
    line = assert_clean_error(run_cli("gcode", str(bad), "-o", "e.gcode", cwd=tmp_path))
    assert "print.outer_first: must be true or false" in line
    assert not (tmp_path / "e.gcode").exists()


@pytest.mark.parametrize("backend", ["auto", "qhull"])
def test_the_writer_and_planner_modules_are_imported_while_hxt_runs(backend: str) -> None:
    # gcode_jobs imports them on a thread during HXT (which releases the GIL) and joins it
    # before returning, so that no thread is importing when the planning pool forks; with
    # Qhull no thread starts and nothing is imported early. A fresh interpreter each time.
    import os
    import subprocess
    import sys

    from fabpore import delaunay

    if backend == "auto" and not delaunay.have_hxt():
        pytest.skip("gmsh is not installed")
    code = (
        "import sys, threading, fabpore\n"
        "from fabpore import pipeline, delaunay\n"
        "jobs = pipeline.gcode_jobs(fabpore.load_design('fig3a'), pipeline.SliceOptions())\n"
        "print(all(m in sys.modules for m in pipeline._WARM_MODULES),\n"
        "      [t.name for t in threading.enumerate() if t.name == 'fabpore-warmup'],\n"
        "      delaunay._ON_HXT,\n"
        "      'fabpore.gcode' in sys.modules\n"
        "      and sys.modules['fabpore.gcode']._tables.cache_info().currsize or 0)\n"
    )
    env = {**os.environ, "FABPORE_DELAUNAY": backend}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    # and the writer's number tables (3 and 5 decimals) are built then too
    expected = ["True", "[]", "[]", "2"] if backend == "auto" else ["False", "[]", "[]", "0"]
    assert out == expected


@pytest.mark.parametrize("preset", [None, "2"])
def test_the_cli_loads_openblas_on_one_thread_unless_told(preset: str | None) -> None:
    # OpenBLAS's worker threads spin after each call on the core the planning needs: the
    # command line starts numpy with none (a user's own OPENBLAS_NUM_THREADS stays). Counted
    # in /proc: the threads a fresh interpreter has after numpy's first SVD.
    import os
    import subprocess
    import sys

    if not os.path.isdir("/proc/self/task") or (os.cpu_count() or 1) < 2:
        pytest.skip("needs Linux's /proc and two cores (OpenBLAS starts no thread on one)")
    blas = np.__config__.CONFIG.get("Build Dependencies", {}).get("blas", {}).get("name", "")
    if "openblas" not in str(blas).lower():
        pytest.skip(f"numpy is built on {blas or 'an unknown BLAS'}, not OpenBLAS")
    code = (
        "import os\n"
        "before = len(os.listdir('/proc/self/task'))\n"
        "from fabpore import cli\n"
        "cli.main(['list'])\n"
        "import numpy\n"
        "numpy.linalg.svd(numpy.ones((20000, 3)), compute_uv=False)\n"
        "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')) - before)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    if preset is None:
        assert out[-2:] == ["1", "0"]  # no OpenBLAS thread beside the main one
    else:
        assert out[-2] == preset and int(out[-1]) >= 1  # the user's threads


def test_the_parser_and_light_commands_need_no_numpy():
    """Building the parser (every command's options, the slicing ones included) and running
    ``list`` or ``--help`` import no numpy: they start in about half the time."""
    code = (
        "import sys\n"
        "from fabpore import cli\n"
        "cli.build_parser()\n"
        "heavy = sorted(m for m in ('numpy', 'shapely', 'scipy', 'trimesh') if m in sys.modules)\n"
        "print(heavy)\n"
    )
    assert python_output(code).strip() == "[]"
