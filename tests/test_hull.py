"""Convex hulls and alpha complexes: the paper's volumes, α auto, flat tets, degenerate clouds."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import fabpore
from fabpore.design import AlphaScale
from fabpore.errors import GeometryError
from fabpore.hull import alpha_complex, convex_hull, delaunay_complex, tet_geometry
from fabpore.topology import betti
from tests.conftest import assert_clean_error, run_cli


def _ngon_area(r: float, n: int = 50) -> float:
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def test_fig1a_convex_is_the_50gon_prism():
    solid = convex_hull(fabpore.load_design("fig1a").cloud().points)
    prism = _ngon_area(25.0) * 45.0  # z from 5 to 50
    assert prism == pytest.approx(88124.93, abs=0.005)
    assert solid.volume == pytest.approx(prism, rel=1e-6)
    assert betti(solid) == (1, 0, 0)


def test_fig1c_convex_is_prism_plus_frustum():
    solid = convex_hull(fabpore.load_design("fig1c").cloud().points)
    a40, a25 = _ngon_area(40.0), _ngon_area(25.0)
    frustum = 25.0 / 3.0 * (a40 + a25 + math.sqrt(a40 * a25))
    expected = a40 * 22.5 + frustum  # prism over z 2.5–25, frustum 40 → 25 over z 25–50
    assert expected == pytest.approx(197008.18, abs=0.005)
    assert solid.volume == pytest.approx(expected, rel=1e-6)
    assert betti(solid) == (1, 0, 0)


def test_fig1a_concave_is_refused_as_degenerate():
    points = fabpore.load_design("fig1a").cloud().points
    with pytest.raises(GeometryError) as e:
        alpha_complex(points)
    assert "degenerate" in e.value.what and 'hull.kind = "convex"' in e.value.what
    # every tetrahedron has the same circumradius √(25² + 2.5²): one alpha value only
    data = delaunay_complex(points)
    assert np.allclose(data.radius, math.sqrt(25.0**2 + 2.5**2))


def test_cli_fig1a_concave_exits_2_with_the_message(write_design):
    path = write_design(
        'name = "det"\n[[cloud]]\nshape = "circle"\ncenter = [100.0, 100.0]\nn = 50\n'
        "radius = 25.0\nheights = { start = 5.0, step = 5.0, count = 10 }\n"
        '[hull]\nkind = "concave"\n'
    )
    for cmd in (["info", str(path)], ["model", str(path), "-o", str(path.with_suffix(".stl"))]):
        line = assert_clean_error(run_cli(*cmd))
        assert "concave hull is degenerate" in line and 'hull.kind = "convex"' in line
    assert not path.with_suffix(".stl").exists()


def test_flat_tetrahedron_gets_its_largest_face_radius():
    # four cocircular coplanar points (a square on a circle of radius 5): no circumsphere
    pts = np.array([[5.0, 0, 0], [0, 5.0, 0], [-5.0, 0, 0], [0, -5.0, 0]])
    radius, _, flat = tet_geometry(pts, np.array([[0, 1, 2, 3]]))
    assert flat[0] and radius[0] == pytest.approx(5.0)


def test_alpha_auto_is_the_covering_alpha():
    points = fabpore.load_design("fig3a").cloud().points
    solid = alpha_complex(points)
    assert solid.alpha == solid.meta["alpha_auto"]
    covered = np.zeros(len(points), bool)
    covered[solid.tets.ravel()] = True
    assert covered.all()
    data = delaunay_complex(points)
    below = data.tets[data.radius < solid.alpha * (1 - 1e-9)]
    covered[:] = False
    covered[below.ravel()] = True
    assert not covered.all()


def test_alpha_number_and_scale():
    points = fabpore.load_design("fig3a").cloud().points
    auto = alpha_complex(points)
    scaled = alpha_complex(points, AlphaScale(1.5))
    assert scaled.alpha == pytest.approx(1.5 * auto.alpha)
    assert scaled.volume > auto.volume
    fixed = alpha_complex(points, 10.0)
    assert fixed.alpha == 10.0
    with pytest.raises(GeometryError, match="keeps no tetrahedron"):
        alpha_complex(points, 0.01)


def test_single_layer_is_refused():
    pts = np.column_stack([np.cos(np.arange(10)), np.sin(np.arange(10)), np.zeros(10)])
    with pytest.raises(GeometryError, match="spans no volume"):
        alpha_complex(pts)
    with pytest.raises(GeometryError):
        convex_hull(pts)
    with pytest.raises(GeometryError, match="at least 4"):
        alpha_complex(pts[:3])


def _layered(n: int, p: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = 2 * np.pi * np.arange(n) / n
    r = rng.uniform(20, 40, (p, n))
    z = np.repeat(np.linspace(1.0, 40.0, p), n)
    return np.column_stack([(100 + r * np.cos(th)).ravel(), (100 + r * np.sin(th)).ravel(), z])


@pytest.mark.parametrize("alpha", ["auto", AlphaScale(1.3), 4.0])
def test_slabs_are_exact(alpha):
    points = _layered(200, 60, seed=3)
    ref = alpha_complex(points, alpha, slabs=1)
    with ThreadPoolExecutor(2) as ex:
        slab = alpha_complex(points, alpha, slabs=4, executor=ex)
    assert slab.meta["slabs"] == 4
    assert slab.alpha == pytest.approx(ref.alpha, rel=1e-12)
    assert {tuple(t) for t in np.sort(slab.tets, 1)} == {tuple(t) for t in np.sort(ref.tets, 1)}
    assert betti(slab) == betti(ref)


def test_deterministic_cloud_falls_back_from_slabs_and_is_refused():
    th = 2 * np.pi * np.arange(40) / 40
    pts = np.vstack(
        [np.column_stack([25 * np.cos(th), 25 * np.sin(th), np.full(40, z)]) for z in range(30)]
    )
    with pytest.raises(GeometryError, match="degenerate"):
        alpha_complex(pts, slabs=3)


def test_uniform_gives_more_through_pores_than_normal():
    """Paper Fig. 4, 20 realizations each at α = auto.

    Measured (the designs' seeds, t = 0..19, mean ± sd): uniform U[20,40] 2.80 ± 2.21
    through-pores (b1 minus the bore) and 3.45 ± 2.11 closed cells; normal N(30,5)
    0.15 ± 0.49 and 0.35 ± 0.67. Volume porosity against the annulus does not differ much
    (0.53 ± 0.06 vs 0.49 ± 0.07). The convex hull has none.
    """
    from fabpore.metrics import part_metrics
    from fabpore.model import build_solids

    counts = {}
    for name in ("fig3a", "fig3b"):
        design = fabpore.load_design(name)
        counts[name] = [
            part_metrics(build_solids(design, realization=t)[0])["through_pores"] for t in range(20)
        ]
    mean_u, mean_n = np.mean(counts["fig3a"]), np.mean(counts["fig3b"])
    assert mean_u > mean_n
    print(f"through-pores: uniform {mean_u:.2f}, normal {mean_n:.2f}")
    pts = fabpore.load_design("fig3a").cloud(realization=0).points
    assert betti(convex_hull(pts)) == (1, 0, 0)


@pytest.mark.parametrize("backend", ["qhull", "hxt"])
def test_concave_hull_of_two_concentric_sets_has_no_flat_sheets(backend):
    """fig1c's sets make trapezoids of cocircular points: Qhull gives many flat tetrahedra.
    Those with a side exposed are pruned, so the solid is a clean ring (checked by GF(2)
    homology). Asked for HXT, the cospherical groups are detected and Qhull's answer is
    given (HXT's other triangulation of the same groups would open three false tunnels)."""
    from fabpore.mesh import boundary_mesh, check_mesh
    from tests.test_topology import gf2_betti

    solid = alpha_complex(fabpore.load_design("fig1c").cloud().points, backend=backend)
    assert solid.meta["delaunay"] == "qhull"
    assert len(solid.flat) > 0
    assert betti(solid) == gf2_betti(solid.complex_tets) == (1, 1, 0)
    c = check_mesh(boundary_mesh(solid))
    assert c["watertight"] and c["edge_use_2"] and c["manifold_vertices"]
    assert c["volume"] == pytest.approx(solid.volume, rel=1e-6)
