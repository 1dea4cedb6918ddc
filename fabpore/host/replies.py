"""Parsers for Marlin's reply lines: small pure functions, tested from tables of real strings.

Replies carry no checksum, so a noisy link can garble them (``o3`` for ``ok``, mangled digits in
``Resend:``). The parsers here are deliberately tolerant where a wrong guess is cheap and strict
where it is not: a garbled ``ok`` is still an ``ok``, and a resend number that cannot be read is
``None`` so that the protocol falls back on the error line's ``Last Line``.

Strings follow Marlin 2.1 ``src/core/language.h`` ("Don't change these strings because serial
hosts look for them").
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass


class Kind(enum.Enum):
    """What a reply line means to the host."""

    OK = "ok"  #: a command was processed (``ok``, ``ok N5 P15 B3``, ``ok T:…``)
    RESEND = "resend"  #: ``Resend: 42`` / ``rs N42``
    LINE_ERROR = "line_error"  #: checksum / line-number error; a resend follows
    FATAL = "fatal"  #: kill, thermal runaway, MAXTEMP …: the printer has halted
    BUSY = "busy"  #: ``echo:busy: processing`` keepalive
    TEMPS = "temps"  #: a temperature report without ``ok`` (auto-report or heating wait)
    START = "start"  #: the board (re)booted
    CAP = "cap"  #: ``Cap:NAME:1``
    FIRMWARE = "firmware"  #: ``FIRMWARE_NAME:Marlin …``
    WAIT = "wait"  #: ``wait`` (NO_TIMEOUTS idle marker)
    ACTION = "action"  #: ``//action:pause`` … (HOST_ACTION_COMMANDS): the printer's own buttons
    ERROR = "error"  #: another ``Error:`` line (reported, not fatal)
    OTHER = "other"  #: echo lines, banners, garbage


@dataclass(frozen=True, slots=True)
class Reply:
    """One classified reply line.

    Attributes
    ----------
    kind
        What the line means.
    text
        The line, stripped.
    number
        ``ok N<n>``'s n, a resend's line number, or a line error's ``Last Line``; else ``None``.
    planner, slots
        ADVANCED_OK's ``P`` (free planner blocks) and ``B`` (free command slots), or ``None``.
    temps
        ``{sensor: (current, target or None)}`` for ``ok T:…`` and temperature reports.
    """

    kind: Kind
    text: str
    number: int | None = None
    planner: int | None = None
    slots: int | None = None
    temps: dict[str, tuple[float, float | None]] | None = None


_FATAL_WORDS = (
    "kill() called",
    "printer halted",
    "thermal runaway",
    "maxtemp",
    "mintemp",
    "heating failed",
    "system stopped",
    "printer stopped due to errors",
    "kill caused",
    "emergency stop",
)
_TEMP_RE = re.compile(r"(?<![@\w])([TBCPLMR]\d?):\s*(-?\d+(?:\.\d*)?)(?:\s*/\s*(-?\d+(?:\.\d*)?))?")
_INT_RE = re.compile(r"\d+")
_LAST_LINE_RE = re.compile(r"Last Line:?\s*(\d+)", re.IGNORECASE)
_ADV_RE = re.compile(r"\b([NPB])(\d+)\b")

OK = Reply(Kind.OK, "ok")


def parse_temperatures(line: str) -> dict[str, tuple[float, float | None]]:
    """Sensors of a temperature report: ``" T:21.30 /0.00 B:21.10 /0.00 @:0 B@:0"``.

    Returns ``{"T": (21.3, 0.0), "B": (21.1, 0.0)}``; power (``@:``, ``B@:``) and the
    heating-wait ``W:`` are left out. An unreadable report gives ``{}``.
    """
    out: dict[str, tuple[float, float | None]] = {}
    for name, cur, target in _TEMP_RE.findall(line):
        try:
            out[name] = (float(cur), float(target) if target else None)
        except ValueError:
            continue
    return out


def parse_resend(line: str) -> int | None:
    """The line number of a resend request (``Resend: 42``, ``Resend:42``, ``rs N42``, ``rs 42``).

    ``None`` when the number cannot be read (a garbled reply).
    """
    low = line.lower()
    if low.startswith("resend"):
        rest = line[6:]
    elif low.startswith("rs"):
        rest = line[2:]
    else:
        rest = line[line.find(":") + 1 :] if ":" in line else ""
    rest = rest.strip().lstrip(":").strip()
    if rest[:1] in ("N", "n"):
        rest = rest[1:].lstrip(":")
    m = _INT_RE.match(rest.strip())
    if m is None or m.end() != len(rest.strip()):
        return None
    return int(m.group())


def parse_last_line(line: str) -> int | None:
    """``Last Line`` of a line error (``Error:checksum mismatch, Last Line: 41`` → 41)."""
    m = _LAST_LINE_RE.search(line)
    return int(m.group(1)) if m else None


def parse_capability(line: str) -> tuple[str, bool] | None:
    """``Cap:AUTOREPORT_TEMP:1`` → ``("AUTOREPORT_TEMP", True)``; ``None`` if malformed."""
    parts = line.split(":")
    if len(parts) != 3 or parts[0] != "Cap" or parts[2] not in ("0", "1"):
        return None
    return parts[1], parts[2] == "1"


def _near(word: str, target: str) -> bool:
    """Same length and at most one character different."""
    if len(word) != len(target):
        return False
    return sum(a != b for a, b in zip(word, target, strict=True)) <= 1


def _parse_ok(line: str) -> Reply | None:
    head, _, rest = line.partition(" ")
    if head != "ok" and not (head in ("o", "k") or _near(head, "ok")):
        return None
    if head != "ok" and rest and not (("T:" in rest) or _ADV_RE.search(rest)):
        return None  # e.g. "o" or "k" followed by unrelated words: not an ok
    if not rest:
        return OK
    if "T:" in rest:
        return Reply(Kind.OK, line, temps=parse_temperatures(rest))
    number = planner = slots = None
    for word in rest.split():
        key, digits = word[:1], word[1:]
        if not digits.isdigit():
            continue
        if key == "N":
            number = int(digits)
        elif key == "P":
            planner = int(digits)
        elif key == "B":
            slots = int(digits)
    return Reply(Kind.OK, line, number=number, planner=planner, slots=slots)


def is_fatal(line: str) -> bool:
    """True for the firmware's halt messages (kill, thermal runaway, MAXTEMP, MINTEMP …)."""
    low = line.lower()
    if low.startswith(("!!", "fatal:")):
        return True
    return any(word in low for word in _FATAL_WORDS)


