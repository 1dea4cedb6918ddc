"""Toolpaths: a layer's section → the beads that print it (:class:`~fabpore.paths.LayerPlan`).

Per island (each polygon of the section), in print order:

1. **Perimeters** by inward offsets with the flow model of PrusaSlicer/Slic3r
   (``Flow.cpp``, ``PerimeterGenerator::process_classic``): a bead of width *w* and height *h*
   has the cross-section ``h·(w − h(1 − π/4))`` and neighbouring beads are ``s = w − h(1 − π/4)``
   apart. Loop 0 (``"outer"``) runs ``w/2`` inside the section's edge, loop *k* ``w/2 + k·s``.
   A loop exists only where its region is at least one spacing wide (an opening, PrusaSlicer's
   ``offset2``), so loops collapse cleanly in narrow parts. Inner loops are printed first and the
   outer loop last unless ``external_last=False``; contours run counter-clockwise, holes clockwise.
2. **Thin walls** (``"thin"``): what the outer loop cannot reach — parts narrower than
   ``w + s`` (about two lines) — is printed as single beads along its medial axis (Voronoi
   vertices of the densified boundary, i.e. circumcentres of its Delaunay triangles; spurs
   pruned), each segment as wide as the wall there plus ``h(1 − π/4)`` (what the bead's
   rounded sides leave out), clamped to ``[min_bead, max_width]``; parts smaller than 4 w get
   one straight bead along their long axis. Each part then deposits its own area: its widths
   grow by one factor where the medial widths fall short (between samples, at ends and
   junctions), never reaching past the wall by more than ``min_bead − min_width``, and
   where clamping up to ``min_bead`` over-fills, its beads are shortened at their narrow
   ends. A part is dropped only if it is narrower than ``min_width`` everywhere (or smaller
   than w²/2); that area is :attr:`LayerPlan.dropped_area`. Gaps between loops at least
   ``min_bead`` wide get medial beads too (PrusaSlicer's gap fill), as wide as the gap plus
   ``h(1 − π/4)``.
3. **Infill**: rectilinear lines ``s / density`` apart at ``infill_angle`` (the caller alternates
   it by layer), joined into zigzags where the next line starts close by inside the region;
   ``"solid"`` (density 1) where the layer is a top/bottom layer. Solid lines end ``s/2``
   inside the last loop, where its spacing strip ends (sparse lines: ``s``), so that a solid
   interior deposits its own area.

All islands of a layer are offset together (one call per step) and the beads sorted back to
their islands. Offsets and booleans are Clipper 2's, on its integer grid of 1e-8 mm
(:mod:`fabpore.offset`: 2–3 × faster than GEOS's buffers and overlays on these sections, see
there); mitre joins are squared off beyond 3 × the offset, as Clipper (and so PrusaSlicer)
does. What the outer loop cannot reach loses its parts narrower than ``min_width`` (an
opening) before thin walls are looked for; that area counts as dropped. Islands, and the beads
of each group (loops of one depth, thin walls, gap fill, infill), are chained by nearest
neighbour from the nozzle's position. :func:`plan_layers` makes the thin walls and gap fill
of :data:`~fabpore.constants.TOOLPATH_BATCH_LAYERS` layers in one pass
(:func:`~fabpore.thinwall.thin_walls_groups`, :func:`~fabpore.thinwall.single_beads_groups`):
the beads are those of one layer at a time, bit for bit, for one pass's fixed cost.

This module makes the loops and the layer's plan; the rest lives along the same stage:
:mod:`fabpore.thinwall` (thin walls and gap fill), :mod:`fabpore.medial` (medial axes),
:mod:`fabpore.infill` (rectilinear lines and zigzags), :mod:`fabpore.ordering` (print order
and seams), :mod:`fabpore.offset` (Clipper 2 offsets and booleans);
:class:`~fabpore.paths.PlanContext` carries a layer's settings between them.

Seams: ``"aligned"`` — the vertex nearest ``seam_point`` (default: the rear, +y); ``"nearest"`` —
nearest the nozzle; ``"random"`` — drawn from ``rng``; ``"rear"`` — the largest y.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
import shapely.errors

from fabpore import offset
from fabpore.comb import CombRegion, comb_travels
from fabpore.constants import (
    LAYER_HEIGHT_DECIMALS,
    TOOLPATH_BATCH_LAYERS,
    TOOLPATH_COMB_MARGIN,
    TOOLPATH_COMB_REACH,
    TOOLPATH_MIN_BEAD_FRACTION,
    TOOLPATH_MIN_FEATURE_FRACTION,
    TOOLPATH_MIN_PART_AREA,
    TOOLPATH_REACH_EPS,
    TOOLPATH_RESOLUTION,
)
from fabpore.errors import InputError
from fabpore.infill import rectilinear
from fabpore.ordering import island_order, order_group, plan_end
from fabpore.paths import Bead, LayerPlan, PlanContext
from fabpore.printspec import SKIRT_DISTANCE
from fabpore.thinwall import single_beads_groups, thin_walls_groups

__all__ = ["bead_coverage", "flow_area", "flow_spacing", "plan_layer", "plan_layers"]

SEAMS = ("aligned", "nearest", "random", "rear")


# --------------------------------------------------------------------------- flow model


def flow_spacing(width: float, height: float) -> float:
    """Centre-to-centre spacing of neighbouring beads: ``w − h(1 − π/4)`` (mm)."""
    return float(width) - float(height) * (1.0 - math.pi / 4.0)


def flow_area(width: float | np.ndarray, height: float) -> float | np.ndarray:
    """Cross-section of a bead, a rectangle with semicircular ends: ``h(w − h(1 − π/4))`` (mm²).

    Parameters
    ----------
    width : float or (s,) float64
        Bead width(s), mm.
    height : float
        Layer height, mm.
    """
    return float(height) * (np.asarray(width, dtype=np.float64) - height * (1.0 - math.pi / 4.0))


# --------------------------------------------------------------------------- public API


def plan_layer(
    region: Any,
    *,
    index: int,
    z: float,
    height: float,
    line_width: float,
    perimeters: int = 2,
    infill: float = 0.0,
    infill_angle: float = 45.0,
    solid_infill: bool = False,
    solid_region: Any = None,
    seam: str = "aligned",
    seam_point: tuple[float, float] | None = None,
    min_width: float | None = None,
    min_bead: float | None = None,
    max_width: float | None = None,
    rng: np.random.Generator | None = None,
    start: tuple[float, float] | None = None,
    external_last: bool = True,
    resolution: float = TOOLPATH_RESOLUTION,
    solid: bool | None = None,
    valid: bool = False,
    comb: bool = False,
) -> LayerPlan:
    """Plan one layer: perimeters, thin walls, gap fill, infill, ordered, seams placed.

    Parameters
    ----------
    region : shapely Polygon or MultiPolygon
        The layer's section in bed coordinates (mm); may be empty.
    index : int
        Layer number, 0-based.
    z : float
        Top of the layer (nozzle height), mm.
    height : float
        Layer thickness *h*, mm, > 0.
    line_width : float
        Extrusion width *w*, mm, > *h*(1 − π/4).
    perimeters : int
        Number of loops, ≥ 0.
    infill : float
        Sparse infill density in [0, 1] (1 = lines one spacing apart).
    infill_angle : float
        Direction of the infill lines, degrees from +x.
    solid_infill : bool
        Fill the whole interior solid (a top/bottom layer).
    solid_region : shapely geometry or region (:mod:`fabpore.offset`), optional
        Fill only this part of the interior solid (the rest gets sparse infill).
    seam : {"aligned", "nearest", "random", "rear"}
        Where loops start (see the module docstring).
    seam_point : (2,) float, optional
        The point seams are aligned to; default: far behind the part (+y), i.e. ``"rear"``.
    min_width : float, optional
        Narrowest feature printed (mm): a thin part narrower than this everywhere is dropped and
        its area reported in ``dropped_area``. Default ``w`` ×
        :data:`~fabpore.constants.TOOLPATH_MIN_FEATURE_FRACTION`.
    min_bead : float, optional
        Narrowest bead extruded (mm): thinner features that are not dropped are widened to it
        (PrusaSlicer Arachne's ``min_feature_size`` / ``min_bead_width`` pair). Default ``w`` ×
        :data:`~fabpore.constants.TOOLPATH_MIN_BEAD_FRACTION`, at least ``min_width``.
    max_width : float, optional
        Widest single bead (mm); default ``w + s``.
    rng : numpy.random.Generator, optional
        Source of random seams; default ``numpy.random.default_rng(index)``.
    start : (2,) float, optional
        Nozzle position before the layer (for nearest-neighbour ordering).
    external_last : bool
        Print the outer loop after the inner ones (default, as PrusaSlicer and Cura).
    resolution : float
        Path simplification tolerance, mm.
    solid : bool, optional
        Alias of ``solid_infill``.
    valid : bool
        *region* is known valid (a section from :func:`fabpore.slicer.slice_solid`): its
        validity check (0.7 ms on a 50k-point solid's sections) is skipped. Otherwise an
        invalid region is made valid first.
    comb : bool
        Route the travels between beads of one island inside it where the straight line
        leaves the section (:mod:`fabpore.comb`): :attr:`LayerPlan.via`.

    Returns
    -------
    LayerPlan
    """
    layer = _prepare_layer(
        region,
        index=index,
        z=z,
        height=height,
        line_width=line_width,
        perimeters=perimeters,
        infill=infill,
        infill_angle=infill_angle,
        solid_infill=bool(solid) or solid_infill if solid is not None else solid_infill,
        solid_region=solid_region,
        seam=seam,
        seam_point=seam_point,
        min_width=min_width,
        min_bead=min_bead,
        max_width=max_width,
        rng=np.random.default_rng(index) if rng is None else rng,
        external_last=external_last,
        resolution=resolution,
        valid=valid,
        comb=comb,
    )
    if isinstance(layer, LayerPlan):
        return layer
    return _finish_layer(layer, _narrow_beads([layer])[0], start)


@dataclass
class _Layer:
    """A layer planned up to its narrow features (thin walls, gap fill), which
    :func:`_narrow_beads` makes for several layers at once."""

    index: int
    z: float
    h: float
    region: Any
    polys: list[Any]
    area: float
    ctx: PlanContext
    groups: list[list[Bead]]  # loop groups in print order, then infill
    thin: np.ndarray  # (n,) shapely.Polygon: what the outer loop cannot reach
    opened: bool  # thin comes from an opening (see thin_walls)
    gaps: list[np.ndarray]  # the gap parts between each pair of loops
    dropped: float
    comb: np.ndarray | None = None  # (c,) shapely.Polygon: the rings combed travels go along
    adhesion: Adhesion | None = None  # a skirt and brim round this layer (the first)


def _prepare_layer(
    region: Any,
    *,
    clip: Any = None,
    index: int,
    z: float,
    height: float,
    line_width: float,
    perimeters: int,
    infill: float,
    infill_angle: float,
    solid_infill: bool,
    solid_region: Any,
    seam: str,
    seam_point: tuple[float, float] | None,
    min_width: float | None,
    min_bead: float | None,
    max_width: float | None,
    rng: np.random.Generator,
    external_last: bool,
    resolution: float,
    valid: bool,
    comb: bool = False,
    adhesion: Adhesion | None = None,
) -> _Layer | LayerPlan:
    """:func:`plan_layer` up to the narrow features: checks, settings, loops, infill; an
    empty layer's finished plan. *clip*: the section *region* as a Clipper region, if known;
    *adhesion*: a skirt and brim round this layer."""
    w, h = float(line_width), float(height)
    if not (h > 0 and math.isfinite(h)):
        raise InputError(f"layer {index}", f"layer height must be > 0, got {height!r}")
    s = flow_spacing(w, h)
    if not (s > 0 and math.isfinite(w)):
        raise InputError(
            f"layer {index}", f"line width {w!r} too small for layer height {h!r} (spacing ≤ 0)"
        )
    if perimeters < 0:
        raise InputError(f"layer {index}", f"perimeters must be ≥ 0, got {perimeters!r}")
    if not 0.0 <= float(infill) <= 1.0:
        raise InputError(f"layer {index}", f"infill must be in [0, 1], got {infill!r}")
    if seam not in SEAMS:
        raise InputError(f"layer {index}", f"seam must be one of {SEAMS}, got {seam!r}")
    wmin = w * TOOLPATH_MIN_FEATURE_FRACTION if min_width is None else float(min_width)
    wbead = max(wmin, w * TOOLPATH_MIN_BEAD_FRACTION if min_bead is None else float(min_bead))
    wmax = w + s if max_width is None else float(max_width)
    polys = _polygons(region, valid=valid)
    area = float(sum(p.area for p in polys))
    if not polys:
        return LayerPlan(index, float(z), h, region, (), area, 0.0)
    ctx = PlanContext(
        w=w,
        h=h,
        s=s,
        wmin=wmin,
        wbead=wbead,
        wmax=wmax,
        seam=seam,
        seam_point=seam_point,
        rng=rng,
        res=float(resolution),
        external_last=external_last,
    )
    fill: Any = None
    if solid_infill:
        fill = "all"
    elif solid_region is not None:
        fill = offset.as_region(solid_region)  # one form below: a region
        if fill.is_empty():
            fill = None
    # Offsets, thin walls and infill of all islands at once (islands never merge: every
    # region derived here lies inside its island), then beads are sorted back to islands.
    whole = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    if comb and clip is None:
        clip = offset.region(whole)
    groups, thin, opened, gaps, dropped = _plan_island(
        whole,
        ctx,
        section=clip,
        perimeters=int(perimeters),
        density=float(infill),
        angle=infill_angle,
        solid=fill,
    )
    comb_parts = None
    if comb:  # the rings routes walk along
        comb_parts, _ = offset.polygons(offset.offset(clip, -TOOLPATH_COMB_MARGIN * w))
    return _Layer(
        index, float(z), h, region, polys, area, ctx, groups, thin, opened, gaps, dropped,
        comb_parts, adhesion or None,
    )  # fmt: skip


@dataclass(frozen=True)
class Adhesion:
    """A skirt and a brim round the first layer (:mod:`fabpore.adhesion`).

    Attributes
    ----------
    skirt : int
        Skirt loops, ≥ 0.
    skirt_distance : float
        Gap between the part (or its brim) and the skirt, mm, ≥ 0.
    brim : float
        Brim width, mm, ≥ 0.
    """

    skirt: int = 0
    skirt_distance: float = SKIRT_DISTANCE
    brim: float = 0.0

    def __bool__(self) -> bool:
        return self.skirt > 0 or self.brim > 0


def _adhesion_beads(polys: list[Any], ctx: PlanContext, adhesion: Adhesion) -> list[list[Bead]]:
    """The skirt's beads and the brim's round the islands *polys*, each outermost first."""
    from fabpore.adhesion import adhesion_loops

    skirt, brim = adhesion_loops(
        polys,
        w=ctx.w,
        s=ctx.s,
        skirt=adhesion.skirt,
        skirt_distance=adhesion.skirt_distance,
        brim=adhesion.brim,
        res=ctx.res,
    )
    return [
        [Bead(kind, xy, True, np.full(len(xy), ctx.w)) for xy in loops]
        for kind, loops in (("skirt", skirt), ("brim", brim))
    ]


def _narrow_beads(layers: Sequence[_Layer]) -> list[tuple[list[Bead], list[Bead], float]]:
    """Thin walls and gap fill of several layers: ``(thin beads, gap beads, dropped area)``
    each, what one layer at a time gives, in one :func:`~fabpore.thinwall.thin_walls_groups`
    and one :func:`~fabpore.thinwall.single_beads_groups` call per kind of settings."""
    out: list[tuple[list[Bead], list[Bead], float]] = [([], [], 0.0) for _ in layers]
    by_ctx: dict[tuple[float, ...], list[int]] = {}
    for i, lay in enumerate(layers):
        c = lay.ctx
        by_ctx.setdefault((c.w, c.s, c.wmin, c.wbead, c.wmax, c.res), []).append(i)
    for members in by_ctx.values():
        ctx = layers[members[0]].ctx
        w, s = ctx.w, ctx.s
        walls = thin_walls_groups(
            [layers[i].thin for i in members], ctx, opened=[layers[i].opened for i in members]
        )
        # gap fill: group (member, k) for the gap between loops k − 1 and k
        keys = [(m, k) for m, i in enumerate(members) for k in range(len(layers[i].gaps))]
        gap_beads: list[list[Bead]] = [[] for _ in members]
        if keys:
            parts = [layers[members[m]].gaps[k] for m, k in keys]
            n = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
            allp = np.concatenate([np.asarray(p, dtype=object) for p in parts])
            grp = np.repeat(np.arange(len(keys)), n)
            per = single_beads_groups(allp, grp, len(keys), ctx, widen=w - s, kind="thin")
            for g, (m, _k) in enumerate(keys):
                gap_beads[m] += per[g]
        for m, i in enumerate(members):
            thin_beads, drop = walls[m]
            out[i] = (thin_beads, gap_beads[m], layers[i].dropped + drop)
    return out


def _finish_layer(
    layer: _Layer, narrow: tuple[list[Bead], list[Bead], float], start: tuple[float, float] | None
) -> LayerPlan:
    """The layer's plan: its beads sorted back to islands, islands and beads ordered."""
    thin_beads, gap_beads, dropped = narrow
    ctx, polys = layer.ctx, layer.polys
    groups = [*layer.groups[:-1], thin_beads, gap_beads, layer.groups[-1]]
    per_island: list[list[list[Bead]]] = [[[] for _ in groups] for _ in polys]
    if len(polys) == 1:
        per_island[0] = groups
    else:
        flat = [(gi, b) for gi, group in enumerate(groups) for b in group]
        if flat:
            owner = _owners(polys, np.array([b.xy[len(b.xy) // 2] for _, b in flat]))
            for (gi, b), o in zip(flat, owner.tolist(), strict=True):
                per_island[o][gi].append(b)
    # Order islands by nearest neighbour, then the beads inside each; a skirt and a brim first
    # (outermost loop first: the brim ends next to the part), as an island of their own.
    pos = np.array(start, dtype=np.float64) if start is not None else None
    start_pos = pos
    first: list[Bead] = []
    if layer.adhesion is not None:  # round the islands that print (not what was dropped)
        printed = [p for p, isl in zip(polys, per_island, strict=True) if any(isl)]
        for group in _adhesion_beads(printed, ctx, layer.adhesion):
            if group:
                placed, pos = order_group(group, pos, ctx)
                first.extend(placed)
    order = island_order(polys, pos)
    islands: list[tuple[Bead, ...]] = []
    for i in order:
        beads: list[Bead] = []
        for group in per_island[i]:
            if group:
                placed, pos = order_group(group, pos, ctx)
                beads.extend(placed)
        if beads:
            islands.append(tuple(beads))
    via = n_via = None
    if layer.comb is not None:  # the skirt and brim lie outside the part: not combed
        # the first travel too, from where the layer below ended (unless a skirt comes first)
        via, n_via = _comb(layer, islands, None if first else start_pos)
        n_via = np.r_[np.zeros(len(first), dtype=np.int64), n_via]
    if first:
        islands.insert(0, tuple(first))
    return LayerPlan(
        layer.index, layer.z, layer.h, layer.region, tuple(islands), layer.area, float(dropped),
        via, n_via,
    )  # fmt: skip


def _comb(
    layer: _Layer, islands: list[tuple[Bead, ...]], start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The combed travels of a layer whose beads are *islands* (in print order): the routes
    inside the part of the travels between two beads of one island that the section does not
    cover, and of the first travel, from *start* (where the layer below ended, if known), as
    :attr:`LayerPlan.via` and :attr:`LayerPlan.n_via` (routes the section does not cover
    either, or between parts of the comb region, stay straight)."""
    sizes = [len(isl) for isl in islands]
    n_via = np.zeros(sum(sizes), dtype=np.int64)
    beads = [b for isl in islands for b in isl]
    if not beads:  # all of it too narrow to print
        return np.zeros((0, 2)), n_via
    # the travels before every bead but each island's first: from the previous bead's end
    nxt = np.ones(len(beads), dtype=bool)
    nxt[np.cumsum([0, *sizes[:-1]])] = False
    nxt[0] = start is not None
    idx = np.flatnonzero(nxt)
    if len(idx) == 0 or len(layer.comb) == 0:
        return np.zeros((0, 2)), n_via
    # where each travel starts: the bead before's end (the first one's: start)
    ends = np.array([beads[i - 1].end if i else start for i in idx.tolist()])
    starts = np.array([beads[i].xy[0] for i in idx])
    lines = shapely.linestrings(np.stack([ends, starts], axis=1))
    # the section's valid polygons (the region itself, unless it came in invalid)
    polys = layer.polys
    section = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    shapely.prepare(section)
    out = ~shapely.covers(section, lines)
    idx, ends, starts = idx[out], ends[out], starts[out]
    routes = comb_travels(
        section,
        CombRegion(layer.comb, section),
        ends,
        starts,
        reach=TOOLPATH_COMB_REACH * layer.ctx.w,
        tol=0.5 * TOOLPATH_COMB_MARGIN * layer.ctx.w,
    )
    got = [(i, r) for i, r in zip(idx.tolist(), routes, strict=True) if r is not None and len(r)]
    if not got:
        return np.zeros((0, 2)), n_via
    for i, r in got:
        n_via[i] = len(r)
    return np.concatenate([r for _, r in got]), n_via


def plan_layers(
    sections: Sequence[Any],
    tops: Sequence[float] | np.ndarray,
    *,
    z0: float = 0.0,
    line_width: float,
    perimeters: int = 2,
    infill: float = 0.0,
    infill_angle: float = 45.0,
    top_layers: int = 0,
    bottom_layers: int = 0,
    seam: str = "aligned",
    seam_point: tuple[float, float] | None = None,
    min_width: float | None = None,
    min_bead: float | None = None,
    max_width: float | None = None,
    seed: int = 0,
    external_last: bool = True,
    resolution: float = TOOLPATH_RESOLUTION,
    valid: bool = False,
    start: int = 0,
    stop: int | None = None,
    regions: Sequence[Any] | None = None,
    comb: bool = False,
    adhesion: Adhesion | None = None,
    elephant_foot: float = 0.0,
) -> Iterator[LayerPlan]:
    """Plan every layer, lazily (a batch of :data:`~fabpore.constants.TOOLPATH_BATCH_LAYERS`
    at a time, yielded one :class:`LayerPlan` at a time).

    Solid layers: a layer is filled solid where its section is not covered by the sections of
    all ``top_layers`` layers above it or of all ``bottom_layers`` below it (the part's own top
    and bottom, and the ceilings and floors of pores and overhangs — as PrusaSlicer does); layers
    beyond the part count as empty, so the first ``bottom_layers`` and last ``top_layers`` layers
    are solid throughout. ``0`` leaves the pores open through the faces. The infill direction
    turns by 90° every layer.

    Parameters
    ----------
    sections : sequence of shapely geometry, length L
        Section of each layer (from :func:`fabpore.slicer.slice_solid`), bed coordinates.
    tops : (L,) float
        Top of each layer (nozzle z), ascending, mm; layer thickness is ``diff(tops, prepend=z0)``
        to the picometre (:data:`~fabpore.constants.LAYER_HEIGHT_DECIMALS`).
    z0 : float
        Bed height under layer 0 (mm).
    line_width, perimeters, infill, infill_angle, seam, seam_point, min_width, min_bead, max_width,
    external_last, resolution, valid :
        As :func:`plan_layer` (*valid*: every section is).
    top_layers, bottom_layers : int
        Solid layer counts, ≥ 0.
    seed : int
        Seed of the random seams (``numpy.random.default_rng(seed)``, one stream for the part).
    start, stop : int, optional
        Plan layers ``start … stop − 1`` only (the other sections serve the solid look-ups);
        default: all. The first planned layer starts from no position.
    regions : sequence of CrossSection or None, length L, optional
        The sections as Clipper regions where known (:func:`fabpore.slicer.slice_regions`);
        the others are made from the sections.
    comb : bool
        As :func:`plan_layer`.
    adhesion : Adhesion, optional
        A skirt and a brim round the first section's layer (the part's first layer, when
        planned), printed before it.
    elephant_foot : float
        The first section's layer is planned on the section shrunk by this where it is wide
        (:func:`fabpore.offset.elephant_foot`), mm; its plan's region is that one. 0: not.

    Yields
    ------
    LayerPlan
        In layer order; each starts where the previous one ended.
    """
    tops = np.asarray(tops, dtype=np.float64).reshape(-1)
    if len(tops) != len(sections):
        raise InputError("plan_layers", f"{len(sections)} sections for {len(tops)} layer tops")
    if top_layers < 0 or bottom_layers < 0:
        raise InputError("plan_layers", "top_layers and bottom_layers must be ≥ 0")
    if start < 0:
        raise InputError("plan_layers", f"start must be ≥ 0, got {start}")
    # Thicknesses to the picometre (LAYER_HEIGHT_DECIMALS): tops a layer height apart differ
    # by it to an ulp or two, and layers of one nominal height then share their settings (the
    # spacing), as the batched narrow features need to treat them in one pass (at 50k: two or
    # three passes a task otherwise).
    heights = np.round(np.diff(tops, prepend=float(z0)), LAYER_HEIGHT_DECIMALS)
    rng = np.random.default_rng(seed)
    pos: tuple[float, float] | None = None
    L = len(tops) if stop is None else max(0, min(int(stop), len(tops)))

    if regions is not None and len(regions) != len(sections):
        raise InputError("plan_layers", f"{len(regions)} regions for {len(sections)} sections")
    regions = _Regions(sections, regions)

    def prepare(i: int) -> _Layer | LayerPlan:
        region, clip = sections[i], regions.known(i)
        if i == 0 and elephant_foot > 0 and not region.is_empty:
            clip = offset.elephant_foot(regions[0], elephant_foot, line_width)
            kept, _ = offset.polygons(clip)
            region = kept[0] if len(kept) == 1 else shapely.MultiPolygon(list(kept))
        solid_region = None
        full = False
        if (top_layers or bottom_layers) and not region.is_empty:
            solid_region = _solid_region(regions, i, top_layers, bottom_layers)
            full = solid_region is not None and (
                solid_region.area() >= regions[i].area() * (1 - 1e-9)
            )
        return _prepare_layer(
            region,
            clip=clip,
            index=i,
            z=float(tops[i]),
            height=float(heights[i]),
            line_width=line_width,
            perimeters=perimeters,
            infill=infill,
            infill_angle=float(infill_angle) + 90.0 * (i % 2),
            solid_infill=bool(full),
            solid_region=None if full else solid_region,
            seam=seam,
            seam_point=seam_point,
            min_width=min_width,
            min_bead=min_bead,
            max_width=max_width,
            rng=rng,
            external_last=external_last,
            resolution=resolution,
            valid=valid,
            comb=comb,
            adhesion=adhesion if i == 0 else None,
        )

    # Layers a batch at a time: their narrow features in one pass (the same beads as layer
    # by layer: see _narrow_beads), then each layer finished in order from where the last ended.
    # A GEOS failure still comes after the plans of the layers before it (the caller names the
    # layer it failed on): a batch is cut at a layer that fails, and a batched pass that fails
    # is redone layer by layer.
    for b0 in range(start, L, TOOLPATH_BATCH_LAYERS):
        batch: list[_Layer | LayerPlan] = []
        failed: Exception | None = None
        for i in range(b0, min(b0 + TOOLPATH_BATCH_LAYERS, L)):
            try:
                batch.append(prepare(i))
            except shapely.errors.GEOSException as e:
                failed = e
                break
        todo = [lay for lay in batch if isinstance(lay, _Layer)]
        try:
            narrow = iter(_narrow_beads(todo)) if todo else iter(())
        except shapely.errors.GEOSException:
            narrow = None
        for lay in batch:
            if isinstance(lay, LayerPlan):
                plan = lay
            else:
                nb = next(narrow) if narrow is not None else _narrow_beads([lay])[0]
                plan = _finish_layer(lay, nb, pos)
            end = plan_end(plan)
            if end is not None:
                pos = end
            yield plan
        if failed is not None:
            raise failed


def bead_coverage(beads: Sequence[Bead], *, cap_style: str = "flat") -> Any:
    """Area covered by beads: each segment buffered by half its width, unioned.

    Parameters
    ----------
    beads : sequence of Bead
    cap_style : {"flat", "round"}
        Segment ends; ``"round"`` is the shape a real bead leaves at a corner or an end.

    Returns
    -------
    shapely geometry
    """
    segs, half = [], []
    for b in beads:
        pts = np.vstack([b.xy, b.xy[:1]]) if b.closed else b.xy
        segs.append(np.stack([pts[:-1], pts[1:]], axis=1))
        half.append(0.5 * b.width)
    if not segs:
        return shapely.Polygon()
    seg = np.concatenate(segs)
    hw = np.concatenate(half)
    lines = shapely.linestrings(seg.reshape(-1, 2), indices=np.repeat(np.arange(len(seg)), 2))
    pieces = shapely.buffer(lines, hw, cap_style=cap_style, quad_segs=4)
    return shapely.union_all(pieces)


# --------------------------------------------------------------------------- internals


def _polygons(region: Any, *, valid: bool = False) -> list[Any]:
    """The non-empty polygons of a geometry (made valid first, unless known ``valid``)."""
    if region is None or region.is_empty:
        return []
    if not valid and not region.is_valid:
        region = shapely.make_valid(region)
    parts = shapely.get_parts(region)
    t = shapely.get_type_id(parts)
    if np.all(t == 3):
        return [
            p for p, a in zip(parts.tolist(), shapely.area(parts).tolist(), strict=True) if a > 0
        ]
    out = []
    for p in parts:
        if isinstance(p, shapely.Polygon):
            if not p.is_empty and p.area > 0:
                out.append(p)
        elif isinstance(p, shapely.MultiPolygon | shapely.GeometryCollection):
            out.extend(_polygons(p, valid=True))
    return out


def _owners(polys: list[Any], xy: np.ndarray) -> np.ndarray:
    """(n,) int64: the island (index into *polys*) holding each point of *xy* (n, 2).

    A point inside none (on an island's edge, by rounding) goes to the nearest island. One
    vectorised containment test per island: a nearest-geometry query for every point cost
    2.5 × more at 50k.
    """
    owner = np.full(len(xy), -1, dtype=np.int64)
    for k, island in enumerate(polys):
        left = np.flatnonzero(owner < 0)
        if len(left) == 0:
            break
        shapely.prepare(island)
        owner[left[shapely.contains_xy(island, xy[left, 0], xy[left, 1])]] = k
    lost = np.flatnonzero(owner < 0)
    if len(lost):
        tree = shapely.STRtree(np.array(polys, dtype=object))
        src, dst = tree.query_nearest(shapely.points(xy[lost]), all_matches=False)
        owner[lost[src]] = dst
    return owner


class _Regions:
    """The sections as Clipper regions (:func:`fabpore.offset.region`), each converted once
    and kept while the layers near it are planned (the solid look-ups of ``top_layers`` above
    and ``bottom_layers`` below)."""

    def __init__(self, sections: Sequence[Any], known: Sequence[Any] | None = None) -> None:
        self._sections = sections
        self._known = known
        self._cache: dict[int, Any] = {}

    def known(self, j: int) -> Any:
        """Layer *j*'s region if it came with the sections (None otherwise)."""
        return None if self._known is None else self._known[j]

    def __len__(self) -> int:
        return len(self._sections)

    def __getitem__(self, j: int) -> Any:
        got = self.known(j)
        if got is not None:
            return got
        if j not in self._cache:
            while len(self._cache) >= _REGIONS_KEPT:
                del self._cache[min(self._cache)]
            self._cache[j] = offset.region(self._sections[j])
        return self._cache[j]


#: Section regions :class:`_Regions` keeps (a layer looks at most this far down: layers are
#: planned upwards).
_REGIONS_KEPT = 64


def _solid_region(regions: Sequence[Any], i: int, top: int, bottom: int) -> Any:
    """The part of layer *i* that is solid: not covered by all of the *top* layers above it or
    by all of the *bottom* layers below (the whole layer where those run past the part).

    Parameters
    ----------
    regions : sequence of CrossSection
        Every layer's section as a region (:class:`_Regions`).

    Returns
    -------
    CrossSection or None
        None when *top* and *bottom* are both 0. Clipper 2's booleans: GEOS's overlay of these
        sections (a thousand vertices, fifty holes) cost ≈ 16 s of the 50k design's 30 s
        with 3 solid layers each way.
    """
    region = regions[i]
    L = len(regions)
    exposed = None
    for count, step in ((top, 1), (bottom, -1)):
        if count <= 0:
            continue
        if not 0 <= i + step * count < L:  # they run past the part: all of it is solid
            return region
        others = [i + step * k for k in range(1, count + 1)]
        cover = regions[others[0]]
        for j in others[1:]:
            cover = cover ^ regions[j]
        part = region - cover
        exposed = part if exposed is None else exposed + part
    return exposed


def _plan_island(
    poly: Any,
    ctx: PlanContext,
    *,
    perimeters: int,
    density: float,
    angle: float,
    solid: Any,
    section: Any = None,
) -> tuple[list[list[Bead]], np.ndarray, bool, list[np.ndarray], float]:
    """The islands ``poly``: their loops and infill, and the regions of their narrow features.

    *section*: ``poly`` as a Clipper region, if known (else made here).

    Offsets and the differences of nearly equal regions (thin walls, gaps) are Clipper 2's
    (:mod:`fabpore.offset`); what becomes beads goes back to shapely.

    Returns
    -------
    groups : list of list of Bead
        The loops by depth, in print order, then the infill (each group ordered later).
    thin : (n,) shapely.Polygon
        What the outer loop cannot reach, for :func:`~fabpore.thinwall.thin_walls`.
    opened : bool
        *thin* is what an opening left (see there).
    gaps : list of (m_k,) shapely.Polygon
        The gaps between consecutive loops, each pair's parts, for gap fill.
    dropped : float
        The area dropped so far, mm².
    """
    w, s = ctx.w, ctx.s
    if section is None:
        section = offset.region(poly)
    # Loop k is the opening of the section's erosion by w/2 + k·s: its erosion e_k by a half
    # spacing more, dilated back. e_k is eroded from e_(k−1) (by s), a smaller polygon than the
    # section; and e_(k−1) is the region outside loop k (E∘D∘E = E), which gap fill needs.
    loops: list[Any] = []
    eroded: list[Any] = []
    for _ in range(perimeters):
        base, by = (eroded[-1], s) if eroded else (section, w / 2 + s / 2)
        e_k = offset.offset(base, -by)
        if e_k.is_empty():
            break
        a_k = offset.offset(e_k, s / 2)
        if a_k.is_empty():
            break
        eroded.append(e_k)
        loops.append(a_k)
    # Thin walls: what the outer loop cannot reach.
    dropped = 0.0
    tiny = TOOLPATH_MIN_PART_AREA * w * w  # less than one printable part: skip the difference
    thin: np.ndarray = np.empty(0, dtype=object)
    if loops:
        # The outer loop dilated by w/2: e_0 dilated by s/2 + w/2 at once (mitre dilations
        # compose: the same region but where a corner is squared off at the mitre limit),
        # one full-section offset less. Grown by a hair more: see TOOLPATH_REACH_EPS;
        # likewise the gaps' inner regions.
        reach = offset.offset(eroded[0], s / 2 + w / 2 + TOOLPATH_REACH_EPS)
        missing = poly.area - reach.area()
        if missing < tiny:
            dropped += max(missing, 0.0)
        else:
            # What is narrower than min_width goes (an opening): hairlines along the edge, where
            # the opening that made the loop took off sub-micron bumps, and the thin ends of
            # slivers; no bead would print them. No disc of min_width fits in a part smaller
            # than the area below: dropped without a look.
            unreached = section - reach
            thin_region = offset.opening(unreached, ctx.wmin / 2) ^ unreached
            thin, lost = offset.polygons(thin_region, min_area=0.5 * (0.5 * ctx.wmin) ** 2)
            dropped += lost + max(unreached.area() - thin_region.area(), 0.0)
    elif perimeters > 0:
        thin = np.asarray(shapely.get_parts(poly))
    # Gap fill between consecutive loops.
    gaps: list[np.ndarray] = []
    r = ctx.wbead / 2
    # a loop's outside: loop k dilated by s/2, i.e. e_k by s (see TOOLPATH_REACH_EPS)
    grown = s + TOOLPATH_REACH_EPS
    for k in range(1, min(len(loops) + 1, perimeters)):
        outer = eroded[k - 1]  # = loops[k − 1] eroded by s/2
        # Past the last loop (it collapsed before ``perimeters``) the whole rest is a gap.
        inner = offset.offset(eroded[k], grown) if k < len(loops) else offset.empty()
        if inner.is_empty():
            gap = outer
        elif outer.area() - inner.area() < tiny:
            continue
        else:
            gap = outer - inner
        gap = offset.opening(gap, r, "round")
        parts, _ = offset.polygons(gap)
        if len(parts):
            gaps.append(parts)
    # Infill inside the last loop (or the whole island without loops). Sparse lines end a
    # spacing inside the last loop; solid lines half a spacing, where the loops' strips end, so
    # that lines a spacing apart deposit the interior's area (PrusaSlicer's end at 0.45 s).
    infill_beads: list[Bead] = []
    inner_region = inner_solid = offset.empty()
    if density <= 0 and solid is None:
        pass  # nothing to fill
    elif perimeters == 0:
        inner_region = inner_solid = offset.offset(section, -w / 2)
    elif len(loops) == perimeters:
        if solid is not None:
            inner_solid = offset.offset(loops[-1], -s / 2)
        if density > 0 and solid != "all":
            # full density is solid infill by another name (PrusaSlicer's 100 %): it ends
            # where solid lines do, or a strip a half spacing wide inside the last loop stays
            # bare (fig3a at --infill 1: 0.9 % of every section)
            inner_region = offset.offset(loops[-1], -s / 2 if density >= 1 else -s)
    solid_part = offset.empty()
    if solid == "all":
        solid_part = inner_solid
    elif solid is not None and not inner_solid.is_empty():
        solid_part = inner_solid ^ offset.offset(solid, s, "round")
        solid_part = offset.opening(solid_part, s / 2, "round")
    if not solid_part.is_empty():
        fill = shapely.multipolygons(list(offset.polygons(solid_part)[0]))
        infill_beads += rectilinear(fill, s, angle, w, "solid", ctx)
    if density > 0 and not inner_region.is_empty():
        sparse = inner_region - solid_part if not solid_part.is_empty() else inner_region
        if not sparse.is_empty():
            fill = shapely.multipolygons(list(offset.polygons(sparse)[0]))
            infill_beads += rectilinear(fill, s / density, angle, w, "infill", ctx)
    # Loops as beads, grouped by depth.
    loop_groups: list[list[Bead]] = []
    for k, a_k in enumerate(loops):
        kind = "outer" if k == 0 else "inner"
        paths = offset.loops(a_k, ctx.res)
        # every loop's widths a view of one array (np.full per loop costs more than the slice)
        wall = np.full(sum(map(len, paths)), w)
        group, at = [], 0
        for xy in paths:
            group.append(Bead(kind, xy, True, wall[at : at + len(xy)]))
            at += len(xy)
        loop_groups.append(group)
    if ctx.external_last:
        loop_groups = loop_groups[1:][::-1] + loop_groups[:1]
    return [*loop_groups, infill_beads], thin, bool(loops), gaps, dropped
