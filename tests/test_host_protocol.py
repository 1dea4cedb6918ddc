"""The protocol state machine, driven by tables of real reply strings (no port, no emulator)."""

from __future__ import annotations

import re

import pytest

from fabpore.errors import PrinterError, SafetyError
from fabpore.host.job import Job, Limits, numbered
from fabpore.host.protocol import HostOptions, Protocol, State

MOVES = [f"G1 X{i % 100 + 1} Y{i % 50 + 1} E{i * 0.01:.2f}" for i in range(60)]


def connect(
    lines, caps=("AUTOREPORT_TEMP:0",), first_ok="ok", tags=False, **opts
) -> tuple[Protocol, bytes]:
    """A protocol past the handshake; *tags*: the firmware echoes M118 (tagged syncs)."""
    job = lines if isinstance(lines, Job) else Job(lines)
    p = Protocol(job, options=HostOptions(**opts))
    assert p.start(0.0) == b""
    assert p.feed("start", 0.0) == b"N0 M110 N0*125\n"
    assert p.state is State.HANDSHAKE
    assert p.feed(first_ok, 0.0) == b"M115\n"
    p.receive("FIRMWARE_NAME:Marlin 2.1.2", 0.0)
    for cap in caps:
        p.receive(f"Cap:{cap}", 0.0)
    out = p.feed("ok", 0.0)
    if "AUTOREPORT_TEMP:1" in caps:
        assert out == b"M155 S2\n"
        out = p.feed("ok", 0.0)
    assert out == b"M118 fabpore-hello\n"
    p.receive("fabpore-hello" if tags else 'echo:Unknown command: "M118 fabpore-hello"', 0.0)
    out = p.feed("ok", 0.0)
    assert p.state in (State.PRINTING, State.FINISHING, State.CANCELLING)
    return p, out


def confirm_last(p: Protocol, out: bytes, last: int, t: float) -> bytes:
    """The end-of-job probe in *out*: the next number with a wrong checksum; runs nothing."""
    assert out.startswith(b"N%d M105*" % (last + 1))
    assert out != numbered(last + 1, "M105")
    p.receive(f"Error:checksum mismatch, Last Line: {last}", t)
    p.receive(f"Resend: {last + 1}", t)
    return p.feed("ok", t)


def numbers(data: bytes) -> list[int]:
    return [int(m) for m in re.findall(rb"^N(\d+) ", data, re.M)]


def test_handshake_waits_for_start_or_boot_wait() -> None:
    p = Protocol(Job(["G28"]))
    p.start(0.0)
    assert p.poll(1.0) == b""  # a board that resets on open is still booting
    assert p.poll(2.6) == b"N0 M110 N0*125\n"  # no 'start': send anyway


def test_handshake_autoreport_and_caps() -> None:
    p, out = connect(["G28"], caps=("AUTOREPORT_TEMP:1", "EMERGENCY_PARSER:1"))
    assert p.stats.capabilities == {"AUTOREPORT_TEMP": True, "EMERGENCY_PARSER": True}
    assert out == numbered(1, "G28")


def test_handshake_retries_m110_after_checksum_error() -> None:
    p = Protocol(Job(["G28"]))
    p.start(0.0)
    assert p.feed("start", 0.0) == b"N0 M110 N0*125\n"
    p.receive("Error:checksum mismatch, Last Line: 0", 0.01)
    p.receive("Resend: 1", 0.01)
    assert p.feed("ok", 0.01) == b"N0 M110 N0*125\n"  # the resend's ok is not the M110's
    assert p.feed("ok", 0.02) == b"M115\n"


def test_handshake_gives_up() -> None:
    p = Protocol(Job(["G28"]))
    p.start(0.0)
    p.feed("start", 0.0)
    with pytest.raises(PrinterError, match="no answer to the handshake"):
        for k in range(100):
            p.poll(k * 0.5)