def classify(line: str) -> Reply:
    """Classify one reply line (without its newline).

    Examples
    --------
    >>> classify("ok N12 P15 B3").slots
    3
    >>> classify("Resend: 42").number
    42
    """
    text = line.strip()
    if text == "ok":
        return OK
    if not text:
        return Reply(Kind.OTHER, text)
    ok = _parse_ok(text)
    if ok is not None:
        return ok
    low = text.lower()
    if low.startswith(("resend", "rs ", "rs:")) or (
        len(text) > 7 and _near(low[:6], "resend") and text[6] == ":"
    ):
        return Reply(Kind.RESEND, text, number=parse_resend(text))
    if text == "start":
        return Reply(Kind.START, text)
    if is_fatal(text):
        return Reply(Kind.FATAL, text)
    if text.startswith(("//action:", "// action:")):
        return Reply(Kind.ACTION, text)
    if low.startswith(("echo:busy", "busy:")):
        return Reply(Kind.BUSY, text)
    if low.startswith("error"):
        if "last line" in low or "checksum" in low or "line number" in low:
            return Reply(Kind.LINE_ERROR, text, number=parse_last_line(text))
        return Reply(Kind.ERROR, text)
    if text.startswith("Cap:"):
        return Reply(Kind.CAP, text)
    if text.startswith("FIRMWARE_NAME:"):
        return Reply(Kind.FIRMWARE, text)
    if text == "wait":
        return Reply(Kind.WAIT, text)
    if text.startswith(("T:", "B:", "T0:")) and "/" in text:
        return Reply(Kind.TEMPS, text, temps=parse_temperatures(text))
    return Reply(Kind.OTHER, text)
