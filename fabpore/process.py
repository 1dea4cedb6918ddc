"""Deterministic values and stochastic processes, sampled by Monte Carlo (paper Fig. 2).

A stochastic process is sampled by the inverse CDF: ``x = F⁻¹(u)`` with ``u ~ U(0, 1)``.
A process may be *restricted* to an interval ``[lo, hi]``: ``u`` is then drawn in
``(F(lo), F(hi))``, which samples the process conditioned on the interval. Radii use
``lo = 0`` (r > 0, DESIGN.md), point counts ``lo = 2.5`` (n ≥ 3 after rounding).

Random streams come from :func:`stream`: ``numpy.random.SeedSequence(seed,
spawn_key=(realization, *path))`` with PCG64, so a ``(seed, realization)`` pair gives the
same numbers on every machine and different realizations (the paper's *t*) are
independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def stream(seed: int, realization: int, *path: int) -> np.random.Generator:
    """An independent, reproducible random generator for one use.

    Parameters
    ----------
    seed, realization
        The design's seed and realization (the paper's *t*).
    *path
        Small non-negative integers naming the use (part, cloud set, quantity, …), so
        that every quantity has its own stream and adding one never shifts another.
    """
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(realization, *path))
    return np.random.Generator(np.random.PCG64(ss))


def open_uniform(rng: np.random.Generator, size: int) -> np.ndarray:
    """(size,) float64 uniform on the open interval (0, 1): never exactly 0 or 1."""
    return rng.random(size) + 2.0**-54


class _Uniform:
    """U[loc, loc + scale] with the arithmetic of ``scipy.stats.uniform`` (bit for bit).

    The two laws the paper uses are written out so that reading a design does not import
    ``scipy.stats`` (≈ 0.4 s, most of a small job's start-up).
    """

    def __init__(self, loc: float, scale: float) -> None:
        self.loc, self.scale = loc, scale

    def cdf(self, x: Any) -> np.ndarray:
        return np.clip((np.asarray(x, dtype=np.float64) - self.loc) / self.scale, 0.0, 1.0)

    def ppf(self, q: Any) -> np.ndarray:
        return np.asarray(q, dtype=np.float64) * self.scale + self.loc


class _Normal:
    """N(loc, scale²) with the arithmetic of ``scipy.stats.norm`` (bit for bit)."""

    def __init__(self, loc: float, scale: float) -> None:
        self.loc, self.scale = loc, scale

    def cdf(self, x: Any) -> np.ndarray:
        from scipy.special import ndtr

        return ndtr((np.asarray(x, dtype=np.float64) - self.loc) / self.scale)

    def ppf(self, q: Any) -> np.ndarray:
        from scipy.special import ndtri

        return ndtri(np.asarray(q, dtype=np.float64)) * self.scale + self.loc


@dataclass(frozen=True)
class Constant:
    """A deterministic value (paper Eq. 1)."""

    value: float

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) float64 filled with the value."""
        return np.full(size, float(self.value))

    def nominal_range(self) -> tuple[float, float]:
        """The value twice: a constant's range is a point."""
        return (float(self.value), float(self.value))

    @property
    def stochastic(self) -> bool:
        return False


@dataclass(frozen=True)
class Process:
    """A continuous stochastic process, sampled by inverse CDF and optionally restricted.

    Attributes
    ----------
    kind : str
        ``"uniform"``, ``"normal"`` or ``"scipy"``.
    params : tuple of (str, float)
        The distribution's parameters as written in the design (a/b, mu/sigma, or the
        scipy shape parameters with loc/scale).
    name : str
        The ``scipy.stats`` distribution name (``"uniform"``/``"norm"`` for the built-in kinds).
    lo, hi : float
        Restriction of the support; ``-inf``/``inf`` when unrestricted.
    """

    kind: str
    params: tuple[tuple[str, float], ...]
    name: str
    lo: float = -math.inf
    hi: float = math.inf
    _frozen: Any = field(default=None, compare=False, repr=False)

    @staticmethod
    def make(kind: str, params: dict[str, float], name: str | None = None) -> Process:
        """Build a process; raises ``ValueError``/``TypeError`` on invalid parameters."""
        frozen: Any
        if kind == "uniform":
            a, b = params["a"], params["b"]
            frozen = _Uniform(a, b - a)
            dist = "uniform"
        elif kind == "normal":
            frozen = _Normal(params["mu"], params["sigma"])
            dist = "norm"
        else:
            import scipy.stats as st

            assert name is not None
            frozen = getattr(st, name)(**params)
            dist = name
        proc = Process(kind, tuple(sorted(params.items())), dist)
        object.__setattr__(proc, "_frozen", frozen)
        return proc

    @property
    def dist(self) -> Any:
        """The frozen ``scipy.stats`` distribution (unrestricted)."""
        if self._frozen is None:
            p = Process.make(self.kind, dict(self.params), self.name)
            object.__setattr__(self, "_frozen", p._frozen)
        return self._frozen

    @property
    def stochastic(self) -> bool:
        return True

    def restricted(self, lo: float = -math.inf, hi: float = math.inf) -> Process:
        """The same process conditioned on ``[max(lo, self.lo), min(hi, self.hi)]``."""
        p = Process(self.kind, self.params, self.name, max(lo, self.lo), min(hi, self.hi))
        object.__setattr__(p, "_frozen", self._frozen)
        return p

    def cdf_bounds(self) -> tuple[float, float]:
        """``(F(lo), F(hi))`` of the restriction."""
        d = self.dist
        flo = float(d.cdf(self.lo)) if math.isfinite(self.lo) else 0.0
        fhi = float(d.cdf(self.hi)) if math.isfinite(self.hi) else 1.0
        return flo, fhi

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) float64 Monte Carlo draws: ``F⁻¹(F(lo) + u (F(hi) − F(lo)))``."""
        flo, fhi = self.cdf_bounds()
        u = open_uniform(rng, size)
        x = np.asarray(self.dist.ppf(flo + u * (fhi - flo)), dtype=np.float64)
        # the inverse CDF can round onto the bound; the restriction is closed on both sides
        return np.clip(x, self.lo, self.hi)

    def nominal_range(self) -> tuple[float, float]:
        """The range a designer means: [a, b]; μ ± 2σ; the central 95 % otherwise.

        Clipped to the restriction.
        """
        if self.kind == "uniform":
            p = dict(self.params)
            lo, hi = p["a"], p["b"]
        elif self.kind == "normal":
            p = dict(self.params)
            lo, hi = p["mu"] - 2 * p["sigma"], p["mu"] + 2 * p["sigma"]
        else:
            lo, hi = (float(v) for v in self.dist.ppf([0.025, 0.975]))
        return max(lo, self.lo), min(hi, self.hi)


Value = Constant | Process
