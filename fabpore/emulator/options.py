"""Emulator options: one frozen dataclass parsed from a ``marlinsim://`` query or CLI flags.

The same table (``OPTIONS``) drives the URL handler, ``fabpore emulate`` and the docs, so the
three never drift apart. Every value is checked; an unknown option or a bad value raises
:class:`OptionError` (an :class:`~fabpore.errors.InputError`) naming the option.
"""

from __future__ import annotations

import math
import urllib.parse
from dataclasses import dataclass, field, fields
from typing import Any

from fabpore.errors import InputError

FAULT_KINDS = ("kill", "thermal", "disconnect", "stall", "pause", "cancel")


class OptionError(InputError):
    """A bad emulator option or URL.

    ``where``/``what`` read well after the ``emulate`` command's flags
    (``marlinsim option 'baud': '-5': must be >= 0``); :attr:`in_url` is the same, naming the
    option once, for a message that starts with the URL itself.

    Attributes
    ----------
    option : str or None
        The option at fault (``None``: the URL as a whole, or an unknown option).
    """

    def __init__(self, where: str, what: str, *, option: str | None = None) -> None:
        super().__init__(where, what)
        self.option = option

    @property
    def in_url(self) -> str:
        """What is wrong, for a message that names the URL: ``option 'baud': '-5': …``."""
        return self.what if self.option is None else f"option {self.option!r}: {self.what}"


@dataclass(frozen=True)
class Fault:
    """A scheduled fault: fires when the firmware is about to execute its ``line``-th command.

    ``kind`` is one of ``kill``, ``thermal``, ``disconnect``, ``stall``, ``pause`` (the
    printer's Pause button: ``//action:pause``, then ``//action:resume`` after ``seconds``)
    and ``cancel`` (its Stop button: ``//action:cancel``); ``seconds`` is the length of a
    stall or a pause (0 for the others).
    """

    kind: str
    line: int
    seconds: float = 0.0

    def __str__(self) -> str:
        timed = self.kind in ("stall", "pause")
        return f"{self.kind}@{self.line}" + (f":{self.seconds:g}" if timed else "")


@dataclass(frozen=True)
class EmulatorOptions:
    """Every ``marlinsim://`` option with its default (see :data:`OPTIONS` for the meaning)."""

    clock: str = "virtual"
    baud: int = 250000
    latency: float = 0.0
    bufsize: int = 4
    rx: int = 128
    planner: int = 16
    advanced_ok: bool = False
    resend_ok: bool = True
    noise_in: float = 0.0
    noise_out: float = 0.0
    drop_ok: float = 0.0
    spurious_resend: float = 0.0
    busy: float = 0.0
    busy_time: float = 5.0
    fault: tuple[Fault, ...] = field(default=())
    seed: int = 0
    log: str | None = None
    boot: float = 0.0
    cmd_time: float = 0.0002
    junction_deviation: float = 0.013
    arcs: bool = True
    progress: bool = False
    cancel_objects: bool = False
    prompts: bool = False
    user_continue: float = 0.0


