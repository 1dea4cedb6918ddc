"""Job lines: from a file or an iterator to numbered, checksummed, safety-checked commands.

A :class:`Job` pulls raw G-code lines one at a time (memory stays flat for any job size), drops
comments and blanks, tracks the machine state the commands set up (position, E, temperatures,
fan, layer; the position in the job's coordinates and Marlin's workspace offset) in a
:class:`~fabpore.machine.MachineState`, and has every command checked
(:class:`fabpore.safety.CommandChecker`: moves, arcs and heater targets against the printer's
:class:`~fabpore.machine.Limits`) before it may be sent.
"""

from __future__ import annotations

import bisect
import itertools
import math
import os
import queue
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from functools import reduce
from operator import xor
from pathlib import Path

from fabpore.constants import (
    EXTRUDE_MINTEMP,
    HOST_LINE_FRAMING,
    HOST_MAX_LINE,
    HOST_PAUSE_E_FEED,
    HOST_PAUSE_RETRACT,
    HOST_PAUSE_XY_FEED,
    HOST_PAUSE_Z_FEED,
    PAUSE_Z_RAISE_MIN,
)
from fabpore.errors import InputError, SafetyError
from fabpore.host.objects import MOTION_CODES, Resync
from fabpore.labels import LABEL_COMMENTS, answers, comment_label, m486_label
from fabpore.machine import (
    Limits,
    MachineState,
    command_code,
    fmt,
    nozzle_park_xy,
    nozzle_park_z,
    parameters,
    split_command,
    strip_command,
)

__all__ = [  # with the machine model's names, where the host's modules found them
    "HEAT_WAIT_CODES",
    "LONG_CODES",
    "Job",
    "Limits",
    "MachineState",
    "checksum",
    "command_code",
    "file_lines",
    "numbered",
    "open_gcode",
    "resume_commands",
    "scan_gcode",
    "shutdown_commands",
    "strip_command",
]


def checksum(data: bytes) -> int:
    """Marlin's checksum: the XOR of every byte (of ``N<n> <command>``)."""
    return reduce(xor, data, 0)


def numbered(number: int, command: str) -> bytes:
    """``N<number> <command>*<checksum>\\n`` as bytes.

    >>> numbered(0, "M110 N0")
    b'N0 M110 N0*125\\n'
    """
    body = f"N{number} {command}".encode("ascii")
    return body + b"*%d\n" % reduce(xor, body, 0)


#: Commands whose ``ok`` may take seconds to minutes (exempt from the normal timeout).
LONG_CODES = frozenset(
    {
        "G4",
        "G28",
        "G29",
        "G30",
        "G32",
        "G33",
        "G34",
        "M109",
        "M190",
        "M191",
        "M303",
        "M400",
        "M600",
        "M226",
        "M0",
        "M1",
        "M116",
    }
)
#: Commands that wait for a temperature (cancel sends M108 to break the wait).
HEAT_WAIT_CODES = frozenset({"M109", "M190", "M191", "M116"})


#: Header comments that give a file's time estimate: fabpore's (seconds) and Cura's.
_ESTIMATE_KEYS = ("; estimated printing time [s] =", ";TIME:")


def _seconds(text: str) -> float | None:
    """A comment's number of seconds, or None if it is not one (or not finite, or negative)."""
    try:
        t = float(text.strip())
    except ValueError:
        return None
    return t if math.isfinite(t) and t >= 0 else None


