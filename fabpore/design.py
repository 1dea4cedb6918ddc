"""Design files: TOML parsed into frozen, validated objects.

Every value is checked where it is read; an error names the file, the dotted key
(``cloud.0.radius.b``, the same spelling ``fabpore sweep --vary`` uses) and the value.
Unknown keys are errors, never silently ignored. The schema is DESIGN.md's.

Examples
--------
>>> from fabpore.design import load_design
>>> d = load_design("fig3a")
>>> [p.name for p in d.parts()]
['fig3a']
>>> d.cloud(realization=1).points.shape
(500, 3)
"""

from __future__ import annotations

import copy
import itertools
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fabpore import resources
from fabpore.cloud import LayeredCloud, chord_factor, generate_set
from fabpore.constants import DESIGN_MAX_LAYERS, DESIGN_MAX_POINTS
from fabpore.errors import DesignError
from fabpore.printspec import (
    ADHESION_MAX_MM,
    ELEPHANT_FOOT_MAX_MM,
    MIN_LAYER_TIME_MAX,
    SKIRT_MAX_LOOPS,
    SLICERS,
    TRAVELS,
    Pause,
    PrintSpec,
    pause_message_problem,
)
from fabpore.process import Constant, Process, Value

HullKind = Literal["convex", "concave"]


@dataclass(frozen=True)
class AlphaScale:
    """α = scale × the automatic α (α_cover)."""

    scale: float


@dataclass(frozen=True)
class HullSpec:
    """``[hull]``: which solid to build and with which α (mm, "auto" or a scale of auto)."""

    kind: HullKind = "concave"
    alpha: Literal["auto"] | float | AlphaScale = "auto"


@dataclass(frozen=True)
class CloudSpec:
    """One validated ``[[cloud]]`` set."""

    shape: Literal["circle", "polygon"]
    center: tuple[float, float]
    n: Value
    heights: tuple[float, ...]
    radius: Value | None = None
    vertices: tuple[tuple[float, float], ...] | None = None
    offset: Value | None = None
    height_jitter: Value | None = None

    @property
    def stochastic(self) -> bool:
        """True when any quantity of the set is drawn from a process."""
        vals = (self.n, self.radius, self.offset, self.height_jitter)
        return any(isinstance(v, Process) for v in vals)


@dataclass(frozen=True)
class CascadeSpec:
    """``[cascade]`` (paper Fig. 6/7): one part per radius interval, in the given order."""

    intervals: tuple[tuple[float, float], ...]
    clearance: float = 0.0


@dataclass(frozen=True)
class Envelope:
    """The volume a part's porosity is measured against.

    ``"annulus"``: between the smallest and largest nominal radius over the height range
    (circle designs with stochastic radii); ``"convex"``: the convex hull of the points.
    """

    kind: Literal["annulus", "convex"]
    center: tuple[float, float]
    r_inner: float
    r_outer: float
    z0: float
    z1: float

    def volume(self, points: np.ndarray | None = None) -> float:
        """Envelope volume in mm³; *points* (N, 3) are needed for a convex envelope."""
        if self.kind == "annulus":
            return math.pi * (self.r_outer**2 - self.r_inner**2) * (self.z1 - self.z0)
        if points is None:
            raise ValueError("a convex envelope needs the points")
        from scipy.spatial import ConvexHull

        return float(ConvexHull(points).volume)


@dataclass(frozen=True, eq=False)
class Part:
    """One solid to build: a cascade has several, any other design one."""

    name: str
    index: int
    cloud: LayeredCloud
    hull: HullSpec
    envelope: Envelope
    clearance: float | None = None