#: option name → (kind, help). Kinds: int>=0, int>=1, int>=2, float>=0, prob, bool, clock,
#: faults, path.
OPTIONS: dict[str, tuple[str, str]] = {
    "clock": ("clock", "virtual (simulated time, as fast as the CPU) or real"),
    "baud": ("int>=0", "link speed, 8N1 (10 bits a byte); 0 = no wire limit"),
    "latency": ("float>=0", "one-way delay in seconds added to each direction"),
    "bufsize": ("int>=2", "command slots (Marlin BUFSIZE)"),
    "rx": ("int>=2", "RX buffer bytes (RX_BUFFER_SIZE; holds rx-1, excess bytes are dropped)"),
    "planner": ("int>=2", "planner blocks (BLOCK_BUFFER_SIZE; holds planner-1 moves)"),
    "advanced_ok": ("bool", "1 = 'ok N<n> P<p> B<b>' (ADVANCED_OK)"),
    "resend_ok": ("bool", "1 = Marlin 2.1 ('Resend:' then 'ok'); 0 = 2.0.9 (no 'ok')"),
    "noise_in": ("prob", "chance that a received line is corrupted (a bit flipped or a byte lost)"),
    "noise_out": ("prob", "chance that a reply line is garbled (e.g. 'o3' for 'ok')"),
    "drop_ok": ("prob", "chance that an 'ok' is lost"),
    "spurious_resend": (
        "prob",
        "chance that a correct numbered line is refused as a checksum mismatch",
    ),
    "busy": ("prob", "chance that a command runs into a busy burst ('echo:busy: processing')"),
    "busy_time": ("float>=0", "length in seconds of a busy burst"),
    "fault": (
        "faults",
        "kill@L, thermal@L, disconnect@L, stall@L:S, pause@L:S (the printer's Pause button, "
        "resumed S s later), cancel@L (its Stop button) (comma-separated, several allowed): "
        "when the firmware is about to execute its L-th command",
    ),
    "seed": ("int>=0", "seed of every random choice"),
    "log": ("path", "file that receives each executed command, one a line (written on close)"),
    "boot": ("float>=0", "seconds from open to 'start'; bytes arriving earlier are lost"),
    "cmd_time": ("float>=0", "firmware time to parse and plan one command, seconds"),
    "junction_deviation": (
        "float>=0",
        "mm (Marlin's default 0.013, M205 J); 0 = a CLASSIC_JERK build (jerks 10, 10, 0.3, 5)",
    ),
    "arcs": (
        "bool",
        "1 = ARC_SUPPORT (G2/G3 cut into segments of at most 1 mm, Marlin 2.1's default); "
        "0 = a build without it (G2/G3 are unknown commands)",
    ),
    "progress": (
        "bool",
        "1 = SET_PROGRESS_MANUALLY (M73 P… R… taken, as Prusa's firmware does); 0 = Marlin 2.1's "
        "default (M73 is an unknown command)",
    ),
    "cancel_objects": (
        "bool",
        "1 = CANCEL_OBJECTS (M486 T/S/C/P/U taken; a cancelled object's moves move nothing "
        "and extrude nothing); 0 = Marlin 2.1's default (M486 is an unknown command)",
    ),
    "prompts": (
        "bool",
        "1 = HOST_PROMPT_SUPPORT (M0/M1 ask the host: //action:prompt_begin M0 Stop, a "
        "Continue button, prompt_show); 0 = Marlin 2.1's default",
    ),
    "user_continue": (
        "float>=0",
        "seconds after an M0/M1 starts waiting that the printer's user presses Continue; "
        "0 = nobody (M108, or the command's own S/P, ends the wait)",
    ),
}

_BOOL = {"1": True, "0": False, "true": True, "false": False, "yes": True, "no": False}


def parse_faults(text: str, *, where: str = "fault") -> tuple[Fault, ...]:
    """Parse ``kill@5,stall@10:2.5`` into faults.

    Examples
    --------
    >>> parse_faults("kill@5,stall@10:2.5")
    (Fault(kind='kill', line=5, seconds=0.0), Fault(kind='stall', line=10, seconds=2.5))
    """
    out: list[Fault] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        kind, at, rest = item.partition("@")
        if not at or kind not in FAULT_KINDS:
            raise InputError(
                where,
                f"{item!r} is not a fault; expected kill@L, thermal@L, disconnect@L, "
                "stall@L:S, pause@L:S or cancel@L",
            )
        line_s, colon, secs_s = rest.partition(":")
        try:
            line = int(line_s)
        except ValueError:
            raise InputError(where, f"{item!r}: line {line_s!r} is not an integer") from None
        if line < 1:
            raise InputError(where, f"{item!r}: line must be >= 1")
        seconds = 0.0
        if kind in ("stall", "pause"):
            try:
                seconds = float(secs_s)
            except ValueError:
                raise InputError(
                    where, f"{item!r}: {kind} needs seconds, e.g. {kind}@{line}:2.5"
                ) from None
            if not (seconds > 0 and math.isfinite(seconds)):
                raise InputError(where, f"{item!r}: {kind} seconds must be > 0")
        elif colon:
            raise InputError(where, f"{item!r}: only stall and pause take ':SECONDS'")
        out.append(Fault(kind, line, seconds))
    return tuple(out)


