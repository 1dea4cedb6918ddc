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

All islands of a layer are offset together (one GEOS call per step) and the beads sorted
back to their islands. The two differences of nearly equal regions in each layer (section −
reach of the outer loop, and a gap's outside − inside) are taken on Clipper's integer grid
(:mod:`fabpore.offset`: three times faster than GEOS's overlay of such pairs, see there).
Islands, and the beads of each group (loops of one depth, thin walls, gap fill, infill), are
chained by nearest neighbour from the nozzle's position. Seams:
``"aligned"`` — the vertex nearest ``seam_point`` (default: the rear, +y); ``"nearest"`` —
nearest the nozzle; ``"random"`` — drawn from ``rng``; ``"rear"`` — the largest y.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyclipper
import shapely

from fabpore import offset
from fabpore.constants import (
    TOOLPATH_ARC_SEGMENTS,
    TOOLPATH_BALANCE_MAX,
    TOOLPATH_BALANCE_STEPS,
    TOOLPATH_MIN_BEAD_FRACTION,
    TOOLPATH_MIN_FEATURE_FRACTION,
    TOOLPATH_MIN_PART_AREA,
    TOOLPATH_MITRE_LIMIT,
    TOOLPATH_RESOLUTION,
    TOOLPATH_SMALL_PART,
)
from fabpore.errors import GeometryError, InputError
from fabpore.paths import Bead, LayerPlan

__all__ = ["bead_coverage", "flow_area", "flow_spacing", "plan_layer", "plan_layers"]

SEAMS = ("aligned", "nearest", "random", "rear")
_ROUND = {"join_style": "round", "quad_segs": TOOLPATH_ARC_SEGMENTS}
_MITRE = {"join_style": "mitre", "mitre_limit": TOOLPATH_MITRE_LIMIT}
_EMPTY = shapely.Polygon()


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
    solid_region : shapely geometry, optional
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

    Returns
    -------
    LayerPlan
    """
    if solid is not None:
        solid_infill = bool(solid) or solid_infill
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
    rng = np.random.default_rng(index) if rng is None else rng
    polys = _polygons(region)
    area = float(sum(p.area for p in polys))
    if not polys:
        return LayerPlan(index, float(z), h, region, (), area, 0.0)
    ctx = _Ctx(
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
    elif solid_region is not None and not solid_region.is_empty:
        fill = solid_region
    # Offsets, thin walls and infill of all islands at once (islands never merge: every
    # region derived here lies inside its island), then beads are sorted back to islands.
    whole = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    groups, dropped = _plan_island(
        whole,
        ctx,
        perimeters=int(perimeters),
        density=float(infill),
        angle=infill_angle,
        solid=fill,
    )
    per_island: list[list[list[Bead]]] = [[[] for _ in groups] for _ in polys]
    if len(polys) == 1:
        per_island[0] = groups
    else:
        tree = shapely.STRtree(np.array(polys, dtype=object))
        flat = [(gi, b) for gi, group in enumerate(groups) for b in group]
        if flat:
            rep = shapely.points(np.array([b.xy[len(b.xy) // 2] for _, b in flat]))
            src, dst = tree.query_nearest(rep, all_matches=False)
            owner = np.zeros(len(flat), dtype=np.int64)
            owner[src] = dst
            for (gi, b), o in zip(flat, owner.tolist(), strict=True):
                per_island[o][gi].append(b)
    # Order islands by nearest neighbour, then the beads inside each.
    pos = np.array(start, dtype=np.float64) if start is not None else None
    order = _island_order(polys, pos)
    islands: list[tuple[Bead, ...]] = []
    for i in order:
        beads: list[Bead] = []
        for group in per_island[i]:
            if group:
                placed, pos = _order_group(group, pos, ctx)
                beads.extend(placed)
        if beads:
            islands.append(tuple(beads))
    return LayerPlan(index, float(z), h, region, tuple(islands), area, float(dropped))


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
) -> Iterator[LayerPlan]:
    """Plan every layer, lazily (one :class:`LayerPlan` at a time).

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
        Top of each layer (nozzle z), ascending, mm; layer thickness is ``diff(tops, prepend=z0)``.
    z0 : float
        Bed height under layer 0 (mm).
    line_width, perimeters, infill, infill_angle, seam, seam_point, min_width, min_bead, max_width,
    external_last, resolution :
        As :func:`plan_layer`.
    top_layers, bottom_layers : int
        Solid layer counts, ≥ 0.
    seed : int
        Seed of the random seams (``numpy.random.default_rng(seed)``, one stream for the part).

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
    heights = np.diff(tops, prepend=float(z0))
    rng = np.random.default_rng(seed)
    pos: tuple[float, float] | None = None
    L = len(tops)
    for i in range(L):
        region = sections[i]
        solid_region = None
        if (top_layers or bottom_layers) and not region.is_empty:
            solid_region = _solid_region(sections, i, top_layers, bottom_layers)
        full = solid_region is not None and solid_region.area >= region.area * (1 - 1e-9)
        plan = plan_layer(
            region,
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
            start=pos,
            external_last=external_last,
            resolution=resolution,
        )
        end = _plan_end(plan)
        if end is not None:
            pos = end
        yield plan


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


@dataclass(frozen=True)
class _Ctx:
    """Per-layer settings shared by the helpers (mm)."""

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


def _solid_region(sections: Sequence[Any], i: int, top: int, bottom: int) -> Any:
    region = sections[i]
    L = len(sections)
    exposed = []
    for count, step in ((top, 1), (bottom, -1)):
        if count <= 0:
            continue
        others = [i + step * k for k in range(1, count + 1)]
        if any(j < 0 or j >= L for j in others):
            return region
        cover = shapely.intersection_all([sections[j] for j in others])
        exposed.append(shapely.difference(region, cover))
    return shapely.union_all(exposed) if exposed else None


def _loop_rings(geom: Any, res: float) -> list[tuple[np.ndarray, bool]]:
    """Closed rings (without the repeated vertex) of a loop's region: (xy, is_hole).

    Each ring is simplified to ``res`` on its own (topology kept: it stays simple); contours
    run counter-clockwise, holes clockwise.
    """
    parts = shapely.get_parts(geom)
    rings = shapely.get_rings(parts)  # each polygon's exterior, then its interiors
    nr = shapely.get_num_interior_rings(parts) + 1
    hole = np.ones(len(rings), dtype=bool)
    hole[np.cumsum(nr) - nr] = False
    if res > 0:
        rings = shapely.simplify(rings, res)
    flip = (shapely.is_ccw(rings) == hole).tolist()
    xy = shapely.get_coordinates(rings)
    out = []
    i = 0
    for c, h, f in zip(
        shapely.get_num_coordinates(rings).tolist(), hole.tolist(), flip, strict=True
    ):
        if c >= 4:
            ring = xy[i : i + c - 1]
            out.append((ring[::-1].copy() if f else ring, h))
        i += c
    return out


def _difference(a: Any, b: Any, min_area: float) -> tuple[np.ndarray, float]:
    """``a − b`` of two nearly equal polygonal regions, by Clipper: (n,) valid Polygons, lost area.

    GEOS's overlay of such a pair (a section and the reach of its outer loop, or the regions
    either side of a gap) is about three times slower than converting both to Clipper's grid
    and back. Parts (and holes) smaller than ``min_area`` (mm²) are left out; their area is
    returned. A part Clipper returns touching itself, or its hole at a vertex, or with a spike
    of zero width, is made valid by shapely (its contours less its holes, as Clipper means).
    """
    try:
        pa = offset.from_polygons(shapely.get_parts(a))
        pb = offset.from_polygons(shapely.get_parts(b))
        parts, _, lost = offset.split(offset.difference(pa, pb), min_area=min_area)
    except (pyclipper.ClipperException, GeometryError):  # e.g. beyond Clipper's range: GEOS
        geoms = np.array(_polygons(a.difference(b), valid=True), dtype=object)
        small = shapely.area(geoms) < min_area
        return geoms[~small], float(shapely.area(geoms[small]).sum())
    geoms = offset.to_shapely(parts)
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        # "structure": contours united, holes taken out (Clipper's reading of the rings)
        fixed = shapely.make_valid(geoms[bad], method="structure", keep_collapsed=False)
        fixed = shapely.get_parts(fixed)
        fixed = fixed[(shapely.get_type_id(fixed) == 3) & (shapely.area(fixed) >= min_area)]
        geoms = np.concatenate([geoms[~bad], fixed])
    return geoms, lost


def _plan_island(
    poly: Any, ctx: _Ctx, *, perimeters: int, density: float, angle: float, solid: Any
) -> tuple[list[list[Bead]], float]:
    """Beads of the islands ``poly`` in groups (each group ordered later), and the dropped area.

    Offsets are shapely (GEOS) buffers; the two differences of nearly equal regions (thin walls,
    gaps) are Clipper's (:func:`_difference`).
    """
    w, s = ctx.w, ctx.s
    # Loop k is the opening of the section's erosion by w/2 + k·s: its erosion e_k by a half
    # spacing more, dilated back. e_k is eroded from e_(k−1) (by s), a smaller polygon than the
    # section; and e_(k−1) is the region outside loop k (E∘D∘E = E), which gap fill needs.
    loops: list[Any] = []
    eroded: list[Any] = []
    for _ in range(perimeters):
        base, by = (eroded[-1], s) if eroded else (poly, w / 2 + s / 2)
        e_k = base.buffer(-by, **_MITRE)
        if e_k.is_empty:
            break
        a_k = e_k.buffer(s / 2, **_MITRE)
        if a_k.is_empty:
            break
        eroded.append(e_k)
        loops.append(a_k)
    # Thin walls: what the outer loop cannot reach.
    dropped = 0.0
    tiny = TOOLPATH_MIN_PART_AREA * w * w  # less than one printable part: skip the overlay
    thin: np.ndarray = np.empty(0, dtype=object)
    if loops:
        reach = loops[0].buffer(w / 2, **_MITRE)
        missing = poly.area - reach.area
        if missing < tiny:
            dropped += max(missing, 0.0)
        else:
            # No disc of min_width fits in a part this small: dropped without a look.
            thin, lost = _difference(poly, reach, 0.5 * (0.5 * ctx.wmin) ** 2)
            dropped += lost
    elif perimeters > 0:
        thin = np.asarray(shapely.get_parts(poly))
    thin_beads: list[Bead] = []
    if len(thin):
        thin_beads, drop = _thin_walls(thin, ctx)
        dropped += drop
    # Gap fill between consecutive loops.
    gap_beads: list[Bead] = []
    r = ctx.wbead / 2
    for k in range(1, min(len(loops) + 1, perimeters)):
        outer = eroded[k - 1]  # = loops[k − 1] eroded by s/2
        # Past the last loop (it collapsed before ``perimeters``) the whole rest is a gap.
        inner = loops[k].buffer(s / 2, **_MITRE) if k < len(loops) else _EMPTY
        if inner.is_empty:
            gap = outer
        elif outer.area - inner.area < tiny:
            continue
        else:
            # An opening by r leaves nothing of a part smaller than a 12-gon of radius r.
            gap = shapely.multipolygons(list(_difference(outer, inner, 2 * r * r)[0]))
        if gap.is_empty:
            continue
        gap = gap.buffer(-r, **_ROUND).buffer(r, **_ROUND)
        if not gap.is_empty:
            small, rest = _small_beads(
                np.array(_polygons(gap, valid=True), dtype=object), ctx, widen=w - s, kind="thin"
            )
            gap_beads.extend(small)
            if len(rest):
                multi = shapely.multipolygons(list(rest))
                gap_beads.extend(_medial_beads(multi, ctx, widen=w - s, kind="thin"))
    # Infill inside the last loop (or the whole island without loops). Sparse lines end a
    # spacing inside the last loop; solid lines half a spacing, where the loops' strips end, so
    # that lines a spacing apart deposit the interior's area (PrusaSlicer's end at 0.45 s).
    infill_beads: list[Bead] = []
    inner_region = inner_solid = _EMPTY
    if density <= 0 and solid is None:
        pass  # nothing to fill
    elif perimeters == 0:
        inner_region = inner_solid = poly.buffer(-w / 2, **_MITRE)
    elif len(loops) == perimeters:
        if solid is not None:
            inner_solid = loops[-1].buffer(-s / 2, **_MITRE)
        if density > 0 and solid != "all":
            inner_region = loops[-1].buffer(-s, **_MITRE)
    solid_part = _EMPTY
    if solid == "all":
        solid_part = inner_solid
    elif solid is not None and not inner_solid.is_empty:
        solid_part = inner_solid.intersection(solid.buffer(s, **_ROUND))
        solid_part = solid_part.buffer(-s / 2, **_ROUND).buffer(s / 2, **_ROUND)
    if not solid_part.is_empty:
        infill_beads += _rectilinear(solid_part, s, angle, w, "solid", ctx)
    if density > 0 and not inner_region.is_empty:
        sparse = inner_region.difference(solid_part) if not solid_part.is_empty else inner_region
        if not sparse.is_empty:
            infill_beads += _rectilinear(sparse, s / density, angle, w, "infill", ctx)
    # Loops as beads, grouped by depth.
    loop_groups: list[list[Bead]] = []
    for k, a_k in enumerate(loops):
        kind = "outer" if k == 0 else "inner"
        group = [Bead(kind, xy, True, np.full(len(xy), w)) for xy, _h in _loop_rings(a_k, ctx.res)]
        loop_groups.append(group)
    if ctx.external_last:
        loop_groups = loop_groups[1:][::-1] + loop_groups[:1]
    groups = [*loop_groups, thin_beads, gap_beads, infill_beads]
    return groups, dropped


def _thin_walls(parts: np.ndarray, ctx: _Ctx) -> tuple[list[Bead], float]:
    """Single beads for the parts of an island the outer loop cannot reach; dropped area.

    A part is dropped only if it is narrower than ``min_width`` everywhere (no disc of that
    diameter fits in it); the others get medial beads whose widths are clamped to
    ``[min_bead, max_width]``. The dropped area is the area of the dropped parts (and of any
    printable part the medial axis gave no bead). ``parts``: (n,) shapely.Polygon.
    """
    if len(parts) == 0:
        return [], 0.0
    core = shapely.buffer(parts, -ctx.wmin / 2, quad_segs=2)
    b = shapely.bounds(parts)
    big = np.hypot(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) >= ctx.w
    fits = ~shapely.is_empty(core) & big
    dropped = float(shapely.area(parts[~fits]).sum())
    if not fits.any():
        return [], dropped
    keep = parts[fits]
    beads, rest = _small_beads(keep, ctx, widen=0.0, kind="thin", clamp=True, clip=False)
    if len(rest):
        beads += _medial_beads(
            shapely.multipolygons(list(rest)), ctx, widen=0.0, kind="thin", clamp=True, clip=False
        )
    if beads:
        tree = shapely.STRtree(keep)
        # A wall's bead reaches past it by no more than min_bead does past a min_width wall.
        beads = _balance(beads, keep, tree, ctx, slack=ctx.wbead - ctx.wmin)
        starts = shapely.points(np.array([b.xy[len(b.xy) // 2] for b in beads]))
        hit = np.unique(tree.query(shapely.buffer(starts, ctx.wmax), predicate="intersects")[1])
        missed = np.setdiff1d(np.arange(len(keep)), hit)
        dropped += float(shapely.area(keep[missed]).sum())
    else:
        dropped += float(shapely.area(keep).sum())
    return beads, dropped


def _balance(
    beads: list[Bead],
    parts: np.ndarray,
    tree: Any,
    ctx: _Ctx,
    *,
    slack: float = math.inf,
) -> list[Bead]:
    """Bead widths (and ends) that make each part deposit its own area, in [min_bead, max_width].

    A bead of width *w* deposits ``w − h(1 − π/4)`` per unit length (:func:`flow_area`), so a
    bead as wide as its wall falls short by ``h(1 − π/4)``; and the medial widths under-count
    the wall where it widens between samples, at the ends and at junctions. Each segment of
    base width *W* (the wall's width there) gets ``h(1 − π/4) + k·W``, at most ``W + slack``,
    clamped to ``[min_bead, max_width]``, with one factor *k* in
    ``[1, TOOLPATH_BALANCE_MAX]`` per part, the largest that does not fill the part beyond
    its area. Where clamping up to ``min_bead`` over-fills a part even at ``k = 1`` (walls
    narrower than ``min_bead − h(1 − π/4)``), its beads are shortened at their narrower ends
    (:func:`_trim`, each by its share of the excess, never below ``min_bead`` long).

    Parameters
    ----------
    beads : list of Bead
        Open beads with their walls' (unclamped) widths as widths; each belongs to the part
        nearest its middle (vertex, or mid-point of its middle segment).
    parts : (p,) shapely.Polygon
    tree : shapely.STRtree
        Of ``parts``.
    slack : float
        No segment is made wider than its base width plus this (mm), unless clamped up to
        ``min_bead``: how far a bead may reach beyond its wall.

    Returns
    -------
    list of Bead
        The same paths with the new widths.
    """
    if not beads:
        return beads
    nv = np.array([len(b.xy) for b in beads])
    allxy = np.concatenate([b.xy for b in beads])
    first = np.cumsum(nv) - nv  # index of each bead's first vertex
    inner = np.ones(len(allxy) - 1, dtype=bool)
    inner[first[1:] - 1] = False  # no segment from a bead's last vertex to the next bead
    seglen = np.hypot(*np.diff(allxy, axis=0).T)[inner]
    nseg = nv - 1
    base = np.concatenate([b.width for b in beads])
    mid = 0.5 * (allxy[first + (nv - 1) // 2] + allxy[first + nv // 2])
    src, owner = tree.query_nearest(shapely.points(mid), all_matches=False)
    ob = np.empty(len(beads), dtype=np.int64)
    ob[src] = owner
    o = np.repeat(ob, nseg)  # part of each segment
    npart = len(parts)
    target = shapely.area(parts)
    c = ctx.w - ctx.s  # h(1 − π/4)
    cap = np.minimum(base + slack, ctx.wmax)  # the widest each segment may get

    def deposit(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each part's deposit at k, and its slope dD/dk (the segments that widen with k)."""
        raw = c + k[o] * base
        wk = np.maximum(np.minimum(raw, cap), ctx.wbead)
        free = (raw > ctx.wbead) & (raw < cap)
        return (
            np.bincount(o, seglen * (wk - c), minlength=npart),
            np.bincount(o, seglen * base * free, minlength=npart),
        )

    # The largest k in [1, TOOLPATH_BALANCE_MAX] with deposit(k) ≤ target: the deposit is
    # piecewise linear and grows with k; Newton steps from below (up to the bracket's top),
    # bisection where one overshoots.
    lo = np.ones(npart)
    hi = np.full(npart, TOOLPATH_BALANCE_MAX)
    d, slope = deposit(lo)
    hi = np.where(d >= target, lo, hi)
    untried = np.ones(npart, dtype=bool)  # hi is TOOLPATH_BALANCE_MAX, not yet evaluated
    for _ in range(TOOLPATH_BALANCE_STEPS):
        todo = (hi - lo > 1e-6) & (d < target * (1 - 1e-4))
        if not todo.any():
            break
        newton = lo + (target - d) / np.maximum(slope, 1e-300)
        k = np.where(untried, hi, 0.5 * (lo + hi))
        k = np.where((slope > 0) & (newton < hi), np.maximum(newton, lo), k)
        k = np.where(todo, k, lo)
        dk, sk = deposit(k)
        over = dk > target * (1 + 1e-9)
        untried &= ~over & (k < hi)
        hi = np.where(over, k, hi)
        lo = np.where(over, lo, k)
        d, slope = np.where(over, d, dk), np.where(over, slope, sk)
    width = np.maximum(np.minimum(c + lo[o] * base, cap), ctx.wbead)  # never above the area
    # What clamping up to min_bead over-fills even at k = 1: cut off the beads' ends.
    filled = np.bincount(o, seglen * (width - c), minlength=npart)
    excess = filled - target
    trim = (excess > 1e-9 * target)[ob]
    s0 = np.cumsum(nseg) - nseg  # each bead's first segment
    out = []
    for i, (b, wb) in enumerate(zip(beads, np.split(width, s0[1:]), strict=True)):
        if trim[i]:
            j, sl = int(ob[i]), slice(s0[i], s0[i] + nseg[i])
            share = float(excess[j] * (seglen[sl] * (wb - c)).sum() / filled[j])
            pts, wb = _trim(b.xy, wb, base[sl], seglen[sl], share, c, ctx.wbead)
            out.append(Bead(b.kind, pts, False, wb))
        else:
            out.append(Bead(b.kind, b.xy, False, wb))
    return out


def _trim(
    xy: np.ndarray,
    width: np.ndarray,
    base: np.ndarray,
    length: np.ndarray,
    cut: float,
    c: float,
    min_len: float,
) -> tuple[np.ndarray, np.ndarray]:
    """An open bead shortened at its narrower end (both ends if alike) to deposit ``cut`` less.

    Parameters
    ----------
    xy : (n, 2) float64
        Vertices.
    width, base, length : (n − 1,) float64
        Each segment's width, its wall's base width (which end is narrower) and its length.
    cut : float
        Deposit to remove (length × (width − c)), mm².
    c : float
        ``h(1 − π/4)``: a segment of width *w* deposits ``(w − c)`` per mm.
    min_len : float
        The bead keeps at least this length, mm.

    Returns
    -------
    ((m, 2) float64, (m − 1,) float64)
        The shortened bead's vertices and widths.
    """
    lens, wl, bl = length.tolist(), width.tolist(), base.tolist()
    s, e = 0, len(wl) - 1  # segments s … e remain; p, q: their (moved) outer ends
    p, q = xy[0], xy[-1]
    left, total = cut, sum(lens)
    while left > 0 and total > min_len:
        if s == e:  # one segment: both ends move
            d = 0.5 * min(total - min_len, left / (wl[s] - c))
            u = (q - p) / total
            p, q = p + u * d, q - u * d
            break
        alike = abs(bl[s] - bl[e]) <= 1e-9 * max(abs(bl[s]), abs(bl[e]))
        ends = (s, e) if alike else ((s,) if bl[s] < bl[e] else (e,))
        share, room = left / len(ends), (total - min_len) / len(ends)
        d = [min(room, share / (wl[i] - c)) for i in ends]
        whole = [i for i, di in zip(ends, d, strict=True) if di >= lens[i]]
        if whole:  # end segments go entirely (never all: each is at most ``room`` long)
            for i in whole:
                left -= lens[i] * (wl[i] - c)
                total -= lens[i]
            if s in whole:
                s += 1
                p = xy[s]
            if e in whole:
                e -= 1
                q = xy[e + 1]
            continue
        for i, di in zip(ends, d, strict=True):  # the rest of the cut, or down to min_len
            if i == s:
                p = p + (xy[s + 1] - p) * (di / lens[s])
                lens[s] -= di
            else:
                q = q + (xy[e] - q) * (di / lens[e])
                lens[e] -= di
        break
    return np.vstack([p, xy[s + 1 : e + 1], q]), width[s : e + 1].copy()


def _small_beads(
    parts: np.ndarray,
    ctx: _Ctx,
    *,
    widen: float,
    kind: str,
    clamp: bool = False,
    clip: bool = True,
) -> tuple[list[Bead], np.ndarray]:
    """One straight bead for each small part (diameter < :data:`TOOLPATH_SMALL_PART` × w).

    The bead runs along the long axis of the part's minimum rotated rectangle, as wide as the
    part's mean width (area / length) plus ``widen``, clamped to ``[min_bead, max_width]``,
    ending half a width short of the rectangle's ends. Parts smaller than
    :data:`TOOLPATH_MIN_PART_AREA` × w² get no bead. Without ``clip`` the beads carry the
    unclamped widths (for :func:`_balance`; the ends are placed with the clamped ones).
    Returns the beads and the other parts.
    """
    if len(parts) == 0:
        return [], parts
    b = shapely.bounds(parts)
    small = np.hypot(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) < TOOLPATH_SMALL_PART * ctx.w
    if not small.any():
        return [], parts
    sp = parts[small]
    rect = shapely.oriented_envelope(sp)
    ok = shapely.get_type_id(rect) == 3
    beads: list[Bead] = []
    if ok.any():
        rc = shapely.get_coordinates(shapely.get_exterior_ring(rect[ok])).reshape(-1, 5, 2)[:, :4]
        e01 = np.hypot(*(rc[:, 1] - rc[:, 0]).T)
        e12 = np.hypot(*(rc[:, 2] - rc[:, 1]).T)
        long01 = e01 >= e12
        # Mid-points of the two short sides.
        m_a = np.where(long01[:, None], 0.5 * (rc[:, 1] + rc[:, 2]), 0.5 * (rc[:, 0] + rc[:, 1]))
        m_b = np.where(long01[:, None], 0.5 * (rc[:, 3] + rc[:, 0]), 0.5 * (rc[:, 2] + rc[:, 3]))
        length = np.maximum(e01, e12)
        mean_w = shapely.area(sp[ok]) / np.maximum(length, 1e-12)
        wv = mean_w + widen
        keep = ((wv >= ctx.wmin) | clamp) & (
            shapely.area(sp[ok]) >= TOOLPATH_MIN_PART_AREA * ctx.w**2
        )
        wc = np.clip(wv, ctx.wbead, ctx.wmax)
        u = (m_b - m_a) / np.maximum(length, 1e-12)[:, None]
        cut = np.minimum(0.5 * wc, 0.25 * length)[:, None]
        pa, pb = m_a + u * cut, m_b - u * cut
        wout = wc if clip else wv
        for k in np.nonzero(keep)[0].tolist():
            beads.append(Bead(kind, np.array([pa[k], pb[k]]), False, np.array([wout[k]])))
    return beads, parts[~small]


def _medial_beads(
    poly: Any, ctx: _Ctx, *, widen: float, kind: str, clamp: bool = False, clip: bool = True
) -> list[Bead]:
    """Single beads along the medial axis of a narrow (Multi)Polygon.

    Each segment (at most ``w`` long, so that widths follow a tapering wall) is as wide as
    ``poly`` there (twice the distance from the segment's mid-point to the boundary) plus
    ``widen``, clamped to ``[min_bead, max_width]``.
    Without ``clamp``, segments narrower than ``min_width`` are cut out; with it, paths are kept
    whole (the caller has checked the part is printable). Without ``clip`` the beads carry the
    unclamped widths (for :func:`_balance`; their ends are placed with the clamped ones).
    """
    paths = medial_axis(poly, step=ctx.w / 4, prune=ctx.w, min_width=0.5 * ctx.wmin)
    if not paths:
        return []
    allxy = np.concatenate([xy for xy, _ in paths])
    lines = shapely.linestrings(
        allxy, indices=np.repeat(np.arange(len(paths)), [len(xy) for xy, _ in paths])
    )
    if ctx.res > 0:
        # Douglas–Peucker alone: an open path needs no topology kept (9 × faster)
        lines = shapely.simplify(lines, ctx.res, preserve_topology=False)
    lines = shapely.segmentize(lines, ctx.w)  # a width at least every w along the path
    xy, which = shapely.get_coordinates(lines, return_index=True)
    if len(xy) < 2:
        return []
    # Segments: consecutive vertices of one path.
    seg = np.nonzero(which[1:] == which[:-1])[0]  # segment i runs xy[i] → xy[i + 1]
    if len(seg) == 0:
        return []
    mids = 0.5 * (xy[seg] + xy[seg + 1])
    boundary = shapely.boundary(poly)
    shapely.prepare(boundary)
    wseg = 2.0 * shapely.distance(shapely.points(mids), boundary) + widen
    ok = np.ones(len(seg), dtype=bool) if clamp else wseg >= ctx.wmin
    seg, wraw = seg[ok], wseg[ok]
    wseg = np.clip(wraw, ctx.wbead, ctx.wmax)
    if len(seg) == 0:
        return []
    # Runs of consecutive kept segments of one path: each a bead.
    new_run = np.r_[True, seg[1:] != seg[:-1] + 1]
    first = np.nonzero(new_run)[0]  # index into seg of each run's first segment
    last = np.r_[first[1:], len(seg)] - 1
    a, b = seg[first], seg[last] + 1  # vertex range xy[a : b + 1] of each run
    ends = _extend_ends(xy, a, b, wseg[first], wseg[last], poly)
    # Length of each run with its ends moved: inner segments as they are, end segments anew.
    seglen = np.hypot(*(xy[seg + 1] - xy[seg]).T)
    run_len = np.add.reduceat(seglen, first)
    one = a + 1 == b  # a single segment: both ends move
    d0 = np.hypot(*(xy[a + 1] - ends[:, 0]).T) - seglen[first]
    d1 = np.hypot(*(ends[:, 1] - xy[b - 1]).T) - seglen[last]
    run_len = np.where(
        one, np.hypot(*(ends[:, 1] - ends[:, 0]).T), run_len + d0 + np.where(one, 0.0, d1)
    )
    out: list[Bead] = []
    for r in np.nonzero(run_len >= ctx.wbead)[0].tolist():
        i, j = int(a[r]), int(b[r])
        pts = xy[i : j + 1].copy()
        pts[0], pts[-1] = ends[r, 0], ends[r, 1]
        wout = wseg if clip else wraw
        out.append(Bead(kind, pts, False, wout[first[r] : last[r] + 1].copy()))
    return out


def _extend_ends(
    xy: np.ndarray, a: np.ndarray, b: np.ndarray, wa: np.ndarray, wb: np.ndarray, poly: Any
) -> np.ndarray:
    """Path ends lengthened by half their width where that stays inside ``poly``.

    Parameters
    ----------
    xy : (n, 2) float64
        Vertices; path r runs ``xy[a[r] : b[r] + 1]`` (b > a).
    a, b : (r,) int64
    wa, wb : (r,) float64
        Widths of each path's first and last segments.
    poly : shapely geometry (prepared)

    Returns
    -------
    (r, 2, 2) float64
        New first and last vertex of each path. Each end moves by ``f × w/2`` along its end
        segment, with the first ``f`` of 1, 0.999, 0.75, 0.5, 0.25 that lands inside (or stays).
    """
    end = np.stack([xy[a], xy[b]], axis=1)  # (r, 2, 2)
    nb = np.stack([xy[a + 1], xy[b - 1]], axis=1)
    v = end - nb
    n = np.hypot(v[..., 0], v[..., 1])
    good = n > 0
    u = v / np.where(good, n, 1.0)[..., None]
    half = 0.5 * np.stack([wa, wb], axis=1)  # (r, 2)
    fs = np.array([1.0, 0.999, 0.75, 0.5, 0.25])
    cand = end[:, :, None, :] + u[:, :, None, :] * (half[:, :, None] * fs)[..., None]
    inside = shapely.intersects_xy(poly, cand[..., 0].ravel(), cand[..., 1].ravel())
    inside = inside.reshape(cand.shape[:3]) & good[..., None]
    hit = inside.any(axis=2)
    k = np.argmax(inside, axis=2)
    r, e = np.nonzero(hit)
    out = end.copy()
    out[r, e] = cand[r, e, k[r, e]]
    return out


def medial_axis(
    poly: Any, *, step: float, prune: float, min_width: float = 0.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Approximate medial axis of a (Multi)Polygon as polylines with local widths.

    The boundary is densified to ``step``; the circumcentres of its Delaunay triangles that lie
    inside the polygon are the Voronoi vertices of the samples (medial-axis points), joined
    where their triangles are neighbours; twice a triangle's circumradius is the local width.
    Leaf branches shorter than ``prune`` (spurs to corners) are removed. The triangles are
    GEOS's (:func:`_delaunay`).

    Parameters
    ----------
    poly : shapely.Polygon or MultiPolygon
    step : float
        Boundary sampling distance, mm.
    prune : float
        Spurs shorter than this are pruned, mm.
    min_width : float
        Medial points where the polygon is narrower than this are left out, mm.

    Returns
    -------
    list of ((k, 2) float64, (k,) float64)
        Polyline vertices and the local width at each, k ≥ 2.
    """
    dense = shapely.segmentize(poly, step)
    pts = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(dense)))
    if len(pts) < 4:
        return []
    P = _delaunay(dense)  # (t, 3, 2)
    if len(P) == 0:
        return []
    verts = _Vertices(pts)  # vertex indices only where needed: ring order, adjacency
    a = P[:, 1] - P[:, 0]
    b = P[:, 2] - P[:, 0]
    cr = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    d = 2.0 * cr
    ok = np.abs(d) > 1e-300
    d = np.where(ok, d, 1.0)
    a2 = np.sum(a * a, axis=1)
    b2 = np.sum(b * b, axis=1)
    ux = (b[:, 1] * a2 - a[:, 1] * b2) / d
    uy = (a[:, 0] * b2 - b[:, 0] * a2) / d
    cc = P[:, 0] + np.stack([ux, uy], axis=1)
    rad = np.hypot(ux, uy)
    shapely.prepare(poly)
    inside = ok & shapely.contains_xy(poly, cc[:, 0], cc[:, 1])
    width = 2.0 * rad
    # Triangles across a strip thinner than the sampling step are obtuse, with circumcentres
    # outside the polygon: their node is the mid-point of the longest edge, the width the
    # smallest altitude.
    c = np.nonzero(ok & ~inside)[0]  # candidates
    Pc = P[c]
    e = np.stack([Pc[:, 1] - Pc[:, 0], Pc[:, 2] - Pc[:, 1], Pc[:, 0] - Pc[:, 2]], axis=1)
    el = np.hypot(e[..., 0], e[..., 1])
    kmax = np.argmax(el, axis=1)
    lmax = el[np.arange(len(c)), kmax]
    alt = np.abs(cr[c]) / np.maximum(lmax, 1e-300)
    obtuse = (2.0 * lmax**2 > np.sum(el**2, axis=1)) & (alt < 0.5 * step)
    srt = np.sort(verts.ids(P[c[obtuse]]), axis=1)
    obtuse[obtuse] = srt[:, 2] - srt[:, 0] > 2  # not three consecutive samples of a ring
    if obtuse.any():
        o = c[obtuse]
        ko = kmax[obtuse]
        mid = 0.5 * (P[o, ko] + P[o, (ko + 1) % 3])
        cc[o] = mid
        width[o] = alt[obtuse]
        inside[o] = shapely.contains_xy(poly, mid[:, 0], mid[:, 1])
    inside &= width > min_width
    keep = np.nonzero(inside)[0]
    e = keep[_neighbours(verts.ids(P[keep]), verts.n)]  # neighbouring medial nodes
    if len(e) == 0:
        return []
    paths = _prune_and_chain(cc, e, prune, width)
    return [(cc[p], width[p]) for p in paths if len(p) >= 2]


def _delaunay(geom: Any) -> np.ndarray:
    """The Delaunay triangles of the vertices of *geom* (GEOS), by their corners' coordinates.

    GEOS's triangulation (``shapely.delaunay_triangles``) needs no ``scipy.spatial``, whose
    import (≈ 0.4 s) each planning worker would otherwise pay, and is faster than Qhull's on
    these samples. Its corners are the input coordinates exactly (:class:`_Vertices` finds
    them back). Duplicate points count once; cocircular points may be split otherwise than by
    Qhull.

    Returns
    -------
    (t, 3, 2) float64
        t = 0 when the points span no area.
    """
    try:
        q = shapely.get_coordinates(shapely.delaunay_triangles(geom))
    except shapely.errors.GEOSException:  # a degenerate configuration GEOS cannot locate in
        return np.empty((0, 3, 2))
    return q.reshape(-1, 4, 2)[:, :3]  # each triangle a closed ring of four


class _Vertices:
    """Points found back by their exact coordinates (the first of equal points).

    Parameters
    ----------
    pts : (n, 2) float64
    """

    def __init__(self, pts: np.ndarray) -> None:
        key = pts[:, 0] + 1j * pts[:, 1]  # complex numbers sort by (x, y): exact keys
        self.n = len(pts)
        self._order = np.argsort(key, kind="stable")
        self._sorted = key[self._order]

    def ids(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) coordinates of some of the points → (...) their indices."""
        found = np.searchsorted(self._sorted, (xy[..., 0] + 1j * xy[..., 1]).ravel())
        return self._order[found].reshape(xy.shape[:-1])


def _neighbours(simplices: np.ndarray, n: int) -> np.ndarray:
    """The pairs of triangles sharing an edge.

    Parameters
    ----------
    simplices : (t, 3) int64
        Vertex indices, < *n*.
    n : int

    Returns
    -------
    (e, 2) int64
        Indices into *simplices*, each pair once (``pairs[:, 0] < pairs[:, 1]``), sorted.
    """
    t = len(simplices)
    a = np.concatenate([simplices[:, [1, 2]], simplices[:, [2, 0]], simplices[:, [0, 1]]])
    ek = np.minimum(a[:, 0], a[:, 1]) * n + np.maximum(a[:, 0], a[:, 1])
    o = np.argsort(ek, kind="stable")
    same = np.nonzero(ek[o][1:] == ek[o][:-1])[0]
    tri = o % max(t, 1)
    pairs = np.sort(np.stack([tri[same], tri[same + 1]], axis=1), axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _prune_and_chain(
    nodes: np.ndarray, edges: np.ndarray, prune: float, width: np.ndarray
) -> list[np.ndarray]:
    """Chain medial edges into polylines between junctions, leaf spurs removed.

    A leaf branch is a spur (to a corner) when it is shorter than ``prune`` or than the local
    width at its junction (a corner of ≥ 60° throws a spur shorter than that); three passes,
    each removing every spur of the graph left by the previous one.

    The graph is first cut into *segments* — maximal paths whose inner nodes have degree 2 —
    with numpy (pointer jumping along directed edges), then pruned and chained segment by
    segment; polylines come out as a walk from each junction or leaf in index order would
    give them (cycles last, from their smallest node).

    Parameters
    ----------
    nodes : (n, 2) float64
    edges : (m, 2) int64
        Undirected, each once.
    prune : float
    width : (n,) float64

    Returns
    -------
    list of (k,) int64
        Node indices along each polyline.
    """
    m = len(edges)
    if m == 0:
        return []
    n = len(nodes)
    e0, e1 = edges[:, 0], edges[:, 1]
    elen = np.hypot(*(nodes[e0] - nodes[e1]).T)
    deg = np.bincount(edges.ravel(), minlength=n)
    # Darts (directed edges): d < m runs e0 → e1, d ≥ m the reverse; darts out of a node in
    # dart order (= the order a CSR walk over [e0; e1] visits them).
    M = 2 * m
    tail = np.concatenate([e0, e1])
    head = np.concatenate([e1, e0])
    twin = np.concatenate([np.arange(m, M), np.arange(m)])
    dlen = np.concatenate([elen, elen])
    order = np.argsort(tail, kind="stable")
    ptr = np.searchsorted(tail[order], np.arange(n + 1))
    # The dart after d = (u → v) continues through v when v has degree 2.
    o0 = order[np.minimum(ptr[head], M - 1)]
    o1 = order[np.minimum(ptr[head] + 1, M - 1)]
    nxt = np.where(deg[head] == 2, np.where(o0 == twin, o1, o0), -1)
    # Pointer jumping: p[d] → the last dart of d's segment, r[d] = darts from d to it.
    p = np.where(nxt >= 0, nxt, np.arange(M))
    r = (nxt >= 0).astype(np.int64)
    for _ in range(M.bit_length() + 1):
        r = r + r[p]
        p = p[p]
    cyc = nxt[p] >= 0  # on a cycle of degree-2 nodes: no last dart
    nc = np.nonzero(~cyc)[0]
    o = nc[np.lexsort((-r[nc], p[nc]))]  # darts of each directed segment, first to last
    gs = np.nonzero(np.r_[True, p[o][1:] != p[o][:-1]])[0] if len(o) else o
    ge = np.r_[gs[1:], len(o)]
    seg_len = np.add.reduceat(dlen[o], gs) if len(o) else np.zeros(0)
    sd = o[gs]  # first dart of each directed segment
    td = p[sd]  # last dart
    keep = sd < twin[td]  # one direction of each segment
    gs, ge, sd, td, seg_len = gs[keep], ge[keep], sd[keep], td[keep], seg_len[keep]
    A = tail[sd].tolist()  # segment ends
    B = head[td].tolist()
    ka = sd.tolist()  # the dart leaving A (its walk order at A), and leaving B
    kb = twin[td].tolist()
    L = seg_len.tolist()
    S = len(A)
    alive = [True] * S
    wl = width.tolist()
    at: dict[int, list[int]] = {}  # segment ends at each node (a loop twice)
    for s_ in range(S):
        at.setdefault(A[s_], []).append(s_)
        at.setdefault(B[s_], []).append(s_)

    cdeg = {v: len(ss) for v, ss in at.items()}  # degree of each segment end

    def branches() -> list[list[int]]:
        """Alive segments joined through nodes of degree 2."""
        parent = list(range(S))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for v, ss in at.items():
            if cdeg[v] == 2:
                a, b = (x for x in ss if alive[x])
                ra, rb = find(a), find(b)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
        comps: dict[int, list[int]] = {}
        for s_ in range(S):
            if alive[s_]:
                comps.setdefault(find(s_), []).append(s_)
        return list(comps.values())

    for _ in range(3):
        comps = branches()
        dead = []
        for comp in comps:
            ends = [v for s_ in comp for v in (A[s_], B[s_]) if cdeg[v] != 2]
            if len(ends) != 2:
                continue
            d0, d1 = cdeg[ends[0]], cdeg[ends[1]]
            if (d0 == 1 and d1 >= 3) or (d1 == 1 and d0 >= 3):
                j = ends[1] if d0 == 1 else ends[0]
                if sum(L[s_] for s_ in comp) < max(prune, wl[j]):
                    dead.extend(comp)
        if not dead:
            break
        for s_ in dead:
            alive[s_] = False
            cdeg[A[s_]] -= 1
            cdeg[B[s_]] -= 1
    comps = branches()
    # Node sequence of segment s_ from A to B.
    ol = o.tolist()
    gsl, gel = gs.tolist(), ge.tolist()
    headl = head.tolist()

    def seq(s_: int, forward: bool) -> list[int]:
        q = [A[s_]] + [headl[d] for d in ol[gsl[s_] : gel[s_]]]
        return q if forward else q[::-1]

    out: list[tuple[tuple[int, int], list[int]]] = []
    cycles: list[list[int]] = []
    for comp in comps:
        ends = [(v, k, s_) for s_ in comp for v, k in ((A[s_], ka[s_]), (B[s_], kb[s_]))]
        ends = [x for x in ends if cdeg[x[0]] != 2]
        if not ends:
            cycles.append(comp)
            continue
        v, k, s_ = min(ends)
        path: list[int] = []
        cur = v
        members = set(comp)
        prev_seg = -1
        while True:
            fwd = A[s_] == cur if A[s_] != B[s_] else ka[s_] == k
            q = seq(s_, fwd)
            path.extend(q if not path else q[1:])
            cur = q[-1]
            if cdeg[cur] != 2:
                break
            prev_seg = s_
            nxt_s = [x for x in at[cur] if alive[x] and x in members and x != prev_seg]
            if not nxt_s:
                break
            s_ = nxt_s[0]
        out.append(((v, k), path))
    out.sort(key=lambda x: x[0])
    paths = [np.array(q, dtype=np.int64) for _, q in out]
    # Cycles: those left by the pruning and the graph's own, from their smallest node.
    rings: list[list[int]] = []
    for comp in cycles:
        s_ = comp[0]
        ring = seq(s_, True)
        cur = ring[-1]
        prev_seg = s_
        members = set(comp)
        while cur != ring[0] or len(ring) == 1:
            nxt_s = [x for x in at[cur] if alive[x] and x in members and x != prev_seg]
            s_ = nxt_s[0] if nxt_s else prev_seg
            q = seq(s_, A[s_] == cur)
            ring.extend(q[1:])
            cur = ring[-1]
            prev_seg = s_
        rings.append(ring[:-1])
    if cyc.any():
        seen = [False] * M
        nxtl, twinl, taill = nxt.tolist(), twin.tolist(), tail.tolist()
        for d in np.nonzero(cyc)[0].tolist():
            if seen[d]:
                continue
            ring = []
            x = d
            while not seen[x]:
                seen[x] = seen[twinl[x]] = True
                ring.append(taill[x])
                x = nxtl[x]
            rings.append(ring)
    out_c = []
    for ring in rings:
        i = int(np.argmin(ring))
        ring = ring[i:] + ring[:i]
        x, a, b = ring[0], ring[1], ring[-1]
        # The walk leaves x by its first dart (in dart order) of the two on the cycle.
        darts = order[ptr[x] : ptr[x + 1]]
        da = int(darts[head[darts] == a][0])
        db = int(darts[head[darts] == b][0])
        if db < da:
            ring = [x, *ring[1:][::-1]]
        out_c.append((x, [*ring, x]))
    out_c.sort(key=lambda t: t[0])
    return paths + [np.array(q, dtype=np.int64) for _, q in out_c]


def _rectilinear(
    region: Any, spacing: float, angle: float, width: float, kind: str, ctx: _Ctx
) -> list[Bead]:
    """Parallel lines ``spacing`` apart at ``angle``°, clipped to region, joined into zigzags.

    The lines sit on a grid fixed in bed coordinates (through the origin), so layers line up.
    """
    if region.is_empty or spacing <= 0:
        return []
    t = math.radians(angle)
    c, sn = math.cos(t), math.sin(t)
    # Edges of every ring, rotated by −angle (scan lines become horizontal).
    rings = shapely.get_rings(shapely.get_parts(region))
    xy = shapely.get_coordinates(rings)
    cnt = shapely.get_num_coordinates(rings)
    rx = xy[:, 0] * c + xy[:, 1] * sn
    ry = -xy[:, 0] * sn + xy[:, 1] * c
    last = np.cumsum(cnt) - 1
    valid = np.ones(len(xy), dtype=bool)
    valid[last] = False  # no edge from a ring's closing vertex to the next ring
    i0 = np.nonzero(valid)[0]
    x0, y0, x1, y1 = rx[i0], ry[i0], rx[i0 + 1], ry[i0 + 1]
    lo = np.minimum(y0, y1)
    hi = np.maximum(y0, y1)
    k0 = np.ceil(lo / spacing).astype(np.int64)
    k1 = np.ceil(hi / spacing).astype(np.int64)  # lines lo <= y < hi (half-open)
    n = np.maximum(k1 - k0, 0)
    e = np.repeat(np.arange(len(i0)), n)
    if len(e) == 0:
        return []
    k = k0[e] + (np.arange(len(e)) - np.repeat(np.cumsum(n) - n, n))
    yk = k * spacing
    xk = x0[e] + (yk - y0[e]) * (x1[e] - x0[e]) / (y1[e] - y0[e])
    o = np.lexsort((xk, k))
    k, xk, yk = k[o], xk[o], yk[o]
    # Even–odd pairing along each scan line.
    start = np.r_[True, k[1:] != k[:-1]]
    rank = np.arange(len(k)) - np.maximum.accumulate(np.where(start, np.arange(len(k)), 0))
    left = np.nonzero(rank % 2 == 0)[0]
    left = left[(left + 1 < len(k))]
    left = left[k[left + 1] == k[left]]
    xa, xb, yy, line = xk[left], xk[left + 1], yk[left], k[left]
    good = xb - xa > 1e-9
    xa, xb, yy, line = xa[good], xb[good], yy[good], line[good]
    if len(xa) == 0:
        return []
    a = np.stack([xa * c - yy * sn, xa * sn + yy * c], axis=1)
    b = np.stack([xb * c - yy * sn, xb * sn + yy * c], axis=1)
    # A tolerance for connectors along the boundary (µm: two segments per quarter circle are
    # within 0.15 µm of the round buffer and a quarter of its vertices).
    grown = region.buffer(1e-6 + 1e-3 * spacing, quad_segs=2)
    shapely.prepare(grown)
    return _chain_lines(a, b, line, spacing, width, kind, grown)


def _close_pairs(pts: np.ndarray, r: float) -> np.ndarray:
    """The pairs of points at most *r* apart (a fixed-radius search on a grid of cells *r* wide).

    What ``scipy.spatial.cKDTree.query_pairs`` gives, without importing ``scipy.spatial``
    (≈ 0.4 s in each planning worker): points are binned in square cells of side *r*, and only
    the points of neighbouring cells are compared.

    Parameters
    ----------
    pts : (n, 2) float64
    r : float
        > 0.

    Returns
    -------
    (m, 2) int64
        Each pair once, ``i < j``, in no particular order.
    """
    n = len(pts)
    if n < 2:
        return np.empty((0, 2), dtype=np.int64)
    cell = np.floor((pts - pts.min(axis=0)) / r).astype(np.int64)
    ny = int(cell[:, 1].max()) + 3  # rows of the key; +1 shift keeps cell row −1 in range
    key = (cell[:, 0] + 1) * ny + (cell[:, 1] + 1)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    out = []
    # Each unordered pair of cells once: the cell itself, and four of its eight neighbours.
    for dx, dy in ((0, 0), (0, 1), (1, -1), (1, 0), (1, 1)):
        target = key + dx * ny + dy
        lo = np.searchsorted(ks, target, "left")
        cnt = np.searchsorted(ks, target, "right") - lo
        i = np.repeat(np.arange(n), cnt)
        j = order[np.repeat(lo - (np.cumsum(cnt) - cnt), cnt) + np.arange(len(i))]
        if dx == 0 and dy == 0:
            keep = i < j
            i, j = i[keep], j[keep]
        out.append(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1))
    pairs = np.concatenate(out)
    d = pts[pairs[:, 0]] - pts[pairs[:, 1]]
    return pairs[np.hypot(d[:, 0], d[:, 1]) <= r]


def _chain_lines(
    a: np.ndarray,
    b: np.ndarray,
    line: np.ndarray,
    spacing: float,
    width: float,
    kind: str,
    inside: Any,
) -> list[Bead]:
    """Chain segments (a_i → b_i) on scan lines ``line_i`` into zigzag beads.

    From the end of the current bead, the nearest free segment end on the same or a
    neighbouring scan line is appended when it is within two spacings and the connector stays
    inside the region; otherwise a new bead starts at the nearest free segment. (Ties: a
    segment's start before its end, then the lower scan line, then the lower index.)

    Parameters
    ----------
    a, b : (n, 2) float64
        Segment ends.
    line : (n,) int64
        Scan line of each segment.
    """
    n = len(a)
    used = [False] * n
    free = np.ones(n, dtype=bool)  # = not used, for the nearest-free searches
    link = 2.0 * spacing
    # Candidates of every segment end within ``link`` (ends 2i: a_i, 2i + 1: b_i), nearest
    # first: the free one first in the list is the nearest free end.
    ends = np.empty((2 * n, 2))
    ends[0::2], ends[1::2] = a, b
    pairs = _close_pairs(ends, link * (1 + 1e-9) + 1e-12)
    pairs = np.concatenate([pairs, pairs[:, ::-1]]).reshape(-1, 2)
    p, q = pairs[:, 0], pairs[:, 1]
    sp, sq = p // 2, q // 2
    d = np.hypot(*(ends[q] - ends[p]).T)
    ok = (sp != sq) & (np.abs(line[sp] - line[sq]) <= 1) & (d <= link)
    p, q, sq, d = p[ok], q[ok], sq[ok], d[ok]
    o = np.lexsort((sq, line[sq], q % 2, d, p))
    p, q, d = p[o], q[o], d[o]
    cuts = np.searchsorted(p, np.arange(2 * n + 1))
    ql, dl, cl = q.tolist(), d.tolist(), cuts.tolist()
    beads: list[Bead] = []
    cur = 0
    while True:
        path = [a[cur], b[cur]]
        used[cur] = True
        free[cur] = False
        e = 2 * cur + 1  # the bead's last vertex: an end of its last segment
        while True:
            for t in range(cl[e], cl[e + 1]):
                if not used[ql[t] // 2]:
                    break
            else:
                break  # no free end within reach
            qe, dist = ql[t], dl[t]
            j = qe // 2
            p_, q_ = (b[j], a[j]) if qe % 2 else (a[j], b[j])
            if dist > 1e-9 and not shapely.covers(inside, shapely.linestrings([path[-1], p_])):
                break
            path += [p_, q_]
            used[j] = True
            free[j] = False
            e = qe ^ 1  # the far end of segment j
        xy = np.array(path)
        beads.append(Bead(kind, xy, False, np.full(len(xy) - 1, width)))
        left = np.nonzero(free)[0]
        if len(left) == 0:
            break
        end = path[-1]
        dist = np.minimum(np.hypot(*(a[left] - end).T), np.hypot(*(b[left] - end).T))
        cur = int(left[np.argmin(dist)])
    return beads


def _island_order(polys: list[Any], pos: np.ndarray | None) -> list[int]:
    """Nearest-neighbour order of islands from the nozzle position."""
    n = len(polys)
    if n <= 1:
        return list(range(n))
    arr = np.array(polys, dtype=object)
    left = list(range(n))
    order: list[int] = []
    if pos is None:
        b = shapely.bounds(arr)
        first = int(np.lexsort((b[:, 0], b[:, 1]))[0])
    else:
        first = int(np.argmin(shapely.distance(arr, shapely.Point(pos))))
    order.append(first)
    left.remove(first)
    cur = polys[first]
    while left:
        d = shapely.distance(arr[left], shapely.centroid(cur))
        nxt = left[int(np.argmin(d))]
        order.append(nxt)
        left.remove(nxt)
        cur = polys[nxt]
    return order


def _seam_index(xy: np.ndarray, pos: np.ndarray | None, ctx: _Ctx) -> int:
    if ctx.seam == "random":
        return int(ctx.rng.integers(len(xy)))
    if ctx.seam == "nearest" and pos is not None:
        return int(np.argmin(np.hypot(xy[:, 0] - pos[0], xy[:, 1] - pos[1])))
    if ctx.seam in ("aligned", "nearest") and ctx.seam_point is not None:
        sp = ctx.seam_point
        return int(np.argmin(np.hypot(xy[:, 0] - sp[0], xy[:, 1] - sp[1])))
    # rear: largest y, then smallest x (then the first)
    top = np.nonzero(xy[:, 1] == xy[:, 1].max())[0]
    return int(top[np.argmin(xy[top, 0])])


def _seams(
    verts: np.ndarray, starts: np.ndarray, lens: list[int], sp: tuple[float, float] | None
) -> np.ndarray:
    """Seam vertex of each loop: the one nearest ``sp``, or the rear one (as :func:`_seam_index`).

    Parameters
    ----------
    verts : (v, 2) float64
        The loops' vertices, one loop after the other.
    starts : (n,) int64
        Index of each loop's first vertex; ``lens`` its vertex count.
    sp : (2,) float or None
        Seam point; None: the largest y, then the smallest x.

    Returns
    -------
    (n,) int64
    """
    owner = np.repeat(np.arange(len(starts)), lens)
    idx = np.arange(len(verts))
    big = len(verts)
    if sp is not None:
        d = np.hypot(verts[:, 0] - sp[0], verts[:, 1] - sp[1])
        best = d == np.minimum.reduceat(d, starts)[owner]
    else:  # rear: largest y, then smallest x
        y, x = verts[:, 1], verts[:, 0]
        top = y == np.maximum.reduceat(y, starts)[owner]
        xm = np.minimum.reduceat(np.where(top, x, np.inf), starts)
        best = top & (x == xm[owner])
    return np.minimum.reduceat(np.where(best, idx, big), starts) - starts


def _order_group(
    group: list[Bead], pos: np.ndarray | None, ctx: _Ctx
) -> tuple[list[Bead], np.ndarray | None]:
    """Nearest-neighbour order inside a group; loops rotated to their seams, paths flipped.

    A loop's distance is that of its nearest vertex, a path's that of its nearer end.
    """
    n = len(group)
    closed = np.array([b.closed for b in group])
    any_closed = bool(closed.any())
    all_closed = bool(closed.all())
    if not all_closed:
        ends = np.array([(b.xy[0], b.xy[-1]) for b in group])  # (n, 2, 2): first, last
        ex, ey = ends[..., 0], ends[..., 1]
    seams: dict[int, int] = {}
    if any_closed:
        loops = np.nonzero(closed)[0]
        verts = np.concatenate([group[i].xy for i in loops.tolist()])
        lens = [len(group[i].xy) for i in loops.tolist()]
        starts = np.cumsum([0, *lens])[:-1]
        if ctx.seam in ("aligned", "rear"):  # seams that do not depend on the nozzle
            sp = ctx.seam_point if ctx.seam == "aligned" else None
            seams = dict(zip(loops.tolist(), _seams(verts, starts, lens, sp).tolist(), strict=True))
    left = np.ones(n, dtype=bool)
    out: list[Bead] = []
    for step in range(n):
        if pos is None:
            j = step if step < n and left[step] else int(np.argmax(left))
        else:
            if any_closed:
                dv = np.hypot(verts[:, 0] - pos[0], verts[:, 1] - pos[1])
                dl = np.minimum.reduceat(dv, starts)
            if all_closed:
                d = dl
            else:
                d = np.hypot(ex - pos[0], ey - pos[1]).min(axis=1)
                if any_closed:
                    d[loops] = dl
            d[~left] = np.inf
            j = int(np.argmin(d))
        left[j] = False
        b = group[j]
        if b.closed:
            k = seams[j] if j in seams else _seam_index(b.xy, pos, ctx)
            if k:
                xy = np.concatenate((b.xy[k:], b.xy[:k]))
                b = Bead(b.kind, xy, True, np.concatenate((b.width[k:], b.width[:k])))
            pos = b.xy[0]
        else:
            if pos is not None and math.dist(b.xy[-1], pos) < math.dist(b.xy[0], pos):
                b = Bead(b.kind, b.xy[::-1].copy(), False, b.width[::-1].copy())
            pos = b.xy[-1]
        out.append(b)
    return out, pos


def _plan_end(plan: LayerPlan) -> tuple[float, float] | None:
    if not plan.islands:
        return None
    b = plan.islands[-1][-1]
    p = b.xy[0] if b.closed else b.xy[-1]
    return float(p[0]), float(p[1])
