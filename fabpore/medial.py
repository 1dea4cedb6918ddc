"""Approximate medial axes of narrow polygons, as polylines with local widths.

The boundary is densified; the circumcentres of its Delaunay triangles (GEOS's, no
``scipy.spatial`` import in the planning workers) that lie inside are medial points, joined
where their triangles share an edge; spurs to corners are pruned and the graph is chained
into polylines between junctions (:func:`_prune_and_chain`). Pure geometry: no print
settings.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import shapely

from fabpore.graph import components

__all__ = ["medial_axes", "medial_axis"]


def medial_axis(
    poly: Any, *, step: float | np.ndarray, prune: float, min_width: float = 0.0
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
    step : float or (p,) float
        Boundary sampling distance, mm: one for all, or one for each of the p polygons of
        ``shapely.get_parts(poly)``.
    prune : float
        Spurs shorter than this are pruned, mm.
    min_width : float
        Medial points where the polygon is narrower than this are left out, mm.

    Returns
    -------
    list of ((k, 2) float64, (k,) float64)
        Polyline vertices and the local width at each, k ≥ 2.
    """
    return medial_axes(np.array([poly], dtype=object), step=step, prune=prune, min_width=min_width)[
        0
    ]


def medial_axes(
    polys: np.ndarray, *, step: float | np.ndarray, prune: float, min_width: float = 0.0
) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """:func:`medial_axis` of each of several (Multi)Polygons, in one pass.

    The same polylines as one :func:`medial_axis` call per polygon, bit for bit (each group
    has its own triangulation, containment tests and boundary), for a fixed cost paid once:
    about 3 ms a call on a slow machine, whatever its size, which the layers of a planning
    task would each pay twice (thin walls, gaps).

    Parameters
    ----------
    polys : (g,) shapely.Polygon or MultiPolygon
        The groups; they may overlap each other (layers of one part).
    step : float or (p,) float
        One for all, or one for each of the p polygons of ``shapely.get_parts(polys)``, group
        by group.
    prune, min_width : float
        As :func:`medial_axis`.

    Returns
    -------
    list (g) of list of ((k, 2) float64, (k,) float64)
        Each group's polylines, in the order :func:`medial_axis` gives them.
    """
    g = len(polys)
    out: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(g)]
    parts, part_group = shapely.get_parts(polys, return_index=True)
    steps = np.broadcast_to(np.asarray(step, dtype=np.float64), (len(parts),))
    solid = ~shapely.is_empty(parts)  # an empty polygon is a part without rings
    if not solid.all():
        parts, part_group, steps = parts[solid], part_group[solid], steps[solid]
    dense = shapely.segmentize(parts, steps)
    n_rings = shapely.get_num_interior_rings(dense) + 1
    rings = shapely.get_rings(dense)
    n_coords = shapely.get_num_coordinates(rings)
    pts = shapely.get_coordinates(rings)
    pt_group = np.repeat(np.repeat(part_group, n_rings), n_coords)
    # the sampling distance at each sample
    pt_step = np.repeat(np.repeat(steps, n_rings), n_coords)
    live = np.bincount(pt_group, minlength=g) >= 4  # fewer points: no axis
    if not live.any():
        return out
    # each group's samples as one geometry, as medial_axis triangulates them
    groups = np.flatnonzero(np.bincount(part_group, minlength=g) > 0)
    local = np.searchsorted(groups, part_group)
    geoms = np.full(g, None, dtype=object)
    geoms[groups] = shapely.multipolygons(dense, indices=local)
    geoms[~live] = None
    P, tri_group = _delaunay_groups(geoms)  # (t, 3, 2), (t,)
    if len(P) == 0:
        return out
    verts = _Vertices(pts, pt_group)
    # Corner by corner, coordinate by coordinate: numpy's reductions over rows of two or three
    # and its row indexing of (t, 3, 2) arrays cost several times the same arithmetic on columns.
    x0, y0, x1, y1, x2, y2 = (P[:, k, j] for k in range(3) for j in range(2))
    ax, ay, bx, by = x1 - x0, y1 - y0, x2 - x0, y2 - y0
    cr = ax * by - ay * bx
    d = 2.0 * cr
    ok = np.abs(d) > 1e-300
    d = np.where(ok, d, 1.0)
    a2 = ax * ax + ay * ay
    b2 = bx * bx + by * by
    ux = (by * a2 - ay * b2) / d
    uy = (ax * b2 - bx * a2) / d
    cc = np.stack([x0 + ux, y0 + uy], axis=1)
    rad = np.hypot(ux, uy)
    shapely.prepare(polys)
    owner = polys[tri_group]
    inside = ok & shapely.contains_xy(owner, cc[:, 0], cc[:, 1])
    width = 2.0 * rad
    # Triangles across a strip thinner than the sampling step are obtuse, with circumcentres
    # outside the polygon: their node is the mid-point of the longest edge, the width the
    # smallest altitude.
    c = np.nonzero(ok & ~inside)[0]  # candidates
    cx0, cy0, cx1, cy1, cx2, cy2 = x0[c], y0[c], x1[c], y1[c], x2[c], y2[c]
    el0 = np.hypot(cx1 - cx0, cy1 - cy0)  # edge k runs from corner k to corner k + 1
    el1 = np.hypot(cx2 - cx1, cy2 - cy1)
    el2 = np.hypot(cx0 - cx2, cy0 - cy2)
    kmax = np.where(el0 >= el1, np.where(el0 >= el2, 0, 2), np.where(el1 >= el2, 1, 2))  # argmax
    lmax = np.maximum(np.maximum(el0, el1), el2)
    alt = np.abs(cr[c]) / np.maximum(lmax, 1e-300)
    obtuse = 2.0 * lmax**2 > el0**2 + el1**2 + el2**2
    ids = verts.ids(np.take(P, c[obtuse], axis=0), tri_group[c[obtuse]])
    thin = alt[obtuse] < 0.5 * pt_step[ids].max(axis=1)  # than the coarsest sampling there
    obtuse[obtuse] = thin
    srt = np.sort(ids[thin], axis=1)
    obtuse[obtuse] = srt[:, 2] - srt[:, 0] > 2  # not three consecutive samples of a ring
    if obtuse.any():
        o = c[obtuse]
        ko = kmax[obtuse]
        mid = 0.5 * (P[o, ko] + P[o, (ko + 1) % 3])
        cc[o] = mid
        width[o] = alt[obtuse]
        inside[o] = shapely.contains_xy(owner[o], mid[:, 0], mid[:, 1])
    inside &= width > min_width
    keep = np.nonzero(inside)[0]
    # neighbouring medial nodes (triangles of different groups share no vertex)
    e = keep[_neighbours(verts.ids(np.take(P, keep, axis=0), tri_group[keep]), verts.n)]
    if len(e) == 0:
        return out
    paths = [p for p in _prune_and_chain(cc, e, prune, width) if len(p) >= 2]
    if not paths:
        return out
    xy = _smooth(cc, paths)
    # a path's nodes are one group's: the paths of each group come out in their own order
    for x, p in zip(xy, paths, strict=True):
        out[int(tri_group[p[0]])].append((x, width[p]))
    return out


