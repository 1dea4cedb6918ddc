"""Marlin's CANCEL_OBJECTS (``M486``): the writer's firmware labels (``[printer]
cancel_objects``), the emulator's ``cancel_objects`` build, and a print with an object
cancelled through print-now and the emulator."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import serial
from test_emulator import booted

from fabpore import load_design, resources
from fabpore.cli import main
from fabpore.emulator.firmware import Firmware
from fabpore.emulator.options import EmulatorOptions, from_url, to_query
from fabpore.gcodeio import parse_words, read_gcode
from fabpore.host import Job, stream
from fabpore.host.job import Limits, open_gcode
from fabpore.pipeline import GcodeJob, SliceOptions, gcode_jobs
from fabpore.profiles import load_printer
from fabpore.safety import CommandChecker

THICK = {"layer_height": 0.4, "first_layer_height": 0.4}  # few layers: fast


def _profile(root: Path, cancel_objects: bool) -> Path:
    """generic-marlin with ``[printer] cancel_objects`` set, under its own name (the header
    names the printer: the files of both settings must differ in their labels only)."""
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    assert "# cancel_objects = false " in text  # the shipped profile says it, commented
    value = "true" if cancel_objects else "false"
    root.mkdir(parents=True, exist_ok=True)
    path = root / "generic-marlin.toml"
    path.write_text(text.replace("# cancel_objects = false ", f"cancel_objects = {value}  "))
    return path


def _batch(profile: Path, **kw) -> GcodeJob:
    opts = SliceOptions(printer=str(profile), realizations="0:3", **THICK, **kw)
    return gcode_jobs(load_design("fig5"), opts)[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path | GcodeJob]:
    """fig5 realizations 0..2 in one job, written with and without firmware labels."""
    root = tmp_path_factory.mktemp("m486")
    out: dict[str, Path | GcodeJob] = {}
    for key, flag in (("on", True), ("off", False)):
        job = _batch(_profile(root / key, flag))
        path = root / f"{key}.gcode"
        job.write(path, workers=1)
        out[key], out[f"{key}_job"] = path, job
    return out


# ---------------------------------------------------------------- the writer


def test_firmware_labels_pair_every_comment_label(files) -> None:
    job = files["on_job"]
    names = [o[0] for o in job.gcode_settings.objects]
    assert names == ["fig5-r0", "fig5-r1", "fig5-r2"]
    assert job.gcode_settings.firmware_labels
    lines = files["on"].read_text().splitlines()
    assert "; label_objects = firmware" in lines[: lines.index("G92 E0")]
    # the count once, at the end of the start G-code, before the first layer
    assert [ln for ln in lines if ln.startswith("M486 T")] == ["M486 T3"]
    t = lines.index("M486 T3")
    assert lines[t - 1] == "G92 E0" and lines[t + 1] == ";LAYER:0"
    starts = stops = 0
    for i, line in enumerate(lines):
        if line.startswith("; printing object "):
            starts += 1
            assert lines[i - 1] == f"M486 S{names.index(line[18:])}", (i, line)
        elif line.startswith("; stop printing object "):
            stops += 1
            assert lines[i + 1] == "M486 S-1", (i, line)
    assert starts == stops > 2 * job.layers  # several objects a layer
    m486 = [ln for ln in lines if ln.startswith("M486")]
    assert len(m486) == 1 + starts + stops  # no other


def test_without_the_key_nothing_changes_but_the_labels(files) -> None:
    on, off = files["on"].read_text(), files["off"].read_text()
    assert "M486" not in off and "label_objects" not in off
    assert not files["off_job"].gcode_settings.firmware_labels
    plain = [
        ln
        for ln in on.splitlines()
        if not ln.startswith("M486") and ln != "; label_objects = firmware"
    ]
    assert plain == off.splitlines()  # moves, E, the estimate (header and ;TIME_ELAPSED:)
    g_on, g_off = read_gcode(files["on"]), read_gcode(files["off"])
    assert g_on.extruded == g_off.extruded and len(g_on.layers) == len(g_off.layers)
    assert files["on_job"].stats.time_s == files["off_job"].stats.time_s


def test_a_single_object_gets_no_m486(tmp_path: Path) -> None:
    profile = _profile(tmp_path / "p", True)
    (job,) = gcode_jobs(load_design("fig5"), SliceOptions(printer=str(profile), **THICK))
    assert not job.gcode_settings.firmware_labels
    assert not any("M486" in ln or "label_objects" in ln for ln in job.lines)


def test_a_streamed_batch_has_them_too(tmp_path: Path) -> None:
    lines = list(_batch(_profile(tmp_path / "p", True)).lines)  # print-now DESIGN's lines
    assert lines.count("M486 T3") == 1
    assert lines.count("M486 S-1") == sum(ln.startswith("; stop printing") for ln in lines)


def test_the_reader_and_the_host_check_take_m486(files) -> None:
    for line in ("M486 T3", "M486 S0", "M486 S-1", "M486 P1", "M486 U1", "M486 C"):
        assert parse_words(line)[0] == "M486"
    check = CommandChecker(Limits.from_printer(load_printer("generic-marlin"))).check
    for line in ("M486 T3", "M486 S0", "M486 S-1", "M486 P1", "M486 U1", "M486 C"):
        check(line)  # raises on a refused command


def test_a_bad_profile_value_is_exit_2(tmp_path: Path, capsys) -> None:
    path = _profile(tmp_path / "p", True)
    path.write_text(path.read_text().replace("cancel_objects = true", 'cancel_objects = "yes"'))
    code = main(["gcode", "fig5", "--printer", str(path), "-o", str(tmp_path / "x.gcode")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"fabpore: error: {path}: [printer] cancel_objects: ")
    assert "expected true or false" in err[0]
    assert not (tmp_path / "x.gcode").exists()


# ---------------------------------------------------------------- the emulator


def run(fw: Firmware, text: str, settle: float = 60.0) -> list[bytes]:
    """Send *text* (lines) at the firmware's time; the replies within *settle* s."""
    t = fw.now
    fw.receive(text.encode(), t)
    fw.run_until(t + settle)
    out = [line.rstrip(b"\n") for _, line in fw.out]
    fw.out.clear()
    return out


