"""Monte Carlo sweeps: many realizations over a grid of design parameters, on Dask.

A sweep is a *plan* — designs × grid points × realizations — run as *tasks* (one grid
point, one realization), grouped into *batches* (a few consecutive realizations of one
grid point) that are the unit of work sent to a ``dask.distributed`` cluster, or run
in this process when no client is given. Each task gives one CSV row per part of the
solid.

The row of a task depends only on (design mapping, parameter values, seed,
realization): the random streams are ``SeedSequence(seed, spawn_key=(realization, …))``.
So the same plan gives the same rows on 1 worker, 2 workers, a cluster or serially; when
a sweep completes its CSV is rewritten in plan order, so the file is byte-identical too.

The CSV is written as batches complete: each batch's lines with one ``write`` and a
flush, so an interrupted sweep leaves only whole lines (a torn last line, from a crash
mid-write, is dropped when the file is reopened). The first line is a comment naming the
plan's fingerprint; re-running the same command resumes and computes only the missing
rows, and a CSV of another design or grid is refused. Read the file with
``pandas.read_csv(path, comment="#")``.

Examples
--------
>>> from fabpore.design import load_design
>>> from fabpore.sweep import make_plan, parse_realizations, parse_vary
>>> plan = make_plan([load_design("fig3a")], [parse_vary("cloud.0.radius.b=30:40:5")],
...                  parse_realizations("0:4"))
>>> [p.params for p in plan.points]
[(30,), (35,), (40,)]
>>> plan.n_tasks
12
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation, Overflow, localcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fabpore.constants import SWEEP_MAX_POINTS, SWEEP_MAX_ROWS, SWEEP_MAX_VALUES
from fabpore.errors import DesignError, FabporeError, InputError, WorkError

if TYPE_CHECKING:
    from fabpore.design import Design

#: Version of the CSV layout (the comment line and the column order). 2: the rows hold
#: ``overhang_share`` too; a sweep written in format 1 is not resumed (its fingerprint differs).
SWEEP_FORMAT = 2

#: Columns after the parameters that every sweep CSV has.
KEY_TAIL = ("realization", "part")

#: The metrics a default sweep row holds (``fabpore info --json`` keys; lists are split
#: into numbered columns: ``betti`` → ``betti0 betti1 betti2``).
ROW_METRICS = (
    "volume",
    "area",
    "betti",
    "through_pores",
    "closed_cells",
    "porosity",
    "alpha",
    "watertight",
    "overhang_share",
)

#: Metrics drawn by ``--plot``, when the rows hold them.
PLOT_METRICS = ("through_pores", "closed_cells", "porosity", "volume")

#: A row function: (design mapping, parameter values by key, realization) → the metrics
#: of the solid (a dict), or of each part of it (a list of dicts).
RowFunction = Callable[
    [dict[str, Any], dict[str, Any], int], "dict[str, Any] | list[dict[str, Any]]"
]

_COMMENT = re.compile(r"^# fabpore sweep format=(\d+) fingerprint=([0-9a-f]+)")


# ---------------------------------------------------------------------------------------
# Grids


@dataclass(frozen=True)
class Axis:
    """One ``--vary`` axis: a dotted design key and the values it takes, in order."""

    key: str
    values: tuple[Any, ...]
    text: str = ""


def _number(text: str, where: str) -> Decimal:
    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise InputError(where, f"{text.strip()!r} is not a number") from None
    if not d.is_finite():
        raise InputError(where, f"{text.strip()!r} is not a finite number")
    return d


def _scalar(text: str) -> Any:
    """A list item of ``--vary KEY=a,b,c``: an int, a float, or else a string."""
    s = text.strip()
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    return s


#: Digits of the decimal arithmetic of ranges: exact for STARTs, STOPs and STEPs of up to
#: about 30 significant digits (the default context's 28 would round 31-digit integers).
_RANGE_DIGITS = 60


def _count(what: int | Decimal) -> str:
    """A count for a message: ``1,000,000,001``, or ``about 1.00E+400`` when astronomical."""
    return f"{int(what):,}" if what < 10**18 else f"about {Decimal(what):.2E}"


def _magnitude(start: Decimal, stop: Decimal, step: Decimal) -> str:
    """Roughly how many values a range too long for decimal arithmetic has: ``about 1E+N``."""
    return f"about 1E+{max(start.adjusted(), stop.adjusted()) - step.adjusted()}"


def _too_many(count: str) -> str:
    return f"{count} values, more than the {SWEEP_MAX_VALUES:,} a --vary may take (a larger STEP?)"


def _range_values(
    start: Decimal, stop: Decimal, step: Decimal, integral: bool, where: str
) -> tuple[int | float, ...]:
    """START, START + STEP, … up to STOP (included), counted before any is made.

    Raises
    ------
    InputError
        More than :data:`~fabpore.constants.SWEEP_MAX_VALUES` values.
    """
    with localcontext() as ctx:
        ctx.prec = _RANGE_DIGITS
        ctx.traps[Overflow] = False  # an astronomical quotient is Infinity: refused below
        span = stop - start
        quotient = span / step
        if quotient.is_infinite():
            raise InputError(where, _too_many(_magnitude(start, stop, step)))
        if quotient >= SWEEP_MAX_VALUES:
            raise InputError(where, _too_many(_count(quotient + 1)))
        count = int(span // step) + 1  # the exact integer part: the stop is kept if reached
        if integral:
            first, inc = int(start), int(step)
            return tuple(first + i * inc for i in range(count))
        return tuple(float(start + i * step) for i in range(count))


def parse_vary(text: str) -> Axis:
    """Parse ``KEY=START:STOP:STEP`` (STOP included) or ``KEY=V1,V2,…`` into an :class:`Axis`.

    The range is computed in decimal arithmetic, so ``1:1.2:0.05`` gives exactly
    1.0, 1.05, 1.1, 1.15, 1.2. When START, STOP and STEP are all integers the values are
    ints (``cloud.0.n=30:80:10``), else floats.

    The number of values is counted before any is made: more than
    :data:`~fabpore.constants.SWEEP_MAX_VALUES` are refused.

    Raises
    ------
    InputError
        A malformed text, a step ≤ 0, an empty range (STOP < START) or too many values.
    """
    where = f"--vary {text}"
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep or not key or not spec.strip():
        raise InputError(where, "expected KEY=START:STOP:STEP or KEY=V1,V2,…")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*", key):
        raise InputError(where, f"{key!r} is not a dotted design key (e.g. cloud.0.radius.b)")
    if ":" in spec:
        fields = spec.split(":")
        if len(fields) not in (2, 3):
            raise InputError(where, "a range is START:STOP:STEP (or START:STOP with step 1)")
        nums = [_number(f, where) for f in fields]
        if len(nums) == 2:
            nums.append(Decimal(1))
        start, stop, step = nums
        if step <= 0:
            raise InputError(where, f"the step must be > 0, got {fields[2].strip()}")
        if stop < start:
            raise InputError(where, f"empty range: STOP {stop} is below START {start}")
        integral = all(re.fullmatch(r"\s*[+-]?\d+\s*", f) for f in fields)
        values = _range_values(start, stop, step, integral, where)
    else:
        items = [s for s in spec.split(",") if s.strip()]
        if not items:
            raise InputError(where, "empty list of values")
        if len(items) > SWEEP_MAX_VALUES:
            raise InputError(where, _too_many(f"{len(items):,}"))
        values = tuple(_scalar(s) for s in items)
    if len(set(map(repr, values))) != len(values):
        raise InputError(where, "the values repeat")
    return Axis(key, values, text)


def parse_realizations(text: str) -> range:
    """``START:STOP`` (STOP excluded, like ``range``) or ``N`` (= ``0:N``).

    Raises
    ------
    InputError
        When malformed, negative or empty.
    """
    where = f"--realizations {text}"
    fields = text.split(":")
    try:
        nums = [int(f) for f in fields]
    except ValueError:
        raise InputError(where, "expected START:STOP (STOP excluded) or N, integers") from None
    if len(nums) == 1:
        nums = [0, nums[0]]
    if len(nums) != 2 or min(nums) < 0:
        raise InputError(where, "expected START:STOP with 0 ≤ START < STOP, or N")
    if nums[1] <= nums[0]:
        raise InputError(where, f"empty range: STOP {nums[1]} must exceed START {nums[0]}")
    return range(nums[0], nums[1])


def set_key(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted design *key* of the mapping *raw* (in place) to *value*.

    ``cloud.N`` indexes the ``[[cloud]]`` sets; ``hull.alpha.scale`` creates the
    ``{scale = …}`` table (and ``[hull]``) when needed. Every table on the way must exist;
    the last key may be new (the design's validation then refuses keys it does not know).

    Raises
    ------
    InputError
        The path does not exist or runs through a value that is not a table or list.
    """
    parts = key.split(".")
    if parts[0] == "realization":
        raise InputError(f"--vary {key}", "the realization is set by --realizations")
    if isinstance(raw.get("cloud"), dict):
        raw["cloud"] = [raw["cloud"]]
    node: Any = raw
    for i, p in enumerate(parts):
        path = ".".join(parts[: i + 1])
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not p.isdigit() or int(p) >= len(node):
                parent = ".".join(parts[:i])
                raise InputError(
                    f"--vary {key}",
                    f"{parent} has {len(node)} entries: {p!r} is not an index 0..{len(node) - 1}",
                )
            if last:
                node[int(p)] = value
                return
            node = node[int(p)]
            continue
        if not isinstance(node, dict):
            parent = ".".join(parts[:i])
            raise InputError(
                f"--vary {key}", f"{parent} is {node!r}, not a table: no key {p!r} under it"
            )
        if last:
            node[p] = value
            return
        if path == "hull" and "hull" not in node:
            node["hull"] = {}
        if path == "hull.alpha" and parts[i + 1] == "scale" and not isinstance(node.get(p), dict):
            node["alpha"] = {}
        if p not in node:
            raise InputError(f"--vary {key}", f"the design has no {path!r}")
        node = node[p]


