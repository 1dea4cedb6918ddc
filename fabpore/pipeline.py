"""Design → G-code jobs: profiles, placement, safety, slicing, toolpaths and the writer.

This is the library side of ``fabpore gcode`` and ``fabpore print-now``::

    options = slice_options_from_args(args)           # CLI flags (None = not given)
    jobs = gcode_jobs(design, options, seed=3)         # safety-checked, nothing sliced yet
    for line in jobs[0].lines: ...                     # slicing proceeds as lines are consumed

Settings come, lowest priority first, from the printer profile's ``[defaults]``, the material,
the design's ``[print]`` table, and the command-line options (the material's are its
temperatures, fan, flow, retraction and its ``travel``).

Placement: each part sits on the bed (its lowest point at z = 0) with its bounding-box centre at
the bed centre, unless ``[print] placement`` is ``"design"`` (the design's x, y kept) or a pair
``[x, y]`` (the bounding-box centre put there). With ``nested`` all parts share one placement and
print together, concentric, in one job.

Totals: a job's header states the layer count up front. Time estimate, filament and dropped area
are only known once the body is written: :meth:`GcodeJob.write` writes the body to a temporary
file first and puts them in the header; the streamed :attr:`GcodeJob.lines` says in its header
that they follow, and ends with them as comments (``; filament used [mm] = …``), while
:attr:`GcodeJob.stats` fills in as the lines are consumed.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fabpore.argtypes import (
    adhesion_mm,
    elephant_mm,
    finite_float,
    fraction,
    layer_time,
    nonneg_int,
    pause_at,
    positive_float,
    print_speed,
    skirt_loops,
)
from fabpore.errors import InputError
from fabpore.printspec import (
    LAYER_HEIGHT_MIN,
    MIN_LAYER_TIME,
    MIN_PRINT_SPEED,
    PERIMETERS_MAX,
    SKIRT_DISTANCE,
    SLICERS,
    SOLID_LAYERS_MAX,
    TRAVELS,
    Pause,
    PrintSpec,
)

# Light at import time: the CLI calls add_slicing_arguments while building its parser, so
# numpy, shapely and the stages are imported inside the functions that need them.
if TYPE_CHECKING:
    import numpy as np

    from fabpore.gcode import GcodeSettings, GcodeStats
    from fabpore.paths import LayerPlan
    from fabpore.profiles import MaterialProfile, PrinterProfile

#: Seam placements (as in :data:`fabpore.profiles.SEAMS`).
SEAMS = ("aligned", "nearest", "random", "rear")

#: Layers sliced at a time. Each call of the slicer first extracts the solid's boundary faces
#: (about 0.25 s for a 300k-tet solid, as much as cutting 250 layers), so layers are sliced in
#: large chunks; plans and G-code lines are still made one layer at a time.
CHUNK_LAYERS = 512

_DEFAULT_PRINTER = "generic-marlin"
_DEFAULT_MATERIAL = "pla"


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class SliceOptions(PrintSpec):
    """Slicing options from the command line; ``None`` means "not given".

    The fields of the design's ``[print]`` table (:class:`fabpore.printspec.PrintSpec`: printer,
    material, layer_height, first_layer_height, line_width, perimeters, infill, infill_angle,
    top_layers, bottom_layers, seam, placement, slicer, outer_first, travel, skirt,
    skirt_distance, brim, overhang_speed), which they
    override, plus:

    Attributes
    ----------
    nested : bool
        Print every part of a cascade in place, in one job.
    realizations : str or None
        ``"A:B"`` or ``"N"`` (:func:`fabpore.sweep.parse_realizations`): print those
        realizations side by side in one job, on a grid (:func:`arrange`).
    spacing : float or None
        The gap between two parts of such a batch, mm (None: :data:`BATCH_SPACING` plus twice
        the brim).
    """

    nested: bool = False
    realizations: str | None = None
    spacing: float | None = None


#: The gap between the parts of a batch of realizations (``--realizations``) when
#: ``--spacing`` does not say, mm; twice the brim's width is added.
BATCH_SPACING = 5.0


def _placement(text: str) -> str | tuple[float, float]:
    if text in ("center", "design"):
        return text
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        x = y = math.nan
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"must be 'center', 'design' or X,Y in mm, got {text!r}")
    return (x, y)


def add_slicing_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the slicing options of DESIGN.md to *parser* (all default to None: not given)."""
    g = parser.add_argument_group("slicing (override the design's [print] and the profiles)")
    g.add_argument("--printer", metavar="NAME|FILE", help="printer profile (fabpore list)")
    g.add_argument("--material", metavar="NAME|FILE", help="material profile (fabpore list)")
    g.add_argument("--layer-height", type=positive_float, metavar="MM")
    g.add_argument("--first-layer-height", type=positive_float, metavar="MM")
    g.add_argument("--line-width", type=positive_float, metavar="MM")
    g.add_argument("--perimeters", type=nonneg_int, metavar="N")
    g.add_argument("--infill", type=fraction, metavar="0..1", help="sparse infill density")
    g.add_argument("--infill-angle", type=finite_float, metavar="DEG")
    g.add_argument("--top-layers", type=nonneg_int, metavar="N", help="solid top layers")
    g.add_argument("--bottom-layers", type=nonneg_int, metavar="N", help="solid bottom layers")
    g.add_argument("--seam", choices=SEAMS)
    g.add_argument(
        "--placement",
        type=_placement,
        metavar="center|design|X,Y",
        help="where the part goes on the bed (default: the bed centre)",
    )
    g.add_argument(
        "--slicer",
        choices=SLICERS,
        help="solid (default): exact sections of the 3D solid; layers: each cloud layer's own "
        "2D convex hull or alpha shape, nearest layer per printer layer (does NOT reproduce "
        "the 3D pores: for comparison, previews and non-porous designs)",
    )
    g.add_argument(
        "--outer-first",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="print each island's outer perimeter before its inner ones (default: last, so "
        "that the visible surface is laid against the inner loops)",
    )
    g.add_argument(
        "--travel",
        choices=TRAVELS,
        help="straight (default): travels go straight, retracting where they leave the part; "
        "comb: a travel between two beads of one island that would cross a pore goes round "
        "it inside the part instead, without retracting (Cura's combing, PrusaSlicer's "
        "avoid crossing perimeters)",
    )
    g.add_argument(
        "--skirt",
        type=skirt_loops,
        metavar="N",
        help="skirt loops round the first layer, to prime the nozzle (default 0)",
    )
    g.add_argument(
        "--skirt-distance",
        type=adhesion_mm,
        metavar="MM",
        help=f"gap between the part (or its brim) and the skirt (default {SKIRT_DISTANCE:g})",
    )
    g.add_argument(
        "--brim",
        type=adhesion_mm,
        metavar="MM",
        help="brim width: loops round the outside of the first layer, for bed adhesion "
        "(default 0; its pores, a ring's bore and a nested cascade's clearances stay free)",
    )
    g.add_argument(
        "--overhang-speed",
        type=positive_float,
        metavar="MM/S",
        help="print perimeter and thin-wall segments that overhang the layer below (more than "
        "half the bead over air) at most this fast (default: the printer's [speed] overhang, "
        "else no slowdown)",
    )
    g.add_argument(
        "--elephant-foot",
        type=elephant_mm,
        metavar="MM",
        help="print the first layer's outlines this much further in where the part is wide, "
        "against its squash onto the bed: the foot keeps to size, bottom pores stay open "
        "(default: the printer's [defaults] elephant_foot, else 0)",
    )
    g.add_argument(
        "--min-layer-time",
        type=layer_time,
        metavar="S",
        help="cooling: slow the extruding moves of a layer that would print faster than this "
        f"(default: the material's, else {MIN_LAYER_TIME:g}; 0: never)",
    )
    g.add_argument(
        "--min-print-speed",
        type=print_speed,
        metavar="MM/S",
        help="the cooling slowdown's lowest speed "
        f"(default: the material's, else {MIN_PRINT_SPEED:g})",
    )
    g.add_argument(
        "--pause-at",
        type=pause_at,
        action="append",
        metavar="Z|LK[:MESSAGE]",
        help="pause the print before the first layer above Z mm, or before layer K (as "
        ";LAYER: and preview --layer number them) (repeatable): the head "
        "retracts, lifts and parks, the display shows MESSAGE (M117), the printer waits for "
        "its button (M0; print-now: type 'continue'), then it goes back and primes. To put "
        "a nut or a sensor into a pore, change the filament by hand, look at a layer",
    )
    g.add_argument(
        "--nested",
        action="store_true",
        help="print all parts of a cascade in place, concentric, in one job",
    )
    g.add_argument(
        "--realizations",
        metavar="A:B",
        help="print realizations A..B-1 (or 0..N-1 for N) side by side in one job, on a grid "
        "centred as --placement says (each part of a cascade on its own, or each cascade "
        "--nested)",
    )
    g.add_argument(
        "--spacing",
        type=adhesion_mm,
        metavar="MM",
        help=f"the gap between the parts of --realizations (default {BATCH_SPACING:g} "
        "plus twice the brim)",
    )