def test_the_option_is_off_by_default_and_m486_unknown() -> None:
    assert EmulatorOptions().cancel_objects is False
    assert from_url("marlinsim://?cancel_objects=1").cancel_objects is True
    opts = from_url("marlinsim://?cancel_objects=1&arcs=0")
    assert from_url("marlinsim://?" + to_query(opts)) == opts
    fw = booted()
    assert run(fw, "M486 S0\n") == [b'echo:Unknown command: "M486 S0"', b"ok"]
    assert fw.report()["unknown_commands"] == 1
    # and nothing is skipped: a Marlin without CANCEL_OBJECTS prints every object
    run(fw, "M486 T2\nM486 S1\nM486 C\nG1 X10 E1 F1200\n")
    assert fw.report()["position"][0] == 10.0 and fw.extruded == 1.0


def test_a_cancelled_objects_moves_hold_xyz_and_set_e_without_extruding() -> None:
    fw = booted(cancel_objects=True)
    out = run(fw, "M486 T2\nM486 S0\nG1 X10 Y10 Z0.2 E1 F1200\nM486 S1\nG1 X20 Y20 E2\n")
    assert out == [b"ok"] * 5
    assert fw.pos == [20.0, 20.0, 0.2, 2.0] and fw.extruded == 2.0
    end = fw.report()["motion_end"]
    t0 = fw.now
    fw.receive(b"M486 P1\nG1 X30 Y30 Z5 E3 F600\nG0 X40\nG1 E3.5\nM114\n", t0)
    fw.run_until(t0 + 60)
    out = [line for _, line in fw.out]
    fw.out.clear()
    assert out[-2].startswith(b"X:20.00 Y:20.00 Z:0.20 E:3.50")
    rep = fw.report()
    assert rep["skipping"] and rep["cancelled_objects"] == [1] and rep["active_object"] == 1
    assert fw.extruded == 2.0  # the E position moved, nothing was fed
    assert fw.feedrate == pytest.approx(10.0)  # F600 taken
    assert rep["motion_end"] == end  # no block queued: the moves take no time
    oks = [t for t, line in zip(range(len(out)), out, strict=True) if line == b"ok\n"]
    assert len(oks) == 5
    # absolute E stays consistent: back in object 0 the next move feeds from E 3.5
    run(fw, "M486 S0\nG1 X50 Y50 E4\n")
    assert not fw.skipping
    assert fw.pos == [50.0, 50.0, 0.2, 4.0] and fw.extruded == pytest.approx(2.5)


