"""A Marlin 2.1 firmware model: bytes arriving at time *t* in, timed reply lines out.

Pure: no I/O, no threads, no clock of its own. The caller hands in received bytes with their
arrival times (:meth:`Firmware.receive`) and advances simulated time (:meth:`Firmware.run_until`);
reply lines collect in :attr:`Firmware.out` as ``(emit_time, bytes)``. The wire (baud, latency)
is not modelled here but in :mod:`fabpore.emulator.link`.

What is modelled, after Marlin 2.1 ``src/gcode/queue.cpp``, ``gcode/parser.cpp``,
``feature/e_parser.h`` and ``core/language.h``:

* Line reading: EOL ``\\n`` or ``\\r``; ``;`` comments dropped before the checksum check;
  backspace (0x08) erases; at most 95 characters stored (the rest, ``*cs`` included, is lost);
  empty lines get no ``ok``; leading spaces skipped; ``N`` must start the line; ``M110`` anywhere
  takes its number from the next ``N``; the line-number check comes before the checksum check;
  a line numbered ``last_N`` or ``last_N-1`` is dropped silently (a resend already in transit).
* Errors: ``Error:<msg><last_N>``, the whole RX buffer flushed (bytes still in flight later
  produce the error again), ``Resend: <last_N+1>`` and ``ok`` (``resend_ok=0``: no ``ok``).
* A ``bufsize``-slot command ring (the executing command keeps its slot), an ``rx``-byte RX
  buffer that holds ``rx-1`` bytes while the ring is full and drops the rest, a ``planner``-block
  planner holding ``planner-1`` moves whose ``ok`` waits while it is full; move times are
  trapezoids from feedrate and acceleration, with Marlin's look-ahead over the blocks not yet
  started (a block queued into an empty planner waits ``BLOCK_DELAY_FOR_1ST_MOVE``, 0.1 s, or
  until three are queued), each block's acceleration within each axis's ``M201`` maximum and
  its speed within each one's ``M203``: junction speeds by junction deviation (Marlin 2.1's
  default, 0.013 mm, ``M205 J``; ``JD_HANDLE_SMALL_SEGMENTS``), from rest and to rest at
  ``MINIMUM_PLANNER_SPEED`` after the last block queued, none before a block that follows
  another; or, with
  ``junction_deviation = 0`` (a ``CLASSIC_JERK`` build), by classic jerk (each axis's speed
  changes by at most its jerk, ``M205 X Y Z E``), from and to the jerk speed.
* Arcs (``ARC_SUPPORT``, on in Marlin 2.1's default configuration; ``arcs = 0`` turns it
  off): ``G2``/``G3`` with ``I``/``J`` or ``R``, cut as ``plan_arc`` cuts them (segments of at
  most 1 mm, at least 72 a full turn pro rata, none under 0.1 mm), queued one block each with
  the planner's hints (the junctions inside an arc at ``√(a·r)``; a segment last in the queue
  may end at the speed that still stops by the arc's end); ``Error:G2/G3 bad parameters``
  without a centre. ``ARC_P_CIRCLES`` and the other planes (``G18``/``G19``) are off.
* Cancel objects (``CANCEL_OBJECTS``, off in Marlin's default configuration, where ``M486``
  is an unknown command; ``cancel_objects = 1`` turns it on): ``M486 T``/``S``/``C``/``P``/
  ``U``; while the active object is cancelled, ``G0``–``G3`` hold X, Y and Z, take ``F`` and
  set the E position to their target without extruding (no block, no time but parsing).
* ``M0``/``M1``: once the moves have run out, a wait for the user (``echo:busy: paused for
  user``) that the emergency parser's ``M108``, ``S``/``P`` or ``user_continue`` ends;
  ``prompts = 1`` (``HOST_PROMPT_SUPPORT``) asks the host as it begins.
* ``ok`` when a command has been executed; ``ADVANCED_OK`` ``ok N<n> P<free> B<free>``.
* Heaters: first order (full power towards a ceiling while heating, exponential cooling),
  ``M104/M109/M140/M190`` (1 s reports with ``W:``, residency 10 s), ``M105``, ``M155``.
* ``echo:busy: processing`` every ``M113`` seconds (2) while a command takes longer.
* The emergency parser (``M108``, ``M112``, ``M410``) acts as bytes arrive, even when the ring is
  full; ``M112``/``kill``: ``Error:Printer halted. kill() called!`` then silence.
* Faults (seeded, each from its own random stream): ``noise_in``, ``noise_out``, ``drop_ok``,
  ``spurious_resend``, ``busy`` bursts, and ``kill``/``thermal``/``disconnect``/``stall`` at the
  L-th command: the fault fires when the firmware is about to execute that command, so after
  ``kill@L`` exactly ``L-1`` commands have been executed; ``pause@L:S`` and ``cancel@L`` are
  the LCD's Pause and Stop in a host print (``HOST_ACTION_COMMANDS``): ``//action:pause`` and
  ``//action:resume`` S seconds later, ``//action:cancel``.

Not modelled: SD card, ``G20/G21``, paren comments and quoted strings (off in the default
configuration), the Stopped state, ``M201``'s XY frequency limit (``F``, ``S``), ``M205``
reports, a blocking TX buffer.
"""

from __future__ import annotations

import math
import random
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import reduce
from operator import xor
from typing import Any

from fabpore.constants import EMULATOR_BYTE_SLACK
from fabpore.emulator.options import Fault
from fabpore.machine import TAU, radius_centre

INF = math.inf

# Strings from Marlin src/core/language.h (hosts look for them: never change them).
STR_OK = b"ok"
STR_RESEND = b"Resend: "
STR_ERR_LINE_NO = b"Line Number is not Last Line Number+1, Last Line: "
STR_ERR_CHECKSUM_MISMATCH = b"checksum mismatch, Last Line: "
STR_ERR_NO_CHECKSUM = b"No Checksum with line number, Last Line: "
STR_ERR_KILLED = b"Printer halted. kill() called!"
STR_BUSY_PROCESSING = b"busy: processing"
STR_BUSY_PAUSED = b"busy: paused for user"
STR_UNKNOWN_COMMAND = b'Unknown command: "'
STR_ERR_ARC_ARGS = b"G2/G3 bad parameters"
#: Marlin's ACTION_ON_PAUSE, ACTION_ON_RESUME, ACTION_ON_CANCEL (host_actions.h)
ACTION_PAUSE, ACTION_RESUME, ACTION_CANCEL = b"pause", b"resume", b"cancel"
STR_THERMAL_RUNAWAY = b"Thermal Runaway"
STR_STOPPED_HEATER = b", system stopped! Heater_ID: "
M112_KILL_STR = b"M112 Shutdown"

VERSION = "2.1.2.4"
FIRMWARE_NAME = (
    f"FIRMWARE_NAME:Marlin {VERSION} (Jun 10 2024 12:00:00) "
    "SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 "
    "MACHINE_TYPE:fabpore marlinsim EXTRUDER_COUNT:1 UUID:cede2a2f-41a2-4748-9b12-c55c62f367ff"
)
#: ``Cap:`` lines of M115, in Marlin's order (``ARCS`` and ``PROGRESS`` follow the ``arcs``
#: and ``progress`` settings).
CAPABILITIES: tuple[tuple[str, int], ...] = (
    ("SERIAL_XON_XOFF", 0),
    ("BINARY_FILE_TRANSFER", 0),
    ("EEPROM", 0),
    ("VOLUMETRIC", 1),
    ("AUTOREPORT_POS", 0),
    ("AUTOREPORT_TEMP", 1),
    ("PROGRESS", 0),
    ("PRINT_JOB", 1),
    ("AUTOLEVEL", 1),
    ("RUNOUT", 0),
    ("Z_PROBE", 1),
    ("LEVELING_DATA", 0),
    ("BUILD_PERCENT", 0),
    ("SOFTWARE_POWER", 0),
    ("TOGGLE_LIGHTS", 0),
    ("CASE_LIGHT_BRIGHTNESS", 0),
    ("EMERGENCY_PARSER", 1),
    ("HOST_ACTION_COMMANDS", 0),
    ("PROMPT_SUPPORT", 0),
    ("SDCARD", 0),
    ("REPEAT", 0),
    ("SD_WRITE", 0),
    ("AUTOREPORT_SD_STATUS", 0),
    ("LONG_FILENAME", 0),
    ("THERMAL_PROTECTION", 1),
    ("MOTION_MODES", 0),
    ("ARCS", 1),
    ("BABYSTEPPING", 0),
    ("CHAMBER_TEMPERATURE", 0),
    ("COOLER_TEMPERATURE", 0),
    ("MEATPACK", 0),
)
BOOT_LINES: tuple[bytes, ...] = (
    b"start",
    b"echo: External Reset",
    f"Marlin {VERSION}".encode(),
    b"echo: Last Updated: 2024-06-10 | Author: (fabpore, marlinsim)",
    b"echo: Compiled: Jun 10 2024",
    b"echo: Free Memory: 4096  PlannerBufferBytes: 1152",
    b"echo:Hardcoded Default Settings Loaded",
)


@dataclass(frozen=True)
class MarlinConfig:
    """The firmware's configuration (Configuration.h numbers and the fault settings).

    Lengths in mm, speeds in mm/s, accelerations in mm/s², times in seconds, temperatures in °C.
    Axis tuples are ``(X, Y, Z, E)``.
    """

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
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    boot: float = 0.0
    cmd_time: float = 0.0002
    max_cmd_size: int = 96
    keepalive: float = 2.0
    max_feedrate: tuple[float, float, float, float] = (300.0, 300.0, 5.0, 25.0)
    acceleration: float = 3000.0
    travel_acceleration: float = 3000.0
    retract_acceleration: float = 3000.0
    jerk: tuple[float, float, float, float] = (10.0, 10.0, 0.3, 5.0)
    junction_deviation: float = 0.013
    arcs: bool = True
    progress: bool = False
    cancel_objects: bool = False
    prompts: bool = False
    user_continue: float = 0.0
    max_acceleration: tuple[float, float, float, float] = (3000.0, 3000.0, 100.0, 10000.0)
    default_feedrate: float = 50.0
    homing_feedrate: tuple[float, float, float] = (50.0, 50.0, 4.0)
    g29_time: float = 20.0
    steps_per_mm: tuple[float, float, float, float] = (80.0, 80.0, 400.0, 93.0)
    ambient: float = 21.0
    hotend: tuple[float, float, float] = (400.0, 60.0, 60.0)  # ceiling, tau heat, tau cool
    bed: tuple[float, float, float] = (150.0, 150.0, 300.0)
    temp_window: float = 1.0
    temp_residency: float = 10.0
    bed_window: float = 1.0
    bed_residency: float = 10.0


