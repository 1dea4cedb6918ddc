"""The boundary mesh of a solid, made watertight and 2-manifold, and its export.

The boundary of an alpha complex is closed and consistently oriented, but at the default α
it is usually not a 2-manifold: two tetrahedra meeting along an edge make it shared by four
faces, two solid cones meeting at a point pinch a vertex. Slicers then warn or "repair".

**Method: topological splitting, no change of α or of the solid.**

1. Around every edge used by 2k > 2 faces, the faces are sorted by angle and each is paired
   with its neighbour across a *solid* wedge (:func:`fabpore.topology.face_partners`):
   each solid wedge keeps its own sheet.
2. Around every vertex, face corners joined through paired edges form fans (umbrellas);
   each fan gets its own copy of the vertex (:func:`fabpore.topology.umbrellas`). Now every
   edge has exactly two faces and every vertex one fan.
3. The copies of a split vertex are moved apart by
   :data:`~fabpore.constants.MESH_SPLIT_OFFSET` (0.2 µm) along their own sheet (towards the
   centroid of the fan's rim), so they stay distinct in float32 STL and after any loader's
   vertex merge. The volume changes by far less than 0.5 % (it is checked).

The result is watertight, 2-manifold and outward-oriented; it is the solid's boundary with
its pinch points opened by a fraction of a micrometre.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from fabpore.constants import MESH_SPLIT_OFFSET
from fabpore.errors import GeometryError, InputError
from fabpore.fileio import atomic_write
from fabpore.solid import Solid
from fabpore.topology import face_partners, umbrellas

__all__ = [
    "FORMATS",
    "BoundaryArrays",
    "boundary_arrays",
    "boundary_mesh",
    "check_arrays",
    "check_mesh",
    "export_mesh",
    "manifold_surface",
    "stl_bytes",
    "threemf_bytes",
]

#: Export formats by file suffix → trimesh file type.
FORMATS = {".stl": "stl", ".3mf": "3mf", ".ply": "ply", ".obj": "obj"}


def manifold_surface(
    points: np.ndarray, faces: np.ndarray, *, offset: float = MESH_SPLIT_OFFSET
) -> tuple[np.ndarray, np.ndarray, int]:
    """Split non-manifold edges and vertices of a closed oriented triangle set.

    Parameters
    ----------
    points : (N, 3) float64
    faces : (F, 3) int64
        Outward-oriented boundary triangles of a solid.
    offset
        Distance the copies of a split vertex are moved along their sheet (mm).

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Indices into *vertices*; every edge used by exactly two faces.
    split : int
        Number of vertices that were split.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros((0, 3)), faces, 0
    partner = face_partners(points, faces, side="solid")
    if (partner < 0).any():
        raise GeometryError("mesh", "the boundary is not closed (an edge has an odd face count)")
    count, label = umbrellas(faces, partner)
    corner_vertex = faces.ravel()
    first = np.unique(label, return_index=True)[1]
    source = corner_vertex[first]
    verts = points[source].copy()
    copies = np.bincount(source, minlength=len(points))
    split = int((copies > 1).sum())
    if split:
        moved = copies[source] > 1
        f = faces
        rim = (points[f[:, [1, 2, 0]]] + points[f[:, [2, 0, 1]]]).reshape(-1, 3) / 2.0
        acc = np.zeros((count, 3))
        np.add.at(acc, label, rim)
        n = np.bincount(label, minlength=count)[:, None]
        direction = acc / n - verts
        norm = np.linalg.norm(direction, axis=1)
        ok = moved & (norm > 0)
        verts[ok] += direction[ok] / norm[ok, None] * offset
    verts, out = _split_repeated_edges(verts, label.reshape(-1, 3), partner, offset)
    return verts, out, split