def slice_options_from_args(args: argparse.Namespace) -> SliceOptions:
    """The :class:`SliceOptions` of parsed arguments (absent attributes are None)."""
    names = [f for f in SliceOptions.__dataclass_fields__ if f != "nested"]
    values = {n: getattr(args, n, None) for n in names}
    if values.get("pause_at") is not None:  # argparse's list, repeated --pause-at
        values["pause_at"] = tuple(values["pause_at"])
    return SliceOptions(**values, nested=bool(getattr(args, "nested", False)))


# --------------------------------------------------------------------------- resolved settings


@dataclass(frozen=True)
class SliceSettings:
    """Every slicing setting resolved: profiles loaded, overrides applied, ranges checked.

    Attributes
    ----------
    printer : PrinterProfile
    material : MaterialProfile
    layer_height, first_layer_height, line_width : float
    perimeters, top_layers, bottom_layers : int
    infill, infill_angle : float
    seam : str
    placement : str or (float, float)
    nested : bool
    slicer : {"solid", "layers"}
        Where sections come from: the 3D solid (:func:`fabpore.slicer.slice_solid`) or each
        cloud layer's 2D region (:func:`fabpore.layerslice.slice_layers`).
    outer_first : bool
        Outer perimeters before the inner ones (default: after).
    travel : {"straight", "comb"}
        Travels between beads of one island: straight (retracting where they leave the
        section) or combed inside the part where they would leave it (:mod:`fabpore.comb`).
    skirt : int
        Skirt loops round the first layer (:mod:`fabpore.adhesion`).
    skirt_distance, brim : float
        The skirt's gap and the brim's width, mm.
    overhang_speed : float or None
        Overhanging perimeters print at most this fast, mm/s (None: no slowdown).
    min_layer_time, min_print_speed : float
        Cooling: a layer shorter than *min_layer_time* s (0: none) has its extruding moves
        slowed, none below *min_print_speed* mm/s (:func:`fabpore.gcode.body_blocks`).
    elephant_foot : float
        The first layer's section is shrunk by this where it is wide, mm
        (:func:`fabpore.offset.elephant_foot`; 0: not).
    pauses : tuple of fabpore.printspec.Pause
        Where the print pauses for its user (:func:`pause_layers`).
    pauses_from : str
        Where they were given (``--pause-at``, the design's ``[print] pause_at``), for errors.
    """

    printer: PrinterProfile
    material: MaterialProfile
    layer_height: float
    first_layer_height: float
    line_width: float
    perimeters: int
    infill: float
    infill_angle: float
    top_layers: int
    bottom_layers: int
    seam: str
    placement: str | tuple[float, float]
    nested: bool
    slicer: str = "solid"
    outer_first: bool = False
    travel: str = "straight"
    skirt: int = 0
    skirt_distance: float = SKIRT_DISTANCE
    brim: float = 0.0
    overhang_speed: float | None = None
    min_layer_time: float = 0.0
    min_print_speed: float = MIN_PRINT_SPEED
    elephant_foot: float = 0.0
    pauses: tuple[Pause, ...] = ()
    pauses_from: str = "--pause-at"

    def adhesion(self) -> Any:
        """The skirt and brim as a :class:`fabpore.toolpath.Adhesion` (None: neither)."""
        if self.skirt <= 0 and self.brim <= 0:
            return None
        from fabpore.toolpath import Adhesion

        return Adhesion(self.skirt, self.skirt_distance, self.brim)


_FLAG = {
    "layer_height": "--layer-height",
    "first_layer_height": "--first-layer-height",
    "line_width": "--line-width",
    "perimeters": "--perimeters",
    "infill": "--infill",
    "infill_angle": "--infill-angle",
    "top_layers": "--top-layers",
    "bottom_layers": "--bottom-layers",
    "seam": "--seam",
    "placement": "--placement",
    "slicer": "--slicer",
    "outer_first": "--outer-first",
    "travel": "--travel",
    "skirt": "--skirt",
    "skirt_distance": "--skirt-distance",
    "brim": "--brim",
    "overhang_speed": "--overhang-speed",
    "min_layer_time": "--min-layer-time",
    "min_print_speed": "--min-print-speed",
    "elephant_foot": "--elephant-foot",
    "pause_at": "--pause-at",
}