@dataclass(frozen=True)
class GridPoint:
    """One design at one combination of parameter values.

    Attributes
    ----------
    design : str
        The design's name (the ``design`` column).
    params : tuple
        The values, in the order of the plan's axes.
    mapping : dict
        The design's TOML mapping with the values set (validated).
    """

    design: str
    params: tuple[Any, ...]
    mapping: dict[str, Any] = field(compare=False, repr=False)


@dataclass(frozen=True)
class Plan:
    """What a sweep computes: grid points × realizations, and the identity of its CSV."""

    designs: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: tuple[GridPoint, ...]
    realizations: range
    detailed: bool
    fingerprint: str

    @property
    def key_columns(self) -> list[str]:
        """``design``, the parameter keys, ``realization``, ``part``."""
        return ["design", *(a.key for a in self.axes), *KEY_TAIL]

    @property
    def n_tasks(self) -> int:
        """Number of (grid point, realization) tasks."""
        return len(self.points) * len(self.realizations)

    def task_key(self, point: int, realization: int) -> tuple[str, ...]:
        """The CSV's text of a task's key: design, parameters, realization."""
        p = self.points[point]
        return (p.design, *(fmt(v) for v in p.params), str(realization))

    def describe(self) -> str:
        """One line: designs and axes (written in the CSV's comment)."""
        axes = " ".join(f"{a.key}={','.join(fmt(v) for v in a.values)}" for a in self.axes)
        return f"designs={','.join(self.designs)}" + (f" vary={axes}" if axes else "")


