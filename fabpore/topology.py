"""Exact topology of a tetrahedral complex: Betti numbers, and how boundary faces pair up.

For a complex K of tetrahedra in R³ (its closure: the tetrahedra with all their faces, edges
and vertices):

* **b0** (components): vertices joined by the tetrahedra's edges, union-find.
* **b2** (enclosed cavities): by Alexander duality, the number of bounded components of
  R³ \\ K. Thicken K by a tiny ε: the boundary components of K_ε, the *pieces*, and the
  components of K and of the complement form a tree (R³ is simply connected), so
  b2 = pieces − b0. A piece is a set of boundary faces joined where they bound the same
  void: around an edge, consecutive faces (in angle) with void between them; around a vertex
  where the solid pinches (the tetrahedra at the vertex fall into several groups that share
  no edge there), all the void-side fans of the vertex.
* **b1** (tunnels) = b0 + b2 − χ, with the Euler characteristic χ = V − E + F − T of K.

No linear algebra over the complex is needed: everything is sorting and union-find, a few
seconds for millions of tetrahedra. The pairing of faces around edges is shared with
:mod:`fabpore.mesh`, which pairs them on the solid side instead to split non-manifold edges.

The vertex rule assumes each solid group at a pinched vertex meets the small sphere around
the vertex in a disc-like patch (one boundary circle), which is what alpha complexes of
layered clouds produce; a group shaped like a band around the vertex would need the sphere's
geometry to tell which of its circles face the same void.
"""

from __future__ import annotations

import sys
from typing import Literal

import numpy as np

from fabpore.solid import TET_EDGES, Solid, boundary_faces, simplex_keys, sub_simplex_keys

__all__ = ["betti", "betti_of", "face_partners", "umbrellas"]

Side = Literal["solid", "void"]


#: Graphs with at most this many edges go to :func:`fabpore.graph.components` unless
#: ``scipy.sparse.csgraph`` is imported already: the same labels, without that import
#: (0.27–0.36 s, a sixth of ``fabpore model`` at 50k), for 2–4 × scipy's time on the graph
#: (36 against 10 ms on 70,000 random edges, 197 against 101 ms on 300,000; the 184,000
#: edges of a 50k mesh's fans take fewer rounds). Beyond, scipy's import pays for itself.
NUMPY_GRAPH_MAX_EDGES = 300_000


def _numpy_graph(edges: int) -> bool:
    """Whether a graph of *edges* edges goes to :mod:`fabpore.graph` (see
    :data:`NUMPY_GRAPH_MAX_EDGES`)."""
    return edges <= NUMPY_GRAPH_MAX_EDGES and "scipy.sparse.csgraph" not in sys.modules