def convert(name: str, value: str) -> Any:
    """Convert and check one option given as text; raises :class:`OptionError` naming it."""
    if name not in OPTIONS:
        raise OptionError(
            "marlinsim", f"unknown option {name!r} (known: {', '.join(sorted(OPTIONS))})"
        )
    kind = OPTIONS[name][0]
    where = f"marlinsim option {name!r}"
    v = value.strip()
    try:
        if kind == "clock":
            if v not in ("virtual", "real"):
                raise ValueError("expected 'virtual' or 'real'")
            return v
        if kind == "bool":
            if v.lower() not in _BOOL:
                raise ValueError("expected 0 or 1")
            return _BOOL[v.lower()]
        if kind == "faults":
            try:
                return parse_faults(v, where=where)
            except InputError as e:
                raise OptionError(where, e.what, option=name) from None
        if kind == "path":
            if not v:
                raise ValueError("expected a file path")
            from fabpore.fileio import check_writable

            try:  # written on close: a bad place must be refused now, not after the print
                check_writable(value)
            except InputError as e:
                raise ValueError(e.what) from None
            return value
        if kind.startswith("int"):
            n = int(v)
            low = int(kind[-1])
            if n < low:
                raise ValueError(f"must be >= {low}")
            return n
        x = float(v)
        if not math.isfinite(x) or x < 0:
            raise ValueError("must be a finite number >= 0")
        if kind == "prob" and x > 1:
            raise ValueError("must be a probability in [0, 1]")
        return x
    except ValueError as e:
        raise OptionError(where, f"{value!r}: {e}", option=name) from None


def from_pairs(pairs: list[tuple[str, str]]) -> EmulatorOptions:
    """Build options from ``(name, text)`` pairs; ``fault`` may repeat (the faults add up)."""
    values: dict[str, Any] = {}
    faults: list[Fault] = []
    for name, text in pairs:
        v = convert(name, text)
        if name == "fault":
            faults.extend(v)
        else:
            values[name] = v
    values["fault"] = tuple(faults)
    return EmulatorOptions(**values)


def from_url(url: str) -> EmulatorOptions:
    """Parse ``marlinsim://?baud=115200&seed=3`` into options.

    Examples
    --------
    >>> from_url("marlinsim://?baud=0&fault=kill@3").fault
    (Fault(kind='kill', line=3, seconds=0.0),)
    """
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "marlinsim":
        raise OptionError("marlinsim", f"not a marlinsim:// URL: {url!r}")
    if parts.netloc or parts.path not in ("", "/"):
        raise OptionError(
            "marlinsim", f"options go in the query string (marlinsim://?baud=0), got {url!r}"
        )
    try:
        pairs = urllib.parse.parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False)
    except ValueError as e:
        raise OptionError("marlinsim", f"bad query string {parts.query!r}: {e}") from None
    return from_pairs(pairs)


def to_query(options: EmulatorOptions) -> str:
    """The query string of the options that differ from the defaults (round-trips with from_url)."""
    default = EmulatorOptions()
    items = []
    for f in fields(options):
        v = getattr(options, f.name)
        if v == getattr(default, f.name):
            continue
        if f.name == "fault":
            v = ",".join(str(x) for x in v)
        elif isinstance(v, bool):
            v = int(v)
        items.append((f.name, str(v)))
    return urllib.parse.urlencode(items)