def make_plan(
    designs: Sequence[Design],
    axes: Sequence[Axis],
    realizations: range,
    *,
    detailed: bool = False,
    seed: int | None = None,
    row_name: str = "metrics",
) -> Plan:
    """Check a grid against the designs and build the :class:`Plan`; no work is done.

    Parameters
    ----------
    designs
        One or more designs; several are compared side by side (the ``design`` column).
    axes
        The ``--vary`` axes; their product is the grid (empty: one point per design).
    realizations
        The realizations (the paper's *t*) of every grid point.
    detailed
        Rows hold the voxel figures too (``info --detailed``).
    seed
        Override every design's seed.
    row_name
        Names the row function in the fingerprint (rows of another function differ).

    Raises
    ------
    InputError
        Duplicate design names or keys, a key the designs do not have, or a sweep larger
        than :data:`~fabpore.constants.SWEEP_MAX_POINTS` grid points or
        :data:`~fabpore.constants.SWEEP_MAX_ROWS` rows (checked before the grid is built).
    DesignError
        A grid value the design refuses (names the key and the value).
    """
    from fabpore.design import design_from_mapping

    names = [d.name for d in designs]
    if not designs:
        raise InputError("sweep", "no design given")
    if len(set(names)) != len(names):
        raise InputError("sweep", f"two designs share a name ({', '.join(names)}): rename one")
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise InputError("--vary", "a key is varied twice")
    for k in keys:
        if k in ("design", *KEY_TAIL):
            raise InputError(f"--vary {k}", "not a design key")
    _check_size(len(designs), axes, realizations)
    combos: list[tuple[Any, ...]] = [()]
    for a in axes:
        combos = [(*c, v) for c in combos for v in a.values]
    points = []
    for d in designs:
        base = copy.deepcopy(d.raw)
        base["name"] = d.name
        if seed is not None:
            base["seed"] = seed
        for combo in combos:
            m = copy.deepcopy(base)
            for a, v in zip(axes, combo, strict=True):
                set_key(m, a.key, v)
            try:
                design_from_mapping(m, d.source, default_name=d.name)
            except DesignError as e:
                at = ", ".join(f"{a.key}={fmt(v)}" for a, v in zip(axes, combo, strict=True))
                raise DesignError(e.where, f"{e.what} (at {at})" if at else e.what) from e
            points.append(GridPoint(d.name, combo, m))
    ident = {
        "format": SWEEP_FORMAT,
        "row": row_name,
        "detailed": detailed,
        "axes": [[a.key, [fmt(v) for v in a.values]] for a in axes],
        "designs": [[p.design, [fmt(v) for v in p.params], p.mapping] for p in points],
    }
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()
    return Plan(tuple(names), tuple(axes), tuple(points), realizations, detailed, digest[:16])


def _check_size(n_designs: int, axes: Sequence[Axis], realizations: range) -> None:
    """Refuse a sweep of more than SWEEP_MAX_POINTS grid points or SWEEP_MAX_ROWS rows."""
    points = n_designs * math.prod(len(a.values) for a in axes)
    if points > SWEEP_MAX_POINTS:
        sizes = " × ".join(
            [f"{n_designs} designs"] * (n_designs > 1) + [f"{len(a.values):,}" for a in axes]
        )
        raise InputError(
            "--vary",
            f"the grid has {points:,} points ({sizes}), more than the {SWEEP_MAX_POINTS:,} "
            "a sweep may have",
        )
    try:
        n_real = len(realizations)
    except OverflowError:  # more than 2**63 − 1 of them
        n_real = abs(realizations.stop - realizations.start) // abs(realizations.step)
    rows = points * n_real
    if rows > SWEEP_MAX_ROWS:
        raise InputError(
            f"--realizations {realizations.start}:{realizations.stop}",
            f"{_count(n_real)} realizations × {points:,} grid point{'s' * (points > 1)} "
            f"= {_count(rows)} rows, more than the {SWEEP_MAX_ROWS:,} a sweep may have",
        )


def fmt(v: Any) -> str:
    """A value's CSV text: ints as ints, floats by ``repr`` (shortest exact), bools 0/1."""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    if v is None:
        return ""
    return str(v)


# ---------------------------------------------------------------------------------------
# Rows