def test_skipped_moves_take_only_their_parsing_time() -> None:
    fw = booted(cancel_objects=True)
    run(fw, "M486 T1\nM486 S0 C\n", settle=1.0)
    for k in range(1, 41):
        t0 = fw.now
        fw.receive(f"G1 X{100 * (k % 2)} Y{k} E{k} F3000\n".encode(), t0)
        fw.run_until(t0 + 1.0)
        assert fw.out == [(pytest.approx(t0 + fw.cfg.cmd_time), b"ok\n")]
        fw.out.clear()
    assert fw.pos == [0.0, 0.0, 0.0, 40.0] and fw.extruded == 0.0
    assert fw.report()["motion_end"] == 0.0  # nothing was ever planned


def test_relative_e_and_relative_moves_while_skipping() -> None:
    fw = booted(cancel_objects=True)
    run(fw, "M83\nM486 T1 P0\nM486 S0\nG1 X10 E1.5\nG91\nG1 X5 E0.5\nG90\n")
    assert fw.pos == [0.0, 0.0, 0.0, 2.0] and fw.extruded == 0.0


def test_uncancel_stops_skipping_at_once_and_s_minus_1_never_skips() -> None:
    fw = booted(cancel_objects=True)
    run(fw, "M486 T3\nM486 S2\nM486 C\nG1 X10 E1 F1200\n")
    assert fw.skipping and fw.pos[0] == 0.0
    run(fw, "M486 U2\nG1 X10 E2\n")
    assert not fw.skipping and fw.pos[0] == 10.0 and fw.extruded == 1.0
    # a non-object (skirt, purge, travel between objects) is never skipped, nor an index
    # outside 0..31, whatever is cancelled
    run(fw, "M486 P0 P1 P2\nM486 S-1\nG1 X20 E3\nM486 S40\nG1 X30 E4\n")
    assert not fw.skipping and fw.pos[0] == 30.0 and fw.extruded == 3.0
    # cancelling another object than the active one does not skip until it starts
    run(fw, "M486 T2\nM486 S0\nM486 P1\nG1 X40 E5\n")
    assert fw.pos[0] == 40.0
    run(fw, "M486 S1\nG1 X50 E6\n")
    assert fw.skipping and fw.pos[0] == 40.0 and fw.pos[3] == 6.0
    assert fw.report()["cancelled_objects"] == [1]


def test_t_resets_and_letters_go_in_marlins_order() -> None:
    fw = booted(cancel_objects=True)
    run(fw, "M486 T2\nM486 P0\nM486 S0\n")
    assert fw.skipping
    run(fw, "M486 T2\n")  # nothing cancelled, no active object
    rep = fw.report()
    assert not rep["skipping"] and rep["cancelled_objects"] == [] and rep["active_object"] == -1
    assert fw.object_count == 2
    # T before S before C before P before U, wherever they stand in the line
    run(fw, "M486 U0 P0 C S0 T3\n")  # T3, S0, C (0), P0, U0: object 0 back, not skipped
    assert not fw.skipping and fw.object_count == 3 and fw.cancelled_objects == 0
    run(fw, "M486 C S1\n")  # S1 then C: object 1 cancelled, skipping at once
    assert fw.skipping and fw.report()["cancelled_objects"] == [1]
    run(fw, "M486 S31\n")  # the highest object: the count grows
    assert fw.object_count == 32 and not fw.skipping