def _components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of a graph on n nodes with edges (a[i], b[i]), numbered by
    their smallest node (scipy's ``connected_components`` or :mod:`fabpore.graph`: the
    same labels)."""
    if n == 0:
        return 0, np.zeros(0, dtype=np.int64)
    if _numpy_graph(len(a)):
        from fabpore.graph import components

        return components(n, a, b)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    k, lab = connected_components(g, directed=False)
    return int(k), lab.astype(np.int64)


def face_partners(points: np.ndarray, faces: np.ndarray, *, side: Side) -> np.ndarray:
    """Pair the boundary half-edges of a closed, outward-oriented triangle set.

    Half-edge ``3 f + i`` runs from ``faces[f, i]`` to ``faces[f, (i + 1) % 3]``. Where an
    edge has two faces they are partners. Where it has 2k > 2 (non-manifold), the faces are
    sorted by angle around the edge and each is paired with its angular neighbour across a
    *solid* wedge (``side="solid"``: the solid pieces are kept apart) or across a *void* wedge
    (``side="void"``: the voids are kept apart).

    Parameters
    ----------
    points : (N, 3) float64
    faces : (F, 3) int64
        Outward-oriented boundary triangles; every edge used an even number of times.
    side
        Which wedges glue the faces at non-manifold edges.

    Returns
    -------
    (3 F,) int64
        The partner half-edge of each half-edge (-1 where an edge is used an odd number of
        times, which a closed complex boundary never does).
    """
    nf = len(faces)
    partner = np.full(3 * nf, -1, dtype=np.int64)
    if nf == 0:
        return partner
    src = faces.ravel()
    dst = faces[:, [1, 2, 0]].ravel()
    key = simplex_keys(np.column_stack([src, dst]), len(points))
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    size = np.diff(np.r_[start, len(ks)])
    two = start[size == 2]
    partner[order[two]] = order[two + 1]
    partner[order[two + 1]] = order[two]
    for s, k in zip(start[size > 2], size[size > 2], strict=True):
        hes = order[s : s + k]
        if k % 2:
            continue
        partner[hes] = _pair_fan(points, faces, hes, side)
    return partner


def _pair_fan(points: np.ndarray, faces: np.ndarray, hes: np.ndarray, side: Side) -> np.ndarray:
    """Partners for the 2k half-edges *hes* around one non-manifold edge."""
    f, i = hes // 3, hes % 3
    u = np.minimum(faces[f, i], faces[f, (i + 1) % 3])[0]
    v = np.maximum(faces[f, i], faces[f, (i + 1) % 3])[0]
    a, b = points[u], points[v]
    d = (b - a) / np.linalg.norm(b - a)
    e1 = np.cross(d, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(d, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    c = points[faces[f, (i + 2) % 3]] - a
    theta = np.arctan2(c @ e2, c @ e1)
    perp = c - np.outer(c @ d, d)
    tangent = np.cross(d, perp)
    p = points[faces[f]]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    solid_after = np.einsum("ij,ij->i", normal, tangent) < 0
    srt = np.argsort(theta, kind="stable")
    k = len(hes)
    out = np.full(k, -1, dtype=np.int64)
    flags = solid_after[srt]
    want = flags if side == "solid" else ~flags
    alternating = bool(np.all(flags[np.arange(k)] != flags[(np.arange(k) + 1) % k]))
    if not alternating:  # coincident sheets (flat complexes): pair neighbours in angle order
        want = np.arange(k) % 2 == (0 if side == "solid" else 1)
    for j in range(k):
        if want[j]:
            x, y = srt[j], srt[(j + 1) % k]
            out[x], out[y] = hes[y], hes[x]
    return out


def umbrellas(faces: np.ndarray, partner: np.ndarray) -> tuple[int, np.ndarray]:
    """Group face corners into fans around their vertex, following half-edge partners.

    Parameters
    ----------
    faces : (F, 3) int64
    partner : (3 F,) int64
        From :func:`face_partners`.

    Returns
    -------
    count : int
        Number of fans.
    label : (3 F,) int64
        Fan of each corner ``3 f + i`` (the corner at vertex ``faces[f, i]``).
    """
    n = 3 * len(faces)
    h = np.flatnonzero(partner >= 0)
    g = partner[h]
    nxt = lambda x: 3 * (x // 3) + (x % 3 + 1) % 3  # noqa: E731
    # half-edge h = (p -> q), partner g = (q -> p): corner at p of h's face is corner h,
    # in g's face the corner at p is the head of g, i.e. next(g); likewise at q.
    a = np.concatenate([h, nxt(h)])
    b = np.concatenate([nxt(g), g])
    return _components(n, a, b)


def _link_groups(tets: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """For each vertex in *verts*, the number of groups of its tetrahedra that share no edge
    through it (1: the solid does not pinch there).

    Parameters
    ----------
    tets : (M, 4) int64
    verts : (K,) int64

    Returns
    -------
    (K,) int64
    """
    if len(verts) == 0:
        return np.zeros(0, dtype=np.int64)
    pos = np.full(int(tets.max()) + 1, -1, dtype=np.int64)
    pos[verts] = np.arange(len(verts))
    t_idx, corner = np.nonzero(pos[tets] >= 0)
    node_v = pos[tets[t_idx, corner]]  # node = (candidate vertex, incident tetrahedron)
    n = len(t_idx)
    others = tets[t_idx][np.arange(4)[None, :] != corner[:, None]].reshape(n, 3)
    # two nodes of the same vertex sharing another vertex w share the edge (v, w)
    node = np.repeat(np.arange(n), 3)
    key_v = np.repeat(node_v, 3)
    w = others.ravel()
    order = np.lexsort((w, key_v))
    kv, ww, nd = key_v[order], w[order], node[order]
    same = (kv[1:] == kv[:-1]) & (ww[1:] == ww[:-1])
    _, lab = _components(n, nd[:-1][same], nd[1:][same])
    key = np.unique(node_v * (int(lab.max()) + 1) + lab)
    return np.bincount(key // (int(lab.max()) + 1), minlength=len(verts))


def _count_distinct(keys: np.ndarray) -> int:
    """Number of distinct values in an int64 array (sort-based; faster than a hash here)."""
    if len(keys) == 0:
        return 0
    k = np.sort(keys)
    return int((k[1:] != k[:-1]).sum()) + 1


def betti_of(
    points: np.ndarray, tets: np.ndarray, faces: np.ndarray | None = None
) -> tuple[int, int, int]:
    """Betti numbers (b0, b1, b2) of the complex of tetrahedra *tets* (M, 4) over *points*.

    The tetrahedra must be oriented (flat ones consistently with their neighbours), as
    :class:`~fabpore.solid.Solid` keeps them. *faces* (F, 3): their boundary faces, if known
    (:func:`~fabpore.solid.boundary_faces`).
    """
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        return (0, 0, 0)
    n = len(points)
    present = np.zeros(n, dtype=bool)
    present[tets.ravel()] = True
    nv = int(present.sum())
    k0, _ = _components(n, np.repeat(tets[:, 0], 3), tets[:, 1:].ravel())
    b0 = k0 - (n - nv)  # every point not in a tetrahedron is a component of its own
    ne = _count_distinct(sub_simplex_keys(tets, TET_EDGES, n))
    faces = boundary_faces(tets, n) if faces is None else faces
    nt = len(tets)
    nfaces = (4 * nt + len(faces)) // 2
    chi = nv - ne + nfaces - nt
    partner = face_partners(points, faces, side="void")
    nf = len(faces)
    h = np.flatnonzero(partner >= 0)
    a, b = [h // 3], [partner[h] // 3]
    _, corner = umbrellas(faces, partner)
    vert = faces.ravel()
    first = np.zeros(corner.max() + 1 if len(corner) else 0, dtype=np.int64)
    first[corner[::-1]] = np.arange(len(corner))[::-1]  # a corner of each fan
    per_vertex = np.bincount(vert[first], minlength=n)
    cand = np.flatnonzero(per_vertex > 1)
    pinched = cand[_link_groups(tets, cand) > 1]
    if len(pinched):
        # join all faces around each pinched vertex (see the module docstring)
        mark = np.zeros(n, dtype=bool)
        mark[pinched] = True
        fi, ci = np.nonzero(mark[faces])
        vv = faces[fi, ci]
        order = np.argsort(vv, kind="stable")
        vv, fi = vv[order], fi[order]
        same = vv[1:] == vv[:-1]
        a.append(fi[:-1][same])
        b.append(fi[1:][same])
    pieces, _ = _components(nf, np.concatenate(a), np.concatenate(b))
    b2 = pieces - b0
    b1 = b0 + b2 - chi
    return (int(b0), int(b1), int(b2))


def betti(solid: Solid) -> tuple[int, int, int]:
    """Betti numbers (b0 components, b1 tunnels, b2 cavities) of a solid, exact.

    Parameters
    ----------
    solid : Solid
        Its complex: :attr:`Solid.tets` and :attr:`Solid.flat`.
    """
    return betti_of(solid.points, solid.complex_tets, solid.boundary_faces)
