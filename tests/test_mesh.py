"""Exported meshes: watertight, 2-manifold, oriented, volume kept, and they round-trip."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

import fabpore
from fabpore import resources
from fabpore.hull import _orient
from fabpore.mesh import boundary_mesh, check_mesh, export_mesh, manifold_surface
from fabpore.model import build_solids
from fabpore.solid import Solid
from tests.conftest import assert_clean_error, python_output, run_cli

BUILTIN = resources.builtin_names("designs")
FORMATS = (".stl", ".3mf", ".ply", ".obj")


def load_mesh(path: Path) -> trimesh.Trimesh:
    """Load a mesh file; 3MF is read with the standard library (trimesh needs lxml for it)."""
    if path.suffix != ".3mf":
        return trimesh.load(path, force="mesh")
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    ns = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"
    v = [[float(e.get(k)) for k in "xyz"] for e in root.iter(ns + "vertex")]
    f = [[int(e.get(k)) for k in ("v1", "v2", "v3")] for e in root.iter(ns + "triangle")]
    return trimesh.Trimesh(v, f)  # merges coincident vertices, as slicers do


def assert_good(mesh: trimesh.Trimesh, volume: float) -> None:
    c = check_mesh(mesh)
    assert c["watertight"] and c["winding_consistent"] and c["is_volume"], c
    assert c["edge_use_2"] and c["manifold_vertices"], c
    assert c["volume"] == pytest.approx(volume, rel=5e-3)
    assert c["volume"] > 0  # outward


def test_builtin_designs_are_listed():
    assert {"fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"} <= set(BUILTIN)


@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_mesh_is_watertight_and_round_trips(name, tmp_path):
    design = fabpore.load_design(name)
    for solid in build_solids(design):
        for ext in FORMATS:
            path = tmp_path / f"{solid.name}{ext}"
            export_mesh(solid, path)
            assert_good(load_mesh(path), solid.volume)


@pytest.mark.parametrize("name", ["fig3a", "fig5", "fig6"])
def test_non_manifold_realizations_are_repaired(name):
    design = fabpore.load_design(name)
    split = 0
    for t in range(1, 6):
        for solid in build_solids(design, realization=t):
            mesh = boundary_mesh(solid)
            split += mesh.metadata["split_vertices"]
            assert_good(mesh, solid.volume)
            # STL stores float32 and loaders merge equal vertices: still manifold
            again = trimesh.load(
                trimesh.util.wrap_as_stream(mesh.export(file_type="stl")), file_type="stl"
            )
            assert_good(again, solid.volume)
    assert split > 0  # the repair was exercised


def test_cli_model_writes_one_file_per_part_matching_info(tmp_path):
    out = tmp_path / "ring.stl"
    proc = run_cli("model", "fig6", "-o", str(out), "-q")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(run_cli("info", "fig6", "--json").stdout)
    for k, part in enumerate(info["parts"], start=1):
        mesh = load_mesh(tmp_path / f"ring-{k}.stl")
        assert_good(mesh, part["volume"])
        assert part["watertight"] is True
    assert not out.exists()


def test_cli_model_refuses_unknown_format(tmp_path):
    line = assert_clean_error(run_cli("model", "fig3a", "-o", str(tmp_path / "x.step")))
    assert ".stl" in line


def _pinched(kind: str) -> Solid:
    pts = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]],
        dtype=float,
    )
    if kind == "vertex":
        tets = np.array([[0, 1, 2, 3], [0, 4, 5, 6]])
    else:  # two tetrahedra sharing only the edge 0-3
        pts = np.vstack([pts, [[1, 1, 0.5]]])
        tets = np.array([[0, 3, 1, 2], [0, 3, 4, 5]])
    return Solid(pts, _orient(pts, tets), "concave", 1.0)


@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_pinched_vertex_and_edge_are_split(kind):
    solid = _pinched(kind)
    verts, faces, split = manifold_surface(solid.points, solid.boundary_faces)
    assert split >= 1
    mesh = trimesh.Trimesh(verts, faces, process=True)
    assert_good(mesh, solid.volume)


def test_stl_is_written_without_trimesh_and_matches_its_exporter(tmp_path):
    """STL (and 3MF) are written by fabpore itself: no trimesh import (≈ 0.6 s) for
    ``fabpore model``; the facets are trimesh's, the header is not mistaken for ASCII."""
    code = (
        "import sys, fabpore\n"
        "from fabpore.model import build_solids\n"
        "from fabpore.mesh import export_mesh\n"
        "s = build_solids(fabpore.load_design('fig3a'))[0]\n"
        "before = set(sys.modules)\n"
        f"export_mesh(s, {str(tmp_path / 'a.stl')!r})\n"
        f"export_mesh(s, {str(tmp_path / 'a.3mf')!r})\n"
        "new = set(sys.modules) - before\n"
        "print(sorted(m for m in new if m.split('.')[0] in ('trimesh', 'scipy')))\n"
    )
    assert python_output(code).strip() == "[]"
    solid = build_solids(fabpore.load_design("fig3a"))[0]
    data = (tmp_path / "a.stl").read_bytes()
    assert not data.startswith(b"solid")
    mesh = boundary_mesh(solid)
    theirs = mesh.export(file_type="stl")
    assert len(data) == len(theirs) == 84 + 50 * len(mesh.faces)
    assert data[80:84] == theirs[80:84]  # the facet count
    facet = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    ours, ref = np.frombuffer(data[84:], facet), np.frombuffer(theirs[84:], facet)
    assert np.array_equal(ours["v"], ref["v"]) and np.array_equal(ours["attr"], ref["attr"])
    np.testing.assert_allclose(ours["n"], ref["n"], atol=1e-6)
    assert np.allclose(np.linalg.norm(ours["n"], axis=1), 1.0, atol=1e-6)


