"""print-now against the emulator (marlinsim://): exact execution under faults, halts, resume."""

from __future__ import annotations

import json
import re

import pytest
import serial

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.cli import main
from fabpore.errors import Cancelled, DisconnectError, PrinterError
from fabpore.host import HostOptions, Job, Limits, stream
from fabpore.host.job import strip_command

LIMITS = Limits((220.0, 220.0, 250.0), 275.0, 110.0)


def job_lines(layers: int = 4, per_layer: int = 150) -> list[str]:
    lines = ["; a test job", "M140 S60", "M104 S200", "M190 S60", "M109 S200", "G28", "G90"]
    lines += ["M82", "G92 E0", "G1 Z0.2 F600", f";LAYER_COUNT:{layers}"]
    e = 0.0
    for k in range(layers):
        lines += [f";LAYER:{k}", f"G1 Z{0.2 + 0.2 * k:.2f} F600 ; layer change"]
        for i in range(per_layer):
            e += 0.05
            lines.append(f"G1 X{50 + (i * 13) % 100:.3f} Y{50 + (i * 7) % 100:.3f} E{e:.5f} F3000")
        lines.append("")
    return [*lines, "M104 S0", "M140 S0", "M107", "M84"]


LINES = job_lines()
COMMANDS = [c for c in map(strip_command, LINES) if c]


def executed_job(port) -> list[str]:
    """The emulator's executed numbered lines with N ≥ 1, N and checksum stripped."""
    return [c for n, c in port.executed if n is not None and n >= 1]


def run(query: str, lines=LINES, **kw):
    port = serial.serial_for_url(f"marlinsim://?{query}", timeout=0.05)
    try:
        summary = stream(Job(lines, limits=LIMITS), port=port, **kw)
    finally:
        port.close()
    return port, summary


MATRIX = [
    "",
    "noise_in=0.01&seed=1",
    "noise_in=0.02&seed=2",
    "noise_out=0.02&seed=3",
    "noise_out=0.05&seed=4",
    "drop_ok=0.01&seed=5",
    "drop_ok=0.05&seed=6",
    "resend_ok=0&noise_in=0.02&seed=7",
    "resend_ok=0&drop_ok=0.02&noise_out=0.02&seed=8",
    "advanced_ok=1&noise_in=0.02&drop_ok=0.02&seed=9",
    "advanced_ok=1&bufsize=8&latency=0.016&noise_in=0.01&seed=10",
    "rx=1024&bufsize=16&advanced_ok=1&seed=11",
    "latency=0.002&baud=115200&noise_in=0.01&noise_out=0.01&drop_ok=0.01&seed=12",
]


@pytest.mark.parametrize("query", MATRIX)
def test_fault_matrix_executes_the_job_exactly(query: str) -> None:
    port, summary = run(query)
    assert executed_job(port) == COMMANDS
    assert summary.lines == len(COMMANDS)
    if "noise_in" in query:
        assert summary.resends > 0


@pytest.mark.parametrize("query", ["", "advanced_ok=1", "noise_in=0.01&drop_ok=0.01&seed=15"])
def test_commands_the_firmware_does_not_know_cost_no_stall(query: str) -> None:
    # a job's own command that the firmware does not have (M9xx here; M73 or Prusa's M862 on
    # a plain Marlin) draws "echo:Unknown command" and then its ok: that ok is the job line's,
    # not a flushed fragment's, and counting it keeps the window open
    lines = [ln if i % 25 else "M990 P1" for i, ln in enumerate(LINES)]
    commands = [c for c in map(strip_command, lines) if c]
    port, summary = run(query, lines=lines)
    assert executed_job(port) == commands
    assert sum(c == "M990 P1" for c in commands) > 20
    if not query or query == "advanced_ok=1":  # no lost oks: nothing to wait for
        assert summary.timeouts == 0  # 8 when those oks were taken for a fragment's
    assert port.report()["unknown_commands"] == sum(c == "M990 P1" for c in commands)


def test_small_rx_buffer_with_matching_option() -> None:
    port, _ = run("rx=64&noise_in=0.01&seed=13", options=HostOptions(rx_buffer=64))
    assert executed_job(port) == COMMANDS


def test_window_is_used_and_ping_pong_is_slower() -> None:
    _, fast = run("baud=250000&latency=0.016&advanced_ok=1")
    _, slow = run("baud=250000&latency=0.016&advanced_ok=1", options=HostOptions(window=1))
    assert fast.seconds < slow.seconds


