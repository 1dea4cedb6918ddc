"""print-now --cancel-object: a batch's object left out as it streams (OctoPrint's Cancel Objects).

The moves of a cancelled object are not sent; the printer is put back where the file has it
before the next move that is (feed rate, absolute E, the axes that move does not give); line
numbers stay the file's. Checked on the emulator against an independent reading of the file.
"""

from __future__ import annotations

import json
import re

import pytest
import serial

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.cli import main
from fabpore.errors import DisconnectError
from fabpore.host import Job, Limits, stream
from fabpore.host.objects import comment_label, m486_label, name_forms
from fabpore.safety import CommandChecker

LIMITS = Limits((220.0, 220.0, 250.0), 275.0, 110.0)

#: Two layers, three objects, absolute E, PrusaSlicer-style moves that leave out axes.
PLATE = """G90
M82
G92 E0
;LAYER:0
G1 Z0.2 F600
; printing object A
G1 X10 Y10 F9000
G1 X20 Y10 E1 F1200
G1 X20 Y20 E2
; stop printing object A
; printing object B
G1 X50 Y50 E1.5 F9000
G1 E3 F2400
G1 X60 E4 F1500
G1 Y60 E5
; stop printing object B
; printing object C
G1 X100 Y100 F9000
G1 X110 E6 F1800
; stop printing object C
;LAYER:1
G1 Z0.4 F600
; printing object B
G1 Z0.6
G1 X55 Y55 F9000
G1 X65 E7 F1500
; stop printing object B
; printing object A
G0 X11
G1 X21 Y11 E8 F1200
""".splitlines()


def handed_out(lines: list[str], cancel=()) -> tuple[Job, list[tuple[int, str]]]:
    job = Job(lines, check=CommandChecker(LIMITS).check, limits=LIMITS, cancel=cancel)
    out = []
    while (c := job.next_command()) is not None:
        out.append((job.number, c))
    return job, out


def test_labels() -> None:
    assert comment_label(" printing object fig3a-r1") == (True, "fig3a-r1")
    assert comment_label(" stop printing object fig3a-r1") == (False, "fig3a-r1")
    assert comment_label("MESH:part.stl") == (True, "part.stl")
    assert comment_label("MESH:NONMESH") == (False, None)
    assert comment_label(" printing objects") is None
    assert comment_label("TYPE:outer") is None
    assert m486_label("M486 S2") == (True, "2")
    assert m486_label("M486 S-1") == (False, None)
    assert m486_label("M486 T3") is None
    assert m486_label("M104 S200") is None
    assert name_forms("cube.stl id:0 copy 1") == ("cube.stl id:0 copy 1", "cube.stl")
    assert name_forms("fig3a-r1") == ("fig3a-r1",)


def test_nothing_cancelled_sends_the_file_as_it_is() -> None:
    job, out = handed_out(PLATE)
    commands = [c for c in (line.partition(";")[0].strip() for line in PLATE) if c]
    assert [c for _, c in out] == commands
    assert [n for n, _ in out] == list(range(1, len(commands) + 1))
    assert list(job.objects) == ["A", "B", "C"]
    assert job.skipped == 0


def test_a_cancelled_object_is_left_out_and_the_printer_put_back_in_step() -> None:
    job, out = handed_out(PLATE, cancel=["B"])
    full_job, _ = handed_out(PLATE)
    sent = [c for _, c in out]
    # none of B's moves; the commands around it untouched
    for c in ("G1 X50 Y50 E1.5 F9000", "G1 E3 F2400", "G1 X60 E4 F1500", "G1 Y60 E5"):
        assert c not in sent
    assert "G1 X65 E7 F1500" not in sent and "G1 Z0.6" not in sent
    # after B: E is where the file has it, before C's first move (which sets its own F)
    i = sent.index("G1 X100 Y100 F9000")
    assert sent[i - 1] == "G92 E5"
    # layer 1: A's "G0 X11" leaves out Y and Z; both come from where B left them in the file
    j = sent.index("G0 X11")
    assert sent[j - 3 : j] == ["G1 F1500", "G92 E7", "G0 Y55 Z0.6"]
    # numbering: the file's lines, whatever was skipped; the inserted ones count as nothing
    assert job.number == full_job.number
    assert job.skipped == 7
    numbers = dict(out)
    assert numbers[full_job.number] == "G1 X21 Y11 E8 F1200"
    # the printer ends where the file does
    assert job.state.logical == full_job.state.logical
    assert job.state.e == full_job.state.e
    assert job.state.f == full_job.state.f