@dataclass(frozen=True, eq=False)
class Design:
    """A validated design. Build clouds with :meth:`cloud` and :meth:`parts`."""

    name: str
    seed: int
    realization: int
    clouds: tuple[CloudSpec, ...]
    hull: HullSpec
    cascade: CascadeSpec | None
    print: PrintSpec
    source: str
    raw: dict[str, Any]
    description: str = ""

    def parts(self, realization: int | None = None, seed: int | None = None) -> tuple[Part, ...]:
        """Realise the design's parts: one per cascade interval, else one.

        Parameters
        ----------
        realization, seed
            Override the design's values (the paper's *t*, and the seed).
        """
        t = self.realization if realization is None else _check_index(realization, "realization")
        s = self.seed if seed is None else _check_index(seed, "seed")
        if self.cascade is None:
            cloud = None
            for k, spec in enumerate(self.clouds):
                c = generate_set(spec, seed=s, realization=t, path=(0, k))
                cloud = c if cloud is None else cloud.union(c)
            assert cloud is not None
            env = _envelope(self.clouds, cloud)
            return (Part(self.name, 1, cloud, self.hull, env),)
        return tuple(self._cascade_parts(s, t))

    def cloud(self, realization: int | None = None, seed: int | None = None) -> LayeredCloud:
        """The design's whole cloud (the union of its parts), see :meth:`parts`."""
        parts = self.parts(realization=realization, seed=seed)
        cloud = parts[0].cloud
        for p in parts[1:]:
            cloud = cloud.union(p.cloud)
        return cloud

    def _cascade_parts(self, seed: int, t: int) -> list[Part]:
        assert self.cascade is not None
        spec = self.clouds[0]
        assert isinstance(spec.radius, Process)
        out = []
        for k, (lo, hi) in enumerate(self.cascade.intervals):
            path = (k + 1, 0)
            assert isinstance(spec.n, Constant)  # a fixed count, checked when the design was read
            n = int(spec.n.value)
            lo_s, hi_s = _cascade_bounds(self.cascade, k, chord_factor(n))
            part_spec = replace(spec, radius=_cascade_radius(spec.radius, lo_s, hi_s))
            cloud = generate_set(part_spec, seed=seed, realization=t, path=path)
            env = Envelope("annulus", spec.center, lo, hi, float(cloud.z[0]), float(cloud.z[-1]))
            name = f"{self.name}-{k + 1}"
            out.append(Part(name, k + 1, cloud, self.hull, env, self.cascade.clearance))
        return out


