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
