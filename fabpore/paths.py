"""Toolpath data: what the toolpath stage hands to the G-code writer.

The toolpath stage (:mod:`fabpore.toolpath`) turns each layer's section into a
:class:`LayerPlan`; the G-code writer (:mod:`fabpore.gcode`) turns plans into lines,
adding travels, retractions and z-hops. Coordinates are bed coordinates in mm.
:class:`PlanContext` is the toolpath stage's own: one layer's settings, passed between its
modules (:mod:`fabpore.toolpath`, :mod:`fabpore.thinwall`, :mod:`fabpore.infill`,
:mod:`fabpore.ordering`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Bead kinds, in the vocabulary of the ``;TYPE:`` comments.
BEAD_KINDS = ("outer", "inner", "thin", "infill", "solid", "skirt", "brim")


@dataclass(frozen=True, eq=False, init=False)
class Bead:
    """One continuous extrusion.

    Attributes
    ----------
    kind : str
        One of :data:`BEAD_KINDS`: outer/inner perimeter, thin-wall bead (medial axis),
        sparse infill, solid (top/bottom) infill, a skirt or brim loop (the first layer).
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

    def __init__(self, kind: str, xy: np.ndarray, closed: bool, width: np.ndarray) -> None:
        # frozen: the fields go straight into the instance's dict (the generated __init__'s
        # object.__setattr__ per field costs twice as much; planning makes ~10⁵ beads at 50k)
        d = self.__dict__
        d["kind"] = kind
        d["xy"] = xy
        d["closed"] = closed
        d["width"] = width

    @property
    def end(self) -> np.ndarray:
        """(2,) float64: where the nozzle stops, a loop's first vertex or an open bead's last."""
        return self.xy[0] if self.closed else self.xy[-1]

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
    via : (T, 2) float64 or None
        Combed travels (``travel = "comb"``): the vertices of the routes inside the part, the
        travel before each bead in print order after the other (None: every travel straight).
    n_via : (B,) int64 or None
        How many of them precede each of the layer's B beads (in print order); 0: straight.
    """

    index: int
    z: float
    height: float
    region: Any
    islands: tuple[tuple[Bead, ...], ...]
    section_area: float
    dropped_area: float
    via: np.ndarray | None = None
    n_via: np.ndarray | None = None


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


@dataclass(frozen=True)
class FlatBeads:
    """A layer's beads, in print order, as flat arrays (what the G-code writer reads).

    Attributes
    ----------
    xy : (V, 2) float64
        Every bead's vertices, one bead after the other.
    width : (W,) float64
        Every bead's segment widths, likewise.
    n_xy, n_width : (B,) int64
        Vertices and widths of each bead.
    kind : (B,) int8
        Index of each bead's kind in :data:`BEAD_KINDS`.
    closed : (B,) bool
    via : (T, 2) float64 or None
        The combed travels' routes (:attr:`LayerPlan.via`), None when every travel is straight.
    n_via : (B,) int64 or None
        Route vertices before each bead.
    """

    xy: np.ndarray
    width: np.ndarray
    n_xy: np.ndarray
    n_width: np.ndarray
    kind: np.ndarray
    closed: np.ndarray
    via: np.ndarray | None = None
    n_via: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.n_xy)

    def kind_names(self) -> list[str]:
        """(B) each bead's kind."""
        return [BEAD_KINDS[k] for k in self.kind.tolist()]


def flat_beads(plan: LayerPlan) -> FlatBeads:
    """*plan*'s beads as :class:`FlatBeads`: a packed plan's own arrays (no copy), or made."""
    flat = plan.__dict__.get("_flat")
    if flat is not None:
        return flat
    flat = _flatten([b for island in plan.islands for b in island])
    if plan.n_via is not None:
        flat = dataclasses.replace(flat, via=plan.via, n_via=plan.n_via)
    return flat


def _flatten(beads: list[Bead]) -> FlatBeads:
    """*beads*, in order, as :class:`FlatBeads` (float64 coordinates and widths)."""
    if not beads:
        e = np.zeros(0, dtype=np.int64)
        return FlatBeads(np.zeros((0, 2)), np.zeros(0), e, e, e.astype(np.int8), e.astype(bool))
    n = len(beads)
    return FlatBeads(
        np.concatenate([b.xy for b in beads]).astype(np.float64, copy=False),
        np.concatenate([b.width for b in beads]).astype(np.float64, copy=False),
        np.fromiter((len(b.xy) for b in beads), dtype=np.int64, count=n),
        np.fromiter((len(b.width) for b in beads), dtype=np.int64, count=n),
        np.fromiter((BEAD_KINDS.index(b.kind) for b in beads), dtype=np.int8, count=n),
        np.fromiter((b.closed for b in beads), dtype=bool, count=n),
    )