@dataclass(frozen=True)
class MetricsRow:
    """The default row function: build the solid(s) and measure them as ``fabpore info`` does.

    One row per part, with the :data:`ROW_METRICS` of :func:`fabpore.model.design_info`;
    a cascade adds the measured ``clearance``; ``detailed`` adds the voxel figures
    (percentile triples as ``…_p10 …_p50 …_p90``). Picklable, so it travels to Dask workers.
    """

    detailed: bool = False

    @property
    def name(self) -> str:
        return "metrics-detailed" if self.detailed else "metrics"

    def __call__(
        self, mapping: dict[str, Any], params: dict[str, Any], realization: int
    ) -> list[dict[str, Any]]:
        from fabpore.design import design_from_mapping
        from fabpore.model import design_info

        design = design_from_mapping(mapping, str(mapping.get("name", "design")))
        return self._rows(design_info(design, realization=realization, detailed=self.detailed))

    def _rows(self, doc: dict[str, Any]) -> list[dict[str, Any]]:
        """The rows of an ``info --json`` document *doc*: one a part."""
        out = []
        for part in doc["parts"]:
            row = {k: part.get(k) for k in ROW_METRICS}
            if "clearance" in doc:
                row["clearance"] = doc["clearance"]
            if self.detailed:
                for k, v in (part.get("detailed") or {}).items():
                    if k in _DETAILED_PERCENTILES:
                        vs = list(v) if v is not None else [None] * 3
                        row.update({f"{k}_p{q}": x for q, x in zip((10, 50, 90), vs, strict=True)})
                    elif k not in ("voxel", "line_width"):
                        row[k] = v
            out.append(row)
        return out


_DETAILED_PERCENTILES = ("pore_diameter", "wall_thickness")

#: ``sweep --print``'s columns from each part's G-code against its solid
#: (:meth:`fabpore.fidelity.Fidelity.summary`), prefixed ``print_``.
PRINT_FIGURES = (
    "layers",
    "iou_mean",
    "iou_min",
    "iou_volume",
    "covered_share",
    "outside_share",
    "outline_share",
    "pores",
    "pores_open",
    "through_columns",
    "through_columns_open",
    "see_through_print",
    "windows_kept",
    "wall_kept",
    "extruded_mm",
)

#: With ``--detailed`` too: the print's voxel figures (:func:`fabpore.printed.compare`).
PRINT_VOXEL_FIGURES = (
    "solid_iou",
    "design_covered",
    "pore_kept",
    "open_pore_kept",
)


@dataclass(frozen=True)
class PrintRow(MetricsRow):
    """``sweep --print``: :class:`MetricsRow`'s row of each part, and how faithfully
    fabpore's own G-code prints it — the part sliced with the design's ``[print]`` settings
    (one program a part), read back and compared with its solid as ``info --gcode`` does
    (:data:`PRINT_FIGURES`, and with ``detailed`` :data:`PRINT_VOXEL_FIGURES` and the print's
    porosity and interconnectivity), with the estimate's time, the filament and the thin
    features dropped. In the worker's process alone (a Dask worker may not fork).
    """

    @property
    def name(self) -> str:
        return "print-detailed" if self.detailed else "print"

    def __call__(
        self, mapping: dict[str, Any], params: dict[str, Any], realization: int
    ) -> list[dict[str, Any]]:
        from fabpore.design import design_from_mapping
        from fabpore.fidelity import compare
        from fabpore.gcodeio import parse_gcode
        from fabpore.model import build_solids, design_info, detailed_line_width
        from fabpore.pipeline import SliceOptions, gcode_jobs
        from fabpore.printed import grid_for

        design = design_from_mapping(mapping, str(mapping.get("name", "design")))
        solids = build_solids(design, realization=realization)
        rows = self._rows(design_info(design, realization=realization, detailed=self.detailed,
                                      solids=solids))  # fmt: skip
        jobs = gcode_jobs(design, SliceOptions(), realization=realization)
        lw = detailed_line_width(design)
        for row, part, job in zip(rows, solids, jobs, strict=True):
            lines = list(job.lines)  # planned in this process (workers = 1)
            grid = grid_for([part], line_width=lw, voxel=None) if self.detailed else None
            fid = compare(
                [part], parse_gcode(lines), where=f"{part.name} r{realization}", workers=1,
                grid=grid,
            )  # fmt: skip
            summary = fid.summary()
            row.update({f"print_{k}": summary[k] for k in PRINT_FIGURES})
            stats = job.stats
            assert stats is not None  # the lines were read to the end
            row["print_time_s"] = stats.time_s
            row["print_dropped_share"] = (
                stats.dropped_area / stats.section_area if stats.section_area else 0.0
            )
            if fid.voxels is not None:
                v = fid.voxels
                row["print_voxel_porosity"] = v["print"]["voxel_porosity"]
                row["print_interconnectivity"] = v["print"]["interconnectivity"]
                row.update({f"print_{k}": v.get(k) for k in PRINT_VOXEL_FIGURES})
        return rows


def _numeric(v: Any) -> bool:
    if isinstance(v, bool | int | float):
        return True
    return isinstance(v, list | tuple) and all(isinstance(x, bool | int | float) for x in v)


