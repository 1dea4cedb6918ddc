"""Rectilinear infill: scan lines clipped to a region and chained into zigzags.

Lines lie on a grid fixed in bed coordinates, so that layers line up; a line is joined to the
next one when that starts close by and the connector stays inside the region
(:func:`_chain_lines`, with a grid search for close ends, :func:`_close_pairs`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from fabpore.paths import Bead, PlanContext

__all__ = ["rectilinear"]


def rectilinear(
    region: Any, spacing: float, angle: float, width: float, kind: str, ctx: PlanContext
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
    ax, ay, bx, by = (np.ascontiguousarray(v) for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
    far = np.full(n, np.inf)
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
    wbuf = np.full(2 * n, width)  # bead widths: views of one array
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
        beads.append(Bead(kind, xy, False, wbuf[: len(xy) - 1]))
        if not free.any():
            break
        # the nearest free segment: the first of the least distances, as over the free ones
        ex, ey = float(path[-1][0]), float(path[-1][1])
        dist = np.minimum(np.hypot(ax - ex, ay - ey), np.hypot(bx - ex, by - ey))
        cur = int(np.argmin(np.where(free, dist, far)))
    return beads
