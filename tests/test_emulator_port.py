"""The ``marlinsim://`` pyserial port: URL options, virtual clock, link model, faults, properties."""

from __future__ import annotations

import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.emulator.firmware import BOOT_LINES, checksum
from fabpore.emulator.options import EmulatorOptions, Fault, from_url, to_query
from fabpore.emulator.protocol_marlinsim import IDLE_BOUND
from fabpore.errors import InputError

BOOT = len(BOOT_LINES)


def num(n: int, cmd: str) -> bytes:
    body = f"N{n} {cmd}"
    return f"{body}*{checksum(body.encode())}\n".encode()


def open_port(query: str = "", *, check: bool = True) -> serial.SerialBase:
    """Open a port and read the boot lines (checking them unless replies may be garbled)."""
    port = serial.serial_for_url("marlinsim://" + (f"?{query}" if query else ""), timeout=5)
    for expected in BOOT_LINES:
        line = port.readline()
        assert line == expected + b"\n" or not check
    return port


def stream(port, cmds: list[str], *, window: int = 3, chunk=None) -> list[bytes]:
    """Numbered send-ahead streaming; returns the non-ok replies. Handles Resend like a host."""
    port.write(num(0, "M110 N0"))
    assert port.readline().startswith(b"ok")
    lines = [num(i + 1, c) for i, c in enumerate(cmds)]
    others: list[bytes] = []
    sent = acked = 0
    while acked < len(lines):
        while sent < len(lines) and sent - acked < window:
            data = lines[sent]
            if chunk:
                for piece in chunk(data):
                    port.write(piece)
            else:
                port.write(data)
            sent += 1
        reply = port.readline()
        assert reply, f"silence after {acked} oks"
        if reply.startswith(b"ok"):
            acked += 1
        else:
            others.append(reply)
    return others


# ---------------------------------------------------------------- URL and options


def test_serial_for_url_after_import_fabpore():
    port = serial.serial_for_url("marlinsim://?baud=250000&latency=0.002&seed=3")
    assert port.is_open
    assert port.options.latency == 0.002 and port.options.seed == 3
    port.close()


@pytest.mark.parametrize(
    ("query", "message"),
    [
        ("bogus=1", "unknown option 'bogus'"),
        ("baud=fast", "marlinsim option 'baud'"),
        ("baud=-1", "must be >= 0"),
        ("noise_in=1.5", "probability"),
        ("clock=sundial", "'virtual' or 'real'"),
        ("fault=explode@3", "is not a fault"),
        ("fault=kill@0", "line must be >= 1"),
        ("fault=stall@3", "stall needs seconds"),
        ("fault=kill@3:2", "only stall and pause take"),
        ("fault=pause@3", "pause needs seconds"),
        ("fault=cancel@3:2", "only stall and pause take"),
        ("bufsize=1", "must be >= 2"),
        ("advanced_ok=maybe", "expected 0 or 1"),
    ],
)
def test_bad_options_are_refused_naming_the_option(query, message):
    with pytest.raises(serial.SerialException, match="marlinsim") as err:
        serial.serial_for_url(f"marlinsim://?{query}")
    assert message in str(err.value)


def test_options_round_trip_and_faults_add_up():
    url = "marlinsim://?baud=0&fault=kill@9,stall@3:1.5&fault=thermal@20&advanced_ok=1"
    opts = from_url(url)
    assert opts.fault == (Fault("kill", 9), Fault("stall", 3, 1.5), Fault("thermal", 20))
    assert opts.advanced_ok is True and opts.baud == 0
    assert from_url("marlinsim://?" + to_query(opts)) == opts
    assert from_url("marlinsim://") == EmulatorOptions()
    with pytest.raises(InputError, match="query string"):
        from_url("marlinsim://somewhere")


# ---------------------------------------------------------------- virtual clock


