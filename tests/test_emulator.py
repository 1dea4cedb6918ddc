"""The Marlin firmware model, driven directly (no port): tables of exact wire strings."""

from __future__ import annotations

import itertools
import math

import pytest

from fabpore.emulator.firmware import (
    BLOCK_DELAY_1ST_MOVE,
    BOOT_LINES,
    CAPABILITIES,
    FIRMWARE_NAME,
    MIN_PLANNER_SPEED,
    EmergencyParser,
    Firmware,
    Heater,
    MarlinConfig,
    _jd_speed,
    arc_segments,
    checksum,
    stored_line,
    strtol,
)
from fabpore.emulator.options import Fault, from_url

TEMPS_IDLE = b" T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0"


def num(n: int, cmd: str) -> bytes:
    """A numbered, checksummed line as a host sends it."""
    body = f"N{n} {cmd}"
    return f"{body}*{checksum(body.encode())}\n".encode()


def booted(**cfg) -> Firmware:
    """A firmware past its boot lines, at t = 0."""
    fw = Firmware(MarlinConfig(**cfg))
    fw.run_until(0.0)
    assert [line for _, line in fw.out] == [b + b"\n" for b in BOOT_LINES]
    fw.out.clear()
    return fw


def exchange(fw: Firmware, data: bytes, *, settle: float = 60.0) -> list[bytes]:
    """Send *data* at the firmware's current time; the reply lines (no newline) within *settle* s."""
    t = fw.now
    fw.receive(data, t)
    fw.run_until(t + settle)
    lines = [line.rstrip(b"\n") for _, line in fw.out]
    fw.out.clear()
    return lines


def timed(fw: Firmware, data: bytes, *, settle: float = 60.0) -> list[tuple[float, bytes]]:
    t = fw.now
    fw.receive(data, t)
    fw.run_until(t + settle)
    out = [(te - t, line.rstrip(b"\n")) for te, line in fw.out]
    fw.out.clear()
    return out


# ---------------------------------------------------------------- pure helpers


@pytest.mark.parametrize(
    ("line", "cs"),
    [
        (b"N0 M110 N0", 125),  # the hello every host sends
        (b"N1 G28", 18),  # OctoPrint on the wire
        (b"N2 G1 X10 Y10 F3000", 78),
        (b"N4 G1 X20 Y20 E2", 122),
        (b"N-1 M110 N-1", 125),  # Printrun's hello
    ],
)
def test_checksum_of_real_lines(line, cs):
    assert checksum(line) == cs


@pytest.mark.parametrize(
    ("raw", "stored"),
    [
        (b"G1 X1 ; move", b"G1 X1 "),
        (b";only a comment", b""),
        (b"G1 X1\x08\x082", b"G1 2"),
        (b"M117 " + b"x" * 200, (b"M117 " + b"x" * 200)[:95]),
        (b"N1 G1 X1*99 ; tail", b"N1 G1 X1*99 "),
    ],
)
def test_stored_line(raw, stored):
    assert stored_line(raw) == stored


@pytest.mark.parametrize(
    ("data", "pos", "value"),
    [(b"N12 G1", 1, 12), (b"N G1", 1, 0), (b"*  -7", 1, -7), (b"N99999999999", 1, 2**31 - 1)],
)
def test_strtol(data, pos, value):
    assert strtol(data, pos) == value


# ---------------------------------------------------------------- line protocol

CS_BAD = b"N1 G1 X1*99\n"  # the right checksum is 97


