"""Combing: travels routed inside the part instead of across its holes.

A straight travel between two beads of one island often crosses a pore. The G-code writer
retracts (and hops) for such a travel, which costs time and, repeated thousands of times a
part, leaves strings across the pores. Cura combs every travel by default and PrusaSlicer does
on request ("avoid crossing perimeters"): the nozzle goes round the hole, over material, and
needs no retraction.

:func:`comb_travels` routes a travel inside the *comb region*, the section shrunk by a margin
(:data:`~fabpore.constants.TOOLPATH_COMB_MARGIN` × the line width; a bead's end just outside
it, in a thin wall, joins it by the shortest line):

1. **Walk**: along the straight segment, and round each ring of the comb region's polygon
   that the segment crosses, from the first point where it meets that ring to the last, the
   shorter way along the ring. The rings of one polygon are disjoint closed curves, so a walk
   along one never crosses another, and a ring met again after a walk round another is
   already behind.
2. **Pull taut**: from each vertex kept, straight on to the farthest later vertex that the
   section covers the segment to. The walk's vertices lie on the comb region's rings, a
   margin inside the section, so GEOS's prepared ``covers`` stays on its fast path.
3. **Simplify** by Douglas–Peucker within half the margin (the route stays inside the section)
   and **check**: a route the section does not cover is refused, and the travel stays
   straight (and retracts). So is a travel whose ends lie in different parts of the comb
   region (a neck narrower than twice the margin between them).

Pure geometry: numpy and shapely, no print settings.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

__all__ = ["CombRegion", "comb_travels"]


class CombRegion:
    """The polygons a layer's travels are routed in, with their rings' edges in one tree.

    Parameters
    ----------
    parts : (c,) shapely.Polygon
        The comb region's polygons (valid, disjoint): routes walk along their rings.
    clear : shapely geometry
        A region around them, clear of their rings (the section): a route's shortcuts must
        stay in it. Its boundary keeps away from the route's vertices, which GEOS's prepared
        ``covers`` needs to stay fast (a segment touching the boundary takes the full
        relate, ≈ 100 × slower on a 50k section).

    Attributes
    ----------
    parts : (c,) shapely.Polygon
    clear : shapely geometry
        Prepared.
    a, b : (E, 2) float64
        Edge *e* runs from ``a[e]`` to ``b[e]``, ...
    ring, at : (E,) int64, (E,) float64
        ... on ring ``ring[e]`` (of all the parts' rings, each polygon's exterior first),
        starting ``at[e]`` mm along it.
    ring_part : (R,) int64
        The part of each ring.
    """

    def __init__(self, parts: np.ndarray, clear: Any) -> None:
        self.parts = np.asarray(parts, dtype=object)
        self.clear = clear
        shapely.prepare(clear)
        self.tree = shapely.STRtree(self.parts)
        rings, self.ring_part = shapely.get_rings(self.parts, return_index=True)
        xy, which = shapely.get_coordinates(rings, return_index=True)
        same = which[1:] == which[:-1]  # consecutive vertices of one (closed) ring
        a, b = xy[:-1][same], xy[1:][same]
        d = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
        self.a, self.b, self.ring = a, b, which[:-1][same]
        cum = np.cumsum(d)
        first = np.flatnonzero(np.r_[True, self.ring[1:] != self.ring[:-1]]) if len(d) else []
        base = np.repeat(cum[first] - d[first], np.diff(np.r_[first, len(d)]).astype(np.int64))
        self.at = cum - d - base  # distance along the ring at each edge's start
        # each ring's edges (a slice) and length
        rings = np.arange(len(self.ring_part))
        self._lo = np.searchsorted(self.ring, rings).tolist()
        self._hi = np.searchsorted(self.ring, rings, side="right").tolist()
        self._len = [
            float(self.at[h - 1] + d[h - 1]) if h > lo else 0.0
            for lo, h in zip(self._lo, self._hi, strict=True)
        ]
        self._edge_tree = (
            shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1))) if len(a) else None
        )

    def walk(self, r: int, s0: float, s1: float) -> np.ndarray:
        """The vertices of ring *r* strictly between positions *s0* and *s1* (mm along it),
        the shorter way round, in walking order: (k, 2), k ≥ 0."""
        lo, hi = self._lo[r], self._hi[r]
        at = self.at[lo:hi]
        length = self._len[r]
        xy = self.a[lo:hi]  # each vertex once: the edges' starts
        fwd = (s1 - s0) % length
        if fwd <= length - fwd:  # forwards, past the ring's start if need be
            if s0 <= s1:
                sel = np.flatnonzero((at > s0) & (at < s1))
            else:
                sel = np.r_[np.flatnonzero(at > s0), np.flatnonzero(at < s1)]
        elif s1 <= s0:  # backwards
            sel = np.flatnonzero((at > s1) & (at < s0))[::-1]
        else:
            sel = np.r_[np.flatnonzero(at < s0)[::-1], np.flatnonzero(at > s1)[::-1]]
        return xy[sel]

    def crossings(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """Where segments p → q meet the rings' edges.

        Parameters
        ----------
        p, q : (m, 2) float64

        Returns
        -------
        travel, ring : (h,) int64
            The segment and the ring of each meeting, sorted by segment then t.
        t : (h,) float64
            Where along the segment (0 at p, 1 at q).
        s : (h,) float64
            Where along the ring, mm.
        """
        if self._edge_tree is None or len(p) == 0:
            z = np.zeros(0, dtype=np.int64)
            return z, z, z.astype(np.float64), z.astype(np.float64)
        i, e = self._edge_tree.query(shapely.linestrings(np.stack([p, q], axis=1)))
        a, ed = self.a[e], self.b[e] - self.a[e]
        pq = q[i] - p[i]
        ap = p[i] - a
        den = ed[:, 0] * pq[:, 1] - ed[:, 1] * pq[:, 0]  # cross(edge, pq)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ap[:, 0] * ed[:, 1] - ap[:, 1] * ed[:, 0]) / den
            u = (ap[:, 0] * pq[:, 1] - ap[:, 1] * pq[:, 0]) / den
        hit = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        i, e, t, u = i[hit], e[hit], t[hit], u[hit]
        o = np.lexsort((t, i))
        i, e, t, u = i[o], e[o], t[o], u[o]
        s = self.at[e] + u * np.hypot(*(self.b[e] - self.a[e]).T)
        return i, self.ring[e], t, s

    def locate(self, xy: np.ndarray, reach: float) -> tuple[np.ndarray, ...]:
        """The part each point is in or within *reach* of, and the point moved onto it.

        Parameters
        ----------
        xy : (m, 2) float64
        reach : float
            mm.

        Returns
        -------
        part : (m,) int64
            Part index, −1 where no part is within *reach*.
        moved : (m, 2) float64
            The point itself inside its part, else the nearest point of the part's boundary.
        ring : (m,) int64
            The ring a moved point lies on (−1 for the others).
        s : (m,) float64
            Where along it, mm.
        """
        pts = shapely.points(xy)
        idx, dist = self.tree.query_nearest(
            pts, max_distance=reach, return_distance=True, all_matches=False
        )
        part = np.full(len(xy), -1, dtype=np.int64)
        part[idx[0]] = idx[1]
        moved = np.array(xy, dtype=np.float64, copy=True)
        ring = np.full(len(xy), -1, dtype=np.int64)
        s = np.zeros(len(xy))
        out = idx[0][dist > 0]
        if len(out) and self._edge_tree is not None:
            near = shapely.shortest_line(self.parts[part[out]], pts[out])
            on = shapely.get_coordinates(near).reshape(-1, 2, 2)[:, 0]
            moved[out] = on
            # the edge it lies on (its own part's: parts are disjoint)
            _, e = self._edge_tree.query_nearest(shapely.points(on), all_matches=False)
            ring[out] = self.ring[e]
            s[out] = self.at[e] + np.hypot(*(on - self.a[e]).T)
        return part, moved, ring, s


def _route(
    region: CombRegion,
    p: np.ndarray,
    q: np.ndarray,
    ring: np.ndarray,
    t: np.ndarray,
    s: np.ndarray,
    mine: np.ndarray,
) -> np.ndarray:
    """The route p → q: (n, 2), p first, q last, from the segment's meetings with the rings
    (*ring*, *t*, *s*, sorted by t) of which *mine* are those of p's part."""
    ring, t, s = ring[mine], t[mine], s[mine]
    if len(ring) == 0:
        return np.stack([p, q])
    pq = q - p
    out = [p]
    done = -1.0  # how far along pq the route has come
    rings, ts, ss = ring.tolist(), t.tolist(), s.tolist()
    last = {r: j for j, r in enumerate(rings)}  # each ring's last meeting
    seen = set()
    for j, r in enumerate(rings):  # the rings in the order the segment meets them
        if r in seen:
            continue
        seen.add(r)
        if ts[j] < done:  # met while walking round another ring: behind already
            continue
        k = last[r]
        out.append(p + ts[j] * pq)
        out.append(region.walk(r, ss[j], ss[k]))
        out.append(p + ts[k] * pq)
        done = ts[k]
    out.append(q)
    return np.vstack(out)