def _split_repeated_edges(
    verts: np.ndarray, faces: np.ndarray, partner: np.ndarray, offset: float
) -> tuple[np.ndarray, np.ndarray]:
    """Subdivide abstract edges that join the same two vertices as another edge.

    A fan around a vertex can touch itself along one of its spokes (the solid wedges of a
    non-manifold edge are joined again around both ends): the paired sheets are then two
    distinct edges between the same two vertices. Each extra one gets a midpoint, moved by
    *offset* into its own solid wedge, and its two faces are split there.
    """
    n3 = 3 * len(faces)
    h = np.arange(n3)
    sel = partner > h
    hs = h[sel]
    nxt = 3 * (hs // 3) + (hs % 3 + 1) % 3
    corner = faces.ravel()
    ends = np.sort(np.column_stack([corner[hs], corner[nxt]]), axis=1)
    _, inv, cnt = np.unique(ends, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    dup = np.flatnonzero(cnt[inv] > 1)
    if len(dup) == 0:
        return verts, faces
    seen: set[int] = set()
    mid_of: dict[int, int] = {}  # half-edge -> new vertex
    new = [verts]
    count = len(verts)
    for j in dup:
        if int(inv[j]) not in seen:
            seen.add(int(inv[j]))
            continue
        a, g = int(hs[j]), int(partner[hs[j]])
        fa, fg = a // 3, g // 3
        p, q = verts[corner[a]], verts[corner[3 * fa + (a % 3 + 1) % 3]]
        m = (p + q) / 2.0
        third = (verts[faces[fa, (a % 3 + 2) % 3]] + verts[faces[fg, (g % 3 + 2) % 3]]) / 2.0
        d = third - m
        nd = float(np.linalg.norm(d))
        if nd > 0:
            m = m + d / nd * offset
        new.append(m[None, :])
        mid_of[a] = mid_of[g] = count
        count += 1
    out = [f for f in faces.tolist()]
    extra: list[list[int]] = []
    for fi in sorted({he // 3 for he in mid_of}):
        ring: list[tuple[int, bool]] = []
        for i in range(3):
            ring.append((int(faces[fi, i]), False))
            if 3 * fi + i in mid_of:
                ring.append((mid_of[3 * fi + i], True))
        tris = _triangulate_ring(ring)
        out[fi] = tris[0]
        extra.extend(tris[1:])
    return np.vstack(new), np.asarray(out + extra, dtype=np.int64)


def _triangulate_ring(ring: list[tuple[int, bool]]) -> list[list[int]]:
    """Triangles of a triangle whose edges carry midpoints; ring = [(vertex, is_midpoint)]."""
    tris: list[list[int]] = []
    ring = list(ring)
    changed = True
    while changed and len(ring) > 3:
        changed = False
        k = len(ring)
        for i in range(k):
            v, mid = ring[i]
            if not mid and ring[i - 1][1] and ring[(i + 1) % k][1]:
                tris.append([ring[i - 1][0], v, ring[(i + 1) % k][0]])
                del ring[i]
                changed = True
                break
    start = next((i for i, (_, mid) in enumerate(ring) if mid), 0)
    ring = ring[start:] + ring[:start]
    for i in range(1, len(ring) - 1):
        tris.append([ring[0][0], ring[i][0], ring[i + 1][0]])
    return tris


class BoundaryArrays(NamedTuple):
    """A solid's manifold boundary mesh as arrays (:func:`boundary_arrays`)."""

    #: (V, 3) float64: the vertices the faces use, split copies included.
    vertices: np.ndarray
    #: (F, 3) int64: outward-oriented triangles.
    faces: np.ndarray
    #: How many vertices had to be split.
    split_vertices: int


def boundary_arrays(solid: Solid) -> BoundaryArrays:
    """The solid's boundary made watertight and 2-manifold (:func:`manifold_surface`), with
    only the vertices its faces use."""
    verts, faces, split = manifold_surface(solid.points, solid.boundary_faces)
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return BoundaryArrays(verts[used], remap[faces], split)


def boundary_mesh(solid: Solid) -> Any:
    """The solid's boundary as a watertight, 2-manifold, outward-oriented ``trimesh.Trimesh``.

    ``mesh.metadata`` holds ``split_vertices``: how many vertices had to be split.
    """
    return _trimesh(boundary_arrays(solid), solid.name)


def _trimesh(arrays: BoundaryArrays, name: str) -> Any:
    """*arrays* as a ``trimesh.Trimesh`` (not processed), its metadata ``split_vertices`` and
    ``name`` (which trimesh's OBJ exporter writes)."""
    import trimesh

    mesh = trimesh.Trimesh(arrays.vertices, arrays.faces, process=False, validate=False)
    mesh.metadata["split_vertices"] = arrays.split_vertices
    mesh.metadata["name"] = name
    return mesh


def check_arrays(vertices: np.ndarray, faces: np.ndarray) -> dict[str, Any]:
    """:func:`check_mesh`'s checks from the arrays alone, without trimesh (≈ 1 s to import,
    a third of ``fabpore info`` at 50k), with trimesh's meanings; the tests hold the two to
    the same answers.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    dict
        As :func:`check_mesh`: ``watertight`` (every edge used by exactly two faces, which is
        also ``edge_use_2``), ``winding_consistent`` (the two faces of every edge used twice
        run it in opposite directions), ``is_volume`` (both, finite, and a positive volume),
        ``manifold_vertices``, ``volume`` (mm³, by the divergence theorem: positive for an
        outward closed mesh; trimesh integrates otherwise, so the two differ on open ones).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # half-edge 3 k + i of face k
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    key = lo * max(len(v), 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[starts, len(ks)])
    edge2 = bool(len(counts) and (counts == 2).all())
    pairs = starts[counts == 2]
    first, second = directed[order[pairs]], directed[order[pairs + 1]]
    winding = bool(len(pairs) and (first[:, 1] == second[:, 0]).all())
    manifold_v = False
    if edge2:
        partner = face_partners(v, f, side="solid")
        count, _ = umbrellas(f, partner)
        manifold_v = count == len(np.unique(f))
    tri = v[f]
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    finite = bool(np.isfinite(v).all())
    return {
        "watertight": edge2,
        "winding_consistent": winding,
        "is_volume": bool(edge2 and winding and finite and volume > 0),
        "edge_use_2": edge2,
        "manifold_vertices": bool(manifold_v),
        "volume": volume,
    }


def check_mesh(mesh: Any) -> dict[str, Any]:
    """The checks a slicer cares about.

    Returns
    -------
    dict
        ``watertight``, ``winding_consistent``, ``is_volume``, ``volume`` (mm³): trimesh's;
        ``edge_use_2`` (every edge used by exactly two faces) and ``manifold_vertices`` (one
        fan per vertex): fabpore's own, as in :func:`check_arrays`.
    """
    own = check_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    return {
        "watertight": bool(mesh.is_watertight),
        "winding_consistent": bool(mesh.is_winding_consistent),
        "is_volume": bool(mesh.is_volume),
        "edge_use_2": own["edge_use_2"],
        "manifold_vertices": own["manifold_vertices"],
        "volume": float(mesh.volume),
    }


def export_mesh(solid: Solid, path: str | os.PathLike[str]) -> BoundaryArrays:
    """Write the solid's manifold boundary mesh to *path* (.stl binary, .3mf, .ply, .obj).

    STL and 3MF are written here (:func:`stl_bytes`, :func:`threemf_bytes`); PLY and OBJ by
    trimesh, imported only for them (≈ 0.6 s, a quarter of ``fabpore model`` at 50k).

    Returns
    -------
    BoundaryArrays
        The mesh written.
    """
    p = Path(path)
    kind = FORMATS.get(p.suffix.lower())
    if kind is None:
        raise InputError(str(p), f"unknown mesh format {p.suffix!r}; use one of {sorted(FORMATS)}")
    if len(solid.tets) == 0:
        raise GeometryError(solid.name or "model", "the solid is empty: there is no mesh to write")
    arrays = boundary_arrays(solid)
    name = solid.name or "part"
    if kind == "stl":
        data = stl_bytes(arrays.vertices, arrays.faces, name=name)
    elif kind == "3mf":
        data = threemf_bytes(arrays.vertices, arrays.faces, name=name)
    else:
        data = _trimesh(arrays, solid.name).export(file_type=kind)
        if isinstance(data, str):
            data = data.encode("utf-8")
    with atomic_write(p, "wb") as f:
        f.write(data)
    return arrays


#: One binary STL facet: normal, three corners (float32 each), attribute byte count.
_STL_FACET = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def stl_bytes(vertices: np.ndarray, faces: np.ndarray, *, name: str = "part") -> bytes:
    """A binary STL of the triangles *faces* of *vertices* (millimetres, float32).

    The 80-byte header names the part and does not begin with ``solid`` (which some readers
    take for an ASCII file). Each facet's normal is its unit normal (zero for a degenerate
    triangle), computed in float64.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        Outward-oriented (counter-clockwise seen from outside).
    name
        Put in the header (ASCII, truncated).

    Returns
    -------
    bytes
        84 + 50 F bytes.

    Examples
    --------
    >>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> data = stl_bytes(v, np.array([[0, 1, 2]]))
    >>> len(data), np.frombuffer(data[84:96], "<f4").tolist()
    (134, [0.0, 0.0, 1.0])
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    tri = v[f]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    n = np.divide(n, length[:, None], out=np.zeros_like(n), where=length[:, None] > 0)
    rec = np.zeros(len(f), dtype=_STL_FACET)
    rec["n"] = n
    rec["v"] = tri
    label = f"fabpore binary STL: {name}".encode("ascii", "replace")[:80]
    header = label.ljust(80, b" ")
    return header + np.uint32(len(f)).tobytes() + rec.tobytes()


_3MF_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" '
    'ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" '
    'ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>"
)
_3MF_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>"
)


def threemf_bytes(vertices: np.ndarray, faces: np.ndarray, *, name: str = "part") -> bytes:
    """A 3MF package (core specification, millimetres) holding one mesh object.

    Written directly (zip + XML), so no XML library is needed; the same mesh gives the same
    bytes (the zip members carry a fixed date). Coordinates keep 9
    significant digits, far below the 0.2 µm split offset.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    name
        The object's name.
    """
    import io
    import zipfile
    from xml.sax.saxutils import quoteattr

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    vx = "".join(f'<vertex x="{a:.9g}" y="{b:.9g}" z="{c:.9g}"/>' for a, b, c in v.tolist())
    tr = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f.tolist())
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<model unit="millimeter" xml:lang="en-US" '
        'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
        f'<resources><object id="1" type="model" name={quoteattr(name)}><mesh>'
        f"<vertices>{vx}</vertices><triangles>{tr}</triangles>"
        '</mesh></object></resources><build><item objectid="1"/></build></model>'
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for member, text in (
            ("[Content_Types].xml", _3MF_TYPES),
            ("_rels/.rels", _3MF_RELS),
            ("3D/3dmodel.model", model),
        ):
            # a fixed date (zip's earliest): the same mesh gives the same bytes at any time
            info = zipfile.ZipInfo(member, date_time=(1980, 1, 1, 0, 0, 0))
            z.writestr(info, text, compress_type=zipfile.ZIP_DEFLATED)
    return buf.getvalue()