def test_relative_e_needs_no_g92_and_relative_moves_are_resynchronised() -> None:
    lines = [
        "G90",
        "M83",
        "; printing object A",
        "G1 X10 Y10 F3000",
        "G1 X20 E1",
        "; stop printing object A",
        "G91",
        "G1 X5 E0.5",
        "G90",
    ]
    job, out = handed_out(lines, cancel=["A"])
    sent = [c for _, c in out]
    assert not any(c.startswith("G92") for c in sent)
    # relative mode: the head first goes the file's way (relative words), then the move
    k = sent.index("G1 X5 E0.5")
    assert sent[k - 2 : k] == ["G1 F3000", "G0 X20 Y10"]
    full_job, _ = handed_out(lines)
    assert job.state.logical == full_job.state.logical
    assert job.state.filament == pytest.approx(full_job.state.filament - 1.0)


def test_prusaslicer_names_and_m486_indices() -> None:
    lines = [
        "M83",
        "; printing object cube.stl id:0 copy 0",
        "G1 X10 Y10 E1 F3000",
        "; stop printing object cube.stl id:0 copy 0",
        "M486 S1",
        "G1 X30 Y30 E1",
        "M486 S-1",
        "G1 X40 Y40 E1",
    ]
    job, out = handed_out(lines, cancel=["cube.stl", "1"])
    sent = [c for _, c in out]
    assert sent == ["M83", "M486 S1", "M486 S-1", "G1 F3000", "G1 X40 Y40 E1"]
    assert list(job.objects) == ["cube.stl id:0 copy 0", "1"]


def _object_extrusion(lines: list[str], name: str) -> tuple[float, float]:
    """(every extrusion, that object's) in mm of filament, absolute E, by its own reading."""
    e = 0.0
    total = mine = 0.0
    inside = False
    for raw in lines:
        text = raw.strip()
        if text.startswith("; printing object "):
            inside = text[18:].strip() == name
        elif text.startswith("; stop printing object ") or text.startswith(";LAYER:"):
            inside = False
        command = text.partition(";")[0].strip()
        if command.startswith("G92"):
            m = re.search(r"E(-?[\d.]+)", command)
            if m:
                e = float(m.group(1))
            continue
        if not command.startswith(("G1 ", "G0 ")):
            continue
        m = re.search(r"E(-?[\d.]+)", command)
        if m:
            de = float(m.group(1)) - e
            e = float(m.group(1))
            total += de
            if inside:
                mine += de
    return total, mine


@pytest.fixture(scope="module")
def batch(tmp_path_factory) -> tuple[str, list[str]]:
    path = tmp_path_factory.mktemp("batch") / "b.gcode"
    rc = main(
        [
            "gcode",
            "fig5",
            "--realizations",
            "0:3",
            "--layer-height",
            "0.3",
            "-o",
            str(path),
            "-q",
        ]
    )
    assert rc == 0
    return str(path), path.read_text().splitlines()


