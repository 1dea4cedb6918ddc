"""The pump and ``stream`` over a small in-test fake Marlin port (the emulator's tests cover more)."""

from __future__ import annotations

import re
from functools import reduce
from operator import xor

import pytest
import serial

from fabpore.errors import Cancelled, DisconnectError, PrinterError
from fabpore.host import HostOptions, Job, Limits, stream

LIMITS = Limits((220.0, 220.0, 250.0), 275.0, 110.0)
_LINE = re.compile(r"^N(\d+) (.*)\*(\d+)$")


class FakeMarlin:
    """A fast, perfect Marlin 2.1 behind a port-like object with a virtual clock.

    Each line is executed as soon as it is written; replies are read back in order.
    ``hook(index, number, command)`` runs before each execution and may fault.
    """

    timeout = 0.05

    def __init__(self, *, hook=None, advanced: bool = False) -> None:
        self.t = 0.0
        self.out = bytearray(b"start\necho: External Reset\n")
        self.executed: list[tuple[int | None, str]] = []
        self.last_n = 0
        self.hook = hook
        self.advanced = advanced
        self.writes: list[bytes] = []
        self.portstr = "fake://"
        self.dead = False  # halted: reads nothing more
        self.halt_read = False  # the host has read the halt message
        self.writes_after_halt: list[bytes] = []

    def clock(self) -> float:
        return self.t

    @property
    def in_waiting(self) -> int:
        return len(self.out)

    def read(self, n: int) -> bytes:
        if not self.out:
            self.t += self.timeout
            return b""
        data = bytes(self.out[:n])
        del self.out[:n]
        if b"kill() called" in data:
            self.halt_read = True
        self.t += 1e-5 * len(data)
        return data

    def write(self, data: bytes) -> int:
        self.writes.append(data)
        if self.halt_read:
            self.writes_after_halt.append(data)
        for raw in data.decode().splitlines():
            if self.dead:
                break
            self._line(raw)
        return len(data)

    def _reply(self, text: str) -> None:
        self.out += text.encode() + b"\n"

    def _line(self, raw: str) -> None:
        number = None
        m = _LINE.match(raw)
        if m:
            number, command = int(m.group(1)), m.group(2)
            body = raw[: raw.rindex("*")].encode()
            if reduce(xor, body, 0) != int(m.group(3)):
                self._reply(f"Error:checksum mismatch, Last Line: {self.last_n}")
                self._reply(f"Resend: {self.last_n + 1}")
                self._reply("ok")
                return
            if command.startswith("M110"):
                self.last_n = int(command.split("N")[1])
            elif number != self.last_n + 1:
                self._reply(
                    f"Error:Line Number is not Last Line Number+1, Last Line: {self.last_n}"
                )
                self._reply(f"Resend: {self.last_n + 1}")
                self._reply("ok")
                return
            else:
                self.last_n = number
        else:
            command = raw.strip()
        if self.hook is not None:
            self.hook(self, len(self.executed) + 1, number, command)
        if self.dead:
            return
        self.executed.append((number, command))
        if command.startswith("M105"):
            self._reply("ok T:20.00 /0.00 B:20.00 /0.00 @:0 B@:0")
        elif command.startswith("M118 "):
            self._reply(command[5:])
            self._reply("ok")
        elif command == "M115":
            self._reply("FIRMWARE_NAME:Marlin 2.1.2 (fake) PROTOCOL_VERSION:1.0")
            self._reply("Cap:AUTOREPORT_TEMP:1")
            self._reply("Cap:EMERGENCY_PARSER:1")
            self._reply("ok")
        elif self.advanced and number is not None:
            self._reply(f"ok N{number} P15 B3")
        elif self.advanced:
            self._reply("ok P15 B3")
        else:
            self._reply("ok")

    def close(self) -> None:
        pass


def moves(n: int) -> list[str]:
    return [";LAYER:0"] + [
        f"G1 X{1 + i % 200} Y{1 + (i * 7) % 200} E{i * 0.01:.2f}" for i in range(n)
    ]


def job_commands(port: FakeMarlin) -> list[str]:
    return [c for n, c in port.executed if n is not None and n >= 1]