def test_no_tags_fallback_m105() -> None:
    port, _ = run("drop_ok=0.03&noise_in=0.01&seed=14", options=HostOptions(tagged_sync=False))
    assert executed_job(port) == COMMANDS


class Spy:
    """A port wrapper that records whether anything was written after a halt was read."""

    def __init__(self, port) -> None:
        self.p = port
        self.clock = port.clock
        self.portstr = "marlinsim://"
        self.halted = False
        self.buf = b""
        self.late_writes: list[bytes] = []

    @property
    def in_waiting(self) -> int:
        return self.p.in_waiting

    def read(self, n: int) -> bytes:
        data = self.p.read(n)
        self.buf = (self.buf + data)[-200:]
        if b"kill() called" in self.buf or b"Thermal Runaway" in self.buf:
            self.halted = True
        return data

    def write(self, data: bytes) -> int:
        if self.halted:
            self.late_writes.append(data)
        return self.p.write(data)

    def close(self) -> None:
        self.p.close()


@pytest.mark.parametrize(
    ("fault", "words"),
    [("kill@300", r"kill\(\) called"), ("thermal@300", "Thermal Runaway")],
)
def test_halt_stops_sending_and_names_the_line(fault: str, words: str) -> None:
    port = serial.serial_for_url(f"marlinsim://?fault={fault}", timeout=0.05)
    spy = Spy(port)
    with pytest.raises(PrinterError, match=words) as e:
        stream(Job(LINES, limits=LIMITS), port=spy)
    assert spy.halted and spy.late_writes == []
    m = re.search(r"after line (\d+) \(layer (\d+), z ([\d.]+) mm\)", str(e.value))
    assert m is not None
    done = executed_job(port)
    assert done == COMMANDS[: len(done)]
    assert int(m.group(1)) <= len(done) + 1
    assert port.report()["killed"] or port.report()["halt_reason"]


def test_disconnect_names_the_line_and_resume_reproduces_the_rest() -> None:
    port = serial.serial_for_url("marlinsim://?fault=disconnect@400", timeout=0.05)
    with pytest.raises(DisconnectError) as e:
        stream(Job(LINES, limits=LIMITS), port=port)
    text = str(e.value)
    m = re.search(r"last line acknowledged: (\d+) \(layer (\d+), z ([\d.]+) mm\)", text)
    assert m is not None, text
    acked, layer, z = int(m.group(1)), int(m.group(2)), float(m.group(3))
    assert layer >= 1 and z > 0
    done = executed_job(port)
    assert done == COMMANDS[: len(done)] and len(done) >= acked
    resume = int(re.search(r"--resume-from-line (\d+)", text).group(1))
    assert resume == acked + 1
    port2, _ = run("", resume_from=resume)
    tail = [c for n, c in port2.executed if n is not None and n >= resume]
    assert tail == COMMANDS[resume - 1 :]
    prologue = [c for n, c in port2.executed if n is not None and 1 <= n < resume]
    assert prologue[:4] == ["M140 S60", "M104 S200", "M190 S60", "M109 S200"]
    assert "G28 X Y" in prologue and any(c.startswith("G92 E") for c in prologue)
    assert any(c == f"G92 Z{z:.3f}" for c in prologue)


def test_short_stall_recovers() -> None:
    port, _ = run("fault=stall@300:4", options=HostOptions(timeout=10.0))
    assert executed_job(port) == COMMANDS


def test_long_stall_fails_cleanly() -> None:
    with pytest.raises(PrinterError, match=r"no answer from the printer for 1\d\.\d s"):
        run("fault=stall@300:60", options=HostOptions(timeout=10.0))


def test_pause_and_resume_on_the_printer() -> None:
    # the LCD's Pause in a host print (HOST_ACTION_COMMANDS): "//action:pause", and the host
    # sends no job line until "//action:resume" (30 s later); nothing is lost or repeated
    _, plain = run("")
    port, paused = run("fault=pause@300:30")
    assert executed_job(port) == COMMANDS
    assert paused.pauses == 1 and paused.paused_s == pytest.approx(30.0, abs=0.5)
    # what was queued when the pause began ran on (its long moves: about 10 s), then the
    # printer idled: the print is 30 s longer, less that (a host that went on sending: 0)
    assert 15.0 < paused.seconds - plain.seconds <= 30.5
    assert paused.as_json()["pauses"] == 1 and plain.as_json()["paused_seconds"] == 0


