"""The print host's safety check (fabpore.safety.CommandChecker) and what print-now does with it: G92's
workspace offset, arcs, every heater target, resume past the end, bad emulator URLs."""

from __future__ import annotations

import math

import pytest
import serial
from conftest import assert_clean_error, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.errors import InputError, SafetyError
from fabpore.host import Job, Limits, stream
from fabpore.host.job import MachineState, resume_commands, shutdown_commands, strip_command
from fabpore.machine import ARC_MIN_TURN, TAU, radius_centre
from fabpore.profiles import load_printer
from fabpore.safety import CommandChecker, arc_extent

LIMITS = Limits.from_printer(load_printer("generic-marlin"))  # 220 × 220 × 250, 275 / 110 °C


def checker(*lines: str) -> CommandChecker:
    """A generic-marlin checker that has accepted *lines*."""
    c = CommandChecker(LIMITS)
    c.check_all(lines)
    return c


def refused(lines: list[str]) -> str:
    """The message of the refusal of the last of *lines* (all the others pass)."""
    c = checker(*lines[:-1])
    with pytest.raises(SafetyError) as e:
        c.check(lines[-1])
    assert e.value.where == f"line {len(lines)}"
    return e.value.what


def gcode_file(tmp_path, text: str, name: str = "job.gcode") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# --------------------------------------------------------------------------- G92 and G28