def test_a_cancelled_objects_arcs_hold_xyz() -> None:
    fw = booted(cancel_objects=True)
    run(fw, "G1 X10 Y10 F3000\nM486 T1\nM486 S0 C\nG2 X20 Y10 I5 J0 E2\nG3 X10 Y10 R5 E3\n")
    assert fw.pos == [10.0, 10.0, 0.0, 3.0] and fw.extruded == 0.0
    run(fw, "M486 S-1\nG2 X20 Y10 I5 J0 E4\n")
    assert fw.pos == [20.0, 10.0, 0.0, 4.0] and fw.extruded == pytest.approx(1.0)


def test_a_quickstop_after_skipping_counts_only_what_ran() -> None:
    fw = booted(cancel_objects=True)
    fw.receive(b"M486 T2\nM486 S0\nG1 X100 E10 F600\nM486 S1 C\nG1 X0 E20\n", 0.0)
    fw.run_until(5.1)  # the 10 mm/s move half way (it starts 0.1 s late)
    fw.receive(b"M410\n", 5.1)
    fw.run_until(5.2)
    assert fw.pos[0] == pytest.approx(50.0, abs=1.0)
    assert fw.extruded == pytest.approx(fw.pos[0] / 10.0)


# ---------------------------------------------------------------- a print, end to end

_E = re.compile(r"\bE(-?[0-9.]+)")


def _object_e(path: Path, name: str | None = None) -> float:
    """The E fed (signed, absolute E) by the moves inside *name*'s labels (None: all)."""
    total, e, inside = 0.0, 0.0, name is None
    for line in path.read_text().splitlines():
        if line == f"; printing object {name}":
            inside = True
        elif line == f"; stop printing object {name}":
            inside = False
        elif line.startswith("G92"):
            e = 0.0 if " E" in line else e
        elif line.startswith(("G0 ", "G1 ")) and (m := _E.search(line)):
            if inside:
                total += float(m.group(1)) - e
            e = float(m.group(1))
    return total


def _print(path: Path, query: str) -> tuple[dict, float]:
    """*path* streamed by the host (its safety check on every line) to the emulator: the
    emulator's report and the printer time."""
    limits = Limits.from_printer(load_printer("generic-marlin"))
    job = open_gcode(path, check=CommandChecker(limits).check, limits=limits)
    port = serial.serial_for_url(f"marlinsim://?{query}", timeout=0.05)
    try:
        summary = stream(job, port=port)
        report = port.report()
    finally:
        port.close()
    return report, summary.seconds