class Job:
    """A job's commands, pulled one at a time with flat memory.

    Parameters
    ----------
    lines
        Raw G-code lines (with or without newlines, comments allowed), consumed lazily.
    check
        Called with each command before it is handed out; raises
        :class:`~fabpore.errors.SafetyError` to refuse it (e.g.
        :meth:`fabpore.safety.CommandChecker.check`). ``None`` checks nothing.
    limits
        The printer's volume, for the moves of the safe shutdown and of a resume.
    name
        Shown in messages.
    total_bytes
        Size of the source in bytes, for the progress fraction of a file.
    layers
        Number of layers, when known (``;LAYER:`` comments count them as they pass).
    cancel
        Names of objects whose moves are not sent (:mod:`fabpore.host.objects`): the
        commands still count, so line numbers (``--resume-from-line``) are the file's
        whatever is cancelled.

    Attributes
    ----------
    number : int
        Commands handed out so far; the last one handed out is command ``number``.
    state : MachineState
        The state after command ``number``.
    objects : dict of str to None
        The objects labelled so far, in order (a dict as an ordered set).
    skipped : int
        Commands of cancelled objects not sent.
    """

    def __init__(
        self,
        lines: Iterable[str],
        *,
        check: Callable[[str], None] | None = None,
        limits: Limits | None = None,
        name: str = "job",
        total_bytes: int | None = None,
        layers: int | None = None,
        cancel: Iterable[str] = (),
    ) -> None:
        self._lines: Iterator[str] = iter(lines)
        self.name = name
        self.state = MachineState()
        self.check = check
        self.limits = limits
        self.number = 0
        self.total_bytes = total_bytes
        self.bytes_read = 0
        self.layers = layers
        self.exhausted = False
        #: raw lines read (comments and blanks too); errors name it for a file's job
        self.file_line = 0
        self.from_file = False
        #: each ``;LAYER:`` comment's own number, in order (None where it has none): the
        #: layer messages name (:meth:`layer_text`), as the file and ``fabpore gcode`` do
        self.layer_names: list[int | None] = []
        #: the file's own time estimate (s), from its header (fabpore's ``; estimated printing
        #: time [s] = …``, Cura's ``;TIME:…``), and where it had got to: ``;TIME_ELAPSED:t``
        #: after command ``n`` (the ends of layers), for :meth:`remaining`
        self.estimate: float | None = None
        self._mark_at: list[int] = []
        self._mark_t: list[float] = []
        self.cancel = set(cancel)
        self._requests: queue.SimpleQueue[str] = queue.SimpleQueue()  # from other threads
        self._active: str | None = None  # the object being printed (its label), if any
        self.objects: dict[str, None] = {}
        self.skipped = 0
        self._skipping = False  # a cancelled object is active
        self._resync: Resync | None = None  # where the file would be, since moves were held
        # (command, a line of the file's: True, False for a resynchronising one, None for the
        # user's pause's)
        self._queue: deque[tuple[str, bool | None]] = deque()
        # the user's pause (print-now's console): "pause" / "resume" from other threads
        self._controls: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._control_asked = False  # set after a put: one attribute to test a line
        #: a pause under way (to park, parking or parked): one attribute to test a line
        self.pause_active = False
        self._holding = False  # parked: no command handed out until a resume
        self._pause_wanted = False  # asked for: the park goes once the queue is handed out
        self._parking = False  # the park is in the queue: hold once it is handed out
        self._back: list[str] = []  # the commands that undo the park
        #: the user's pauses so far (:meth:`request_pause`)
        self.pauses = 0
        #: the last the user asked: a pause (True) or a resume (False; set by the asking thread)
        self.pause_wanted = False
        #: a ``G28`` has been handed out: the position is the printer's (a pause may park)
        self.homed = False

    def next_command(self) -> str | None:
        """The next command (stripped), or ``None`` at the end of the job.

        Raises
        ------
        SafetyError
            When the command would leave the printer's envelope.
        InputError
            When the command cannot be sent to Marlin (non-ASCII, too long).
        """
        if not self._requests.empty():
            self._take_requests()
        if self._control_asked:
            self._take_controls()
        if self.pause_active and self._pause_step():
            return None  # held: a caller asks :attr:`holding` first
        if self._queue:
            return self._hand_out(*self._queue.popleft())
        if self.exhausted:
            return None
        state = self.state
        for raw in self._lines:
            self.bytes_read += len(raw) + 1
            self.file_line += 1
            i = raw.find(";")
            if i >= 0:
                if raw.startswith(";LAYER:", i):
                    state.layer += 1
                    self._skipping, self._active = False, None  # no object's
                    word = raw[i + 7 :].split(maxsplit=1)
                    try:
                        self.layer_names.append(int(word[0]) if word else None)
                    except ValueError:
                        self.layer_names.append(None)
                elif raw.startswith(";TIME_ELAPSED:", i):
                    self._skipping, self._active = False, None  # a layer's end: no object's
                    t = _seconds(raw[i + 14 :])
                    if t is not None:
                        self._mark_at.append(self.number)
                        self._mark_t.append(t)
                elif self.estimate is None and raw.startswith(_ESTIMATE_KEYS, i):
                    self.estimate = _seconds(raw[i:].partition("=" if "=" in raw else ":")[2])
                elif raw.startswith(";LAYER_COUNT:", i) and self.layers is None:
                    digits = raw[i + 13 :].strip()
                    if digits.isdigit():
                        self.layers = int(digits)
                elif raw.startswith(LABEL_COMMENTS, i):
                    label = comment_label(raw[i + 1 :])
                    if label is not None:
                        self._label(*label)
                raw = raw[:i]
            command = raw.strip()
            if not command:
                continue
            if command.startswith(("M486", "m486")):
                label = m486_label(command)
                if label is not None:
                    self._label(*label)
            if self._skipping or self._resync is not None:
                out = self._held(command)
                if out is None:
                    continue
                return out
            return self._hand_out(command, True)
        self.exhausted = True
        return None

    def _hand_out(self, command: str, of_file: bool | None) -> str:
        """Check *command*, follow it and hand it out; a line *of_file* counts in
        :attr:`number` (a command put in to resynchronise does not; None: one of the user's
        pause, which the file's state, while objects are cancelled, does not follow)."""
        number = self.number + 1 if of_file else self.number
        if not command.isascii():
            raise InputError(self._where(number), f"{command!r} is not ASCII")
        if len(command) + len(str(number)) + HOST_LINE_FRAMING > HOST_MAX_LINE:
            raise InputError(
                self._where(number),
                f"{command!r} is too long for Marlin (at most {HOST_MAX_LINE} characters "
                "a line with its number and checksum)",
            )
        if self.check is not None:
            try:
                self.check(command)
            except SafetyError as e:
                raise SafetyError(self._where(number), e.what) from e
        self.state.apply(command)
        if not self.homed and command[:3] in ("G28", "g28"):
            self.homed = True
        if self._resync is not None and of_file is not None:
            self._resync.file.apply(command)
        self.number = number
        return command

    def request_pause(self) -> None:
        """Pause from now on (from any thread: print-now's console), as OctoPrint's Pause
        button with a park script: the commands already handed out print, then the head
        retracts, lifts and parks (:func:`park_commands`) and nothing more is handed out
        (:attr:`holding`) until :meth:`request_resume`, which brings it back, primes and goes
        on where it left off."""
        self.pause_wanted = True
        self._controls.put("pause")
        self._control_asked = True

    def request_resume(self) -> None:
        """End the pause (from any thread)."""
        self.pause_wanted = False
        self._controls.put("resume")
        self._control_asked = True

    @property
    def holding(self) -> bool:
        """Paused by the user, parked: the next command waits for :meth:`request_resume`."""
        if self._control_asked:
            self._take_controls()
        return self.pause_active and self._pause_step()

    @property
    def pausing(self) -> bool:
        """A pause taken and not over (the print's thread): to park, parking, or parked."""
        return self._holding or self._parking or self._pause_wanted

    def _take_controls(self) -> None:
        self._control_asked = False  # before the queue is read: a later put sets it again
        while not self._controls.empty():
            what = self._controls.get()
            if what == "pause" and not self.pausing and not self.exhausted:
                self._pause_wanted = True
                self.pauses += 1
            elif what == "resume" and self._pause_wanted:
                self._pause_wanted = False  # not parked yet: nothing to undo
            elif what == "resume" and self._holding:
                self._holding = False
                self._queue.extend((c, None) for c in self._back)
                self._back = []
        self.pause_active = self.pausing

    def _pause_step(self) -> bool:
        """Park once what was queued before the pause is handed out; True while holding."""
        if self._pause_wanted and not self._queue:
            # from the state the commands handed out leave: the park, and its undoing
            park, self._back = park_commands(self.state, self.limits)
            self._queue.extend((c, None) for c in park)  # the printer's alone: see _hand_out
            self._pause_wanted, self._parking = False, True
        elif self._parking and not self._queue:
            self._parking, self._holding = False, True
        self.pause_active = self.pausing
        return self._holding

    def request_cancel(self, name: str) -> None:
        """Cancel object *name* from now on (from any thread: a print's console): the next
        command handed out is no longer one of its moves. Lines already handed out (the
        send-ahead window) still print."""
        self._requests.put(name)

    def _take_requests(self) -> None:
        while not self._requests.empty():
            self.cancel.add(self._requests.get())
        if self._active is not None:
            self._label(True, self._active)  # the object printing now, if it is one of them

    def _label(self, starts: bool, name: str | None) -> None:
        """An object label: *name* starts (*starts*), or the objects end."""
        if not starts or name is None:
            self._skipping = False
            self._active = None
            return
        self._active = name
        self.objects.setdefault(name, None)
        self._skipping = bool(self.cancel) and answers(name, self.cancel)
        if self._skipping and self._resync is None:
            self._resync = Resync(self.state)

    def _held(self, command: str) -> str | None:
        """*command* while a cancelled object is active, or after one, before the printer is
        back where the file has it: the command to hand out now (resynchronising ones queued
        before it), or None when it is not sent (a cancelled object's move)."""
        resync = self._resync
        assert resync is not None
        code, sub, rest = split_command(command)
        moves = code in MOTION_CODES
        if self._skipping and moves:
            resync.hold(command)
            self.number += 1
            self.skipped += 1
            return None
        # commands that start from the position: G92 of an axis (the offsets), G28 (its path)
        positional = (code == "G92" and any(k in "XYZ" for k, _ in parameters(rest))) or (
            code == "G28"
        )
        positional = positional and sub is None
        if not (moves or positional):
            return self._hand_out(command, True)  # followed in both states
        fix, in_step = resync.fixups(self.state, code, rest)
        if in_step and not self._skipping:
            self._resync = None  # in step again once these are sent
        self._queue.extend((c, False) for c in fix)
        self._queue.append((command, True))
        return self._hand_out(*self._queue.popleft())

    def _where(self, number: int) -> str:
        """The job, the command (its number, as ``--resume-from-line`` counts) and, for a
        file, the line an editor shows it at (comments and blanks count there)."""
        parts = []
        if self.from_file and self.file_line != number:
            parts.append(f"file line {self.file_line}")
        layer = self.layer_text(self.state.layer)
        if layer:
            parts.append(layer)
        where = f"line {number}" + (f" ({', '.join(parts)})" if parts else "")
        return f"{self.name}: {where}"

    def remaining(self, acked: int) -> float | None:
        """The file's own estimate of the time left once command *acked* has run (s): its
        total less what its ``;TIME_ELAPSED:`` comments had reached by then; None for a job
        without them (a design streamed: its totals come at its end)."""
        if self.estimate is None or not self._mark_t:
            return None
        k = bisect.bisect_right(self._mark_at, acked) - 1
        return max(self.estimate - (self._mark_t[k] if k >= 0 else 0.0), 0.0)

    def layer_name(self, count: int) -> int | None:
        """The layer a line after *count* ``;LAYER:`` comments is in, as the file numbers
        it (its last comment's ``n``; the count less one where that has no number); None
        before the first."""
        if count <= 0:
            return None
        if count <= len(self.layer_names):
            name = self.layer_names[count - 1]
            if name is not None:
                return name
        return count - 1

    def layer_text(self, count: int) -> str:
        """``layer n`` (:meth:`layer_name`), ``before the first layer``, or ``""`` for a job
        without layers (a file with no ``;LAYER:`` comment)."""
        name = self.layer_name(count)
        if name is not None:
            return f"layer {name}"
        return "before the first layer" if self.layers else ""

    @property
    def fraction(self) -> float | None:
        """Fraction of the job handed out, from bytes or layers; ``None`` if unknown."""
        if self.exhausted:
            return 1.0
        if self.total_bytes:
            return min(1.0, self.bytes_read / self.total_bytes)
        if self.layers:
            return min(1.0, max(0, self.state.layer - 1) / self.layers)
        return None

    def skip_to(self, line: int) -> None:
        """Consume commands 1 … *line* − 1 without sending them (``--resume-from-line``).

        Raises
        ------
        InputError
            When the job has fewer than *line* commands: nothing would be left to print.
        """
        while self.number < line - 1:
            if self.next_command() is None:
                raise InputError(
                    self.name, f"cannot resume from line {line}: the job has {self.number} lines"
                )
        if not self._has_more():
            raise InputError(
                self.name,
                f"cannot resume from line {line}: the job has {self.number} lines, "
                "nothing is left to print",
            )

    def _has_more(self) -> bool:
        """Whether a command is left, without taking it (the raw lines read are put back)."""
        if self._queue:
            return True
        if self.exhausted:
            return False
        seen: list[str] = []
        found = False
        for raw in self._lines:
            seen.append(raw)
            if strip_command(raw):
                found = True
                break
        self._lines = itertools.chain(seen, self._lines)
        return found


