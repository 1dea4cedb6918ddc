"""The safety envelope: up-front placement/temperature checks and the per-line checker."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_clean_error, run_cli

from fabpore.errors import SafetyError
from fabpore.gcode import GcodeSettings, start_lines
from fabpore.profiles import load_material, load_printer
from fabpore.safety import CommandChecker, check_job, check_placement, check_temperatures

ENDER = load_printer("creality-ender3")  # 220 × 220 × 250, hotend ≤ 260, bed ≤ 100


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        (["G1 X221"], "line 1: X 221 is beyond the build volume's 220 by 1 mm"),
        (["G28", "G91", "G1 Z200", "G1 Z60"], "line 4: Z 260 is beyond the build volume's 250"),
        ([";LAYER:7", "G1 X10 Y-0.5"], "line 2: Y -0.5 is below the build volume's 0"),
        (["M104 S261"], "line 1: M104 S261 exceeds the maximum hotend temperature 260 °C by 1"),
        (["M190 S120"], "line 1: M190 S120 exceeds the maximum bed temperature 100 °C by 20"),
        (["M109 R270 ; wait"], "M109 R270 exceeds the maximum hotend temperature"),
        (["G92 X0", "G91", "G1 X-1"], "X -1 is below"),
        (["N12 G1 X300*45"], "X 300 is beyond"),
        # a number too large for a float is infinite (Marlin's strtof too): refused, not let
        # through (an infinite or NaN value compares false with every bound)
        (["G1 X1" + "0" * 400 + " Y10"], "line 1: X inf is not a finite number"),
        (["G91", "G1 Z1" + "0" * 400], "line 2: Z inf is not a finite number"),
        (["M104 S1" + "0" * 400], "line 1: M104 Sinf is not a finite temperature"),
        (["M140 S1" + "0" * 400], "line 1: M140 Sinf is not a finite temperature"),
    ],
)
def test_command_checker_refuses(lines: list[str], message: str) -> None:
    c = CommandChecker.for_printer(ENDER)
    with pytest.raises(SafetyError) as e:
        c.check_all(lines)
    assert message in str(e.value)


@pytest.mark.parametrize(
    "lines",
    [
        ["G28", "G1 X220 Y220 Z250", "M104 S260", "M140 S100", "; X999 in a comment"],
        ["G90", "G1 X10 Y10", "G91", "G1 X-10 Y-10", "G90", "G1 X0"],
        ["M104", "M106 S255", "garbage line", "G4 S10"],
        # Marlin's parser: a value starts with a digit, a sign or a point; "nan" is none, so
        # X has no value and does not move
        ["G1 Xnan Y10", "M104 Snan"],
    ],
)
def test_command_checker_accepts(lines: list[str]) -> None:
    CommandChecker.for_printer(ENDER).check_all(lines)


@pytest.mark.parametrize(
    ("lines", "refused", "centred"),
    [
        # a relative move after G28 is checked from both homes: X 0 (endstops) and the bed's
        # centre (Z_SAFE_HOMING), 110 + 150 = 260 on the Ender's 220 mm
        (["G28", "G91", "G1 X150", "G90"], "line 3: X 260 is beyond the build volume's 220", True),
        (["G28 Z", "G91", "G1 Y115"], "line 3: Y 225 is beyond the build volume's 220 by 5", True),
        (["G28", "G1 Z5", "G91", "G1 X150"], "X 260", True),  # a Z move: X, Y still either
        # G92 keeps both: the job's X150 is X260 from the centre
        (["G28", "G92 X0 Y0", "G1 X150"], "the job's X150, shifted +110 mm by G92", True),
        (
            ["G28", "G91", "G1 X20 Y100", "G2 X0 Y0 I0 J8 P1"],
            "G2 arc leaves the build volume: Y 226",
            True,
        ),
        (["G28", "G91", "G1 X-5"], "X -5 is below", False),  # from the endstops, as before
        (["G28", "G91", "G1 X50", "G1 X50"], None, False),  # 210 at most
        (["G28", "G1 X10 Y10", "G91", "G1 X150"], None, False),  # absolute X and Y: one place
        (["G28 X Y", "G91", "G1 X150"], None, False),  # Z not homed: no safe point
    ],
)
def test_a_relative_move_after_g28_is_checked_from_either_home(
    lines: list[str], refused: str | None, centred: bool
) -> None:
    c = CommandChecker.for_printer(ENDER)
    if refused is None:
        c.check_all(lines)
        return
    with pytest.raises(SafetyError) as e:
        c.check_all(lines)
    assert refused in str(e.value)
    note = "on a printer that homes Z at the bed's centre (Z_SAFE_HOMING: G28 leaves the head at"
    assert (note in str(e.value)) == centred


@pytest.mark.parametrize("printer", ["generic-marlin", "creality-ender3", "prusa-mk3s"])
def test_the_shipped_start_gcodes_leave_one_place_for_the_head(printer: str) -> None:
    # after each maker's G28 the start G-code (or the first layer's first travel) moves X and
    # Y absolutely: from there both homes agree, and the body is checked once
    p = load_printer(printer)
    s = GcodeSettings(
        printer=p, material=load_material("pla"), layers=1, layer_height=0.2,
        first_layer_height=0.2, line_width=0.45, print_max_z=0.2, title="t",
    )  # fmt: skip
    c = CommandChecker.for_printer(p)
    lines = start_lines(s)
    c.check_all(lines)
    assert any(ln.startswith("G28") for ln in lines)
    c.check("G0 X110 Y100 F9000")
    assert c.safe_homed is None


def test_mk3s_intro_line_is_allowed() -> None:
    CommandChecker.for_printer(load_printer("prusa-mk3s")).check_all(["G1 Y-3 F1000", "G1 X60 E9"])
    with pytest.raises(SafetyError):
        CommandChecker.for_printer(ENDER).check_all(["G1 Y-3 F1000"])


def _ring(cx: float, cy: float, r: float, z0: float, z1: float) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    return np.vstack(
        [np.c_[cx + r * np.cos(t), cy + r * np.sin(t), np.full(40, z)] for z in (z0, z1)]
    )


def test_placement_inside_passes() -> None:
    tops = 0.2 * np.arange(1, 51)
    check_placement(_ring(110, 110, 40, 0, 10), tops, ENDER)


def test_placement_partly_off_the_bed_names_layer_and_excess() -> None:
    tops = 0.2 * np.arange(1, 51)
    pts = _ring(30, 110, 40, 0, 10)
    with pytest.raises(SafetyError) as e:
        check_placement(pts, tops, ENDER, where="fig3a")
    msg = str(e.value)
    assert msg.startswith("fig3a: layer 0: X -10.000 is below 0 by 10.000 mm")
    # an overhang that starts higher up names that layer
    pts = np.vstack([_ring(110, 110, 20, 0, 10), [[250.0, 110.0, 5.0]]])
    with pytest.raises(SafetyError, match=r"layer 24: X 250.000 is beyond the bed's 220 mm by 30"):
        check_placement(pts, tops, ENDER)


def test_too_tall_including_the_hop() -> None:
    tops = 0.2 * np.arange(1, 1251)  # 250 mm
    check_placement(_ring(110, 110, 20, 0, 250), tops, ENDER)
    msg = r"layer 1248: Z 250.200 is above the build height 250 mm by 0.200 mm \(the top .* 0.400"
    with pytest.raises(SafetyError, match=msg):
        check_placement(_ring(110, 110, 20, 0, 250), tops, ENDER, lift=0.4)


def test_material_hotter_than_the_printer() -> None:
    check_temperatures(ENDER, load_material("petg"))
    hot = load_material("petg").__class__(**{**vars(load_material("petg")), "hotend_temp": 275.0})
    with pytest.raises(SafetyError) as e:
        check_temperatures(ENDER, hot)
    assert "hotend_temp" in str(e.value) and "by 15 °C" in str(e.value)


def test_check_job_runs_the_start_gcode_through_the_line_checker() -> None:
    tops = 0.2 * np.arange(1, 51)
    pts = _ring(110, 110, 40, 0, 10)
    check_job(pts, tops, ENDER, load_material("pla"), fixed_lines=["G28", "G1 X2 Y10"])
    with pytest.raises(SafetyError, match="line 2"):
        check_job(pts, tops, ENDER, load_material("pla"), fixed_lines=["G28", "G1 X-2 Y10"])


def test_placement_with_non_finite_coordinates_is_refused() -> None:
    tops = 0.2 * np.arange(1, 51)
    pts = _ring(110, 110, 40, 0, 10)
    pts[3, 0] = np.nan
    with pytest.raises(SafetyError, match="part: the placed part has coordinates that are not"):
        check_placement(pts, tops, ENDER)
    with pytest.raises(SafetyError, match="not finite"):
        check_placement(_ring(110, 110, 40, 0, 10), np.r_[tops, np.inf], ENDER)
    # an absurd excess is said in a few digits, not three hundred
    far = _ring(110, 110, 40, 0, 10) + np.array([1e300, 0.0, 0.0])
    with pytest.raises(SafetyError, match=r"X 1e\+300 is beyond the bed's 220 mm by 1e\+300 mm"):
        check_placement(far, tops, ENDER)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--placement=nan,100"], "argument --placement: must be 'center', 'design' or X,Y"),
        (["--placement=100,inf"], "argument --placement: must be 'center', 'design' or X,Y"),
        (["--infill-angle", "nan"], "argument --infill-angle: must be a finite number"),
    ],
)
def test_non_finite_slicing_options_are_refused(tmp_path, args, needle) -> None:
    line = assert_clean_error(run_cli("gcode", "fig5", *args, "-o", "x.gcode", cwd=tmp_path))
    assert needle in line
    assert not (tmp_path / "x.gcode").exists()