def _smooth(nodes: np.ndarray, paths: list[np.ndarray]) -> list[np.ndarray]:
    """The paths' inner nodes smoothed once by (¼, ½, ¼); ends and junctions stay.

    The two sides of a strip are sampled out of phase, so its medial nodes alternate from one
    side of the centre line to the other (by up to δ²/(8t) for samples δ apart on a strip t
    wide): one pass of this filter cancels an alternation exactly, leaves straight runs as
    they are and moves a curve of radius R by about δ²/(4R). On fig6's walls it turns the
    thin beads 0.22 rad/mm instead of 1.51 and leaves a third fewer segments after
    simplification. A cycle (first node = last) is smoothed all round.

    Parameters
    ----------
    nodes : (n, 2) float64
    paths : list of (k,) int64
        Node indices along each path, k ≥ 2.

    Returns
    -------
    list of (k, 2) float64
        The smoothed vertices of each path.
    """
    lens = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    idx = np.concatenate(paths)
    xy = nodes[idx]
    first = np.cumsum(lens) - lens
    last = first + lens - 1
    prev = np.arange(len(idx)) - 1
    nxt = np.arange(len(idx)) + 1
    prev[first] = nxt[first] = first  # open ends stay where they are
    prev[last] = nxt[last] = last
    cyc = (idx[first] == idx[last]) & (lens > 3)
    prev[first[cyc]] = prev[last[cyc]] = last[cyc] - 1  # a cycle's closing node moves too
    nxt[first[cyc]] = nxt[last[cyc]] = first[cyc] + 1
    out = 0.25 * xy[prev] + 0.5 * xy + 0.25 * xy[nxt]
    return np.split(out, last[:-1] + 1)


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


