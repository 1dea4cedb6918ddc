"""Print order inside a layer: islands and beads by nearest neighbour, loops at their seams.

Seams: ``"aligned"`` — the vertex nearest the seam point (default: the rear, +y);
``"nearest"`` — nearest the nozzle; ``"random"`` — drawn from the layer's generator;
``"rear"`` — the largest y.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from fabpore.paths import Bead, LayerPlan, PlanContext

__all__ = ["island_order", "order_group", "plan_end"]


def island_order(polys: list[Any], pos: np.ndarray | None) -> list[int]:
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


def _seam_index(xy: np.ndarray, pos: np.ndarray | None, ctx: PlanContext) -> int:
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


def _from_seam(b: Bead, k: int) -> Bead:
    """Loop *b* started at its vertex *k* (itself when k = 0)."""
    if not k:
        return b
    xy = np.concatenate((b.xy[k:], b.xy[:k]))
    return Bead(b.kind, xy, True, np.concatenate((b.width[k:], b.width[:k])))


def _toward(b: Bead, pos: Any, ends: tuple[Any, Any] | None = None) -> Bead:
    """Path *b* reversed when its last vertex is nearer *pos* than its first (else itself).

    *ends*: its first and last vertex, if at hand as Python floats (faster than the arrays'
    rows; the same distances).
    """
    if pos is None:
        return b
    first, last = (b.xy[0], b.xy[-1]) if ends is None else ends
    if math.dist(last, pos) < math.dist(first, pos):
        return Bead(b.kind, b.xy[::-1].copy(), False, b.width[::-1].copy())
    return b


#: Largest (positions × vertices) table :func:`order_group` builds to order a group at once.
ORDER_TABLE_MAX = 1 << 20


def order_group(
    group: list[Bead], pos: np.ndarray | None, ctx: PlanContext
) -> tuple[list[Bead], np.ndarray | None]:
    """Nearest-neighbour order inside a group; loops rotated to their seams, paths flipped.

    A loop's distance is that of its nearest vertex, a path's that of its nearer end. With
    seams that do not depend on the nozzle (``"aligned"``, ``"rear"``) the nozzle can only be
    where it starts, at a loop's seam or at a path's end: the distances from all of those to
    every bead are one table (:func:`_order_by_table`), and the chaining is a walk over it:
    the same order (but for exact ties) without a numpy pass per bead.
    """
    n = len(group)
    if n == 1:  # most groups at 50k (a lone loop or thin bead): what the stepwise walk does
        return _order_one(group[0], pos, ctx)
    if pos is not None and ctx.seam in ("aligned", "rear"):
        fast = _order_by_table(group, pos, ctx)
        if fast is not None:
            return fast
    return _order_stepwise(group, pos, ctx)


def _order_one(b: Bead, pos: np.ndarray | None, ctx: PlanContext) -> tuple[list[Bead], np.ndarray]:
    """:func:`_order_stepwise` of a group of one bead, without its tables."""
    if b.closed:
        if ctx.seam in ("aligned", "rear"):
            sp = ctx.seam_point if ctx.seam == "aligned" else None
            k = int(_seams(b.xy, np.zeros(1, dtype=np.int64), [len(b.xy)], sp)[0])
        else:
            k = _seam_index(b.xy, pos, ctx)
        placed = _from_seam(b, k)
        return [placed], placed.xy[0]
    placed = _toward(b, pos)
    return [placed], placed.xy[-1]


def _order_by_table(
    group: list[Bead], pos: np.ndarray, ctx: PlanContext
) -> tuple[list[Bead], np.ndarray] | None:
    """:func:`order_group` for nozzle-independent seams, from a table of distances.

    Positions: 0 the start *pos*; then each loop's seam vertex; then each path's first and
    last vertex. ``table[p, j]`` is the squared distance from position p to bead j (the
    order differs from the stepwise walk's only where two distances tie to rounding). None
    when the table would exceed :data:`ORDER_TABLE_MAX` entries.
    """
    n = len(group)
    closed = [b.closed for b in group]
    loops = [i for i in range(n) if closed[i]]
    paths = [i for i in range(n) if not closed[i]]
    lens = [len(group[i].xy) for i in loops]
    npos = 1 + len(loops) + 2 * len(paths)
    if npos * (sum(lens) + 2 * len(paths)) > ORDER_TABLE_MAX:
        return None
    where = [np.asarray(pos, dtype=np.float64).reshape(1, 2)]
    if loops:
        verts = np.concatenate([group[i].xy for i in loops])
        starts = np.cumsum([0, *lens])[:-1]
        sp = ctx.seam_point if ctx.seam == "aligned" else None
        k = _seams(verts, starts, lens, sp)
        where.append(np.take(verts, starts + k, axis=0))
    if paths:
        pxy = [group[i].xy for i in paths]
        pc = np.fromiter(map(len, pxy), dtype=np.int64, count=len(pxy))
        pall = np.concatenate(pxy)
        plast = np.cumsum(pc) - 1
        # (m, 2, 2): each path's first and last vertex (np.array of their pairs: 3 × slower)
        ends = np.stack([pall[plast - pc + 1], pall[plast]], axis=1)
        where.append(ends.reshape(-1, 2))
    P = np.concatenate(where)  # (npos, 2)
    table = np.empty((npos, n))  # squared distances: the same minima, half the time of hypot
    if loops:
        dx = verts[None, :, 0] - P[:, None, 0]
        dy = verts[None, :, 1] - P[:, None, 1]
        table[:, loops] = np.minimum.reduceat(dx * dx + dy * dy, starts, axis=1)
    if paths:  # the nearer end, the two ends' columns apart (no reduction over pairs)
        px, py = P[:, None, 0], P[:, None, 1]
        dx, dy = ends[None, :, 0, 0] - px, ends[None, :, 0, 1] - py
        ex, ey = ends[None, :, 1, 0] - px, ends[None, :, 1, 1] - py
        table[:, paths] = np.minimum(dx * dx + dy * dy, ex * ex + ey * ey)
    rows = table.tolist()
    slot = {j: 1 + t for t, j in enumerate(loops)}  # position of each loop's seam
    first_end = {j: 1 + len(loops) + 2 * t for t, j in enumerate(paths)}
    started: dict[int, Bead] = {}
    if loops:  # every loop started at its seam, in one gather (as _from_seam would)
        cnt = np.array(lens)
        at = np.repeat(starts, cnt)
        local = np.arange(len(verts)) - at
        rot = at + (local + np.repeat(k, cnt)) % np.repeat(cnt, cnt)
        rv = np.take(verts, rot, axis=0)  # take: ≈ 4 × a row index at ~1000 rows
        rw = np.concatenate([group[i].width for i in loops])[rot]
        # views of the rotated arrays (slices: np.split costs ≈ 3 µs a piece)
        for j, a, e, kj in zip(
            loops, starts.tolist(), (starts + cnt).tolist(), k.tolist(), strict=True
        ):
            b = group[j]
            started[j] = Bead(b.kind, rv[a:e], True, rw[a:e]) if kj else b
    # The positions as Python floats: the nozzle is always at one of them (a loop's seam,
    # where the loop started there ends; a path's end, its first vertex when reversed), and a
    # path's two ends are what _toward compares.
    where_l = P.tolist()
    end_xy = {j: (where_l[f], where_l[f + 1]) for j, f in first_end.items()}
    left = list(range(n))
    cur = 0
    out: list[Bead] = []
    for _ in range(n):
        row = rows[cur]
        j = min(left, key=row.__getitem__)  # the first of equal distances, as argmin
        left.remove(j)
        b = group[j]
        if b.closed:
            placed = started[j]
            cur = slot[j]
        else:
            placed = _toward(b, where_l[cur], end_xy[j])
            # reversed, it leaves at its (original) first vertex
            cur = first_end[j] + (placed is b)
        out.append(placed)
    return out, P[cur]


def _order_stepwise(
    group: list[Bead], pos: np.ndarray | None, ctx: PlanContext
) -> tuple[list[Bead], np.ndarray | None]:
    """:func:`order_group` one bead at a time (any seam; the first bead when *pos* is None)."""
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
            b = _from_seam(b, seams[j] if j in seams else _seam_index(b.xy, pos, ctx))
            pos = b.xy[0]
        else:
            b = _toward(b, pos)
            pos = b.xy[-1]
        out.append(b)
    return out, pos


def plan_end(plan: LayerPlan) -> tuple[float, float] | None:
    if not plan.islands:
        return None
    p = plan.islands[-1][-1].end
    return float(p[0]), float(p[1])
