"""The Marlin host protocol as a pure state machine: fed reply lines, it returns what to send.

No I/O and no clock of its own: the caller passes the current time ``now`` (seconds, any
monotonic origin) to every call, so the same machine runs on a real port, on the emulator's
virtual clock, or in a table-driven test.

One owner per piece of state
----------------------------
- :attr:`Protocol.state` — the phase (:class:`State`), changed only by this class.
- the in-flight FIFO (``_fifo``) — every line sent and not yet acknowledged, with its size:
  the send-ahead window is bounded by the firmware's command slots *and* by the bytes that may
  sit in its RX buffer (character counting).
- the history (``_history``) — the last numbered lines, for resends; larger than any window.
- the resend cursor (``_resend_queue``) — numbers still to re-send after a ``Resend:``.
- :attr:`Protocol.stats` — counters for progress and the summary.

How acknowledgements are matched
--------------------------------
Every ``ok`` acknowledges the oldest unacknowledged line. Replies carry no checksum, so what an
``ok`` says is believed only where it agrees with the count: ``ok N<n>`` (ADVANCED_OK) confirms
line n only if n is the line the count expects, an ADVANCED_OK ``ok`` without N belongs to an
unnumbered command, ``B`` (free slots) is learnt in the handshake only, and the ok that follows
``echo:Unknown command`` (a fragment the firmware ran as garbage) is not counted, unless the
echo names a job line in flight whole (a command this firmware lacks, e.g. ``M73``). A lost ``ok``
only makes the window look fuller than it is (safe); it is repaired by the next *sync*:
``M118 fabpore-sync <k>-<k>``, whose echo names exactly which sync the firmware has reached, and
so proves that every line sent before it has been processed (firmware without M118 — detected
in the handshake — gets ``M105``, whose ``ok T:`` answers are counted instead). A sync is sent
as a poke after a silence, and as a barrier at the end.

Resends and the end of a job
----------------------------
On ``Resend: n`` (Marlin 2.1: then ``ok``; 2.0.9: none — told apart by what follows) the host
rewinds to n and re-sends *one line at a time until one is acknowledged*: the lines still in
transit from before the request bounce one by one (their duplicate requests are ignored), each
flushing the firmware's RX buffer, and must not push the re-sent lines out of it. No numbered
line follows an ``M110`` until it has run (Marlin applies its number again when it runs it).
A job is done when a barrier sent after the last numbered line has been answered *and* the
firmware has said it has that line (``ok N<last>``, or the "Last Line" of the error that a
probe with a deliberately wrong checksum draws): so a lost or garbled reply can delay the end,
never cut it short. Line numbers make the rest safe: Marlin never executes a numbered line
twice or out of order.
"""

from __future__ import annotations

import enum
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from functools import reduce
from operator import xor

from fabpore.constants import (
    HOST_BOOT_WAIT,
    HOST_CONNECT_TIMEOUT,
    HOST_DEFAULT_SLOTS,
    HOST_HISTORY,
    HOST_LONG_TIMEOUT,
    HOST_MAX_RESENDS,
    HOST_POKE_AFTER,
    HOST_RX_BUFFER,
    HOST_TIMEOUT,
)
from fabpore.errors import FabporeError, PrinterError
from fabpore.host.job import (
    HEAT_WAIT_CODES,
    LONG_CODES,
    Job,
    command_code,
    numbered,
    shutdown_commands,
)
from fabpore.host.replies import Kind, Reply, classify, parse_capability


class State(enum.Enum):
    """Phases of a print."""

    CONNECTING = "connecting"  #: port open, waiting for ``start`` (boards reset on open)
    HANDSHAKE = "handshake"  #: M110 N0, M115, M155 — one at a time
    PRINTING = "printing"  #: streaming job lines
    FINISHING = "finishing"  #: job sent, waiting for the last acknowledgements
    CANCELLING = "cancelling"  #: sending the safe shutdown after a cancel or a refused line
    DONE = "done"  #: every line acknowledged
    CANCELLED = "cancelled"  #: shutdown sent and acknowledged
    FAILED = "failed"  #: the firmware halted or the link failed; nothing more is sent


@dataclass(frozen=True)
class HostOptions:
    """Tunables of the protocol (seconds, bytes, lines).

    Attributes
    ----------
    timeout
        Seconds without progress (ok, resend, busy or heating report) before giving up.
    poke_after
        Seconds without progress before an ``M105`` poke.
    long_timeout
        ``timeout`` while a long command (G28, M109, M400, G4 …) is unacknowledged.
    boot_wait
        Seconds to wait for ``start`` after opening the port before sending anyway.
    connect_timeout
        Seconds to get the handshake through before giving up on the port.
    rx_buffer
        Bytes of the firmware's serial receive buffer.
    slots
        Command slots (Marlin's BUFSIZE); ``None`` learns them from ADVANCED_OK's ``B``, else
        assumes :data:`~fabpore.constants.HOST_DEFAULT_SLOTS`.
    window
        Upper bound on lines in flight (``1`` = ping-pong, as OctoPrint and Printrun do);
        ``None`` lets slots and bytes decide.
    history
        Numbered lines kept for resends.
    max_resends
        Identical consecutive resend requests before the link is declared stuck.
    autoreport
        ``M155 S<n>`` interval when the firmware has AUTOREPORT_TEMP (0: do not ask).
    tagged_sync
        Use ``M118`` echoes as sync markers when the firmware has M118 (else ``M105``).
    """

    timeout: float = HOST_TIMEOUT
    poke_after: float = HOST_POKE_AFTER
    long_timeout: float = HOST_LONG_TIMEOUT
    boot_wait: float = HOST_BOOT_WAIT
    connect_timeout: float = HOST_CONNECT_TIMEOUT
    rx_buffer: int = HOST_RX_BUFFER
    slots: int | None = None
    window: int | None = None
    history: int = HOST_HISTORY
    max_resends: int = HOST_MAX_RESENDS
    autoreport: int = 2
    tagged_sync: bool = True


