"""``--workers`` / ``--scheduler``: the z-slabs of a large alpha complex run in other processes
or on a Dask cluster, and the solid is the same tetrahedra as in one process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fabpore import hull
from fabpore.cli import main
from fabpore.design import load_design
from fabpore.model import build_solids

DESIGN = """
seed = 3
[[cloud]]
center = [100.0, 100.0]
n = 120
radius = { process = "uniform", a = 20.0, b = 30.0 }
heights = { start = 1.0, step = 1.0, count = 40 }
"""


@pytest.fixture
def small_slabs(monkeypatch):
    """Slab a 4800-point cloud as if it were a big one (the slab rule lives in the driver).

    Slabs are the Qhull path (HXT takes big clouds whole): the backend is pinned to Qhull.
    """
    monkeypatch.setenv("FABPORE_DELAUNAY", "qhull")
    monkeypatch.setattr(hull, "SLAB_MIN_POINTS", 1000)
    monkeypatch.setattr(hull, "SLAB_POINTS", 1200)


@pytest.fixture(scope="module")
def scheduler():
    from fabpore.sweep import local_cluster

    cluster, client = local_cluster(2)
    try:
        yield cluster.scheduler_address
    finally:
        client.close()
        cluster.close()


def _tets(solid):
    return np.unique(np.sort(solid.tets, axis=1), axis=0)  # (M, 4) rows, as sets


@pytest.mark.parametrize("how", ["workers", "scheduler"])
def test_slabs_elsewhere_give_the_same_solid(tmp_path, small_slabs, scheduler, how, capsys):
    path = tmp_path / "d.toml"
    path.write_text(DESIGN)
    design = load_design(path)
    (serial,) = build_solids(design)
    assert serial.meta.get("slabs", 1) > 1  # the slab path really runs

    args = ["--workers", "2"] if how == "workers" else ["--scheduler", scheduler]
    assert main(["info", str(path), "--json", *args]) == 0
    part = json.loads(capsys.readouterr().out)["parts"][0]
    assert part["volume"] == pytest.approx(serial.volume, rel=1e-12)
    assert part["alpha"] == pytest.approx(serial.alpha, rel=1e-12)

    from fabpore.commands.common import slab_executor

    class A:
        workers = 2 if how == "workers" else None
        scheduler = None if how == "workers" else args[1]

    with slab_executor(A) as ex:
        (other,) = build_solids(design, executor=ex)
        if how == "workers":
            assert ex.started  # the local pool is made at the first slab
    assert np.array_equal(_tets(other), _tets(serial))


def test_the_local_slab_pool_is_made_only_for_slabs(tmp_path):
    # A cloud without slabs (below the slab size, or HXT's whole) never makes the pool: its
    # import and set-up cost ≈ 30 ms before the solid, where nothing runs beside them.
    from fabpore.commands.common import slab_executor

    class A:
        workers = 2
        scheduler = None

    path = tmp_path / "d.toml"
    path.write_text(DESIGN)
    with slab_executor(A) as ex:
        (solid,) = build_solids(load_design(path), executor=ex)
        assert solid.meta.get("slabs", 1) == 1
        assert not ex.started
    with slab_executor(A) as ex:  # and made at the first map, then shut down
        assert list(ex.map(abs, [-1, 2, -3])) == [1, 2, 3]
        assert ex.started
    assert not ex.started