class Heater:
    """A heater with a first-order response, evaluated in closed form at any time.

    Heating runs at full power towards ``ceiling`` (time constant ``tau_heat``) until the
    target is reached, then holds it; cooling decays towards ambient (``tau_cool``).
    """

    def __init__(self, ambient: float, ceiling: float, tau_heat: float, tau_cool: float) -> None:
        self.ambient = ambient
        self.ceiling = ceiling
        self.tau_heat = tau_heat
        self.tau_cool = tau_cool
        self.t0 = 0.0
        self.temp0 = ambient
        self.target = 0.0

    def set_target(self, t: float, target: float) -> None:
        """Set the target at time *t* (0 = off); the course restarts from the temperature now."""
        self.temp0 = self.temp(t)
        self.t0 = t
        self.target = min(max(target, 0.0), self.ceiling - 1.0)

    def _hit_time(self) -> float:
        """Seconds after t0 at which the target is reached (inf if never)."""
        T0, tg, amb = self.temp0, self.target, self.ambient
        if tg > T0:
            return self.tau_heat * math.log((self.ceiling - T0) / (self.ceiling - tg))
        if tg < T0 and tg > amb:
            return self.tau_cool * math.log((T0 - amb) / (tg - amb))
        if tg == T0:
            return 0.0
        return INF

    def temp(self, t: float) -> float:
        """Temperature at time *t* (°C)."""
        dt = t - self.t0
        T0, tg = self.temp0, self.target
        if tg == T0 or dt <= 0:
            return T0
        if dt >= self._hit_time():
            return tg
        if tg > T0:
            return self.ceiling - (self.ceiling - T0) * math.exp(-dt / self.tau_heat)
        return self.ambient + (T0 - self.ambient) * math.exp(-dt / self.tau_cool)

    def time_at(self, level: float) -> float:
        """The time at which the current course first reaches *level* (inf if it never does)."""
        T0, tg = self.temp0, self.target
        if tg >= T0:
            if level <= T0:
                return self.t0
            if level > tg:
                return INF
            return self.t0 + self.tau_heat * math.log((self.ceiling - T0) / (self.ceiling - level))
        if level >= T0:
            return self.t0
        floor = max(tg, self.ambient)
        if level < floor or (level == floor and tg <= self.ambient):
            return INF
        return self.t0 + self.tau_cool * math.log((T0 - self.ambient) / (level - self.ambient))

    def power(self, t: float) -> int:
        """Heater PWM as Marlin prints it after ``@:`` (0..127)."""
        if self.target <= 0:
            return 0
        temp = self.temp(t)
        if temp < self.target - 0.5:
            return 127
        if temp > self.target + 0.5:
            return 0
        return round(127 * (self.target - self.ambient) / (self.ceiling - self.ambient))


# Emergency parser states (feature/e_parser.h).
_EP_RESET, _EP_N, _EP_M, _EP_M1, _EP_M10, _EP_M11, _EP_M4, _EP_M41 = range(8)
_EP_M108, _EP_M112, _EP_M410, _EP_IGNORE = range(8, 12)
_EP_FINAL = {_EP_M108: "M108", _EP_M112: "M112", _EP_M410: "M410"}
_EP_NEXT = {
    (_EP_M1, 48): _EP_M10,
    (_EP_M1, 49): _EP_M11,
    (_EP_M10, 56): _EP_M108,
    (_EP_M11, 50): _EP_M112,
    (_EP_M4, 49): _EP_M41,
    (_EP_M41, 48): _EP_M410,
}
# A line that leaves the parser in a prefix state at its EOL, which makes it skip the next line.
_EP_PREFIX_LAST = re.compile(rb" *N[0-9 \-]*[\r\n]")
_DIGITS_N = frozenset(b"0123456789- ")


class EmergencyParser:
    """Marlin's emergency parser: sees every received byte, fires M108/M112/M410 at the EOL."""

    def __init__(self) -> None:
        self.state = _EP_RESET

    def feed(self, data: bytes) -> list[tuple[int, str]]:
        """Feed bytes; returns ``(index of the EOL byte, "M112")`` for each command that fired."""
        if self.state == _EP_RESET and b"M" not in data:
            n = len(data)
            if data.find(b"\n") == n - 1 and b"\r" not in data:  # one whole line
                if _EP_PREFIX_LAST.match(data) is None:
                    return []
                return self._run(data)
            # Nothing can fire (every command needs an 'M'); only the state at the end matters.
            # Each EOL resets, unless it ends a prefix line ("N12"), which makes the parser
            # skip the next line; that needs the slow path only if the last line is one.
            k = max(data.rfind(b"\n"), data.rfind(b"\r"))
            if k < 0:
                return self._run(data)
            j = max(data.rfind(b"\n", 0, k), data.rfind(b"\r", 0, k))
            if _EP_PREFIX_LAST.match(data, j + 1) is not None:
                return self._run(data)
            if k == n - 1:
                return []
            fired = self._run(data[k + 1 :])
            return [(i + k + 1, c) for i, c in fired]
        return self._run(data)

    def _run(self, data: bytes) -> list[tuple[int, str]]:
        st = self.state
        fired: list[tuple[int, str]] = []
        for i, c in enumerate(data):
            eol = c == 10 or c == 13
            if st == _EP_RESET:
                if c == 32 or eol:
                    continue
                st = _EP_N if c == 78 else _EP_M if c == 77 else _EP_IGNORE
            elif st == _EP_N:
                if c == 77:
                    st = _EP_M
                elif c not in _DIGITS_N:
                    st = _EP_IGNORE
            elif st == _EP_M:
                if c == 49:
                    st = _EP_M1
                elif c == 52:
                    st = _EP_M4
                elif c != 32:
                    st = _EP_IGNORE
            elif st == _EP_IGNORE:
                if eol:
                    st = _EP_RESET
            elif st in _EP_FINAL:
                if eol:
                    fired.append((i, _EP_FINAL[st]))
                    st = _EP_RESET
            else:
                st = _EP_NEXT.get((st, c), _EP_IGNORE)
        self.state = st
        return fired


_STRTOL = re.compile(rb"[ \t\n\v\f\r]*([+-]?[0-9]+)")
_NSKIP = re.compile(rb"[Nn][-+0-9][0-9]* *")
_ADV_N = re.compile(rb"N([-+0-9]*)")
_CODE = re.compile(r" *([0-9]+)(?:\.[0-9])?")
_PARAMS = re.compile(r"([A-Z]) *([-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+))?")
_LONG_MAX = 2**31 - 1


def strtol(data: bytes, pos: int) -> int:
    """C ``strtol(data + pos, NULL, 10)`` for a 32-bit long (0 when there are no digits)."""
    m = _STRTOL.match(data, pos)
    if m is None:
        return 0
    return max(-_LONG_MAX - 1, min(_LONG_MAX, int(m.group(1))))


def stored_line(raw: bytes, max_cmd_size: int = 96) -> bytes:
    """What ``process_stream_char`` stores of one raw line (without its EOL).

    Drops a ``;`` comment, applies backspaces, keeps at most ``max_cmd_size - 1`` bytes.

    Examples
    --------
    >>> stored_line(b"G1 X1 ; move")
    b'G1 X1 '
    """
    limit = max_cmd_size - 1
    if b";" not in raw and b"\x08" not in raw:
        return raw[:limit]
    buf = bytearray()
    for c in raw:
        if c == 59:  # ';' starts an end-of-line comment
            break
        if c == 8:
            if buf:
                del buf[-1]
        else:
            buf.append(c)
            if len(buf) >= limit:
                break
    return bytes(buf)


#: Marlin's CANCEL_OBJECTS keeps the cancelled objects in 32 bits: objects 0..31.
MAX_OBJECTS = 32


def _int_value(text: str, default: int = 0) -> int:
    """A G-code letter's number as Marlin's ``value_int`` reads it (the fraction dropped;
    *default* when the letter has none)."""
    return int(float(text)) if text else default


def _p_or_s_seconds(args: str) -> float:
    """The time a ``G4``/``M0``/``M1`` names: ``P`` milliseconds or ``S`` seconds (``S`` wins
    when both are given, as in Marlin); 0 when neither."""
    p = dict(_PARAMS.findall(args))
    seconds = 0.0
    if p.get("P"):
        seconds = float(p["P"]) / 1000.0
    if p.get("S"):
        seconds = float(p["S"])
    return seconds


def checksum(data: bytes) -> int:
    """XOR of all bytes (the Marlin/RepRap line checksum)."""
    return reduce(xor, data, 0)


def _junction_speed(
    u0: tuple[float, ...], v0: float, u1: tuple[float, ...], v1: float, jerk: tuple[float, ...]
) -> float:
    """The fastest speed through the junction of a move along *u0* (nominal *v0*) and one
    along *u1* (*v1*): Marlin's classic jerk, each axis's speed changing by at most its
    *jerk* there (the direction cosines *u* per mm of each move's length)."""
    vj = v0 if v0 < v1 else v1
    for a, b, j in zip(u0, u1, jerk, strict=True):
        diff = a - b if a > b else b - a
        if diff * vj > j:
            vj = j / diff
    return vj


#: Marlin 2.1's arc settings (Configuration_adv.h): MAX_ARC_SEGMENT_MM, MIN_ARC_SEGMENT_MM and
#: MIN_CIRCLE_SEGMENTS (an arc's segments at least this many a full turn, pro rata).
ARC_SEGMENT_MAX = 1.0
ARC_SEGMENT_MIN = 0.1
ARC_CIRCLE_SEGMENTS = 72
#: Marlin counts an arc's segments in 16 bits.
ARC_SEGMENTS_LIMIT = 65535
#: Marlin's NEAR_ZERO (mm): an arc ending this close to its start is a full circle.
ARC_NEAR = 1e-6