def _pull(clear: Any, routes: list[np.ndarray], *, every: bool = True) -> list[np.ndarray]:
    """*routes* ((n, 2) each, inside *clear*, prepared) pulled taut: from each vertex kept,
    straight on to the farthest later vertex that *clear* covers the segment to (a
    subsequence of the vertices, the first and the last kept).

    All the routes advance together, a vertex a round: one ``covers`` call a round for every
    route's candidates (a call per route and vertex cost ≈ 0.2 ms a route at 50k). With
    *every* False the candidates are the vertices 2, 3, 5, 9 … (2^k + 1) on and the last
    only: a cheaper first pass, after which one with every vertex has few left to try.
    """
    n = np.fromiter(map(len, routes), dtype=np.int64, count=len(routes))
    start = np.cumsum(n) - n
    xy = np.concatenate(routes)
    cur = start.copy()  # each route's vertex reached (global index)
    last = start + n - 1
    kept = [start, last]  # the vertices kept (global indices; each route's in order)
    live = np.flatnonzero(cur < last - 1)  # a route with a vertex to skip
    while len(live):
        at = cur[live]
        room = last[live] - at
        if every:  # candidates: at + 2 … last
            c = room - 1
            first = np.cumsum(c) - c
            cand = np.arange(int(c.sum())) + np.repeat(at + 2 - first, c)
        else:  # at + 2, at + 3, at + 5, at + 9 … (2^k + 1 on), and the last
            c = np.floor(np.log2(np.maximum(room - 1, 1))).astype(np.int64) + 2
            first = np.cumsum(c) - c
            k = np.arange(int(c.sum())) - np.repeat(first, c)
            cand = np.minimum(np.repeat(at, c) + 1 + (1 << k), np.repeat(last[live], c))
        segs = shapely.linestrings(np.stack([xy[np.repeat(at, c)], xy[cand]], axis=1))
        far = np.maximum.reduceat(np.where(shapely.covers(clear, segs), cand, -1), first)
        at = np.where(far >= 0, far, at + 1)
        cur[live] = at
        kept.append(at)
        live = live[at < last[live] - 1]
    idx = np.unique(np.concatenate(kept))  # sorted: route by route, each in order
    return np.split(xy[idx], np.searchsorted(idx, start[1:]))