def resolve_settings(
    print_spec: Any, options: SliceOptions, *, design: str = "design"
) -> SliceSettings:
    """Merge profile defaults < design ``[print]`` < command line, and check the result.

    Parameters
    ----------
    print_spec : fabpore.printspec.PrintSpec or None
        The design's ``[print]`` (attributes None when unset).
    options : SliceOptions
    design : str
        The design's name or file, named in errors.

    Raises
    ------
    ProfileError, InputError
        A bad profile, or a setting that cannot be printed (naming where it came from).
    """

    def pick(name: str) -> tuple[Any, str | None]:
        v = getattr(options, name, None)
        if v is not None:
            return v, _FLAG.get(name, f"--{name}")
        v = getattr(print_spec, name, None) if print_spec is not None else None
        if v is not None:
            return v, f"{design}: [print] {name}"
        return None, None

    from fabpore.profiles import load_material, load_printer

    pname, _ = pick("printer")
    mname, _ = pick("material")
    printer = load_printer(pname or _DEFAULT_PRINTER)
    material = load_material(mname or _DEFAULT_MATERIAL)
    values: dict[str, Any] = {}
    where: dict[str, str] = {}
    for name in (
        "layer_height",
        "first_layer_height",
        "line_width",
        "perimeters",
        "infill",
        "infill_angle",
        "top_layers",
        "bottom_layers",
        "seam",
    ):
        v, src = pick(name)
        if v is None:
            v, src = printer.defaults[name], f"{printer.path}: [defaults] {name}"
        values[name] = v
        where[name] = src or name
    # a layer height given without a first-layer height sets both
    if pick("first_layer_height")[0] is None and pick("layer_height")[0] is not None:
        values["first_layer_height"] = values["layer_height"]
        where["first_layer_height"] = where["layer_height"]
    placement, _ = pick("placement")
    # the command line, the design, then the printer's optional [defaults] keys (ranges
    # checked where they were read)
    optional: dict[str, Any] = {}
    for name, fallback in (
        ("skirt", 0),
        ("skirt_distance", SKIRT_DISTANCE),
        ("brim", 0.0),
        ("elephant_foot", 0.0),
    ):
        v, _ = pick(name)
        optional[name] = printer.defaults.get(name, fallback) if v is None else v

    def pick_choice(name: str, choices: tuple[str, ...]) -> Any:
        v, src = pick(name)
        if v is not None and v not in choices:
            raise InputError(src or name, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    slicer = pick_choice("slicer", SLICERS)
    # travel: the command line, the design, then the material (PETG combs), then the printer
    travel = pick_choice("travel", TRAVELS) or material.travel or printer.defaults.get("travel")
    d = printer.nozzle_diameter
    w = values["line_width"]
    if not 0.6 * d <= w <= 3.0 * d:
        raise InputError(
            where["line_width"],
            f"{w:g} mm is not printable with printer {printer.name}'s {d:g} mm nozzle "
            f"(0.6..3 × the nozzle)",
        )
    h_max = min(1.2 * d, w)
    for key in ("layer_height", "first_layer_height"):
        h = values[key]
        if not LAYER_HEIGHT_MIN <= h <= h_max:
            raise InputError(
                where[key],
                f"{h:g} mm is not printable with a {w:g} mm line and a {d:g} mm nozzle "
                f"({LAYER_HEIGHT_MIN:g}..{h_max:g} mm)",
            )
    if values["perimeters"] < 1:
        raise InputError(where["perimeters"], "at least 1 perimeter is needed")
    # the printer profiles' ranges (a billion solid layers would be listed one by one)
    for key, top in (("perimeters", PERIMETERS_MAX), ("top_layers", SOLID_LAYERS_MAX),
                     ("bottom_layers", SOLID_LAYERS_MAX)):  # fmt: skip
        if values[key] > top:
            raise InputError(where[key], f"{values[key]} is more than the {top} allowed")
    pauses, pauses_from = pick("pause_at")
    return SliceSettings(
        printer=printer,
        material=material,
        pauses=tuple(pauses or ()),
        pauses_from=pauses_from or "--pause-at",
        placement=placement or "center",
        nested=options.nested,
        slicer=slicer or "solid",
        outer_first=bool(pick("outer_first")[0]),
        travel=travel or "straight",
        overhang_speed=pick("overhang_speed")[0] or printer.speeds.get("overhang"),
        **_cooling(pick, material),
        **optional,
        **values,
    )


def _cooling(pick: Callable[[str], tuple[Any, str | None]], material: Any) -> dict[str, float]:
    """``min_layer_time`` and ``min_print_speed``: the command line, the design, the material,
    then :data:`~fabpore.printspec.MIN_LAYER_TIME` / :data:`~fabpore.printspec.MIN_PRINT_SPEED`."""
    out = {}
    defaults = (("min_layer_time", MIN_LAYER_TIME), ("min_print_speed", MIN_PRINT_SPEED))
    for name, fallback in defaults:
        v, _ = pick(name)
        if v is None:
            v = getattr(material, name)
        out[name] = float(fallback if v is None else v)
    return out


# --------------------------------------------------------------------------- placement and layers


def placement_offset(
    bounds: np.ndarray, printer: PrinterProfile, placement: str | tuple[float, float]
) -> np.ndarray:
    """The (3,) shift that puts a part with *bounds* (2, 3) on the bed as *placement* says."""
    import numpy as np

    lo, hi = np.asarray(bounds, dtype=np.float64)
    centre = (lo[:2] + hi[:2]) / 2.0
    if placement == "design":
        target = centre
    elif placement == "center":
        target = np.array(printer.build_volume[:2]) / 2.0
    else:
        target = np.asarray(placement, dtype=np.float64)
    return np.array([target[0] - centre[0], target[1] - centre[1], -lo[2]])


def _shifted(solid: Any, offset: np.ndarray) -> Any:
    import numpy as np

    return replace(solid, points=np.asarray(solid.points, dtype=np.float64) + offset)


# --------------------------------------------------------------------------- jobs


#: ``planner(solids, tops, mids, settings)`` → LayerPlans in print order.
Planner = Callable[[Sequence[Any], Any, Any, SliceSettings], Iterator["LayerPlan"]]


@dataclass(eq=False)
class GcodeJob:
    """One G-code program: a part, or all parts with ``--nested``.

    Nothing is sliced until :attr:`lines` is consumed (or :meth:`write` is called).

    Attributes
    ----------
    name : str
        The part's name.
    layers : int
        Number of layers.
    printer : PrinterProfile
    material : MaterialProfile
    settings : SliceSettings
    gcode_settings : GcodeSettings
    solids : list of Solid
        The placed solid(s), bed coordinates.
    tops, mids : (L,) float64
        Nozzle height of each layer, and the height it is sliced at, mm
        (:func:`fabpore.slicer.layer_levels`).
    stats : GcodeStats
        Totals of the last (or current) pass over the lines: complete once it is exhausted.
    """

    name: str
    layers: int
    printer: PrinterProfile
    material: MaterialProfile
    settings: SliceSettings
    gcode_settings: GcodeSettings
    solids: list[Any]
    tops: np.ndarray
    mids: np.ndarray
    planner: Planner
    stats: GcodeStats | None = None

    @property
    def volume(self) -> float:
        """Volume of the solid(s), mm³."""
        return float(sum(s.volume for s in self.solids))

    def plans(self, *, workers: int = 1, pool: PlanningPool | None = None) -> Iterator[LayerPlan]:
        """The layer plans, in order, made lazily (by *workers* processes when more than one,
        or by *pool*, a :class:`PlanningPool` this job belongs to).

        The output does not depend on *workers* (see :data:`PLAN_CHUNK`).
        """
        if self.planner is _geometry_planner:
            key = pool.key(self) if pool is not None else 0
            return _geometry_planner(
                self.solids,
                self.tops,
                self.mids,
                self.settings,
                workers=workers,
                pool=pool,
                key=key,
            )
        return self.planner(self.solids, self.tops, self.mids, self.settings)

    def body(
        self, stats: GcodeStats, *, workers: int = 1, pool: PlanningPool | None = None
    ) -> Iterator[str]:
        """The printing moves alone, filling *stats*."""
        from fabpore.gcode import body_lines

        return body_lines(self.plans(workers=workers, pool=pool), self.gcode_settings, stats)

    def body_blocks(
        self, stats: GcodeStats, *, workers: int = 1, pool: PlanningPool | None = None
    ) -> Iterator[list[str]]:
        """:meth:`body` a layer's lines at a time (:func:`fabpore.gcode.body_blocks`)."""
        from fabpore.gcode import body_blocks

        return body_blocks(self.plans(workers=workers, pool=pool), self.gcode_settings, stats)

    @property
    def lines(self) -> Iterator[str]:
        """The whole program for streaming: header, start G-code, body, end G-code, totals.

        A new pass each time it is read; :attr:`stats` is reset and fills in as it goes.
        """
        from fabpore.gcode import GcodeStats

        self.stats = GcodeStats()
        return self._stream(self.stats)

    def _stream(self, stats: GcodeStats) -> Iterator[str]:
        from fabpore.gcode import end_lines, footer_lines, header_lines, start_lines

        s = self.gcode_settings
        yield from header_lines(s, None)
        yield from start_lines(s)
        yield from self.body(stats)
        yield from end_lines(s)
        yield from footer_lines(s, stats)

    def write(
        self,
        path: str | Path,
        *,
        on_line: Callable[[str], None] | None = None,
        workers: int | None = None,
        pool: PlanningPool | None = None,
    ) -> GcodeStats:
        """Write the program to *path* atomically, totals in the header.

        The body goes to a temporary file first; then header, start G-code, body and end
        G-code are written to *path* through :func:`fabpore.fileio.atomic_write`.

        Parameters
        ----------
        path : path
        on_line : callable, optional
            Called with each body line (progress bars watch ``;LAYER:`` lines).
        workers : int, optional
            Processes planning toolpaths; default: :func:`plan_workers`. The file is the same
            for any number.
        pool : PlanningPool, optional
            A pool shared with other jobs (this one among them); *workers* is then ignored.
        """
        n_workers = plan_workers(workers)
        import shutil
        import tempfile

        from fabpore.fileio import atomic_write, check_writable
        from fabpore.gcode import GcodeStats, end_lines, header_lines, start_lines

        check_writable(path)  # before a layer is sliced
        stats = GcodeStats()
        s = self.gcode_settings
        # with M73 (the printer's progress display): each block's length and the time at its start
        marks: list[tuple[int, float]] | None = [] if s.printer.progress else None
        with tempfile.TemporaryFile("w+", encoding="utf-8") as body:
            t0 = 0.0
            for block in self.body_blocks(stats, workers=n_workers, pool=pool):
                if on_line is not None:
                    for line in block:
                        on_line(line)
                if block:  # one write per layer: per-line writes cost ≈ 2 µs each
                    block.append("")
                    text = "\n".join(block)
                    body.write(text)
                    if marks is not None:
                        marks.append((len(text), t0))
                t0 = stats.time_s
            body.seek(0)
            with atomic_write(path, "w", encoding="utf-8", newline="\n") as f:
                f.write("\n".join(header_lines(s, stats)) + "\n")
                f.write("\n".join(start_lines(s)) + "\n")
                if marks is None:
                    shutil.copyfileobj(body, f, 1 << 20)
                else:
                    for size, t in marks:
                        f.write(progress_line(t, stats.time_s) + "\n")
                        f.write(body.read(size))
                    f.write(progress_line(stats.time_s, stats.time_s) + "\n")
                f.write("\n".join(end_lines(s)) + "\n")
        self.stats = stats
        return stats


def progress_line(t: float, total: float) -> str:
    """``M73 P<percent done> R<minutes left>`` at *t* s of an estimated *total* (Prusa's and
    Marlin's ``LCD_SET_PROGRESS_MANUALLY`` display them; percent rounded down, minutes up)."""
    done = 100 * t / total if total > 0 else 100.0
    left = max(total - t, 0.0) / 60.0
    return f"M73 P{min(math.floor(done + 1e-9), 100)} R{math.ceil(left - 1e-9)}"


def sections_at(
    solids: Sequence[Any], zs: np.ndarray, slicer: str = "solid", *, regions: bool = False
) -> Any:
    """The sections of *solids* (merged per layer when several) at the heights *zs* (L,).

    Parameters
    ----------
    solids : sequence of Solid
    zs : (L,) float
    slicer : {"solid", "layers"}
        Exact sections of each solid (:func:`fabpore.slicer.slice_solid`), or the nearest
        cloud layer's 2D region of each (:func:`fabpore.layerslice.slice_layers`).
    regions : bool
        Also return each layer's Clipper region, for planning: those of
        :func:`fabpore.slicer.slice_regions` for one solid sliced exactly (its layers then
        checked by Clipper, not GEOS), None for each layer otherwise.

    Returns
    -------
    list of shapely geometry, length L
        With *regions*: ``(sections, regions)``, two lists of length L.
    """
    import shapely

    if regions and slicer != "layers" and len(solids) == 1:
        from fabpore.slicer import slice_regions

        return slice_regions(solids[0], zs)
    if slicer == "layers":
        from fabpore.layerslice import slice_layers as cut
    else:
        from fabpore.slicer import slice_solid as cut

    per_solid = [cut(s, zs) for s in solids]
    if len(per_solid) == 1:
        out = list(per_solid[0])
    else:
        out = [shapely.union_all(list(g)) for g in zip(*per_solid, strict=True)]
    return (out, [None] * len(out)) if regions else out


class LazySections(Sequence[Any]):
    """The sections of one or more solids at the layers' mid-heights, sliced on demand.

    ``sections[k]`` slices the chunk of :data:`CHUNK_LAYERS` layers holding *k* (and keeps the
    last two chunks), so the toolpath stage can look at neighbouring layers (solid top/bottom)
    while the job streams. Several solids (``nested``) are merged per layer.

    Parameters
    ----------
    solids : sequence of Solid
        Placed solids (bed coordinates).
    mids : (L,) float
        Slicing heights.
    slicer : {"solid", "layers"}
        See :func:`sections_at`.
    """

    def __init__(self, solids: Sequence[Any], mids: Any, slicer: str = "solid") -> None:
        self._solids = list(solids)
        self._mids = mids
        self._slicer = slicer
        self._cache: dict[int, tuple[list[Any], list[Any]]] = {}

    def __len__(self) -> int:
        return len(self._mids)

    def _chunk(self, c: int) -> tuple[list[Any], list[Any]]:
        if c not in self._cache:
            zs = self._mids[c * CHUNK_LAYERS : (c + 1) * CHUNK_LAYERS]
            chunk = sections_at(self._solids, zs, self._slicer, regions=True)
            while len(self._cache) >= 2:
                del self._cache[min(self._cache)]
            self._cache[c] = chunk
        return self._cache[c]

    def _index(self, k: int) -> int:
        if k < 0:
            k += len(self)
        if not 0 <= k < len(self):
            raise IndexError(k)
        return k

    def __getitem__(self, k: Any) -> Any:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = self._index(k)
        return self._chunk(k // CHUNK_LAYERS)[0][k % CHUNK_LAYERS]

    def regions(self, lo: int, hi: int) -> list[Any]:
        """The Clipper regions of layers ``lo:hi`` (:func:`sections_at` with ``regions``)."""
        return [self._chunk(k // CHUNK_LAYERS)[1][k % CHUNK_LAYERS] for k in range(lo, hi)]


#: Layers planned per task. The toolpath stage chains layers (each starts where the previous
#: ended) within a task, so the output depends on this number but never on how many processes
#: run the tasks: ``fabpore gcode`` (parallel) and a streamed job (serial) write the same bytes.
#: 20 rather than 40: the writer formats a task's layers only once it arrives, so the last
#: task's are the run's tail (0.25 s less at 50k; 12 measured no better).
PLAN_CHUNK = 20

#: Fewest layers a task plans: short parts (thin walls, cascades) are split into about four
#: tasks so that both cores work on them too.
PLAN_MIN_CHUNK = 6


def plan_chunk(n: int) -> int:
    """Layers a task plans for a job of *n* layers: a function of *n* alone (see PLAN_CHUNK)."""
    return max(PLAN_MIN_CHUNK, min(PLAN_CHUNK, -(-n // 4)))


#: The last layers of a job go in smaller tasks: a chunk divided by these, in this order
#: (tasks of fewer than :data:`PLAN_TAIL_MIN` layers left out). With whole chunks to the end,
#: 13 tasks on two workers (the 50k design) left one worker idle for 0.27-0.32 s while the
#: other planned the last task alone, and a part's last layers are its dearest (its top cap
#: is all slivers: 60-70 ms a layer at 50k against 17-20 ms mid-part). With 10, 5, 2 and 2
#: layers at the end, the workers end within 0.04-0.09 s of each other.
PLAN_TAIL = (2, 4, 8, 8)

#: Fewest layers of a tail task.
PLAN_TAIL_MIN = 2


def task_tail(n: int) -> list[int]:
    """The layer counts of the tail tasks of a job of *n* layers (see :data:`PLAN_TAIL`)."""
    chunk = plan_chunk(n)
    tail = [chunk // d for d in PLAN_TAIL if chunk // d >= PLAN_TAIL_MIN]
    while tail and n - sum(tail) < chunk:  # a short job: at least one whole chunk first
        tail.pop(0)
    return tail


def task_bounds(n: int) -> list[tuple[int, int]]:
    """The layers ``(a, b)`` of each planning task of a job of *n* layers, in order.

    Tasks of at most :func:`plan_chunk` layers, as even as can be, from the first layer; then
    the tail of :data:`PLAN_TAIL`: a function of *n* alone, so the G-code is
    the same however many processes plan it.
    """
    chunk = plan_chunk(n)
    tail = task_tail(n)
    head = n - sum(tail)
    k = -(-head // chunk)  # tasks before the tail, as even as can be
    sizes = [head // k + (i < head % k) for i in range(k)] + tail if k else tail
    ends = itertools.accumulate(sizes)
    return [(e - size, e) for e, size in zip(ends, sizes, strict=True)]


#: Tasks per worker a :class:`PlanningPool` keeps submitted ahead of the one being read.
PLAN_AHEAD = 2


def submission_order(n: int) -> list[int]:
    """The order a :class:`PlanningPool` submits the tasks of a job of *n* layers in (they
    are read in order): indices into :func:`task_bounds`.

    The last task (the part's top cap: its dearest layers, see :data:`PLAN_TAIL`) goes right
    after the whole chunks, before the rest of the tail: the longest of the small tasks
    first, so that the two workers end closer together (in FIFO order the top cap started
    last and the other worker waited for it). Tasks are independent, so the G-code is the
    same in any order.
    """
    n_tasks, n_tail = len(task_bounds(n)), len(task_tail(n))
    if n_tail < 2:
        return list(range(n_tasks))
    first = n_tasks - n_tail
    return [*range(first), n_tasks - 1, *range(first, n_tasks - 1)]


#: Processes that plan toolpaths for :meth:`GcodeJob.write` (at most; default: the cores).
PLAN_MAX_WORKERS = 4


def plan_workers(workers: int | None = None) -> int:
    """Planning processes for *workers* (None: the machine's cores, at most PLAN_MAX_WORKERS)."""
    import os

    return min(os.cpu_count() or 1, PLAN_MAX_WORKERS) if workers is None else int(workers)


def _plan_chunk(
    sections: list[Any],
    tops: np.ndarray,
    z0: float,
    keep: tuple[int, int],
    offset: int,
    cfg: SliceSettings,
    regions: list[Any] | None = None,
) -> tuple[str, Any]:
    """Plan the layers ``keep`` of ``sections`` (layers ``offset`` …); runs in a worker.

    The layers around ``keep`` are there for the solid top/bottom look-up only (not planned).
    *regions*: the sections' Clipper regions where known (:func:`sections_at`).
    When GEOS fails (a TopologyException), the task is planned once more with the sections
    snapped to :data:`~fabpore.constants.GEOS_RETRY_GRID`. Returns
    ``("ok", plans)``, or ``("geos", (layer, message))`` / ``("error", (class, where, what))``:
    errors travel as data because fabpore's errors do not pickle.
    """
    import dataclasses

    import shapely
    import shapely.errors

    from fabpore import toolpath
    from fabpore.constants import GEOS_RETRY_GRID
    from fabpore.errors import FabporeError

    def plan(secs: list[Any], regs: list[Any] | None) -> list[LayerPlan]:
        plans = toolpath.plan_layers(
            secs,
            tops,
            z0=z0,
            line_width=cfg.line_width,
            perimeters=cfg.perimeters,
            infill=cfg.infill,
            infill_angle=cfg.infill_angle + 90.0 * (offset % 2),
            top_layers=cfg.top_layers,
            bottom_layers=cfg.bottom_layers,
            seam=cfg.seam,
            external_last=not cfg.outer_first,
            seed=offset,
            # sections_at's are: by GEOS, or by Clipper where regions come with them (valid
            # as regions); the snapped ones of the retry are
            valid=True,
            start=keep[0],  # the layers around keep serve the solid look-ups alone
            stop=keep[1],
            regions=regs,
            comb=cfg.travel == "comb",
            # the skirt and brim go round the part's first layer: in the task that plans it;
            # so does the elephant-foot compensation
            adhesion=cfg.adhesion() if offset == 0 else None,
            elephant_foot=cfg.elephant_foot if offset == 0 else 0.0,
        )
        out = []
        for i, p in enumerate(plans, start=keep[0]):
            done[0] = offset + i + 1  # the layer being planned when GEOS fails
            out.append(dataclasses.replace(p, index=offset + i))
        return out

    done = [offset + keep[0]]
    try:
        try:
            return "ok", plan(sections, regions)
        except shapely.errors.GEOSException:
            # floating-point noding failed: once more on sections snapped to a fine grid
            done[0] = offset + keep[0]
            snapped = [shapely.set_precision(g, GEOS_RETRY_GRID) for g in sections]
            return "ok", plan(snapped, None)
    except shapely.errors.GEOSException as e:
        return "geos", (done[0], str(e))
    except FabporeError as e:
        return "error", (type(e).__name__, e.where, e.what)


#: The solids and slicing heights of each job a forked planning pool inherits (set just before
#: the pool's workers fork, cleared after): workers slice their own layers instead of
#: receiving pickled sections.
_FORKED: list[tuple[list[Any], np.ndarray]] | None = None


#: A planning worker's first GC threshold: a layer's plan allocates tens of thousands of
#: short-lived containers (beads, lists), few of them in cycles; at Python's default (700) the
#: young generation is collected every few hundred of them.
WORKER_GC_THRESHOLD = 20_000


def _worker_gc() -> None:
    """A planning worker's start: fewer young-generation collections (see above)."""
    import gc

    _, g1, g2 = gc.get_threshold()
    gc.set_threshold(WORKER_GC_THRESHOLD, g1, g2)


def _slice_and_plan(
    key: int,
    lo: int,
    hi: int,
    tops: np.ndarray,
    z0: float,
    keep: tuple[int, int],
    cfg: SliceSettings,
) -> tuple[str, Any]:
    """In a forked worker: slice layers ``lo:hi`` of job *key*'s solids, plan them, pack them."""
    if _FORKED is None:  # not forked by a PlanningPool: a programming error
        raise RuntimeError("_slice_and_plan runs only in a planning pool's worker")
    import shapely.errors

    from fabpore.paths import pack_plans

    solids, mids = _FORKED[key]
    try:
        sections, regions = sections_at(solids, mids[lo:hi], cfg.slicer, regions=True)
    except shapely.errors.GEOSException as e:
        return "slice", (lo, hi, str(e))
    kind, value = _plan_chunk(sections, tops, z0, keep, lo, cfg, regions)
    return ("packed", pack_plans(value)) if kind == "ok" else (kind, value)


def _task_spans(
    tops: np.ndarray, cfg: SliceSettings
) -> list[tuple[int, int, float, tuple[int, int]]]:
    """The tasks of a job with layer tops *tops* (L,): ``(lo, hi, z0, keep)`` each.

    A task plans the layers ``a:b`` of :func:`task_bounds` and looks at layers ``lo:hi``, as
    many more on either side as the solid top/bottom look-up needs; ``z0`` is the top of the
    layer below ``lo`` (0 for the first), ``keep`` the part of ``lo:hi`` it plans.
    """
    n = len(tops)
    margin = max(cfg.top_layers, cfg.bottom_layers)
    out = []
    for a, b in task_bounds(n):
        lo, hi = max(0, a - margin), min(n, b + margin)
        out.append((lo, hi, (float(tops[lo - 1]) if lo else 0.0), (a - lo, b - lo)))
    return out


def _forked_tasks(tops: np.ndarray, cfg: SliceSettings) -> list[tuple[Any, ...]]:
    """Arguments of :func:`_slice_and_plan` (after the job's key) for each task of a job."""
    return [(lo, hi, tops[lo:hi], z0, keep, cfg) for lo, hi, z0, keep in _task_spans(tops, cfg)]


class PlanningPool:
    """A forked process pool planning the toolpaths of one or more jobs (a cascade's parts).

    The workers fork once, at the first task, with every job's solids in memory, and serve all
    the jobs: a cascade pays the workers' start once, not once per part. The tasks of all the
    jobs form one stream, in job order (each job's in :func:`submission_order`; read back in
    layer order), with :data:`PLAN_AHEAD` tasks per worker submitted ahead of the one being
    read: while a part's last layers are planned, the next part's
    first ones are too, and no core waits at a part's end. Use as a context manager.

    Parameters
    ----------
    jobs : sequence of GcodeJob
        Or anything with ``solids``, ``mids``, ``tops`` and ``settings``.
    workers : int
        Processes, ≥ 2.
    """

    def __init__(self, jobs: Sequence[Any], workers: int) -> None:
        self._forked = [(list(j.solids), j.mids) for j in jobs]
        self._index = {id(j): k for k, j in enumerate(jobs)}
        self._tasks = [_forked_tasks(j.tops, j.settings) for j in jobs]
        self._layers = [len(j.tops) for j in jobs]
        # the stream: (job, task, its arguments), job by job in submission_order; the futures
        # of the submitted tasks by job, by task
        self._stream = [item for k in range(len(jobs)) for item in self._job_stream(k)]
        self._next = 0
        self._read: set[int] = set()
        self._futures: list[dict[int, Any]] = [{} for _ in jobs]
        self.workers = int(workers)
        self._pool: Any = None
        # retired pools, each with the thread shutting it down (see _retire)
        self._retired: list[tuple[Any, Any]] = []

    def key(self, job: Any) -> int:
        """The index of *job* among the pool's jobs."""
        return self._index[id(job)]

    def _job_stream(self, key: int) -> list[tuple[int, int, tuple[Any, ...]]]:
        tasks = self._tasks[key]
        return [(key, i, tasks[i]) for i in submission_order(self._layers[key])]

    def _submit_next(self) -> None:
        global _FORKED
        key, index, args = self._stream[self._next]
        self._next += 1
        frozen = False
        if self._pool is None:
            import concurrent.futures
            import gc
            import multiprocessing

            # np.unique imports numpy.ma on its first call (numpy ≥ 2.3): once here, where the
            # workers inherit it, not once in each worker (≈ 40 ms there, 15 ms here)
            import numpy.ma  # noqa: F401

            ctx = multiprocessing.get_context("fork")
            # never more processes than tasks: a fork pool starts them all at once, each with
            # the solids in memory (``--workers 64`` on fig5 forked 64)
            n = max(1, min(self.workers, len(self._stream)))
            self._pool = concurrent.futures.ProcessPoolExecutor(
                n, mp_context=ctx, initializer=_worker_gc
            )
            _FORKED = self._forked
            # Everything alive now goes to GC's permanent generation for the fork: the
            # workers' collections never walk the parent's objects (nor copy their pages).
            gc.freeze()
            frozen = True
        try:  # a fork pool starts all its workers in the first submit
            self._futures[key][index] = self._pool.submit(_slice_and_plan, key, *args)
        finally:
            _FORKED = None
            if frozen:
                gc.unfreeze()  # in the parent alone: the workers keep theirs frozen

    def results(self, key: int) -> Iterator[tuple[str, Any]]:
        """The results of job *key*'s tasks, in order (the first call forks the workers).

        A job read again has its tasks queued again, at the end of the stream.
        """
        if key in self._read:
            self._stream += self._job_stream(key)
        self._read.add(key)
        futures = self._futures[key]
        for index in range(len(self._tasks[key])):
            while index not in futures or self._in_flight() <= PLAN_AHEAD * self.workers:
                if self._next >= len(self._stream):
                    break
                self._submit_next()
            result = futures.pop(index).result()
            if self._next >= len(self._stream) and not self._in_flight():
                self._retire()
            yield result

    def _in_flight(self) -> int:
        return sum(len(f) for f in self._futures)

    def _retire(self) -> None:
        """No task is left anywhere: the workers exit while the caller writes the last layers
        (≈ 15 ms at the end otherwise). A job read again forks a new pool.

        The pool is shut down on a thread of its own, which waits for it: a
        ``shutdown(wait=False)`` forgets its manager thread, and a later
        ``shutdown(wait=True)`` then returns at once, so :meth:`close` did not wait for it.
        Still alive at exit, that thread made :func:`fabpore.cli.exit_now` take Python's
        slow exit, whose ``concurrent.futures`` hook could write to the pipe the thread was
        closing: a traceback ("Bad file descriptor") after 2 of 55 fig5 runs.
        """
        if self._pool is not None:
            import threading

            t = threading.Thread(
                target=self._pool.shutdown, name="fabpore-pool-retire", daemon=True
            )
            t.start()
            self._retired.append((self._pool, t))
            self._pool = None

    def close(self) -> None:
        """Stop the workers (pending tasks are cancelled) and wait for them to exit."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        while self._retired:
            self._retired.pop()[1].join()

    def __enter__(self) -> PlanningPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _geometry_planner(
    solids: Sequence[Any],
    tops: np.ndarray,
    mids: np.ndarray,
    cfg: SliceSettings,
    *,
    workers: int = 1,
    pool: PlanningPool | None = None,
    key: int = 0,
) -> Iterator[LayerPlan]:
    """Slice *solids* at the layers' mid-heights and plan each layer (the geometry stages).

    Layers are planned in tasks of :func:`plan_chunk` layers, by *workers* processes (forked) when
    more than one, or by *pool* (job *key* of a :class:`PlanningPool`); plans come back in layer
    order. Forked workers slice their tasks' layers themselves (the solids are inherited,
    nothing is pickled but the plans), so slicing runs in parallel too and planning starts at
    once.
    """
    import shapely.errors

    from fabpore import errors

    def unpack(result: tuple[str, Any]) -> list[LayerPlan]:
        kind, value = result
        if kind == "slice":
            lo, hi, msg = value
            raise errors.GeometryError(
                f"layers {lo}–{hi - 1} (z = {tops[lo]:.3f}–{tops[hi - 1]:.3f} mm)",
                f"slicing the solid failed in GEOS: {msg}",
            )
        if kind == "geos":
            k, msg = value
            raise errors.GeometryError(
                f"layer {k} (z = {tops[k]:.3f} mm)", f"planning the toolpath failed in GEOS: {msg}"
            )
        if kind == "error":
            name, where, what = value
            raise getattr(errors, name, errors.FabporeError)(where, what)
        if kind == "packed":
            from fabpore.paths import unpack_plans

            return unpack_plans(value)
        return value

    spans = _task_spans(tops, cfg)
    if pool is None and (workers <= 1 or len(spans) <= 1):
        sections = LazySections(solids, mids, cfg.slicer)
        for lo, hi, z0, keep in spans:
            try:
                secs, regs = sections[lo:hi], sections.regions(lo, hi)
            except shapely.errors.GEOSException as e:
                unpack(("slice", (lo, hi, str(e))))
            yield from unpack(_plan_chunk(secs, tops[lo:hi], z0, keep, lo, cfg, regs))
        return
    own = pool is None
    if pool is None:
        pool = PlanningPool([_Solids(solids, mids, tops, cfg)], workers)
        key = 0
    try:
        for result in pool.results(key):
            yield from unpack(result)
    finally:
        if own:
            pool.close()


@dataclass(frozen=True)
class _Solids:
    """What a :class:`PlanningPool` needs of a job: its solids, slicing heights, layer tops and
    settings."""

    solids: Sequence[Any]
    mids: np.ndarray
    tops: np.ndarray
    settings: SliceSettings


def make_jobs(
    solids: Sequence[Any],
    settings: SliceSettings,
    *,
    title: str = "",
    planner: Planner | None = None,
    one_job: bool = False,
    name: str | None = None,
    objects: Sequence[tuple[str, int]] = (),
) -> list[GcodeJob]:
    """Place *solids*, check safety, and make their jobs (one each, or one with ``nested``
    or *one_job*: all of them, placed as a whole, named *name*).

    *objects*: with *one_job*, the objects the solids make, in order: each one's name and
    how many of the solids it has (``--realizations``: a realization, or one of its parts);
    the G-code labels each one's beads (:attr:`fabpore.gcode.GcodeSettings.objects`).

    Parameters
    ----------
    solids : sequence of Solid
        In design coordinates.
    settings : SliceSettings
    title : str
        The design's name, for headers.
    planner : callable, optional
        ``planner(solids, tops, mids, settings)`` yielding LayerPlans; default: the slicer
        and toolpath stages.

    Raises
    ------
    SafetyError
        A part outside the build volume, a temperature above the printer's limits, or start/end
        G-code moving outside — before anything is sliced or written.
    """
    import numpy as np

    from fabpore.gcode import GcodeSettings, end_lines, start_lines
    from fabpore.profiles import effective_retraction
    from fabpore.safety import check_job
    from fabpore.slicer import layer_levels
    from fabpore.solid import used_vertices

    planner = planner or _geometry_planner
    if settings.nested and settings.slicer == "layers" and len(solids) > 1:
        # Each ring's 2D alpha shape reaches across the clearance where its chords are long
        # (fig6: 5 mm² of overlap in 5 of 25 layers): the parts would print fused.
        raise InputError(
            "--nested",
            "needs the solid slicer (this is slicer = 'layers'): per-cloud-layer 2D regions do "
            "not keep a cascade's clearance, neighbouring rings can overlap",
        )
    together = settings.nested or one_job
    groups: list[list[Any]] = [list(solids)] if together else [[s] for s in solids]
    jobs = []
    reached: set[Pause] = set()  # the pauses some job's layers pass
    lift = effective_retraction(settings.printer, settings.material).lift
    for group in groups:
        b = np.array([s.bounds for s in group])
        bounds = np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])
        offset = placement_offset(bounds, settings.printer, settings.placement)
        placed = [_shifted(s, offset) for s in group]
        height = float(bounds[1, 2] - bounds[0, 2])
        if height < LAYER_HEIGHT_MIN:  # one layer of that height would put the nozzle on the bed
            what = group[0].name if len(group) == 1 else (title or group[0].name)
            raise InputError(
                what,
                f"the part is {height:.4g} mm tall, lower than the thinnest layer "
                f"({LAYER_HEIGHT_MIN:g} mm): nothing to print",
            )
        tops, mids = layer_levels(
            0.0,
            height,
            layer_height=settings.layer_height,
            first_layer_height=settings.first_layer_height,
        )
        if one_job and name:
            job_name = name
        else:
            job_name = group[0].name if len(group) == 1 else (title or group[0].name)
        pauses = pause_layers(tops, settings.pauses, where=settings.pauses_from)
        reached.update(p for _, p in pauses)
        footprints = []
        if one_job and len(objects) > 1:
            at = 0
            for obj_name, n in objects:  # each one's XY bounds, a line width round
                ob = np.array([s.bounds for s in placed[at : at + n]])
                lo, hi = ob[:, 0, :2].min(axis=0), ob[:, 1, :2].max(axis=0)
                w = settings.line_width
                footprints.append((obj_name, lo[0] - w, lo[1] - w, hi[0] + w, hi[1] + w))
                at += n
        gs = GcodeSettings(
            printer=settings.printer,
            material=settings.material,
            layers=len(tops),
            layer_height=settings.layer_height,
            first_layer_height=settings.first_layer_height,
            line_width=settings.line_width,
            print_max_z=float(tops[-1]) if len(tops) else 0.0,
            title=f"{title} / {job_name}" if title and title != job_name else job_name,
            slicer=settings.slicer,
            travel=settings.travel,
            overhang_speed=settings.overhang_speed,
            min_layer_time=settings.min_layer_time,
            min_print_speed=settings.min_print_speed,
            elephant_foot=settings.elephant_foot,
            objects=tuple(footprints),
            pauses=pauses,
        )
        pts = np.concatenate(
            [np.asarray(s.points)[used_vertices(len(s.points), s.tets)] for s in placed]
        )
        check_job(
            pts,
            tops,
            settings.printer,
            settings.material,
            lift=lift,
            fixed_lines=start_lines(gs),
            end_lines=end_lines(gs),
            where=job_name,
        )
        if settings.adhesion() is not None:
            _check_adhesion(placed, mids, settings, where=job_name)
        jobs.append(
            GcodeJob(
                name=job_name,
                layers=len(tops),
                printer=settings.printer,
                material=settings.material,
                settings=settings,
                gcode_settings=gs,
                solids=placed,
                tops=tops,
                mids=mids,
                planner=planner,
            )
        )
    for pause in settings.pauses:
        if pause not in reached:
            top = max(float(j.tops[-1]) for j in jobs) if jobs else 0.0
            last = max(len(j.tops) for j in jobs) - 1 if jobs else 0
            what = (
                f"layer {pause.layer} is past the last layer ({last})"
                if pause.z is None
                else f"{pause.z:g} mm is at or above the top of the print ({top:g} mm)"
            )
            raise InputError(settings.pauses_from, f"{what}: no layer follows it")
    return jobs


def pause_layers(
    tops: np.ndarray, pauses: Sequence[Pause], *, where: str = "--pause-at"
) -> tuple[tuple[int, Pause], ...]:
    """The layer each pause comes before: the first whose top is above its height.

    Parameters
    ----------
    tops : (L,) float64
        Each layer's top (the nozzle's height), mm over the bed.
    pauses : sequence of Pause

    Returns
    -------
    tuple of (int, Pause)
        In layer order; pauses at or above the last layer's top are left out (a shorter part
        of a cascade: :func:`make_jobs` refuses a pause no part reaches).

    Raises
    ------
    InputError
        A pause below the first layer's top (nothing is printed yet), or two before one layer.
    """
    import numpy as np

    out: dict[int, Pause] = {}
    for pause in pauses:
        if pause.z is None:  # before a layer by its number (≥ 1: the parser's)
            k = int(pause.layer or 0)
        else:
            k = int(np.searchsorted(tops, pause.z + LAYER_Z_TOL, side="left"))
        if k == 0:
            raise InputError(
                where,
                f"{pause.label} is below the first layer's top ({float(tops[0]):g} mm): "
                "nothing is printed before it",
            )
        if k >= len(tops):
            continue
        if k in out:
            raise InputError(
                where,
                f"{out[k].label} and {pause.label} both pause before layer {k} (its top at "
                f"{float(tops[k]):g} mm): give one",
            )
        out[k] = pause
    return tuple(sorted(out.items()))


#: Heights within this of a layer's top count as that top (mm): ``--pause-at 10`` with layers
#: at 9.8, 10.0, 10.2 pauses after the layer at 10.0, whatever the rounding of the tops.
LAYER_Z_TOL = 1e-6


def _check_adhesion(
    placed: list[Any], mids: np.ndarray, settings: SliceSettings, *, where: str
) -> None:
    """Refuse a skirt or brim that would leave the bed: the first layer's section, its
    bounding box grown by what they reach (:func:`fabpore.adhesion.footprint_margin`)."""
    import numpy as np
    import shapely

    from fabpore.adhesion import footprint_margin
    from fabpore.safety import check_placement
    from fabpore.toolpath import flow_spacing

    if not len(mids):
        return
    first = sections_at(placed, mids[:1], settings.slicer)[0]
    if first.is_empty:
        return
    w = settings.line_width
    m = footprint_margin(
        w=w,
        s=flow_spacing(w, settings.first_layer_height),
        skirt=settings.skirt,
        skirt_distance=settings.skirt_distance,
        brim=settings.brim,
    )
    x0, y0, x1, y1 = shapely.bounds(first).tolist()
    corners = np.array([[x0 - m, y0 - m, 0.0], [x1 + m, y1 + m, 0.0]])
    check_placement(corners, mids[:1], settings.printer, where=f"{where} (skirt and brim)")


def gcode_jobs(
    design: Any,
    options: SliceOptions,
    *,
    realization: int | None = None,
    seed: int | None = None,
    executor: Any = None,
) -> list[GcodeJob]:
    """The G-code jobs of a design: one per part, or one for all with ``options.nested``.

    Builds the solids and checks the safety envelope (build volume, temperatures) up front:
    a job that is returned can be streamed at once.

    Parameters
    ----------
    design : fabpore.design.Design
    options : SliceOptions
        Command-line overrides.
    realization, seed : int, optional
        Override the design's.
    executor : optional
        Runs the z-slabs of a large alpha complex (anything with ``.map``: a process pool,
        a Dask client's executor); see :func:`fabpore.model.build_solids`.

    Raises
    ------
    ProfileError, InputError, SafetyError
        Exit code 2.
    """
    from fabpore.delaunay import on_hxt
    from fabpore.model import build_solids

    settings = resolve_settings(design.print, options, design=str(design.source or design.name))
    batch = options.realizations
    warm = _Warmup()
    on_hxt(warm.start)
    try:
        if batch is None:
            solids = build_solids(design, realization=realization, seed=seed, executor=executor)
        else:
            name, units, unit_names = realization_batch(
                design,
                batch,
                realization=realization,
                seed=seed,
                executor=executor,
                together=settings.nested,
            )
    finally:
        on_hxt(warm.start, remove=True)
        warm.finish()
    if batch is None:
        return make_jobs(solids, settings, title=design.name)
    gap = options.spacing if options.spacing is not None else BATCH_SPACING + 2 * settings.brim
    arranged = arrange(units, settings.printer, gap, where=f"--realizations {batch}")
    # the objects: each realization (its parts together), or each part of each
    objects = [(n, len(unit)) for n, unit in zip(unit_names, units, strict=True)]
    return make_jobs(
        arranged, settings, title=design.name, one_job=True, name=name, objects=objects
    )


#: Realizations one ``--realizations`` batch may hold (a grid of a thousand parts is already
#: more than any bed takes but the smallest; each is built before the grid is measured).
BATCH_MAX = 1000


def realization_batch(
    design: Any,
    text: str,
    *,
    realization: int | None,
    seed: int | None,
    executor: Any = None,
    together: bool,
) -> tuple[str, list[list[Any]], list[str]]:
    """The solids of ``--realizations TEXT`` (:func:`fabpore.sweep.parse_realizations`): the
    batch's name ``DESIGN-rA-(B−1)``, its units for :func:`arrange`, each realization's
    parts together (*together*) or each part on its own, and each unit's name (``DESIGN-rT``
    together, ``PART-rT`` on its own).

    Raises
    ------
    InputError
        A malformed range, or ``--realization`` given too.
    """
    from fabpore.model import build_solids
    from fabpore.sweep import parse_realizations

    batch = parse_realizations(text)
    if realization is not None:
        raise InputError("--realizations", "give it or --realization, not both")
    if len(batch) > BATCH_MAX:  # each is built before the grid is measured against the bed
        raise InputError(
            f"--realizations {text}",
            f"{len(batch):,} realizations, more than the {BATCH_MAX:,} a batch may hold",
        )
    units: list[list[Any]] = []
    names: list[str] = []
    for t in batch:
        parts = build_solids(design, realization=t, seed=seed, executor=executor)
        units += [parts] if together else [[p] for p in parts]
        names += [f"{design.name}-r{t}"] if together else [f"{p.name}-r{t}" for p in parts]
    return f"{design.name}-r{batch.start}-{batch.stop - 1}", units, names


def arrange(
    units: Sequence[Sequence[Any]],
    printer: PrinterProfile | None,
    gap: float,
    *,
    where: str,
) -> list[Any]:
    """Solids placed side by side on a grid, each *unit* (its solids together) in a cell.

    The cells are the largest unit's footprint plus *gap*; the grid takes the number of
    columns that fits the bed best, in reading order from the back left (row 0 at the back,
    highest y), centred where the units are (the mean of their footprints' centres: with
    ``--placement design`` the batch stays round the design's own place); each unit's
    footprint is centred in its cell and its bottom brought to z = 0. :func:`make_jobs` then
    places the grid as a whole.

    Parameters
    ----------
    units : sequence of sequence of Solid
    printer : PrinterProfile or None
        Its bed sets the grid's shape, and the grid must fit it; None: the squarest grid, any
        size (a batch of meshes, ``fabpore model --realizations``).
    gap : float
        Between neighbouring footprints, mm.
    where : str
        Named in the error.

    Returns
    -------
    list of Solid
        Every unit's solids, shifted, in order.

    Raises
    ------
    SafetyError
        When the grid does not fit the bed.
    """
    import numpy as np

    from fabpore.errors import SafetyError

    boxes = []
    for unit in units:
        b = np.array([s.bounds for s in unit])
        boxes.append(np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)]))
    size = np.max([hi - lo for lo, hi in boxes], axis=0)
    cw, cd = float(size[0]) + gap, float(size[1]) + gap
    bx, by = (printer.build_volume[0], printer.build_volume[1]) if printer else (1.0, 1.0)
    n = len(units)

    def extent(c: int) -> tuple[float, float]:
        return c * cw - gap, math.ceil(n / c) * cd - gap

    cols = min(range(1, n + 1), key=lambda c: (max(extent(c)[0] / bx, extent(c)[1] / by), c))
    rows = math.ceil(n / cols)
    ex, ey = extent(cols)
    if printer is not None and (ex > bx or ey > by):
        raise SafetyError(
            where,
            f"{n} parts of {size[0]:.1f} × {size[1]:.1f} mm need {cols} × {rows} cells, "
            f"{ex:.1f} × {ey:.1f} mm with a {gap:g} mm gap; the bed is {bx:g} × {by:g} mm",
        )
    # the grid's centre: where the units are (a design's own place, for --placement design)
    ox, oy = np.mean([(lo[:2] + hi[:2]) / 2 for lo, hi in boxes], axis=0).tolist()
    out = []
    for i, (unit, (lo, hi)) in enumerate(zip(units, boxes, strict=True)):
        row, col = divmod(i, cols)
        cx, cy = ox + (col - (cols - 1) / 2) * cw, oy + ((rows - 1) / 2 - row) * cd
        shift = np.array([cx - (lo[0] + hi[0]) / 2, cy - (lo[1] + hi[1]) / 2, -lo[2]])
        out += [_shifted(s, shift) for s in unit]
    return out


#: Modules a G-code job needs after its solid is built: the writer's, the planning workers'
#: (they inherit them through the fork) and the pool's. At 50k, ≈ 55 ms of imports in the
#: parent after the tetrahedralisation and ≈ 20 ms in each worker.
_WARM_MODULES = (
    "numpy.ma",  # np.unique's, on its first call (numpy ≥ 2.3)
    "numpy.strings",
    "fabpore.gcode",
    "fabpore.safety",
    "fabpore.paths",
    "fabpore.toolpath",
    "concurrent.futures.process",
    "multiprocessing.context",
)


class _Warmup:
    """Imports :data:`_WARM_MODULES` on a thread while HXT tetrahedralises, then builds the
    G-code writer's number tables (:func:`fabpore.gcode.warm_number_tables`).

    HXT's C call releases the GIL and leaves the other core idle (≈ 0.2 s at 50k): the imports
    and tables then cost no time. :meth:`start` is what :func:`fabpore.delaunay.on_hxt`
    calls; without HXT (a convex hull, Qhull) no thread starts and the modules are imported
    where used, as ever. :meth:`finish` joins the thread before the caller goes on: before
    any fork (a thread importing at a fork could leave a module lock held in the child), and
    none is alive while a slab pool forks (slabs use Qhull).
    """

    def __init__(self) -> None:
        self._thread: Any = None

    def start(self) -> None:
        """Start importing on a thread (once)."""
        import threading

        if self._thread is None:
            self._thread = threading.Thread(target=_import_all, name="fabpore-warmup")
            self._thread.start()

    def finish(self) -> None:
        """Wait for the imports, if they started."""
        if self._thread is not None:
            self._thread.join()


def _import_all() -> None:
    import importlib

    for name in _WARM_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:  # the real import, later, says what is wrong
            return
    from fabpore.gcode import warm_number_tables

    warm_number_tables()