def file_lines(path: str | os.PathLike[str]) -> Iterator[str]:
    """Lines of a G-code file without newlines, read lazily (flat memory)."""
    with open(path, encoding="ascii", errors="replace", newline=None) as f:
        for line in f:
            yield line.rstrip("\n")


def scan_gcode(path: str | os.PathLike[str]) -> tuple[int, int | None]:
    """Size in bytes and number of ``;LAYER:`` comments of a G-code file, read in chunks."""
    p = Path(path)
    size = p.stat().st_size
    layers = 0
    tail = b""
    with p.open("rb") as f:
        while chunk := f.read(1 << 20):
            data = tail + chunk
            layers += data.count(b";LAYER:")
            tail = data[-6:]
            layers -= tail.count(b";LAYER:")
    layers += tail.count(b";LAYER:")
    return size, (layers or None)


def open_gcode(
    path: str | os.PathLike[str],
    *,
    check: Callable[[str], None] | None = None,
    limits: Limits | None = None,
    cancel: Iterable[str] = (),
) -> Job:
    """A :class:`Job` streaming a ``.gcode`` file from disk.

    Raises
    ------
    InputError
        When the file cannot be read.
    """
    p = Path(path)
    try:
        size, layers = scan_gcode(p)
    except OSError as e:
        raise InputError(str(p), f"cannot read the G-code file: {e.strerror or e}") from e
    job = Job(
        file_lines(p),
        check=check,
        limits=limits,
        name=p.name,
        total_bytes=size,
        layers=layers,
        cancel=cancel,
    )
    job.from_file = True
    return job


