"""Pauses for the printer's user (``--pause-at``, ``[print] pause_at``): where they go, the
writer's block, what is refused, and prints on the emulator that wait and go on.

A pause comes before the first layer whose top is above its height: the head retracts, lifts
(Marlin's nozzle park: to 20 mm, at least 2 mm up), parks, the display shows the message
(``M117``), ``M0`` waits for the user, and the head travels back over the last layer's end,
lifted and retracted, for the layer change to come down and the first bead to prime.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import serial

from fabpore import load_design, resources
from fabpore.cli import main
from fabpore.errors import InputError
from fabpore.gcodeio import read_gcode
from fabpore.host import Job, stream
from fabpore.host.job import Limits, open_gcode
from fabpore.host.progress import status_line
from fabpore.pipeline import SliceOptions, gcode_jobs, pause_layers
from fabpore.printspec import Pause
from fabpore.profiles import load_printer
from fabpore.safety import CommandChecker

DESIGN = "fig5"  # 25 layers of 0.2 mm: fast
AT = 2.0  # before layer 10 (its top at 2.2 mm)


def _write(path: Path, printer: str, pauses=None, **kw):
    job = gcode_jobs(load_design(DESIGN), SliceOptions(printer=printer, pause_at=pauses, **kw))[0]
    stats = job.write(path, workers=1)
    return job, stats


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    """fig5 for generic-marlin (absolute E) and the Ender-3 (relative E, retracting at each
    layer change), without and with a pause at 2 mm."""
    root = tmp_path_factory.mktemp("pause")
    out = {}
    for printer in ("generic-marlin", "creality-ender3"):
        for key, pauses in (("plain", None), ("paused", (Pause(AT, "insert the M3 nut"),))):
            path = root / f"{printer}-{key}.gcode"
            job, stats = _write(path, printer, pauses)
            out[printer, key] = (path, job, stats)
    return out


# ---------------------------------------------------------------- where


def test_a_pause_comes_before_the_first_layer_above_it() -> None:
    tops = np.round(0.2 * np.arange(1, 26), 10)
    assert pause_layers(tops, [Pause(1.0)]) == ((5, Pause(1.0)),)  # after the layer at 1.0
    assert pause_layers(tops, [Pause(1.05)]) == ((5, Pause(1.05)),)
    assert pause_layers(tops, [Pause(0.2)]) == ((1, Pause(0.2)),)  # after the first layer
    assert pause_layers(tops, [Pause(3.0), Pause(1.0)]) == ((5, Pause(1.0)), (15, Pause(3.0)))
    assert pause_layers(tops, [Pause(5.0), Pause(7.0)]) == ()  # at or above the top: none
    with pytest.raises(InputError, match="below the first layer's top"):
        pause_layers(tops, [Pause(0.1)])
    with pytest.raises(InputError, match="both pause before layer 5"):
        pause_layers(tops, [Pause(1.0), Pause(1.1)])


# ---------------------------------------------------------------- the writer's block


def _block(path: Path) -> tuple[list[str], list[str], tuple[float, float]]:
    """The pause's lines (``;PAUSE_PRINT`` to the travel back), the lines after them, and the
    XY the head was at before it."""
    lines = path.read_text().splitlines()
    at = lines.index(";PAUSE_PRINT")
    x = y = None
    for line in lines[:at]:
        if line.startswith(("G0 ", "G1 ")):
            x = float(m.group(1)) if (m := re.search(r" X(-?[0-9.]+)", line)) else x
            y = float(m.group(1)) if (m := re.search(r" Y(-?[0-9.]+)", line)) else y
    end = lines.index("M0", at) + 2  # the travel back is its last line
    return lines[at:end], lines[end:], (x, y)


@pytest.mark.parametrize("printer", ["generic-marlin", "creality-ender3"])
def test_the_pause_parks_waits_and_comes_back(files, printer) -> None:
    path, job, stats = files[printer, "paused"]
    p = load_printer(printer)
    block, after, (x, y) = _block(path)
    lines = path.read_text().splitlines()
    at = lines.index(";PAUSE_PRINT")
    assert lines[at - 3 : at - 1] == [";LAYER:10", ";Z:2.2"] or lines[at - 2] == ";Z:2.2"
    assert block[1] == "; pause before layer 10, above Z2"
    assert block[2].startswith("G1 E-" if p.relative_e else "G1 E")  # the retraction
    travel = f"F{p.speeds['travel'] * 60:g}"
    park = f"X{p.park_xy[0]:g} Y{p.park_xy[1]:g}"
    assert block[3:] == [
        f"G1 Z20 F{p.speeds['z'] * 60:g}",  # Marlin's park height (the last layer at 2 mm)
        f"G0 {park} {travel}",
        "M117 insert the M3 nut",
        "M0",
        f"G0 X{x:g} Y{y:g} {travel}",  # back over the last layer's end, still up
    ]
    # then the layer change comes down, and the first bead's travel and priming follow
    assert after[0].startswith("G1 Z2.2 ")
    assert next(ln for ln in after if ln.startswith("G1 E")).startswith(
        "G1 E5 " if p.relative_e else "G1 E"
    )
    assert stats.pauses == 1 and job.gcode_settings.pauses == (
        (10, Pause(AT, "insert the M3 nut")),
    )
    header = read_gcode(path, paths=False).header
    assert header["pause_at"] == "2 (layer 10)"


@pytest.mark.parametrize("printer", ["generic-marlin", "creality-ender3"])
def test_a_pause_deposits_the_same(files, printer) -> None:
    plain_path, _, plain = files[printer, "plain"]
    path, _, stats = files[printer, "paused"]
    a, b = read_gcode(plain_path), read_gcode(path)
    pa = [(q.xy, q.e) for layer in a.layers for q in layer.paths]
    pb = [(q.xy, q.e) for layer in b.layers for q in layer.paths]
    assert len(pa) == len(pb) and a.extruded == pytest.approx(b.extruded, abs=1e-9)
    for (xa, ea), (xb, eb) in zip(pa, pb, strict=True):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_allclose(ea, eb, atol=1e-9)
    assert stats.filament_mm == pytest.approx(plain.filament_mm, abs=1e-9)
    # its moves count in the estimate (lift, park and back, at most a few seconds here)
    assert 1.0 < stats.time_s - plain.time_s < 15.0
    # and stay in the build volume
    p = load_printer(printer)
    assert (b.bounds[1] <= np.array(p.build_volume)).all()
    assert b.bounds[1, 2] == max(a.bounds[1, 2], 20.0)  # the end G-code's lift, or the park's
    assert (b.bounds[0, :2] <= p.park_xy).all() and (b.bounds[1, :2] >= p.park_xy).all()


def test_the_park_height_stays_in_the_build_volume(tmp_path: Path) -> None:
    # a printer 10 mm tall: the park height is 10, not 20
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    text, n = re.subn(
        r"build_volume = \[([0-9.]+), ([0-9.]+), [0-9.]+\]", r"build_volume = [\1, \2, 10.0]", text
    )
    assert n == 1
    profile = tmp_path / "short.toml"
    profile.write_text(text)
    path = tmp_path / "short.gcode"
    _write(path, str(profile), (Pause(AT),))
    block, _, _ = _block(path)
    assert block[3].startswith("G1 Z10 ")
    assert read_gcode(path, paths=False).bounds[1, 2] == 10.0


def test_firmware_cancel_and_a_pause_feed_what_the_file_does(tmp_path: Path) -> None:
    # with M486 (CANCEL_OBJECTS) the pause comes down and primes itself, outside every
    # object: cancelling the object that prints first after it feeds exactly the file's E
    # less that object's deposits (a prime left to the object would be skipped with it)
    text = (resources.profiles_root() / "printers" / "creality-ender3.toml").read_text()
    profile = tmp_path / "creality-ender3.toml"
    profile.write_text(text.replace("# cancel_objects = false ", "cancel_objects = true  "))
    path = tmp_path / "batch.gcode"
    args = ["gcode", DESIGN, "--realizations", "0:3", "--printer", str(profile)]
    assert main([*args, "--pause-at", str(AT), "-o", str(path), "-q"]) == 0
    lines = path.read_text().splitlines()
    at = lines.index(";PAUSE_PRINT")
    m0 = lines.index("M0", at)
    assert lines[m0 + 2].startswith("G1 Z2 ") and lines[m0 + 3] == "G1 E5 F2400"
    first = next(ln for ln in lines[m0:] if ln.startswith("M486 S") and ln != "M486 S-1")
    index = int(first.split("S")[1])
    t = lines.index("M486 T3")
    cut = [*lines[: t + 1], f"M486 P{index}", *lines[t + 1 :]]
    limits = Limits.from_printer(load_printer(str(profile)))
    fed = []
    for program in (lines, cut):
        port = serial.serial_for_url(
            "marlinsim://?baud=0&cancel_objects=1&user_continue=5", timeout=0.05
        )
        try:
            stream(Job(program, check=CommandChecker(limits).check, limits=limits), port=port)
            fed.append(port.report()["e"])
        finally:
            port.close()
    name = f"{DESIGN}-r{index}"
    deposits, inside = 0.0, False
    for line in lines:
        if line == f"; printing object {name}":
            inside = True
        elif line.startswith(("; stop printing object", ";LAYER:")):
            inside = False
        elif inside and line.startswith(("G1 X", "G1 Y")):
            m = re.search(r"\bE(-?[0-9.]+)", line)
            deposits += float(m.group(1)) if m and float(m.group(1)) > 0 else 0.0
    assert fed[0] - fed[1] == pytest.approx(deposits, abs=1e-3)


# ---------------------------------------------------------------- on the printer


def _print(path: Path, printer: str, query: str, hook=None) -> tuple[dict, object]:
    limits = Limits.from_printer(load_printer(printer))
    job = open_gcode(path, check=CommandChecker(limits).check, limits=limits)
    port = serial.serial_for_url(f"marlinsim://?baud=0&{query}", timeout=0.05)
    try:
        summary = stream(
            job, port=port, progress=(lambda pr, now: hook(pr, now, port)) if hook else None
        )
        report = port.report()
    finally:
        port.close()
    return report, summary


@pytest.mark.parametrize("printer", ["generic-marlin", "creality-ender3"])
def test_the_printer_parks_waits_for_its_user_and_finishes(files, printer) -> None:
    path, _, stats = files[printer, "paused"]
    plain_path, _, plain = files[printer, "plain"]
    p = load_printer(printer)
    seen: list = []

    def hook(protocol, now, port) -> None:
        if protocol.waiting_for_user is not None and not seen:
            seen.append((port.report(), status_line(protocol, now)))

    wait = 20.0
    rep, summary = _print(path, printer, f"user_continue={wait:g}", hook)
    rep_plain, summary_plain = _print(plain_path, printer, "")
    ((at_wait, line),) = seen
    assert at_wait["position"] == [*p.park_xy, 20.0]  # parked while it waits
    assert "insert the M3 nut" in line and "type 'continue'" in line
    assert summary.user_waits == 1 and wait - 2.5 < summary.user_wait_s <= wait  # M113: 2 s
    assert summary_plain.user_waits == 0
    # everything printed, the same filament, and the time: the wait plus the pause's moves
    assert rep["e"] == pytest.approx(rep_plain["e"], abs=1e-6)
    assert rep["position"] == rep_plain["position"]
    moves = summary.seconds - summary_plain.seconds - wait
    assert moves == pytest.approx(stats.time_s - plain.time_s, abs=0.5)


def test_print_now_with_a_pause_says_it_waited(capsys) -> None:
    args = ["print-now", DESIGN, "--pause-at", f"{AT}:look", "--json"]
    assert main([*args, "--port", "marlinsim://?baud=0&user_continue=30"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["user_waits"] == 1 and 27.5 < doc["user_wait_seconds"] <= 30.0
    assert "waited 1× for you" in captured.err


# ---------------------------------------------------------------- refused


def _code(argv: list[str]) -> int:
    """main's exit code, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("0.1", "--pause-at: 0.1 mm is below the first layer's top (0.2 mm)"),
        ("5", "--pause-at: 5 mm is at or above the top of the print (5 mm): no layer follows it"),
        ("-1", "must be Z or LK, and :MESSAGE if need be (Z > 0 in mm, or K ≥ 1 a layer's"),
        ("abc", "as ;LAYER: counts), got 'abc'"),
        ("L0", "got 'L0'"),
        ("L2.5", "got 'L2.5'"),
        ("L25", "--pause-at: layer 25 is past the last layer (24): no layer follows it"),
        ("2:a;b", "the message must be printable ASCII without ';' or '*' only, got ';'"),
        ("2:a*b", "got '*'"),
        ("2:" + "x" * 61, "the message must be at most 60 characters, got 61"),
        ("2:caf\u00e9", "got '\u00e9'"),
    ],
)
def test_bad_pauses_are_exit_2(tmp_path: Path, capsys, value, message) -> None:
    out = tmp_path / "x.gcode"
    code = _code(["gcode", DESIGN, "--pause-at", value, "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    assert err.startswith("fabpore: error: ")
    assert not out.exists()


def test_a_pause_before_a_layer_by_its_number(files, tmp_path: Path, capsys) -> None:
    # L10: before ;LAYER:10, as preview --layer 10 numbers it: the block of --pause-at 2
    path = tmp_path / "l.gcode"
    args = ["gcode", DESIGN, "--pause-at", "L10:insert the M3 nut", "-o", str(path), "--json"]
    assert main(args) == 0
    part = json.loads(capsys.readouterr().out)["parts"][0]
    assert part["pauses"] == [
        {"z": None, "layer": 10, "layer_top": 2.2, "message": "insert the M3 nut"}
    ]
    block, _, _ = _block(path)
    by_height, _, _ = _block(files["generic-marlin", "paused"][0])
    assert block[1] == "; pause before layer 10" and block[2:] == by_height[2:]
    assert read_gcode(path, paths=False).header["pause_at"] == "layer 10"
    code = _code(["gcode", DESIGN, "--pause-at", "L10", "--pause-at", "2", "-o", str(path)])
    assert code == 2 and "layer 10 and 2 mm both pause before layer 10" in capsys.readouterr().err


def test_two_pauses_in_one_layer_are_refused(tmp_path: Path, capsys) -> None:
    code = main(
        ["gcode", DESIGN, "--pause-at", "2", "--pause-at", "2.1", "-o", str(tmp_path / "x.gcode")]
    )
    assert code == 2 and "2 mm and 2.1 mm both pause before layer 10" in capsys.readouterr().err


def _design(tmp_path: Path, pause_at: str) -> Path:
    text = resources.resolve("designs", DESIGN).read_text()
    if "[print]" in text:
        text = text.replace("[print]", f"[print]\npause_at = {pause_at}", 1)
    else:
        text += f"\n[print]\npause_at = {pause_at}\n"
    path = tmp_path / "d.toml"
    path.write_text(text)
    return path


def test_the_design_file_takes_pauses(tmp_path: Path, capsys) -> None:
    path = _design(tmp_path, '[1.0, { z = 2.0, message = "nut" }, { layer = 20 }]')
    assert main(["gcode", str(path), "-o", str(tmp_path / "d.gcode"), "--json"]) == 0
    part = json.loads(capsys.readouterr().out)["parts"][0]
    assert part["pauses"] == [
        {"z": 1.0, "layer": 5, "layer_top": 1.2, "message": "Paused above Z1: press to resume"},
        {"z": 2.0, "layer": 10, "layer_top": 2.2, "message": "nut"},
        {
            "z": None,
            "layer": 20,
            "layer_top": 4.2,
            "message": "Paused before layer 20: press to resume",
        },
    ]
    # the command line's replace the design's
    assert (
        main(["gcode", str(path), "-o", str(tmp_path / "e.gcode"), "--json", "--pause-at", "3"])
        == 0
    )
    part = json.loads(capsys.readouterr().out)["parts"][0]
    assert [q["z"] for q in part["pauses"]] == [3.0]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("2.0", "print.pause_at: must be a list of heights or tables"),
        ("[-1.0]", "print.pause_at.0: must be > 0"),
        ('[{ z = 2.0, text = "x" }]', "print.pause_at.0.text: unknown key"),
        ('[{ message = "x" }]', "print.pause_at.0: needs z (mm) or layer (a layer's number)"),
        ("[{ z = 2.0, layer = 10 }]", "print.pause_at.0: needs z (mm) or layer"),
        ("[{ layer = 0 }]", "print.pause_at.0.layer: must be ≥ 1"),
        ('[{ z = 2.0, message = "a;b" }]', "print.pause_at.0.message: must be printable ASCII"),
        ("[0.1]", "[print] pause_at: 0.1 mm is below the first layer's top"),
    ],
)
def test_bad_design_pauses_are_exit_2(tmp_path: Path, capsys, value, message) -> None:
    path = _design(tmp_path, value)
    assert main(["gcode", str(path), "-o", str(tmp_path / "d.gcode")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_park_outside_the_printer_is_refused(tmp_path: Path, capsys) -> None:
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    assert "# park = [10.0, 210.0] " in text  # the shipped profile says the default
    assert load_printer("generic-marlin").park_xy == (10.0, 210.0)
    assert load_printer("prusa-mk3s").park_xy == (50.0, 190.0)
    profile = tmp_path / "p.toml"
    profile.write_text(text.replace("# park = [10.0, 210.0] ", "park = [10.0, 230.0]"))
    assert main(["gcode", DESIGN, "--printer", str(profile), "-o", str(tmp_path / "x.gcode")]) == 2
    err = capsys.readouterr().err
    assert "[printer] park: y = 230 mm is outside the reachable 0..220 mm" in err