def test_window_by_bytes_and_slots() -> None:
    p, out = connect(MOVES)
    sent = out.split(b"\n")[:-1]
    # without ADVANCED_OK the ring is assumed to hold 1 line (a conservative BUFSIZE of 2),
    # the rest within 127 bytes of RX buffer
    assert len(sent) >= 4
    assert sum(len(s) + 1 for s in sent[1:]) <= 127
    assert sum(len(s) + 1 for s in sent[1:]) + len(numbered(len(sent) + 1, MOVES[len(sent)])) > 127
    assert numbers(out) == list(range(1, len(sent) + 1))
    # oks free room for more lines, in order
    more = p.feed("ok", 0.01) + p.feed("ok", 0.01)
    assert numbers(more)[0] == len(sent) + 1


def test_ping_pong_window() -> None:
    p, out = connect(MOVES, window=1)
    assert numbers(out) == [1]
    assert numbers(p.feed("ok", 0.01)) == [2]


def test_advanced_ok_learns_slots_and_resyncs() -> None:
    p, out = connect(MOVES, first_ok="ok N0 P15 B7")
    assert p.stats.advanced_ok
    first = numbers(out)
    assert len(first) >= 8  # 8 slots learned from B7: 7 in the ring + RX bytes
    # N is believed only where it agrees with the count (a mangled N must not pop lines)
    out = p.feed("ok N5 P15 B7", 0.01)
    assert p.stats.acked == 1
    assert numbers(out)[0] == first[-1] + 1
    p.feed("ok P15 B7", 0.01)  # no N: an unnumbered command's ok, none of ours in flight
    assert p.stats.acked == 1
    p.feed("ok N2 P15 B7", 0.01)
    assert p.stats.acked == 2


def test_advanced_ok_b_learnt_in_the_handshake_only() -> None:
    p, _ = connect(MOVES, first_ok="ok N0 P15 B3")
    before = p.in_flight
    p.feed("ok N1 P15 B9", 0.01)  # a garbled B: the window does not grow
    assert p.in_flight <= before


@pytest.mark.parametrize("with_ok", [True, False], ids=["marlin2.1", "marlin2.0.9"])
def test_resend_and_duplicates(with_ok: bool) -> None:
    p, out = connect(MOVES)
    sent = numbers(out)
    assert len(sent) >= 5
    # line 3 arrived corrupted: lines 4.. in flight will each bounce with the same request
    p.receive("ok", 0.01)  # line 1
    p.receive("ok", 0.01)  # line 2
    p.receive("Error:checksum mismatch, Last Line: 2", 0.01)
    out = p.feed("Resend: 3", 0.01)
    if with_ok:
        out += p.feed("ok", 0.01)
    assert numbers(out)[:1] == [3]
    assert p.stats.resends == 1
    for _ in sent[3:]:
        p.receive("Error:Line Number is not Last Line Number+1, Last Line: 2", 0.02)
        out += p.feed("Resend: 3", 0.02)
        if with_ok:
            out += p.feed("ok", 0.02)
    assert p.stats.resends == 1  # duplicates ignored
    resent = numbers(out)
    assert resent == list(range(3, resent[-1] + 1))  # in order, no repeats


def test_resend_rs_form_and_garbled_number() -> None:
    p, out = connect(MOVES)
    p.receive("ok", 0.01)
    p.receive("Error:checksum mismatch, Last Line: 1", 0.01)
    out = p.feed("rs N2", 0.01)
    assert numbers(out)[0] == 2
    p2, _ = connect(MOVES)
    p2.receive("ok", 0.01)
    p2.receive("Error:checksum mismatch, Last Line: 1", 0.01)
    out = p2.feed("Resend: 9x", 0.01)  # mangled: the error's Last Line + 1 decides
    assert numbers(out)[0] == 2


def test_resend_loop_gives_up() -> None:
    p, _ = connect(MOVES, max_resends=3)
    # every re-sent window bounces line by line; only requests beyond those count
    with pytest.raises(PrinterError, match="keeps asking for line 1"):
        for k in range(200):
            p.receive("Error:checksum mismatch, Last Line: 0", k)
            p.receive("Resend: 1", k)
            p.feed("ok", k)


def test_resend_beyond_history() -> None:
    p, _ = connect(MOVES * 20, history=8)
    t = 0.0
    for _ in range(40):
        t += 0.01
        p.feed("ok", t)
    p.receive("Resend: 2", t)  # once: maybe a garbled number
    assert p.state is State.PRINTING
    with pytest.raises(PrinterError, match="no longer kept"):
        p.receive("Resend: 2", t)
        p.receive("Resend: 2", t)