@pytest.mark.parametrize(
    ("name", "sent", "replies"),
    [
        ("numbered ok", num(1, "G1 X1"), [b"ok"]),
        ("unnumbered ok", b"G1 X1\n", [b"ok"]),
        (
            "checksum mismatch",
            CS_BAD,
            [b"Error:checksum mismatch, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        (
            "line number skipped",
            num(2, "G1 X1"),
            [b"Error:Line Number is not Last Line Number+1, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        (
            "no checksum",
            b"N1 G1 X1\n",
            [b"Error:No Checksum with line number, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        (
            "line number checked before checksum",
            b"N7 G1 X1*0\n",
            [b"Error:Line Number is not Last Line Number+1, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        (
            "line number checked before missing checksum",
            b"N7 G1 X1\n",
            [b"Error:Line Number is not Last Line Number+1, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        ("duplicate of the last line is dropped silently", num(0, "G1 X1"), []),
        ("the line before that too", num(-1, "G1 X1"), []),
        ("blank line: no ok", b"\n", []),
        ("comment-only line: no ok", b"; just a comment\n", []),
        ("CR LF is one line plus an empty one", b"M400\r\n", [b"ok"]),
        ("CR alone ends a line", b"M400\r", [b"ok"]),
        ("leading spaces", b"   M105\n", [b"ok" + TEMPS_IDLE]),
        ("leading spaces before N", b"  " + num(1, "M400"), [b"ok"]),
        (
            "comment stripped before the checksum",
            num(1, "G1 X1").rstrip(b"\n") + b" ; comment\n",
            [b"ok"],
        ),
        (
            "checksum inside a comment is no checksum",
            b"N1 G1 X1 ;*99\n",
            [b"Error:No Checksum with line number, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        (
            "a long numbered line loses its checksum",
            num(1, "M117 " + "x" * 100),
            [b"Error:No Checksum with line number, Last Line: 0", b"Resend: 1", b"ok"],
        ),
        ("lowercase n is not a line number", b"n5 M400\n", [b"ok"]),
        ("unknown command", b"M9999\n", [b'echo:Unknown command: "M9999"', b"ok"]),
        ("unknown with arguments", b"G5 X1 Y1\n", [b'echo:Unknown command: "G5 X1 Y1"', b"ok"]),
        ("unknown numbered", num(1, "M9999"), [b'echo:Unknown command: "M9999"', b"ok"]),
        ("not a command at all", b"hello\n", [b'echo:Unknown command: "hello"', b"ok"]),
        ("an empty numbered command", num(1, ""), [b'echo:Unknown command: "*95"', b"ok"]),
        ("M105", b"M105\n", [b"ok" + TEMPS_IDLE]),
        ("M105 numbered", num(1, "M105"), [b"ok" + TEMPS_IDLE]),
        ("M114", b"M114\n", [b"X:0.00 Y:0.00 Z:0.00 E:0.00 Count X:0 Y:0 Z:0", b"ok"]),
        ("M118", b"M118 E1 hello\n", [b"echo:hello", b"ok"]),
        ("T0", b"T0\n", [b"ok"]),
        ("T1", b"T1\n", [b"echo:T1 Invalid extruder", b"ok"]),
        ("no-space parameters", b"G1X10Y10F3000\n", [b"ok"]),
        ("M113 query", b"M113\n", [b"echo:M113 S2", b"ok"]),
    ],
)
def test_line_protocol(name, sent, replies):
    fw = booted()
    assert exchange(fw, sent) == replies, name


def test_resend_without_ok_in_2_0_9_mode():
    fw = booted(resend_ok=False)
    assert exchange(fw, CS_BAD) == [b"Error:checksum mismatch, Last Line: 0", b"Resend: 1"]


def test_sequence_and_resend_recovery():
    fw = booted()
    assert exchange(fw, num(0, "M110 N0")) == [b"ok"]
    assert exchange(fw, num(1, "G28")) == [b"echo:busy: processing", b"ok"]
    assert exchange(fw, b"N2 G1 X10 Y10 F3000*78\n") == [b"ok"]
    assert exchange(fw, b"N3 G1 X20*0\n") == [
        b"Error:checksum mismatch, Last Line: 2",
        b"Resend: 3",
        b"ok",
    ]
    assert exchange(fw, num(3, "G1 X20")) == [b"ok"]
    assert fw.last_n == 3
    assert list(zip(fw.exec_numbers, fw.exec_texts, strict=True)) == [
        (0, "M110 N0"),
        (1, "G28"),
        (2, "G1 X10 Y10 F3000"),
        (3, "G1 X20"),
    ]


def test_flush_then_every_line_in_flight_errs_again():
    fw = booted()
    # A burst: the bad line and two good ones arrive together; the error flushes the rest.
    burst = b"N1 G1 X1*0\n" + num(2, "G1 X2") + num(3, "G1 X3")
    assert exchange(fw, burst, settle=0.01) == [
        b"Error:checksum mismatch, Last Line: 0",
        b"Resend: 1",
        b"ok",
    ]
    assert fw.stats["rx_flushed"] == len(num(2, "G1 X2") + num(3, "G1 X3"))
    # Lines still in flight arrive after the flush: each one errs and asks again.
    for n in (4, 5):
        assert exchange(fw, num(n, f"G1 X{n}"), settle=0.01) == [
            b"Error:Line Number is not Last Line Number+1, Last Line: 0",
            b"Resend: 1",
            b"ok",
        ]
    assert fw.lines_executed == 0
    assert exchange(fw, num(1, "G1 X1")) == [b"ok"]


def test_truncation_of_an_unnumbered_line():
    fw = booted()
    assert exchange(fw, b"M117 " + b"y" * 200 + b"\n") == [b"ok"]
    assert fw.exec_texts == [("M117 " + "y" * 200)[:95]]


@pytest.mark.parametrize(
    ("lines", "next_ok", "next_bad"),
    [
        ([num(0, "M110 N0")], 1, 2),
        ([b"M110 N41\n"], 42, 41 + 3),
        ([num(7, "M110 N100")], 101, 7),  # the number comes from the N after M110
        ([b"N-1 M110 N-1*125\n"], 0, 1),  # Printrun's hello
    ],
)
def test_m110(lines, next_ok, next_bad):
    fw = booted()
    for line in lines:
        assert exchange(fw, line) == [b"ok"]
    assert exchange(fw, num(next_bad, "M400"))[0].startswith(b"Error:Line Number")
    assert exchange(fw, num(next_ok, "M400")) == [b"ok"]


def test_m110_executed_late_resets_the_counter_again():
    # Marlin sets last_N when M110 is read AND when it is executed: lines read in between
    # are checked against the old count. A host must wait for M110's ok.
    fw = booted()
    fw.receive(num(1, "G4 S1"), 0.0)
    fw.receive(b"M110 N50\n" + num(2, "M400"), 0.0)
    fw.run_until(10.0)
    assert [line for _, line in fw.out] == [b"ok\n", b"ok\n", b"ok\n"]
    assert fw.last_n == 50


def test_m115():
    fw = booted()
    lines = exchange(fw, b"M115\n")
    assert lines[0] == FIRMWARE_NAME.encode()
    assert lines[0].startswith(b"FIRMWARE_NAME:Marlin 2.1")
    caps = dict(line.split(b":")[1:] for line in lines[1:-1])
    assert caps[b"AUTOREPORT_TEMP"] == b"1"
    assert caps[b"EMERGENCY_PARSER"] == b"1"
    assert len(caps) == len(CAPABILITIES)
    assert lines[-1] == b"ok"
    assert caps[b"ARCS"] == b"1"  # ARC_SUPPORT, as Marlin 2.1 builds by default
    no_arcs = dict(ln.split(b":")[1:] for ln in exchange(booted(arcs=False), b"M115\n")[1:-1])
    assert no_arcs[b"ARCS"] == b"0" and caps[b"PROGRESS"] == b"0"
    # SET_PROGRESS_MANUALLY: M73 is taken, and M115 says so
    fw = booted(progress=True)
    assert exchange(fw, b"M73 P50 R10\n") == [b"ok"]
    assert b"Cap:PROGRESS:1" in exchange(fw, b"M115\n")
    assert exchange(booted(), b"M73 P50\n") == [b'echo:Unknown command: "M73 P50"', b"ok"]


def test_advanced_ok():
    fw = booted(advanced_ok=True)
    assert exchange(fw, num(1, "G1 X10 F600")) == [b"ok N1 P14 B3"]
    assert exchange(fw, b"M400\n") == [b"ok P15 B3"]
    assert exchange(fw, b"  " + num(2, "M400")) == [b"ok P15 B3"]  # buffer starts with ' '
    assert exchange(fw, b"M105\n") == [b"ok" + TEMPS_IDLE]  # M105 has its own ok
    assert exchange(fw, b"N3 M400*0\n")[-1] == b"ok"  # the ok after Resend is plain


# ---------------------------------------------------------------- timing: planner, ring, RX


def test_move_time_is_a_trapezoid():
    fw = booted(junction_deviation=0.0)
    # a CLASSIC_JERK build: 100 mm at 100 mm/s, 3000 mm/s², jerk 10 mm/s at both ends.
    v, a, v0, d = 100.0, 3000.0, 10.0, 100.0
    d_acc = (v * v - v0 * v0) / (2 * a)
    expected = 2 * (v - v0) / a + (d - 2 * d_acc) / v
    out = timed(fw, b"G1 X100 F6000\nM400\n")
    assert out[0] == (pytest.approx(0.0002), b"ok")
    assert out[1][1] == b"ok"
    # M400: when motion ends; a move alone in the planner starts BLOCK_DELAY_FOR_1ST_MOVE late
    wait = 0.0002 + BLOCK_DELAY_1ST_MOVE
    assert out[1][0] == pytest.approx(wait + expected, abs=1e-9)
    # A short move never reaches cruise: a triangle.
    fw = booted(junction_deviation=0.0)
    out = timed(fw, b"G1 X0.1 F6000\nM400\n")
    vp = math.sqrt(v0 * v0 + a * 0.1)
    assert out[1][0] == pytest.approx(wait + 2 * (vp - v0) / a, abs=1e-9)


def _trap(d: float, v: float, a: float, vi: float, vo: float) -> float:
    """A move's duration from *vi* up to *v* and down to *vo* (the test's own formula)."""
    up, down = (v * v - vi * vi) / (2 * a), (v * v - vo * vo) / (2 * a)
    if up + down <= d:
        return (v - vi) / a + (v - vo) / a + (d - up - down) / v
    peak = math.sqrt((2 * a * d + vi * vi + vo * vo) / 2)
    return (peak - vi) / a + (peak - vo) / a


def test_look_ahead_runs_queued_moves_through_their_junctions():
    # classic jerk: ten collinear 10 mm moves: the first waits in the empty planner until the
    # third is queued (BLOCK_DELAY_FOR_1ST_MOVE), then all run as one 100 mm move, 10 up to 100
    # down to 10 (jerk speed 10)
    fw = booted(junction_deviation=0.0)
    moves = b"".join(b"G1 X%d F6000\n" % (10 * (i + 1)) for i in range(10))
    out = timed(fw, moves + b"M400\n")
    a, v, j = 3000.0, 100.0, 10.0
    assert out[-1][1] == b"ok"
    expected = 0.0006 + _trap(100, v, a, j, j)
    assert out[-1][0] == pytest.approx(expected, abs=1e-6)
    # a 30° turn: the Y axis changes by v/2, the X axis by 0.13 v: through it at 20 mm/s
    fw = booted(junction_deviation=0.0)
    out = timed(fw, b"G1 X1 F600\nG1 X51 F6000\nG1 X94.301 Y25\nM400\n")
    c = math.cos(math.radians(30))
    vj = min(j / (1 - c), j / 0.5)
    d2 = math.hypot(43.301, 25)
    first = _trap(1, 10, a, j, j)  # at 10 mm/s: the jerk speed itself
    expected = 0.0006 + first + _trap(50, v, a, j, vj) + _trap(d2, v, a, vj, j)
    assert vj == pytest.approx(20.0) and out[-1][0] == pytest.approx(expected, abs=1e-4)


def test_look_ahead_makes_a_curve_of_short_segments_fast():
    # 0.25 mm chords of a 20 mm circle at 50 mm/s: without look-ahead each would start and
    # stop at 10 mm/s (6.6 s); with it the head keeps its speed through the 0.7° turns
    n = 502
    pts = [
        (20 * math.cos(2 * math.pi * k / n), 20 * math.sin(2 * math.pi * k / n))
        for k in range(n + 1)
    ]
    lines = b"G1 X20 Y0 F3000\n" + b"".join(b"G1 X%.4f Y%.4f\n" % p for p in pts[1:])
    fw = booted(planner=16)
    sent = lines.split(b"\n")[:-1]
    oks = pump(fw, [ln + b"\n" for ln in sent] + [b"M400\n"], window=3)
    length = 2 * math.pi * 20
    isolated = n * _trap(length / n, 50, 3000, 10, 10)
    assert length / 50 < oks[-1] < length / 50 + 0.5 < isolated


def test_junction_deviation_is_the_default_motion():
    # Marlin 2.1's default: moves start and end at MINIMUM_PLANNER_SPEED (0.05 mm/s)
    a, v, v0 = 3000.0, 100.0, MIN_PLANNER_SPEED
    fw = booted()
    out = timed(fw, b"G1 X100 F6000\nM400\n")
    wait = 0.0002 + BLOCK_DELAY_1ST_MOVE  # alone in the planner: held back, then run
    assert out[1][0] == pytest.approx(wait + _trap(100, v, a, v0, v0), abs=1e-9)
    # ten collinear moves: once the third is queued, all as one
    fw = booted()
    moves = b"".join(b"G1 X%d F6000\n" % (10 * (i + 1)) for i in range(10))
    out = timed(fw, moves + b"M400\n")
    expected = 0.0006 + _trap(100, v, a, v0, v0)
    assert out[-1][0] == pytest.approx(expected, abs=1e-6)
    # a 90° turn at 0.013 mm: v² = a·jd·sin 45° / (1 − sin 45°), 9.7 mm/s
    fw = booted()
    out = timed(fw, b"G1 X1 F600\nG1 X51 F6000\nG1 X51 Y50\nM400\n")
    s = math.sin(math.radians(45))
    vj = math.sqrt(a * 0.013 * s / (1 - s))
    # (planned together: the first, at its own 10 mm/s, flows into the second at that)
    first = _trap(1, 10, a, v0, 10)
    expected = 0.0006 + first + _trap(50, v, a, 10, vj) + _trap(50, v, a, vj, v0)
    assert vj == pytest.approx(9.70, abs=0.01) and out[-1][0] == pytest.approx(expected, abs=1e-4)
    # M205 J sets it: 0.1 mm lets the turn go at 27 mm/s
    fw = booted()
    out = timed(fw, b"M205 J0.1\nG1 X1 F600\nG1 X51 F6000\nG1 X51 Y50\nM400\n")
    vj = math.sqrt(a * 0.1 * s / (1 - s))
    expected = 0.0008 + first + _trap(50, v, a, 10, vj) + _trap(50, v, a, vj, v0)
    assert out[-1][0] == pytest.approx(expected, abs=1e-4)


def test_junction_deviation_slows_short_segments_round_a_curve():
    # JD_HANDLE_SMALL_SEGMENTS: 0.25 mm chords turning 10° pass at √(length·a / θ), θ by
    # Marlin's own polynomial (≥ 0.033 rad): 66 mm/s, not the JD formula's 101
    theta = math.radians(10)
    c = -math.cos(theta)  # Marlin's junction_cos_theta of two such chords
    u0 = (1.0, 0.0, 0.0, 0.0)
    u1 = (math.cos(theta), math.sin(theta), 0.0, 0.0)
    limits = (3000, 3000, 100, 10000)
    got = _jd_speed(u0, 200.0, u1, 200.0, 0.25, 3000.0, 0.013, limits)
    s = math.sqrt(0.5 * (1 - c))
    jd_only = math.sqrt(3000 * 0.013 * s / (1 - s))
    assert jd_only == pytest.approx(101, abs=1)
    # Marlin's acos(−t), t = −junction_cos_theta, within its stated ±0.033 rad of θ
    t = -c
    coef = (0.032843707, -1.451838349, 29.66153956, -131.1123477, 262.8130562, -242.7199627)
    poly = sum(k * t**i for i, k in enumerate((*coef, 84.31466202)))
    marlin_theta = math.pi / 2 - poly
    assert abs(marlin_theta - theta) < 0.033
    assert got == pytest.approx(math.sqrt(0.25 * 3000 / marlin_theta), rel=1e-9)
    assert 60 < got < 75
    # a chord of 1 mm or more: the JD formula alone; and never above the nominal speeds
    assert _jd_speed(u0, 200.0, u1, 200.0, 1.0, 3000.0, 0.013, limits) == pytest.approx(jd_only)
    assert _jd_speed(u0, 200.0, u1, 40.0, 1.0, 3000.0, 0.013, limits) == 40.0
    # a reversal: the minimum planner speed
    back = (-1.0, 0.0, 0.0, 0.0)
    assert _jd_speed(u0, 200.0, back, 200.0, 5.0, 3000.0, 0.013, limits) == MIN_PLANNER_SPEED


@pytest.mark.parametrize(
    ("gaps", "starts"),
    [
        ((0.03, 0.03), 0.0602),  # the third move 60 ms after the first: it starts then
        ((0.05, 0.2), 0.1002),  # two within 100 ms: the first starts at BLOCK_DELAY_FOR_1ST_MOVE
        ((0.0,), 0.1002),  # two at once: the same
    ],
)
def test_a_move_into_an_empty_planner_waits_for_the_next(gaps: tuple, starts: float):
    # Marlin's BLOCK_DELAY_FOR_1ST_MOVE: the stepper takes the first block of an empty
    # planner after 100 ms, or as soon as three blocks are queued, whichever comes first
    fw = booted()
    fw.receive(b"G1 X100 F600\n", 0.0)
    t = 0.0
    for k, gap in enumerate(gaps):
        t += gap
        fw.run_until(t)
        fw.receive(b"G1 Y%d F600\n" % (10 * (k + 1)), t)
    fw.run_until(t + 0.001)
    block = fw._blocks[0]
    assert block[2] == 100.0 and block[0] == pytest.approx(starts, abs=1e-9)
    # a move started is not held again: the next move, queued behind it, follows it
    fw.receive(b"G1 X0 F600\n", 0.5)
    fw.run_until(0.501)
    assert fw._blocks[0][0] == pytest.approx(starts, abs=1e-9)
    assert all(b[18] for b in fw._blocks[1:])


def test_m205_out_of_range_is_marlins_error_and_a_classic_build_takes_jerks():
    fw = booted()
    assert exchange(fw, b"M205 J0.5\n") == [b"Error:?J out of range (0.01 to 0.3)", b"ok"]
    fw = booted(junction_deviation=0.0)
    assert exchange(fw, b"M205 X20 Y20\n") == [b"ok"]
    # a 90° turn: each axis changes by the junction speed, at most 20 mm/s now
    out = timed(fw, b"G1 X1 F600\nG1 X51 F6000\nG1 X51 Y50\nM400\n")
    a, v = 3000.0, 100.0
    # (the first move runs at its own 10 mm/s, and the second enters at that)
    expected = 0.0006 + _trap(1, 10, a, 10, 10) + _trap(50, v, a, 10, 20) + _trap(50, v, a, 20, 20)
    assert out[-1][0] == pytest.approx(expected, abs=1e-4)


# ---------------------------------------------------------------- arcs (ARC_SUPPORT)


def _m114(lines: list[bytes]) -> bytes:
    return next(ln for ln in lines if ln.startswith(b"X:"))


def test_arc_full_circle_ends_at_its_start_with_all_its_e():
    fw = booted()
    out = exchange(fw, b"G1 X50 Y50 F1200\nG2 X50 Y50 I10 J0 E5\nM114\n")
    assert _m114(out) == b"X:50.00 Y:50.00 Z:0.00 E:5.00 Count X:4000 Y:4000 Z:0"
    assert not any(b"Error" in ln or b"Unknown" in ln for ln in out)
    assert fw.extruded == pytest.approx(5.0)
    # a helix: Z and E shared out along it, the end exactly where G3 says
    out = exchange(fw, b"G3 X60 Y60 Z2 I10 J0 E6\nM114\n")
    assert _m114(out).startswith(b"X:60.00 Y:60.00 Z:2.00 E:6.00")


@pytest.mark.parametrize(
    ("flat", "min_segments", "segments"),
    [
        (2 * math.pi * 10, 72, 72),  # a circle of radius 10: 72 of 0.87 mm (MIN_CIRCLE_SEGMENTS)
        (2 * math.pi * 50, 72, 315),  # radius 50: whole millimetres would be 1.0005 mm: 315
        (2 * math.pi * 0.5, 72, 31),  # radius 0.5: 72 would be 0.04 mm; 0.1 mm at least
        (math.pi * 20 / 2, 18, 32),  # a quarter of radius 20: 31.4 mm, 32 segments
        (0.05, 1, 1),  # shorter than MIN_ARC_SEGMENT_MM: one segment
        (1e9, 72, 65535),  # Marlin's 16-bit count
    ],
)
def test_arc_segments_follow_plan_arc(flat, min_segments, segments):
    assert arc_segments(flat, min_segments) == segments


def test_arc_takes_the_time_of_its_chords_at_the_feedrate():
    # a circle of radius 10 at 20 mm/s from rest: 72 chords; every junction inside it may
    # pass at √(a·r) = 173 mm/s, so the head cruises round: one trapezoid over the chords
    fw = booted()
    out = timed(fw, b"G1 X50 Y50 F1200\nM400\nG2 X50 Y50 I10 J0 F1200\nM400\n")
    oks = [t for t, ln in out if ln == b"ok"]
    chords = 72 * 2 * 10 * math.sin(math.pi / 72)
    expected = _trap(chords, 20.0, 3000.0, MIN_PLANNER_SPEED, MIN_PLANNER_SPEED)
    assert oks[-1] - oks[1] == pytest.approx(0.0002 + expected, abs=1e-6)


def test_arc_ok_waits_for_the_planner_to_take_its_last_segment():
    # 72 segments, a planner holding 15: G2's ok comes when segment 57 has started, not at
    # once as a G1's would (the host's window sees the arc as one slow command)
    fw = booted()
    out = timed(fw, b"G2 X0 Y0 I10 J0 F600\nM400\n")
    (arc_ok, end) = [t for t, ln in out if ln == b"ok"]
    assert 0.7 * end < arc_ok < 0.85 * end
    # meanwhile Marlin's keepalive: the arc blocks the command queue for seconds
    assert [ln for t, ln in out if t < arc_ok] == [b"echo:busy: processing"] * 2
    assert end == pytest.approx(72 * 2 * 10 * math.sin(math.pi / 72) / 10.0, rel=0.01)


def test_arc_by_radius_short_and_long_way():
    # R > 0: the short arc (60° of a radius-10 circle), R < 0: the long one (300°)
    fw = booted()
    short = timed(fw, b"G2 X10 Y0 R10 F600\nM400\nM114\n")
    fw = booted()
    long_ = timed(fw, b"G2 X10 Y0 R-10 F600\nM400\nM114\n")
    t_short = [t for t, ln in short if ln == b"ok"][1]
    t_long = [t for t, ln in long_ if ln == b"ok"][1]
    assert t_short == pytest.approx(10 * math.pi / 3 / 10, rel=0.01)
    assert t_long == pytest.approx(10 * 5 * math.pi / 3 / 10, rel=0.01)
    for out in (short, long_):
        assert _m114([ln for _, ln in out]).startswith(b"X:10.00 Y:0.00")


@pytest.mark.parametrize(
    "cmd",
    [
        b"G2 X10",  # neither I/J nor R
        b"G2 X10 R0",  # R0
        b"G2 R5",  # R ending where it starts
        b"G2 X10 I0 J0",  # a centre at the start
        b"G3 X10 R",  # R without a value is not R: and no I/J either
    ],
)
def test_arc_without_a_centre_is_marlins_error_and_no_move(cmd):
    fw = booted()
    out = exchange(fw, cmd + b"\nM114\n")
    assert out[:2] == [b"Error:G2/G3 bad parameters", b"ok"]
    assert _m114(out).startswith(b"X:0.00 Y:0.00 Z:0.00 E:0.00")


def test_arc_marlins_corner_cases():
    fw = booted()
    # an end on the ray from the centre through the start turns 0°: plan_arc returns, and
    # nothing moves, not even the E the line asks for
    out = exchange(fw, b"G1 X10 F3000\nG2 X20 Y0 I-5 J0 E1\nM114\n")
    assert _m114(out).startswith(b"X:10.00 Y:0.00 Z:0.00 E:0.00")
    # a circle too small to move along: its E goes to G1 (a retraction or a prime)
    out = exchange(fw, b"G2 I0.00001 J0 E-2\nM114\n")
    assert _m114(out).startswith(b"X:10.00 Y:0.00 Z:0.00 E:-2.00")


def test_a_build_without_arc_support():
    assert from_url("marlinsim://?arcs=0").arcs is False
    assert from_url("marlinsim://").arcs is True
    fw = booted(arcs=False)
    assert exchange(fw, b"G2 X10 I5\n") == [b'echo:Unknown command: "G2 X10 I5"', b"ok"]


def test_jd_speed_inside_an_arc_is_the_curve_radius_hint():
    u0 = (1.0, 0.0, 0.0, 0.0)
    theta = math.radians(5)
    u1 = (math.cos(theta), math.sin(theta), 0.0, 0.0)
    limits = (3000, 3000, 100, 10000)
    # v² = a·r: 77.5 mm/s round a radius of 2 mm, whatever the chord
    got = _jd_speed(u0, 200.0, u1, 200.0, 0.17, 3000.0, 0.013, limits, 2.0)
    assert got == pytest.approx(math.sqrt(3000 * 2.0))
    assert _jd_speed(u0, 50.0, u1, 200.0, 0.17, 3000.0, 0.013, limits, 2.0) == 50.0
    # the hint does not change a reversal
    back = (-1.0, 0.0, 0.0, 0.0)
    assert _jd_speed(u0, 200.0, back, 200.0, 1, 3000.0, 0.013, limits, 2.0) == MIN_PLANNER_SPEED


def pump(fw: Firmware, lines: list[bytes], window: int) -> list[float]:
    """A send-ahead host in model time: keeps *window* lines in flight; returns the ok times."""
    sent = 0
    oks: list[float] = []
    t = fw.now
    while len(oks) < len(lines):
        while sent < len(lines) and sent - len(oks) < window:
            fw.receive(lines[sent], t)
            sent += 1
        fw.run_until(t + 3600.0, stop_on_output=True)
        for te, line in fw.out:
            assert line == b"ok\n"
            oks.append(te)
        fw.out.clear()
        t = fw.now
    return oks


def test_full_planner_holds_the_ok_of_a_move():
    fw = booted(junction_deviation=0.0)  # jerk 10 = the speed: every move takes 1 s exactly
    moves = [b"G1 X%d F600\n" % (10 * (i + 1)) for i in range(20)]  # ~1 s each
    oks = pump(fw, moves, window=4)
    assert len(oks) == 20 and fw.stats["rx_dropped"] == 0
    assert oks[14] < 0.01  # 15 moves fit the planner (BLOCK_BUFFER_SIZE - 1)
    assert oks[15] > 1.0  # the 16th waits until the first block is done, …
    assert oks[16] - oks[15] == pytest.approx(oks[17] - oks[16], rel=1e-6)
    assert oks[16] - oks[15] == pytest.approx(1.0 + 2 * 0.0 + (10 - 10) / 3000, abs=0.01)


def test_rx_overflow_drops_bytes_while_the_ring_is_full():
    fw = booted()
    hold = b"G4 S10\n"
    filler = b"".join(b"M400 ; pad %03d\n" % i for i in range(30))  # 15 bytes a line
    fw.receive(hold + b"M400\n" * 3 + filler, 0.0)
    fw.run_until(30.0)
    oks = [line for _, line in fw.out if line == b"ok\n"]
    # ring: G4 + 3 × M400; RX: 127 bytes = 8 whole lines + 7 bytes; the rest is lost.
    assert fw.stats["rx_dropped"] == len(filler) - 127
    assert len(oks) == 4 + 8  # the 7 bytes of the 9th line never see their EOL
    assert fw.lines_executed == 12


def test_busy_every_two_seconds_and_m113():
    fw = booted()
    out = timed(fw, b"G4 S5\n")
    assert out == [
        (pytest.approx(2.0), b"echo:busy: processing"),
        (pytest.approx(4.0), b"echo:busy: processing"),
        (pytest.approx(5.0002), b"ok"),
    ]
    assert exchange(fw, b"M113 S1\n") == [b"ok"]
    assert [line for _, line in timed(fw, b"G4 P2500\n")] == [
        b"echo:busy: processing",
        b"echo:busy: processing",
        b"ok",
    ]
    assert exchange(fw, b"M113 S0\n") == [b"ok"]
    assert exchange(fw, b"G4 S5\n") == [b"ok"]


@pytest.mark.parametrize("cmd", [b"G28", b"G29", b"M400"])
def test_busy_during_long_commands(cmd):
    fw = booted()
    exchange(fw, b"G1 X200 F600\n", settle=0.01)  # 20 s of motion for M400 to wait on
    lines = exchange(fw, cmd + b"\n", settle=120.0)
    assert lines[-1] == b"ok"
    assert set(lines[:-1]) == {b"echo:busy: processing"}
    assert len(lines) > 1


# ---------------------------------------------------------------- temperatures


def test_heater_first_order():
    h = Heater(21.0, 400.0, 60.0, 60.0)
    h.set_target(0.0, 210.0)
    t_hit = 60.0 * math.log((400 - 21) / (400 - 210))
    assert h.temp(t_hit / 2) == pytest.approx(400 - 379 * math.exp(-t_hit / 120))
    assert h.temp(t_hit + 1) == 210.0
    assert h.time_at(209.0) == pytest.approx(60.0 * math.log(379 / 191))
    h.set_target(t_hit + 1, 0.0)
    assert h.temp(t_hit + 61) == pytest.approx(21 + 189 * math.exp(-1))


def test_m109_reports_once_a_second_then_ok():
    fw = booted()
    out = timed(fw, b"M109 S200\n", settle=200.0)
    reports = [(t, line) for t, line in out if line.startswith(b" T:")]
    assert reports[0] == (0.0, b" T:21.00 /200.00 B:21.00 /0.00 @:127 B@:0 W:?")
    gaps = {round(b[0] - a[0], 6) for a, b in itertools.pairwise(reports)}
    assert gaps == {1.0}
    t_window = 60.0 * math.log((400 - 21) / (400 - 199))
    ok_t = next(t for t, line in out if line == b"ok")
    assert ok_t == pytest.approx(t_window + 10.0)
    waits = [line.rsplit(b"W:", 1)[1] for _, line in reports]
    assert waits[-1] == b"0"
    assert b"9" in waits and b"?" in waits
    assert all(line[:9] == b"echo:busy" for _, line in out if not line.startswith((b" T", b"ok")))
    assert exchange(fw, b"M105\n") == [b"ok T:200.00 /200.00 B:21.00 /0.00 @:60 B@:0"]


def test_m190_and_m140_m104():
    fw = booted()
    assert exchange(fw, b"M140 S60\n", settle=0.01) == [b"ok"]
    assert exchange(fw, b"M104 S210\n", settle=0.01) == [b"ok"]
    lines = exchange(fw, b"M190 S60\n", settle=600)
    assert lines[-1] == b"ok"
    assert lines[0].startswith(b" T:") and b" /60.00 " in lines[0] and lines[0].endswith(b"W:?")
    assert exchange(fw, b"M105\n") == [b"ok T:210.00 /210.00 B:60.00 /60.00 @:63 B@:38"]


def test_m109_s_does_not_wait_for_cooling_but_r_does():
    fw = booted()
    exchange(fw, b"M109 S200\n", settle=200)
    assert exchange(fw, b"M109 S150\n", settle=0.01) == [b"ok"]
    fw2 = booted()
    exchange(fw2, b"M109 S200\n", settle=200)
    lines = exchange(fw2, b"M109 R150\n", settle=0.5)
    assert lines and lines[0].endswith(b"W:?")


def test_m155_autoreport():
    fw = booted()
    out = timed(fw, b"M155 S2\n", settle=7.0)
    assert out[0] == (pytest.approx(0.0002), b"ok")
    assert [round(t, 4) for t, _ in out[1:]] == [2.0, 4.0, 6.0]
    assert {line for _, line in out[1:]} == {TEMPS_IDLE}
    exchange(fw, b"M155 S0\n", settle=1.0)
    assert exchange(fw, b"M400\n", settle=10.0) == [b"ok"]


# ---------------------------------------------------------------- emergency, kill, state


def test_m112_kills_and_then_silence():
    fw = booted()
    assert exchange(fw, b"M112\n") == [
        b"echo:M112 Shutdown",
        b"Error:Printer halted. kill() called!",
    ]
    assert fw.killed and fw.halt_reason == "M112"
    assert exchange(fw, b"M105\n") == []


def test_m112_jumps_a_full_ring():
    fw = booted()
    pump(fw, [b"G1 X%d F60\n" % (i + 1) for i in range(15)], window=4)  # planner full
    fw.receive(b"".join(b"G1 X%d\n" % (i + 16) for i in range(5)), fw.now)  # ring full + RX
    fw.run_until(0.1)
    assert len(fw._ring) == 4 and fw.out == []
    fw.receive(num(5, "M112"), 0.2)  # even numbered, while nothing is read from RX
    fw.run_until(0.3)
    assert [line for _, line in fw.out] == [
        b"echo:M112 Shutdown\n",
        b"Error:Printer halted. kill() called!\n",
    ]
    assert fw.out[0][0] == pytest.approx(0.2)


def test_m108_ends_a_heating_wait():
    fw = booted()
    fw.receive(b"M109 S200\n", 0.0)
    fw.run_until(2.5)
    fw.out.clear()
    fw.receive(b"M108\n", 2.5)
    fw.run_until(3.0)
    assert fw.out[-2:] == [(2.5, b"ok\n"), (pytest.approx(2.5002), b"ok\n")]


def test_m410_quickstop_clears_the_planner():
    fw = booted()
    fw.receive(b"G1 X100 F600\nG1 X200\nM400\n", 0.0)
    fw.run_until(5.0)
    fw.receive(b"M410\n", 5.0)
    fw.run_until(5.01)
    # at 10 mm/s from 0.1 s (the first of two moves waits BLOCK_DELAY_FOR_1ST_MOVE)
    assert fw.pos[0] == pytest.approx(49.0, abs=0.5)
    oks = [te for te, line in fw.out if line == b"ok\n"]
    assert oks == [0.0002, 0.0004, 5.0, pytest.approx(5.0002)]  # M400 released at once


@pytest.mark.parametrize(
    ("lines", "pos", "extruded"),
    [
        ([b"G1 X10 Y20 Z0.3 E5 F1200"], [10, 20, 0.3], 5.0),
        ([b"G91", b"G1 X10 E1", b"G1 X10 E1"], [20, 0, 0], 2.0),
        ([b"M83", b"G1 X1 E1", b"G1 X2 E1"], [2, 0, 0], 2.0),
        ([b"G1 E5", b"G92 E0", b"G1 E2"], [0, 0, 0], 7.0),
        ([b"M83", b"G90", b"G1 E3", b"G1 E3"], [0, 0, 0], 3.0),  # G90 clears E-relative too
        ([b"G1 X5 Y5", b"G28 X"], [0, 5, 0], 0.0),
        ([b"G1 X5 Y5 Z5", b"G28"], [0, 0, 0], 0.0),
        ([b"G1 X5", b"G92 X0", b"G1 X1"], [1, 0, 0], 0.0),
    ],
)
def test_positioning(lines, pos, extruded):
    fw = booted()
    exchange(fw, b"\n".join(lines) + b"\n", settle=120)
    rep = fw.report()
    assert rep["position"] == pytest.approx(pos)
    assert rep["e"] == pytest.approx(extruded)


def test_fan_and_report_keys():
    fw = booted()
    exchange(fw, b"M106 S128\n")
    assert fw.report()["fan"] == 128
    exchange(fw, b"M106\n")
    assert fw.report()["fan"] == 255
    exchange(fw, b"M107\n")
    rep = fw.report()
    assert rep["fan"] == 0
    for key in ("lines_executed", "seconds", "position", "e", "hotend", "bed", "killed"):
        assert key in rep
    assert rep["halt_reason"] is None


# ---------------------------------------------------------------- faults at line L


@pytest.mark.parametrize(
    ("fault", "tail", "executed", "reason"),
    [
        ("kill", [b"Error:Printer halted. kill() called!"], 2, "kill"),
        (
            "thermal",
            [
                b"Error:Thermal Runaway, system stopped! Heater_ID: 0",
                b"Error:Printer halted. kill() called!",
            ],
            2,
            "thermal runaway",
        ),
        ("disconnect", [], 2, "disconnect"),
    ],
)
def test_fault_at_line(fault, tail, executed, reason):
    fw = booted(faults=(Fault(fault, 3),))
    lines = exchange(fw, b"M400\n" * 5)
    assert lines == [b"ok", b"ok", *tail]
    assert fw.lines_executed == executed
    assert fw.halt_reason == reason
    assert fw.killed == (fault != "disconnect")


def test_stall_at_line():
    fw = booted(faults=(Fault("stall", 2, 5.0),))
    out = timed(fw, b"M400\nM400\nM400\n")
    assert [line for _, line in out] == [b"ok"] * 3
    assert out[0][0] == pytest.approx(0.0002)
    assert out[1][0] == pytest.approx(5.0004)  # silence for 5 s before command 2


def test_stall_blocks_reading_so_rx_overflows():
    fw = booted(faults=(Fault("stall", 1, 5.0),))
    fw.receive(b"".join(b"M400 ; pad %03d\n" % i for i in range(20)), 0.0)
    fw.run_until(10.0)
    assert fw.stats["rx_dropped"] == 20 * 15 - 4 * 15 - 127  # 4 lines were in the ring


# ---------------------------------------------------------------- emergency parser


@pytest.mark.parametrize(
    ("stream", "fired"),
    [
        (b"M112\n", ["M112"]),
        (b"N5 M112*11\n", ["M112"]),
        (b"N5 M 112\n", ["M112"]),
        (b"M108\nM410\n", ["M108", "M410"]),
        (b"G1 M112\n", []),
        (b"N12\nM112\n", []),  # a line ending in a prefix state makes it skip the next line
        (b"M1120\n", ["M112"]),  # trailing characters are ignored
        (b"M105\n", []),
    ],
)
def test_emergency_parser(stream, fired):
    ep = EmergencyParser()
    assert [cmd for _, cmd in ep.feed(stream)] == fired
    # byte by byte gives the same
    ep = EmergencyParser()
    got = []
    for i in range(len(stream)):
        got += [cmd for _, cmd in ep.feed(stream[i : i + 1])]
    assert got == fired
