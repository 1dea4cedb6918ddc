"""Thin walls and gap fill: single beads along the medial axis of narrow regions.

What the outer loop cannot reach (parts narrower than about two lines), and the gaps between
loops, are printed as single beads (``"thin"``) along their medial axes
(:func:`fabpore.medial.medial_axis`), each segment as wide as the region there. Thin walls
then deposit their own area: :func:`balance` widens a part's beads by one factor where the
medial widths fall short, and shortens them at their narrow ends where clamping up to the
narrowest printable bead over-fills (:func:`_trim`). Small parts get one straight bead along
their long axis (:func:`small_beads`). Called by :func:`fabpore.toolpath.plan_layer`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from fabpore.constants import (
    TOOLPATH_BALANCE_MAX,
    TOOLPATH_BALANCE_STEPS,
    TOOLPATH_MEDIAL_STEP,
    TOOLPATH_MIN_PART_AREA,
    TOOLPATH_SMALL_PART,
)
from fabpore.medial import medial_axes
from fabpore.paths import Bead, PlanContext

__all__ = [
    "balance",
    "medial_beads",
    "medial_beads_groups",
    "single_beads_groups",
    "small_beads",
    "thin_walls",
    "thin_walls_groups",
]


def thin_walls(
    parts: np.ndarray, ctx: PlanContext, *, opened: bool = False
) -> tuple[list[Bead], float]:
    """Single beads for the parts of an island the outer loop cannot reach; dropped area.

    A part is dropped only if it is narrower than ``min_width`` everywhere (no disc of that
    diameter fits in it); the others get medial beads whose widths are clamped to
    ``[min_bead, max_width]``. The dropped area is the area of the dropped parts (and of any
    printable part the medial axis gave no bead). ``parts``: (n,) shapely.Polygon.
    ``opened``: the parts are what an opening by ``min_width / 2`` left, so a disc of
    ``min_width`` fits in each (the erosion that would check it again is skipped).
    """
    return thin_walls_groups([parts], ctx, opened=[opened])[0]


def thin_walls_groups(
    groups: Sequence[np.ndarray], ctx: PlanContext, *, opened: Sequence[bool]
) -> list[tuple[list[Bead], float]]:
    """:func:`thin_walls` of several groups of parts (the layers of a task), in one pass.

    The same beads and dropped areas as one call per group, bit for bit, for the fixed costs
    of one call (see :func:`fabpore.medial.medial_axes`).

    Parameters
    ----------
    groups : sequence (g) of (n_i,) shapely.Polygon
        Each group's parts; groups may overlap each other, parts of one group may not.
    ctx : PlanContext
        The settings of every group.
    opened : sequence (g) of bool
        As :func:`thin_walls`, for each group.

    Returns
    -------
    list (g) of (list of Bead, float)
    """
    G = len(groups)
    out: list[tuple[list[Bead], float]] = [([], 0.0) for _ in range(G)]
    counts = np.fromiter(map(len, groups), dtype=np.int64, count=G)
    if counts.sum() == 0:
        return out
    parts = np.concatenate([np.asarray(g, dtype=object) for g in groups])
    grp = np.repeat(np.arange(G), counts)
    b = shapely.bounds(parts)
    fits = np.hypot(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) >= ctx.w
    check = ~np.asarray(opened, dtype=bool)[grp]
    if check.any():
        fits[check] &= ~shapely.is_empty(shapely.buffer(parts[check], -ctx.wmin / 2, quad_segs=2))
    area = shapely.area(parts)
    bounds = np.r_[0, np.cumsum(counts)]
    dropped = [float(area[a:z][~fits[a:z]].sum()) for a, z in itertools.pairwise(bounds)]
    keep, kgrp = parts[fits], grp[fits]
    kcount = np.bincount(kgrp, minlength=G)
    kfirst = np.cumsum(kcount) - kcount
    beads = single_beads_groups(keep, kgrp, G, ctx, widen=0.0, kind="thin", clamp=True, clip=False)
    flat = [bead for g in range(G) for bead in beads[g]]
    if flat:
        # each bead's part: the nearest part of its own group to its middle (balance's rule)
        owner = np.empty(len(flat), dtype=np.int64)
        trees: dict[int, Any] = {}
        o = 0
        for g in range(G):
            n = len(beads[g])
            if n:
                a = int(kfirst[g])
                trees[g] = tree = shapely.STRtree(keep[a : a + int(kcount[g])])
                src, dst = tree.query_nearest(_bead_middles(beads[g]), all_matches=False)
                owner[o + src] = a + dst
            o += n
        # A wall's bead reaches past it by no more than min_bead does past a min_width wall.
        flat = _balance(flat, keep, owner, ctx, slack=ctx.wbead - ctx.wmin)
        reach = shapely.buffer(
            shapely.points(np.array([bd.xy[len(bd.xy) // 2] for bd in flat])), ctx.wmax
        )
        # a mask, not np.unique: that imports numpy.ma (≈ 40 ms) in each planning worker
        hit = np.zeros(len(keep), dtype=bool)
        o = 0
        for g in range(G):
            n = len(beads[g])
            beads[g] = flat[o : o + n]
            if n:
                found = trees[g].query(reach[o : o + n], predicate="intersects")[1]
                hit[int(kfirst[g]) + found] = True
            o += n
    for g in range(G):
        a, z = int(kfirst[g]), int(kfirst[g] + kcount[g])
        if beads[g]:
            lost = float(shapely.area(keep[a:z][~hit[a:z]]).sum())
        else:
            lost = float(shapely.area(keep[a:z]).sum())
        out[g] = (beads[g], dropped[g] + lost if z > a else dropped[g])
    return out


def _bead_middles(beads: list[Bead]) -> np.ndarray:
    """(n,) shapely.Point: the middle of each open bead (its middle vertex, or the mid-point
    of its middle segment), which :func:`balance` gives the bead's part by."""
    nv = np.array([len(b.xy) for b in beads])
    allxy = np.concatenate([b.xy for b in beads])
    first = np.cumsum(nv) - nv
    return shapely.points(0.5 * (allxy[first + (nv - 1) // 2] + allxy[first + nv // 2]))


def balance(
    beads: list[Bead],
    parts: np.ndarray,
    tree: Any,
    ctx: PlanContext,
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
    src, owner = tree.query_nearest(_bead_middles(beads), all_matches=False)
    ob = np.empty(len(beads), dtype=np.int64)
    ob[src] = owner
    return _balance(beads, parts, ob, ctx, slack=slack)


def _balance(
    beads: list[Bead], parts: np.ndarray, ob: np.ndarray, ctx: PlanContext, *, slack: float
) -> list[Bead]:
    """:func:`balance` with each bead's part given: *ob* (n,) indices into *parts*."""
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
            pts, wb = _trim(b.xy, wb, base[sl], seglen[sl], share, c, ctx.wbead, ctx.wmin)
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
    alike: float,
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
    alike : float
        End segments whose walls' widths differ by no more than this (mm; ``min_width``) are
        alike: the two ends of a uniform wall differ by the noise of its medial axis alone.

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
        ends = (s, e) if abs(bl[s] - bl[e]) <= alike else ((s,) if bl[s] < bl[e] else (e,))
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


def small_beads(
    parts: np.ndarray,
    ctx: PlanContext,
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
    unclamped widths (for :func:`balance`; the ends are placed with the clamped ones).
    Returns the beads and the other parts.
    """
    beads, _, rest = _small_beads_indexed(
        parts, ctx, widen=widen, kind=kind, clamp=clamp, clip=clip
    )
    return beads, parts[rest]


def _small_beads_indexed(
    parts: np.ndarray,
    ctx: PlanContext,
    *,
    widen: float,
    kind: str,
    clamp: bool = False,
    clip: bool = True,
) -> tuple[list[Bead], np.ndarray, np.ndarray]:
    """:func:`small_beads`, returning instead of the other parts: the part of each bead
    ((b,) int64, indices into *parts*) and the mask of the other parts ((n,) bool)."""
    none = np.empty(0, dtype=np.int64)
    if len(parts) == 0:
        return [], none, np.zeros(0, dtype=bool)
    b = shapely.bounds(parts)
    small = np.hypot(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) < TOOLPATH_SMALL_PART * ctx.w
    if not small.any():
        return [], none, ~small
    sp = parts[small]
    rect = shapely.oriented_envelope(sp)
    ok = shapely.get_type_id(rect) == 3
    beads: list[Bead] = []
    which: list[int] = []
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
        idx = np.flatnonzero(small)[ok]
        kept = np.flatnonzero(keep)
        # each bead's two ends and its width: rows of two arrays made at once (views)
        ends = np.stack([pa[kept], pb[kept]], axis=1)  # (m, 2, 2)
        widths = wout[kept].reshape(-1, 1)
        beads = [Bead(kind, ends[t], False, widths[t]) for t in range(len(kept))]
        which = idx[kept].tolist()
    return beads, np.array(which, dtype=np.int64), ~small


def single_beads_groups(
    parts: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    ctx: PlanContext,
    *,
    widen: float,
    kind: str,
    clamp: bool = False,
    clip: bool = True,
) -> list[list[Bead]]:
    """Each group's single beads: a straight one for each small part (:func:`small_beads`),
    then medial beads for the others (:func:`medial_beads_groups`).

    Parameters
    ----------
    parts : (n,) shapely.Polygon
    group : (n,) int64
        Group of each part, in ``0 … n_groups − 1``.
    n_groups : int
    ctx, widen, kind, clamp, clip :
        As :func:`small_beads` and :func:`medial_beads`, the same for every group.

    Returns
    -------
    list (n_groups) of list of Bead
    """
    out: list[list[Bead]] = [[] for _ in range(n_groups)]
    if len(parts) == 0:
        return out
    small, which, rest = _small_beads_indexed(
        parts, ctx, widen=widen, kind=kind, clamp=clamp, clip=clip
    )
    for bead, i in zip(small, which.tolist(), strict=True):
        out[int(group[i])].append(bead)
    medial = medial_beads_groups(
        parts[rest], group[rest], n_groups, ctx, widen=widen, kind=kind, clamp=clamp, clip=clip
    )
    for g in range(n_groups):
        out[g] += medial[g]
    return out


def medial_beads(
    poly: Any, ctx: PlanContext, *, widen: float, kind: str, clamp: bool = False, clip: bool = True
) -> list[Bead]:
    """Single beads along the medial axis of a narrow (Multi)Polygon.

    Each segment (at most ``w`` long, so that widths follow a tapering wall) is as wide as
    ``poly`` there (twice the distance from the segment's mid-point to the boundary) plus
    ``widen``, clamped to ``[min_bead, max_width]``.
    Without ``clamp``, segments narrower than ``min_width`` are cut out; with it, paths are kept
    whole (the caller has checked the part is printable). Without ``clip`` the beads carry the
    unclamped widths (for :func:`balance`; their ends are placed with the clamped ones).
    Each part's boundary is sampled at its mean width, within
    :data:`~fabpore.constants.TOOLPATH_MEDIAL_STEP` × ``w``.
    """
    parts = shapely.get_parts(poly)
    group = np.zeros(len(parts), dtype=np.int64)
    return medial_beads_groups(
        parts, group, 1, ctx, widen=widen, kind=kind, clamp=clamp, clip=clip
    )[0]


def medial_beads_groups(
    parts: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    ctx: PlanContext,
    *,
    widen: float,
    kind: str,
    clamp: bool = False,
    clip: bool = True,
) -> list[list[Bead]]:
    """:func:`medial_beads` of several groups of parts (a task's layers), in one pass.

    Group *g* is the MultiPolygon of the parts with ``group == g``, in their order; its beads
    are those :func:`medial_beads` gives it, bit for bit.

    Parameters
    ----------
    parts : (n,) shapely.Polygon
    group : (n,) int64
        Group of each part, in ``0 … n_groups − 1``; groups may overlap each other.
    n_groups : int
    ctx, widen, kind, clamp, clip :
        As :func:`medial_beads`, the same for every group.

    Returns
    -------
    list (n_groups) of list of Bead
    """
    out: list[list[Bead]] = [[] for _ in range(n_groups)]
    if len(parts) == 0:
        return out
    o = np.argsort(group, kind="stable")
    parts, group = parts[o], np.asarray(group, dtype=np.int64)[o]
    present = np.flatnonzero(np.bincount(group, minlength=n_groups))
    polys = shapely.multipolygons(parts, indices=np.searchsorted(present, group))
    mean_width = 2.0 * shapely.area(parts) / np.maximum(shapely.length(parts), 1e-300)
    lo, hi = TOOLPATH_MEDIAL_STEP
    step = np.clip(mean_width, lo * ctx.w, hi * ctx.w)  # one per part
    axes = medial_axes(polys, step=step, prune=ctx.w, min_width=0.5 * ctx.wmin)
    paths = [p for ax in axes for p in ax]
    if not paths:
        return out
    path_group = np.repeat(np.arange(len(axes)), [len(ax) for ax in axes])
    allxy = np.concatenate([xy for xy, _ in paths])
    lines = shapely.linestrings(
        allxy, indices=np.repeat(np.arange(len(paths)), [len(xy) for xy, _ in paths])
    )
    if ctx.res > 0:
        # Douglas–Peucker alone: an open path needs no topology kept (9 × faster)
        lines = shapely.simplify(lines, ctx.res, preserve_topology=False)
        # a cycle within res of its first node collapses to that node twice, which GEOS's
        # segmentize refuses (and no bead could print)
        live = shapely.length(lines) > 0
        lines, path_group = lines[live], path_group[live]
    lines = shapely.segmentize(lines, ctx.w)  # a width at least every w along the path
    xy, which = shapely.get_coordinates(lines, return_index=True)
    if len(xy) < 2:
        return out
    # Segments: consecutive vertices of one path.
    seg = np.nonzero(which[1:] == which[:-1])[0]  # segment i runs xy[i] → xy[i + 1]
    if len(seg) == 0:
        return out
    seg_group = path_group[which[seg]]  # index into polys
    mids = 0.5 * (xy[seg] + xy[seg + 1])
    boundary = shapely.boundary(polys)
    shapely.prepare(boundary)
    wseg = 2.0 * shapely.distance(shapely.points(mids), boundary[seg_group]) + widen
    ok = np.ones(len(seg), dtype=bool) if clamp else wseg >= ctx.wmin
    seg, wraw, seg_group = seg[ok], wseg[ok], seg_group[ok]
    wseg = np.clip(wraw, ctx.wbead, ctx.wmax)
    if len(seg) == 0:
        return out
    # Runs of consecutive kept segments of one path: each a bead.
    new_run = np.r_[True, seg[1:] != seg[:-1] + 1]
    first = np.nonzero(new_run)[0]  # index into seg of each run's first segment
    last = np.r_[first[1:], len(seg)] - 1
    a, b = seg[first], seg[last] + 1  # vertex range xy[a : b + 1] of each run
    run_group = seg_group[first]
    ends = _extend_ends(xy, a, b, wseg[first], wseg[last], polys[run_group])
    # Length of each run with its ends moved: inner segments as they are, end segments anew.
    seglen = np.hypot(*(xy[seg + 1] - xy[seg]).T)
    run_len = np.add.reduceat(seglen, first)
    one = a + 1 == b  # a single segment: both ends move
    d0 = np.hypot(*(xy[a + 1] - ends[:, 0]).T) - seglen[first]
    d1 = np.hypot(*(ends[:, 1] - xy[b - 1]).T) - seglen[last]
    run_len = np.where(
        one, np.hypot(*(ends[:, 1] - ends[:, 0]).T), run_len + d0 + np.where(one, 0.0, d1)
    )
    wout = wseg if clip else wraw
    for r in np.nonzero(run_len >= ctx.wbead)[0].tolist():
        i, j = int(a[r]), int(b[r])
        pts = xy[i : j + 1].copy()
        pts[0], pts[-1] = ends[r, 0], ends[r, 1]
        bead = Bead(kind, pts, False, wout[first[r] : last[r] + 1].copy())
        out[int(present[run_group[r]])].append(bead)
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
    poly : shapely geometry (prepared), or (r,) of them: each path's own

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
    if isinstance(poly, np.ndarray):  # one geometry per path: one per candidate
        poly = np.repeat(poly, cand.shape[1] * cand.shape[2])
    inside = shapely.intersects_xy(poly, cand[..., 0].ravel(), cand[..., 1].ravel())
    inside = inside.reshape(cand.shape[:3]) & good[..., None]
    hit = inside.any(axis=2)
    k = np.argmax(inside, axis=2)
    r, e = np.nonzero(hit)
    out = end.copy()
    out[r, e] = cand[r, e, k[r, e]]
    return out
