"""print-now's progress lines, ``fabpore ports``, and a real SIGINT through the CLI."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
from types import SimpleNamespace

from fabpore.cli import main
from fabpore.host.job import Job
from fabpore.host.progress import Reporter, hms, status_line
from fabpore.host.protocol import Protocol, State


def _protocol() -> Protocol:
    p = Protocol(Job(["G1 X1"], layers=20, total_bytes=1000))
    p.job.bytes_read = 250
    s = p.stats
    s.started, s.acked, s.acked_layer = 10.0, 1234, 5
    s.hotend, s.bed, s.resends = (205.3, 210.0), (60.0, 60.0), 2
    return p


def test_hms() -> None:
    assert hms(3725.0) == "1:02:05"
    assert hms(-1) == "0:00:00"


def test_status_line() -> None:
    line = status_line(_protocol(), 110.0)
    assert " 25.0%" in line and "layer 5/20" in line and "line 1234" in line
    assert "0:01:40 elapsed, ETA 0:05:00" in line
    assert "hotend 205/210°C bed 60/60°C" in line
    assert "2 resends, 0 timeouts" in line
    assert "paused" not in line
    p = _protocol()
    p.state = State.PRINTING
    p.receive("//action:pause", 105.0)  # the printer's Pause button
    assert p.paused and "paused on the printer" in status_line(p, 110.0)
    p.receive("//action:resume", 140.0)
    assert not p.paused and p.stats.pauses == 1 and p.stats.paused_s == 35.0


def test_eta_from_the_files_own_estimate() -> None:
    # fabpore's header total and its ;TIME_ELAPSED: after each layer (Cura writes ;TIME: and
    # the same comments): time left = the total less what the estimate had reached by the
    # last line acknowledged; heating before the first layer is not in either
    lines = ["; estimated printing time [s] = 600", "M109 S200", ";LAYER:0", "G1 X1 F600"]
    lines += ["G1 X2", ";TIME_ELAPSED:100", ";LAYER:1", "G1 X3", ";TIME_ELAPSED:250", "G1 X4"]
    job = Job(lines, total_bytes=1000)
    while job.next_command() is not None:
        pass
    assert job.estimate == 600.0
    assert [job.remaining(n) for n in (0, 1, 2, 3, 4, 5)] == [600, 600, 600, 500, 350, 350]
    job = Job(lines, total_bytes=1000)
    for _ in range(4):  # handed out to the window: the mark after command 3 has passed
        job.next_command()
    p = Protocol(job)
    p.stats.started, p.stats.acked = 0.0, 3
    p.job.bytes_read = 100  # 10 %: by the bytes the ETA would be 9 × the elapsed time
    assert "0:05:00 elapsed, ETA 0:08:20" in status_line(p, 300.0)
    cura = Job([";TIME:90", ";LAYER:0", "G1 X1", ";TIME_ELAPSED:30.5"])
    while cura.next_command() is not None:
        pass
    assert cura.estimate == 90 and cura.remaining(1) == 59.5
    assert Job(["G1 X1"]).remaining(1) is None  # none: the ETA goes by the bytes


def test_reporter_tty_rewrites_one_line() -> None:
    out = io.StringIO()
    r = Reporter(out, tty=True, interval=0.0)
    p = _protocol()
    r(p, 110.0)
    r(p, 111.0)
    r.close()
    text = out.getvalue()
    assert text.count("\r\x1b[K") == 3 and "\n" not in text


def test_reporter_plain_lines_every_tenth() -> None:
    out = io.StringIO()
    r = Reporter(out, tty=False, plain_every=1e9)
    p = _protocol()
    for k in range(0, 1001, 50):
        p.job.bytes_read = k
        r(p, 110.0 + k)
    lines = out.getvalue().splitlines()
    assert len(lines) == 11  # 0 %, 10 % … 100 %
    assert all(line.startswith("print-now: ") for line in lines)


def test_ports(monkeypatch, capsys) -> None:
    from serial.tools import list_ports

    fake = [SimpleNamespace(device="/dev/ttyUSB0", description="CH340", hwid="USB VID:PID=1A86")]
    monkeypatch.setattr(list_ports, "comports", lambda: fake)
    assert main(["ports"]) == 0
    assert capsys.readouterr().out == "/dev/ttyUSB0\tCH340\tUSB VID:PID=1A86\n"
    monkeypatch.setattr(list_ports, "comports", lambda: [])
    assert main(["ports"]) == 0
    assert "no serial ports" in capsys.readouterr().err


def test_sigint_runs_the_safe_shutdown(tmp_path) -> None:
    """Ctrl-C during a real-clock heat-up: M108, heaters off … exit 130."""
    path = tmp_path / "job.gcode"
    path.write_text("M140 S60\nM104 S200\nM190 S60\nM109 S200\nG28\nG1 X10 Y10 Z0.3 F3000\n")
    log = tmp_path / "exec.log"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fabpore",
            "print-now",
            str(path),
            "--port",
            f"marlinsim://?clock=real&log={log}",
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stderr is not None
    # (the whole file is checked first, silently: stderr is no terminal)
    first = proc.stderr.readline()  # the first progress line: the job is streaming
    assert first.startswith("print-now: "), first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "cancelled" in err and "heaters off" in err
    executed = log.read_text().splitlines()
    assert "M108" in executed  # the heating wait was broken
    tail = [c for c in executed if not c.startswith(("M118", "M108"))]
    i = max(k for k, c in enumerate(tail) if c.startswith("M110"))
    assert tail[i + 1 : i + 4] == ["M104 S0", "M140 S0", "M107"]
    assert tail[-1] == "M84"