def test_the_same_mesh_gives_the_same_3mf_bytes_at_any_time(tmp_path, monkeypatch):
    import time

    solid = build_solids(fabpore.load_design("fig1a"))[0]
    export_mesh(solid, tmp_path / "a.3mf")
    later = time.struct_time((2031, 7, 4, 12, 30, 0, 4, 185, 0))
    monkeypatch.setattr(time, "localtime", lambda *a: later)
    monkeypatch.setattr(time, "time", lambda: 1941014400.0)
    export_mesh(solid, tmp_path / "b.3mf")
    assert (tmp_path / "a.3mf").read_bytes() == (tmp_path / "b.3mf").read_bytes()


def _same_checks(vertices: np.ndarray, faces: np.ndarray, *, volume: bool = True) -> None:
    from fabpore.mesh import check_arrays

    ours = check_arrays(vertices, faces)
    theirs = check_mesh(trimesh.Trimesh(vertices, faces, process=False, validate=False))
    assert {k: v for k, v in ours.items() if k != "volume"} == {
        k: v for k, v in theirs.items() if k != "volume"
    }
    if volume:
        assert ours["volume"] == pytest.approx(theirs["volume"], rel=1e-9)


@pytest.mark.parametrize("name", BUILTIN)
def test_the_numpy_mesh_checks_agree_with_trimesh(name):
    """``fabpore info`` checks meshes without trimesh (``check_arrays``): the same answers as
    trimesh's on every built-in, repaired realizations, and broken copies of a mesh."""
    from fabpore.mesh import boundary_arrays

    design = fabpore.load_design(name)
    for t in (0, 1, 2):
        for solid in build_solids(design, realization=t):
            a = boundary_arrays(solid)
            _same_checks(a.vertices, a.faces)
    f = a.faces
    _same_checks(a.vertices, f[:, ::-1])  # inward: closed, consistent, negative volume
    # open or inconsistent: trimesh integrates the volume otherwise; the flags still agree
    _same_checks(a.vertices, np.r_[f[:1, ::-1], f[1:]], volume=False)  # one face flipped
    _same_checks(a.vertices, f[1:], volume=False)  # a hole
    _same_checks(a.vertices, np.r_[f, f[:1]], volume=False)  # an edge used three times


def test_info_metrics_need_no_trimesh():
    code = (
        "import sys, fabpore\n"
        "from fabpore.model import build_solids\n"
        "from fabpore.metrics import part_metrics\n"
        "m = part_metrics(build_solids(fabpore.load_design('fig3a'))[0])\n"
        "print(m['watertight'], 'trimesh' in sys.modules)\n"
    )
    assert python_output(code).split() == ["True", "False"]
