"""The user's pause at print-now's console (``pause``, ``resume``): OctoPrint's Pause button
with a park script.

Once the lines already sent have printed, the head retracts, lifts and parks (Marlin's nozzle
park) and nothing more is sent; ``resume`` brings it back, primes and goes on: every line of
the file is sent once, in order, and the printer ends where it would have without the pause.
"""

from __future__ import annotations

import io
import re

import pytest
import serial

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.host import Job, stream
from fabpore.host.console import Console
from fabpore.host.job import Limits, park_commands
from fabpore.host.progress import status_line
from fabpore.machine import MachineState
from fabpore.profiles import load_printer
from fabpore.safety import CommandChecker

LIMITS = Limits.from_printer(load_printer("generic-marlin"))  # 220 × 220 × 250


def _state(*commands: str) -> MachineState:
    st = MachineState()
    for c in commands:
        st.apply(c)
    return st


def _same(a: MachineState, b: MachineState) -> None:
    assert (a.x, a.y, a.z, a.e, a.f) == pytest.approx((b.x, b.y, b.z, b.e, b.f), abs=1e-9)
    assert (a.absolute, a.e_relative, a.offset) == (b.absolute, b.e_relative, b.offset)
    assert a.filament == pytest.approx(b.filament, abs=1e-9)


@pytest.mark.parametrize(
    "setup",
    [
        ("M104 S210", "G28", "M82", "G1 Z0.3 F600", "G1 X50 Y60 E12.34567 F1800"),  # abs. E
        ("M104 S210", "G28", "M83", "G1 Z4.2 F600", "G1 X80 Y90 E0.4 F2400"),  # relative E
        ("M104 S210", "G28", "G1 X30 Y40 Z2 F3000", "G91", "G1 X5 Y5 E0.2 F1200"),  # G91
        ("M104 S210", "G28", "G1 X100 Y100 Z1 F3000", "G92 X0 Y0", "M83", "G1 X5 E0.1 F900"),
        ("M104 S210", "G28", "M83", "G1 Z249 F600", "G1 X10 E0.1 F900"),  # near the top
    ],
)
def test_park_and_back_leave_the_state_as_it_was(setup) -> None:
    st = _state(*setup)
    park, back = park_commands(st, LIMITS)
    after = st.copy()
    for c in park:
        after.apply(c)
    # parked: retracted 2 mm, at Marlin's park point (physical), lifted within the volume
    x, y, z = after.physical
    assert (x, y) == pytest.approx((10.0, 210.0))
    z0 = st.physical[2]
    assert z == pytest.approx(min(max(z0 + 2.0, 20.0), 250.0))
    assert after.filament == pytest.approx(st.filament - 2.0)
    for c in back:
        after.apply(c)
    _same(after, st)
    # every command within the printer's envelope, as print-now's check takes them
    checker = CommandChecker(LIMITS)
    for c in (*setup, *park, *back):
        checker.check(c)


def test_without_a_printer_it_only_retracts_and_lifts() -> None:
    st = _state("M104 S200", "M83", "G1 X5 Y5 Z1 F600")
    park, back = park_commands(st, None)
    assert park == ["G1 E-2 F1500", "G1 Z3 F300"]
    assert back == ["G1 Z1 F300", "G1 E2 F1500", "G1 F600"]


def test_a_cold_hotend_is_not_retracted() -> None:
    # Marlin refuses an extrusion below EXTRUDE_MINTEMP (170 °C): the park only moves
    st = _state("M104 S150", "G28", "M83", "G1 X5 Y5 Z1 F600")
    park, back = park_commands(st, LIMITS)
    assert park == ["G1 Z20 F300", "G0 X10 Y210 F6000"]
    assert back == ["G0 X5 Y5 F6000", "G1 Z1 F300", "G1 F600"]


PROGRAM = (
    ["M104 S200", "G28", "G90", "M82", "G92 E0", "G1 Z0.3 F600"]
    + [f"G1 X{50 + i % 2 * 40} Y{50 + i} E{i * 0.5:.5f} F1800" for i in range(1, 60)]
    + ["M400"]
)


def test_the_job_parks_holds_and_goes_on_where_it_was() -> None:
    job = Job(PROGRAM, check=CommandChecker(LIMITS).check, limits=LIMITS)
    out = [job.next_command() for _ in range(20)]
    assert out == PROGRAM[:20] and job.number == 20
    job.request_pause()
    assert job.pause_wanted and not job.holding
    park, back = park_commands(job.state, LIMITS)
    out += [job.next_command() for _ in range(len(park))]
    assert out[20:] == park and job.holding and job.number == 20  # not the file's lines
    assert job.next_command() is None and job.holding  # held
    job.request_resume()
    assert not job.holding
    rest = []
    while (c := job.next_command()) is not None:
        rest.append(c)
    assert rest == back + PROGRAM[20:] and job.number == len(PROGRAM) and job.pauses == 1


