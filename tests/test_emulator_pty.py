"""``fabpore emulate --pty``: a plain pyserial client on the pseudo-terminal; CLI errors."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest
import serial
from conftest import REPO, assert_clean_error, run_cli

from fabpore.emulator.firmware import checksum

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="pty behaviour is Linux's")


def num(n: int, cmd: str) -> bytes:
    body = f"N{n} {cmd}"
    return f"{body}*{checksum(body.encode())}\n".encode()


def test_pty_with_a_plain_pyserial_client(tmp_path):
    log = tmp_path / "exec.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fabpore", "emulate", "--pty", "--baud", "0", "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=REPO,
    )
    try:
        first = proc.stdout.readline().decode()
        assert first.startswith("PTY /dev/")
        path = first.split(" ", 1)[1].strip()
        port = serial.Serial(path, timeout=10)
        lines = []
        while not lines or lines[-1] != b"echo:Hardcoded Default Settings Loaded\n":
            lines.append(port.readline())
            assert lines[-1], "no boot lines from the pty"
        assert lines[0] == b"start\n"
        port.write(num(0, "M110 N0"))
        assert port.readline() == b"ok\n"
        port.write(num(1, "G1 X5 Y6 F3000") + num(2, "M105"))
        assert port.readline() == b"ok\n"
        assert port.readline() == b"ok T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0\n"
        port.write(b"N3 G1 X9*0\n")
        assert [port.readline() for _ in range(3)] == [
            b"Error:checksum mismatch, Last Line: 2\n",
            b"Resend: 3\n",
            b"ok\n",
        ]
        port.write(num(3, "G1 X9"))
        assert port.readline() == b"ok\n"
        port.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["lines_executed"] == 4
    assert report["position"] == [9.0, 6.0, 0.0]
    assert report["errors"] == 1 and report["killed"] is False
    assert report["connections"] == 1
    assert log.read_text().splitlines() == ["M110 N0", "G1 X5 Y6 F3000", "M105", "G1 X9"]


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--baud", "fast"], "marlinsim option 'baud'"),
        (["--fault", "explode@1"], "is not a fault"),
        (["--noise-in", "2"], "probability"),
        (["--clock", "virtual"], "real time"),
        ([], "--pty is required"),
    ],
)
def test_bad_emulate_options_exit_2(args, fragment):
    pty = [] if not args else ["--pty"]
    line = assert_clean_error(run_cli("emulate", *pty, *args, cwd=REPO, timeout=60))
    assert line.startswith("fabpore: error: emulate: ")
    assert fragment in line


def test_unknown_flag_exits_2():
    # argparse itself refuses it (one line, exit 2, as for every command)
    line = assert_clean_error(run_cli("emulate", "--pty", "--bogus", "1", cwd=REPO, timeout=60))
    assert "--bogus" in line


def test_help_documents_faults():
    proc = run_cli("emulate", "--help", cwd=REPO, timeout=60)
    assert proc.returncode == 0
    for word in ("kill@L", "thermal@L", "disconnect@L", "stall@L:S", "--spurious-resend", "--busy"):
        assert word in proc.stdout


def test_pty_disconnect_fault_closes_the_device():
    proc = subprocess.Popen(
        [sys.executable, "-m", "fabpore", "emulate", "--pty", "--fault", "disconnect@3"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=REPO,
    )
    try:
        path = proc.stdout.readline().decode().split(" ", 1)[1].strip()
        port = serial.Serial(path, timeout=10)
        assert port.readline() == b"start\n"
        port.write(b"M400\nM400\nM400\nM400\n")
        with pytest.raises(serial.SerialException):  # unread bytes die with the device
            while True:
                assert port.readline(), "the device went silent instead of away"
        port.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err.decode()
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["halt_reason"] == "disconnect" and report["lines_executed"] == 2


def test_a_signal_right_after_the_unplug_close_leaves_nothing_to_close_twice(monkeypatch):
    # SIGTERM can land the moment the disconnect fault's close returns (the client sees the
    # device go and the test, or a user, stops the emulator): the KeyboardInterrupt is raised
    # there, and close() must not close the descriptor again (EBADF: exit 1, seen under load).
    from fabpore.emulator import pty as pty_mod
    from fabpore.emulator.options import EmulatorOptions

    server = pty_mod.PtyServer(EmulatorOptions())
    real_close = pty_mod.os.close
    master = server.master

    def close_then_signal(fd: int) -> None:
        real_close(fd)
        if fd == master:
            raise KeyboardInterrupt

    monkeypatch.setattr(pty_mod.os, "close", close_then_signal)
    with pytest.raises(KeyboardInterrupt):
        server._unplug(None)
    monkeypatch.setattr(pty_mod.os, "close", real_close)
    server.close()  # raised OSError (EBADF) when the master was forgotten after its close
    assert server.master == -1
