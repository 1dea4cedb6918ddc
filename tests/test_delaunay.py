"""The two Delaunay backends (Qhull, HXT) give the same tetrahedra and the same solids."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import signal

import numpy as np
import pytest

from fabpore import delaunay, hull
from fabpore.errors import GeometryError, InputError
from tests.conftest import assert_clean_error, run_cli

pytestmark = pytest.mark.skipif(not delaunay.have_hxt(), reason="gmsh is not installed")


def layered(n: int, p: int, seed: int = 0) -> np.ndarray:
    """(n·p, 3) Eq. 2 cloud: n points a layer, r ~ U[20, 30], p layers 1 mm apart."""
    rng = np.random.default_rng(seed)
    th = 2 * np.pi * np.arange(n) / n
    r = rng.uniform(20.0, 30.0, (p, n))
    z = np.repeat(np.arange(1.0, p + 1.0), n)
    return np.column_stack([(100 + r * np.cos(th)).ravel(), (100 + r * np.sin(th)).ravel(), z])


def eq1(n: int, p: int, r: float = 25.0) -> np.ndarray:
    """(n·p, 3) Eq. 1 cloud: every layer the same n-gon on one circle (cospherical pairs)."""
    th = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([r * np.cos(th), r * np.sin(th)])
    return np.vstack([np.column_stack([ring, np.full(n, float(z))]) for z in range(p)])


def rows(t: np.ndarray) -> np.ndarray:
    """(M, 4) tetrahedra as sorted vertex sets, rows sorted: comparable across backends."""
    return np.unique(np.sort(t, axis=1), axis=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hxt_gives_qhulls_tetrahedra(seed):
    pts = layered(
        250, 24, seed
    )  # 6000 points in general position: the tetrahedralisation is unique
    a = delaunay.hxt_tets(pts)
    b = delaunay.qhull_tets(pts)
    assert a is not None
    assert len(a) > 5 * len(pts)
    np.testing.assert_array_equal(rows(a), rows(b))


def test_alpha_complex_is_the_same_with_either_backend():
    pts = layered(200, 30, 5)
    fast = hull.alpha_complex(pts, backend="auto")
    slow = hull.alpha_complex(pts, backend="qhull")
    assert fast.meta["delaunay"] == "hxt" and slow.meta["delaunay"] == "qhull"
    assert fast.alpha == slow.alpha
    np.testing.assert_array_equal(rows(fast.tets), rows(slow.tets))
    assert fast.volume == pytest.approx(slow.volume, rel=1e-12)


def test_the_paper_designs_are_the_same_solids_with_either_backend(monkeypatch):
    from fabpore.design import load_design
    from fabpore.model import build_solids
    from fabpore.topology import betti

    for name in ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"):
        design = load_design(name)
        monkeypatch.setenv("FABPORE_DELAUNAY", "qhull")
        slow = build_solids(design)
        monkeypatch.setenv("FABPORE_DELAUNAY", "auto")
        fast = build_solids(design)
        for a, b in zip(fast, slow, strict=True):
            assert a.meta["delaunay"] == "hxt" and b.meta["delaunay"] == "qhull"
            assert a.volume == pytest.approx(b.volume, rel=1e-12), name
            assert a.alpha == b.alpha, name
            assert betti(a) == betti(b), name
            if a.kind == "concave":  # general position: the very same tetrahedra
                np.testing.assert_array_equal(rows(a.tets), rows(b.tets))


def test_degenerate_cloud_is_still_refused_through_hxt():
    pts = eq1(100, 50)  # 5000 points, every two adjacent layers on one sphere
    with pytest.raises(GeometryError, match="degenerate"):
        hull.alpha_complex(pts, backend="hxt")


def test_convex_hull_volume_is_exact_through_hxt():
    n, p = 100, 50
    pts = eq1(n, p)
    solid = hull.convex_hull(pts, backend="hxt")
    assert solid.meta["delaunay"] == "hxt"
    prism = 0.5 * n * 25.0**2 * np.sin(2 * np.pi / n) * (p - 1)
    assert solid.volume == pytest.approx(prism, rel=1e-9)


def test_duplicates_fall_back_to_qhull():
    pts = layered(200, 25)
    pts = np.vstack([pts, pts[:3]])
    assert delaunay.hxt_tets(pts) is None
    data = hull.delaunay_complex(pts, backend="hxt")
    assert data.backend == "qhull"


def test_coplanar_cloud_is_refused_before_hxt():
    pts = layered(500, 10)
    pts[:, 2] = 1.0
    with pytest.raises(GeometryError, match="spans no volume"):
        delaunay.hxt_tets(pts)


def test_hxt_leaves_sigint_to_python():
    before = signal.getsignal(signal.SIGINT)
    assert delaunay.hxt_tets(layered(200, 25)) is not None
    assert signal.getsignal(signal.SIGINT) is before


def _child_tets(seed: int) -> np.ndarray:
    return rows(delaunay.hxt_tets(layered(200, 25, seed)))


def test_hxt_works_in_forked_workers_after_the_parent_used_it():
    expect = [_child_tets(s) for s in (3, 4)]  # the parent initialises gmsh first
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        got = list(pool.map(_child_tets, (3, 4)))
    for a, b in zip(got, expect, strict=True):
        np.testing.assert_array_equal(a, b)


def test_bad_backend_is_a_clean_error(monkeypatch, tmp_path):
    with pytest.raises(InputError, match="FABPORE_DELAUNAY"):
        monkeypatch.setenv("FABPORE_DELAUNAY", "cgal")
        delaunay.resolve_backend()
    line = assert_clean_error(run_cli("info", "fig3a"))
    assert "FABPORE_DELAUNAY" in line and "cgal" in line


def test_env_pins_qhull(monkeypatch):
    monkeypatch.setenv("FABPORE_DELAUNAY", "qhull")
    assert hull.alpha_complex(layered(200, 25)).meta["delaunay"] == "qhull"


def test_on_hxt_calls_each_starter_once_while_hxt_runs_and_never_after_removal():
    # a starter runs in the thread that calls HXT, just before the C call; it is then forgotten
    import threading

    calls: list[str] = []
    gone: list[str] = []

    def first() -> None:
        calls.append(threading.current_thread().name)

    def removed() -> None:
        gone.append("called")

    delaunay.on_hxt(first)
    delaunay.on_hxt(removed)
    delaunay.on_hxt(removed, remove=True)
    pts = layered(100, 10)
    assert delaunay.hxt_tets(pts) is not None
    assert calls == [threading.current_thread().name] and not gone
    assert delaunay.hxt_tets(pts) is not None
    assert len(calls) == 1  # once
    # a duplicate cloud runs HXT (which drops the copies: the result is refused after it)
    delaunay.on_hxt(removed)
    dup = np.vstack([pts, pts[:3]])
    assert delaunay.hxt_tets(dup) is None and gone == ["called"]