def test_a_resume_before_the_park_cancels_the_pause() -> None:
    job = Job(PROGRAM, limits=LIMITS)
    for _ in range(10):
        job.next_command()
    job.request_pause()
    job.request_resume()
    rest = []
    while (c := job.next_command()) is not None:
        rest.append(c)
    assert rest == PROGRAM[10:] and not job.pausing


def _run(pause_after: int | None) -> tuple[dict, list[str], dict]:
    job = Job(PROGRAM, check=CommandChecker(LIMITS).check, limits=LIMITS)
    port = serial.serial_for_url("marlinsim://?baud=0", timeout=0.05)
    seen: dict = {}

    def hook(protocol, now) -> None:
        if pause_after is not None and protocol.stats.acked >= pause_after and not seen:
            job.request_pause()
            seen["asked"] = now
        if job.holding and "held" not in seen:
            seen["held"], seen["line"] = now, status_line(protocol, now)
        if "held" in seen and "resumed" not in seen and now - seen["held"] > 30.0:
            # the moves queued before the park (~20 s of them) and the park (~6 s) are done
            seen["parked"] = port.report()
            job.request_resume()
            seen["resumed"] = now

    try:
        summary = stream(job, port=port, progress=hook)
        report = port.report()
        executed = [c for n, c in port.executed if n is not None]
    finally:
        port.close()
    seen["summary"] = summary
    return report, executed, seen


def test_on_the_printer_the_head_parks_and_the_print_ends_as_without() -> None:
    plain, plain_executed, seen_plain = _run(None)
    report, executed, seen = _run(30)
    parked = seen["parked"]
    assert parked["position"] == [10.0, 210.0, 20.0]  # Marlin's park point, 20 mm up
    assert parked["motion_end"] <= parked["seconds"]  # and there: every move has run
    assert "paused by you, parked: type 'resume'" in seen["line"]
    # every line of the file once, in order; the park and its undoing put in between
    of_file = set(PROGRAM)
    assert [c for c in executed if c in of_file] == PROGRAM
    assert [c for c in plain_executed if c in of_file] == PROGRAM
    inserted = [c for c in executed if c not in of_file and not c.startswith("M110")]
    assert inserted == [
        "G1 E12.5 F1500",  # 2 mm back from E 14.5 (absolute E)
        "G1 Z20 F300",
        "G0 X10 Y210 F6000",
        "G0 X90 Y79 F6000",  # back where the last line sent before the park ended
        "G1 Z0.3 F300",
        "G1 E14.5 F1500",
        "G1 F1800",  # the file's feed rate
    ]
    assert report["position"] == plain["position"]
    assert report["e_position"] == pytest.approx(plain["e_position"], abs=1e-9)
    assert report["e"] == pytest.approx(plain["e"], abs=1e-9)  # retracted, primed back
    summary = seen["summary"]
    assert summary.host_pauses == 1 and summary.lines == len(PROGRAM) + len(inserted)
    assert summary.filament_mm == pytest.approx(seen_plain["summary"].filament_mm, abs=1e-9)
    # the queued moves printed first (about 20 s of them), then it waited parked
    assert summary.seconds > 5.0 + seen_plain["summary"].seconds


def test_the_console_pauses_and_resumes() -> None:
    job = Job(PROGRAM, limits=LIMITS)
    console = Console(job, [], stream=io.StringIO(), tty=False)
    assert console.handle("pause") == "the print has not started"
    console.protocol = object()  # the print runs
    assert console.handle("pause").startswith("the printer has not homed yet")
    job.next_command(), job.next_command()  # M104, G28
    assert console.handle("pause").startswith("pausing: once the lines already sent")
    assert console.handle("pause") == "paused already: 'resume' goes on"
    assert console.handle("resume").startswith("resuming")
    assert "pause, resume" in console.handle("help")


PLATE = [
    "M104 S200", "G28", "G90", "M82", "G92 E0", "G1 Z0.3 F600",
    "; printing object A", "G1 X10 Y10 F3000", "G1 X20 Y10 E1 F1200", "; stop printing object A",
    "; printing object B", "G0 X100 Y100 F3000", "G1 X110 Y100 E2 F1200", "M106 S255",
    "G1 E1.5 F2400", "; stop printing object B",  # B retracts: held, its level counts
    "; printing object A", "G0 X30 Y30 F3000", "G1 E2 F2400", "G1 X40 Y30 E3 F1200",
    "; stop printing object A",
    "M400",
]  # fmt: skip


