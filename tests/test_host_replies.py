"""Reply parsers, from tables of real Marlin strings (and garbled ones)."""

from __future__ import annotations

import pytest

from fabpore.host.job import checksum, numbered, strip_command
from fabpore.host.replies import (
    Kind,
    classify,
    is_fatal,
    parse_capability,
    parse_last_line,
    parse_resend,
    parse_temperatures,
)

KINDS = [
    ("ok", Kind.OK),
    ("ok N6659 P15 B3", Kind.OK),
    ("ok P15 B3", Kind.OK),
    ("ok T:21.30 /0.00 B:21.10 /0.00 @:0 B@:0", Kind.OK),
    ("ok T:0", Kind.OK),
    ("o3 N23153 P63 B7", Kind.OK),  # garbled ok (aegean-odyssey#103)
    ("0k", Kind.OK),
    ("o", Kind.OK),
    (" k", Kind.OK),
    ("//action:pause", Kind.ACTION),  # HOST_ACTION_COMMANDS: the printer's buttons
    ("// action:paused", Kind.ACTION),  # Prusa's firmware spells it with a space
    ("//action:cancel", Kind.ACTION),
    ("Resend: 42", Kind.RESEND),
    ("Resend:42", Kind.RESEND),
    ("rs N42", Kind.RESEND),
    ("rs 42", Kind.RESEND),
    ("Re3end: 42", Kind.RESEND),
    ("Error:checksum mismatch, Last Line: 41", Kind.LINE_ERROR),
    ("Error:Line Number is not Last Line Number+1, Last Line: 41", Kind.LINE_ERROR),
    ("Error:No Checksum with line number, Last Line: 41", Kind.LINE_ERROR),
    ("Error:Printer halted. kill() called!", Kind.FATAL),
    ("Error:Thermal Runaway, system stopped! Heater_ID: 0", Kind.FATAL),
    ("Error:MAXTEMP triggered, system stopped! Heater_ID: bed", Kind.FATAL),
    ("Error:MINTEMP triggered, system stopped! Heater_ID: 0", Kind.FATAL),
    ("Error:Heating failed, system stopped! Heater_ID: 0", Kind.FATAL),
    (
        "Printer stopped due to errors. Fix the error and use M999 to restart. "
        "(Temperature is reset. Set it after restarting)",
        Kind.FATAL,
    ),
    ("!! kill()", Kind.FATAL),
    ("echo:busy: processing", Kind.BUSY),
    ("echo:busy: paused for user", Kind.BUSY),
    (" T:21.30 /0.00 B:21.10 /0.00 @:0 B@:0", Kind.TEMPS),
    (" T:190.51 /210.00 B:60.02 /60.00 @:127 B@:0 W:?", Kind.TEMPS),
    ("start", Kind.START),
    ("Cap:AUTOREPORT_TEMP:1", Kind.CAP),
    (
        "FIRMWARE_NAME:Marlin 2.1.2 (Jan  1 2024 00:00:00) SOURCE_CODE_URL:github.com/"
        "MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:3D Printer EXTRUDER_COUNT:1",
        Kind.FIRMWARE,
    ),
    ("wait", Kind.WAIT),
    ('echo:Unknown command: "M9999"', Kind.OTHER),
    ("echo:SD card ok", Kind.OTHER),
    ("Error:Bad thing", Kind.ERROR),
    (" External Reset", Kind.OTHER),
    ("Marlin 2.1.2", Kind.OTHER),
    ("", Kind.OTHER),
    ("okay then", Kind.OTHER),
]


@pytest.mark.parametrize(("line", "kind"), KINDS)
def test_classify(line: str, kind: Kind) -> None:
    assert classify(line).kind is kind


