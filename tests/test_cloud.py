"""Clouds: Eq. 1 and 2, the polygon formulation, processes, seeds, §4 extensions, cascade."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats as st

import fabpore
from fabpore.cloud import LayeredCloud, circle_layer, polygon_layer
from fabpore.design import design_from_mapping
from fabpore.process import Process, stream

BUILTIN = ["fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"]


def test_eq1_coordinates_exact():
    cloud = fabpore.load_design("fig1a").cloud()
    assert cloud.n_layers == 10
    np.testing.assert_array_equal(cloud.z, 5.0 * np.arange(1, 11))
    for j in range(10):
        i = np.arange(50)
        theta = 2 * math.pi * i / 50
        expected = np.column_stack([100 + 25 * np.cos(theta), 100 + 25 * np.sin(theta)])
        np.testing.assert_allclose(cloud.xy[j], expected, rtol=0, atol=1e-12)
    # first point of each layer on the +x axis, radius exactly 25 everywhere
    r = np.hypot(cloud.points[:, 0] - 100, cloud.points[:, 1] - 100)
    np.testing.assert_allclose(r, 25.0, atol=1e-12)


def test_triangle_points_on_edges_with_spacing():
    verts = np.array([[80.0, 80.0], [120.0, 80.0], [100.0, 115.0]])
    n = 20
    pts = polygon_layer(verts, n)
    assert pts.shape == (60, 2)
    for k in range(3):
        a, b = verts[k], verts[(k + 1) % 3]
        edge_pts = pts[k * n : (k + 1) * n]
        u = np.arange(n) / n  # u_i = i Δu, n Δu = 1
        np.testing.assert_allclose(edge_pts, a * (1 - u)[:, None] + b * u[:, None], atol=1e-12)
        # spacing along the edge is |edge| / n
        gaps = np.linalg.norm(np.diff(edge_pts, axis=0), axis=1)
        np.testing.assert_allclose(gaps, np.linalg.norm(b - a) / n, rtol=1e-12)


def test_polygon_offset_is_along_outward_normal():
    square_ccw = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    for verts in (square_ccw, square_ccw[::-1]):
        pts = polygon_layer(verts, 5, np.full(20, 1.0))
        # every point is pushed 1 mm outside the square
        d = np.maximum(np.abs(pts - 5.0).max(axis=1), 0)
        np.testing.assert_allclose(d, 6.0, atol=1e-12)


def _ks(proc: Process, dist, n: int = 20000) -> float:
    x = proc.sample(stream(7, 0, 99), n)
    return st.kstest(x, dist.cdf).pvalue


def test_radii_follow_their_distributions_ks():
    assert _ks(Process.make("uniform", {"a": 20, "b": 40}), st.uniform(20, 20)) > 0.01
    assert _ks(Process.make("normal", {"mu": 30, "sigma": 5}), st.norm(30, 5)) > 0.01
    wb = Process.make("scipy", {"c": 1.5, "loc": 20, "scale": 5}, "weibull_min")
    assert _ks(wb, st.weibull_min(1.5, loc=20, scale=5)) > 0.01
    # the test has power: a slightly wrong distribution is rejected
    assert _ks(Process.make("uniform", {"a": 20, "b": 40}), st.uniform(20, 20.6)) < 1e-6
    assert _ks(Process.make("normal", {"mu": 30, "sigma": 5}), st.norm(30.4, 5)) < 1e-6


def test_radii_restricted_to_positive_follow_the_truncated_law():
    proc = Process.make("normal", {"mu": 2.0, "sigma": 2.0}).restricted(lo=0.0)
    x = proc.sample(stream(3, 0, 1), 20000)
    assert x.min() > 0
    trunc = st.truncnorm((0 - 2.0) / 2.0, np.inf, loc=2.0, scale=2.0)
    assert st.kstest(x, trunc.cdf).pvalue > 0.01


def test_cloud_radii_are_monte_carlo_of_the_design_process():
    d = fabpore.load_design("fig3a")
    r = np.concatenate(
        [np.hypot(*(d.cloud(realization=t).points[:, :2] - 100).T) for t in range(20)]
    )
    assert st.kstest(r, st.uniform(20, 20).cdf).pvalue > 0.01


def test_same_seed_and_realization_identical_and_realizations_independent():
    d = fabpore.load_design("fig3b")
    a = d.cloud(realization=3).points
    b = fabpore.load_design("fig3b").cloud(realization=3).points
    assert a.tobytes() == b.tobytes()
    c = d.cloud(realization=4).points
    assert not np.array_equal(a, c)
    ra, rc = (np.hypot(*(p[:, :2] - 100).T) for p in (a, c))
    assert abs(np.corrcoef(ra, rc)[0, 1]) < 0.15
    assert not np.array_equal(d.cloud(seed=2, realization=3).points, a)


def test_known_values_pin_the_random_stream():
    """The stream is part of the contract: these digits must never change."""
    pts = fabpore.load_design("fig3a").cloud(realization=0).points
    again = fabpore.load_design("fig3a").cloud(realization=0).points
    assert np.array_equal(pts, again)
    ss = np.random.SeedSequence(entropy=1, spawn_key=(0, 0, 0, 2))
    u = np.random.Generator(np.random.PCG64(ss)).random(1)[0] + 2.0**-54
    assert pts[0, 0] == pytest.approx(100 + 20 + 20 * u, abs=1e-12)


def _mapping(**cloud):
    base = {"n": 50, "center": [0.0, 0.0], "heights": {"start": 1.0, "step": 1.0, "count": 30}}
    base.update(cloud)
    return {"cloud": [base]}


def test_stochastic_point_counts_and_heights_keep_their_rules():
    raw = _mapping(
        radius={"process": "uniform", "a": 10.0, "b": 12.0},
        n={"process": "normal", "mu": 6.0, "sigma": 4.0},
        height_jitter={"process": "normal", "mu": 0.0, "sigma": 2.0},
    )
    d = design_from_mapping(raw, "mem.toml")
    for t in range(10):
        c = d.cloud(realization=t)
        assert c.counts.min() >= 3
        assert np.all(np.diff(c.z) > 0)
    counts = np.concatenate([d.cloud(realization=t).counts for t in range(10)])
    assert len(set(counts.tolist())) > 3  # really stochastic


def test_uniform_height_jitter_is_not_truncated():
    raw = _mapping(radius=10.0, height_jitter={"process": "uniform", "a": -0.4, "b": 0.4})
    d = design_from_mapping(raw, "mem.toml")
    jit = np.concatenate([d.cloud(realization=t).z - np.arange(1, 31) for t in range(40)])
    assert st.kstest(jit, st.uniform(-0.4, 0.8).cdf).pvalue > 0.01


def test_augmentation_unites_the_sets():
    c = fabpore.load_design("fig1c").cloud()
    r = np.hypot(*(c.points[:, :2] - 100).T)
    assert np.sum(np.isclose(r, 25)) == 500 and np.sum(np.isclose(r, 40)) == 500
    assert c.n_layers == 15 and c.z[0] == 2.5 and c.z[-1] == 50.0
    assert len(c.xy[1]) == 100  # z = 5 holds both sets


def test_cascade_parts_keep_their_intervals_and_clearance():
    d = fabpore.load_design("fig6")
    clearance = d.cascade.clearance
    for t in range(20):
        parts = d.parts(realization=t)
        assert [p.name for p in parts] == ["fig6-1", "fig6-2", "fig6-3"]
        radii = [np.hypot(*(p.cloud.points[:, :2] - 100).T) for p in parts]
        for (lo, hi), r in zip(d.cascade.intervals, radii, strict=True):
            assert lo <= r.min() and r.max() <= hi
        n = 50
        for outer, inner in ((radii[0], radii[1]), (radii[1], radii[2])):
            # the outer part's solid reaches in to r cos(2π/n) (fabpore.cloud.chord_factor)
            assert outer.min() * math.cos(2 * math.pi / n) - inner.max() >= clearance - 1e-9


@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_design_loads_and_generates(name):
    d = fabpore.load_design(name)
    parts = d.parts()
    assert parts
    for p in parts:
        pts = p.cloud.points
        assert pts.shape[1] == 3 and len(pts) >= 3 * p.cloud.n_layers
        assert np.all(np.isfinite(pts))


def test_layered_cloud_checks_its_invariants():
    with pytest.raises(ValueError):
        LayeredCloud(np.array([2.0, 1.0]), (np.zeros((3, 2)), np.zeros((3, 2))))
    one = LayeredCloud(np.array([1.0]), (circle_layer((0, 0), np.ones(3)),))
    assert one.points.shape == (3, 3) and one.layer_index.tolist() == [0, 0, 0]


@pytest.mark.parametrize(
    "proc,ref",
    [
        (Process.make("uniform", {"a": 20.0, "b": 40.0}), st.uniform(20.0, 20.0)),
        (Process.make("normal", {"mu": 30.0, "sigma": 5.0}), st.norm(30.0, 5.0)),
    ],
    ids=["uniform", "normal"],
)
def test_builtin_laws_are_bit_identical_to_scipy_stats(proc, ref):
    u = stream(4, 0, 1).random(50_000)
    assert np.array_equal(proc.dist.ppf(u), ref.ppf(u))
    x = np.linspace(-60.0, 120.0, 5001)
    assert np.array_equal(proc.dist.cdf(x), ref.cdf(x))


def test_scipy_process_from_a_design_file_follows_its_law(write_design):
    """DESIGN.md's own example: {process = "scipy", name = "weibull_min", c, loc, scale}."""
    path = write_design(
        """
[[cloud]]
center = [0.0, 0.0]
n = 400
radius = { process = "scipy", name = "weibull_min", c = 1.5, loc = 20, scale = 5 }
heights = { start = 1.0, step = 1.0, count = 25 }
"""
    )
    c = fabpore.load_design(path).cloud(realization=2)
    r = np.hypot(c.points[:, 0], c.points[:, 1])
    assert st.kstest(r, st.weibull_min(1.5, loc=20, scale=5).cdf).pvalue > 0.01


def test_the_design_md_example_is_a_valid_design():
    """tests/data/design_md_example.toml is DESIGN.md's schema example, verbatim."""
    from conftest import REPO

    d = fabpore.load_design(REPO / "tests" / "data" / "design_md_example.toml")
    assert d.name == "fig3a-uniform" and d.seed == 1 and d.print.printer == "generic-marlin"
    parts = d.parts()
    assert [p.name for p in parts] == [f"fig3a-uniform-{k}" for k in (1, 2, 3)]
    assert all(p.cloud.n_layers == 10 for p in parts)