def test_garbled_ok_keeps_sync() -> None:
    p, out = connect(MOVES)
    n = len(numbers(out))
    out = p.feed("o3", 0.01) + p.feed("0k", 0.01)
    assert numbers(out)[0] == n + 1
    out = p.feed("echo:garbage 3#", 0.01)  # not an ok: nothing more sent
    assert out == b""


@pytest.mark.parametrize(
    "line",
    [
        "Error:Printer halted. kill() called!",
        "Error:Thermal Runaway, system stopped! Heater_ID: 0",
        "Error:MAXTEMP triggered, system stopped! Heater_ID: 0",
        "start",
    ],
)
def test_fatal_stops_at_once(line: str) -> None:
    p, _ = connect(MOVES)
    p.feed("ok", 0.01)
    with pytest.raises(PrinterError) as e:
        p.receive(line, 0.02)
    assert "after line 1" in str(e.value)
    assert line.replace("Error:", "") in str(e.value) or "reset" in str(e.value)
    assert p.state is State.FAILED
    assert p.poll(0.03) == b""
    assert p.feed("ok", 0.04) == b""


def test_timeout_pokes_and_recovers() -> None:
    p, out = connect(MOVES, poke_after=3.0, timeout=10.0)
    out += p.feed("ok", 0.1)
    n = numbers(out)[-1]
    # the other oks are lost: silence, then a poke
    assert p.poll(2.0) == b""
    assert p.poll(3.2) == b"M105\n"
    assert p.stats.timeouts == 1
    assert p.poll(3.3) == b""  # one poke per interval
    out = p.feed("ok T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0", 3.4)
    assert p.stats.hotend == (20.0, 0.0)
    # the poke's answer proved every line before it read: the window is free again
    assert numbers(out)[0] == n + 1
    assert p.in_flight == len(numbers(out))


def test_barrier_after_lost_oks() -> None:
    p, out = connect(MOVES[:3])
    assert numbers(out) == [1, 2, 3]
    assert p.feed("ok", 0.1) == b"M105\n"  # job sent: barrier
    out = p.feed("ok T:20.0 /0.0 B:20.0 /0.0", 0.2)  # the oks of 2 and 3 were lost
    assert p.state is State.FINISHING  # read, but is line 3 there? (an RX flush loses lines)
    confirm_last(p, out, 3, 0.3)
    assert p.state is State.DONE


def test_probe_finds_a_lost_last_line() -> None:
    p, out = connect(MOVES[:3])
    p.feed("ok", 0.1)
    p.feed("ok", 0.1)
    out = p.feed("ok T:20.0 /0.0 B:20.0 /0.0", 0.2)
    assert out.startswith(b"N4 M105*")
    # line 3 was flushed: the firmware stopped at 2
    p.receive("Error:Line Number is not Last Line Number+1, Last Line: 2", 0.3)
    out = p.feed("Resend: 3", 0.3) + p.feed("ok", 0.3)
    assert numbers(out) == [3]
    assert p.state is State.FINISHING


def test_busy_keeps_alive_then_timeout() -> None:
    p, _ = connect(["G28", *MOVES], poke_after=3.0, timeout=5.0, long_timeout=60.0)
    t = 0.0
    for _ in range(20):
        t += 2.0
        p.receive("echo:busy: processing", t)
        assert p.poll(t) == b""  # busy: no poke, no timeout
    # silence during a long command: pokes, but the long timeout applies
    assert p.poll(t + 3.5) == b"M105\n"
    p.poll(t + 30.0)
    with pytest.raises(PrinterError, match="no answer from the printer for 6"):
        p.poll(t + 61.0)


def test_silence_fails_cleanly() -> None:
    p, _ = connect(MOVES, poke_after=1.0, timeout=4.0)
    p.poll(1.5)
    with pytest.raises(PrinterError, match="no answer from the printer"):
        p.poll(4.5)
    assert p.state is State.FAILED


