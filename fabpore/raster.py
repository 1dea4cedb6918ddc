"""Regions rasterised at the centres of a square grid: which cells a layer's area covers.

A region is given as closed rings (a Clipper region's paths, or a shapely geometry's rings)
that do not cross one another: outer boundaries and holes, nested. A cell is inside when
its centre is (the even-odd rule over all the rings), as :func:`fabpore.metrics.voxelize`
counts a voxel inside the solid when its centre is. Scanlines along x: every ring edge is
cut with the grid's rows it spans, and each crossing flips the cells to its right, through
a difference array, so the cost follows the crossings, not the cells.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["covered", "fill"]


def fill(
    rings: Sequence[np.ndarray], origin: np.ndarray, h: float, shape: tuple[int, int]
) -> np.ndarray:
    """The cells of a grid whose centres lie in the region bounded by *rings*.

    Parameters
    ----------
    rings : sequence of (k, 2) float64
        Closed rings (the last vertex joins the first; a repeated first vertex is harmless),
        not crossing one another; orientation does not matter.
    origin : (2,) float64
        The centre of cell (0, 0), mm.
    h
        The cells' size, mm.
    shape : (nx, ny)

    Returns
    -------
    (nx, ny) bool
        Cell (i, j) has its centre at ``origin + (i h, j h)``.
    """
    nx, ny = shape
    rings = [r for r in rings if len(r) >= 3]
    if not rings or nx <= 0 or ny <= 0:
        return np.zeros((max(nx, 0), max(ny, 0)), dtype=bool)
    a = np.concatenate(rings)
    nxt = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    # grid units: the cell centres at integers
    u0 = (a - origin) / h
    u1 = (nxt - origin) / h
    y0, y1 = u0[:, 1], u1[:, 1]
    lo = np.ceil(np.minimum(y0, y1))  # rows with min ≤ y < max: a vertex on a row counts once
    hi = np.ceil(np.maximum(y0, y1)) - 1
    lo = np.clip(lo, 0, ny).astype(np.int64)
    hi = np.clip(hi, -1, ny - 1).astype(np.int64)
    count = np.maximum(hi - lo + 1, 0)
    edges = np.flatnonzero(count)
    diff = np.zeros((nx + 1) * ny, dtype=np.int64)
    if len(edges):
        c = count[edges]
        e = np.repeat(edges, c)
        row = lo[e] + np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        t = (row - y0[e]) / (y1[e] - y0[e])
        x = u0[e, 0] + t * (u1[e, 0] - u0[e, 0])
        col = np.clip(np.ceil(x), 0, nx).astype(np.int64)  # cells i ≥ x are right of it
        diff += np.bincount(col * ny + row, minlength=(nx + 1) * ny)
    return (np.cumsum(diff.reshape(nx + 1, ny), axis=0)[:nx] & 1).astype(bool)


def covered(
    rings: Sequence[np.ndarray],
    origin: np.ndarray,
    h: float,
    shape: tuple[int, int],
    k: int = 3,
) -> np.ndarray:
    """The share of each cell the region covers, (nx, ny) float64, from *k* × *k* samples
    a cell (:func:`fill` on a grid *k* times finer, its samples at the centres of the cell's
    *k* × *k* sub-cells).

    A cell half covered or more is the region's by area, where :func:`fill` asks its centre
    alone: a notch narrower than the cell (where two beads' round ends meet) no longer
    makes a hole of a whole cell.
    """
    nx, ny = shape
    fine = fill(rings, np.asarray(origin, dtype=np.float64) - h * (k - 1) / (2 * k), h / k,
                (k * nx, k * ny))  # fmt: skip
    return fine.reshape(nx, k, ny, k).sum(axis=(1, 3)) / (k * k)