def test_virtual_clock_read_semantics():
    port = open_port("baud=0")
    t0 = port.clock()
    assert port.read(10) == b""  # nothing will come: advances by the timeout
    assert port.clock() == pytest.approx(t0 + 5.0)
    port.write(b"G4 S12\n")
    assert port.clock() == pytest.approx(t0 + 5.0)  # write returns at once
    assert port.in_waiting == 0
    assert port.readline() == b"echo:busy: processing\n"
    assert port.clock() == pytest.approx(t0 + 7.0)
    port.timeout = 1.0
    assert port.readline() == b""  # the next busy line is 2 s away
    assert port.clock() == pytest.approx(t0 + 8.0)
    port.timeout = None
    lines = [port.readline() for _ in range(6)]  # busy at 9, 11, 13, 15, 17 s, then ok
    assert lines == [b"echo:busy: processing\n"] * 5 + [b"ok\n"]
    assert port.clock() == pytest.approx(t0 + 5.0 + 12.0002)
    port.timeout = 0
    assert port.read(5) == b""
    port.close()


def test_read_returns_due_bytes_and_in_waiting_counts_them():
    port = open_port("baud=0")
    port.write(b"M115\n")
    first = port.read(1)
    assert first == b"F"
    waiting = port.in_waiting
    assert waiting > 700  # the whole M115 answer is due at once (baud=0)
    data = port.read(waiting)
    assert len(data) == waiting and data.endswith(b"Cap:MEATPACK:0\n")
    assert port.readline() == b"ok\n"  # cmd_time (0.2 ms) later
    port.write(b"M105\nM105\n")
    port.read(1)
    port.reset_input_buffer()
    assert port.in_waiting == 0
    port.close()
    with pytest.raises(serial.PortNotOpenError):
        port.read(1)


def test_link_model_baud_and_latency():
    port = open_port("baud=10000&latency=0.01&cmd_time=0")  # 1 ms a byte
    t0 = port.clock()
    port.write(b"M400\n")  # 5 bytes up, 3 bytes back
    assert port.readline() == b"ok\n"
    assert port.clock() - t0 == pytest.approx(0.01 + 0.005 + 0.01 + 0.003)
    port.close()


def test_kill_then_read_never_hangs():
    port = open_port("baud=0")
    port.timeout = None
    port.write(b"M112\n")
    assert port.readline() == b"echo:M112 Shutdown\n"
    assert port.readline() == b"Error:Printer halted. kill() called!\n"
    t = port.clock()
    assert port.read(1) == b""
    assert port.clock() == pytest.approx(t + IDLE_BOUND)
    rep = port.report()
    assert rep["killed"] is True and rep["halt_reason"] == "M112"
    port.close()


def test_executed_report_and_log(tmp_path):
    log = tmp_path / "exec.log"
    port = open_port(f"baud=0&log={log}")
    others = stream(port, ["G28", "G1 X1 Y2 F3000", "G1 X3 Y4 E1", "M105"])
    assert others == [b"echo:busy: processing\n"]
    port.write(b"M400\n")
    assert port.readline() == b"ok\n"
    assert port.executed == [
        (0, "M110 N0"),
        (1, "G28"),
        (2, "G1 X1 Y2 F3000"),
        (3, "G1 X3 Y4 E1"),
        (4, "M105"),
        (None, "M400"),
    ]
    rep = port.report()
    assert rep["lines_executed"] == 6
    assert rep["position"] == [3.0, 4.0, 0.0]
    assert rep["e"] == 1.0
    assert rep["seconds"] == port.clock()
    assert rep["hotend"] == 21.0 and rep["bed"] == 21.0 and rep["fan"] == 0
    assert rep["killed"] is False and rep["halt_reason"] is None
    assert not log.exists()  # written when the port closes
    port.close()
    assert log.read_text().splitlines() == [t for _, t in port.executed]


