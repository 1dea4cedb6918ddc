"""fabpore.graph.components labels as scipy's connected_components does."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from fabpore.graph import components


def _scipy(n, a, b):
    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)


@pytest.mark.parametrize("seed", range(12))
def test_random_graphs_match_scipy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3000))
    m = int(rng.integers(0, 2 * n))
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    k, lab = components(n, a, b)
    k2, lab2 = _scipy(n, a, b)
    assert k == k2
    np.testing.assert_array_equal(lab, lab2)


def test_cycles_of_a_permutation():
    rng = np.random.default_rng(7)
    nxt = rng.permutation(10_000)
    k, lab = components(len(nxt), np.arange(len(nxt)), nxt)
    # walking a cycle never leaves its label, and every cycle has one label
    assert (lab[nxt] == lab).all()
    k2, lab2 = _scipy(len(nxt), np.arange(len(nxt)), nxt)
    assert k == k2
    np.testing.assert_array_equal(lab, lab2)


def test_long_path_and_no_edges():
    n = 50_000
    order = np.random.default_rng(3).permutation(n)
    k, lab = components(n, order[:-1], order[1:])
    assert k == 1 and not lab.any()
    k, lab = components(4, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert k == 4 and lab.tolist() == [0, 1, 2, 3]