class _PackedPlan(LayerPlan):
    """A :class:`LayerPlan` unpacked from :func:`pack_plans`: its beads stay flat arrays
    (:func:`flat_beads`) until :attr:`islands` is first read, which makes the Bead objects
    (views of those arrays). The G-code writer never reads them: the 28,000 beads of the
    50k-point design cost ≈ 80 ms to make, in the process that writes.

    Made by :meth:`of`; ``dataclasses.replace`` and the fields' constructor still work (a
    plan so made has its islands as given).
    """

    @classmethod
    def of(
        cls,
        layer: tuple[int, float, float, Any, float, float],
        flat: FlatBeads,
        island_sizes: list[int],
    ) -> _PackedPlan:
        """The plan of ``layer`` = (index, z, height, region, section_area, dropped_area)."""
        plan = cls.__new__(cls)
        index, z, height, region, section_area, dropped_area = layer
        plan.__dict__.update(
            index=index, z=z, height=height, region=region, section_area=section_area,
            dropped_area=dropped_area, via=flat.via, n_via=flat.n_via, _flat=flat,
            _sizes=island_sizes,
        )  # fmt: skip
        return plan

    @property  # type: ignore[override]
    def islands(self) -> tuple[tuple[Bead, ...], ...]:
        got = self.__dict__.get("_islands")
        if got is None:
            f = self.__dict__["_flat"]
            ends = np.cumsum(np.stack([f.n_xy, f.n_width], axis=1), axis=0).tolist()
            starts = [[0, 0], *ends[:-1]] if ends else []
            beads = [
                Bead(BEAD_KINDS[k], f.xy[s[0] : e[0]], c, f.width[s[1] : e[1]])
                for s, e, k, c in zip(starts, ends, f.kind.tolist(), f.closed.tolist(), strict=True)
            ]
            out, b = [], 0
            for n in self.__dict__["_sizes"]:
                out.append(tuple(beads[b : b + n]))
                b += n
            got = self.__dict__["_islands"] = tuple(out)
        return got

    @islands.setter
    def islands(self, value: tuple[tuple[Bead, ...], ...]) -> None:  # LayerPlan.__init__'s
        self.__dict__["_islands"] = value


def pack_plans(plans: list[LayerPlan]) -> tuple[Any, ...]:
    """Plans as a few flat arrays and a list of per-layer facts, to pickle cheaply.

    A planning worker sends its layers' plans to the G-code writer this way: pickling tens of
    thousands of beads' small arrays one by one costs about 20 µs each, a flat array almost
    nothing. :func:`unpack_plans` is the inverse.

    Returns
    -------
    tuple
        ``(layers, xy (V, 2), width (W,), counts (B, 2) int64, kind (B,) int8,
        closed (B,) bool, island_sizes (I,) int64, via)``; *layers* holds one
        ``(index, z, height, region, section_area, dropped_area, n_islands)`` per plan;
        *via* is None when no plan combs, else ``(via (T, 2), n_via (B,) int64)`` of all the
        plans' beads (a plan without combing: zeros).
    """
    f = _flatten([b for p in plans for island in p.islands for b in island])
    layers = [
        (p.index, p.z, p.height, p.region, p.section_area, p.dropped_area, len(p.islands))
        for p in plans
    ]
    sizes = np.array([len(i) for p in plans for i in p.islands], dtype=np.int64)
    counts = np.stack([f.n_xy, f.n_width], axis=1)
    via = None
    if any(p.n_via is not None for p in plans):
        n_via = [
            p.n_via if p.n_via is not None else np.zeros(sum(map(len, p.islands)), np.int64)
            for p in plans
        ]
        xy_via = [p.via for p in plans if p.via is not None]
        via = (
            np.concatenate(xy_via) if xy_via else np.zeros((0, 2)),
            np.concatenate(n_via).astype(np.int64, copy=False),
        )
    return layers, f.xy, f.width, counts, f.kind, f.closed, sizes, via


def unpack_plans(packed: tuple[Any, ...]) -> list[LayerPlan]:
    """The plans :func:`pack_plans` packed; each layer's beads are views of the flat arrays,
    made into Bead objects only when its ``islands`` are read (see :func:`flat_beads`)."""
    layers, xy, width, counts, kind, closed, sizes, via = packed
    ends = np.cumsum(counts, axis=0)
    if via is not None:
        via_xy, n_via = via
        via_ends = np.cumsum(n_via)
    out: list[LayerPlan] = []
    b = i = 0
    size = sizes.tolist()
    for index, z, height, region, area, dropped, n_islands in layers:
        isl = size[i : i + n_islands]
        i += n_islands
        nb = sum(isl)
        v0, w0 = ends[b - 1].tolist() if b else (0, 0)
        v1, w1 = ends[b + nb - 1].tolist() if nb else (v0, w0)
        lay_via = lay_n = None
        if via is not None:
            t0 = int(via_ends[b - 1]) if b else 0
            t1 = int(via_ends[b + nb - 1]) if nb else t0
            lay_via, lay_n = via_xy[t0:t1], n_via[b : b + nb]
        flat = FlatBeads(
            xy[v0:v1], width[w0:w1], counts[b : b + nb, 0], counts[b : b + nb, 1],
            kind[b : b + nb], closed[b : b + nb], lay_via, lay_n,
        )  # fmt: skip
        b += nb
        out.append(_PackedPlan.of((index, z, height, region, area, dropped), flat, isl))
    return out