def _delaunay_groups(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_delaunay` of each geometry of *geoms* (g,), in one call (None: no triangles).

    Returns
    -------
    (t, 3, 2) float64
        The triangles of all the geometries, geometry by geometry.
    (t,) int64
        The geometry of each.
    """
    try:
        q, which = shapely.get_coordinates(shapely.delaunay_triangles(geoms), return_index=True)
    except shapely.errors.GEOSException:  # one of them: each on its own, that one without
        tris = [_delaunay(x) if x is not None else np.empty((0, 3, 2)) for x in geoms]
        n = np.fromiter(map(len, tris), dtype=np.int64, count=len(tris))
        return np.concatenate(tris), np.repeat(np.arange(len(tris)), n)
    return q.reshape(-1, 4, 2)[:, :3], which[::4]


class _Vertices:
    """Points found back by their exact coordinates (the first of equal points), within groups.

    Parameters
    ----------
    pts : (n, 2) float64
    group : (n,) int64, optional
        Group of each point (a point is looked for among its group's); default: one group.
    """

    def __init__(self, pts: np.ndarray, group: np.ndarray | None = None) -> None:
        key = pts[:, 0] + 1j * pts[:, 1]  # complex numbers sort by (x, y): exact keys
        self.n = len(pts)
        if group is None:
            self._keys = None
            self._order = np.argsort(key, kind="stable")
            self._sorted = key[self._order]
        else:  # (group, rank of the exact coordinates): one exact integer key
            self._keys, rank = np.unique(key, return_inverse=True)
            k = np.asarray(group, dtype=np.int64) * len(self._keys) + rank.reshape(-1)
            self._order = np.argsort(k, kind="stable")
            self._sorted = k[self._order]

    def ids(self, xy: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
        """(..., 2) coordinates of some of the points (of *group* (...) each) → (...) indices."""
        key = (xy[..., 0] + 1j * xy[..., 1]).ravel()
        if self._keys is not None:
            rank = np.searchsorted(self._keys, key)
            gk = np.broadcast_to(np.asarray(group, dtype=np.int64)[..., None], xy.shape[:-1])
            key = gk.ravel() * len(self._keys) + rank
        found = np.searchsorted(self._sorted, key)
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


def _branches(
    alive: np.ndarray, A: np.ndarray, B: np.ndarray, deg: np.ndarray
) -> tuple[np.ndarray, int]:
    """The branches of a segment graph: alive segments joined through nodes of degree 2.

    Parameters
    ----------
    alive : (S,) bool
    A, B : (S,) int64
        The segments' end nodes.
    deg : (n,) int64
        Alive segment ends at each node (a loop counts twice).

    Returns
    -------
    (S,) int64
        Branch of each segment, numbered by their smallest segments (a dead segment is a
        branch of its own).
    int
        The number of labels.
    """
    S = len(A)
    live = np.flatnonzero(alive)
    v = np.concatenate([A[live], B[live]])
    sg = np.concatenate([live, live])
    two = deg[v] == 2
    v, sg = v[two], sg[two]
    o = np.argsort(v, kind="stable")  # the two alive ends at each such node, side by side
    sg = sg[o]
    count, lab = components(S, sg[0::2], sg[1::2])
    return lab, count


def _prune_and_chain(
    nodes: np.ndarray, edges: np.ndarray, prune: float, width: np.ndarray
) -> list[np.ndarray]:
    """Chain medial edges into polylines between junctions, leaf spurs removed.

    A leaf branch is a spur (to a corner) when it is shorter than ``prune`` or than the local
    width at its junction (a corner of ≥ 60° throws a spur shorter than that); three passes,
    each removing every spur of the graph left by the previous one.

    The graph is first cut into *segments* — maximal paths whose inner nodes have degree 2 —
    with numpy (pointer jumping along directed edges); the pruning passes run on the segments
    with numpy too (branches are connected components, :func:`_branches`); then the branches
    left are chained segment by segment; polylines come out as a walk from each junction or
    leaf in index order would give them (cycles last, from their smallest node).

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
    An, Bn = tail[sd], head[td]  # segment ends
    S = len(An)
    alive_a = np.ones(S, dtype=bool)
    deg_a = np.bincount(An, minlength=n) + np.bincount(Bn, minlength=n)  # segment ends a node
    for _ in range(3):
        # a spur: a branch (segments joined through nodes of degree 2) from a leaf to a junction
        lab, ncomp = _branches(alive_a, An, Bn, deg_a)
        live = np.flatnonzero(alive_a)
        ev = np.concatenate([An[live], Bn[live]])
        ec = np.concatenate([lab[live], lab[live]])
        through = deg_a[ev] != 2  # branch ends only
        ev, ec = ev[through], ec[through]
        leaf = deg_a[ev] == 1
        junc = deg_a[ev] >= 3
        spur = (
            (np.bincount(ec, minlength=ncomp) == 2)
            & (np.bincount(ec[leaf], minlength=ncomp) == 1)
            & (np.bincount(ec[junc], minlength=ncomp) == 1)
        )
        jw = np.zeros(ncomp)
        jw[ec[junc]] = width[ev[junc]]
        total = np.bincount(lab[live], weights=seg_len[live], minlength=ncomp)
        short = spur & (total < np.maximum(prune, jw))
        dead = np.zeros(S, dtype=bool)
        dead[live] = short[lab[live]]
        if not dead.any():
            break
        alive_a &= ~dead
        deg_a -= np.bincount(An[dead], minlength=n) + np.bincount(Bn[dead], minlength=n)
    lab, _ = _branches(alive_a, An, Bn, deg_a)
    live = np.flatnonzero(alive_a)
    cut = np.flatnonzero(np.r_[True, np.diff(np.sort(lab[live])) != 0, True])
    members_by_label = live[np.argsort(lab[live], kind="stable")]
    comps = [members_by_label[a:b].tolist() for a, b in itertools.pairwise(cut.tolist())]
    if len(live) == 0:
        comps = []
    A, B = An.tolist(), Bn.tolist()
    ka = sd.tolist()  # the dart leaving A (its walk order at A), and leaving B
    kb = twin[td].tolist()
    alive = alive_a.tolist()
    cdeg = deg_a.tolist()
    at: dict[int, list[int]] = {}  # segment ends at each node (a loop twice)
    for s_ in range(S):
        at.setdefault(A[s_], []).append(s_)
        at.setdefault(B[s_], []).append(s_)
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
