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
from fabpore.labels import comment_label, m486_label, name_forms
from fabpore.machine import MachineState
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


def _file_reading(
    lines: list[str],
) -> tuple[list[tuple[str, str | None, float, bool]], MachineState]:
    """The file's own reading, independent of the host's: each command, the object it is in,
    the filament it feeds (mm) and whether that is a deposit (fed while X or Y moves); and
    the state at the end."""
    state, out, active = MachineState(), [], None
    for raw in lines:
        text, _, comment = raw.partition(";")
        if raw.startswith((";LAYER:", ";TIME_ELAPSED:")):
            active = None
        elif raw.startswith(";") and (label := comment_label(comment)) is not None:
            active = label[1] if label[0] else None
        if text.strip():
            before, x, y = state.filament, state.x, state.y
            state.apply(text.strip())
            fed = state.filament - before
            out.append((text.strip(), active, fed, fed > 0 and (state.x, state.y) != (x, y)))
    return out, state


def _levels(reading, cancel=()) -> tuple[list[float], float]:
    """What the printer must have fed before each deposit it makes (mm), and in all at the
    end: the file's filament, less the cancelled objects' deposits; their retractions and
    primes made up before the next deposit sent (and still owed at the end)."""
    fed_file = gone = owed = 0.0
    before = []
    for _, obj, fed, deposit in reading:
        if obj in cancel and fed:
            if deposit:
                gone += fed
            else:
                owed += fed
        elif deposit:
            owed = 0.0
            before.append(fed_file - gone)
        fed_file += fed
    return before, fed_file - gone - owed


def _printed_levels(commands: list[str]) -> tuple[list[float], float]:
    """The same of the commands a printer ran (:func:`_levels` with nothing cancelled)."""
    reading = []
    state = MachineState()
    for c in commands:
        before, x, y = state.filament, state.x, state.y
        state.apply(c)
        fed = state.filament - before
        reading.append((c, None, fed, fed > 0 and (state.x, state.y) != (x, y)))
    return _levels(reading)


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
    # after B: E's coordinate where the file has it before C's travel (it sets its own F);
    # before C's first deposit, the filament B's wipe and prime would have left in the nozzle
    # (-0.5 + 1.5 mm, its deposits left out) fed at the prime's speed
    i = sent.index("G1 X100 Y100 F9000")
    assert sent[i - 1] == "G92 E5"
    k = sent.index("G1 X110 E6 F1800")
    assert sent[i + 1 : k] == ["G92 E4", "G1 E5 F2400"]
    # layer 1: A's "G0 X11" leaves out Y and Z: both from where B left them in the file,
    # then the file's feed rate for it
    j = sent.index("G0 X11")
    assert sent[j - 3 : j] == ["G92 E7", "G0 Y55 Z0.6", "G1 F1500"]
    # numbering: the file's lines, whatever was skipped; the inserted ones count as nothing
    assert job.number == full_job.number
    assert job.skipped == 7
    numbers = dict(out)
    assert numbers[full_job.number] == "G1 X21 Y11 E8 F1200"
    # the printer ends where the file does
    assert job.state.logical == full_job.state.logical
    assert job.state.e == full_job.state.e
    assert job.state.f == full_job.state.f


def test_relative_e_and_relative_moves_are_resynchronised() -> None:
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
    # relative mode: E's coordinate as the file's (for a later M82), the head the file's way
    # (relative words), the feed rate, then the move
    k = sent.index("G1 X5 E0.5")
    assert sent[k - 3 : k] == ["G92 E1", "G0 X20 Y10", "G1 F3000"]
    full_job, _ = handed_out(lines)
    assert job.state.logical == full_job.state.logical
    assert job.state.filament == pytest.approx(full_job.state.filament - 1.0)
    assert job.state.e == full_job.state.e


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
    # the first move sent extrudes: it starts where the file's does (X30 Y30)
    assert sent == [
        "M83", "M486 S1", "M486 S-1", "G92 E2", "G0 X30 Y30", "G1 F3000", "G1 X40 Y40 E1"
    ]  # fmt: skip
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