def test_finishes_only_after_barrier() -> None:
    p, out = connect(["G1 X1", "G1 X2"])
    assert numbers(out) == [1, 2]
    assert p.feed("ok", 0.1) == b"M105\n"  # barrier, pipelined
    assert p.feed("ok", 0.1) == b""
    assert p.state is State.FINISHING
    out = p.feed("ok T:20.0 /0.0 B:20.0 /0.0", 0.2)
    assert p.state is State.FINISHING
    confirm_last(p, out, 2, 0.3)
    assert p.state is State.DONE
    assert p.stats.probes == 1


def test_advanced_ok_needs_no_probe() -> None:
    p, _ = connect(["G1 X1", "G1 X2"], first_ok="ok N0 P15 B3")
    assert p.feed("ok N1 P15 B3", 0.1) == b"M105\n"
    p.feed("ok N2 P15 B3", 0.1)
    p.feed("ok T:20.0 /0.0 B:20.0 /0.0", 0.2)
    assert p.state is State.DONE and p.stats.probes == 0


def test_cancel_sends_safe_shutdown() -> None:
    lim = Limits((220.0, 220.0, 250.0), 275.0, 110.0)
    p, out = connect(Job(["M104 S200", "M109 S200", "G1 Z5", "G1 X1", *MOVES], limits=lim))
    assert numbers(out)[:4] == [1, 2, 3, 4]
    p.feed("ok", 0.1)  # M104
    assert p.waiting_for_heat
    p.cancel(0.2)
    out = p.poll(0.2)
    assert out == b"M108\n"  # break the heating wait first, jumping the queue
    t, last, pending = 0.2, 0, [b"M108"]
    for k in range(4):  # the job lines already in flight
        pending.append(b"N%d" % (k + 2))
    sent = out
    while p.state is State.CANCELLING and t < 100:
        t += 0.1
        # a tiny firmware: one reply for the oldest pending line
        if pending:
            line = pending.pop(0)
            m = re.match(rb"N(\d+) (M110 N(\d+))?", line)
            if line == b"M105":
                out = p.feed("ok T:20 /0 B:20 /0", t)
            elif line.startswith(b"N%d M105*" % (last + 1)):  # the probe
                p.receive(f"Error:checksum mismatch, Last Line: {last}", t)
                p.receive(f"Resend: {last + 1}", t)
                out = p.feed("ok", t)
            elif m and m.group(2):
                last = int(m.group(3))
                out = p.feed("ok", t)
            elif m and int(m.group(1)) <= last:
                p.receive(f"Error:Line Number is not Last Line Number+1, Last Line: {last}", t)
                p.receive(f"Resend: {last + 1}", t)
                out = p.feed("ok", t)
            else:
                last = int(m.group(1)) if m else last
                out = p.feed("ok", t)
        else:
            out = p.poll(t)
        sent += out
        pending += [x for x in out.split(b"\n") if x]
    assert p.state is State.CANCELLED
    text = sent.decode()
    assert text.startswith("M108\n")
    # numbered lines only (the probe has a wrong checksum on purpose)
    cmds = [m.group(1) for m in re.finditer(r"^N\d+ (.*)\*\d+$", text, re.M)]
    assert cmds == [
        f"M110 N{numbers(sent)[0]}",  # no job line after the cancel
        "M104 S0",
        "M140 S0",
        "M107",
        "G91",
        "G1 Z10.000 F600",
        "G90",
        "G1 X0 Y220 F3000",
        "M84",
        "M105",  # the probe
    ]


def test_refused_line_stops_before_sending_it() -> None:
    def check(cmd: str) -> None:
        if cmd == "G1 X999":
            raise SafetyError("line", "X 999 is beyond the build volume")

    p, out = connect(Job(["G1 X1", "G1 X999", "G1 X2"], check=check))
    assert b"X999" not in out and b"X2" not in out
    assert isinstance(p.failure, SafetyError)
    assert "line 2" in str(p.failure)
    assert p.state is State.CANCELLING