def comb_travels(
    section: Any,
    region: CombRegion,
    froms: np.ndarray,
    tos: np.ndarray,
    *,
    reach: float,
    tol: float,
) -> list[np.ndarray | None]:
    """Routes of travels inside the part, or None where there is none.

    Parameters
    ----------
    section : shapely geometry
        The layer's section (prepared or not): every route returned lies in it.
    region : CombRegion
        The section shrunk by a margin, and the section.
    froms, tos : (m, 2) float64
        The travels' starts and ends.
    reach : float
        How far outside the comb region an end may be (it joins it by the shortest line), mm.
    tol : float
        The routes are simplified within this (Douglas–Peucker; less than the comb region's
        margin, so that they stay inside the section), mm.

    Returns
    -------
    list (m) of (k, 2) float64 or None
        Each route's vertices between its start and its end (k ≥ 0), or None: the ends are in
        different parts of the comb region (or too far from it), or the section does not
        cover the route.
    """
    m = len(froms)
    out: list[np.ndarray | None] = [None] * m
    if m == 0 or len(region.parts) == 0:
        return out
    part, moved, on_ring, on_s = region.locate(np.concatenate([froms, tos]), reach)
    pf, pt = part[:m], part[m:]
    ok = np.flatnonzero((pf >= 0) & (pf == pt))
    if len(ok) == 0:
        return out
    p, q = moved[ok], moved[m + ok]
    hit, ring, t, s = region.crossings(p, q)
    # an end moved onto a ring meets it there (at t = 0 or 1), whatever rounding found
    ends = [(hit, ring, t, s)]
    for k, at_t in ((ok, 0.0), (m + ok, 1.0)):
        j = np.flatnonzero(on_ring[k] >= 0)
        ends.append((j, on_ring[k][j], np.full(len(j), at_t), on_s[k][j]))
    hit, ring, t, s = (np.concatenate(x) for x in zip(*ends, strict=True))
    o = np.lexsort((t, hit))
    hit, ring, t, s = hit[o], ring[o], t[o], s[o]
    bounds = np.searchsorted(hit, np.arange(len(ok) + 1))
    same = region.ring_part[ring] == pf[ok][hit]  # the rings of the travel's own part
    routes = []
    for j in range(len(ok)):
        lo, hi = bounds[j], bounds[j + 1]
        r = _route(region, p[j], q[j], ring[lo:hi], t[lo:hi], s[lo:hi], same[lo:hi])
        routes.append(r)
    # the walks follow every vertex of the rings: pulled taut
    routes = [
        np.vstack([froms[i], r, tos[i]])
        for i, r in zip(
            ok.tolist(),
            _pull(region.clear, _pull(region.clear, routes, every=False)),
            strict=True,
        )
    ]
    n = np.fromiter(map(len, routes), dtype=np.int64, count=len(routes))
    lines = shapely.linestrings(np.concatenate(routes), indices=np.repeat(np.arange(len(n)), n))
    simple = shapely.simplify(lines, tol, preserve_topology=False)
    good = shapely.covers(section, simple)
    lines = np.where(good, simple, lines)
    if not good.all():  # those the simplification took out, as they were
        good[~good] = shapely.covers(section, lines[~good])
    xy, which = shapely.get_coordinates(lines, return_index=True)
    cnt = np.bincount(which, minlength=len(n))
    ends = np.cumsum(cnt)
    for j, i in enumerate(ok.tolist()):
        if good[j]:
            out[i] = xy[ends[j] - cnt[j] + 1 : ends[j] - 1]
    return out