@dataclass
class Stats:
    """Counters of one print, owned by :class:`Protocol` (read by progress and the summary)."""

    lines: int = 0  #: job lines sent (each counted once)
    resends: int = 0  #: resend requests acted upon
    resent_lines: int = 0  #: lines sent again because of them
    timeouts: int = 0  #: pokes after a silence
    probes: int = 0  #: end-of-job probes for the firmware's word that it has the last line
    acked: int = 0  #: the job's number of the last of its lines acknowledged (as the file counts)
    acked_layer: int = 0  #: its layer
    acked_z: float = 0.0  #: its z (mm)
    started: float | None = None  #: ``now`` when the first job line was sent
    finished: float | None = None  #: ``now`` when the job was done
    hotend: tuple[float, float | None] | None = None  #: (current, target) °C
    bed: tuple[float, float | None] | None = None
    firmware: str = ""  #: the M115 FIRMWARE_NAME line
    capabilities: dict[str, bool] = field(default_factory=dict)
    advanced_ok: bool = False  #: the firmware answers ``ok N… P… B…``
    #: what the firmware reported that was not fatal (an unknown command, an error it went on
    #: from), the first :data:`MAX_WARNINGS`: ``(layer, command, message)``, the command being
    #: executed then (the oldest job line not yet acknowledged; ``""`` if none) and its layer
    #: as the file numbers it (None: before the first)
    warnings: list[tuple[int | None, str, str]] = field(default_factory=list)
    warning_count: int = 0  #: all of them
    pauses: int = 0  #: times the printer asked to pause (``//action:pause``)
    paused_s: float = 0.0  #: time spent paused, resumes done
    paused_since: float | None = None  #: ``now`` when the pause under way began
    #: times the printer waited for its user (an ``M0``/``M1``: ``busy: paused for user``, or
    #: a host prompt shown), and the time it waited, from the first sign of each wait
    user_waits: int = 0
    user_wait_s: float = 0.0
    user_waiting_since: float | None = None
    display: str = ""  #: the text of the last ``M117`` the job sent (the printer's display)


# flags of a line in flight
_LONG = 1
_M105 = 2
_HEAT = 4
_JOB = 8
_SYNC = 16  # a sync marker sent by the host (tagged M118, or M105 without M118)
_M110 = 32  # sets the line number when *executed*: nothing numbered may follow until its ok
_BARE = -1  # the "number" of an unnumbered line

MAX_WARNINGS = 50
_OURS = ("M118 fabpore", "M105", "M108", "M115", "M155", "M110")


def _ours(unknown: str) -> bool:
    """Whether an ``Unknown command: "…"`` echo names a (corrupted) bare command of ours."""
    q = unknown.find('"')
    text = unknown[q + 1 :] if q >= 0 else unknown
    return text.startswith(_OURS)


