"""Layered point clouds (the paper's LPC(t)) and the processes that make them.

A :class:`LayeredCloud` is a stack of layers ``(z_j, xy_j)`` with ascending ``z``.
:func:`generate_set` realises one ``[[cloud]]`` set of a design: the circle of Eq. 1/2 or
the polygon formulation of §3.1, with the §4 extensions (stochastic heights and point
counts). The union of sets is augmentation (Fig. 1c).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fabpore.process import Constant, Process, stream

if TYPE_CHECKING:
    from fabpore.design import CloudSpec

# Stream ids: each random quantity of a set gets its own stream (process.stream path).
_S_HEIGHTS, _S_COUNTS, _S_RADII = 0, 1, 2


@dataclass(frozen=True, eq=False)
class LayeredCloud:
    """A layered point cloud.

    Attributes
    ----------
    z : (p,) float64
        Layer heights, strictly ascending.
    xy : tuple of (n_j, 2) float64
        The points of each layer.
    """

    z: np.ndarray
    xy: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        if len(self.z) != len(self.xy):
            raise ValueError("one xy array per layer height is required")
        if len(self.z) > 1 and not np.all(np.diff(self.z) > 0):
            raise ValueError("layer heights must be strictly ascending")

    @property
    def n_layers(self) -> int:
        """Number of layers p."""
        return len(self.z)

    @property
    def counts(self) -> np.ndarray:
        """(p,) int64: points per layer."""
        return np.array([len(a) for a in self.xy], dtype=np.int64)

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64: every point, layer by layer."""
        if not self.xy:
            return np.zeros((0, 3))
        xy = np.concatenate(self.xy)
        z = np.repeat(self.z, self.counts)
        return np.column_stack([xy, z])

    @property
    def layer_index(self) -> np.ndarray:
        """(N,) int64: the layer of each point of :attr:`points`."""
        return np.repeat(np.arange(self.n_layers), self.counts)

    def __len__(self) -> int:
        return int(self.counts.sum())

    def union(self, other: LayeredCloud) -> LayeredCloud:
        """Augmentation: layers at the same height are merged, the others interleaved."""
        merged: dict[float, list[np.ndarray]] = {}
        for cloud in (self, other):
            for z, xy in zip(cloud.z, cloud.xy, strict=True):
                merged.setdefault(float(z), []).append(xy)
        zs = sorted(merged)
        return LayeredCloud(np.array(zs), tuple(np.concatenate(merged[z]) for z in zs))


def circle_layer(center: tuple[float, float], radii: np.ndarray) -> np.ndarray:
    """Points of Eq. 1/2 on one layer: θᵢ = 2πi/n, (x, y) = centre + rᵢ(cos θᵢ, sin θᵢ).

    Parameters
    ----------
    center : (2,) float
        (x_c, y_c).
    radii : (n,) float64
        rᵢ for i = 0 … n−1.

    Returns
    -------
    (n, 2) float64
    """
    n = len(radii)
    theta = 2.0 * np.pi * np.arange(n) / n
    return np.column_stack([center[0] + radii * np.cos(theta), center[1] + radii * np.sin(theta)])


def polygon_layer(vertices: np.ndarray, n: int, offsets: np.ndarray | None = None) -> np.ndarray:
    """Points of the polygon formulation (§3.1): n points per edge at uᵢ = iΔu, nΔu = 1.

    Edge k runs from vertex k to vertex k+1 (cyclically); its points are
    ``v_k (1 − uᵢ) + v_{k+1} uᵢ`` for i = 0 … n−1, so each vertex appears once.

    Parameters
    ----------
    vertices : (v, 2) float64
        Polygon vertices, v ≥ 3, either orientation.
    n : int
        Points per edge.
    offsets : (v·n,) float64, optional
        Displacement of each point along its edge's outward unit normal (mm).

    Returns
    -------
    (v·n, 2) float64
    """
    v0 = np.asarray(vertices, dtype=np.float64)
    v1 = np.roll(v0, -1, axis=0)
    u = np.arange(n) / n
    pts = v0[:, None, :] * (1.0 - u)[None, :, None] + v1[:, None, :] * u[None, :, None]
    pts = pts.reshape(-1, 2)
    if offsets is not None:
        edge = v1 - v0
        normal = np.column_stack([edge[:, 1], -edge[:, 0]])  # right-hand normal
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        x, y = v0[:, 0], v0[:, 1]
        signed_area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if signed_area < 0:  # clockwise: the right-hand normal points inward
            normal = -normal
        pts = pts + np.repeat(normal, n, axis=0) * np.asarray(offsets)[:, None]
    return pts


def _sample_counts(spec: CloudSpec, rng: np.random.Generator, p: int) -> np.ndarray:
    if isinstance(spec.n, Constant):
        return np.full(p, int(spec.n.value), dtype=np.int64)
    draws = spec.n.restricted(lo=2.5).sample(rng, p)
    return np.maximum(np.rint(draws).astype(np.int64), 3)


def _sample_heights(spec: CloudSpec, rng: np.random.Generator) -> np.ndarray:
    z = np.asarray(spec.heights, dtype=np.float64)
    if spec.height_jitter is None:
        return z
    if len(z) == 1:
        return z + spec.height_jitter.sample(rng, 1)
    # keep the order. A uniform jitter narrower than the smallest step (checked when the
    # design is read) cannot swap layers; any other process is restricted to less than
    # half the smallest step on either side.
    jitter = spec.height_jitter
    if isinstance(jitter, Process) and jitter.kind != "uniform":
        half = 0.5 * float(np.min(np.diff(z))) * (1.0 - 1e-9)
        jitter = jitter.restricted(-half, half)
    return z + jitter.sample(rng, len(z))


def generate_set(
    spec: CloudSpec, *, seed: int, realization: int, path: tuple[int, ...]
) -> LayeredCloud:
    """Realise one ``[[cloud]]`` set.

    Parameters
    ----------
    spec
        The validated set.
    seed, realization
        Select the random stream (the paper's *t* is the realization).
    path
        Stream path of this set (part index, set index), see :func:`fabpore.process.stream`.
    """
    z = _sample_heights(spec, stream(seed, realization, *path, _S_HEIGHTS))
    counts = _sample_counts(spec, stream(seed, realization, *path, _S_COUNTS), len(z))
    rng = stream(seed, realization, *path, _S_RADII)
    layers = []
    for n in counts:
        if spec.shape == "circle":
            assert spec.radius is not None
            radius = spec.radius
            if isinstance(radius, Process):
                radius = radius.restricted(lo=0.0)
            layers.append(circle_layer(spec.center, radius.sample(rng, int(n))))
        else:
            assert spec.vertices is not None
            verts = np.asarray(spec.vertices, dtype=np.float64)
            off = None if spec.offset is None else spec.offset.sample(rng, len(verts) * int(n))
            layers.append(polygon_layer(verts, int(n), off))
    return LayeredCloud(z, tuple(layers))


def chord_factor(n: int) -> float:
    """cos(2π/n): how far inward a solid through radius-r points may reach, as a fraction of r.

    The polygon through n points on a circle of radius r sags to r·cos(π/n) between
    neighbours; the alpha complex at α_cover also joins points two angular steps apart
    when the point between them lies farther out, which sags to r·cos(2π/n). Measured over
    100 realizations of fig6, no solid reached farther in.
    """
    return math.cos(2.0 * math.pi / n)