def test_real_clock_port_answers():
    port = serial.serial_for_url("marlinsim://?clock=real&baud=0", timeout=5)
    assert port.readline() == b"start\n"
    port.reset_input_buffer()
    port.write(b"M105\n")
    line = port.readline()
    while line.startswith(b"echo") or line in (b"Marlin 2.1.2.4\n",):
        line = port.readline()
    assert line.startswith(b"ok T:")
    assert port.clock() > 0
    port.close()


# ---------------------------------------------------------------- faults, seeded


def transcript(query: str, n: int = 60) -> tuple[list[bytes], dict]:
    """A fixed ping-pong session of *n* numbered lines; every reply line, in order."""
    port = open_port(query, check=False)
    port.timeout = 2.0
    port.write(num(0, "M110 N0"))
    got = [port.readline()]
    line_n = 1
    for _ in range(n * 3):
        if line_n > n:
            break
        port.write(num(line_n, f"G1 X{line_n % 50} Y{line_n % 7} F6000"))
        while True:
            reply = port.readline()
            got.append(reply)
            if not reply:  # a lost ok: move on, as a host would after a timeout
                line_n += 1
                break
            if reply.startswith(b"Resend:"):
                line_n = int(reply.split(b":")[1])
            if reply.startswith(b"ok"):
                line_n += 1
                break
    rep = port.report()
    port.close()
    return got, rep


@pytest.mark.parametrize(
    ("query", "stat", "evidence"),
    [
        ("noise_in=0.2", "corrupted_in", b"Error:"),
        ("noise_out=0.2", "garbled_out", None),
        ("drop_ok=0.2", "oks_dropped", b""),
        ("spurious_resend=0.2", "spurious_resends", b"Error:checksum mismatch"),
        ("busy=0.2&busy_time=5", "busy_bursts", b"echo:busy: processing\n"),
    ],
)
def test_random_faults_act_and_repeat_with_the_seed(query, stat, evidence):
    a, rep_a = transcript(f"baud=0&seed=7&{query}")
    b, rep_b = transcript(f"baud=0&seed=7&{query}")
    c, rep_c = transcript(f"baud=0&seed=8&{query}")
    assert a == b and rep_a == rep_b  # the same seed reproduces the same run
    assert rep_a[stat] > 0
    assert (a, rep_a[stat]) != (c, rep_c[stat])
    if evidence is not None:
        assert any(line.startswith(evidence) for line in a) if evidence else b"" in a
    clean, rep_clean = transcript("baud=0&seed=7")
    assert rep_clean[stat] == 0
    assert all(line == b"ok\n" for line in clean)


def test_noise_out_garbles_replies():
    got, rep = transcript("baud=0&seed=3&noise_out=0.3")
    assert rep["garbled_out"] > 0
    assert any(line not in (b"ok\n",) and not line.startswith(b"ok") for line in got)


def test_disconnect_raises_like_an_unplugged_usb_port():
    port = open_port("baud=0&fault=disconnect@3")
    port.write(b"M400\nM400\nM400\nM400\n")
    assert port.readline() == b"ok\n"
    assert port.readline() == b"ok\n"
    with pytest.raises(serial.SerialException):
        port.readline()
    with pytest.raises(serial.SerialException):
        port.write(b"M105\n")
    rep = port.report()
    assert rep["halt_reason"] == "disconnect" and rep["lines_executed"] == 2
    port.close()


@pytest.mark.parametrize(
    ("fault", "replies"),
    [
        ("kill@2", [b"ok\n", b"Error:Printer halted. kill() called!\n", b""]),
        (
            "thermal@2",
            [
                b"ok\n",
                b"Error:Thermal Runaway, system stopped! Heater_ID: 0\n",
                b"Error:Printer halted. kill() called!\n",
                b"",
            ],
        ),
        ("stall@2:30", [b"ok\n", *[b""] * 6, b"ok\n"]),  # 6 timeouts of 5 s
    ],
)
def test_faults_at_a_line_through_the_port(fault, replies):
    port = open_port(f"baud=0&fault={fault}")
    port.write(b"M400\nM400\n")
    assert [port.readline() for _ in replies] == replies