#: Marlin's MINIMUM_PLANNER_SPEED (mm/s): with junction deviation, the speed a move starts
#: from rest at and the last queued one ends at.
MIN_PLANNER_SPEED = 0.05

#: Marlin's BLOCK_DELAY_FOR_1ST_MOVE (s): a move queued into an empty planner starts this
#: much later, or as soon as three moves are queued, so that it is planned with the next ones.
BLOCK_DELAY_1ST_MOVE = 0.1


#: Marlin's polynomial for asin(t), t in [0.707, 1] (JD_HANDLE_SMALL_SEGMENTS), lowest first.
_ASIN_POLY = (
    0.032843707,
    -1.451838349,
    29.66153956,
    -131.1123477,
    262.8130562,
    -242.7199627,
    84.31466202,
)


def arc_segments(flat: float, min_segments: int) -> int:
    """The segments Marlin 2.1's ``plan_arc`` cuts an arc *flat* mm long into.

    As many whole :data:`ARC_SEGMENT_MAX` mm as fit, but at least *min_segments* (the arc's
    share of :data:`ARC_CIRCLE_SEGMENTS`); segments that come out shorter than
    :data:`ARC_SEGMENT_MIN` are merged to that length (one at least); at most
    :data:`ARC_SEGMENTS_LIMIT`.

    Examples
    --------
    >>> arc_segments(62.83, 72)  # a full circle of radius 10: 72 of 0.87 mm
    72
    >>> arc_segments(314.16, 72)  # radius 50: 314 of 1.0005 mm, more than 1 mm: 315
    315
    >>> arc_segments(3.1416, 72)  # radius 0.5: 72 would be 0.04 mm, so 31 of 0.1 mm
    31
    """
    nominal = max(math.floor(flat / ARC_SEGMENT_MAX), min_segments)
    if flat / nominal > ARC_SEGMENT_MAX:
        segments = math.ceil(flat / ARC_SEGMENT_MAX)
    elif flat / nominal < ARC_SEGMENT_MIN:
        segments = max(1, math.floor(flat / ARC_SEGMENT_MIN))
    else:
        segments = nominal
    return min(segments, ARC_SEGMENTS_LIMIT)


def _asin_poly(t: float) -> float:
    """Marlin's polynomial approximation of asin(*t*) near 1 (Horner's rule)."""
    out = 0.0
    for c in reversed(_ASIN_POLY):
        out = out * t + c
    return out


def _jd_speed(
    u0: tuple[float, ...],
    v0: float,
    u1: tuple[float, ...],
    v1: float,
    length: float,
    accel: float,
    jd: float,
    max_accel: tuple[float, ...],
    radius: float = 0.0,
) -> float:
    """The fastest speed through the junction of a move along *u0* (nominal *v0*) and one of
    *length* mm along *u1* (*v1*): Marlin 2.1's junction deviation (its default).

    *u0*, *u1* are unit vectors over X, Y, Z, E (E in when the move extrudes, as Marlin
    normalises). ``v² = a·jd·sin(θ/2) / (1 − sin(θ/2))``, *a* the acceleration limited along
    the junction by each axis's maximum; a move shorter than 1 mm at a turn of less than 45°
    (``JD_HANDLE_SMALL_SEGMENTS``, on by default) at most ``√(length·a / θ)``, θ its angle by
    Marlin's own polynomial; inside an arc (*radius* > 0, the planner's curve-radius hint)
    ``v² = a·radius`` instead; never above either nominal speed.
    """
    c = -(u0[0] * u1[0] + u0[1] * u1[1] + u0[2] * u1[2] + u0[3] * u1[3])
    if c > 0.999999:  # a full reversal
        return MIN_PLANNER_SPEED
    # the acceleration along the junction's direction, within each axis's maximum
    jx, jy, jz, je = u1[0] - u0[0], u1[1] - u0[1], u1[2] - u0[2], u1[3] - u0[3]
    a = accel
    # an axis's share of the junction is at most 1: only Z's low maximum, or an acceleration
    # above another axis's, can bite (most junctions: neither)
    if jz or a > max_accel[0] or a > max_accel[1] or a > max_accel[3]:
        n = math.sqrt(jx * jx + jy * jy + jz * jz + je * je)
        for jk, top in zip((jx, jy, jz, je), max_accel, strict=True):
            if jk:
                jk = (jk if jk > 0 else -jk) / n
                if a * jk > top:
                    a = top / jk
    if radius > 0.0:
        vj = math.sqrt(a * radius)
        lo = v0 if v0 < v1 else v1
        return vj if vj < lo else lo
    if c < -0.999999:
        c = -0.999999
    sin_half = math.sqrt(0.5 * (1.0 - c))
    v2 = a * jd * sin_half / (1.0 - sin_half)
    if length < 1.0 and c < -0.7071067812:
        t = -c  # Marlin's acos(−t) approximation (bottoms out at 0.033 rad)
        asinx = _asin_poly(t)
        limit = length * a / (0.5 * math.pi - asinx)
        if limit < v2:
            v2 = limit
    vj = math.sqrt(v2)
    lo = v0 if v0 < v1 else v1
    return vj if vj < lo else lo


_OK = object()  # reply marker: the normal ok (plain or ADVANCED_OK)
_KIND_OTHER, _KIND_MOVE, _KIND_SYNC, _KIND_HEAT, _KIND_USER = range(5)

Handler = Callable[[str, float], float]