def test_a_realization_cancelled_on_the_emulator(batch) -> None:
    _, lines = batch
    total, mine = _object_extrusion(lines, "fig5-r1")
    assert 0.2 * total < mine < 0.5 * total  # one of three realizations
    port = serial.serial_for_url("marlinsim://", timeout=0.05)
    try:
        job = Job(lines, check=CommandChecker(LIMITS).check, limits=LIMITS, cancel=["fig5-r1"])
        acked: list[int] = []
        stream(job, port=port, progress=lambda protocol, now: acked.append(protocol.stats.acked))
        report = port.report()
        executed = [c for n, c in port.executed if n is not None and n >= 1]
    finally:
        port.close()
    # the printer extruded all but that realization, and ended where the file does
    assert report["e"] == pytest.approx(total - mine, abs=1e-3)
    full, _ = handed_out(lines)
    assert report["position"] == pytest.approx(list(full.state.physical), abs=1e-4)
    # no extruding move of the ones sent lies in the cancelled realization's footprint
    box = _footprint(lines, "fig5-r1")
    for c in executed:
        m = re.match(r"G1 X([\d.]+) Y([\d.]+) E", c)
        if m:
            x, y = float(m.group(1)), float(m.group(2))
            assert not (box[0] <= x <= box[2] and box[1] <= y <= box[3]), c
    # every line of the file counted: the last one acknowledged is the file's last
    assert acked[-1] == full.number
    assert job.skipped > 0


def _footprint(lines: list[str], name: str) -> tuple[float, float, float, float]:
    xs, ys = [], []
    inside = False
    for raw in lines:
        text = raw.strip()
        if text.startswith("; printing object "):
            inside = text[18:].strip() == name
        elif text.startswith("; stop printing object "):
            inside = False
        elif inside:
            m = re.match(r"G1 X([\d.]+) Y([\d.]+) E", text)
            if m:
                xs.append(float(m.group(1)))
                ys.append(float(m.group(2)))
    return min(xs), min(ys), max(xs), max(ys)


def test_print_now_cli_cancels_and_reports(batch, capsys) -> None:
    path, _ = batch
    rc = main(["print-now", path, "--cancel-object", "fig5-r2", "--json", "-q"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cancelled_objects"] == ["fig5-r2"]
    assert doc["skipped_lines"] > 0


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("fig5-r7", "has no object of that name (its objects: fig5-r"),
    ],
)
def test_unknown_object_is_refused_before_the_port_opens(batch, capsys, name, text) -> None:
    path, _ = batch
    rc = main(["print-now", path, "--cancel-object", name, "--port", "/dev/nonexistent-port"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"fabpore: error: --cancel-object {name}: ")
    assert text in err[0]


def test_a_file_without_labels_is_refused(tmp_path, capsys) -> None:
    path = tmp_path / "plain.gcode"
    path.write_text("G90\nG1 X10 Y10 F3000\n")
    rc = main(["print-now", str(path), "--cancel-object", "A"])
    assert rc == 2
    assert "labels no objects" in capsys.readouterr().err


def test_a_design_batch_cancels_by_name(capsys) -> None:
    rc = main(
        [
            "print-now",
            "fig5",
            "--realizations",
            "0:2",
            "--layer-height",
            "0.3",
            "--cancel-object",
            "fig5-r0",
            "--json",
            "-q",
        ]
    )
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["skipped_lines"] > 0
    rc = main(["print-now", "fig5", "--cancel-object", "fig5-r0", "--port", "/dev/nonexistent"])
    assert rc == 2
    assert "labels no objects" in capsys.readouterr().err


def test_resume_after_a_disconnect_counts_the_file_s_lines(batch) -> None:
    # the line to resume from is the file's (the cancelled moves counted), and resuming from
    # it with the same object cancelled sends exactly what the uninterrupted stream had left
    _, lines = batch
    cancel = ["fig5-r0"]
    port = serial.serial_for_url("marlinsim://?fault=disconnect@3000", timeout=0.05)
    with pytest.raises(DisconnectError) as e:
        stream(Job(lines, limits=LIMITS, cancel=cancel), port=port)
    resume = int(re.search(r"--resume-from-line (\d+)", str(e.value)).group(1))
    _, pairs = handed_out(lines, cancel=cancel)
    first = next(i for i, (n, _) in enumerate(pairs) if n == resume - 1)
    expected = [c for _, c in pairs[first + 1 :]]
    port2 = serial.serial_for_url("marlinsim://", timeout=0.05)
    try:
        stream(Job(lines, limits=LIMITS, cancel=cancel), port=port2, resume_from=resume)
        tail = [c for n, c in port2.executed if n is not None and n >= resume]
    finally:
        port2.close()
    assert resume > 3000  # later in the file than on the wire: moves were skipped before
    assert tail == expected