@pytest.mark.parametrize("advanced", [False, True])
def test_stream_executes_the_job_exactly(advanced: bool) -> None:
    port = FakeMarlin(advanced=advanced)
    lines = moves(500)
    summary = stream(Job(lines, limits=LIMITS), port=port)
    assert job_commands(port) == [c for c in lines if not c.startswith(";")]
    assert [n for n, _ in port.executed if n is not None and n >= 1] == list(range(1, 501))
    assert summary.lines == 500 and summary.resends == 0
    assert summary.seconds > 0
    assert summary.filament_mm == pytest.approx(4.99)
    assert summary.port == "fake://"
    assert port.executed[:4] == [
        (0, "M110 N0"),
        (None, "M115"),
        (None, "M155 S2"),
        (None, "M118 fabpore-hello"),
    ]


def test_kill_stops_sending_and_names_the_line() -> None:
    def hook(port, index, number, command):
        if index == 104:
            port._reply("echo:Killed")
            port._reply("Error:Printer halted. kill() called!")
            port.dead = True

    port = FakeMarlin(hook=hook)
    with pytest.raises(PrinterError, match=r"kill\(\) called") as e:
        stream(Job(moves(500)), port=port)
    assert port.halt_read and port.writes_after_halt == []
    assert "the printer halted after line 99 (layer 0" in str(e.value)


def test_disconnect_names_the_last_line_and_resume_finishes() -> None:
    lines = ["M140 S60", "M104 S200", "G28", "G1 Z0.2 F600", *moves(300)]

    def hook(port, index, number, command):
        if index == 150:
            raise serial.SerialException("device reports readiness to read but returned no data")

    port = FakeMarlin(hook=hook)
    with pytest.raises(
        DisconnectError, match=r"last line acknowledged: \d+ \(layer 0, z 0.20 mm\)"
    ) as e:
        stream(Job(lines, limits=LIMITS), port=port)
    resume = int(re.search(r"--resume-from-line (\d+)", str(e.value)).group(1))
    first = job_commands(port)
    assert first == [c for c in lines if not c.startswith(";")][: len(first)]
    # the line the printer acknowledged last was executed; resume from the next one
    port2 = FakeMarlin()
    stream(Job(lines, limits=LIMITS), port=port2, resume_from=resume)
    cmds = [c for c in lines if not c.startswith(";")]
    tail = [c for n, c in port2.executed if n is not None and n >= resume]
    assert tail == cmds[resume - 1 :]
    prologue = [c for n, c in port2.executed if n is not None and 1 <= n < resume]
    assert prologue[:4] == ["M140 S60", "M104 S200", "M190 S60", "M109 S200"]
    assert "G28 X Y" in prologue
    assert any(c.startswith("G92 E") for c in prologue)


def test_cancel_runs_the_safe_shutdown() -> None:
    def lines():
        yield "M104 S200"
        yield "G1 Z0.3 F600"
        for i in range(100):
            if i == 50:
                raise KeyboardInterrupt
            yield f"G1 X{i + 1} Y10 E{i * 0.1:.1f}"

    port = FakeMarlin()
    with pytest.raises(Cancelled, match="heaters off"):
        stream(Job(lines(), limits=LIMITS), port=port)
    cmds = [c for _, c in port.executed if not c.startswith("M118 fabpore-sync")]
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
    assert cmds[i - 1] == "G1 X50 Y10 E4.9"  # the job stopped where it was cancelled


def test_refused_line_is_never_sent() -> None:
    from fabpore.errors import SafetyError

    def check(cmd: str) -> None:
        if cmd.startswith("G1 X300"):
            raise SafetyError("move", "X 300 is beyond the build volume's 220 by 80 mm")

    lines = ["G1 X1 F600", "G1 X2", "G1 X300", "G1 X3"]
    port = FakeMarlin()
    with pytest.raises(SafetyError, match="line 3"):
        stream(Job(lines, check=check, limits=LIMITS), port=port)
    cmds = [c for _, c in port.executed]
    assert "G1 X300" not in cmds and "G1 X3" not in cmds
    assert "M104 S0" in cmds  # shut down safely


def test_ping_pong_option() -> None:
    port = FakeMarlin()
    summary = stream(Job(moves(50)), port=port, options=HostOptions(window=1))
    assert summary.lines == 50
    assert all(w.count(b"\n") == 1 for w in port.writes)