class Firmware:
    """The firmware model. Times are seconds on the caller's clock.

    Parameters
    ----------
    config : MarlinConfig
        Buffer sizes, machine numbers and faults.
    start : float
        Time of power-on; ``start`` is printed ``config.boot`` seconds later.

    Notes
    -----
    Causality: :meth:`receive` must be given arrival times ``>= now`` (the time reached by
    :meth:`run_until`). Everything else is a pure function of the inputs and ``config.seed``.
    """

    def __init__(self, config: MarlinConfig | None = None, *, start: float = 0.0) -> None:
        cfg = config or MarlinConfig()
        self.cfg = cfg
        self.now = start
        #: Reply lines ``(emit time, bytes ending in b"\\n")``; the caller drains it.
        self.out: list[tuple[float, bytes]] = []
        self._buf = bytearray()
        self._rpos = 0
        self._segs: deque[list[Any]] = deque()
        self._blocked = False
        self._ring: deque[tuple[int | None, str, bytes | None]] = deque()
        self._bufsize = cfg.bufsize
        self._rx_hold = cfg.rx - 1
        self._plan_cap = cfg.planner - 1
        self._ct = cfg.cmd_time
        self.last_n = 0
        self._ep = EmergencyParser()
        self._ep_events: deque[tuple[float, str]] = deque()
        # state
        self.pos = [0.0, 0.0, 0.0, 0.0]
        self.extruded = 0.0
        self.feedrate = cfg.default_feedrate
        self.feed_percent = 100.0
        self.accel = cfg.acceleration  # M204 P: moves that extrude
        self.travel_accel = cfg.travel_acceleration  # M204 T: moves that do not
        self.retract_accel = cfg.retract_acceleration  # M204 R: E alone
        self.junction_deviation = cfg.junction_deviation  # M205 J; 0: classic jerk
        self.jerk = list(cfg.jerk)  # M205 X Y Z E
        self.max_accel = list(cfg.max_acceleration)  # M201 X Y Z E
        self.max_feed = list(cfg.max_feedrate)  # M203 X Y Z E
        self._accel_floor = self._floor()
        self.rel = [False, False, False, False]
        self.fan = 0
        # CANCEL_OBJECTS (M486): the object count, the active object (-1: none, as for a
        # skirt), the cancelled ones (bit i: object i, 0..31) and whether moves are skipped
        self.object_count = 0
        self.active_object = -1
        self.cancelled_objects = 0
        self.skipping = False
        self._move_handlers: dict[tuple[str, int], Handler] = {}
        self.hotend = Heater(cfg.ambient, *cfg.hotend)
        self.bed = Heater(cfg.ambient, *cfg.bed)
        # the planner's blocks, oldest first (a list: at most `planner` of them, indexed often)
        self._blocks: list[list[Any]] = []
        self._keepalive = cfg.keepalive
        # executor
        self._cur: tuple[int | None, str, bytes | None] | None = None
        self._reply: Any = _OK
        self._kind = _KIND_OTHER
        self._own = 0.0
        self._heat: Heater | None = None
        self._heat_res = 0.0
        self._heat_in_window = INF
        # timers
        self._t_reader = INF
        self._t_exec = INF
        self._t_ep = INF
        self._boot_time = start + cfg.boot
        self._boot_at = self._boot_time
        self._frozen_until = -INF
        self._unfreeze_at = INF
        self._action_at = INF  # a pause fault's resume
        self._user_from = INF  # when an M0/M1's wait for its user began
        self._prompt_at = INF  # when to ask the host (HOST_PROMPT_SUPPORT): the wait's start
        self._prompt_code = 0
        self._busy_next = INF
        self._report_next = INF
        self._auto_next = INF
        self._auto_interval = 0.0
        self._t_timer = self._boot_at
        # faults
        self._faults: dict[int, list[Fault]] = {}
        for f in cfg.faults:
            self._faults.setdefault(f.line, []).append(f)
        seed = cfg.seed
        self._rng_in = random.Random(f"marlinsim/{seed}/noise_in")
        self._rng_out = random.Random(f"marlinsim/{seed}/noise_out")
        self._rng_drop = random.Random(f"marlinsim/{seed}/drop_ok")
        self._rng_resend = random.Random(f"marlinsim/{seed}/spurious_resend")
        self._rng_busy = random.Random(f"marlinsim/{seed}/busy")
        self._plain_out = cfg.noise_out == 0 and cfg.drop_ok == 0
        # outcome
        self.halted = False
        self.killed = False
        self.halt_reason: str | None = None
        self.disconnect_time = INF
        self.lines_executed = 0
        self.exec_numbers: list[int | None] = []
        self.exec_texts: list[str] = []
        self.stats = {
            "errors": 0,
            "resends": 0,
            "duplicates_ignored": 0,
            "rx_dropped": 0,
            "rx_flushed": 0,
            "corrupted_in": 0,
            "garbled_out": 0,
            "oks_dropped": 0,
            "spurious_resends": 0,
            "busy_bursts": 0,
            "unknown_commands": 0,
        }
        self.lines_received = 0
        self._fast_len = cfg.max_cmd_size - 1
        self._spurious = cfg.spurious_resend > 0
        self._fast: dict[str, Handler] = {}
        self._codes: dict[tuple[str, int], Handler] = {}
        self._register()

    # ------------------------------------------------------------------ input

    def receive(self, data: bytes, t0: float, tb: float = 0.0) -> None:
        """Bytes reaching the firmware: byte *k* has fully arrived at ``t0 + (k + 1) * tb``."""
        if self.halted or not data:
            return
        if t0 + tb < self._boot_time:  # the board is still resetting: early bytes are lost
            if tb <= 0:
                return
            k = max(0, math.ceil((self._boot_time - t0) / tb - 1 - EMULATOR_BYTE_SLACK))
            data = data[k:]
            t0 += k * tb
            if not data:
                return
        if self.cfg.noise_in > 0:
            data = self._corrupt_in(data)
        for i, cmd in self._ep.feed(data):
            self._ep_events.append((t0 + (i + 1) * tb, cmd))
            if self._t_ep == INF:
                self._t_ep = self._ep_events[0][0]
        start = len(self._buf)
        self._buf += data
        segs = self._segs
        if segs and tb > 0 and segs[-1][3] == tb and segs[-1][1] == start:
            last = segs[-1]
            if abs(last[2] + (last[1] - last[0]) * tb - t0) <= 1e-3 * tb:  # back to back
                last[1] = start + len(data)
                data = b""
        if data:
            segs.append([start, start + len(data), t0, tb])
        if not self._blocked:
            first = t0 + tb
            if first < self._t_reader:
                self._t_reader = first if first > self.now else self.now

    def _corrupt_in(self, data: bytes) -> bytes:
        rng, p = self._rng_in, self.cfg.noise_in
        out = bytearray()
        start = 0
        n = len(data)
        while start < n:
            nl = data.find(b"\n", start)
            cr = data.find(b"\r", start, nl if nl >= 0 else n)
            end = cr if cr >= 0 else nl
            end = n if end < 0 else end + 1
            seg = bytearray(data[start:end])
            start = end
            if rng.random() < p:
                self.stats["corrupted_in"] += 1
                i = rng.randrange(len(seg))
                if rng.random() < 0.5:
                    seg[i] ^= 1 << rng.randrange(7)
                else:
                    del seg[i]
            out += seg
        return bytes(out)

    def _arrival(self, i: int) -> float:
        for s in self._segs:
            if i < s[1]:
                return s[2] + (i - s[0] + 1) * s[3]
        return INF

    def _arrived_end(self, t: float) -> int:
        """Index one past the last byte (from the reader position on) that has arrived by *t*."""
        for s in self._segs:
            s0, s1, t0, tb = s
            if s1 <= self._rpos:
                continue
            if tb == 0:
                if t0 > t:
                    return max(s0, self._rpos)
                continue
            if (t - t0) / tb + EMULATOR_BYTE_SLACK >= s1 - s0:
                continue
            k = int((t - t0) / tb + EMULATOR_BYTE_SLACK)
            return max(s0 + max(k, 0), self._rpos)
        return len(self._buf)

    def _drop_arrived(self, t: float, keep: int) -> int:
        """Drop the bytes that arrived by *t*, after the first *keep* ones (RX overflow/flush)."""
        a = self._rpos + keep
        b = self._arrived_end(t)
        if b <= a:
            return 0
        del self._buf[a:b]
        n = b - a
        segs: deque[list[Any]] = deque()
        for s0, s1, t0, tb in self._segs:
            if s1 <= a:
                segs.append([s0, s1, t0, tb])
            elif s0 >= b:
                segs.append([s0 - n, s1 - n, t0, tb])
            else:
                if s0 < a:
                    segs.append([s0, a, t0, tb])
                if s1 > b:
                    segs.append([a, a + s1 - b, t0 + (b - s0) * tb, tb])
        self._segs.clear()
        self._segs.extend(segs)
        return n

    # ------------------------------------------------------------------ time

    def next_event_time(self) -> float:
        """The earliest time something is due inside the firmware (inf if nothing ever will be)."""
        if self.halted:
            return INF
        return min(self._t_ep, self._t_exec, self._t_reader, self._t_timer)

    def run_until(self, t_end: float, *, stop_on_output: bool = False) -> None:
        """Process everything due up to *t_end* (or until a reply is emitted, if asked)."""
        out = self.out
        n0 = len(out)
        while not self.halted:
            t = self._t_ep
            if self._t_exec < t:
                t = self._t_exec
            if self._t_reader < t:
                t = self._t_reader
            if self._t_timer < t:
                t = self._t_timer
            if t > t_end or t == INF:
                break
            self.now = t
            if self._t_ep <= t:
                self._emergency(t)
                if self.halted:
                    break
            if self._t_exec <= t:
                self._complete(t)
            if self._t_timer <= t:
                self._timers(t)
            if self._t_reader <= t and not self.halted:
                self._read(t)
            if self._cur is None and self._ring and not self.halted:
                self._start(t)
            if stop_on_output and len(out) > n0:
                return
        if t_end > self.now and t_end != INF:
            self.now = t_end

    # ------------------------------------------------------------------ output

    def _emit(self, t: float, line: bytes) -> None:
        if self._plain_out:
            self.out.append((t, line))
            return
        drop = self.cfg.drop_ok
        if drop > 0 and line.startswith(b"ok") and self._rng_drop.random() < drop:
            self.stats["oks_dropped"] += 1
            return
        if self.cfg.noise_out > 0 and self._rng_out.random() < self.cfg.noise_out:
            line = self._garble(line)
        self.out.append((t, line))

    def _garble(self, line: bytes) -> bytes:
        rng = self._rng_out
        self.stats["garbled_out"] += 1
        body = bytearray(line[:-1])
        if not body:
            return line
        i = rng.randrange(len(body))
        op = rng.random()
        digits = [j for j, c in enumerate(body) if 48 <= c <= 57]
        if digits and op < 0.3:
            j = rng.choice(digits)
            body[j] = 48 + (body[j] - 48 + rng.randrange(1, 10)) % 10
        elif op < 0.65:
            body[i] = rng.randrange(33, 127)
        else:
            del body[i]
        return bytes(body) + b"\n"

    def _temps(self, t: float) -> bytes:
        h, b = self.hotend, self.bed
        return b" T:%.2f /%.2f B:%.2f /%.2f @:%d B@:%d" % (
            h.temp(t),
            h.target,
            b.temp(t),
            b.target,
            h.power(t),
            b.power(t),
        )

    # ------------------------------------------------------------------ reader

    def _read(self, t: float) -> None:
        if t < self._frozen_until:
            self._blocked = True
            self._t_reader = INF
            return
        if self._blocked:
            self._blocked = False
            self.stats["rx_dropped"] += self._drop_arrived(t, self._rx_hold)
        ring = self._ring
        buf = self._buf
        bufsize = self._bufsize
        segs = self._segs
        while len(ring) < bufsize:
            rpos = self._rpos
            nl = buf.find(b"\n", rpos)
            if nl < 0:
                eol = buf.find(b"\r", rpos)
                if eol < 0:
                    self._t_reader = INF
                    return
            else:
                eol = buf.find(b"\r", rpos, nl)
                if eol < 0:
                    eol = nl
            s = segs[0]
            ta = s[2] + (eol - s[0] + 1) * s[3] if eol < s[1] else self._arrival(eol)
            if ta > t:
                self._t_reader = ta
                return
            raw = bytes(buf[rpos:eol])
            self._rpos = eol + 1
            while segs and segs[0][1] <= eol + 1:
                segs.popleft()
            if not segs:
                del buf[:]
                self._rpos = 0
            elif self._rpos > 65536:
                self._compact()
                buf = self._buf
            self._line(raw, t)
            if not segs:
                self._t_reader = INF
                return
        self._blocked = True
        self._t_reader = INF

    def _compact(self) -> None:
        k = self._rpos
        del self._buf[:k]
        for s in self._segs:
            s[0] -= k
            s[1] -= k
        self._rpos = 0

    def _line(self, raw: bytes, t: float) -> None:
        """One complete line, as ``get_serial_commands()`` handles it at its EOL."""
        # Fast path: a plain, well-formed, in-sequence numbered line ("N12 G1 X1*34").
        p = b""
        if (
            raw[:1] == b"N"
            and len(raw) < self._fast_len
            and b";" not in raw
            and b"\x08" not in raw
            and b"\0" not in raw
            and b"M110" not in raw
        ):
            sp = raw.find(b" ")
            apos = raw.find(b"*")
            if 1 < sp < apos and raw.find(b"*", apos + 1) < 0:
                digits = raw[1:sp]
                tail = raw[apos + 1 :]
                if (
                    digits.isdigit()
                    and tail.isdigit()
                    and len(tail) < 9
                    and len(digits) < 10
                    and int(digits) == self.last_n + 1
                    and int(tail) == reduce(xor, raw[:apos], 0)
                    and not self._spurious
                ):
                    p = raw[sp + 1 : apos]
                    if p[:1] == b" ":
                        p = p.lstrip(b" ")
                    if p[-1:] == b" ":
                        p = p.rstrip(b" ")
                if p:  # (an empty command, "N1 *cs", takes the slow path)
                    self.lines_received += 1
                    self.last_n = nn = self.last_n + 1
                    adv = _ADV_N.match(raw).group(1) if self.cfg.advanced_ok else None  # type: ignore[union-attr]
                    self._ring.append((nn, p.decode("latin-1"), adv))
                    return
        if len(raw) >= self.cfg.max_cmd_size - 1 or b";" in raw or b"\x08" in raw:
            raw = stored_line(raw, self.cfg.max_cmd_size)
        if not raw:
            return  # empty line: no ok
        self.lines_received += 1
        if b"\0" in raw:
            raw = raw[: raw.index(b"\0")]
        cmd = raw.lstrip(b" ") if raw[:1] == b" " else raw
        n: int | None = None
        if cmd[:1] == b"N":
            m110 = b"M110" in cmd
            npos = 0
            if m110:
                j = cmd.find(b"N", 4)
                if j >= 0:
                    npos = j
            sp = cmd.find(b" ", npos)
            digits = cmd[npos + 1 : sp]
            gn = int(digits) if sp > 0 and digits.isdigit() else strtol(cmd, npos + 1)
            last = self.last_n
            if gn != last + 1 and not m110:
                if last - 1 <= gn <= last:
                    self.stats["duplicates_ignored"] += 1
                    return
                self._line_error(STR_ERR_LINE_NO, t)
                return
            apos = cmd.rfind(b"*")
            if apos < 0:
                self._line_error(STR_ERR_NO_CHECKSUM, t)
                return
            tail = cmd[apos + 1 :]
            cs = int(tail) if tail.isdigit() and len(tail) < 9 else strtol(cmd, apos + 1)
            if cs != reduce(xor, cmd[:apos], 0):
                self._line_error(STR_ERR_CHECKSUM_MISMATCH, t)
                return
            if self.cfg.spurious_resend > 0 and (
                self._rng_resend.random() < self.cfg.spurious_resend
            ):
                self.stats["spurious_resends"] += 1
                self._line_error(STR_ERR_CHECKSUM_MISMATCH, t)
                return
            self.last_n = gn
            n = gn
        # The parser's view: N<n> and spaces skipped, '*' and the spaces before it cut off.
        p = cmd
        if p[:1] in (b"N", b"n"):
            m = _NSKIP.match(p)
            if m is not None:
                p = p[m.end() :]
        k = p.find(b"*", 1)
        if k >= 0:
            p = p[:k].rstrip(b" ")
        adv = None
        if self.cfg.advanced_ok and raw[:1] == b"N":
            adv = _ADV_N.match(raw).group(1)  # type: ignore[union-attr]
        self._ring.append((n, p.decode("latin-1"), adv))

    def _line_error(self, msg: bytes, t: float) -> None:
        self.stats["errors"] += 1
        self.stats["resends"] += 1
        last = self.last_n
        self._emit(t, b"Error:%s%d\n" % (msg, last))
        self.stats["rx_flushed"] += self._drop_arrived(t, 0)
        self._emit(t, b"Resend: %d\n" % (last + 1))
        if self.cfg.resend_ok:
            self._emit(t, b"ok\n")

    # ------------------------------------------------------------------ executor

    def _start(self, t: float) -> None:
        if t < self._frozen_until:
            return
        entry = self._ring[0]
        k = self.lines_executed + 1
        if k in self._faults and self._fault(k, t):
            return
        text = entry[1]
        head, _, args = text.partition(" ")
        h = self._fast.get(head)
        self._reply = _OK
        self._kind = _KIND_OTHER
        if h is None:
            h, args = self._resolve(text)
        done = h(args, t)
        if self.halted:
            return
        if self.cfg.busy > 0 and self._rng_busy.random() < self.cfg.busy:
            self.stats["busy_bursts"] += 1
            done += self.cfg.busy_time
        self._cur = entry
        self._t_exec = done
        ka = self._keepalive
        if ka > 0 and done - t > ka:
            self._busy_next = t + ka
            if self._busy_next < self._t_timer:
                self._t_timer = self._busy_next

    def _complete(self, t: float) -> None:
        entry = self._cur
        assert entry is not None
        reply = self._reply
        if reply is _OK:
            if self.cfg.advanced_ok:
                self._purge(t)
                adv = entry[2]
                nn = b" N" + adv if adv is not None else b""
                reply = b"ok%s P%d B%d\n" % (
                    nn,
                    max(0, self._plan_cap - len(self._blocks)),
                    self._bufsize - len(self._ring),
                )
            else:
                reply = b"ok\n"
        self._ring.popleft()
        self._cur = None
        self._t_exec = INF
        self.exec_numbers.append(entry[0])
        self.exec_texts.append(entry[1])
        self.lines_executed += 1
        if reply:
            if self._plain_out:
                self.out.append((t, reply))
            else:
                self._emit(t, reply)
        if self._busy_next != INF or self._report_next != INF:
            self._busy_next = INF
            self._report_next = INF
            self._retimer()
        self._heat = None
        if self._blocked:
            self._t_reader = t

    def _fault(self, k: int, t: float) -> bool:
        """Fire the faults scheduled for command *k*; True if the command must not start now."""
        for f in self._faults.pop(k):
            if f.kind == "kill":
                self._kill(t, "kill", [b"Error:" + STR_ERR_KILLED])
                return True
            if f.kind == "thermal":
                self._kill(
                    t,
                    "thermal runaway",
                    [
                        b"Error:" + STR_THERMAL_RUNAWAY + STR_STOPPED_HEATER + b"0",
                        b"Error:" + STR_ERR_KILLED,
                    ],
                )
                return True
            if f.kind == "disconnect":
                self.halted = True
                self.halt_reason = "disconnect"
                self.disconnect_time = t
                return True
            if f.kind == "stall":
                self._frozen_until = t + f.seconds
                self._unfreeze_at = t + f.seconds
                self._retimer()
                return True
            if f.kind == "pause":  # the LCD's Pause in a host print (HOST_ACTION_COMMANDS)
                self._emit(t, b"//action:" + ACTION_PAUSE + b"\n")
                self._action_at = t + f.seconds
                self._retimer()
            elif f.kind == "cancel":  # its Stop: the host is told to cancel
                self._emit(t, b"//action:" + ACTION_CANCEL + b"\n")
        return False

    def _kill(self, t: float, reason: str, lines: list[bytes]) -> None:
        for line in lines:
            self._emit(t, line + b"\n")
        self.hotend.set_target(t, 0)
        self.bed.set_target(t, 0)
        self.halted = True
        self.killed = True
        self.halt_reason = reason

    def _emergency(self, t: float) -> None:
        ev = self._ep_events
        while ev and ev[0][0] <= t:
            cmd = ev.popleft()[1]
            if cmd == "M112":
                self._kill(t, "M112", [b"echo:" + M112_KILL_STR, b"Error:" + STR_ERR_KILLED])
                return
            if cmd == "M108":
                if self._cur is not None and self._kind == _KIND_HEAT and self._t_exec > t:
                    self._t_exec = t
                elif (
                    self._cur is not None
                    and self._kind == _KIND_USER
                    and self._t_exec > t >= self._user_from
                ):
                    # wait_for_user = false; an M108 before M0's wait begins (its moves still
                    # running) is lost: the wait sets it true again
                    self._t_exec = t
            elif cmd == "M410":
                self._quickstop(t)
        self._t_ep = ev[0][0] if ev else INF

    def _quickstop(self, t: float) -> None:
        bl = self._blocks
        self._purge(t)
        if bl:
            b0 = bl[0]
            start, end = b0[6:10], b0[2:6]
            if b0[0] < t < b0[1]:
                f = (t - b0[0]) / (b0[1] - b0[0])
                here = [s + (e - s) * f for s, e in zip(start, end, strict=True)]
            else:
                here = list(start)
            # the E the blocks not run would have fed (from the last block's end: a G92 or a
            # cancelled object's move may have moved the E position since)
            self.extruded += here[3] - bl[-1][5]
            self.pos = here
            bl.clear()
        if self._cur is not None and self._t_exec > t:
            if self._kind == _KIND_MOVE:
                self._t_exec = t
            elif self._kind == _KIND_SYNC:
                self._t_exec = min(self._t_exec, t + self._own)

    # ------------------------------------------------------------------ timers

    def _retimer(self) -> None:
        self._t_timer = min(
            self._boot_at,
            self._unfreeze_at,
            self._busy_next,
            self._report_next,
            self._auto_next,
            self._action_at,
            self._prompt_at,
        )

    def _timers(self, t: float) -> None:
        if self._boot_at <= t:
            self._boot_at = INF
            for line in BOOT_LINES:
                self._emit(t, line + b"\n")
        if self._unfreeze_at <= t:
            self._unfreeze_at = INF
            if self._blocked:
                self._t_reader = t
        if self._action_at <= t:  # the user pressed Resume
            self._action_at = INF
            self._emit(t, b"//action:" + ACTION_RESUME + b"\n")
        if self._prompt_at <= t:
            self._prompt_at = INF
            if self._cur is not None and self._kind == _KIND_USER:
                code = self._prompt_code
                for line in (b"end", b"begin M%d Stop" % code, b"button Continue", b"show"):
                    self._emit(t, b"//action:prompt_" + line + b"\n")
        frozen = t < self._frozen_until
        if self._busy_next <= t:
            if frozen:
                self._busy_next = self._frozen_until
            elif self._cur is not None and t < self._t_exec:
                user = self._kind == _KIND_USER and t >= self._user_from
                busy = STR_BUSY_PAUSED if user else STR_BUSY_PROCESSING
                self._emit(t, b"echo:" + busy + b"\n")
                self._busy_next = t + self._keepalive if self._keepalive > 0 else INF
            else:
                self._busy_next = INF
        if self._report_next <= t:
            if self._cur is not None and t < self._t_exec and self._heat is not None:
                self._emit(t, self._temps(t) + self._wait_suffix(t))
                self._report_next = t + 1.0
            else:
                self._report_next = INF
        if self._auto_next <= t:
            if frozen:
                self._auto_next = self._frozen_until
            else:
                self._emit(t, self._temps(t) + b"\n")
                self._auto_next = t + self._auto_interval
        self._retimer()

    def _wait_suffix(self, t: float) -> bytes:
        if self._heat_in_window <= t:
            left = int(self._heat_res - (t - self._heat_in_window))
            return b" W:%d\n" % max(left, 0)
        return b" W:?\n"

    # ------------------------------------------------------------------ commands

    def _register(self) -> None:
        table: dict[tuple[str, int], Handler] = {
            ("G", 0): self._g1,
            ("G", 1): self._g1,
            ("G", 4): self._g4,
            ("G", 28): self._g28,
            ("G", 29): self._g29,
            ("G", 90): self._g90,
            ("G", 91): self._g91,
            ("G", 92): self._g92,
            ("M", 82): self._m82,
            ("M", 83): self._m83,
            ("M", 104): self._m104,
            ("M", 105): self._m105,
            ("M", 106): self._m106,
            ("M", 107): self._m107,
            ("M", 108): self._nop,
            ("M", 109): self._m109,
            ("M", 110): self._m110,
            ("M", 112): self._m112,
            ("M", 113): self._m113,
            ("M", 114): self._m114,
            ("M", 115): self._m115,
            ("M", 117): self._nop,
            ("M", 118): self._m118,
            ("M", 140): self._m140,
            ("M", 155): self._m155,
            ("M", 190): self._m190,
            ("M", 201): self._m201,
            ("M", 203): self._m203,
            ("M", 204): self._m204,
            ("M", 205): self._m205,
            ("M", 220): self._m220,
            ("M", 400): self._m400,
            ("M", 410): self._m410,
            ("M", 0): self._m0,
            ("M", 1): self._m1,
        }
        if self.cfg.arcs:  # ARC_SUPPORT (Marlin 2.1's default); without it G2/G3 are unknown
            table[("G", 2)] = self._g2
            table[("G", 3)] = self._g3
        if self.cfg.progress:  # SET_PROGRESS_MANUALLY (off by default): M73 P… R… taken
            table[("M", 73)] = self._nop
        if self.cfg.cancel_objects:  # CANCEL_OBJECTS (off by default): M486 taken
            table[("M", 486)] = self._m486
        for code in (17, 18, 84, 75, 76, 77, 92, 221, 999):
            table[("M", code)] = self._nop
        self._codes = table
        self._fast = {f"{letter}{code}": h for (letter, code), h in table.items()}
        # the moves a cancelled object's skipping replaces (see _set_skipping)
        self._move_handlers = {k: h for k, h in table.items() if k[0] == "G" and k[1] <= 3}

    def _resolve(self, text: str) -> tuple[Handler, str]:
        """Marlin's parser for anything the fast path does not know: letter, code, arguments."""
        letter = text[:1].upper()
        if letter in ("G", "M"):
            m = _CODE.match(text, 1)
            if m is not None:
                h = self._codes.get((letter, int(m.group(1))))
                if h is not None:
                    return h, text[m.end() :]
        elif letter == "T":
            return self._tool, text[1:]
        return self._unknown, text

    def _unknown(self, text: str, t: float) -> float:
        self.stats["unknown_commands"] += 1
        self._emit(t, b"echo:" + STR_UNKNOWN_COMMAND + text.encode("latin-1") + b'"\n')
        return t + self._ct

    def _nop(self, args: str, t: float) -> float:
        return t + self._ct

    def _tool(self, args: str, t: float) -> float:
        m = _STRTOL.match(args.encode("latin-1"))
        n = int(m.group(1)) if m else 0
        if n != 0:
            self._emit(t, b"echo:T%d Invalid extruder\n" % n)
        return t + self._ct

    def _purge(self, t: float) -> None:
        bl = self._blocks
        k = 0
        while k < len(bl) and bl[k][1] <= t:
            k += 1
        if k:
            del bl[:k]

    def _planner_end(self) -> float:
        return self._blocks[-1][1] if self._blocks else -INF

    def _g1(self, args: str, t: float) -> float:
        pos = self.pos
        x, y, z, e = pos
        rel = self.rel
        try:
            for w in args.split():
                c = w[0]
                if c == "X":
                    x = x + float(w[1:]) if rel[0] else float(w[1:])
                elif c == "Y":
                    y = y + float(w[1:]) if rel[1] else float(w[1:])
                elif c == "E":
                    e = e + float(w[1:]) if rel[3] else float(w[1:])
                elif c == "Z":
                    z = z + float(w[1:]) if rel[2] else float(w[1:])
                elif c == "F":
                    f = float(w[1:])
                    if f > 0:
                        self.feedrate = f / 60.0
            if not math.isfinite(x + y + z + e):
                raise ValueError
        except ValueError:
            x, y, z, e = self._g1_params(args)
        return self._buffer_line(x, y, z, e, t + self._ct)

    def _buffer_line(
        self,
        x: float,
        y: float,
        z: float,
        e: float,
        t_ready: float,
        radius: float = 0.0,
        exit_sqr: float = 0.0,
    ) -> float:
        """Marlin's ``buffer_line`` to (*x*, *y*, *z*, *e*) at time *t_ready*: the block queued
        (waiting for a free one while the planner is full) and the plan redone; the time it
        is queued. An arc's segments give the planner hints (``PlannerHints``): *radius*, the
        arc's, sets the junction speed (``√(a·r)``, junction deviation only) and *exit_sqr*
        the speed² the segment may end at while it is the last block queued."""
        pos = self.pos
        dx, dy, dz, de = x - pos[0], y - pos[1], z - pos[2], e - pos[3]
        self.pos = [x, y, z, e]
        self.extruded += de
        e_only = False
        if dz:
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        elif dx or dy:
            dist = math.sqrt(dx * dx + dy * dy)
        elif de:
            dist = abs(de)
            e_only = True
        else:
            return t_ready
        vmax = self.max_feed
        v = self.feedrate * self.feed_percent * 0.01
        if e_only:
            v = min(v, vmax[3])
            v0 = self.jerk[3]
        else:
            if de and v * abs(de) > vmax[3] * dist:
                v = vmax[3] * dist / abs(de)
            if dz and v * abs(dz) > vmax[2] * dist:
                v = vmax[2] * dist / abs(dz)
            if abs(dx) * v > vmax[0] * dist:
                v = vmax[0] * dist / abs(dx)
            if abs(dy) * v > vmax[1] * dist:
                v = vmax[1] * dist / abs(dy)
            v0 = self.jerk[2] if not (dx or dy) else self.jerk[0]
        jd = self.junction_deviation
        if jd > 0:  # from rest and to rest at Marlin's minimum planner speed
            v0 = MIN_PLANNER_SPEED
        safe = v0 if v0 < v else v
        self._purge(t_ready)
        bl = self._blocks
        n = len(bl)
        cap = self._plan_cap
        done = bl[n - cap][1] if n >= cap else t_ready
        if jd > 0 and de and not e_only:  # Marlin's unit vector over X, Y, Z and E
            n4 = math.sqrt(dist * dist + de * de)
            unit = (dx / n4, dy / n4, dz / n4, de / n4)
        else:  # the direction cosines (per mm of the move's length) of each axis
            unit = (dx / dist, dy / dist, dz / dist, de / dist)
        # Marlin's block acceleration: M204 R for E alone, P for a move that extrudes, T else;
        # then no axis past its own maximum (M201): a·|Δ|/length ≤ that axis's
        a = self.retract_accel if e_only else self.accel if de else self.travel_accel
        if dz or a > self._accel_floor:
            ma = self.max_accel
            if e_only:
                if a > ma[3]:
                    a = ma[3]
            else:
                for dk, top in ((dx, ma[0]), (dy, ma[1]), (dz, ma[2]), (de, ma[3])):
                    if dk:
                        share = (dk if dk > 0 else -dk) / dist
                        if a * share > top:
                            a = top / share
        if bl and bl[-1][1] > done:  # it follows the last block without a stop
            prev = bl[-1]
            if jd > 0:
                v_in_max = _jd_speed(
                    prev[12], prev[11], unit, v, dist, a, jd, self.max_accel, radius
                )
            else:
                v_in_max = _junction_speed(prev[12], prev[11], unit, v, self.jerk)
            begin = prev[1]
        else:
            prev = None
            v_in_max = safe
            begin = done
            if not bl:  # into an empty planner: held back for the next moves
                begin += BLOCK_DELAY_1ST_MOVE
        # the speed it ends at while it is the last block queued: its safe speed, or an arc
        # segment's hint (what still lets the head stop by the arc's end)
        last_exit = safe
        if exit_sqr > 0.0:
            last_exit = math.sqrt(exit_sqr)
            if last_exit > v:
                last_exit = v
            if last_exit < safe:
                last_exit = safe
        # [0 begin, 1 end, 2-5 to, 6-9 from, 10 dist, 11 v, 12 unit, 13 safe speed, 14 the
        #  junction's limit, 15 accel, 16 exit, 17 highest entry (backward pass), 18 it follows
        #  the block before it without a stop, 19 its exit while it is the last]
        block = [begin, begin, x, y, z, e, pos[0], pos[1], pos[2], pos[3], dist, v, unit, safe,
                 v_in_max, a, safe, -1.0, prev is not None, last_exit]  # fmt: skip
        bl.append(block)
        # the third move queued while the first is held back: it goes now, planned with them
        if len(bl) == 3 and bl[0][0] > t_ready and not bl[0][18]:
            bl[0][0] = t_ready
            self._replan(t_ready, 0)
        else:
            self._replan(t_ready)
        self._kind = _KIND_MOVE
        return done

    def _replan(self, t: float, first: int | None = None) -> None:
        """Marlin's look-ahead after a block was queued, over the blocks not yet started at *t*.

        Backwards from the new last block (which ends at its safe speed: it may be the last)
        each block's highest entry speed, the junction's limit or what still lets it slow down
        to the next one's; as in Marlin's planner the pass stops at the first block whose
        limit did not change. Then forwards from there: each block's entry is the previous
        one's exit, its exit no more than it can reach, and its times follow. The block being
        executed keeps its times and exit speed (Marlin never replans it).
        """
        bl = self._blocks
        n = len(bl)
        nxt = bl[-1][19]  # the last block's exit: its safe speed (or an arc's hint)
        i = n - 1
        while i >= 0:
            b = bl[i]
            if b[0] < t:  # started: fixed
                break
            top = math.sqrt(nxt * nxt + 2.0 * b[15] * b[10])
            rev = b[14] if b[14] < top else top
            if i < n - 1 and rev == b[17]:
                break  # unchanged: so are the blocks before it
            b[17] = nxt = rev
            i -= 1
        # forwards from the block before the first that changed (its exit depends on it)
        f = i if i >= 0 and bl[i][0] >= t else i + 1
        if first is not None and first < f:  # a block whose start moved: from it on
            f = first
        if f >= n:
            return
        # a block that follows another enters at that one's exit
        v_in = bl[f - 1][16] if f > 0 and bl[f][18] else bl[f][17]
        sqrt = math.sqrt
        end = bl[f][0]
        for k in range(f, n):
            b = bl[k]
            if k > f and b[18]:  # it starts when the one before it ends
                b[0] = end
            begin = b[0]
            dist, v, a = b[10], b[11], b[15]
            top = sqrt(v_in * v_in + 2.0 * a * dist)
            limit = bl[k + 1][17] if k + 1 < n else b[19]
            v_out = limit if limit < top else top
            b[16] = v_out
            # its trapezoid: up from v_in to v (or a peak), down to v_out
            vv = v * v
            d_up = (vv - v_in * v_in) / (2.0 * a)
            d_down = (vv - v_out * v_out) / (2.0 * a)
            if d_up + d_down <= dist:
                dur = (2.0 * v - v_in - v_out) / a + (dist - d_up - d_down) / v
            else:
                peak = sqrt((2.0 * a * dist + v_in * v_in + v_out * v_out) / 2.0)
                dur = (2.0 * peak - v_in - v_out) / a
            b[1] = end = begin + dur
            v_in = v_out

    def _g1_params(self, args: str) -> tuple[float, float, float, float]:
        """Marlin's parameter rules for what the fast split in :meth:`_g1` cannot take."""
        x, y, z, e = self.pos
        rel = self.rel
        for letter, v in _PARAMS.findall(args):
            if not v:
                continue
            if letter == "X":
                x = x + float(v) if rel[0] else float(v)
            elif letter == "Y":
                y = y + float(v) if rel[1] else float(v)
            elif letter == "E":
                e = e + float(v) if rel[3] else float(v)
            elif letter == "Z":
                z = z + float(v) if rel[2] else float(v)
            elif letter == "F":
                f = float(v)
                if f > 0:
                    self.feedrate = f / 60.0
        return x, y, z, e

    def _g2(self, args: str, t: float) -> float:
        return self._arc(args, t, True)

    def _g3(self, args: str, t: float) -> float:
        return self._arc(args, t, False)

    def _arc(self, args: str, t: float, clockwise: bool) -> float:
        """``G2``/``G3`` as Marlin 2.1's ``G2_G3`` and ``plan_arc`` (the XY plane): the centre
        from ``R`` (with a value, not 0, the end not the start) or else ``I``/``J``; neither
        gives ``Error:G2/G3 bad parameters`` and no move. The arc is cut into segments of at
        most :data:`ARC_SEGMENT_MAX` mm (fewer than :data:`ARC_SEGMENT_MIN` mm only when
        :data:`ARC_CIRCLE_SEGMENTS` a turn demand it), Z and E shared out evenly, each
        queued as its own block with the planner's hints (see :meth:`_buffer_line`); the command is
        done when its last segment is queued. An end at the start is a full circle."""
        x0, y0, z0, e0 = self.pos
        x1, y1, z1, e1 = self._g1_params(args)  # X Y Z E F as G1 takes them
        t_ready = t + self._ct
        p = dict(_PARAMS.findall(args))
        off_i = off_j = 0.0
        if p.get("R"):
            r = float(p["R"])
            if r and (x0 != x1 or y0 != y1):  # Marlin's rule, as the safety check follows it
                cx, cy = radius_centre((x0, y0), (x1, y1), r, clockwise)
                off_i, off_j = cx - x0, cy - y0
        else:
            if p.get("I"):
                off_i = float(p["I"])
            if p.get("J"):
                off_j = float(p["J"])
        if not (off_i or off_j):
            self._emit(t, b"Error:" + STR_ERR_ARC_ARGS + b"\n")
            return t_ready
        rx, ry = -off_i, -off_j  # from the centre to the start
        radius = math.hypot(rx, ry)
        cx, cy = x0 - rx, y0 - ry
        tx, ty = x1 - cx, y1 - cy
        if abs(x0 - x1) < ARC_NEAR and abs(y0 - y1) < ARC_NEAR:  # a full circle
            turn = -TAU if clockwise else TAU
            min_segments = ARC_CIRCLE_SEGMENTS
        else:
            turn = math.atan2(rx * ty - ry * tx, rx * tx + ry * ty)
            if turn == 0.0:
                return t_ready  # Marlin returns: nothing moves
            if clockwise and turn > 0:
                turn -= TAU
            elif not clockwise and turn < 0:
                turn += TAU
            min_segments = math.ceil(ARC_CIRCLE_SEGMENTS * abs(turn) / TAU)
        dz, de = z1 - z0, e1 - e0
        flat = radius * abs(turn)
        if flat < 0.0001 and abs(dz) < ARC_NEAR:
            if abs(de) >= ARC_NEAR:  # Marlin hands a retraction or a prime on to G1
                return self._buffer_line(x1, y1, z1, e1, t_ready)
            return t_ready
        segments = arc_segments(flat, min_segments)
        if segments > 1:
            theta = turn / segments
            seg_mm = flat / segments
            ma = self.max_accel
            a_lim = min(ma[0], ma[1])
            # Marlin's own limit: X's top speed and Y's acceleration (sic)
            v_lim = min(self.max_feed[0], ma[1])
            v_f = self.feedrate * self.feed_percent * 0.01
            lim_sqr = min(v_lim * v_lim, a_lim * radius, v_f * v_f)
            hint = 0.0  # the first segment meets the move before it as any block does
            for i in range(1, segments):
                c, s = math.cos(i * theta), math.sin(i * theta)
                exit_sqr = min(lim_sqr, 2.0 * a_lim * (flat - seg_mm * i))
                t_ready = self._buffer_line(
                    cx + rx * c - ry * s,
                    cy + rx * s + ry * c,
                    z0 + dz * i / segments,
                    e0 + de * i / segments,
                    t_ready,
                    hint,
                    exit_sqr,
                )
                hint = radius
        return self._buffer_line(x1, y1, z1, e1, t_ready)  # the last lands on the end exactly

    def _drained(self, t: float) -> float:
        """When a command read at *t* that waits for the moves (``planner.synchronize()``)
        goes on."""
        return max(t + self._ct, self._planner_end())

    def _sync(self, t: float, own: float) -> float:
        self._kind = _KIND_SYNC
        self._own = own
        return self._drained(t) + own

    def _g4(self, args: str, t: float) -> float:
        return self._sync(t, max(_p_or_s_seconds(args), 0.0))

    def _g28(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        axes = [i for i, a in enumerate("XYZ") if a in p] or [0, 1, 2]
        hf = self.cfg.homing_feedrate
        dur = sum(abs(self.pos[i]) / hf[i] + 1.0 for i in axes)
        for i in axes:
            self.pos[i] = 0.0
        return self._sync(t, dur)

    def _g29(self, args: str, t: float) -> float:
        return self._sync(t, self.cfg.g29_time)

    def _g90(self, args: str, t: float) -> float:
        self.rel = [False, False, False, False]
        return t + self._ct

    def _g91(self, args: str, t: float) -> float:
        self.rel = [True, True, True, True]
        return t + self._ct

    def _m82(self, args: str, t: float) -> float:
        self.rel[3] = False
        return t + self._ct

    def _m83(self, args: str, t: float) -> float:
        self.rel[3] = True
        return t + self._ct

    def _g92(self, args: str, t: float) -> float:
        for letter, v in _PARAMS.findall(args):
            i = "XYZE".find(letter)
            if i >= 0 and v:
                self.pos[i] = float(v)
        return t + self._ct

    def _m104(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("S"):
            self.hotend.set_target(t, float(p["S"]))
        return t + self._ct

    def _m140(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("S"):
            self.bed.set_target(t, float(p["S"]))
        return t + self._ct

    def _m105(self, args: str, t: float) -> float:
        done = t + self._ct
        self._reply = STR_OK + self._temps(done) + b"\n"
        return done

    def _m106(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        self.fan = max(0, min(255, round(float(p["S"])))) if p.get("S") else 255
        return t + self._ct

    def _m107(self, args: str, t: float) -> float:
        self.fan = 0
        return t + self._ct

    def _heat_wait(self, heater: Heater, args: str, t: float, window: float, res: float) -> float:
        p = dict(_PARAMS.findall(args))
        done = t + self._ct
        no_wait_for_cooling = bool(p.get("S"))
        if p.get("S") or p.get("R"):
            heater.set_target(t, float(p.get("S") or p.get("R") or 0))
        else:
            return done
        target = heater.target
        temp = heater.temp(t)
        if temp > target and no_wait_for_cooling:
            return done
        if target <= 0:
            return done
        if abs(temp - target) <= window:
            in_window = t
        else:
            level = target - window if temp < target else target + window
            in_window = max(heater.time_at(level), t)
        if in_window == INF:
            in_window = t + 3600.0 * 24
        self._kind = _KIND_HEAT
        self._heat = heater
        self._heat_in_window = in_window
        self._heat_res = res
        self._report_next = t
        self._t_timer = t
        return max(done, in_window + res)

    def _m109(self, args: str, t: float) -> float:
        cfg = self.cfg
        return self._heat_wait(self.hotend, args, t, cfg.temp_window, cfg.temp_residency)

    def _m190(self, args: str, t: float) -> float:
        cfg = self.cfg
        return self._heat_wait(self.bed, args, t, cfg.bed_window, cfg.bed_residency)

    def _m110(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("N"):
            self.last_n = int(float(p["N"]))
        return t + self._ct

    def _m112(self, args: str, t: float) -> float:
        self._kill(t, "M112", [b"echo:" + M112_KILL_STR, b"Error:" + STR_ERR_KILLED])
        return t

    def _m113(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("S"):
            self._keepalive = max(0.0, min(60.0, float(p["S"])))
        else:
            self._emit(t, b"echo:M113 S%d\n" % round(self._keepalive))
        return t + self._ct

    def _m114(self, args: str, t: float) -> float:
        x, y, z, e = self.pos
        sp = self.cfg.steps_per_mm
        self._emit(
            t,
            b"X:%.2f Y:%.2f Z:%.2f E:%.2f Count X:%d Y:%d Z:%d\n"
            % (x, y, z, e, round(x * sp[0]), round(y * sp[1]), round(z * sp[2])),
        )
        return t + self._ct

    def _m115(self, args: str, t: float) -> float:
        self._emit(t, FIRMWARE_NAME.encode() + b"\n")
        for name, value in CAPABILITIES:
            if name == "ARCS":
                value = int(self.cfg.arcs)
            elif name == "PROGRESS":
                value = int(self.cfg.progress)
            self._emit(t, b"Cap:%s:%d\n" % (name.encode(), value))
        return t + self._ct

    def _m118(self, args: str, t: float) -> float:
        text = args
        prefix = b""
        while True:
            head, _, rest = text.partition(" ")
            if head in ("E1", "A1") or (head[:1] == "P" and head[1:].isdigit()):
                prefix += {"E1": b"echo:", "A1": b"//"}.get(head, b"")
                text = rest
            else:
                break
        self._emit(t, prefix + text.encode("latin-1") + b"\n")
        return t + self._ct

    def _m155(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("S") is not None and p.get("S") != "":
            s = max(0.0, min(60.0, float(p["S"])))
            self._auto_interval = float(int(s))
            self._auto_next = t + self._auto_interval if self._auto_interval > 0 else INF
            self._retimer()
        return t + self._ct

    def _floor(self) -> float:
        """The block acceleration at or below which no axis's maximum but Z's can bite."""
        ma = self.max_accel
        return min(ma[0], ma[1], ma[3])

    @staticmethod
    def _set_axes(args: str, values: list[float]) -> None:
        """*values* (X, Y, Z, E) set from the positive ``X Y Z E`` of *args*; others kept."""
        p = dict(_PARAMS.findall(args))
        for k, axis in enumerate("XYZE"):
            if p.get(axis) and float(p[axis]) > 0:
                values[k] = float(p[axis])

    def _m201(self, args: str, t: float) -> float:
        """Each axis's maximum acceleration (``X Y Z E``, mm/s²): a block's acceleration is
        held so that no axis exceeds its own; ``F``/``S`` (XY frequency limit) not modelled."""
        self._set_axes(args, self.max_accel)
        self._accel_floor = self._floor()
        return t + self._ct

    def _m203(self, args: str, t: float) -> float:
        """Each axis's maximum feed rate (``X Y Z E``, mm/s): a move is slowed so that no
        axis runs faster than its own."""
        self._set_axes(args, self.max_feed)
        return t + self._ct

    def _m204(self, args: str, t: float) -> float:
        """Accelerations as Marlin 2.1 sets them: ``S`` (legacy) printing and travel, then
        ``P`` printing, ``R`` retraction (E alone), ``T`` travel."""
        p = dict(_PARAMS.findall(args))
        if p.get("S") and float(p["S"]) > 0:
            self.accel = self.travel_accel = float(p["S"])
        if p.get("P") and float(p["P"]) > 0:
            self.accel = float(p["P"])
        if p.get("R") and float(p["R"]) > 0:
            self.retract_accel = float(p["R"])
        if p.get("T") and float(p["T"]) > 0:
            self.travel_accel = float(p["T"])
        return t + self._ct

    def _m205(self, args: str, t: float) -> float:
        """Junction deviation ``J`` (0.01..0.3 mm, else Marlin's error) or, in a classic-jerk
        build (``junction_deviation = 0``), the jerks ``X Y Z E``; B, S, T are taken and
        not modelled, and a bare ``M205`` gets its ``ok`` without Marlin's report."""
        p = dict(_PARAMS.findall(args))
        if self.junction_deviation > 0:
            if p.get("J"):
                jd = float(p["J"])
                if 0.01 <= jd <= 0.3:
                    self.junction_deviation = jd
                else:
                    self._emit(t, b"Error:?J out of range (0.01 to 0.3)\n")
        else:
            for k, axis in enumerate("XYZE"):
                if p.get(axis):
                    self.jerk[k] = float(p[axis])
        return t + self._ct

    def _m220(self, args: str, t: float) -> float:
        p = dict(_PARAMS.findall(args))
        if p.get("S") and float(p["S"]) > 0:
            self.feed_percent = float(p["S"])
        return t + self._ct

    def _m0(self, args: str, t: float) -> float:
        return self._user_wait(0, args, t)

    def _m1(self, args: str, t: float) -> float:
        return self._user_wait(1, args, t)

    def _user_wait(self, code: int, args: str, t: float) -> float:
        """``M0``/``M1`` (*code*): the moves run out, then the printer waits for its user's Continue
        (``echo:busy: paused for user`` every ``M113`` seconds): the ``M108`` of the emergency
        parser, ``P<ms>``/``S<s>`` elapsing (0: no limit), or the emulated user
        (``user_continue`` seconds after the wait begins; 0: nobody). With ``prompts``
        (``HOST_PROMPT_SUPPORT``) the host is asked as the wait begins:
        ``//action:prompt_begin M0 Stop``, its ``Continue`` button, ``prompt_show``."""
        wait = _p_or_s_seconds(args)
        wait = INF if wait <= 0 else wait
        if self.cfg.user_continue > 0:
            wait = min(wait, self.cfg.user_continue)
        self._kind = _KIND_USER
        self._user_from = self._drained(t)
        if self.cfg.prompts:  # asked once the moves have run out, as the wait begins
            self._prompt_at, self._prompt_code = self._user_from, code
            self._t_timer = min(self._t_timer, self._prompt_at)
        return self._user_from + wait

    def _m400(self, args: str, t: float) -> float:
        return self._sync(t, 0.0)

    def _m410(self, args: str, t: float) -> float:
        self._quickstop(t)
        return t + self._ct

    # ------------------------------------------------------------------ CANCEL_OBJECTS

    def _m486(self, args: str, t: float) -> float:
        """``M486`` as Marlin 2.1's ``CANCEL_OBJECTS`` takes it, its letters in this order:
        ``T<count>`` resets (nothing cancelled, no active object, no skipping) and sets the
        object count (``T`` alone: 1); ``S<index>`` starts object *index* (0..31; any other,
        such as ``S-1``, is a non-object: a skirt, a purge, never skipped); ``C`` cancels
        the active object; ``P<index>`` cancels object *index*; ``U<index>`` un-cancels it.
        Cancelling or un-cancelling the active object starts or stops the skipping at once.
        A letter without a number reads 0, as Marlin's parser reads it."""
        p = dict(_PARAMS.findall(args))
        if "T" in p:
            self.cancelled_objects = 0
            self.active_object = -1
            self._set_skipping(False)
            self.object_count = _int_value(p["T"], 1)
        if "S" in p:
            self._set_active_object(_int_value(p["S"]))
        if "C" in p:
            self._cancel_object(self.active_object, True)
        if "P" in p:
            self._cancel_object(_int_value(p["P"]), True)
        if "U" in p:
            self._cancel_object(_int_value(p["U"]), False)
        return t + self._ct

    def _set_active_object(self, index: int) -> None:
        """Marlin's ``set_active_object``: skipping while *index* is a cancelled object."""
        self.active_object = index
        if 0 <= index < MAX_OBJECTS:
            self.object_count = max(self.object_count, index + 1)
            self._set_skipping(bool(self.cancelled_objects >> index & 1))
        else:
            self._set_skipping(False)

    def _cancel_object(self, index: int, cancel: bool) -> None:
        """Cancel (or un-cancel) object *index* (0..31; others are ignored); the active one
        starts (stops) skipping at once."""
        if not 0 <= index < MAX_OBJECTS:
            return
        if cancel:
            self.cancelled_objects |= 1 << index
        else:
            self.cancelled_objects &= ~(1 << index)
        if index == self.active_object:
            self._set_skipping(cancel)

    def _set_skipping(self, on: bool) -> None:
        """Start or stop skipping: ``G0``–``G3`` go to :meth:`_skipped_move` or back. The
        handler tables are swapped, so that a move costs nothing more while nothing is
        skipped (the emulator's hot path)."""
        if on == self.skipping:
            return
        self.skipping = on
        for (letter, code), h in self._move_handlers.items():
            h = self._skipped_move if on else h
            self._codes[(letter, code)] = h
            self._fast[f"{letter}{code}"] = h

    def _skipped_move(self, args: str, t: float) -> float:
        """A ``G0``–``G3`` of a cancelled object: X, Y and Z stay where they are, ``F`` is
        taken, and the E position is set to the move's target (absolute or relative, as for
        any move) without extruding: nothing is planned, no filament is fed, and the command
        takes only its parsing time, so a file's absolute E stays consistent without a G92.
        An arc is held likewise, its centre unread; Marlin itself would plan a full circle
        round the arc's offsets from the held position, which is not modelled."""
        self.pos[3] = self._g1_params(args)[3]
        return t + self._ct

    # ------------------------------------------------------------------ report

    def report(self, t: float | None = None) -> dict[str, Any]:
        """State and counters at time *t* (default: the firmware's current time)."""
        t = self.now if t is None else t
        return {
            "lines_executed": self.lines_executed,
            "seconds": t,
            "position": [round(v, 6) for v in self.pos[:3]],
            "e": round(self.extruded, 6),
            "e_position": round(self.pos[3], 6),
            "hotend": round(self.hotend.temp(t), 2),
            "hotend_target": self.hotend.target,
            "bed": round(self.bed.temp(t), 2),
            "bed_target": self.bed.target,
            "fan": self.fan,
            "killed": self.killed,
            "halt_reason": self.halt_reason,
            "last_line": self.last_n,
            "lines_received": self.lines_received,
            "motion_end": max(self._planner_end(), 0.0),
            "active_object": self.active_object,
            "cancelled_objects": [i for i in range(MAX_OBJECTS) if self.cancelled_objects >> i & 1],
            "skipping": self.skipping,
            **self.stats,
        }