def test_stop_on_the_printer_cancels_with_the_safe_shutdown() -> None:
    # "//action:cancel": the host sends no more of the job, shuts the printer down safely and
    # reports the print as failed (exit 1), naming where it stopped
    port = serial.serial_for_url("marlinsim://?fault=cancel@300", timeout=0.05)
    with pytest.raises(PrinterError, match=r"cancelled on the printer after line \d+ \(layer"):
        stream(Job(LINES, limits=LIMITS), port=port)
    cmds = [c for n, c in port.executed if not c.startswith("M118")]
    i = max(k for k, c in enumerate(cmds) if c.startswith("M110 N") and k > 0)
    assert cmds[i + 1 : i + 3] == ["M104 S0", "M140 S0"] and cmds[-1] == "M84"
    before = [c for n, c in port.executed[:i] if n is not None and n >= 1]
    assert before == COMMANDS[: len(before)] and 290 < len(before) < 320


def test_cancel_sends_the_safe_shutdown() -> None:
    def lines():
        for i, line in enumerate(LINES):
            if i == 300:
                raise KeyboardInterrupt
            yield line

    port = serial.serial_for_url("marlinsim://?advanced_ok=1", timeout=0.05)
    with pytest.raises(Cancelled, match="heaters off"):
        stream(Job(lines(), limits=LIMITS), port=port)
    cmds = [c for n, c in port.executed if not c.startswith("M118")]
    i = max(k for k, c in enumerate(cmds) if c.startswith("M110 N") and k > 0)
    assert cmds[i + 1 :] == [
        "M104 S0",
        "M140 S0",
        "M107",
        "G91",
        "G1 Z10.000 F600",
        "G90",
        "G1 X0 Y220 F3000",
        "M84",
    ]
    before = [c for n, c in port.executed[:i] if n is not None and n >= 1]
    assert before == COMMANDS[: len(before)]
    report = port.report()
    assert report["hotend"] is not None


def test_cli_gcode_file_json(tmp_path, capsys) -> None:
    path = tmp_path / "job.gcode"
    path.write_text("\n".join(LINES) + "\n")
    code = main(["print-now", str(path), "--json", "-q", "--port", "marlinsim://?noise_in=0.01"])
    assert code == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    # DESIGN.md's keys, and what the printer reported (line noise is not the job's: none)
    assert set(out) == {
        "lines", "resends", "timeouts", "seconds", "filament_mm", "port",
        "pauses", "paused_seconds", "user_waits", "user_wait_seconds", "host_pauses",
        "warning_count", "warnings", "cancelled_objects", "skipped_lines",
    }  # fmt: skip
    assert out["lines"] == len(COMMANDS) and out["seconds"] > 0
    assert out["filament_mm"] == pytest.approx(4 * 150 * 0.05, rel=1e-6)
    assert out["warning_count"] == 0 and out["warnings"] == [] and "warning" not in captured.err


def test_cli_reports_what_the_printer_went_on_from(tmp_path, capsys) -> None:
    # a command the firmware lacks and one it refuses: the print goes on, and print-now says
    # so after it (with -q too), naming the layer as the file numbers it (;LAYER:n) and the
    # command, each kind once with how often it came; --json lists every one (up to 50)
    path = tmp_path / "job.gcode"
    lines = ["G28", "G1 Z5 F600", ";LAYER:0", "M205 J0.5", "G1 X10 Y10 F3000", ";LAYER:1"]
    lines += [f"M73 P{k}" for k in range(7)] + [";LAYER:2", "M73 P9", "G1 X20 Y20"]
    lines += [f"M{7000 + k}" for k in range(5)]  # five more kinds: two beyond what is listed
    path.write_text("\n".join(lines) + "\n")
    code = main(["print-now", str(path), "--json", "-q"])
    captured = capsys.readouterr()
    assert code == 0
    out = json.loads(captured.out)
    assert out["warning_count"] == 14 and len(out["warnings"]) == 14
    assert out["warnings"][0] == {
        "layer": 0, "command": "M205 J0.5", "message": "Error:?J out of range (0.01 to 0.3)"
    }  # fmt: skip
    assert out["warnings"][1] == {
        "layer": 1, "command": "M73 P0", "message": 'echo:Unknown command: "M73 P0"'
    }  # fmt: skip
    assert captured.err.splitlines() == [
        "fabpore: warning: job.gcode: the printer reported 14 messages while printing:",
        "  layer 0, M205 J0.5: Error:?J out of range (0.01 to 0.3)",
        '  layer 1, M73 P0: echo:Unknown command: "M73 P0" (8 times, to layer 2)',
        '  layer 2, M7000: echo:Unknown command: "M7000"',
        '  layer 2, M7001: echo:Unknown command: "M7001"',
        '  layer 2, M7002: echo:Unknown command: "M7002"',
        "  … and 2 more (--json lists the first 50)",
    ]


