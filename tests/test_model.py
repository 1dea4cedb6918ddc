"""From designs to solids: parts, errors, the cascade's clearance, ``info --json``."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fabpore
from fabpore.errors import GeometryError
from fabpore.metrics import voxelize
from fabpore.model import build_solids, cascade_clearances
from tests.conftest import run_cli

INFO_KEYS = {
    "name", "points", "layers", "hull", "alpha", "volume", "area", "bounds", "betti",
    "through_pores", "closed_cells", "porosity", "envelope", "watertight", "overhang_area",
    "overhang_share",
}  # fmt: skip


def test_one_solid_per_part_in_order():
    design = fabpore.load_design("fig6")
    solids = build_solids(design, realization=3)
    assert [s.name for s in solids] == ["fig6-1", "fig6-2", "fig6-3"]
    assert all(s.kind == "concave" and s.alpha > 0 for s in solids)
    assert [s.meta["index"] for s in solids] == [1, 2, 3]
    assert all(s.meta["clearance"] == 0.3 for s in solids)


def test_realization_and_seed_change_the_solid():
    design = fabpore.load_design("fig3a")
    a = build_solids(design, realization=0)[0]
    b = build_solids(design, realization=1)[0]
    c = build_solids(design, realization=0, seed=5)[0]
    again = build_solids(design, realization=0)[0]
    assert a.volume == again.volume
    assert a.volume != b.volume and a.volume != c.volume


def test_degenerate_error_names_the_design(write_design):
    path = write_design(
        '[[cloud]]\nshape = "circle"\ncenter = [0.0, 0.0]\nn = 30\nradius = 10.0\n'
        "heights = [1.0, 2.0, 3.0]\n"
    )
    with pytest.raises(GeometryError) as e:
        build_solids(fabpore.load_design(path))
    assert "d.toml" in e.value.where and "degenerate" in e.value.what


def _intersection_voxels(a, b, h=0.3):
    lo = np.minimum(a.bounds[0], b.bounds[0])
    hi = np.maximum(a.bounds[1], b.bounds[1])
    shape = tuple(int(x) for x in np.ceil((hi - lo) / h) + 1)
    return int((voxelize(a, lo, shape, h) & voxelize(b, lo, shape, h)).sum())


def test_cascade_parts_never_intersect():
    """20 realizations: the radial gap between neighbours is positive, so the parts lie in
    disjoint cylindrical shells; a voxel test (0.3 mm) independently finds no overlap."""
    design = fabpore.load_design("fig6")
    for t in range(20):
        solids = build_solids(design, realization=t)
        gaps = cascade_clearances(solids)
        assert len(gaps) == 2 and min(g["gap"] for g in gaps) > 0, t
        if t < 5:
            assert _intersection_voxels(solids[0], solids[1]) == 0
            assert _intersection_voxels(solids[1], solids[2]) == 0


def test_cascade_keeps_the_declared_clearance():
    design = fabpore.load_design("fig6")
    measured = [
        min(g["gap"] for g in cascade_clearances(build_solids(design, realization=t)))
        for t in range(20)
    ]
    assert min(measured) >= design.cascade.clearance, measured


def test_info_json_keys_and_clearance():
    proc = run_cli("info", "fig6", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["design"] == "fig6" and len(doc["parts"]) == 3
    for part in doc["parts"]:
        assert set(part) == INFO_KEYS
        assert part["hull"] == "concave" and part["envelope"] == "annulus"
        assert part["through_pores"] == max(part["betti"][1] - 1, 0)
        assert part["closed_cells"] == part["betti"][2]
        assert 0 < part["porosity"] < 1
    assert doc["clearance"] == pytest.approx(min(g["gap"] for g in doc["gaps"]))


def test_info_human_output():
    proc = run_cli("info", "fig1a")
    assert proc.returncode == 0, proc.stderr
    assert "betti" in proc.stdout and "[1, 0, 0]" in proc.stdout
