"""The accelerations and junction deviation the time estimate assumes are set on the printer
(``M204``/``M205`` before the start G-code), and the estimate is then the emulated printer's
time: the emulator's firmware takes ``M204 P``, ``T`` and ``R`` as Marlin does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from fabpore import resources
from fabpore.emulator.firmware import (
    BLOCK_DELAY_1ST_MOVE,
    MIN_PLANNER_SPEED,
    Firmware,
    MarlinConfig,
)
from fabpore.gcode import GcodeSettings, fixed_time, motion_lines, start_lines
from fabpore.profiles import load_material, load_printer


@pytest.mark.parametrize(
    ("printer", "lines"),
    [
        ("generic-marlin", ["M204 P1000 R1000 T1500", "M205 J0.013"]),
        ("creality-ender3", ["M204 P500 R500 T1000", "M205 J0.08"]),
        ("prusa-mk3s", ["M204 P1000 R1250 T1250", "M205 J0.0256"]),  # Prusa's reads P R T too
    ],
)
def test_the_file_sets_what_the_estimate_assumes(printer: str, lines: list[str]) -> None:
    p = load_printer(printer)
    assert motion_lines(p) == lines
    s = GcodeSettings(
        printer=p, material=load_material("pla"), layers=1, layer_height=0.2,
        first_layer_height=0.2, line_width=0.45, print_max_z=0.2, title="t",
    )  # fmt: skip
    start = start_lines(s)
    assert start[: len(lines)] == lines  # before the maker's start G-code: its own M204 wins
    # Marlin refuses a J outside 0.01-0.3 (Error:?J out of range): then M204 alone
    assert motion_lines(dataclasses.replace(p, junction_deviation=0.005)) == [lines[0]]
    assert motion_lines(dataclasses.replace(p, emit_motion=False)) == []


def test_the_start_and_end_gcode_are_timed_as_the_body() -> None:
    p = load_printer("generic-marlin")  # 1000 / 1500 mm/s², retractions at 1000, Z at 100
    # a dwell, a Z move from the homed 0 at 10 mm/s (Z's 100 mm/s², not the travel's 1500), a
    # prime (E alone), a purge line
    lines = ["G28", "G4 S2", "G4 P500", "G1 Z5 F600", "M109 S215", "G92 E0", "G1 E3 F1200",
             "G1 X60 E9 F1000"]  # fmt: skip
    expected = 2.5 + _trap(5, 10, 100, 0) + _trap(3, 20, 1000, 0) + _trap(60, 1000 / 60, 1000, 0)
    assert fixed_time(lines, p) == pytest.approx(expected)
    # the end G-code starts at the top of the part: an absolute lift of 2 mm, not 52; a move
    # up and across holds Z's share (3/5 of the move) within its 100 mm/s²
    end = ["G1 Z52 F600", "G91", "G1 Z1", "G90", "G1 X14 Z56 F600"]
    lift = _trap(2, 10, 100, 0) + _trap(1, 10, 100, 0) + _trap(5, 10, 100 * 5 / 3, 0)
    assert fixed_time(end, p, (10.0, 10.0, 50.0)) == pytest.approx(lift)
    # a profile's own z_accel
    assert fixed_time(["G1 Z5 F600"], dataclasses.replace(p, z_accel=50.0)) == pytest.approx(
        _trap(5, 10, 50, 0)
    )


def test_a_profile_can_leave_the_firmwares_motion(tmp_path: Path) -> None:
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text.replace("[motion]\n", "[motion]\nemit = false\n"))
    assert load_printer(path).emit_motion is False
    out = tmp_path / "f.gcode"
    proc = run_cli("gcode", "fig1a", "--printer", str(path), "-o", str(out), "-q")
    assert proc.returncode == 0, proc.stderr
    body = out.read_text().splitlines()
    assert not any(ln.startswith(("M204", "M205")) for ln in body)
    path.write_text(text.replace("[motion]\n", "[motion]\nemit = 3\n"))
    proc = run_cli("gcode", "fig1a", "--printer", str(path), "-o", str(out), "-q")
    assert proc.returncode == 2 and "[motion] emit" in proc.stderr


def test_a_profile_sets_zs_acceleration(tmp_path: Path) -> None:
    # the estimate's Z moves follow [motion] z_accel (default Marlin's 100 mm/s²)
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    assert load_printer("generic-marlin").z_accel == 100.0
    assert load_printer("prusa-mk3s").z_accel == 200.0
    path = tmp_path / "stiff.toml"
    path.write_text(text.replace("[motion]\n", "[motion]\nz_accel = 400.0\n"))
    assert load_printer(path).z_accel == 400.0
    out = {}
    for name, prof in (("slow", "generic-marlin"), ("stiff", str(path))):
        out[name] = tmp_path / f"{name}.gcode"
        proc = run_cli("gcode", "fig1a", "--printer", prof, "-o", str(out[name]), "-q")
        assert proc.returncode == 0, proc.stderr

    def total(p: Path) -> float:
        return float(p.read_text().split("; estimated printing time [s] = ")[1].split()[0])

    def body(p: Path) -> list[str]:
        return [ln for ln in p.read_text().splitlines() if not ln.startswith(";")]

    def change(d: float, v: float, a: float) -> float:  # stop to stop: triangle or trapezoid
        return 2 * np.sqrt(d / a) if d < v * v / a else d / v + v / a

    # the same moves; 225 layer changes of 0.2 mm at Z's 5 mm/s
    assert body(out["slow"]) == body(out["stiff"])
    gain = total(out["slow"]) - total(out["stiff"])
    v = load_printer("generic-marlin").speeds["z"]
    assert gain == pytest.approx(224 * (change(0.2, v, 100) - change(0.2, v, 400)), abs=1.5)
    path.write_text(text.replace("[motion]\n", "[motion]\nz_accel = 0\n"))
    proc = run_cli("gcode", "fig1a", "--printer", str(path), "-o", str(tmp_path / "x.gcode"))
    assert proc.returncode == 2 and "[motion] z_accel" in proc.stderr


def _booted(**cfg) -> Firmware:
    fw = Firmware(MarlinConfig(**cfg))
    fw.run_until(0.0)
    fw.out.clear()
    return fw


def _m400_time(fw: Firmware, text: str) -> float:
    fw.receive((text + "\nM400\n").encode(), fw.now)
    fw.run_until(fw.now + 600.0)
    times = [t for t, line in fw.out if line == b"ok\n"]
    fw.out.clear()
    return times[-1]


def _trap(d: float, v: float, a: float, v0: float) -> float:
    up = (v * v - v0 * v0) / (2 * a)
    if 2 * up <= d:
        return 2 * (v - v0) / a + (d - 2 * up) / v
    peak = np.sqrt(a * d + v0 * v0)
    return 2 * (peak - v0) / a


@pytest.mark.parametrize(
    ("setting", "move", "accel"),
    [
        ("M204 P500 T1000", "G1 X100 F6000", 1000.0),  # a travel: T
        ("M204 P500 T1000", "G1 X100 E5 F6000", 500.0),  # it extrudes: P
        ("M204 S700", "G1 X100 F6000", 700.0),  # S: print and travel alike
        ("M204 R200", "G1 E5 F1500", 200.0),  # E alone: R
    ],
)
def test_the_emulator_takes_m204_as_marlin(setting: str, move: str, accel: float) -> None:
    fw = _booted()
    t = _m400_time(fw, setting + "\n" + move)
    d, v = (5.0, 25.0) if move.startswith("G1 E") else (100.0, 100.0)
    # (the move starts after M204's and its own 0.0002 s of command time, and waits alone in
    # the planner for BLOCK_DELAY_FOR_1ST_MOVE)
    start = 0.0004 + BLOCK_DELAY_1ST_MOVE
    assert t == pytest.approx(start + _trap(d, v, accel, MIN_PLANNER_SPEED), abs=1e-6)


@pytest.mark.parametrize(
    ("setting", "move", "d", "v", "accel"),
    [
        ("", "G1 Z10 F300", 10.0, 5.0, 100.0),  # Z alone: Z's maximum, not the travel's 3000
        ("", "G1 X10 Z10 F420", 200**0.5, 7.0, 100.0 * 2**0.5),  # Z's share of the move
        ("M201 Z50", "G1 Z10 F300", 10.0, 5.0, 50.0),  # M201 sets it
        ("M201 Z50 E400", "G1 E5 F1500", 5.0, 25.0, 400.0),  # E alone: E's maximum
        ("M203 Z2", "G1 Z10 F300", 10.0, 2.0, 100.0),  # M203: no axis faster than its own
        ("M201 X500 Y600", "G1 X30 Y40 F6000", 50.0, 100.0, 750.0),  # Y bites: 600 / 0.8
        ("M201 X0 Y-5", "G1 X100 F6000", 100.0, 100.0, 3000.0),  # not positive: left as it was
    ],
)
def test_the_emulator_holds_each_axis_within_its_maximum(
    setting: str, move: str, d: float, v: float, accel: float
) -> None:
    # Marlin's planner limits a block's acceleration so that no axis exceeds its M201 maximum
    # (a·|Δaxis|/length ≤ max): a Z move or a hop runs at Z's 100 mm/s², not M204's
    fw = _booted()
    t = _m400_time(fw, (setting + "\n" if setting else "") + move)
    start = (0.0004 if setting else 0.0002) + BLOCK_DELAY_1ST_MOVE
    assert t == pytest.approx(start + _trap(d, v, accel, MIN_PLANNER_SPEED), abs=1e-6)


@pytest.mark.parametrize(
    ("design", "printer", "material", "layers"),
    [
        ("fig3a", "creality-ender3", "pla", 225),  # 500 / 1000 mm/s², J 0.08: loops and pores
        ("fig3a", "creality-ender3", "petg", 225),  # PETG combs: routes round the pores
        ("fig5", "generic-marlin", "pla", 25),  # 1000 / 1500 mm/s², J 0.013: thin walls
    ],
)
def test_the_estimate_is_the_emulated_printers_time(
    tmp_path: Path, design: str, printer: str, material: str, layers: int
) -> None:
    # per layer, the header's ;TIME_ELAPSED: against the firmware model fed as fast as it
    # reads (an ideal host), an M400 at each layer change; heating and homing left out (the
    # estimate leaves them out). fig5's beads follow one another without a stop: an estimate
    # that stopped at each was 15-20 % long there.
    out = tmp_path / "e.gcode"
    args = ("gcode", design, "--printer", printer, "--material", material, "-o", str(out), "-q")
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    skip = ("M109", "M190", "M104", "M140", "G28", "G4")
    lines, est, before, k = [], [], 0.0, 0
    for raw in out.read_text().splitlines():
        if raw.startswith(";LAYER:"):
            lines += ["M400", f"M118 L{k}"]
            k += 1
        elif raw.startswith(";TIME_ELAPSED:"):
            t = float(raw.split(":")[1])
            est.append(t - before)
            before = t
        body = raw.split(";")[0].strip()
        if body and not body.startswith(skip):
            lines.append(body)
    lines += ["M400", f"M118 L{k}"]
    fw = Firmware(MarlinConfig(rx=1 << 26, bufsize=1 << 22))
    fw.run_until(0.0)
    fw.receive(("\n".join(lines) + "\n").encode(), 0.0)
    fw.run_until(1e7)
    marks = [t for t, line in fw.out if line.startswith(b"L")]
    emulated = np.diff(marks)
    estimate = np.array(est)
    assert len(emulated) == len(estimate) == layers
    # layer 0 starts with the purge lines and the last ends with the end G-code's moves
    ratio = emulated[1:-1] / estimate[1:-1]
    assert abs(emulated[1:-1].sum() / estimate[1:-1].sum() - 1) < 0.01
    assert 0.98 < np.median(ratio) < 1.02 and ratio.min() > 0.97 and ratio.max() < 1.03
