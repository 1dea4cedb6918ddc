"""Connected components of graphs given as edge arrays, in numpy alone.

:func:`components` labels exactly as ``scipy.sparse.csgraph.connected_components`` does
(components numbered in the order of their smallest node), so it can stand in for it where
importing ``scipy.sparse`` (≈ 0.12 s, most of what ``fabpore gcode`` would import from scipy)
costs more than the graph: the slicer's rings and edge groups, a few hundred thousand edges at
most, and the mesh repair's fans (:mod:`fabpore.topology` below
``NUMPY_GRAPH_MAX_EDGES``). The metrics keep scipy's C implementation for their millions of
edges.

The method is hooking and pointer jumping (Shiloach–Vishkin style): every edge whose ends have
different roots hangs the larger root under the smaller one, then every node jumps to its
root; a few rounds suffice. The root of a component is its smallest node.
"""

from __future__ import annotations

import numpy as np

__all__ = ["components"]


def components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph on *n* nodes with edges (a[i], b[i]).

    Parameters
    ----------
    n : int
        Number of nodes, 0 … n − 1.
    a, b : (E,) int
        Edge ends (self-loops and repeated edges allowed).

    Returns
    -------
    count : int
    labels : (n,) int64
        Component of each node, numbered by increasing smallest node.

    Examples
    --------
    >>> components(5, np.array([3, 0]), np.array([4, 1]))
    (3, array([0, 0, 1, 2, 2]))
    """
    parent = np.arange(n, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    while len(a):
        ra, rb = parent[a], parent[b]
        live = ra != rb
        if not live.any():
            break
        a, b, ra, rb = a[live], b[live], ra[live], rb[live]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:  # jump to the roots
            up = parent[parent]
            if np.array_equal(up, parent):
                break
            parent = up
    roots, labels = np.unique(parent, return_inverse=True)
    return len(roots), labels.reshape(-1).astype(np.int64)