def _hand_all(job: Job, pause_at: str | None) -> list[str]:
    out: list[str] = []
    while True:
        c = job.next_command()
        if c is None and job.holding:
            job.request_resume()
            continue
        if c is None:
            return out
        out.append(c)
        if c == pause_at:
            job.request_pause()


def test_a_pause_among_cancelled_objects_changes_nothing_of_the_rest() -> None:
    # paused while object B, cancelled, is being held back: the park and its undoing are the
    # printer's alone; the file's state the resynchronisation follows is not moved by them
    plain = Job(PLATE, limits=LIMITS, cancel={"B"})
    paused = Job(PLATE, limits=LIMITS, cancel={"B"})
    a, b = _hand_all(plain, None), _hand_all(paused, "M106 S255")
    park = b[b.index("M106 S255") + 1 : b.index("M106 S255") + 8]
    assert park[:3] == ["G1 E-1 F1500", "G1 Z20 F300", "G0 X10 Y210 F6000"]  # from E 1
    assert [c for c in b if c not in park] == a
    assert "G1 X110 Y100 E2 F1200" not in a  # B's moves were held back
    _same(paused.state, plain.state)
    assert paused.number == plain.number == len([ln for ln in PLATE if not ln.startswith(";")])


def test_the_printer_s_own_park_point() -> None:
    limits = Limits.from_printer(load_printer("prusa-mk3s"))  # [printer] park = [50, 190]
    st = _state("M104 S215", "G28", "M83", "G1 X100 Y100 Z1 F3000")
    park, _ = park_commands(st, limits)
    assert park[-1] == "G0 X50 Y190 F6000"


def test_print_now_pauses_and_resumes_from_its_terminal(tmp_path) -> None:
    # the whole path: the terminal's reader thread, the console, the job, the protocol, a
    # printer on a real clock (the print takes about ten seconds of motion)
    import json
    import os
    import pty
    import subprocess
    import sys
    import threading
    import time

    program = ["M104 S200", "G28", "G90", "M83", "G1 Z0.3 F600"]
    program += [f"G1 X{50 + i % 2} Y{50 + i * 0.01:.2f} E0.05 F6000" for i in range(300)]
    path = tmp_path / "job.gcode"
    path.write_text("\n".join(program) + "\n")
    log = tmp_path / "exec.log"
    port = f"marlinsim://?clock=real&baud=0&log={log}"
    master, slave = pty.openpty()
    # stderr a terminal too: the progress line is rewritten there and says when it is parked
    err_master, err_slave = pty.openpty()
    args = [sys.executable, "-m", "fabpore", "print-now", str(path), "--json", "--port", port]
    proc = subprocess.Popen(args, stdin=slave, stdout=subprocess.PIPE, stderr=err_slave)
    err: list[str] = []
    started, parked = threading.Event(), threading.Event()

    def read_err() -> None:
        while True:
            try:
                data = os.read(err_master, 4096)
            except OSError:  # the child is gone
                return
            if not data:
                return
            err.append(data.decode("utf-8", "replace"))
            text = "".join(err[-3:])
            # a tenth of the job sent: past the start (the homing takes seconds of real time)
            if any(float(p) >= 10.0 for p in re.findall(r"([0-9]+\.[0-9])%", text)):
                started.set()
            if "paused by you, parked" in text:
                parked.set()

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()

    def wait(event: threading.Event) -> None:
        deadline = time.monotonic() + 60
        while not event.wait(0.2) and proc.poll() is None and time.monotonic() < deadline:
            pass
        assert event.is_set(), "".join(err)

    try:
        wait(started)
        os.write(master, b"pause\n")
        wait(parked)  # every park line handed out
        time.sleep(1.0)
        os.write(master, b"resume\n")
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(slave)
        os.close(master)
        os.close(err_slave)
    reader.join(5)
    os.close(err_master)
    text = "".join(err)
    assert proc.returncode == 0, text
    assert "print-now: pausing: once the lines already sent" in text
    assert "print-now: resuming" in text
    assert json.loads(out)["host_pauses"] == 1
    executed = log.read_text().splitlines()
    assert [c for c in executed if c in set(program)] == program
    k = executed.index("G0 X10 Y210 F6000")  # parked in between, and back
    assert executed[k - 1] == "G1 Z20 F300" and executed[k + 1].startswith("G0 X")
