"""Signed areas of many closed polylines at once (the shoelace formula, vectorised).

Used by the slicer (rings chained from boundary-face segments) and the toolpath offsets
(Clipper's paths): both hold thousands of rings per layer, where a Python loop per ring costs
more than the arithmetic.
"""

from __future__ import annotations

import numpy as np

__all__ = ["signed_areas"]


def signed_areas(xy: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Signed area of each closed polyline, counter-clockwise positive.

    Parameters
    ----------
    xy : (n, 2) float64
        The vertices of every polyline, one after the other, each polyline's last vertex
        joined back to its first (not repeated).
    counts : (p,) int
        Vertices of each polyline, summing to n; a count of 0 gives an area of 0.

    Returns
    -------
    (p,) float64
        mm² when *xy* is in mm. Each polyline is taken relative to its first vertex, so
        far-off coordinates cost no precision.

    Examples
    --------
    >>> sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    >>> signed_areas(np.vstack([sq, sq[::-1]]), np.array([4, 4]))
    array([ 4., -4.])
    """
    counts = np.asarray(counts, dtype=np.int64)
    out = np.zeros(len(counts))
    live = counts > 0
    if not live.any():
        return out
    cnt = counts[live]
    starts = np.cumsum(cnt) - cnt
    rel = xy - np.repeat(xy[starts], cnt, axis=0)
    nxt = np.arange(1, len(rel) + 1)
    nxt[starts + cnt - 1] = starts
    cross = rel[:, 0] * rel[nxt, 1] - rel[nxt, 0] * rel[:, 1]
    out[live] = np.add.reduceat(cross, starts) / 2.0
    return out