def test_resume_numbers_continue_from_line() -> None:
    lines = ["M140 S60", "M104 S200", "G1 Z0.2 F600", "G1 X1 E1", "G1 X2 E2", "G1 X3 E3"]
    job = Job(lines, limits=Limits((220.0, 220.0, 250.0), 275.0, 110.0))
    job.skip_to(5)
    from fabpore.host.job import resume_commands

    resume = resume_commands(job.state, job.limits)
    assert resume[:4] == ["M140 S60", "M104 S200", "M190 S60", "M109 S200"]
    assert "G28 X Y" in resume and "G92 Z0.200" in resume and "G92 E1.00000" in resume
    p = Protocol(job, resume=resume)
    p.start(0.0)
    p.feed("start", 0.0)
    p.feed("ok", 0.0)
    p.receive("FIRMWARE_NAME:Marlin", 0.0)
    assert p.feed("ok", 0.0) == b"M118 fabpore-hello\n"
    p.receive("fabpore-hello", 0.0)
    out = p.feed("ok", 0.0)
    t = 0.0
    while p.state is State.PRINTING:
        t += 0.1
        out += p.feed("ok", t)
    text = out.decode()
    assert "M110 N4*" in text
    assert numbered(5, "G1 X2 E2") in out and numbered(6, "G1 X3 E3") in out
    assert b"X1 E1" not in out


def test_tagged_sync_resyncs_exactly() -> None:
    p, out = connect(MOVES, tags=True, poke_after=3.0)
    out += p.feed("ok", 0.1)  # the other oks are lost
    n = numbers(out)[-1]
    assert p.poll(3.2) == b"M118 fabpore-sync 0-0\n"
    p.receive("fabpore-sync 0-0", 3.3)  # every line before the sync has been processed
    assert p.in_flight == 1  # the sync itself, until its ok
    out = p.feed("ok", 3.3)
    assert numbers(out)[0] == n + 1


def test_tagged_barrier_and_garbled_tags() -> None:
    p, out = connect(MOVES[:2], tags=True)
    assert numbers(out) == [1, 2]
    assert p.feed("ok", 0.1) == b"M118 fabpore-sync 0-0\n"
    p.feed("fabpore-sync 0-8", 0.2)  # garbled: not a proof
    p.feed("fabpore-sync 1-1", 0.2)  # not sent yet: ignored
    assert p.state is State.FINISHING
    out = p.feed("fabpore-sync 0-0", 0.2)
    assert p.state is State.FINISHING
    confirm_last(p, out, 2, 0.3)
    assert p.state is State.DONE


def test_after_a_rewind_one_line_at_a_time_until_acknowledged() -> None:
    p, out = connect(MOVES)
    assert len(numbers(out)) >= 5
    p.receive("ok", 0.01)
    p.receive("Error:checksum mismatch, Last Line: 1", 0.01)
    out = p.feed("Resend: 2", 0.01) + p.feed("ok", 0.01)
    assert numbers(out) == [2]  # lines still in transit will bounce: re-send one line only
    out = p.feed("ok", 0.02)  # line 2 is acknowledged: the window opens again
    assert len(numbers(out)) >= 3 and numbers(out)[0] == 3


def test_nothing_numbered_follows_an_m110_until_its_ok() -> None:
    job = Job(["G1 X1", "G1 X2", "G1 X3", "G1 X4"])
    job.skip_to(3)
    p = Protocol(job, resume=["G28 X Y"])
    p.start(0.0)
    p.feed("start", 0.0)
    p.feed("ok", 0.0)
    p.receive("FIRMWARE_NAME:Marlin", 0.0)
    p.feed("ok", 0.0)
    p.receive("fabpore-hello", 0.0)
    out = p.feed("ok", 0.0)
    assert out == numbered(1, "G28 X Y") + numbered(2, "M110 N2")
    assert p.feed("ok", 0.1) == b""  # G28's ok: the M110 has not run yet
    assert p.feed("ok", 0.2) == numbered(3, "G1 X3") + numbered(4, "G1 X4")


def test_start_during_the_handshake_restarts_it() -> None:
    p = Protocol(Job(["G28"]))
    p.start(0.0)
    assert p.feed("start", 0.0) == b"N0 M110 N0*125\n"
    assert p.feed("start", 0.5) == b"N0 M110 N0*125\n"  # it reset again: begin again