def test_cli_refuses_g92_that_sends_z_over_the_build_height(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\nG1 Z5\nG92 Z0\nG1 Z249\n")
    log = tmp_path / "exec.log"
    line = assert_clean_error(run_cli("print-now", path, "-q", "--port", f"marlinsim://?log={log}"))
    assert "line 4" in line and "Z 254 is beyond the build volume's 250 by 4 mm" in line
    assert "the job's Z249, shifted +5 mm by G92" in line
    assert not log.exists()  # refused before the port was opened


def test_cli_refuses_g92_that_sends_x_off_the_bed(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\nG92 X-300\nG1 X100 F3000\n")
    line = assert_clean_error(run_cli("print-now", path, "-q"))
    assert "line 3" in line and "X 400 is beyond the build volume's 220 by 180 mm" in line


def test_g92_moves_nothing_and_homing_clears_its_offset() -> None:
    c = checker("G28", "G1 Z5", "G92 Z0", "G1 Z245")  # physically at 250: the very top
    assert c.state.logical[2] == 245 and c.state.physical[2] == 250
    assert "Z 250.5" in refused(["G28", "G1 Z5", "G92 Z0", "G1 Z245.5"])
    c = checker("G28", "G1 Z5", "G92 Z0", "G28 Z", "G1 Z249")  # G28 Z: the offset is gone
    assert c.state.offset == [0.0, 0.0, 0.0] and c.state.physical[2] == 249
    # homing X keeps Y's offset; relative moves go from the logical position
    c = checker("G28", "G1 X10 Y10", "G92 X0 Y0", "G28 X", "G91", "G1 X5 Y5")
    assert c.state.physical[:2] == (5.0, 15.0) and c.state.offset[:2] == [0.0, 10.0]
    assert "Y 225" in refused(["G28", "G1 Y10", "G92 Y0", "G91", "G1 Y200", "G1 Y15"])


def test_g92_e_and_bare_g92_leave_the_position_alone() -> None:
    s = MachineState()
    for command in ("G28", "G1 X10 Y20 Z0.3 E5", "G92 E0", "G92"):
        s.apply(command)
    assert s.physical == (10.0, 20.0, 0.3) and s.offset == [0.0, 0.0, 0.0]
    assert s.e == 0.0 and s.filament == 5.0  # G92 E sets E; a bare G92 does nothing (Marlin)


def test_job_state_and_checker_state_agree() -> None:
    lines = ["G28", "g1 x10 y10", "G1 Z5", "G92 X0 Y0 Z0", "G 1 X5", "G91", "G1 Y2 Z1", "G90"]
    c = CommandChecker(LIMITS)
    job = Job(lines, check=c.check, limits=LIMITS)
    while job.next_command() is not None:
        pass
    assert job.state.physical == c.state.physical == (15.0, 12.0, 6.0)
    assert job.state.logical == c.state.logical == (5.0, 2.0, 1.0)


def test_shutdown_lifts_and_parks_in_the_printers_coordinates() -> None:
    s = MachineState()
    for command in ("G28", "G1 X20 Y20 Z248", "G92 X0 Y0 Z0"):
        s.apply(command)
    out = shutdown_commands(s, LIMITS)
    assert "G1 Z2.000 F600" in out  # 2 mm to the top, not 10 from the logical Z0
    assert "G1 X-20 Y200 F3000" in out  # physical X0, Y220


def test_resume_restores_the_g92_offsets(tmp_path) -> None:
    """Resume on the emulator after a G92 shift: X/Y's offset is put back after homing."""
    lines = ["M104 S200", "G28", "G1 X20 Y30 Z0.3 F3000", "G92 X0 Y0", "G1 X5 Y5", "G1 X6"]
    job = Job(lines, check=CommandChecker(LIMITS).check, limits=LIMITS)
    job.skip_to(6)
    resume = resume_commands(job.state, job.limits)
    assert resume[resume.index("G28 X Y") + 1] == "G92 X-20.000 Y-30.000"
    port = serial.serial_for_url("marlinsim://", timeout=0.05)
    try:
        stream(job, port=port, resume_from=6)
    finally:
        port.close()
    numbered = [c for n, c in port.executed if n is not None and n >= 1]
    assert numbered[-1] == "G1 X6"
    assert "G92 X-20.000 Y-30.000" in numbered and "G1 X5 Y5" not in numbered


# --------------------------------------------------------------------------- arcs


def test_cli_refuses_an_arc_that_leaves_the_bed_between_its_ends(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\nG1 Z5 F600\nG1 X5 Y100 F3000\nG2 X5 Y120 I0 J10\n")
    line = assert_clean_error(run_cli("print-now", path, "-q"))
    assert "line 4" in line and "G2 arc leaves the build volume" in line
    assert "X -5 is below the build volume's 0 by 5 mm" in line
    assert "centre X5 Y110, radius 10 mm" in line


def test_cli_prints_an_arc_inside_the_volume(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\nG1 Z5 F600\nG1 X5 Y100 F3000\nG3 X5 Y120 I0 J10\n")
    log = tmp_path / "exec.log"
    proc = run_cli("print-now", path, "-q", "--port", f"marlinsim://?log={log}")
    assert proc.returncode == 0, proc.stderr
    assert "G3 X5 Y120 I0 J10" in log.read_text().splitlines()
    # the emulator has ARC_SUPPORT, as Marlin 2.1 builds by default: no warning
    assert "Unknown command" not in proc.stderr + proc.stdout
    # a build without it answers the arc as unknown, which print-now passes on
    proc = run_cli("print-now", path, "-q", "--port", "marlinsim://?arcs=0")
    assert proc.returncode == 0, proc.stderr
    assert 'Unknown command: "G3 X5 Y120 I0 J10"' in proc.stderr + proc.stdout


@pytest.mark.parametrize(
    "before,arc,ok",
    [
        ([], "G3 X5 Y120 I0 J10", True),  # counter-clockwise: out to X 15
        ([], "G2 X5 Y120 I0 J10", False),  # clockwise: out to X -5
        (["G91"], "G2 X0 Y20 I0 J10", False),  # a relative end, the same arc
        ([], "G2 I5 J0", True),  # a full circle round (10, 100): X 5 … 15
        ([], "G2 I-3 J0", False),  # a full circle round (2, 100): X -1 … 5
        ([], "G2 X5.0001 Y100 I-3 J0", False),  # ends (almost) where it starts: a full circle
        ([], "G3 X5 Y101 I-4.9 J0.5", True),  # a short turn near X 5
        ([], "G2 X5 Y101 I-4.9 J0.5", False),  # the long way round, out to X -4.8
        ([], "G3 X2 Y103 I-3 J0", True),  # a quarter circle: X 2 … 5
        ([], "G3 X2 Y103 I-3 J0 P1", False),  # ARC_P_CIRCLES: a full circle first, to X -1
    ],
)
def test_arc_direction_and_full_circles(before: list[str], arc: str, ok: bool) -> None:
    c = checker("G28", "G1 Z5", "G1 X5 Y100", *before)
    if ok:
        c.check(arc)
    else:
        with pytest.raises(SafetyError, match="arc leaves the build volume: X -"):
            c.check(arc)


@pytest.mark.parametrize(
    "arc,ok",
    [
        ("G3 X60 Y0.5 R13", False),  # the short arc, counter-clockwise: dips to Y -0.5
        ("G2 X60 Y0.5 R13", True),  # clockwise: bulges up to Y 1.5
        ("G2 X60 Y0.5 R-13", True),  # R < 0: the long arc, clockwise, over the top
        ("G3 X60 Y0.5 R-13", False),  # the long arc counter-clockwise, down to Y -24.5
        ("G3 X60 Y0.5 R2", False),  # |R| under half the chord: a half circle round (55, 0.5)
        ("G2 X60 Y0.5 R13 I0 J-100", True),  # R has a value: I and J are not used
    ],
)
def test_radius_arcs_follow_marlins_rule(arc: str, ok: bool) -> None:
    c = checker("G28", "G1 Z5", "G1 X50 Y0.5")
    if ok:
        c.check(arc)
    else:
        with pytest.raises(SafetyError, match="Y -"):
            c.check(arc)


def test_radius_centre_sides() -> None:
    assert radius_centre((50, 0.5), (60, 0.5), 13, False) == (55, 12.5)
    assert radius_centre((50, 0.5), (60, 0.5), 13, True) == (55, -11.5)
    assert radius_centre((50, 0.5), (60, 0.5), -13, True) == (55, 12.5)
    assert radius_centre((50, 0.5), (60, 0.5), 2, True) == (55, 0.5)


def test_a_helix_is_checked_in_z() -> None:
    start = ["G28", "G1 Z5", "G1 X50 Y50"]
    checker(*start).check("G2 X50 Y50 I10 J0 Z250")
    assert "Z 250.5 is beyond" in refused([*start, "G2 X50 Y50 I10 J0 Z250.5"])
    assert "Z -1 is below" in refused([*start, "G91", "G3 X10 Y10 R10 Z-6"])


def test_an_arc_after_g92_is_checked_where_the_head_is() -> None:
    start = ["G28", "G1 Z5", "G1 X100 Y100", "G92 X0 Y0"]
    checker(*start).check("G2 X0 Y0 I-50 J0")  # physically round (50, 100), X 0 … 100
    assert "X -20 is below" in refused([*start, "G2 X0 Y0 I-60 J0"])


@pytest.mark.parametrize(
    "arc,says",
    [
        ("G2 X10 Y10", "neither I/J nor R"),
        ("G3 X10 Y10 I0 J0", "I0 J0"),
        ("G2 X10 Y10 R0", "R0"),
        ("G2 X5 Y5 R10", "ends where it starts"),
        ("G2 X10 Y10 I5 I6", "I more than once"),
    ],
)
def test_arcs_marlin_would_refuse_are_refused(arc: str, says: str) -> None:
    assert says in refused(["G28", "G1 X5 Y5 Z5", arc])


def test_arcs_in_another_plane_and_bezier_curves_are_refused() -> None:
    assert "XY plane only" in refused(["G28", "G1 X50 Y50 Z5", "G18", "G2 X60 Z5 I5 K0"])
    checker("G28", "G1 X50 Y50 Z5", "G18", "G17", "G2 X60 Y50 I5 J0")  # back in XY
    assert "Bézier" in refused(["G28", "G1 X50 Y50 Z5", "G5 I5 J0 P-5 Q0 X60 Y50"])


def _sampled_arc(start, end, centre, clockwise, n=4000):
    """The arc's points by brute force: round the centre at the start's radius, from the
    start's angle to the end's (the whole turn when they are the same), then the end."""
    cx, cy = centre
    r = math.hypot(start[0] - cx, start[1] - cy)
    a0 = math.atan2(start[1] - cy, start[0] - cx)
    a1 = math.atan2(end[1] - cy, end[0] - cx)
    turn = -((a0 - a1) % TAU) if clockwise else (a1 - a0) % TAU
    if turn == 0:
        turn = -TAU if clockwise else TAU
    angles = [a0 + turn * k / n for k in range(n + 1)]
    pts = [(cx + r * math.cos(a), cy + r * math.sin(a)) for a in angles]
    return [start, *pts, end], r, turn


coordinate = st.floats(-100, 100, allow_nan=False).map(lambda v: round(v, 3))


@settings(max_examples=300, deadline=None)
@given(coordinate, coordinate, coordinate, coordinate, coordinate, coordinate, st.booleans())
def test_arc_extent_holds_the_whole_arc_and_no_more(sx, sy, ex, ey, i, j, clockwise) -> None:
    start, end, centre = (sx, sy), (ex, ey), (sx + i, sy + j)
    r = math.hypot(i, j)
    if r < 1 or math.hypot(ex - sx, ey - sy) < 0.01:
        return
    d = math.hypot(ex - centre[0], ey - centre[1])
    if d < 1:  # an end at the centre has no direction
        return
    pts, r, turn = _sampled_arc(start, end, centre, clockwise)
    if abs(turn) < 2 * ARC_MIN_TURN:  # so short that it is checked as a full circle
        return
    (xlo, xhi), (ylo, yhi) = arc_extent(start, end, centre, clockwise)
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    tol = 1e-9 * (1 + r)
    assert xlo - tol <= min(xs) and max(xs) <= xhi + tol
    assert ylo - tol <= min(ys) and max(ys) <= yhi + tol
    sag = r * (1 - math.cos(math.pi / 4000)) + tol  # sampling misses at most this much
    assert min(xs) <= xlo + sag and max(xs) >= xhi - sag
    assert min(ys) <= ylo + sag and max(ys) >= yhi - sag


# --------------------------------------------------------------------------- heater targets


def test_cli_refuses_pid_autotune_over_the_hotend_limit(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\nM303 E0 S400 C3\n")
    line = assert_clean_error(run_cli("print-now", path, "-q"))
    assert "line 2" in line and "M303 E0 S400 (PID autotune of hotend 0)" in line
    assert "maximum hotend temperature 275 °C by 125 °C" in line


@pytest.mark.parametrize(
    "command,says",
    [
        ("M303 E-1 S150 C5", "M303 E-1 S150 (PID autotune of the bed) exceeds the maximum bed"),
        ("M303 E-2", "PID autotune of the chamber, at Marlin's default target) heats a chamber"),
        ("M303 E-3 S50", "not a heater Marlin tunes"),
        ("M303 E1 S300", "hotend 1"),
        ("M104 R300", "M104 R300 exceeds the maximum hotend temperature 275 °C by 25 °C"),
        ("M109 S200 R280", "M109 R280"),
        ("M104 S200 B290 F0.1", "M104 B290 (AUTOTEMP's maximum)"),
        ("M109 B300", "AUTOTEMP"),
        ("M140 R120", "M140 R120 exceeds the maximum bed temperature 110 °C by 10 °C"),
        ("M190 R111", "M190 R111"),
        ("M141 S40", "M141 S40 heats a chamber, and printer generic-marlin's profile sets no"),
        ("M191 R35", "M191 R35 heats a chamber"),
        ("M145 S0 H300 B60 F0", "M145 H300 (a material preset)"),
        ("M145 S1 H200 B150", "M145 B150 (a material preset) exceeds the maximum bed"),
        ("M86 S300 T50 E280", "M86 E280 (the idle temperature)"),
        ("M86 B120", "M86 B120 (the idle temperature)"),
        ("G26 H300", "G26 H300 (mesh validation)"),
        ("G26 B120", "G26 B120 (mesh validation)"),
        ("m104 s300", "M104 S300 exceeds"),
        ("M104 S200 S300", "S more than once"),
        ("M42 P13 S255 I", "pin protection"),
        ("M43 T I1", "pin protection"),
    ],
)
def test_every_heater_target_is_checked(command: str, says: str) -> None:
    assert says in refused(["G28", command])


@pytest.mark.parametrize(
    "command",
    [
        "M303 E0 S250 C8",
        "M303 E0",  # Marlin's default 180 °C
        "M303 E-1 S100 C5",
        "M104 S275",
        "M109 R200",
        "M104 S200 B260 F0.1",
        "M140 S110",
        "M190 R60",
        "M141 S0",
        "M191 R0",
        "M145 S0 H240 B110 F0",
        "M86 S300 T50 E150 B40",
        "M42 P13 S255",
        "M42 P13 S255 I0",
        "M43 I",
        "M104 I1",  # a preset's temperature: set by a checked M145, or the firmware's own
    ],
)
def test_targets_within_the_limits_pass(command: str) -> None:
    checker("G28", command)


# --------------------------------------------------------------------------- not followed


@pytest.mark.parametrize(
    "command,says",
    [
        ("G20", "inch"),
        ("G54", "CNC coordinate system"),
        ("G92.1", "G92.1 is refused"),
        ("G38.2 Z-10", "probe"),
        ("G61 S0", "saved position"),
        ("G6 I1", "direct stepping"),
        ("M206 Z-5", "home offsets"),
        ("M206 X", "home offsets"),
        ("M428", "home offsets"),
        ("M92 X200", "steps per mm"),
        ("M290 Z0.5", "babystepping"),
        ("G1 X10 X300", "X more than once"),
    ],
)
def test_what_the_checker_cannot_follow_is_refused(command: str, says: str) -> None:
    assert says in refused(["G28", command])


def test_settings_without_an_axis_pass() -> None:
    checker("G28", "G21", "M92 E93", "M206", 'M862.3 P "MK3S"', "M117 Layer 1 X500", "G28 W")


# --------------------------------------------------------------------------- resume


@pytest.mark.parametrize("tail", ["", "; end\n\n;LAYER:9\n"])
def test_cli_resume_one_past_the_last_line(tmp_path, tail: str) -> None:
    path = gcode_file(tmp_path, "G28\nG1 Z5 F600\nG1 X10 Y10 F3000\n" + tail, "ok.gcode")
    log = tmp_path / "exec.log"
    port = f"marlinsim://?log={log}"
    line = assert_clean_error(
        run_cli("print-now", path, "-q", "--resume-from-line", "4", "--port", port)
    )
    assert line == (
        "fabpore: error: ok.gcode: cannot resume from line 4: the job has 3 lines, "
        "nothing is left to print"
    )
    assert not log.exists()  # before the port was opened
    ok = run_cli("print-now", path, "-q", "--resume-from-line", "3", "--port", port)
    assert ok.returncode == 0, ok.stderr
    executed = [c for c in log.read_text().splitlines() if not c.startswith("M118 fabpore")]
    assert executed[-1] == "G1 X10 Y10 F3000" and "G28 X Y" in executed


def test_looking_ahead_loses_no_line_and_counts_no_layer_twice() -> None:
    job = Job(["G28", "; note", ";LAYER:0", "", "G1 X1", ";LAYER:1", "G1 X2"])
    job.skip_to(2)
    assert job.next_command() == "G1 X1" and job.state.layer == 1
    assert job.next_command() == "G1 X2" and job.state.layer == 2
    assert job.next_command() is None


def test_resume_past_the_end_of_an_empty_job() -> None:
    with pytest.raises(InputError, match="nothing is left to print"):
        Job(["; only a comment"]).skip_to(1)


# --------------------------------------------------------------------------- ports


@pytest.mark.parametrize(
    "query,option,says",
    [
        ("bogus=1", "'bogus'", "unknown option 'bogus' (known: advanced_ok, arcs, baud,"),
        ("noise_in=2", "'noise_in'", "option 'noise_in': '2': must be a probability in [0, 1]"),
        ("baud=-5", "'baud'", "option 'baud': '-5': must be >= 0"),
        ("latency=nan", "'latency'", "option 'latency': 'nan': must be a finite number >= 0"),
        ("fault=kill@0", "'fault'", "option 'fault': 'kill@0': line must be >= 1"),
    ],
)
def test_cli_bad_emulator_option_is_the_users_mistake(
    tmp_path, query: str, option: str, says: str
) -> None:
    path = gcode_file(tmp_path, "G28\nG1 X10 Y10 F3000\n")
    url = f"marlinsim://?{query}"
    line = assert_clean_error(run_cli("print-now", path, "-q", "--port", url))
    assert line.startswith(f"fabpore: error: {url}: {says}")
    assert line.count(option) == 1 and "cannot open the port" not in line


def test_handler_error_carries_the_users_mistake() -> None:
    with pytest.raises(serial.SerialException, match="marlinsim option 'baud'") as e:
        serial.serial_for_url("marlinsim://?baud=-5")
    cause = e.value.__cause__
    assert isinstance(cause, InputError) and cause.where == "marlinsim://?baud=-5"
    assert cause.what == "option 'baud': '-5': must be >= 0"


def test_cli_missing_device_is_a_failed_open(tmp_path) -> None:
    path = gcode_file(tmp_path, "G28\n")
    line = assert_clean_error(run_cli("print-now", path, "-q", "--port", "/dev/ttyNOPE"), 1)
    assert line == "fabpore: error: /dev/ttyNOPE: cannot open the port: No such file or directory"


def test_strip_command_is_what_the_checker_sees() -> None:
    c = CommandChecker(LIMITS)
    c.check("G1 X10 ; X500 in a comment")
    assert c.state.physical[0] == 10.0 and strip_command("  G1 X1 ; c ") == "G1 X1"


def test_a_resume_that_fails_before_its_first_line_is_resumed_from_that_line(tmp_path) -> None:
    # the link drops while the resume reheats and homes: no line of the job went through, so
    # the advice is the line it resumed from (not line 1, which would reprint layer 0)
    path = tmp_path / "f5.gcode"
    assert run_cli("gcode", "fig5", "-o", str(path), "-q").returncode == 0
    port = "marlinsim://?fault=disconnect@10"
    proc = run_cli("print-now", str(path), "--resume-from-line", "3000", "--port", port, "-q")
    assert proc.returncode == 1
    assert "no line of the job from line 3000 was acknowledged" in proc.stderr
    assert "continue with --resume-from-line 3000" in proc.stderr
    proc = run_cli("print-now", str(path), "--resume-from-line", "3000", "--port",
                   "marlinsim://?fault=disconnect@40", "-q")  # fmt: skip
    assert proc.returncode == 1 and "continue with --resume-from-line 30" in proc.stderr
    assert "--resume-from-line 3000" not in proc.stderr


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--timeout", "nan"], "--timeout: must be > 0 and at most 86400 seconds, not nan"),
        (["--timeout", "1e9"], "--timeout: must be > 0 and at most 86400"),
        (["--rx-buffer", "100000000"], "--rx-buffer: must be 32..32768 bytes"),
    ],
)
def test_print_now_refuses_absurd_link_settings(args, says) -> None:
    proc = run_cli("print-now", "fig5", "-q", *args)
    assert says in assert_clean_error(proc)


def test_an_emulator_log_that_cannot_be_written_is_refused_before_the_print(tmp_path) -> None:
    path = tmp_path / "s.gcode"
    path.write_text("G28\nG1 Z5 F600\nG1 X10 Y10 F3000\n")
    log = tmp_path / "missing" / "x.log"
    proc = run_cli("print-now", str(path), "--port", f"marlinsim://?log={log}", "--json")
    err = assert_clean_error(proc)
    assert "option 'log'" in err and "does not exist" in err
    assert proc.stdout == ""  # nothing printed: refused before the port opened
    proc = run_cli("emulate", "--pty", "--log", str(log), timeout=30)
    assert "does not exist" in assert_clean_error(proc)


def test_a_files_refusal_names_the_line_an_editor_shows(tmp_path) -> None:
    path = tmp_path / "c.gcode"
    path.write_text("; a header\n\nG28\n; moving\nG1 Z5 F600\nG1 X500 Y10 F3000\n")
    proc = run_cli("print-now", str(path), "-q")
    err = assert_clean_error(proc)
    # the third command, on the file's sixth line
    assert "c.gcode: line 3 (file line 6): X 500 is beyond" in err


def test_messages_name_the_layer_as_the_file_numbers_it(tmp_path) -> None:
    # ;LAYER:n is what an editor finds: a move in ";LAYER:1" is layer 1 (not the second
    # layer comment seen), before the first comment it says so, and a raft's negative
    # layers (Cura's ";LAYER:-2") keep their numbers
    path = gcode_file(
        tmp_path,
        ";LAYER_COUNT:2\nG28\n;LAYER:0\nG1 Z0.2 F600\nG1 X5 Y5 F3000\n;LAYER:1\nG1 X500 Y5\n",
    )
    err = assert_clean_error(run_cli("print-now", path, "-q"))
    assert "line 4 (file line 7, layer 1): X 500 is beyond" in err
    path = gcode_file(tmp_path, ";LAYER_COUNT:2\nG28\nG1 X500 Y5\n;LAYER:0\n", name="s.gcode")
    err = assert_clean_error(run_cli("print-now", path, "-q"))
    assert "line 2 (file line 3, before the first layer): X 500" in err
    job = Job([";LAYER:-2", "G1 X1", ";LAYER:-1", ";LAYER:x", ";LAYER:0"], layers=5)
    while job.next_command() is not None:
        pass
    assert [job.layer_name(k) for k in range(6)] == [None, -2, -1, 2, 0, 4]
    assert job.layer_text(0) == "before the first layer" and job.layer_text(1) == "layer -2"
    assert Job(["G1 X1"]).layer_text(0) == ""  # no layers at all: nothing to say