def test_cli_kill_exit_1(tmp_path, capsys) -> None:
    path = tmp_path / "job.gcode"
    path.write_text("\n".join(LINES) + "\n")
    code = main(["print-now", str(path), "-q", "--port", "marlinsim://?fault=kill@200"])
    err = capsys.readouterr().err
    assert code == 1
    assert "kill() called" in err and "after line" in err


def test_cli_refuses_unsafe_line(tmp_path, capsys) -> None:
    path = tmp_path / "job.gcode"
    path.write_text("G28\nG1 X10 Y10 F3000\nG1 X500 Y10\nG1 X20\n")
    code = main(["print-now", str(path), "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert "line 3" in err and "500" in err


def test_cli_checks_a_whole_file_before_the_printer_heats(tmp_path, capsys) -> None:
    # the unsafe move comes after the heating: refused before a line is sent
    path = tmp_path / "job.gcode"
    path.write_text("M140 S60\nM190 S60\nG28\n" + "G1 X10 Y10 F3000\n" * 50 + "G1 X500\n")
    log = tmp_path / "exec.log"
    code = main(["print-now", str(path), "--port", f"marlinsim://?log={log}"])
    err = capsys.readouterr().err
    assert code == 2 and "line 54" in err and "X 500" in err
    assert "%" not in err and not log.exists()  # no progress: the port never opened


def test_cli_names_the_printer_a_file_was_written_for(tmp_path, capsys) -> None:
    out = tmp_path / "p.gcode"
    assert main(["gcode", "fig5", "--printer", "prusa-mk3s", "-o", str(out), "-q"]) == 0
    code = main(["print-now", str(out), "-q"])  # checked against generic-marlin: Y −3 is off
    err = capsys.readouterr().err
    assert code == 2 and "written for printer prusa-mk3s: give --printer prusa-mk3s" in err
    assert main(["print-now", str(out), "--printer", "prusa-mk3s", "-q"]) == 0


def test_cli_design_prints_exactly(tmp_path, capsys) -> None:
    """The main job: a built-in design, sliced as it prints; the executed log is the G-code."""
    from fabpore import load_design
    from fabpore.pipeline import SliceOptions, gcode_jobs

    log = tmp_path / "exec.log"
    args = ["--layer-height", "0.4", "--perimeters", "1", "--port", f"marlinsim://?log={log}"]
    code = main(["print-now", "fig1a", "--json", "-q", *args])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    design = load_design("fig1a")
    (job,) = gcode_jobs(design, SliceOptions(layer_height=0.4, perimeters=1))
    expected = [c for c in map(strip_command, job.lines) if c]
    executed = log.read_text().splitlines()
    assert executed[:4] == ["M110 N0", "M115", "M155 S2", "M118 fabpore-hello"]
    assert [c for c in executed[4:] if not c.startswith("M118 fabpore-sync")] == expected
    assert out["lines"] == len(expected)


def test_cli_multi_part_design_needs_nested_or_part(capsys) -> None:
    assert main(["print-now", "fig6", "-q"]) == 2
    assert "--nested" in capsys.readouterr().err


def test_cli_cascade_nested_prints_exactly(tmp_path, capsys) -> None:
    """A cascade (paper Fig. 6/7), all parts in one job (the log holds every command run)."""
    from fabpore import load_design
    from fabpore.pipeline import SliceOptions, gcode_jobs

    log = tmp_path / "exec.log"
    port = f"marlinsim://?log={log}&drop_ok=0.01&noise_out=0.01&seed=21"
    code = main(["print-now", "fig6", "--nested", "--layer-height", "0.4", "-q", "--port", port])
    assert code == 0, capsys.readouterr().err
    (job,) = gcode_jobs(load_design("fig6"), SliceOptions(layer_height=0.4, nested=True))
    expected = [c for c in map(strip_command, job.lines) if c]
    executed = [c for c in log.read_text().splitlines()[4:] if not c.startswith("M118 fabpore")]
    assert executed == expected


def test_m112_in_the_job_is_sent_bare_at_once() -> None:
    lines = ["G28", *[f"G1 X{i + 1} Y5 F3000" for i in range(50)], "M112", "G1 X99"]
    port = serial.serial_for_url("marlinsim://", timeout=0.05)
    with pytest.raises(PrinterError, match=r"kill\(\) called"):
        stream(Job(lines, limits=LIMITS), port=port)
    assert "G1 X99" not in [c for _, c in port.executed]