def _plate_program(rnd) -> tuple[list[str], list[str]]:
    """A random plate: objects side by side, moves that give only some axes, absolute or
    relative E, retractions, Cura-style layer changes inside the first object, G91 runs."""
    relative_e = rnd.random() < 0.5
    names = [f"O{i}" for i in range(rnd.randint(2, 4))]
    lines = ["G90", "M83" if relative_e else "M82", "G92 E0", "G1 Z0.3 F600"]
    e = 0.0

    def extrude(de: float) -> str:
        nonlocal e
        e += de
        return f"E{de:.5f}" if relative_e else f"E{e:.5f}"

    for k in range(rnd.randint(1, 3)):
        z = 0.3 + 0.2 * k
        lines.append(f";LAYER:{k}")
        cura = rnd.random() < 0.3
        if not cura:
            lines.append(f"G1 Z{z:.2f} F600")
        order = rnd.sample(range(len(names)), len(names))
        for j, i in enumerate(order):
            x0 = 10 + 50 * i
            lines.append(f";MESH:{names[i]}" if cura else f"; printing object {names[i]}")
            zword = f" Z{z:.2f}" if cura and j == 0 else ""
            lines.append(
                f"G0 X{x0 + rnd.uniform(0, 30):.3f} Y{rnd.uniform(10, 60):.3f}{zword} F9000"
            )
            if rnd.random() < 0.5:
                lines.append(f"G1 {extrude(0.8)} F2400")  # unretract
            for _ in range(rnd.randint(1, 6)):
                r = rnd.random()
                x, y = x0 + rnd.uniform(0, 30), rnd.uniform(10, 60)
                f = f" F{rnd.choice([1200, 1500, 1800])}" if rnd.random() < 0.4 else ""
                if r < 0.5:
                    lines.append(f"G1 X{x:.3f} Y{y:.3f} {extrude(rnd.uniform(0.01, 0.5))}{f}")
                elif r < 0.7:
                    lines.append(f"G1 X{x:.3f} {extrude(rnd.uniform(0.01, 0.5))}{f}")
                elif r < 0.85:
                    lines.append(f"G1 Y{y:.3f} {extrude(rnd.uniform(0.01, 0.5))}{f}")
                else:  # a short relative run
                    de = rnd.uniform(0.01, 0.2)
                    lines += [
                        "G91",
                        f"G1 X{rnd.uniform(-2, 2):.3f} Y{rnd.uniform(-2, 2):.3f} E{de:.5f}",
                    ]
                    lines += ["G90", "M83" if relative_e else "M82"]
                    e += de
            if rnd.random() < 0.5:
                lines.append(f"G1 {extrude(-0.8)} F3600")  # retract
            r = rnd.random()
            if cura:
                lines.append(";MESH:NONMESH" if r < 0.7 else ";TYPE:SKIN")
            elif r < 0.8:
                lines.append(f"; stop printing object {names[i]}")
            if not relative_e and rnd.random() < 0.15:
                lines.append("G92 E0")
                e = 0.0
        lines.append(f";TIME_ELAPSED:{10 * (k + 1)}")
    lines += ["G1 Z10 F600", "G0 X5 Y5 F9000"] if rnd.random() < 0.5 else ["G28 X Y"]
    cancel = rnd.sample(names, rnd.randint(1, len(names)))
    return lines, cancel


def _extrusions(commands: list[str], objects: list[str | None] | None = None):
    """Each extruding XY move of *commands* replayed: (x0, y0, z, x1, y1, de) rounded; and, with
    *objects* (the object each command is in), the object of each."""
    from fabpore.machine import MachineState

    st = MachineState()
    out = []
    for k, c in enumerate(commands):
        x0, y0, e0 = st.x, st.y, st.e
        fil = st.filament
        st.apply(c)
        de = st.filament - fil
        if de > 1e-9 and (st.x, st.y) != (x0, y0):
            seg = (round(x0, 4), round(y0, 4), round(st.z, 4), round(st.x, 4), round(st.y, 4))
            out.append((*seg, round(de, 5), None if objects is None else objects[k]))
        del e0
    return out, st


@pytest.mark.parametrize("seed", range(60))
def test_random_plates_print_what_is_not_cancelled_and_nothing_else(seed) -> None:
    import random
    from collections import Counter

    lines, cancel = _plate_program(random.Random(seed))
    # the file's own reading: every command with the object it is in
    reading, _ = _file_reading(lines)
    commands, objects = [c for c, _, _, _ in reading], [o for _, o, _, _ in reading]
    wanted, end = _extrusions(commands, objects)
    job, out = handed_out(lines, cancel=cancel)
    sent, at = _extrusions([c for _, c in out])
    keep = Counter(s[:-1] for s in wanted if s[-1] not in cancel)
    assert Counter(s[:-1] for s in sent) == keep
    # and the filament where the file has it at every deposit (retractions made up)
    before, _ = _levels(reading, cancel)
    assert _printed_levels([c for _, c in out])[0] == pytest.approx(before, abs=1e-6)
    assert at.physical == pytest.approx(end.physical)
    assert job.number == len(commands)


def test_cura_s_last_mesh_does_not_swallow_the_end_gcode() -> None:
    # CuraEngine labels a layer's meshes with ;MESH: and may end the file in the last one:
    # its end G-code (lift, park) is no object's, and the G28 starts from the file's place
    lines = [
        "G90", "M82", "G92 E0", ";LAYER:0", ";MESH:a.stl", "G0 F9000 X10 Y10 Z0.3",
        "G1 F1200 X20 Y10 E1", ";MESH:b.stl", "G0 F9000 X60 Y60", "G1 F1200 X70 Y60 E2",
        ";TIME_ELAPSED:12.5", "G91", "G1 E-2 F2700", "G1 Z10", "G90", "G28 X0 Y0", "M84",
    ]  # fmt: skip
    _, out = handed_out(lines, cancel=["b.stl"])
    sent = [c for _, c in out]
    assert "G1 X70 Y60 E2" not in sent and "G1 F1200 X70 Y60 E2" not in sent
    # the end G-code whole; E put back before the homing, which needs no travel first
    assert sent[-7:] == ["G91", "G92 E2", "G1 E-2 F2700", "G1 Z10", "G90", "G28 X0 Y0", "M84"]