def flatten(metrics: dict[str, Any]) -> dict[str, Any]:
    """Split list values into numbered columns (``betti`` → ``betti0`` …); bools become 0/1."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if isinstance(v, list | tuple):
            for i, x in enumerate(v):
                out[f"{k}{i}"] = x
        else:
            out[k] = v
    return out


def run_batch(
    row: RowFunction, mapping: dict[str, Any], params: dict[str, Any], realizations: list[int]
) -> list[tuple[int, list[dict[str, Any]] | str]]:
    """Run one batch (on a worker): the rows of each realization, or its error's text.

    A :class:`~fabpore.errors.FabporeError` of a row (e.g. a solid that cannot be built
    for one realization) becomes that row's ``error``; any other exception fails the
    batch (Dask retries it).

    Returns
    -------
    list of (realization, rows or error message)
    """
    out: list[tuple[int, list[dict[str, Any]] | str]] = []
    for t in realizations:
        try:
            res = row(copy.deepcopy(mapping), dict(params), t)
        except FabporeError as e:
            out.append((t, str(e)))
            continue
        parts = [res] if isinstance(res, dict) else list(res)
        out.append((t, [flatten(p) for p in parts]))
    return out


# ---------------------------------------------------------------------------------------
# The CSV


class RowStore:
    """The sweep's CSV: existing rows (on resume), appends of whole batches, the final sort.

    Parameters
    ----------
    path
        The CSV file.
    plan
        The sweep; an existing file must carry its fingerprint.
    """

    def __init__(self, path: Path, plan: Plan) -> None:
        self.path = path
        self.plan = plan
        self.header: list[str] | None = None
        self.lines: dict[tuple[str, ...], list[str]] = {}  # task key → its CSV lines
        self._file: io.TextIOWrapper | None = None
        self._fresh = True
        self._load()

    @property
    def comment(self) -> str:
        p = self.plan
        return f"# fabpore sweep format={SWEEP_FORMAT} fingerprint={p.fingerprint} {p.describe()}\n"

    def _load(self) -> None:
        if not self.path.exists():
            directory = self.path.parent if str(self.path.parent) else Path(".")
            if not directory.is_dir():
                raise InputError(str(self.path), f"directory {str(directory)!r} does not exist")
            return
        data = self.path.read_bytes()
        if not data.strip():
            return
        end = data.rfind(b"\n") + 1  # a torn last line (no newline) is dropped
        text = data[:end].decode("utf-8", errors="replace")
        m = _COMMENT.match(text if end else data.decode("utf-8", errors="replace"))
        if m is None:
            raise InputError(
                str(self.path), "exists and is not a fabpore sweep CSV: choose another -o"
            )
        if int(m.group(1)) != SWEEP_FORMAT or m.group(2) != self.plan.fingerprint:
            raise InputError(
                str(self.path),
                "holds a sweep of another design, grid or row set: "
                "use another -o (or delete the file to start over)",
            )
        lines = text.splitlines(keepends=True)[1:]
        if not lines:  # not even the header is whole: start the file afresh
            end = 0
        if end < len(data):  # truncate the torn tail so that appends start on a fresh line
            with open(self.path, "r+b") as f:
                f.truncate(end)
        if not lines:
            return
        self._fresh = False
        self.header = next(csv.reader([lines[0]]))
        keycols = self.plan.key_columns
        if self.header[: len(keycols)] != keycols:
            raise InputError(str(self.path), "its columns do not match this sweep")
        nk = len(keycols) - 1  # the task key leaves out the part
        for line in lines[1:]:
            fields = next(csv.reader([line]))
            if len(fields) != len(self.header):
                raise InputError(str(self.path), f"a malformed row: {line.strip()[:60]!r}")
            self.lines.setdefault(tuple(fields[:nk]), []).append(line)

    def done(self, key: tuple[str, ...]) -> bool:
        """Whether the task with this key has its rows in the file."""
        return key in self.lines

    def set_columns(self, metric_columns: Sequence[str]) -> None:
        """Fix the header (for a fresh file): key columns, metrics, ``error``."""
        self.header = [*self.plan.key_columns, *metric_columns, "error"]

    def encode(self, key: tuple[str, ...], result: list[dict[str, Any]] | str) -> list[str]:
        """The CSV lines of one task's result."""
        assert self.header is not None
        nk = len(self.plan.key_columns)
        metric_cols = self.header[nk:-1]
        rows: list[list[str]] = []
        if isinstance(result, str):
            rows.append([*key, "", *([""] * len(metric_cols)), result])
        else:
            for i, r in enumerate(result, start=1):
                extra = set(r) - set(metric_cols)
                if extra:
                    raise WorkError(
                        "sweep", f"a row has metrics the CSV has no column for: {sorted(extra)}"
                    )
                rows.append([*key, str(i), *(fmt(r.get(c)) for c in metric_cols), ""])
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(rows)
        return buf.getvalue().splitlines(keepends=True)

    def append(self, batch: list[tuple[tuple[str, ...], list[str]]]) -> int:
        """Append the lines of several tasks with one write and a flush; skip known keys.

        Returns
        -------
        int
            The number of tasks added.
        """
        assert self.header is not None
        new = [(k, lines) for k, lines in batch if k not in self.lines]
        if not new:
            return 0
        chunk = "".join(line for _, lines in new for line in lines)
        if self._file is None:
            self._file = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115
            if self._fresh:
                buf = io.StringIO()
                csv.writer(buf, lineterminator="\n").writerow(self.header)
                chunk = self.comment + buf.getvalue() + chunk
                self._fresh = False
        self._file.write(chunk)
        self._file.flush()
        for k, lines in new:
            self.lines[k] = lines
        return len(new)

    def close(self) -> None:
        """Close the file (appends reopen it)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def rewrite_sorted(self) -> None:
        """Rewrite the file atomically in plan order (rows outside the plan keep theirs, last)."""
        from fabpore.fileio import atomic_write

        self.close()
        if self.header is None:
            return
        plan = self.plan
        order = [plan.task_key(i, t) for i in range(len(plan.points)) for t in plan.realizations]
        seen = set(order)
        order += [k for k in self.lines if k not in seen]
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(self.header)
        with atomic_write(self.path, "w", encoding="utf-8", newline="") as f:
            f.write(self.comment + buf.getvalue())
            f.write("".join(line for k in order if k in self.lines for line in self.lines[k]))

    def records(self) -> Iterator[dict[str, str]]:
        """The rows of the plan's tasks, as text, in plan order."""
        assert self.header is not None
        for i in range(len(self.plan.points)):
            for t in self.plan.realizations:
                for line in self.lines.get(self.plan.task_key(i, t), ()):
                    yield dict(zip(self.header, next(csv.reader([line])), strict=True))


