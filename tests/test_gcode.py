"""The G-code writer on hand-made layer plans: parses back, flow math, travels, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_gcode_support import ring_plans

from fabpore.gcode import (
    GcodeSettings,
    GcodeStats,
    body_lines,
    cross_section,
    end_lines,
    fmt,
    footer_lines,
    format_hms,
    header_lines,
    path_time,
    start_lines,
    width_from_area,
)
from fabpore.gcodeio import parse_gcode
from fabpore.profiles import load_material, load_printer


def settings(printer: str = "generic-marlin", material: str = "pla", layers: int = 5):
    return GcodeSettings(
        printer=load_printer(printer),
        material=load_material(material),
        layers=layers,
        layer_height=0.2,
        first_layer_height=0.2,
        line_width=0.45,
        print_max_z=0.2 * layers,
        title="rings",
    )


def program(plans, s) -> tuple[list[str], GcodeStats]:
    stats = GcodeStats()
    body = list(body_lines(plans, s, stats))
    return [*header_lines(s, stats), *start_lines(s), *body, *end_lines(s)], stats


def expected_e(plans, s) -> float:
    area_f = math.pi * s.printer.filament_diameter**2 / 4
    total = 0.0
    for plan in plans:
        for island in plan.islands:
            for b in island:
                total += (
                    float((b.segment_lengths * cross_section(plan.height, b.width)).sum())
                    * s.material.flow
                    / area_f
                )
    return total


@pytest.mark.parametrize("printer", ["generic-marlin", "prusa-mk3s", "creality-ender3"])
def test_parses_back_with_the_flow_model(printer: str) -> None:
    plans = ring_plans(5, islands=2)
    s = settings(printer)
    lines, stats = program(plans, s)
    g = parse_gcode(lines)
    assert g.bad_lines == []
    assert [layer.index for layer in g.layers] == [0, 1, 2, 3, 4]
    assert np.allclose([layer.z for layer in g.layers], [0.2, 0.4, 0.6, 0.8, 1.0])
    assert np.allclose([layer.height for layer in g.layers], 0.2)
    want = expected_e(plans, s)
    assert stats.filament_mm == pytest.approx(want, rel=1e-9)
    assert g.layer_extruded == pytest.approx(want, rel=1e-4)  # 5-decimal rounding of E
    assert int(g.header["layers"]) == 5
    assert float(g.header["filament used [mm]"]) == pytest.approx(want, abs=0.01)
    # widths come back from E: 0.45 everywhere but the narrow infill segment
    widths = np.concatenate([p.width for layer in g.layers for p in layer.paths])
    assert np.allclose(np.sort(np.unique(np.round(widths, 3))), [0.27, 0.45], atol=2e-3)
    kinds = {p.kind for layer in g.layers for p in layer.paths}
    assert kinds == {"outer", "inner", "infill"}
    assert g.extrusion_bounds[0, 0] == pytest.approx(100 - 20 + 0.225, abs=1e-3)


def test_relative_and_absolute_e_agree() -> None:
    plans = ring_plans(3)
    rel, _ = program(plans, settings("prusa-mk3s"))
    ab, _ = program(plans, settings("generic-marlin"))
    assert "M83" in rel and "M82" in ab
    a, b = parse_gcode(rel), parse_gcode(ab)
    assert a.layer_extruded == pytest.approx(b.layer_extruded, rel=1e-4)


def test_deterministic() -> None:
    s = settings("prusa-mk3s")
    assert program(ring_plans(4, islands=2), s)[0] == program(ring_plans(4, islands=2), s)[0]


def test_travels_retract_only_across_open_space() -> None:
    s = settings("prusa-mk3s")  # 0.8 mm retraction with a 0.4 mm lift, on layer change
    lines, stats = program(ring_plans(1, islands=1), s)
    body = lines[lines.index(";LAYER:0") :]
    # inside the ring: no retraction but the one at the end of the print
    assert [ln.startswith("G1 E-") for ln in body].count(True) == stats.retractions == 1
    lines, stats = program(ring_plans(1, islands=2), s)
    body = lines[lines.index(";LAYER:0") :]
    i = next(i for i, ln in enumerate(body) if ln.startswith("G1 E-"))  # across the gap
    assert body[i + 1] == "G1 Z0.6 F720"  # hop
    assert body[i + 2].startswith("G0 X")
    assert body[i + 3] == "G1 Z0.2 F720"
    assert body[i + 4].startswith("G1 E0.8 ")
    assert stats.retractions == 2  # the gap, and the end of print


def test_layer_change_retraction_and_temperatures() -> None:
    s = settings("creality-ender3", "petg")
    lines, _ = program(ring_plans(3), s)
    layer1 = lines.index(";LAYER:1")
    nxt = lines[layer1 : lines.index(";LAYER:2")]
    assert "M104 S245" in nxt and "M140 S85" in nxt
    assert any(ln.startswith("G1 E-5 ") for ln in nxt)
    # petg: half fan from layer 2, more (up to 0.7) for layers under 20 s, as a ring's are
    fan = [ln for ln in lines[lines.index(";LAYER:2") :] if ln.startswith("M106")]
    assert fan and 128 < int(fan[0][6:]) <= 178
    assert "M106" not in " ".join(lines[: lines.index(";LAYER:2")])


def test_lines_are_produced_lazily() -> None:
    consumed = []

    def plans():
        for p in ring_plans(50):
            consumed.append(p.index)
            yield p

    it = body_lines(plans(), settings(layers=50), GcodeStats())
    for line in it:
        if line == ";LAYER:1":
            break
    assert consumed == [0, 1]


def test_empty_layers_and_streamed_footer() -> None:
    plans = ring_plans(2)
    empty = type(plans[0])(2, 0.6, 0.2, plans[0].region.difference(plans[0].region), (), 0.0, 0.0)
    s = settings(layers=3)
    stats = GcodeStats()
    lines = [*header_lines(s, None), *body_lines([*plans, empty], s, stats)]
    lines += footer_lines(s, stats)
    g = parse_gcode(lines)
    assert len(g.layers) == 3 and g.layers[2].extruded == 0
    assert g.header["filament used [mm]"] == fmt(stats.filament_mm, 2)
    assert stats.dropped_per_layer == [(0, 0.5)]


@pytest.mark.parametrize(
    ("value", "decimals", "text"),
    [
        (100.5, 3, "100.5"),
        (100.0, 3, "100"),
        (-0.0001, 3, "0"),
        (0.0333333, 5, "0.03333"),
        (1e-6, 5, "0"),
        (-2.0, 5, "-2"),
        (12345.6789, 0, "12346"),
        (0.2, 3, "0.2"),
    ],
)
def test_number_format(value: float, decimals: int, text: str) -> None:
    assert fmt(value, decimals) == text


def test_block_formatting_is_compact() -> None:
    lines, _ = program(ring_plans(1), settings())
    moves = [ln for ln in lines if ln.startswith("G1 X")]
    assert moves
    for ln in moves:
        for word in ln.split()[1:]:
            num = word[1:]
            assert not (("." in num) and num.endswith("0")), ln
            assert not num.endswith("."), ln


def test_flow_model_round_trip() -> None:
    assert cross_section(0.2, 0.45) == pytest.approx(0.2 * (0.45 - 0.2 * (1 - math.pi / 4)))
    assert cross_section(0.2, 0.45) == pytest.approx(0.08142, abs=1e-5)  # PrusaSlicer's figure
    assert width_from_area(0.2, cross_section(0.2, 0.45)) == pytest.approx(0.45)


def test_time_estimate_is_acceleration_aware() -> None:
    straight = np.array([[0.0, 0.0], [100.0, 0.0]])
    t = path_time(straight, 50.0, 1000.0, 0.013)
    assert t == pytest.approx(100 / 50 + 50 / 1000)  # cruise plus the ramps' lost time
    # a fine polygon (small turns) is nearly as fast as its length at speed; a zigzag is slower
    ring = np.vstack([np.c_[np.cos(a), np.sin(a)] * 20 for a in [np.linspace(0, 6.28, 400)]])
    t_ring = path_time(ring, 50.0, 1000.0, 0.013)
    length = np.hypot(*np.diff(ring, axis=0).T).sum()
    assert length / 50 < t_ring < 1.2 * length / 50
    zig = np.c_[np.arange(200) * 0.5, (np.arange(200) % 2) * 2.0]
    assert path_time(zig, 50.0, 1000.0, 0.013) > 2 * np.hypot(*np.diff(zig, axis=0).T).sum() / 50


def test_format_hms() -> None:
    assert [format_hms(s) for s in (0, 59, 61, 5025)] == ["0s", "59s", "1m01s", "1h23m45s"]


def test_vectorised_numbers_match_fmt() -> None:
    from fabpore.gcode import numbers

    rng = np.random.default_rng(1)
    edges = [0.0, -0.0, 1e-7, -1e-7, 100.0, 5000.25, 999.99, 1000.0, 4095999.5, 4096000.0]
    # absolute E runs into the thousands (and past the integer table): both branches
    big = [rng.uniform(-2e4, 2e4, 2000), rng.uniform(4e6, 5e6, 200)]
    v = np.concatenate([rng.uniform(-300, 300, 2000), *big, edges])
    for d in (3, 5):
        got = numbers(np.round(v, d), d)
        assert got == [fmt(x, d) for x in np.round(v, d)]


def test_the_reader_follows_relative_moves_resets_and_unknown_axes() -> None:
    from fabpore.gcodeio import parse_gcode

    g = parse_gcode(
        [
            "G1 X5 Y5 E1",  # E before a known start: not counted, no path
            ";LAYER:0",
            "G1 X10 Y10",  # Z never given: the layer's z stays unknown (NaN)
            "G1 X20 Y10 E1.5",  # absolute E: 0.5 fed
            "G91",
            "G1 X0 Y5 E1.75",  # relative XYZ, absolute E still: 0.25 fed
            "G90",
            "G92 E0",
            "G1 X30 Y15 E0.5",  # 0.5 fed
            "G1 X1000001 Y0",  # a kilometre off: a bad line, no move
            "M83",
            "G1 E-1",  # a retraction
            "G1 Z0.2",
            ";LAYER:1",
            "G1 X40 Y15 E0.4",  # relative E: 0.4 fed
        ]
    )
    assert g.lines == 15 and g.moves == 8 and g.retractions == 1
    assert [n for n, _ in g.bad_lines] == [10]
    assert g.extruded == pytest.approx(0.5 + 0.25 + 0.5 + 0.4)
    lay0, lay1 = g.layers
    assert math.isnan(lay0.z) and lay0.extruded == pytest.approx(1.25)
    # at an unknown z each segment is a path of its own, of unknown width
    assert [p.xy.tolist() for p in lay0.paths] == [
        [[10, 10], [20, 10]],
        [[20, 10], [20, 15]],
        [[20, 15], [30, 15]],
    ]
    assert all(np.isnan(p.width).all() for p in lay0.paths)
    assert lay1.z == pytest.approx(0.2) and lay1.paths[0].xy.tolist() == [[30, 15], [40, 15]]
    assert g.bounds[:, :2].tolist() == [[5, 5], [40, 15]] and g.bounds[:, 2].tolist() == [0.2] * 2
    # the extrusions' bounds: layers' moves only, an unknown z passed over
    assert g.extrusion_bounds[:, :2].tolist() == [[10, 10], [40, 15]]
    assert g.extrusion_bounds[:, 2].tolist() == [0.2, 0.2]