@pytest.mark.parametrize(
    ("line", "n", "p", "b"),
    [
        ("ok", None, None, None),
        ("ok N6659 P15 B3", 6659, 15, 3),
        ("ok P15 B3", None, 15, 3),
        ("o3 N23153 P63 B7", 23153, 63, 7),
        ("ok N23x53 P15 B3", None, 15, 3),  # mangled digits: N unreadable, not wrong
    ],
)
def test_advanced_ok(line: str, n: int | None, p: int | None, b: int | None) -> None:
    r = classify(line)
    assert (r.number, r.planner, r.slots) == (n, p, b)


@pytest.mark.parametrize(
    ("line", "n"),
    [
        ("Resend: 42", 42),
        ("Resend:42", 42),
        ("Resend: N42", 42),
        ("Resend: N:42", 42),
        ("rs N42", 42),
        ("rs 42", 42),
        ("resend 7", 7),
        ("Resend: 4x2", None),
        ("Resend: ", None),
        ("Re3end: 42", 42),
    ],
)
def test_parse_resend(line: str, n: int | None) -> None:
    assert parse_resend(line) == n


@pytest.mark.parametrize(
    ("line", "n"),
    [
        ("Error:checksum mismatch, Last Line: 41", 41),
        ("Error:Line Number is not Last Line Number+1, Last Line: 0", 0),
        ("Error:No Checksum with line number, Last Line: 12345", 12345),
        ("Error:checksum mismatch, Last Lin3: 41", None),
    ],
)
def test_parse_last_line(line: str, n: int | None) -> None:
    assert parse_last_line(line) == n


def test_temperatures() -> None:
    t = parse_temperatures(" T:21.30 /0.00 B:21.10 /0.00 @:0 B@:0")
    assert t == {"T": (21.3, 0.0), "B": (21.1, 0.0)}
    t = parse_temperatures("ok T:190.51 /210.00 B:60.02 /60.00 @:127 B@:0 W:?")
    assert t == {"T": (190.51, 210.0), "B": (60.02, 60.0)}
    assert parse_temperatures("ok T:0") == {"T": (0.0, None)}
    t = parse_temperatures(" T0:200.0 /200.0 T1:25.0 /0.0 B:60.0 /60.0 @0:50 @1:0")
    assert t["T0"] == (200.0, 200.0) and t["T1"] == (25.0, 0.0)
    assert parse_temperatures("garbage") == {}


def test_capability() -> None:
    assert parse_capability("Cap:AUTOREPORT_TEMP:1") == ("AUTOREPORT_TEMP", True)
    assert parse_capability("Cap:EMERGENCY_PARSER:0") == ("EMERGENCY_PARSER", False)
    assert parse_capability("Cap:BROKEN") is None
    assert parse_capability("Cap:X:2") is None


def test_fatal() -> None:
    assert is_fatal("echo:M112 Shutdown") is False
    assert is_fatal("Error:Printer halted. kill() called!")
    assert not is_fatal("echo:busy: processing")


@pytest.mark.parametrize(
    ("raw", "cmd"),
    [
        ("G1 X10 Y10 ; move", "G1 X10 Y10"),
        ("   G28   ", "G28"),
        (";LAYER:3", ""),
        ("", ""),
        ("M104 S200;comment", "M104 S200"),
    ],
)
def test_strip_command(raw: str, cmd: str) -> None:
    assert strip_command(raw) == cmd


def test_numbered_and_checksum() -> None:
    assert numbered(0, "M110 N0") == b"N0 M110 N0*125\n"
    # OctoPrint's observed wire: N1 G28*18, N2 G1 X10 Y10 F3000*78
    assert numbered(1, "G28") == b"N1 G28*18\n"
    assert numbered(2, "G1 X10 Y10 F3000") == b"N2 G1 X10 Y10 F3000*78\n"
    assert numbered(4, "G1 X20 Y20 E2") == b"N4 G1 X20 Y20 E2*122\n"
    assert numbered(1, "M115") == b"N1 M115*39\n"
    assert checksum(b"") == 0


@pytest.mark.parametrize(
    "module", ["fabpore.host.replies", "fabpore.host.job", "fabpore.host.protocol"]
)
def test_docstring_examples(module: str) -> None:
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0