# ---------------------------------------------------------------------------------------
# The driver


@dataclass(frozen=True)
class Outcome:
    """What a sweep did."""

    path: Path
    total: int  #: tasks in the plan
    computed: int  #: tasks computed in this run
    reused: int  #: tasks found in the CSV
    errors: int  #: rows whose solid could not be built (their ``error`` column)
    summary: Summary


def batches_for(
    plan: Plan, todo: Sequence[tuple[int, int]], size: int
) -> list[tuple[int, list[int]]]:
    """Group tasks ``(point, realization)`` into batches of ≤ *size* realizations of one point."""
    out: list[tuple[int, list[int]]] = []
    for point, t in todo:
        if out and out[-1][0] == point and len(out[-1][1]) < size:
            out[-1][1].append(t)
        else:
            out.append((point, [t]))
    return out


def auto_batch_size(n_tasks: int, n_workers: int) -> int:
    """Batch size: ≥ 8 batches per worker for balance, ≤ 32 tasks a batch, at least 1."""
    return max(1, min(32, math.ceil(n_tasks / (8 * max(1, n_workers)))))


def run_sweep(
    plan: Plan,
    output: str | os.PathLike[str],
    *,
    row: RowFunction | None = None,
    client: Any = None,
    batch_size: int | None = None,
    retries: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> Outcome:
    """Run (or resume) a sweep, writing its CSV and ``*.summary.csv``.

    Parameters
    ----------
    plan
        From :func:`make_plan`.
    output
        The CSV. If it holds rows of this plan, only the missing rows are computed.
    row
        The row function (default :class:`MetricsRow`); must be picklable for a cluster.
    client
        A ``dask.distributed.Client``; ``None`` runs the batches in this process.
    batch_size
        Realizations per task (default :func:`auto_batch_size`).
    retries
        How often Dask re-runs a batch that raised (a dead worker's batches are re-run by
        the scheduler anyway).
    progress
        Called as ``progress(tasks_done, tasks_total)`` at the start and after each batch.

    Raises
    ------
    InputError
        The CSV belongs to another sweep.
    WorkError
        A batch failed on every try (the rows written so far stay).
    KeyboardInterrupt
        Ctrl-C: the CSV keeps every whole batch written so far.
    """
    row = row if row is not None else MetricsRow(plan.detailed)
    path = Path(output)
    store = RowStore(path, plan)
    todo = [
        (i, t)
        for i in range(len(plan.points))
        for t in plan.realizations
        if not store.done(plan.task_key(i, t))
    ]
    total = plan.n_tasks
    done = total - len(todo)
    if store.header is None:
        cols = getattr(row, "columns", None)
        if cols is not None:
            store.set_columns(cols)
    if progress:
        progress(done, total)
    errors = 0

    def accept(point: int, results: list[tuple[int, list[dict[str, Any]] | str]]) -> None:
        nonlocal done, errors
        if store.header is None:
            ok = [r for _, r in results if not isinstance(r, str)]
            if not ok:  # no columns known yet: keep the error rows until a row succeeds
                pending.append((point, results))
                return
            store.set_columns(list(ok[0][0]))
            for p, rs in pending:
                accept(p, rs)
            pending.clear()
        chunk = [
            (plan.task_key(point, t), store.encode(plan.task_key(point, t), r)) for t, r in results
        ]
        errors += sum(isinstance(r, str) for _, r in results)
        done += store.append(chunk)
        if progress:
            progress(done, total)

    pending: list[tuple[int, list[tuple[int, list[dict[str, Any]] | str]]]] = []
    try:
        if client is None:
            size = batch_size or auto_batch_size(len(todo), 1)
            for point, ts in batches_for(plan, todo, size):
                p = plan.points[point]
                accept(point, run_batch(row, p.mapping, _params(plan, p), ts))
        else:
            _run_dask(plan, todo, row, client, batch_size, retries, accept)
        if pending:  # every computed row failed: the columns are the key and error alone
            store.set_columns([])
            for pt, rs in pending:
                accept(pt, rs)
            pending.clear()
    finally:
        store.close()
    if done == total:
        store.rewrite_sorted()
    summary = summarize(plan, store)
    if store.header is not None:
        summary.write(summary_path(path))
    return Outcome(path, total, len(todo), total - len(todo), errors, summary)


def _params(plan: Plan, p: GridPoint) -> dict[str, Any]:
    return {a.key: v for a, v in zip(plan.axes, p.params, strict=True)}


def _run_dask(
    plan: Plan,
    todo: list[tuple[int, int]],
    row: RowFunction,
    client: Any,
    batch_size: int | None,
    retries: int,
    accept: Callable[[int, list[tuple[int, list[dict[str, Any]] | str]]], None],
) -> None:
    from dask.distributed import as_completed

    workers = sum(client.nthreads().values()) or 1
    size = batch_size or auto_batch_size(len(todo), workers)
    batches = batches_for(plan, todo, size)
    futures = {}
    for point, ts in batches:
        p = plan.points[point]
        fut = client.submit(
            run_batch, row, p.mapping, _params(plan, p), ts, retries=retries, pure=False
        )
        futures[fut] = point
    try:
        for fut in as_completed(list(futures)):
            try:
                results = fut.result()
            except Exception as e:
                raise WorkError(
                    "sweep",
                    f"a batch of {plan.points[futures[fut]].design} failed: "
                    f"{type(e).__name__}: {e}",
                ) from e
            accept(futures[fut], results)
            fut.release()
    finally:
        client.cancel(list(futures))


# ---------------------------------------------------------------------------------------
# Summary


def summary_path(path: str | os.PathLike[str]) -> Path:
    """``results.csv`` → ``results.summary.csv``."""
    p = Path(path)
    stem = p.name[: -len(p.suffix)] if p.suffix else p.name
    return p.with_name(f"{stem}.summary.csv")


#: Columns of the summary after the grid point's key and the metric.
SUMMARY_STATS = ("n", "mean", "std", "ci_low", "ci_high", "p2.5", "p97.5")


@dataclass(frozen=True)
class Summary:
    """Statistics per grid point, part and metric.

    ``ci_low``/``ci_high`` is the 95 % Student-t interval of the mean
    (mean ± t₀.₉₇₅,ₙ₋₁ · s/√n); ``p2.5``/``p97.5`` the 2.5th and 97.5th percentiles of the
    rows (linear interpolation): where 95 % of single realizations fall. ``std`` has
    ddof = 1. Rows with an ``error`` are left out (``n`` counts the rest).
    """

    key_columns: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]

    @property
    def columns(self) -> list[str]:
        return [*self.key_columns, "metric", *SUMMARY_STATS]

    def write(self, path: Path) -> None:
        """Write as CSV, atomically."""
        from fabpore.fileio import atomic_write

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow([fmt(r[c]) for c in self.columns])
        with atomic_write(path, "w", encoding="utf-8", newline="") as f:
            f.write(buf.getvalue())

    def metrics(self) -> list[str]:
        """The metrics summarised, in column order."""
        return list(dict.fromkeys(r["metric"] for r in self.rows))

    def table(self, metrics: Sequence[str] | None = None) -> str:
        """A fixed-width text table (one line per grid point and metric)."""
        chosen = [m for m in (metrics or self.metrics()) if m in self.metrics()]
        keys = [c for c in self.key_columns if c != "part" or self._multipart()]
        head = [*keys, "metric", "n", "mean", "std", "95% CI of mean", "2.5–97.5 %"]
        body = []
        for r in self.rows:
            if r["metric"] not in chosen:
                continue
            body.append(
                [
                    *(fmt(r[k]) for k in keys),
                    r["metric"],
                    str(r["n"]),
                    _g(r["mean"]),
                    _g(r["std"]),
                    f"[{_g(r['ci_low'])}, {_g(r['ci_high'])}]",
                    f"[{_g(r['p2.5'])}, {_g(r['p97.5'])}]",
                ]
            )
        widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
        lines = [
            "  ".join(x.ljust(w) for x, w in zip(line, widths, strict=True)).rstrip()
            for line in (head, *body)
        ]
        return "\n".join(lines)

    def _multipart(self) -> bool:
        return any(str(r.get("part")) not in ("1", "") for r in self.rows)