# ---------------------------------------------------------------- properties


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    chunks=st.lists(
        st.tuples(st.binary(max_size=200), st.floats(min_value=0, max_value=3)), max_size=12
    ),
    query=st.sampled_from(
        ["baud=0", "baud=115200&latency=0.003", "advanced_ok=1&baud=0", "resend_ok=0&rx=16"]
    ),
)
def test_arbitrary_bytes_never_crash(chunks, query):
    port = serial.serial_for_url(f"marlinsim://?{query}", timeout=0.5)
    for data, pause in chunks:
        port.write(data)
        port.timeout = pause
        port.read(4096)
        assert port.in_waiting >= 0
    port.timeout = 30
    while port.read(4096):
        pass
    rep = port.report()
    assert rep["lines_executed"] == len(port.executed)
    port.close()


simple_cmd = st.one_of(
    st.builds(lambda x, y: f"G1 X{x} Y{y}", st.integers(0, 200), st.integers(0, 200)),
    st.builds(lambda e: f"G1 E{e / 10}", st.integers(-20, 20)),
    st.sampled_from(["G90", "G91", "M82", "M83", "M105", "M114", "G92 E0", "M400", "G4 P5"]),
    st.builds(lambda s: f"M106 S{s}", st.integers(0, 255)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cmds=st.lists(simple_cmd, min_size=1, max_size=60),
    window=st.integers(1, 3),
    splits=st.lists(st.integers(1, 40), min_size=1, max_size=4),
    query=st.sampled_from(["baud=0", "baud=250000&latency=0.002", "baud=0&advanced_ok=1"]),
)
def test_numbered_streams_run_exactly_once_in_order(cmds, window, splits, query):
    def chunk(data: bytes):
        i = 0
        for k in splits:
            if i >= len(data):
                return
            yield data[i : i + k]
            i += k
        if i < len(data):
            yield data[i:]

    port = open_port(query)
    others = stream(port, cmds, window=window, chunk=chunk)
    assert not [line for line in others if line.startswith((b"Error", b"Resend"))]
    assert port.executed == [(0, "M110 N0")] + [(i + 1, c) for i, c in enumerate(cmds)]
    port.close()


def test_timeout_none_waits_as_long_as_something_will_come():
    port = open_port("baud=0")
    port.timeout = None
    port.write(b"M113 S0\nG4 S1000\n")  # no busy lines: 1000 s of silence, then ok
    assert port.readline() == b"ok\n"
    t = port.clock()
    assert port.readline() == b"ok\n"
    assert port.clock() - t == pytest.approx(1000.0, abs=0.01)
    port.close()


def test_boot_delay_loses_early_bytes():
    port = serial.serial_for_url("marlinsim://?baud=0&boot=2", timeout=5)
    port.write(b"M105\n")  # the board is still resetting: lost
    assert port.readline() == b"start\n"
    assert port.clock() == pytest.approx(2.0)
    while port.readline() != b"echo:Hardcoded Default Settings Loaded\n":
        pass
    port.timeout = 1
    assert port.readline() == b""
    port.write(b"M105\n")
    assert port.readline().startswith(b"ok T:")
    port.close()


def test_bytes_trickle_in_at_the_baud_rate():
    port = open_port("baud=1000")  # 10 ms a byte
    t0 = port.clock()
    port.write(b"M105\n")  # 50 ms up, 40 bytes back
    assert port.read(3) == b"o"  # only the first byte is due when it arrives
    assert port.clock() - t0 == pytest.approx(0.05 + 0.0002 + 0.01)
    port.reset_input_buffer()  # the bytes still on the wire keep coming
    assert port.readline() == b"k T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0\n"
    assert port.clock() - t0 == pytest.approx(0.05 + 0.0002 + 0.40)  # 40 bytes back
    port.close()