def _num(v: float) -> str:
    """A coordinate for a command, ``%g`` style (``-0`` written as ``0``)."""
    return f"{v + 0.0:g}"


def park_commands(state: MachineState, limits: Limits | None) -> tuple[list[str], list[str]]:
    """The user's pause from *state* (the printer's once the commands handed out have run):
    the commands that park the head, and those that bring it back.

    A retraction of ``HOST_PAUSE_RETRACT`` mm, a lift to the park height (Marlin's nozzle
    park: ``PAUSE_PARK_Z``, at least ``PAUSE_Z_RAISE_MIN`` up, within the build height), a
    travel to the printer's park (``Limits.park``, else Marlin's ``NOZZLE_PARK_POINT``: 10 mm
    in from the minimum X and the maximum Y; physical: whatever ``G92`` shifted); back: the
    travel to where the head was, down, the priming and the feed rate (no retraction nor
    priming while the hotend's target is below ``EXTRUDE_MINTEMP``). In the modes in force
    (``G91``, ``M83``), so that the state after both is *state* again: the file goes on as
    written. Without *limits* (no printer known), only the retraction and a lift of
    ``PAUSE_Z_RAISE_MIN``.
    """
    x, y, z = state.logical
    ox, oy, oz = state.offset
    spot: tuple[float, float] | None = None  # the park in logical coordinates
    if limits is not None:
        zp = nozzle_park_z(z + oz, limits.build_volume[2]) - oz  # physical heights
        sx, sy = limits.park or nozzle_park_xy(limits.build_volume)
        spot = (sx - ox, sy - oy)
    else:
        zp = z + PAUSE_Z_RAISE_MIN
    e, r = state.e, HOST_PAUSE_RETRACT

    def e_to(target: float, step: float) -> str:
        return f"G1 E{fmt(step if state.e_relative else target, 6)} F{HOST_PAUSE_E_FEED:g}"

    def move(code: str, feed: float, **axes: tuple[float, float]) -> str:
        """*axes*: (from, to) each; relative or absolute as the file's mode is."""
        words = " ".join(
            f"{k}{fmt(b if state.absolute else b - a, 6)}" for k, (a, b) in axes.items()
        )
        return f"{code} {words} F{feed:g}"

    hot = state.hotend >= EXTRUDE_MINTEMP  # else Marlin refuses the cold extrusion
    park = [e_to(e - r, -r)] if hot else []
    park.append(move("G1", HOST_PAUSE_Z_FEED, Z=(z, zp)))
    back = []
    if spot is not None:
        px, py = spot
        park.append(move("G0", HOST_PAUSE_XY_FEED, X=(x, px), Y=(y, py)))
        back.append(move("G0", HOST_PAUSE_XY_FEED, X=(px, x), Y=(py, y)))
    back.append(move("G1", HOST_PAUSE_Z_FEED, Z=(zp, z)))
    if hot:
        back.append(e_to(e, r))
    if state.f > 0:
        back.append(f"G1 F{fmt(state.f, 6)}")  # the file's feed rate, as it was
    return park, back