def test_a_print_with_an_object_cancelled_skips_its_share(files, tmp_path: Path, capsys) -> None:
    full = files["on"]
    lines = full.read_text().splitlines()
    t = lines.index("M486 T3")
    cut = tmp_path / "cut.gcode"
    cut.write_text("\n".join([*lines[: t + 1], "M486 P1", *lines[t + 1 :]]) + "\n")
    # print-now FILE: every line checked first, then streamed; the print finishes
    log = tmp_path / "exec.log"
    port = f"marlinsim://?baud=0&cancel_objects=1&log={log}"
    code = main(["print-now", str(cut), "--json", "-q", "--port", port])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["warning_count"] == 0  # M486 understood: no unknown command
    executed = log.read_text().splitlines()
    assert "M486 P1" in executed and executed[-1] == lines[-1]
    # the emulator's extruded total: object 1's share less, exactly what its labels hold
    rep_full, s_full = _print(full, "baud=0&cancel_objects=1")
    rep_cut, s_cut = _print(cut, "baud=0&cancel_objects=1")
    assert rep_full["lines_executed"] == rep_cut["lines_executed"] - 1
    share = _object_e(full, "fig5-r1")
    file_e = read_gcode(full).extruded  # the extruding moves' (the closing retraction not)
    assert rep_full["e"] == pytest.approx(_object_e(full), abs=1e-3)
    assert rep_full["e"] - rep_cut["e"] == pytest.approx(share, abs=1e-3)
    # the labels hold every extruding move (no skirt nor brim here): the three shares make
    # the file's total; object 1's, one of three stochastic realizations, is a fair part
    shares = [_object_e(full, f"fig5-r{i}") for i in range(3)]
    assert sum(shares) == pytest.approx(file_e, abs=1e-3)
    assert 0.1 < share / file_e < 0.6
    assert rep_cut["cancelled_objects"] == [1] and not rep_cut["skipping"]
    assert rep_cut["position"] == rep_full["position"]  # the end G-code's park, either way
    assert s_cut < 0.85 * s_full  # its moves took no time
    # the same file on Marlin's default build: M486 unknown, nothing skipped
    rep_plain, _ = _print(cut, "baud=0")
    assert rep_plain["e"] == pytest.approx(rep_full["e"], abs=1e-6)
    assert rep_plain["unknown_commands"] == sum(ln.startswith("M486") for ln in lines) + 1


def test_the_layer_change_s_retraction_goes_with_the_object_that_primes(tmp_path: Path) -> None:
    # the Ender-3 retracts on the layer change, outside every object, and primes in the
    # layer's first: Marlin skips a cancelled object's moves, its prime with them, so the
    # retraction is put in that object's M486 scope too (the Z move outside it), and a
    # firmware cancel feeds exactly what the file does less that object's deposits
    text = (resources.profiles_root() / "printers" / "creality-ender3.toml").read_text()
    assert "# cancel_objects = false " in text
    profile = tmp_path / "creality-ender3.toml"
    profile.write_text(text.replace("# cancel_objects = false ", "cancel_objects = true  "))
    path = tmp_path / "e.gcode"
    args = ["gcode", "fig5", "--realizations", "0:3", "--printer", str(profile)]
    assert main([*args, "--material", "petg", "-o", str(path), "-q"]) == 0
    lines = path.read_text().splitlines()
    changes = 0
    for k, line in enumerate(lines):
        if line.startswith("G1 Z") and lines[k - 2].startswith("G1 E-"):
            first = lines[k - 3]
            assert first.startswith("M486 S") and first != "M486 S-1" and lines[k - 1] == "M486 S-1"
            assert lines[k + 1] == first  # the object's own scope goes on after the Z move
            changes += 1
    assert changes >= 20  # fig5's layers but the first
    t = lines.index("M486 T3")
    cut = [*lines[: t + 1], "M486 P1", *lines[t + 1 :]]
    limits = Limits.from_printer(load_printer(str(profile)))
    results = []
    for program in (lines, cut):
        port = serial.serial_for_url("marlinsim://?baud=0&cancel_objects=1", timeout=0.05)
        try:
            stream(Job(program, check=CommandChecker(limits).check, limits=limits), port=port)
            results.append(port.report()["e"])
        finally:
            port.close()
    # relative E: object 1's deposits are its E moves that move X or Y
    deposits, name, inside = 0.0, "fig5-r1", False
    for line in lines:
        if line == f"; printing object {name}":
            inside = True
        elif line.startswith(("; stop printing object", ";LAYER:")):
            inside = False
        elif (inside and line.startswith("G1 X")) or (inside and line.startswith("G1 Y")):
            m = _E.search(line)
            deposits += float(m.group(1)) if m and float(m.group(1)) > 0 else 0.0
    assert results[0] - results[1] == pytest.approx(deposits, abs=1e-3)