def _g(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def describe(values: Sequence[float]) -> dict[str, float]:
    """n, mean, std (ddof 1), 95 % t-interval of the mean, 2.5/97.5 percentiles.

    Parameters
    ----------
    values : (n,) float
        Finite values.
    """
    import numpy as np
    from scipy import stats

    x = np.asarray(values, dtype=float)
    n = int(x.size)
    nan = float("nan")
    if n == 0:
        return dict.fromkeys(SUMMARY_STATS, nan) | {"n": 0}
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else nan
    if n > 1:
        half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
        lo, hi = mean - half, mean + half
    else:
        lo = hi = nan
    p_lo, p_hi = (float(v) for v in np.percentile(x, [2.5, 97.5]))
    return {
        "n": n,
        "mean": mean,
        "std": std,
        "ci_low": lo,
        "ci_high": hi,
        "p2.5": p_lo,
        "p97.5": p_hi,
    }


def summarize(plan: Plan, store: RowStore) -> Summary:
    """The :class:`Summary` of the plan's rows in *store*."""
    keycols = [c for c in plan.key_columns if c != "realization"]
    if store.header is None:
        return Summary(tuple(keycols), ())
    metric_cols = store.header[len(plan.key_columns) : -1]
    groups: dict[tuple[str, ...], dict[str, list[float]]] = {}
    for rec in store.records():
        if rec["error"]:
            continue
        g = groups.setdefault(tuple(rec[c] for c in keycols), {m: [] for m in metric_cols})
        for m in metric_cols:
            try:
                v = float(rec[m])
            except ValueError:
                continue
            if math.isfinite(v):
                g[m].append(v)
    rows = []
    for key, by_metric in groups.items():
        for m in metric_cols:
            if by_metric[m]:
                rows.append(
                    dict(zip(keycols, key, strict=True)) | {"metric": m} | describe(by_metric[m])
                )
    return Summary(tuple(keycols), tuple(rows))


# ---------------------------------------------------------------------------------------
# Plot


def _is_number(text: str) -> bool:
    """Whether a grid value, as the summary holds it, is a finite number."""
    try:
        return math.isfinite(float(text))
    except (TypeError, ValueError):
        return False


def plot_summary(
    summary: Summary, path: str | os.PathLike[str], *, metrics: Sequence[str] | None = None
) -> None:
    """Draw each metric against the first varied parameter with its 95 % bands.

    The line is the mean, the dark band the t-interval of the mean, the light band the
    2.5–97.5 % percentiles. Several designs are drawn as one line each; with no varied
    parameter the designs are compared side by side (a categorical axis, the paper's
    uniform-vs-normal comparison).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fabpore.fileio import atomic_write

    chosen = [m for m in (metrics or PLOT_METRICS) if m in summary.metrics()]
    if not chosen:
        chosen = summary.metrics()[:4]
    params = [c for c in summary.key_columns if c not in ("design", "part")]
    fig, axs = plt.subplots(
        1, max(1, len(chosen)), figsize=(4.2 * max(1, len(chosen)), 3.6), squeeze=False
    )
    for ax, m in zip(axs[0], chosen, strict=False):
        rows = [r for r in summary.rows if r["metric"] == m]
        if params:
            x_key = params[0]
            series: dict[tuple[str, ...], list[dict[str, Any]]] = {}
            for r in rows:
                label = tuple(
                    f"{c}={r[c]}"
                    for c in summary.key_columns
                    if c not in (x_key,) and (c != "part" or summary._multipart())
                )
                series.setdefault(label, []).append(r)
            # a numeric parameter on a numeric axis; others (hull.kind=convex,concave,
            # alpha=auto,5) as categories in the grid's order
            cats = list(dict.fromkeys(str(r[x_key]) for r in rows))
            numeric = all(_is_number(c) for c in cats)
            for label, rs in series.items():
                if numeric:
                    rs.sort(key=lambda r: float(r[x_key]))
                    x = [float(r[x_key]) for r in rs]
                else:
                    rs.sort(key=lambda r: cats.index(str(r[x_key])))
                    x = [float(cats.index(str(r[x_key]))) for r in rs]
                (line,) = ax.plot(
                    x,
                    [r["mean"] for r in rs],
                    marker="o",
                    ms=3,
                    label=" ".join(
                        s.split("=", 1)[1] if s.startswith("design=") else s for s in label
                    ),
                )
                ax.fill_between(
                    x,
                    [r["ci_low"] for r in rs],
                    [r["ci_high"] for r in rs],
                    color=line.get_color(),
                    alpha=0.35,
                    lw=0,
                )
                ax.fill_between(
                    x,
                    [r["p2.5"] for r in rs],
                    [r["p97.5"] for r in rs],
                    color=line.get_color(),
                    alpha=0.12,
                    lw=0,
                )
            ax.set_xlabel(x_key)
            if not numeric:
                ax.set_xticks(range(len(cats)), cats)
            if len(series) > 1:
                ax.legend(fontsize=7)
        else:
            labels = [
                r["design"] + (f" #{r['part']}" if summary._multipart() else "") for r in rows
            ]
            x = list(range(len(rows)))
            means = [r["mean"] for r in rows]
            ax.bar(x, means, color="0.8", width=0.6)
            ax.errorbar(
                [v - 0.12 for v in x],
                means,
                yerr=[
                    [r["mean"] - r["p2.5"] for r in rows],
                    [r["p97.5"] - r["mean"] for r in rows],
                ],
                fmt="none",
                ecolor="0.45",
                capsize=3,
                label="2.5–97.5 %",
            )
            ax.errorbar(
                [v + 0.12 for v in x],
                means,
                yerr=[
                    [r["mean"] - r["ci_low"] for r in rows],
                    [r["ci_high"] - r["mean"] for r in rows],
                ],
                fmt="none",
                ecolor="C3",
                capsize=3,
                label="95 % CI of mean",
            )
            ax.set_xticks(x, labels)
            ax.legend(fontsize=7)
        ax.set_title(m)
        n = sorted({r["n"] for r in rows})
        ax.text(
            0.01,
            0.99,
            f"n = {n[0]}" if len(n) == 1 else f"n = {n[0]}–{n[-1]}",
            transform=ax.transAxes,
            va="top",
            fontsize=7,
        )
    if params:
        fig.suptitle(
            "line: mean · dark band: 95 % t-interval of the mean · light band: 2.5–97.5 % of rows",
            fontsize=8,
        )
    fig.tight_layout()
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# Dask helpers


def local_cluster(workers: int) -> tuple[Any, Any]:
    """Start a ``LocalCluster`` of *workers* processes with one thread each, and a client.

    Returns
    -------
    (cluster, client)
        Close both (client first) when done.
    """
    import logging
    import signal
    import threading

    from dask.distributed import Client, LocalCluster

    # the workers ignore SIGINT (inherited through spawn): Ctrl-C in a terminal reaches the
    # whole process group, and only the driver should stop (and stop them)
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # the scheduler's HTTP routes on a free port, no dashboard
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.CRITICAL,
        )
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    return cluster, Client(cluster)


def connect(address: str) -> Any:
    """A client of an existing scheduler (``tcp://host:8786``).

    Raises
    ------
    InputError
        When the scheduler cannot be reached.
    """
    from dask.distributed import Client

    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"--scheduler {address}", f"cannot connect: {e}") from e


def executor(client: Any) -> Any:
    """An executor with ``.map(fn, *iterables)`` (``concurrent.futures`` style) on *client*.

    The z-slab alpha complex (``build_solids(..., executor=…)``) takes it, so one design
    can be spread over a cluster.
    """
    return client.get_executor(pure=False)
