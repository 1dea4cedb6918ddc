"""M0/M1: the printer waits for its user; the emulator as Marlin does, print-now's Continue.

Marlin's ``M0``/``M1`` let the moves run out, then wait (``echo:busy: paused for user``) until
the user presses Continue, the emergency parser takes an ``M108``, or its ``S``/``P`` elapses;
with ``HOST_PROMPT_SUPPORT`` the host is asked first (``//action:prompt_begin M0 Stop``).
"""

from __future__ import annotations

import io

import pytest
import serial
from test_emulator import booted

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.host import Job, Limits, stream
from fabpore.host.console import Console
from fabpore.host.progress import status_line

LIMITS = Limits((220.0, 220.0, 250.0), 275.0, 110.0)


def replies(cfg: dict, text: str, later=(), until: float = 30.0) -> list[tuple[float, bytes]]:
    """The firmware's (time, line) replies to *text*, with *later* (time, bytes) sent then."""
    fw = booted(**cfg)
    t0 = fw.now
    fw.receive(text.encode(), t0)
    for at, data in later:
        fw.run_until(t0 + at)
        fw.receive(data, t0 + at)
    fw.run_until(t0 + until)
    return [(round(t - t0, 3), line.rstrip(b"\n")) for t, line in fw.out]


def oks(out) -> list[float]:
    return [t for t, line in out if line == b"ok"]


def test_m0_waits_after_the_moves_until_m108() -> None:
    # G1 X100 at 100 mm/s takes about a second; M0 then waits; M108 at 8 s goes on
    out = replies({}, "G1 X100 F6000\nM0\nG1 X0\n", [(8.0, b"M108\n")])
    assert [line for _, line in out].count(b"echo:busy: paused for user") == 3  # 2, 4, 6 s
    assert oks(out)[:2] == [0.0, 8.0]  # the G1's when queued, the M0's at the M108


def test_m108_while_the_moves_run_is_lost() -> None:
    # Marlin's wait_for_user is set when the wait begins: an M108 before then does nothing
    out = replies({}, "G1 X200 F600\nM0\n", [(2.0, b"M108\n"), (25.0, b"M108\n")])
    assert oks(out)[1] == 25.0


def test_s_and_p_limit_the_wait_and_the_emulated_user_presses() -> None:
    assert 4.0 < oks(replies({}, "G1 X100 F6000\nM0 S3\n"))[1] < 4.3
    assert oks(replies({}, "M1 P1500\n"))[0] == pytest.approx(1.5, abs=0.01)
    assert oks(replies({"user_continue": 4.0}, "M0\n"))[0] == pytest.approx(4.0, abs=0.01)
    assert oks(replies({}, "M0\n", until=60.0)) == []  # nobody: it waits


def test_host_prompts() -> None:
    out = [line for _, line in replies({"prompts": True}, "M1\n", [(1.0, b"M108\n")])]
    assert out[:4] == [
        b"//action:prompt_end",
        b"//action:prompt_begin M1 Stop",
        b"//action:prompt_button Continue",
        b"//action:prompt_show",
    ]
    assert replies({}, "M0 S1\n")[0][1] != b"//action:prompt_end"  # off by default
    # asked once the moves have run out (Marlin's planner.synchronize() comes first)
    out = replies({"prompts": True}, "G1 X100 F6000\nM0 S1\n")
    asked = next(t for t, line in out if line.startswith(b"//action:prompt_begin"))
    assert 1.0 < asked < 1.3 and oks(out)[1] == pytest.approx(asked + 1.0, abs=0.01)


JOB = ["G28", "G1 Z5 F600", "G1 X10 Y10 F3000", "M0", "G1 X50 Y50", "M400"]


@pytest.mark.parametrize("query", ["", "prompts=1", "advanced_ok=1&noise_in=0.01&seed=3"])
def test_print_now_continues_a_waiting_printer(query) -> None:
    port = serial.serial_for_url(f"marlinsim://?{query}", timeout=0.05)
    seen: list[str] = []
    lines: list[str] = []

    def hook(protocol, now) -> None:
        if protocol.waiting_for_user is not None and not seen:
            seen.append(protocol.waiting_for_user)
            lines.append(status_line(protocol, now))
            console.protocol = protocol
            assert console.handle("continue").startswith("sent M108")

    job = Job(JOB, limits=LIMITS)
    console = Console(job, [], stream=io.StringIO(), tty=False)
    try:
        summary = stream(job, port=port, progress=hook)
        executed = [c for n, c in port.executed if n is not None and n >= 1]
    finally:
        port.close()
    assert executed == JOB and summary.lines == len(JOB)
    assert seen == (["M0 Stop"] if "prompts" in query else [""])
    assert "the printer waits for you" in lines[0]


def test_the_console_s_continue_before_the_print() -> None:
    console = Console(Job(JOB), [], stream=io.StringIO(), tty=False)
    assert console.handle("continue") == "the print has not started"