def resume_commands(state: MachineState, limits: Limits | None) -> list[str]:
    """Commands that bring a reset printer back to *state*: reheat, home X/Y, restore Z and E.

    The nozzle is declared at the job's (logical) Z with ``G92``, lifted clear of the part
    (at most to the build height, from its physical Z), X and Y are homed and their workspace
    offsets restored with ``G92`` where the job had shifted them, Z is lowered back, and E is
    restored with ``G92`` in the job's E mode. The printer's coordinates then match the job's
    whether it was reset or not.
    """
    out: list[str] = []
    if state.bed > 0:
        out.append(f"M140 S{state.bed:g}")
    if state.hotend > 0:
        out.append(f"M104 S{state.hotend:g}")
    if state.bed > 0:
        out.append(f"M190 S{state.bed:g}")
    if state.hotend > 0:
        out.append(f"M109 S{state.hotend:g}")
    z = state.z
    zp = state.physical[2]
    top = limits.build_volume[2] if limits is not None else zp + 2.0
    lift = max(0.0, min(2.0, top - zp))
    out += ["G90", f"G92 Z{z:.3f}"]
    if lift > 0:
        out.append(f"G1 Z{z + lift:.3f} F600")
    out.append("G28 X Y")
    shifted = [f"{k}{0.0 - o:.3f}" for k, o in zip("XY", state.offset[:2], strict=True) if o]
    if shifted:  # homing cleared the job's G92 shift of X/Y: at home (0) the job reads -offset
        out.append("G92 " + " ".join(shifted))
    if lift > 0:
        out.append(f"G1 Z{z:.3f} F600")
    out.append("M83" if state.e_relative else "M82")
    out.append(f"G92 E{state.e:.5f}")
    if state.fan:
        out.append(f"M106 S{state.fan}")
    if state.f > 0:
        out.append(f"G1 F{state.f:g}")
    if not state.absolute:
        out.append("G91")
    return out


def shutdown_commands(state: MachineState, limits: Limits | None) -> list[str]:
    """The safe shutdown after a cancel: heaters off, fan off, lift, park, motors off.

    The lift stops at the build height and the head parks at physical X 0, Y at the back
    (the job's coordinates less its workspace offset), whatever ``G92`` shifted.
    """
    pz = state.physical[2]
    top = limits.build_volume[2] if limits is not None else pz + 10.0
    lift = max(0.0, min(10.0, top - pz))
    out = ["M104 S0", "M140 S0", "M107", "G91"]
    if lift > 0:
        out.append(f"G1 Z{lift:.3f} F600")
    out.append("G90")
    if limits is not None:
        ox, oy = state.offset[0], state.offset[1]
        out.append(f"G1 X{_num(0.0 - ox)} Y{_num(limits.build_volume[1] - oy)} F3000")
    out.append("M84")
    return out
