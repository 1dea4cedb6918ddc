"""Toolpath data: what the toolpath stage hands to the G-code writer.

The toolpath stage (:mod:`fabpore.toolpath`) turns each layer's section into a
:class:`LayerPlan`; the G-code writer (:mod:`fabpore.gcode`) turns plans into lines,
adding travels, retractions and z-hops. Coordinates are bed coordinates in mm.
:class:`PlanContext` is the toolpath stage's own: one layer's settings, passed between its
modules (:mod:`fabpore.toolpath`, :mod:`fabpore.thinwall`, :mod:`fabpore.infill`,
:mod:`fabpore.ordering`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Bead kinds, in the vocabulary of the ``;TYPE:`` comments.
BEAD_KINDS = ("outer", "inner", "thin", "infill", "solid")


@dataclass(frozen=True, eq=False)
class Bead:
    """One continuous extrusion.

    Attributes
    ----------
    kind : str
        One of :data:`BEAD_KINDS`: outer/inner perimeter, thin-wall bead (medial axis),
        sparse infill, solid (top/bottom) infill.
    xy : (k, 2) float64
        Vertices in mm, in print order, k ≥ 2.
    closed : bool
        A loop: the last vertex connects back to the first (the first vertex is the seam).
    width : (s,) float64
        Line width of each segment in mm; s = k − 1 for an open path, s = k for a loop.
    """

    kind: str
    xy: np.ndarray
    closed: bool
    width: np.ndarray

    @property
    def segment_lengths(self) -> np.ndarray:
        """(s,) float64: length of each segment in mm."""
        pts = np.vstack([self.xy, self.xy[:1]]) if self.closed else self.xy
        return np.hypot(*np.diff(pts, axis=0).T)


@dataclass(frozen=True, eq=False)
class LayerPlan:
    """Everything printed in one layer.

    Attributes
    ----------
    index : int
        Layer number, 0-based from the bed.
    z : float
        Nozzle height of the layer (its top), mm.
    height : float
        Layer thickness, mm.
    region : shapely geometry
        The layer's section (Polygon/MultiPolygon, possibly empty), bed coordinates.
    islands : tuple of tuple of Bead
        Beads grouped per island, islands and beads in print order.
    section_area : float
        Area of the section, mm².
    dropped_area : float
        Area of the section that no bead covers because it is narrower than the minimum
        printable width, mm².
    """

    index: int
    z: float
    height: float
    region: Any
    islands: tuple[tuple[Bead, ...], ...]
    section_area: float
    dropped_area: float


@dataclass(frozen=True)
class PlanContext:
    """One layer's print settings, shared by the toolpath stage's modules (lengths in mm).

    Attributes
    ----------
    w, h, s : float
        Line width, layer height and the spacing of neighbouring beads, ``w − h(1 − π/4)``.
    wmin, wbead, wmax : float
        Narrowest feature printed, narrowest bead and widest bead.
    seam : str
        ``"aligned"``, ``"nearest"``, ``"random"`` or ``"rear"``.
    seam_point : (2,) float or None
        Where aligned seams go (None: the rear).
    rng : numpy.random.Generator
        Random seams.
    res : float
        Path simplification tolerance.
    external_last : bool
        Outer loops printed after the inner ones.
    """

    w: float
    h: float
    s: float
    wmin: float
    wbead: float
    wmax: float
    seam: str
    seam_point: tuple[float, float] | None
    rng: np.random.Generator
    res: float
    external_last: bool


def pack_plans(plans: list[LayerPlan]) -> tuple[Any, ...]:
    """Plans as a few flat arrays and a list of per-layer facts, to pickle cheaply.

    A planning worker sends its layers' plans to the G-code writer this way: pickling tens of
    thousands of beads' small arrays one by one costs about 20 µs each, a flat array almost
    nothing. :func:`unpack_plans` is the inverse.

    Returns
    -------
    tuple
        ``(layers, xy (V, 2), width (W,), counts (B, 2) int64, kind (B,) int8,
        closed (B,) bool, island_sizes (I,) int64)``; *layers* holds one
        ``(index, z, height, region, section_area, dropped_area, n_islands)`` per plan.
    """
    beads = [b for p in plans for island in p.islands for b in island]
    layers = [
        (p.index, p.z, p.height, p.region, p.section_area, p.dropped_area, len(p.islands))
        for p in plans
    ]
    sizes = np.array([len(i) for p in plans for i in p.islands], dtype=np.int64)
    xy = np.concatenate([b.xy for b in beads] or [np.zeros((0, 2))]).astype(np.float64)
    width = np.concatenate([b.width for b in beads] or [np.zeros(0)]).astype(np.float64)
    counts = np.array([(len(b.xy), len(b.width)) for b in beads], dtype=np.int64).reshape(-1, 2)
    kind = np.array([BEAD_KINDS.index(b.kind) for b in beads], dtype=np.int8)
    closed = np.array([b.closed for b in beads], dtype=bool)
    return layers, xy, width, counts, kind, closed, sizes


def unpack_plans(packed: tuple[Any, ...]) -> list[LayerPlan]:
    """The plans :func:`pack_plans` packed; each bead's arrays are views of the flat ones."""
    layers, xy, width, counts, kind, closed, sizes = packed
    ends = np.cumsum(counts, axis=0).tolist()
    starts = [[0, 0], *ends[:-1]] if ends else []
    beads = [
        Bead(BEAD_KINDS[k], xy[s[0] : e[0]], c, width[s[1] : e[1]])
        for s, e, k, c in zip(starts, ends, kind.tolist(), closed.tolist(), strict=True)
    ]
    out: list[LayerPlan] = []
    b = i = 0
    size = sizes.tolist()
    for index, z, height, region, area, dropped, n_islands in layers:
        islands = []
        for n in size[i : i + n_islands]:
            islands.append(tuple(beads[b : b + n]))
            b += n
        i += n_islands
        out.append(LayerPlan(index, z, height, region, tuple(islands), area, dropped))
    return out