def _check_index(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise DesignError(what, f"must be an integer ≥ 0, got {v!r}")
    return v


def _cascade_bounds(cascade: CascadeSpec, k: int, cos_f: float) -> tuple[float, float]:
    """Sampling interval of part *k*, shrunk so that neighbours keep the clearance.

    The inner neighbour's solid lies within its largest point radius; the outer part's
    solid through points of radius ≥ r reaches in to r·cos(2π/n) (see
    :func:`fabpore.cloud.chord_factor`).
    Where the gap between them is below the clearance c, each side gives up half.
    """
    lo, hi = cascade.intervals[k]
    c = cascade.clearance
    for j, (lo2, hi2) in enumerate(cascade.intervals):
        if j == k:
            continue
        if hi2 <= lo and not any(hi2 < l3 < lo for l3, _ in cascade.intervals):
            gap = lo * cos_f - hi2  # k is the outer neighbour of j
            if gap < c:
                lo = (lo * cos_f + (c - gap) / 2) / cos_f
        if lo2 >= hi and not any(hi < h3 < lo2 for _, h3 in cascade.intervals):
            gap = lo2 * cos_f - hi  # k is the inner neighbour of j
            if gap < c:
                hi = hi - (c - gap) / 2
    return lo, hi


def _cascade_radius(template: Process, lo: float, hi: float) -> Process:
    if template.kind == "uniform":
        return Process.make("uniform", {"a": lo, "b": hi})
    return template.restricted(lo, hi)


def _envelope(specs: tuple[CloudSpec, ...], cloud: LayeredCloud) -> Envelope:
    z0, z1 = float(cloud.z[0]), float(cloud.z[-1])
    centers = {s.center for s in specs}
    circles = all(s.shape == "circle" for s in specs)
    if circles and len(centers) == 1 and any(isinstance(s.radius, Process) for s in specs):
        ranges = [s.radius.nominal_range() for s in specs if s.radius is not None]
        r_in = max(0.0, min(r[0] for r in ranges))
        r_out = max(r[1] for r in ranges)
        return Envelope("annulus", next(iter(centers)), r_in, r_out, z0, z1)
    c = cloud.points[:, :2].mean(axis=0)
    return Envelope("convex", (float(c[0]), float(c[1])), 0.0, 0.0, z0, z1)


# ---------------------------------------------------------------------------------------
# Parsing


class _Reader:
    """Reads values out of the raw mapping, raising DesignError(file: key, what)."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, what: str) -> DesignError:
        return DesignError(f"{self.source}: {key}" if key else self.source, what)

    def table(
        self,
        raw: Any,
        key: str,
        allowed: set[str],
        required: frozenset[str] | set[str] = frozenset(),
    ):
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {_show(raw)}")
        for k in raw:
            if k not in allowed:
                ok = ", ".join(sorted(allowed))
                raise self.fail(_join(key, k), f"unknown key (valid here: {ok})")
        for k in sorted(required):
            if k not in raw:
                raise self.fail(_join(key, k), "missing")
        return raw

    def number(
        self,
        v: Any,
        key: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(key, f"must be a number, got {_show(v)}")
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(key, f"must be finite, got {v!r}")
        if gt is not None and not x > gt:
            raise self.fail(key, f"must be > {gt:g}, got {v!r}")
        if ge is not None and not x >= ge:
            raise self.fail(key, f"must be ≥ {ge:g}, got {v!r}")
        if le is not None and not x <= le:
            raise self.fail(key, f"must be ≤ {le:g}, got {v!r}")
        return x

    def integer(self, v: Any, key: str, *, ge: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer, got {_show(v)}")
        if v < ge:
            raise self.fail(key, f"must be ≥ {ge}, got {v!r}")
        return v

    def boolean(self, v: Any, key: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(key, f"must be true or false, got {_show(v)}")
        return v

    def string(self, v: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def pair(self, v: Any, key: str) -> tuple[float, float]:
        if not isinstance(v, list) or len(v) != 2:
            raise self.fail(key, f"must be a list of 2 numbers, got {_show(v)}")
        return (self.number(v[0], f"{key}.0"), self.number(v[1], f"{key}.1"))

    def process(self, v: Any, key: str) -> Process:
        if not isinstance(v, dict):
            raise self.fail(key, f"must be a table, got {_show(v)}")
        if "process" not in v:
            raise self.fail(f"{key}.process", "missing (uniform, normal or scipy)")
        kind = self.string(v["process"], f"{key}.process", ("uniform", "normal", "scipy"))
        if kind == "uniform":
            self.table(v, key, {"process", "a", "b"}, {"a", "b"})
            a = self.number(v["a"], f"{key}.a")
            b = self.number(v["b"], f"{key}.b")
            if not a < b:
                raise self.fail(
                    f"{key}.b",
                    f"must be greater than a (a = {a:g}, b = {b:g}); "
                    "for a fixed value write a number instead of a process",
                )
            return Process.make("uniform", {"a": a, "b": b})
        if kind == "normal":
            self.table(v, key, {"process", "mu", "sigma"}, {"mu", "sigma"})
            mu = self.number(v["mu"], f"{key}.mu")
            sigma = self.number(v["sigma"], f"{key}.sigma", gt=0.0)
            return Process.make("normal", {"mu": mu, "sigma": sigma})
        return self._scipy(v, key)

    def _scipy(self, v: dict[str, Any], key: str) -> Process:
        import scipy.stats as st

        if "name" not in v:
            raise self.fail(f"{key}.name", "missing: the scipy.stats distribution's name")
        name = self.string(v["name"], f"{key}.name")
        dist = getattr(st, name, None)
        if not isinstance(dist, st.rv_continuous):
            raise self.fail(f"{key}.name", f"{name!r} is not a continuous scipy.stats distribution")
        shapes = [p.strip() for p in (dist.shapes or "").split(",") if p.strip()]
        self.table(v, key, {"process", "name", "loc", "scale", *shapes}, {"process", "name"})
        for shape in shapes:
            if shape not in v:
                raise self.fail(
                    f"{key}.{shape}", f"missing: a shape parameter of scipy.stats.{name}"
                )
        params = {}
        for k, x in v.items():
            if k in ("process", "name"):
                continue
            params[k] = self.number(x, f"{key}.{k}")
        try:
            proc = Process.make("scipy", params, name)
            probe = proc.dist.ppf([0.1, 0.5, 0.9])
        except (TypeError, ValueError) as e:
            raise self.fail(key, f"invalid parameters for scipy.stats.{name}: {e}") from e
        if not np.all(np.isfinite(probe)):
            raise self.fail(key, f"invalid parameters for scipy.stats.{name}: {params}")
        return proc

    def value(self, v: Any, key: str, *, gt: float | None = None) -> Value:
        if isinstance(v, dict):
            return self.process(v, key)
        return Constant(self.number(v, key, gt=gt))


def _join(key: str, k: str | int) -> str:
    return f"{key}.{k}" if key else str(k)


def _show(v: Any) -> str:
    kind = {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(type(v))
    return f"{kind} {v!r}" if kind else repr(v)


def _parse_heights(r: _Reader, v: Any, key: str) -> tuple[float, ...]:
    if isinstance(v, dict):
        r.table(v, key, {"start", "step", "count"}, {"start", "step", "count"})
        start = r.number(v["start"], f"{key}.start")
        step = r.number(v["step"], f"{key}.step", gt=0.0)
        count = r.integer(v["count"], f"{key}.count", ge=1)
        if count > DESIGN_MAX_LAYERS:
            raise r.fail(f"{key}.count", f"at most {DESIGN_MAX_LAYERS:,} layers, got {count:,}")
        return tuple(float(x) for x in start + step * np.arange(count))
    if not isinstance(v, list):
        raise r.fail(key, f"must be a list of heights or {{start, step, count}}, got {_show(v)}")
    if not v:
        raise r.fail(key, "must hold at least one height")
    hs = tuple(r.number(x, f"{key}.{i}") for i, x in enumerate(v))
    for i in range(1, len(hs)):
        if not hs[i] > hs[i - 1]:
            raise r.fail(
                f"{key}.{i}", f"heights must be strictly ascending: {hs[i - 1]:g} then {hs[i]:g}"
            )
    return hs


def _parse_n(r: _Reader, v: Any, key: str) -> Value:
    if isinstance(v, dict):
        proc = r.process(v, key)
        lo, hi = proc.restricted(lo=2.5).cdf_bounds()
        if not hi - lo > 1e-9:
            raise r.fail(key, "the process gives no point count ≥ 3")
        return proc
    return Constant(float(r.integer(v, key, ge=3)))


def _parse_cloud(r: _Reader, v: Any, key: str) -> CloudSpec:
    allowed = {"shape", "center", "n", "radius", "vertices", "offset", "heights", "height_jitter"}
    r.table(v, key, allowed, {"n", "heights"})
    shape = r.string(v.get("shape", "circle"), f"{key}.shape", ("circle", "polygon"))
    center = r.pair(v["center"], f"{key}.center") if "center" in v else (0.0, 0.0)
    n = _parse_n(r, v["n"], f"{key}.n")
    heights = _parse_heights(r, v["heights"], f"{key}.heights")
    jitter = None
    if "height_jitter" in v:
        jitter = r.value(v["height_jitter"], f"{key}.height_jitter")
        if isinstance(jitter, Process) and jitter.kind == "uniform" and len(heights) > 1:
            p = dict(jitter.params)
            gap = min(b - a for a, b in itertools.pairwise(heights))
            if p["b"] - p["a"] >= gap:
                raise r.fail(
                    f"{key}.height_jitter",
                    f"range b − a = {p['b'] - p['a']:g} must be smaller than the smallest "
                    f"height step {gap:g}, or the layers could change order",
                )
    if shape == "circle":
        for bad in ("vertices", "offset"):
            if bad in v:
                raise r.fail(f"{key}.{bad}", 'only valid for shape = "polygon"')
        if "radius" not in v:
            raise r.fail(f"{key}.radius", "missing (a number or a process)")
        radius = r.value(v["radius"], f"{key}.radius", gt=0.0)
        if isinstance(radius, Process):
            f0 = radius.restricted().dist.cdf(0.0)
            if f0 > 0.5:
                raise r.fail(
                    f"{key}.radius",
                    f"the process puts {f0:.0%} of its radii at r ≤ 0 (more than half); "
                    "radii must be positive",
                )
        return CloudSpec("circle", center, n, heights, radius=radius, height_jitter=jitter)
    if "radius" in v:
        raise r.fail(f"{key}.radius", 'only valid for shape = "circle"')
    if "vertices" not in v:
        raise r.fail(f"{key}.vertices", "missing (a list of ≥ 3 [x, y] vertices)")
    verts_raw = v["vertices"]
    if not isinstance(verts_raw, list) or len(verts_raw) < 3:
        raise r.fail(
            f"{key}.vertices", f"must be a list of ≥ 3 [x, y] vertices, got {_show(verts_raw)}"
        )
    verts = tuple(r.pair(p, f"{key}.vertices.{i}") for i, p in enumerate(verts_raw))
    arr = np.array(verts)
    area = 0.5 * abs(
        float(np.sum(arr[:, 0] * np.roll(arr[:, 1], -1) - np.roll(arr[:, 0], -1) * arr[:, 1]))
    )
    if area <= 0:
        raise r.fail(f"{key}.vertices", "the polygon has zero area")
    offset = r.value(v["offset"], f"{key}.offset") if "offset" in v else None
    return CloudSpec(
        "polygon", center, n, heights, vertices=verts, offset=offset, height_jitter=jitter
    )


def _parse_hull(r: _Reader, v: Any) -> HullSpec:
    r.table(v, "hull", {"kind", "alpha"})
    kind = r.string(v.get("kind", "concave"), "hull.kind", ("convex", "concave"))
    a = v.get("alpha", "auto")
    alpha: Literal["auto"] | float | AlphaScale
    if isinstance(a, str):
        if a != "auto":
            raise r.fail("hull.alpha", f'must be "auto", a number (mm) or {{scale = k}}; got {a!r}')
        alpha = "auto"
    elif isinstance(a, dict):
        r.table(a, "hull.alpha", {"scale"}, {"scale"})
        alpha = AlphaScale(r.number(a["scale"], "hull.alpha.scale", gt=0.0))
    else:
        alpha = r.number(a, "hull.alpha", gt=0.0)
    return HullSpec(kind, alpha)  # type: ignore[arg-type]


def _parse_cascade(r: _Reader, v: Any, clouds: tuple[CloudSpec, ...]) -> CascadeSpec:
    r.table(v, "cascade", {"intervals", "clearance"}, {"intervals"})
    iv = v["intervals"]
    if not isinstance(iv, list) or not iv:
        raise r.fail(
            "cascade.intervals", f"must be a non-empty list of [low, high], got {_show(iv)}"
        )
    intervals = []
    for i, pair in enumerate(iv):
        lo, hi = r.pair(pair, f"cascade.intervals.{i}")
        if not 0 < lo < hi:
            raise r.fail(
                f"cascade.intervals.{i}", f"must satisfy 0 < low < high, got [{lo:g}, {hi:g}]"
            )
        intervals.append((lo, hi))
    order = sorted(range(len(intervals)), key=lambda i: intervals[i][0])
    for a, b in itertools.pairwise(order):
        if intervals[b][0] < intervals[a][1]:
            raise r.fail(
                f"cascade.intervals.{b}",
                f"[{intervals[b][0]:g}, {intervals[b][1]:g}] overlaps "
                f"[{intervals[a][0]:g}, {intervals[a][1]:g}]",
            )
    clearance = r.number(v.get("clearance", 0.0), "cascade.clearance", ge=0.0)
    if len(clouds) != 1 or clouds[0].shape != "circle" or not isinstance(clouds[0].radius, Process):
        raise r.fail(
            "cascade",
            "needs exactly one [[cloud]] set, a circle whose radius is a process "
            "(each part draws its radii from that process on its own interval)",
        )
    if not isinstance(clouds[0].n, Constant) or clouds[0].n.value < 8:
        raise r.fail(
            "cloud.0.n",
            "a cascade needs a fixed point count n ≥ 8: the clearance between parts is "
            "guaranteed from the angular spacing 2π/n",
        )
    spec = CascadeSpec(tuple(intervals), clearance)
    template = clouds[0].radius
    for k, (lo, hi) in enumerate(intervals):
        lo_s, hi_s = _cascade_bounds(spec, k, chord_factor(int(clouds[0].n.value)))
        if not lo_s < hi_s:
            raise r.fail(
                "cascade.clearance",
                f"{clearance:g} mm leaves no room in interval {k} [{lo:g}, {hi:g}]",
            )
        if template.kind != "uniform":
            flo, fhi = template.restricted(lo_s, hi_s).cdf_bounds()
            if not fhi - flo > 1e-12:
                raise r.fail(
                    f"cascade.intervals.{k}", "the radius process has no mass in this interval"
                )
    return spec


def _parse_print(r: _Reader, v: Any) -> PrintSpec:
    keys = {f for f in PrintSpec.__dataclass_fields__}
    r.table(v, "print", keys)
    out: dict[str, Any] = {}
    for k in ("printer", "material"):
        if k in v:
            out[k] = r.string(v[k], f"print.{k}")
    for k in ("layer_height", "first_layer_height", "line_width"):
        if k in v:
            out[k] = r.number(v[k], f"print.{k}", gt=0.0, le=5.0)
    for k in ("perimeters", "top_layers", "bottom_layers"):
        if k in v:
            out[k] = r.integer(v[k], f"print.{k}", ge=0)
    if "infill" in v:
        out["infill"] = r.number(v["infill"], "print.infill", ge=0.0, le=1.0)
    if "infill_angle" in v:
        out["infill_angle"] = r.number(v["infill_angle"], "print.infill_angle")
    if "seam" in v:
        out["seam"] = r.string(v["seam"], "print.seam", ("aligned", "nearest", "random", "rear"))
    if "placement" in v:
        p = v["placement"]
        out["placement"] = (
            r.string(p, "print.placement", ("center", "design"))
            if isinstance(p, str)
            else r.pair(p, "print.placement")
        )
    if "slicer" in v:
        out["slicer"] = r.string(v["slicer"], "print.slicer", SLICERS)
    if "outer_first" in v:
        out["outer_first"] = r.boolean(v["outer_first"], "print.outer_first")
    if "travel" in v:
        out["travel"] = r.string(v["travel"], "print.travel", TRAVELS)
    if "skirt" in v:
        out["skirt"] = r.integer(v["skirt"], "print.skirt", ge=0)
        if out["skirt"] > SKIRT_MAX_LOOPS:
            raise r.fail("print.skirt", f"must be ≤ {SKIRT_MAX_LOOPS}, got {out['skirt']!r}")
    for k in ("skirt_distance", "brim"):
        if k in v:
            out[k] = r.number(v[k], f"print.{k}", ge=0.0, le=ADHESION_MAX_MM)
    if "overhang_speed" in v:
        out["overhang_speed"] = r.number(
            v["overhang_speed"], "print.overhang_speed", gt=0.0, le=1000.0
        )
    if "min_layer_time" in v:
        out["min_layer_time"] = r.number(
            v["min_layer_time"], "print.min_layer_time", ge=0.0, le=MIN_LAYER_TIME_MAX
        )
    if "elephant_foot" in v:
        out["elephant_foot"] = r.number(
            v["elephant_foot"], "print.elephant_foot", ge=0.0, le=ELEPHANT_FOOT_MAX_MM
        )
    if "min_print_speed" in v:
        out["min_print_speed"] = r.number(
            v["min_print_speed"], "print.min_print_speed", gt=0.0, le=1000.0
        )
    if "pause_at" in v:
        out["pause_at"] = _parse_pauses(r, v["pause_at"])
    return PrintSpec(**out)


def _parse_pauses(r: _Reader, v: Any) -> tuple[Pause, ...]:
    """``[print] pause_at``: a list of heights (mm) or of ``{z = …, message = "…"}`` or
    ``{layer = …, message = "…"}`` tables."""
    if not isinstance(v, list):
        raise r.fail("print.pause_at", f"must be a list of heights or tables, got {_show(v)}")
    out = []
    for k, item in enumerate(v):
        key = f"print.pause_at.{k}"
        if isinstance(item, dict):
            r.table(item, key, {"z", "layer", "message"})
            if ("z" in item) == ("layer" in item):
                raise r.fail(key, "needs z (mm) or layer (a layer's number), one of them")
            z = r.number(item["z"], f"{key}.z", gt=0.0) if "z" in item else None
            layer = r.integer(item["layer"], f"{key}.layer", ge=1) if "layer" in item else None
            message = r.string(item.get("message", ""), f"{key}.message")
            problem = pause_message_problem(message)
            if problem:
                raise r.fail(f"{key}.message", f"must be {problem}")
            out.append(Pause(z, message.strip(), layer))
        else:
            out.append(Pause(r.number(item, key, gt=0.0)))
    return tuple(out)


def design_from_mapping(raw: dict[str, Any], source: str, default_name: str = "design") -> Design:
    """Validate a parsed TOML mapping into a :class:`Design`.

    Parameters
    ----------
    raw
        The mapping as ``tomllib`` returns it (not modified).
    source
        How errors name the design (its file name).
    default_name
        The name when the mapping has none (the file's stem).
    """
    r = _Reader(source)
    r.table(
        raw,
        "",
        {"name", "description", "seed", "realization", "cloud", "hull", "cascade", "print"},
        {"cloud"},
    )
    name = r.string(raw.get("name", default_name), "name")
    if not name or any(ord(c) < 32 or ord(c) == 127 for c in name):
        # the name goes into file names and G-code comments: a newline there is a G-code line
        raise r.fail("name", f"must be one line of printable text, got {name!r}")
    description = r.string(raw.get("description", ""), "description")
    seed = r.integer(raw.get("seed", 0), "seed", ge=0)
    realization = r.integer(raw.get("realization", 0), "realization", ge=0)
    sets = raw["cloud"]
    if isinstance(sets, dict):
        sets = [sets]
    if not isinstance(sets, list) or not sets:
        raise r.fail("cloud", "must hold at least one [[cloud]] set")
    clouds = tuple(_parse_cloud(r, c, f"cloud.{i}") for i, c in enumerate(sets))
    total = sum(
        math.ceil(c.n.nominal_range()[1]) * (len(c.vertices) if c.vertices else 1) * len(c.heights)
        for c in clouds
    )
    if total > DESIGN_MAX_POINTS:
        raise r.fail(
            "cloud",
            f"{total:,} points (n × layers) is more than fabpore builds solids of "
            f"({DESIGN_MAX_POINTS:,})",
        )
    hull = _parse_hull(r, raw["hull"]) if "hull" in raw else HullSpec()
    cascade = _parse_cascade(r, raw["cascade"], clouds) if "cascade" in raw else None
    pr = _parse_print(r, raw["print"]) if "print" in raw else PrintSpec()
    return Design(
        name, seed, realization, clouds, hull, cascade, pr, source, copy.deepcopy(raw), description
    )


def load_design(path_or_name: str | Path) -> Design:
    """Load and validate a design from a ``.toml`` path or a built-in name.

    Raises
    ------
    DesignError
        When the file is not valid TOML or breaks the schema (exit 2 in the CLI).
    InputError
        When the file does not exist and no built-in design has that name.
    """
    path = resources.resolve("designs", path_or_name)
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise DesignError(path.name, f"not valid TOML: {e}") from e
    except UnicodeDecodeError as e:  # TOML is UTF-8
        raise DesignError(path.name, f"not UTF-8 text (byte {e.start}): not a TOML file") from e
    except OSError as e:
        raise DesignError(str(path), f"cannot read: {e.strerror}") from e
    return design_from_mapping(raw, path.name, default_name=path.stem)