@pytest.mark.parametrize("seed", range(8))
def test_random_plates_on_the_emulator(seed) -> None:
    # the firmware model, not the host's own reading, extrudes exactly what is not cancelled
    # (retractions and all) and ends where the file does
    import random

    lines, cancel = _plate_program(random.Random(seed))
    _assert_printed_as_the_file(lines, cancel, LIMITS, 1e-4)


def _assert_printed_as_the_file(lines: list[str], cancel: list[str], limits, tol: float) -> None:
    """*lines* printed on the emulator with *cancel* cancelled: the firmware fed what the
    file does but the cancelled deposits, had the filament where the file has it at every
    deposit it made, and ended where the file does."""
    reading, state = _file_reading(lines)
    before, total = _levels(reading, cancel)
    port = serial.serial_for_url("marlinsim://", timeout=0.05)
    try:
        job = Job(lines, check=CommandChecker(limits).check, limits=limits, cancel=cancel)
        stream(job, port=port)
        report = port.report()
        executed = [c for n, c in port.executed if n is not None and n >= 1]
    finally:
        port.close()
    assert report["e"] == pytest.approx(total, abs=tol)
    assert _printed_levels(executed)[0] == pytest.approx(before, abs=tol)
    assert report["position"] == pytest.approx(list(state.physical), abs=tol)


def test_the_console_cancels_lists_and_refuses() -> None:
    import io

    from fabpore.host.console import Console

    job = Job(PLATE)
    console = Console(job, ["A", "B", "C"], stream=io.StringIO(), tty=False)
    assert console.handle("   ") is None
    assert console.handle("objects") == "objects: A, B, C"
    assert console.handle("cancel D").startswith("no object D; objects: A, B, C")
    assert console.handle("cancel").startswith("cancel what?")
    assert console.handle("frobnicate") == "unknown command 'frobnicate'; " + console.handle("help")
    assert console.handle("c B").startswith("cancelling B")
    while job.next_command() is not None:
        pass
    assert job.cancel == {"B"} and job.skipped == 7
    assert console.handle("cancel B") == "B is cancelled already"
    assert console.handle("ls") == "objects: A, B (cancelled), C"
    console.say("hello")
    assert console.stream.getvalue() == "print-now: hello\n"


def test_an_object_cancelled_in_mid_print(batch) -> None:
    # the cancel takes effect at the next line handed out: the printer extrudes everything
    # of the file but that object's moves after that line, and ends where the file does
    _, lines = batch
    port = serial.serial_for_url("marlinsim://", timeout=0.05)
    job = Job(lines, check=CommandChecker(LIMITS).check, limits=LIMITS)
    at: list[int] = []

    def hook(protocol, now) -> None:
        if not at and protocol.stats.acked > 4000:
            at.append(job.number)
            job.request_cancel("fig5-r2")

    try:
        stream(job, port=port, progress=hook)
        report = port.report()
    finally:
        port.close()
    assert at and job.skipped > 0
    # the file's own reading: the E of every command but fig5-r2's moves after line at[0]
    reading, state = _file_reading(lines)
    expected = sum(
        fed for n, (_, obj, fed, _) in enumerate(reading, 1) if not (obj == "fig5-r2" and n > at[0])
    )
    assert report["e"] == pytest.approx(expected, abs=1e-3)
    assert report["position"] == pytest.approx(list(state.physical), abs=1e-4)


def test_print_now_reads_cancel_from_its_terminal(batch) -> None:
    import os
    import pty
    import subprocess
    import sys

    path, _ = batch
    master, slave = pty.openpty()
    try:
        os.write(master, b"cancel fig5-r1\n")  # typed before the print starts: read at once
        proc = subprocess.run(
            [sys.executable, "-m", "fabpore", "print-now", path, "--json", "-q"],
            stdin=slave,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        os.close(slave)
        os.close(master)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["cancelled_objects"] == ["fig5-r1"] and doc["skipped_lines"] > 0
    assert "print-now: cancelling fig5-r1" in proc.stderr


@pytest.mark.parametrize("printer", ["creality-ender3", "prusa-mk3s"])
def test_the_layer_change_s_retraction_is_made_up(tmp_path, printer) -> None:
    # these profiles retract on the layer change, outside every object, and prime in the
    # layer's first object: with that object cancelled the printer would fall a retraction
    # behind each layer (74 mm of filament drawn back over fig5's 25 layers on the Ender-3)
    from fabpore.profiles import load_printer

    path = tmp_path / "b.gcode"
    args = ["gcode", "fig5", "--realizations", "0:3", "--printer", printer, "-o", str(path)]
    assert main([*args, "--material", "petg", "-q"]) == 0
    lines = path.read_text().splitlines()
    limits = Limits.from_printer(load_printer(printer))
    for cancel in (["fig5-r1", "fig5-r2"], ["fig5-r0"]):
        _assert_printed_as_the_file(lines, cancel, limits, 1e-3)