class Protocol:
    """The host side of Marlin's serial protocol, without I/O.

    Parameters
    ----------
    job
        The commands to print.
    options
        Timeouts, buffer sizes, window.
    resume
        Commands to send (numbered) before the job continues, e.g. from
        :func:`~fabpore.host.job.resume_commands`; the job continues with its own line numbers.
    where
        Names the printer (its port) in error messages.

    Examples
    --------
    >>> from fabpore.host.job import Job
    >>> p = Protocol(Job(["G28", "G1 X10"]))
    >>> p.start(0.0)
    b''
    >>> p.feed("start", 0.0)
    b'N0 M110 N0*125\\n'
    """

    def __init__(
        self,
        job: Job,
        *,
        options: HostOptions | None = None,
        resume: list[str] | None = None,
        where: str = "printer",
    ) -> None:
        self.job = job
        self.where = where
        self.options = options or HostOptions()
        self.state = State.CONNECTING
        self.stats = Stats()
        #: an error that ended the job after the safe shutdown (a refused line)
        self.failure: FabporeError | None = None
        opts = self.options
        self._fifo: deque[tuple[int, int, int, int]] = deque()  # (number, size, flags, m105 seq)
        self._bytes = 0  # total size of the FIFO
        self._long = 0  # long commands in the FIFO
        self._m110 = 0  # M110 lines in the FIFO
        self._history: OrderedDict[int, tuple[bytes, int, int, float, int]] = OrderedDict()
        self._resend_queue: deque[int] = deque()
        self._urgent: deque[str] = deque()  # bare commands that jump the queue
        #: what the printer waits for its user on (``busy: paused for user``: an M0/M1, a
        #: filament change): its prompt (``//action:prompt_begin``) or ``""``; None when not
        self.waiting_for_user: str | None = None
        self._prompt = ""
        self._out: list[bytes] = []  # committed to the FIFO, not yet returned by poll()
        self._control: deque[str] = deque(resume or ())  # numbered commands before the job
        self._resume_at = job.number + 1 if resume else None
        #: the job's first line this stream sends (a resume's line; 1 otherwise)
        self.first_line = job.number + 1
        self._pending: str | None = None  # next job command, pulled but not yet sent
        self._pending_data: tuple[int, bytes] | None = None  # ... and its numbered form
        self._next = 1  # number of the next numbered line
        self._last = 0  # highest number sent
        self._slots = opts.slots or HOST_DEFAULT_SLOTS
        self._b_seen: list[int] = []  # ADVANCED_OK's B in the handshake's oks
        self._t0 = 0.0
        self._saw_start = False
        self._saw_any = False
        # handshake
        self._hs_step = ""  # "M110", "M115", "M155"
        self._hs_sent = 0.0
        self._hs_tries = 0
        # timeouts
        self._progress = 0.0
        self._last_poke = -1e300
        self._last_m108 = -1e300
        self._heating_at = -1e300  # last heating-wait report ("W:")
        self._heat = 0  # heating waits (M109/M190 …) in the FIFO
        # resends
        self._error_hint: int | None = None
        self._have_hint = False
        self._expect_resend_ok = False
        self._resend_ok_votes = 5  # ≥ 0: 2.1 form (Resend + ok); < 0: 2.0.9 form
        self._resend_n: int | None = None
        self._same = 0
        self._stale = 0
        self._slow = False  # one line at a time while recovering from a resend
        self._garbage_oks = 0  # oks still to come for garbage the firmware ran (not ours)
        self._halting = False  # M112 sent: nothing more goes out
        self._missing_n: int | None = None  # a requested line that is not in the history
        self._missing = 0
        self._confirmed = 0  # highest line the firmware has positively reported having
        self._probe_at: float | None = None  # when the end-of-job probe was sent
        # syncs: tagged M118 echoes (exact), or M105 answers (counted) without M118
        self._tagged = False
        self._tag_seen = False
        self._tag_unknown = False
        self._sync_sent = 0  # seq of the next sync
        self._sync_answered = -1  # highest seq proven answered
        self._m105_answers = 0
        self._pokes = 0  # pokes since the last progress
        self._need_barrier = -1  # seq of the sync that must be answered; -1: none; -2: to send
        self._since_barrier = 0  # numbered lines sent since the last sync
        self._cancel_base: int | None = None

    # --- the public face ---------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """True when nothing more will be sent or awaited."""
        return self.state in (State.DONE, State.CANCELLED, State.FAILED)

    @property
    def in_flight(self) -> int:
        """Lines sent and not yet acknowledged (as far as the host can tell)."""
        return len(self._fifo)

    def _user_wait(self, prompt: str | None, now: float) -> None:
        """The printer waits for its user on *prompt* (None: no longer), counted in stats."""
        s = self.stats
        if prompt is not None and s.user_waiting_since is None:
            s.user_waits += 1
            s.user_waiting_since = now
        elif prompt is None and s.user_waiting_since is not None:
            s.user_wait_s += now - s.user_waiting_since
            s.user_waiting_since = None
        self.waiting_for_user = prompt

    def press_continue(self) -> None:
        """The user's Continue for a printer waiting on them (:attr:`waiting_for_user`): a
        bare ``M108`` ahead of every queued line, which Marlin's emergency parser takes while
        its queue is blocked (safe to call from another thread)."""
        self._urgent.append("M108")

    @property
    def waiting_for_heat(self) -> bool:
        """True while an M109/M190 is unacknowledged."""
        return self._heat > 0

    def start(self, now: float) -> bytes:
        """Begin: the port has just been opened."""
        self._t0 = now
        self._progress = now
        return b""

    def feed(self, line: str, now: float) -> bytes:
        """:meth:`receive` one reply line, then :meth:`poll`."""
        self.receive(line, now)
        return self.poll(now)

    def cancel(self, now: float) -> None:
        """Stop the job and run the safe shutdown (``M108`` first if the firmware is waiting)."""
        if self.state in (State.CONNECTING, State.HANDSHAKE):
            self.state = State.CANCELLED
            return
        if self.done or self.state is State.CANCELLING:
            return
        if self.waiting_for_heat:
            self._urgent.append("M108")
        self._begin_shutdown(now)

    # --- receiving ---------------------------------------------------------------------------

    def receive(self, line: str, now: float) -> None:
        """Take one reply line (without its newline).

        Raises
        ------
        PrinterError
            On a fatal firmware message, a reset during the job, or a resend that cannot be served.
        """
        if self.done:
            return
        if line.startswith("fabpore-"):
            self._on_tag(line.strip(), now)
            return
        r = classify(line)
        kind = r.kind
        self._saw_any = True
        if self._have_hint and kind is not Kind.RESEND:
            # an error line whose "Resend:" was lost or garbled: act on the error's Last Line
            hint = self._error_hint
            self._have_hint = False
            self._error_hint = None
            self._request_resend(hint, now)
            if self._resend_ok_votes >= 0:
                if kind is Kind.OK and r.slots is None and r.number is None and r.temps is None:
                    self._progress = now
                    return  # the resend's own "ok" (its "Resend:" line was lost)
                if kind is Kind.OTHER:
                    self._expect_resend_ok = True
                    return  # most likely the garbled "Resend:" itself
        if self._expect_resend_ok:
            self._expect_resend_ok = False
            if kind is Kind.OK and r.slots is None and r.number is None and r.temps is None:
                self._resend_ok_votes = min(self._resend_ok_votes + 1, 10)
                self._progress = now
                return  # the "ok" that Marlin 2.1 sends after "Resend:"
            if kind is Kind.LINE_ERROR or kind is Kind.RESEND or r.slots is not None:
                # 2.0.9 evidence: straight on to the next bounce, or an ADVANCED_OK "ok" (a
                # 2.1 resend's own ok is a plain one). A lost ok looks the same once in a while.
                self._resend_ok_votes = max(self._resend_ok_votes - 1, -10)
        if kind is Kind.OK:
            if self.waiting_for_user is not None:
                self._user_wait(None, now)
            self._on_ok(r, now)
        elif kind is Kind.TEMPS:
            self._temps(r)
            if "W:" in r.text:
                self._progress = now  # heating wait: alive and busy
                self._heating_at = now
        elif kind is Kind.BUSY:
            self._progress = now
            if "paused for user" in r.text and self.waiting_for_user is None:
                self._user_wait(self._prompt, now)
        elif kind is Kind.LINE_ERROR:
            self._progress = now
            self._error_hint = None if r.number is None else r.number + 1
            self._have_hint = True
        elif kind is Kind.RESEND:
            self._progress = now
            n = self._resolve_resend(r.number)
            if (
                self._have_hint
                and r.number is not None
                and r.number == self._error_hint
                and r.number - 1 <= self._last
            ):
                # "Last Line: X" and "Resend: X+1" agree: the firmware has accepted line X
                self._confirmed = max(self._confirmed, r.number - 1)
            self._have_hint = False
            self._error_hint = None
            if self._resend_ok_votes >= 0:
                self._expect_resend_ok = True
            self._request_resend(n, now)
        elif kind is Kind.ACTION:
            self._on_action(r.text, now)
        elif kind is Kind.FATAL:
            self._fail(f"the printer halted {self._at()}: {r.text}")
        elif kind is Kind.START:
            if self.state is State.CONNECTING:
                self._saw_start = True
            elif self.state is State.HANDSHAKE:
                self._saw_start = True
                self._hs_step = ""  # rebooted during the handshake: start it again
            else:
                self._fail(f"the printer reset (it sent 'start') {self._at()}; the job is lost")
        elif kind is Kind.CAP:
            cap = parse_capability(r.text)
            if cap is not None:
                self.stats.capabilities[cap[0]] = cap[1]
        elif kind is Kind.FIRMWARE:
            self.stats.firmware = r.text
        elif kind is Kind.ERROR or (kind is Kind.OTHER and "Unknown command" in r.text):
            if self._hs_step == "M118" and "M118" in r.text:
                self._tag_unknown = True
            elif kind is Kind.ERROR or self._in_flight(r.text):
                self._warn(r.text)  # the job's: a command this firmware lacks, an error
            elif not _ours(r.text):
                # a fragment left by an RX flush, run as an unnumbered line: its ok follows
                # and must not be counted for one of ours (line noise, not the job's doing)
                self._garbage_oks += 1

    def _in_flight(self, unknown: str) -> bool:
        """Whether an ``Unknown command: "…"`` echo names a job line in flight, whole: a
        command this firmware does not have (``M73`` without ``SET_PROGRESS_MANUALLY``, a
        Prusa-only code), whose ok is that line's. A flushed fragment is never a whole line:
        it has lost its ``N`` word or its checksum, which Marlin reports as errors instead.
        """
        q = unknown.find('"')
        if q < 0 or not unknown.endswith('"'):
            return False
        text = unknown[q + 1 : -1]
        if not text.isascii():
            return False
        h = self._history
        for number, *_ in self._fifo:
            meta = h.get(number) if number >= 0 else None
            if meta is not None and meta[0] == numbered(number, text):  # the line as sent
                return True
        return False

    def _on_tag(self, text: str, now: float) -> None:
        if text == "fabpore-hello":
            self._tag_seen = True
            return
        head, _, tag = text.partition(" ")
        a, _, b = tag.partition("-")
        if head != "fabpore-sync" or not a.isdigit() or a != b:
            return  # garbled: as if lost
        k = int(a)
        if not self._tagged or k >= self._sync_sent:
            return
        self._progress = now
        self._pokes = 0
        if k > self._sync_answered:
            self._sync_answered = k
        fifo = self._fifo
        for i, e in enumerate(fifo):
            if e[2] & _SYNC and e[3] == k:
                # every line sent before sync k has been processed; the sync's own ok follows
                for _ in range(i):
                    self._pop_front()
                return

    def _on_action(self, text: str, now: float) -> None:
        """The printer's own Pause, Resume and Cancel (Marlin's ``HOST_ACTION_COMMANDS``), as
        OctoPrint takes them: ``pause``/``paused`` stops handing out job lines (what is queued
        runs out; a printer set up to park does so itself), ``resume``/``resumed`` goes on,
        ``cancel`` runs the safe shutdown and ends the print as failed. Other actions
        (prompts, notifications) are not the job's."""
        self._progress = now
        words = text.split(":", 1)[1].split()
        name = words[0] if words else ""
        s = self.stats
        if name == "prompt_begin":  # HOST_PROMPT_SUPPORT: what the printer will wait on
            self._prompt = " ".join(words[1:])
        elif name == "prompt_show" and self._prompt:
            self._user_wait(self._prompt, now)
        elif name == "prompt_end":
            self._prompt = ""
        if name in ("pause", "paused"):
            if self.state is State.PRINTING and s.paused_since is None:
                s.pauses += 1
                s.paused_since = now
        elif name in ("resume", "resumed"):
            self._unpause(now)
        elif (
            name == "cancel"
            and self.state in (State.PRINTING, State.FINISHING)
            and self.failure is None
        ):
            self.failure = PrinterError(
                self.where, f"the print was cancelled on the printer {self._at()}"
            )
            self._unpause(now)
            self._begin_shutdown(now)

    def _unpause(self, now: float) -> None:
        s = self.stats
        if s.paused_since is not None:
            s.paused_s += now - s.paused_since
            s.paused_since = None

    @property
    def paused(self) -> bool:
        """The printer asked to pause and has not asked to resume."""
        return self.stats.paused_since is not None

    def _warn(self, text: str) -> None:
        s = self.stats
        s.warning_count += 1
        if len(s.warnings) < MAX_WARNINGS:
            s.warnings.append((*self._executing(), text))

    def _executing(self) -> tuple[int | None, str]:
        """The layer and command of the oldest job line not yet acknowledged (the one Marlin
        is executing when it reports something), or the acknowledged layer and ``""``."""
        for number, _, flags, _ in self._fifo:
            meta = self._history.get(number) if flags & _JOB else None
            if meta is not None:  # b"N12 G1 X5*93\n" → "G1 X5"
                text = meta[0].decode("ascii", "replace").rstrip("\n").rpartition("*")[0]
                return self.job.layer_name(meta[2]), text.partition(" ")[2]
        return self.job.layer_name(self.stats.acked_layer), ""

    def _fail(self, what: str) -> None:
        self.state = State.FAILED
        raise PrinterError(self.where, what)

    def _at(self) -> str:
        s = self.stats
        if s.started is None:
            return "during the handshake"
        layer = self.job.layer_text(s.acked_layer)
        return f"after line {s.acked} ({layer + ', ' if layer else ''}z {s.acked_z:.2f} mm)"

    def _temps(self, r: Reply) -> None:
        if not r.temps:
            return
        if "T" in r.temps:
            self.stats.hotend = r.temps["T"]
        elif "T0" in r.temps:
            self.stats.hotend = r.temps["T0"]
        if "B" in r.temps:
            self.stats.bed = r.temps["B"]

    def _on_ok(self, r: Reply, now: float) -> None:
        self._progress = now
        if r.slots is not None and self.state is State.HANDSHAKE:
            # the ring is empty during the handshake, so B = BUFSIZE − 1; learnt there only,
            # from the value most oks agree on (a garbled B9 must not widen the window)
            self.stats.advanced_ok = True
            self._b_seen.append(r.slots)
        if self.state is State.HANDSHAKE:
            self._handshake_ok(now)
            return
        if self.state is State.CONNECTING:
            return
        self._pokes = 0
        fifo = self._fifo
        if r.temps is not None:
            self._temps(r)
        if r.temps is not None and not self._tagged:
            # Without tags, the k-th "ok T:" comes from the k-th M105 sent or a later one (lost
            # ones give none), and the firmware processes in order: a lower bound to prove the
            # end by; the window pops through the oldest M105 in flight.
            self._m105_answers += 1
            self._sync_answered = max(self._sync_answered, self._m105_answers - 1)
            for i, e in enumerate(fifo):
                if e[2] & _M105:
                    for _ in range(i + 1):
                        self._pop_front()
                    break
            return
        if not fifo:
            return
        n = r.number
        if self.stats.advanced_ok and self.state is not State.HANDSHAKE:
            # ADVANCED_OK: an ok without N is an unnumbered command's
            if n is None:
                i = next((j for j, e in enumerate(fifo) if e[0] < 0), -1)
                if i >= 0:
                    e = fifo[i]
                    del fifo[i]
                    self._account_removed(e)
                elif self._garbage_oks > 0:
                    self._garbage_oks -= 1
                return
            # N is believed only where it agrees with the count (replies carry no checksum,
            # and a mangled N that popped several lines at once would overfill the RX buffer);
            # lost oks are repaired by the syncs, as without ADVANCED_OK
            i = next((j for j, e in enumerate(fifo) if e[0] >= 0), -1)
            if i < 0 or n < fifo[i][0]:
                return  # an ok for a line already accounted for
            e = fifo[i]
            if n == e[0]:
                self._confirmed = max(self._confirmed, n)
            del fifo[i]
            self._account_removed(e)
            return
        if self._garbage_oks > 0:
            self._garbage_oks -= 1
            return
        i = 0
        if not self._tagged and fifo[0][2] & _M105:
            # without tags, a plain ok is not an M105's (those answer "ok T:")
            i = next((j for j, e in enumerate(fifo) if not e[2] & _M105), -1)
            if i < 0:
                return
        e = fifo[i]
        del fifo[i]
        self._account_removed(e)

    def _pop_front(self) -> None:
        e = self._fifo.popleft()
        self._account_removed(e)

    def _account_removed(self, e: tuple[int, int, int, int]) -> None:
        number, size, flags, _ = e
        self._bytes -= size
        if flags & _LONG:
            self._long -= 1
        if flags & _M110:
            self._m110 -= 1
        if flags & _HEAT:
            self._heat -= 1
        if number >= 0:
            s = self.stats
            if flags & _JOB:
                meta = self._history.get(number)
                if meta is not None:  # the job's own number: the file's, whatever was skipped
                    s.acked, s.acked_layer, s.acked_z = meta[4], meta[2], meta[3]
                else:
                    s.acked = number
            if self._resend_n is not None and number >= self._resend_n:
                # the re-sent line went through: the resend episode is over
                self._resend_n = None
                self._slow = False
                self._same = 0
                self._stale = 0

    # --- resends -----------------------------------------------------------------------------

    def _resolve_resend(self, n: int | None) -> int | None:
        """Pick the resend number from the Resend line and the error's Last Line + 1."""
        hint = self._error_hint if self._have_hint else None
        candidates = [c for c in (n, hint) if c is not None and c in self._history]
        if candidates:
            return min(candidates)
        return n if n is not None else hint

    def _request_resend(self, n: int | None, now: float) -> None:
        if self.state is State.HANDSHAKE:
            if self._hs_step == "M110":
                self._hs_sent = -1e300  # re-send M110 at once
            return
        if n is None or self.state in (State.CONNECTING,):
            return
        if self._cancel_base is not None and n < self._cancel_base:
            n = self._cancel_base
        if n > self._last:
            return  # not sent yet (the firmware's counter is ahead): nothing to re-send
        if n not in self._history:
            # a garbled number (replies carry no checksum) or a really old line: only a request
            # that comes again and again is believed
            self._missing = self._missing + 1 if n == self._missing_n else 1
            self._missing_n = n
            if self._missing < 3:
                return
            oldest = next(iter(self._history), None)
            self._fail(
                f"the printer asked again for line {n}, which is no longer kept "
                f"(the oldest kept is {oldest}) {self._at()}"
            )
        if n == self._resend_n:
            if self._resend_queue and self._resend_queue[0] == n:
                return  # n has not even been re-sent yet
            if self._stale > 0:
                # caused by a line already in flight when the first request came — or a genuine
                # new request: later lines will tell, and the end of the job checks
                self._stale -= 1
                return
            self._same += 1
            if self._same >= self.options.max_resends:
                self._fail(
                    f"the printer keeps asking for line {n} ({self._same} times): "
                    f"communication stuck {self._at()}"
                )
        else:
            self._same = 1
        self._resend_n = n
        stale = 0
        keep: deque[tuple[int, int, int, int]] = deque()
        for e in self._fifo:
            if e[0] >= n:
                if e[0] > n:
                    stale += 1
                self._account_removed_quiet(e)
            else:
                keep.append(e)
        self._fifo = keep
        self._stale = stale
        self._resend_queue = deque(k for k in self._history if n <= k <= self._last)
        self._slow = False  # set once the first re-sent line is out
        self._probe_at = None
        self.stats.resends += 1

    def _account_removed_quiet(self, e: tuple[int, int, int, int]) -> None:
        self._bytes -= e[1]
        if e[2] & _LONG:
            self._long -= 1
        if e[2] & _M110:
            self._m110 -= 1
        if e[2] & _HEAT:
            self._heat -= 1

    # --- sending -----------------------------------------------------------------------------

    def poll(self, now: float) -> bytes:
        """Bytes to send now (possibly ``b""``).

        Raises
        ------
        PrinterError
            When the printer stays silent past the timeout.
        """
        st = self.state
        if st is State.PRINTING or st is State.FINISHING or st is State.CANCELLING:
            return self._poll_stream(now)
        if st is State.CONNECTING:
            if self._saw_start or now - self._t0 >= self.options.boot_wait:
                self.state = State.HANDSHAKE
                return self._poll_handshake(now)
            return b""
        if st is State.HANDSHAKE:
            return self._poll_handshake(now)
        return b""

    def _poll_handshake(self, now: float) -> bytes:
        opts = self.options
        if now - self._t0 > opts.connect_timeout + opts.boot_wait:
            self._fail(
                f"no answer to the handshake ({self._hs_step or 'M110'}) within "
                f"{opts.connect_timeout:g} s: is it a Marlin printer, at the right baud rate?"
            )
        if not self._hs_step:
            self._hs_step = "M110"
            self._hs_tries = 0
            self._hs_sent = -1e300
        retry = max(1.0, opts.poke_after / 2)
        if now - self._hs_sent < retry:
            return b""
        self._hs_sent = now
        self._hs_tries += 1
        if self._hs_step == "M110":
            data = numbered(0, "M110 N0")
            self._history.clear()
            self._history[0] = (data, 0, 0, 0.0, 0)
            return data
        if self._hs_step == "M115":
            return b"M115\n"
        if self._hs_step == "M118":
            self._tag_seen = self._tag_unknown = False
            return b"M118 fabpore-hello\n"
        return f"M155 S{opts.autoreport}\n".encode()

    def _handshake_ok(self, now: float) -> None:
        step = self._hs_step
        if step == "M110":
            self._hs_step = "M115"
            self._hs_tries = 0
            self._hs_sent = -1e300
        elif step == "M115":
            caps = self.stats.capabilities
            if not self.stats.firmware and not caps and self._hs_tries < 3:
                self._hs_sent = -1e300  # answered without capabilities (garbled?): ask again
                return
            if caps.get("AUTOREPORT_TEMP") and self.options.autoreport > 0:
                self._hs_step = "M155"
                self._hs_sent = -1e300
            else:
                self._after_caps(now)
        elif step == "M155":
            self._after_caps(now)
        elif step == "M118":
            if self._tag_seen or self._tag_unknown or self._hs_tries >= 2:
                self._tagged = self._tag_seen
                self._begin_printing(now)
            else:
                self._hs_sent = -1e300  # the echo was lost or garbled: ask once more

    def _after_caps(self, now: float) -> None:
        if self.options.tagged_sync:
            self._hs_step = "M118"
            self._hs_tries = 0
            self._hs_sent = -1e300
        else:
            self._begin_printing(now)

    def _begin_printing(self, now: float) -> None:
        if self._b_seen and self.options.slots is None:
            b = max(set(self._b_seen), key=lambda v: (self._b_seen.count(v), -v))
            self._slots = max(1, min(b + 1, 64))
        self.state = State.PRINTING
        self._hs_step = ""
        self._progress = now
        self._next = 1
        self._last = 0

    def _begin_shutdown(self, now: float) -> None:
        self.state = State.CANCELLING
        self._pending = None
        self._resend_queue.clear()
        self._control.clear()
        base = self._last + 1
        self._cancel_base = base
        self._control.append(f"M110 N{base}")
        self._control.extend(shutdown_commands(self.job.state, self.job.limits))
        self._resume_at = None
        self._progress = now

    def _fits(self, size: int) -> bool:
        fifo = self._fifo
        n = len(fifo)
        if n == 0:
            return True
        window = self.options.window
        if window is not None and n >= window:
            return False
        if self._slow:
            # after a rewind, one re-sent line at a time until one is acknowledged: the lines
            # still in transit from before the request bounce one by one, each flushing the
            # firmware's RX buffer, and they must not push our re-sent lines out of it
            return False
        ring = max(1, self._slots - 1)
        beyond = self._bytes
        for i in range(min(ring, n)):
            beyond -= fifo[i][1]
        return beyond + size <= self.options.rx_buffer - 1

    def _send(self, number: int, data: bytes, flags: int, out: list[bytes]) -> None:
        seq = 0
        if flags & _M105 and not self._tagged:
            flags |= _SYNC  # without tags every M105 is a sync: its answer is counted
        if flags & _SYNC:
            seq = self._sync_sent
            self._sync_sent += 1
            self._since_barrier = 0
            if self._need_barrier == -2:
                self._need_barrier = seq
        elif number >= 0:
            self._since_barrier += 1
            self._need_barrier = -2  # a barrier must follow
        self._fifo.append((number, len(data), flags, seq))
        self._bytes += len(data)
        if flags & _LONG:
            self._long += 1
        if flags & _M110:
            self._m110 += 1
        if flags & _HEAT:
            self._heat += 1
        out.append(data)

    def _sync(self, out: list[bytes]) -> None:
        if self._tagged:
            k = self._sync_sent
            self._send(_BARE, b"M118 fabpore-sync %d-%d\n" % (k, k), _SYNC, out)
        else:
            self._send(_BARE, b"M105\n", _M105, out)

    def _flags(self, command: str) -> int:
        c = command[:1]
        if c != "G" and c != "M":
            return 0
        if command.startswith(("G1 ", "G0 ")):
            return 0
        code = command_code(command)
        flags = 0
        if code in LONG_CODES:
            flags |= _LONG
        if code in HEAT_WAIT_CODES:
            flags |= _HEAT
        if code == "M105":
            flags |= _M105
        elif code == "M110":
            flags |= _M110
        return flags

    def _numbered(
        self, command: str, flags: int, out: list[bytes], data: bytes | None = None
    ) -> None:
        number = self._next
        if data is None:
            data = numbered(number, command)
        h = self._history
        state = self.job.state
        h[number] = (data, flags, state.layer, state.z, self.job.number)
        if len(h) > self.options.history:
            h.popitem(last=False)
        self._last = number
        self._next = number + 1
        if command.startswith("M110 "):
            words = command.split()
            if len(words) == 2 and words[1][:1] == "N" and words[1][1:].isdigit():
                self._next = int(words[1][1:]) + 1
        self._send(number, data, flags, out)

    def _poll_stream(self, now: float) -> bytes:
        # Lines go to self._out as they are committed to the FIFO: if the job's iterator raises
        # (Ctrl-C inside a slicer), the lines already numbered are sent by the next poll.
        out = self._out
        opts = self.options
        fifo = self._fifo
        if fifo or 0 <= self._need_barrier > self._sync_answered:
            idle = now - self._progress
            if idle > (opts.long_timeout if self._long > 0 else opts.timeout):
                self._fail(
                    f"no answer from the printer for {idle:.1f} s {self._at()} "
                    f"({len(fifo)} lines unacknowledged)"
                )
            if (
                not self._halting
                and idle >= opts.poke_after
                and now - self._last_poke >= opts.poke_after
                and (self._pokes < 2 or self._long == 0)
            ):
                # a silence: lost oks, or a busy printer. A sync says which lines it has read.
                # (During a long command, at most two: they wait in its receive buffer.)
                self._last_poke = now
                self._pokes += 1
                self.stats.timeouts += 1
                self._sync(out)
        if (
            self.state is State.CANCELLING
            and self._heat > 0
            and self._heating_at > self._last_m108 + 0.5
            and not self._urgent
        ):
            # M108 ends only the wait under way: a queued M109/M190 that starts waiting (its
            # reports say "W:") gets one too
            self._urgent.append("M108")
        while self._urgent:
            command = self._urgent.popleft()
            if command == "M108":
                self._last_m108 = now
            self._send(_BARE, (command + "\n").encode("ascii"), self._flags(command), out)
        while not self._halting:
            if self._m110 > 0:
                # Marlin takes an M110's number when it reads the line *and again* when it runs
                # it: a numbered line sent in between would be counted twice
                break
            if self._resend_queue:
                number = self._resend_queue[0]
                data, flags = self._history[number][:2]
                if not self._fits(len(data)):
                    break
                self._resend_queue.popleft()
                self._slow = self._resend_n is not None
                self.stats.resent_lines += 1
                self._last = max(self._last, number)
                self._send(number, data, flags, out)
                continue
            if self._control:
                command = self._control[0]
                if not self._fits(len(command) + 12):
                    break
                self._control.popleft()
                self._numbered(command, self._flags(command), out)
                if not self._control and self._resume_at is not None:
                    # resume: continue with the job's own numbers
                    self._control.append(f"M110 N{self._resume_at - 1}")
                    self._resume_at = None
                continue
            if self.state is not State.PRINTING or self.stats.paused_since is not None:
                break  # (paused: no job line until the printer asks to resume)
            job_command = self._pending
            if job_command is None and self.job.pause_active and self.job.holding:
                if not fifo:  # waiting for the user, not the printer: no silence to time
                    self._progress = now
                break  # the user's pause: parked until they resume
            if job_command is None:
                self._pending_data = None
                try:
                    job_command = self.job.next_command()
                except FabporeError as e:
                    # a refused line: nothing of it is sent; shut down safely, then report
                    self.failure = e
                    self._begin_shutdown(now)
                    continue
                if job_command is None:
                    self.state = State.FINISHING
                    break
                if command_code(job_command) == "M112":
                    # an emergency stop asked for by the job: bare and at once, jumping the queue
                    # (Marlin's emergency parser takes it even when its command ring is full)
                    self.stats.lines += 1
                    out.append(b"M112\n")
                    self._halting = True
                    break
                self._pending = job_command
            pending = self._pending_data
            if pending is None or pending[0] != self._next:
                pending = self._pending_data = (self._next, numbered(self._next, job_command))
            if not self._fits(len(pending[1])):
                break
            self._pending = None
            if self.stats.started is None:
                self.stats.started = now
            self.stats.lines += 1
            if job_command.startswith("M117"):
                self.stats.display = job_command[4:].strip()
            self._numbered(job_command, self._flags(job_command) | _JOB, out, pending[1])
        if (
            not out
            and not self._halting
            and self.state is not State.PRINTING
            and not self._resend_queue
            and not self._control
            and not self._urgent
        ):
            self._check_finished(now, out)
        data = b"".join(out)
        out.clear()
        return data

    def _check_finished(self, now: float, out: list[bytes]) -> None:
        """Everything is sent: prove that the firmware has the last line, then finish.

        A sync answered after the last line proves that every line before it was *read*; a line
        dropped silently by the firmware's RX flush after an error would still be missing. So
        the end also needs positive word of the last line: ``ok N<last>`` (ADVANCED_OK), or the
        firmware's own "Last Line: <last>". That is got with a probe, ``N<last+1> M105`` with a
        deliberately wrong checksum: Marlin checks the line number first, so it answers either
        "checksum mismatch, Last Line: <last>" (it has every line) or "Line Number is not Last
        Line Number+1, Last Line: <k>" and a resend (then line k+1 is sent again) — and runs
        nothing either way.
        """
        if self._need_barrier == -2:
            if self._fits(32):
                self._sync(out)
            return
        if self._need_barrier >= 0 and self._sync_answered < self._need_barrier:
            return
        if self._last > 0 and self._confirmed < self._last:
            if self._probe_at is not None and now - self._probe_at < self.options.poke_after:
                return  # wait for the answer to the probe
            self.stats.probes += 1
            if self.stats.probes > 2 * self.options.max_resends:
                self._fail(f"the printer never confirmed line {self._last} {self._at()}")
            self._probe_at = now
            body = b"N%d M105" % (self._last + 1)
            out.append(body + b"*%d\n" % (reduce(xor, body, 0) ^ 0x5A))  # wrong on purpose
            return
        self.stats.finished = now
        self.state = State.CANCELLED if self.state is State.CANCELLING else State.DONE
