"""A job's objects (a batch's realizations, a plate's parts) and skipping the cancelled ones.

OctoPrint's Cancel Objects plugin does this on the host: it finds the labels slicers put
around each object's lines and does not send the moves of the objects cancelled. fabpore's
``print-now --cancel-object NAME`` does the same, with any firmware, for the labels of

* fabpore, PrusaSlicer and OctoPrint: ``; printing object NAME`` … ``; stop printing object
  NAME`` (PrusaSlicer writes ``NAME id:K copy C``: the name before `` id:`` is taken too);
* CuraEngine: ``;MESH:NAME`` before each object's lines (``;MESH:NONMESH``: none);
* Marlin's ``CANCEL_OBJECTS``: ``M486 S<index>`` (the object named by its index; ``S-1``:
  none), the command itself still sent.

An object ends at its stop label, at the next object's label and at a layer's start or end
(``;LAYER:``, ``;TIME_ELAPSED:``): a file's end G-code is no object's, even where the last
object has no stop label (CuraEngine's). While a cancelled object is active, its moves
(``G0``–``G3``, ``G5``) are not sent; every other command is (temperatures, fan, modes,
``G92``). Marlin's own cancel keeps the head where it is and sets E to each move's target
without extruding; the host, not sending the moves, leaves the printer where the last sent
move took it and follows where the file would be (:class:`Resync`). Before the next command
sent that depends on it, it puts back what that command relies on: E's coordinate
(``G92 E…``), the position (all of it before a deposit, an arc or a ``G28``; the axes a
travel does not give; none for a retraction), the filament the cancelled object's
retractions and primes would have left in the nozzle (fed on the spot before the next
deposit: a layer change retracts outside every object and primes in the layer's first), and
the feed rate, so that the rest of the file runs as written.
"""

from __future__ import annotations

from fabpore.machine import MachineState, parameters

__all__ = ["MOTION_CODES", "Resync"]

#: Moves a cancelled object's lines lose (Marlin's G0–G3 and its Bézier G5).
MOTION_CODES = frozenset({"G0", "G1", "G2", "G3", "G5"})

#: mm (and mm/min): what the printer and the file may differ by and still be taken as equal.
_SAME = 1e-9


class Resync:
    """Where the file would have the printer, while its moves are not sent, and what puts the
    printer back there before the next command that needs it.

    Two things drift while moves are held back: the position, and the filament's place in the
    nozzle. A cancelled object's deposits (moves that extrude) are meant to go; its
    retractions and primes are not: the retraction before a layer change is outside every
    object and its prime inside the layer's first, so leaving out that object's moves whole
    would leave the printer a retraction behind for the rest of the print. They add up in
    :attr:`level`, which is fed (or drawn back) on the spot before the next deposit sent.

    Parameters
    ----------
    printer : MachineState
        The state the commands sent set up (the job's); copied, as the file's, at the start.

    Attributes
    ----------
    file : MachineState
        The state the file's commands would set up.
    level : float
        Filament the held moves would have fed without depositing (primes positive,
        retractions negative), mm.
    feed : float
        The feed rate of the last of those (mm/min; 0: none yet).
    """

    __slots__ = ("feed", "file", "level")

    def __init__(self, printer: MachineState) -> None:
        self.file = printer.copy()
        self.level = 0.0
        self.feed = 0.0

    def hold(self, command: str) -> None:
        """A move not sent: followed in the file's state; what it feeds without depositing
        (it moves no X or Y) or draws back counts in :attr:`level`."""
        f = self.file
        fed, x, y = f.filament, f.x, f.y
        f.apply(command)
        fed = f.filament - fed
        if fed < -_SAME or (fed > _SAME and (f.x, f.y) == (x, y)):
            self.level += fed
            self.feed = f.f

    def fixups(self, printer: MachineState, code: str, rest: str) -> tuple[list[str], bool]:
        """The commands to send before *code* (*rest* its parameters) so that it runs as in
        the file, and whether the printer is then in step with the file.

        E's coordinate; the axes the command relies on: every axis
        before a move that extrudes (it must start where the file's does), an arc or a
        ``G5``; the axes an absolute travel does not give; those a relative travel or a
        ``G92`` gives; those a ``G28`` does not home; none before a move of E alone (a
        retraction). Before a move that extrudes, the filament :attr:`level` held back, fed
        there at its own feed rate. Last the feed rate, unless the command gives its own.
        The rest waits for a later command that needs it.
        """
        f = self.file
        out = []
        params = dict(parameters(rest)) if code in MOTION_CODES else {}
        feed = params.get("F")  # the command's own feed rate: the one the file goes on at
        e = params.get("E")
        given = {k for k in "XYZ" if k in params}
        deposits = (
            code in MOTION_CODES
            and (bool(given) or code in ("G2", "G3"))
            and e is not None
            and (e > _SAME if printer.e_relative else e > f.e + _SAME)
        )
        level = self.level if deposits else 0.0
        relative_e = f.e_relative or printer.e_relative
        # E's coordinate as the file has it (less the filament about to be fed here): what an
        # absolute E (now, or after an M82) counts from
        if abs(f.e - level - printer.e) > _SAME:
            out.append(f"G92 E{_num(f.e - level)}")
        want, have = f.physical, printer.physical
        off = {axis for i, axis in enumerate("XYZ") if abs(want[i] - have[i]) > _SAME}
        if code == "G28":
            named = {k for k in "XYZ" if k in rest.upper()} or set("XYZ")
            sync, settled = off - named, off  # the homed ones agree after it
        elif code == "G92":
            sync = settled = off & {k for k, _ in parameters(rest)}
        elif code in ("G0", "G1"):
            if deposits:
                sync = settled = off
            elif printer.absolute:
                sync, settled = off - given, (off if given else set())
            else:
                sync = settled = off & given
        else:  # an arc, a G5
            sync = settled = off
        words = []
        for i, axis in enumerate("XYZ"):
            if axis not in sync:
                continue
            target = want[i] - printer.offset[i]  # in the printer's logical coordinates
            logical = printer.logical[i]
            words.append(f"{axis}{_num(target if printer.absolute else target - logical)}")
        if words:
            out.append("G0 " + " ".join(words) + (f" F{_num(feed)}" if feed is not None else ""))
        modal = printer.f  # the feed rate in force on the printer once these are sent
        if words and feed is not None:
            modal = feed
        if abs(level) > _SAME:
            prime = _num(level if relative_e else f.e)
            rate = self.feed if self.feed > 0 else modal
            out.append(f"G1 E{prime} F{_num(rate)}")
            modal = rate
            self.level = 0.0
        if feed is None and f.f > 0 and abs(f.f - modal) > _SAME:
            out.append(f"G1 F{_num(f.f)}")
        return out, off <= settled and abs(self.level) <= _SAME


def _num(v: float) -> str:
    """A value for a command, to 1e-5 (an absolute E of metres keeps its last digits)."""
    text = f"{v:.5f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
