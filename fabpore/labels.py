"""Object labels in G-code: which object a line belongs to, and each object's footprint.

Slicers mark each object's lines so that a host can leave one out (OctoPrint's Cancel
Objects, :mod:`fabpore.host.objects`) and a picture can name them (:mod:`fabpore.preview`):

* fabpore, PrusaSlicer and OctoPrint: ``; printing object NAME`` … ``; stop printing object
  NAME`` (PrusaSlicer writes ``NAME id:K copy C``: the name before `` id:`` answers too);
* CuraEngine: ``;MESH:NAME`` before each object's lines (``;MESH:NONMESH``: none);
* Marlin's ``CANCEL_OBJECTS``: ``M486 S<index>`` (the object named by its index; ``S-1``:
  none).

An object ends at its stop label, at the next object's label, and at a layer's start or end
(``;LAYER:``, ``;TIME_ELAPSED:``).
"""

from __future__ import annotations

from collections.abc import Iterable

from fabpore.machine import MachineState, parameters, split_command, strip_command

__all__ = [
    "LABEL_COMMENTS",
    "LAYER_BOUNDARIES",
    "answers",
    "comment_label",
    "m486_label",
    "name_forms",
    "object_footprints",
]

#: Comments at which no object is active any more (a layer's start, its end).
LAYER_BOUNDARIES = (";LAYER:", ";TIME_ELAPSED:")

_START = "printing object "
_STOP = "stop printing object "

#: How the comments :func:`comment_label` reads begin (a quick test before it).
LABEL_COMMENTS = ("; " + _START, "; " + _STOP, ";" + _START, ";" + _STOP, ";MESH:")


def comment_label(comment: str) -> tuple[bool, str | None] | None:
    """An object label in a comment's text (after its ``;``): ``(starts, name)``.

    ``starts`` is True where an object starts (*name*), False where objects end (*name* the
    one ending, or None); None for a comment that is no label.

    >>> comment_label(" printing object fig3a-r1")
    (True, 'fig3a-r1')
    >>> comment_label(" stop printing object fig3a-r1")
    (False, 'fig3a-r1')
    >>> comment_label("MESH:NONMESH")
    (False, None)
    """
    text = comment.strip()
    if text.startswith(_START):
        name = text[len(_START) :].strip()
        return (True, name) if name else None
    if text.startswith(_STOP):
        return False, text[len(_STOP) :].strip() or None
    if text.startswith("MESH:"):
        name = text[5:].strip()
        if not name:
            return None
        return (False, None) if name == "NONMESH" else (True, name)
    return None


def m486_label(command: str) -> tuple[bool, str | None] | None:
    """The object an ``M486 S<index>`` starts (:func:`comment_label`'s form; ``S-1``: none);
    None for any other command, and for ``M486`` without ``S``."""
    code, sub, rest = split_command(command)
    if code != "M486" or sub is not None:
        return None
    for k, v in parameters(rest):
        if k == "S":
            index = int(v)
            return (True, str(index)) if index >= 0 else (False, None)
    return None


def name_forms(name: str) -> tuple[str, ...]:
    """The names an object label answers to: itself, and PrusaSlicer's name before
    `` id:K copy C``."""
    short = name.split(" id:", 1)[0].strip()
    return (name, short) if short and short != name else (name,)


def answers(label: str, names: set[str] | frozenset[str]) -> bool:
    """Whether the object labelled *label* is one of *names* (:func:`name_forms`)."""
    return not names.isdisjoint(name_forms(label))


def object_footprints(lines: Iterable[str]) -> list[tuple[str, float, float, float, float]]:
    """Each labelled object's footprint: the XY extent of its extruding moves.

    Parameters
    ----------
    lines : iterable of str
        G-code lines (comments included).

    Returns
    -------
    list of (name, x0, y0, x1, y1)
        In the order the objects are first labelled (mm, the printer's coordinates); an
        object that extrudes nothing is left out.
    """
    state = MachineState()
    boxes: dict[str, list[float]] = {}
    active: str | None = None
    for raw in lines:
        i = raw.find(";")
        if i >= 0:
            if raw.startswith(LAYER_BOUNDARIES, i):
                active = None
            else:
                label = comment_label(raw[i + 1 :])
                if label is not None:
                    active = label[1] if label[0] else None
        command = strip_command(raw)
        if not command:
            continue
        if command[:4].upper() == "M486":
            label = m486_label(command)
            if label is not None:
                active = label[1] if label[0] else None
        x0, y0, fed = state.x + state.offset[0], state.y + state.offset[1], state.filament
        state.apply(command)
        if active is None or state.filament <= fed:
            continue
        x1, y1 = state.x + state.offset[0], state.y + state.offset[1]
        if (x1, y1) == (x0, y0):
            continue
        box = boxes.setdefault(active, [x0, y0, x0, y0])
        box[0], box[1] = min(box[0], x0, x1), min(box[1], y0, y1)
        box[2], box[3] = max(box[2], x0, x1), max(box[3], y0, y1)
    return [(name, *box) for name, box in boxes.items()]
