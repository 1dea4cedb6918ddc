"""How faithfully a G-code file prints a design: its beads against the solid's exact sections.

Any slicer's file (fabpore's, PrusaSlicer's, CuraEngine's: what :mod:`fabpore.gcodeio`
reads) is compared layer by layer with the design it claims to print:

- each layer's **deposit** is the area its beads cover: every extruding segment buffered by
  half the width its E implies (the flow model of :mod:`fabpore.gcodeio`), round caps, as a
  bead leaves it; skirts, brims, supports, wipe and prime towers and custom (purge) moves are
  left out (:data:`EXCLUDED_KINDS`);
- the **section** is the solid's exact cross-section at the layer's mid-height (the part's
  base on the bed at z = 0), moved in XY by one shift for the whole file: the one of most
  overlap (:func:`_best_shift`, from the middle of the two extents; slicers place a part
  where they like, fabpore at the bed's centre);
- per layer: the intersection over union of the two (**IoU**), the share of the section
  covered, the share of the deposit outside it, the share of the section's edges (outer and
  the holes') the beads reach (**outline**: where the walls are, with or without infill), and
  the section's **pores** (its holes of at least :data:`MIN_PORE_AREA`): a pore is **open**
  when at least half its area is left uncovered (:data:`PORE_OPEN_SHARE`). A through-pore
  that survives slicing is open in every layer it crosses; one a slicer fills is not.

The issue's acceptance measures fidelity from the toolpaths (IoU ≥ 0.9 on fig3a and fig3b);
this module measures it from the file a printer receives, for any slicer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely

from fabpore import offset
from fabpore.errors import InputError
from fabpore.gcodeio import GcodeRead, ReadPath

if TYPE_CHECKING:
    from fabpore.printed import VoxelGrid

__all__ = [
    "EXCLUDED_KINDS",
    "MIN_PORE_AREA",
    "PORE_OPEN_SHARE",
    "Aligned",
    "Fidelity",
    "LayerFidelity",
    "align",
    "axis_of",
    "beads",
    "compare",
    "deposit_region",
    "describe",
    "excluded",
    "holes",
    "measure",
    "measure_layer",
    "percent",
    "rays",
]

#: ``;TYPE:`` words (lower case, as part of the kind) whose moves are not the part: skirt and
#: brim (fabpore ``skirt``/``brim``, PrusaSlicer ``Skirt/Brim``, Cura ``SKIRT``), support
#: (``Support material``, ``SUPPORT-INTERFACE``), wipe and prime towers, and custom G-code
#: (PrusaSlicer's ``Custom``: the purge line).
EXCLUDED_KINDS = ("skirt", "brim", "support", "wipe", "prime", "purge", "custom")

#: Smallest hole of a section counted as a pore, mm² (a disc of about 0.11 mm diameter).
MIN_PORE_AREA = 0.01

#: A pore is open in a layer when at least this share of its area is left uncovered.
PORE_OPEN_SHARE = 0.5

#: A section's edge counts as reached where the point this far inside it lies in a bead, mm.
OUTLINE_TOL = 0.05

#: The edges are looked at in pieces of at most this length, mm.
OUTLINE_STEP = 0.05

#: Widths within this of a run's first (mm) are buffered as one line (see :func:`deposit_region`).
WIDTH_TOL = 0.01

#: Layers the alignment (:func:`_best_shift`) looks at, and its first and last step, mm.
ALIGN_LAYERS = 5
ALIGN_STEP = 0.25
ALIGN_TOL = 0.004

#: The windows' rays (:func:`axis_of`) are this far apart along the outer radius, mm.
WINDOW_STEP = 0.05

#: Parts of a section narrower than this do not stop a window's ray, mm: the alpha
#: complex's slivers, microns thick, that no slicer prints (fabpore drops what is narrower
#: than 0.05 line widths, 0.0225 mm at 0.45).
WINDOW_MIN_WALL = 0.02

#: Most a file's deposit may overhang the design's extent (each side, mm) before it is
#: refused as a print of something else (another design, several parts or objects).
EXTENT_SLACK = 5.0


def excluded(kind: str) -> bool:
    """Whether moves of the ``;TYPE:`` *kind* are left out of the part (see EXCLUDED_KINDS)."""
    k = kind.lower()
    return any(word in k for word in EXCLUDED_KINDS)


def deposit_region(paths: Sequence[ReadPath]) -> Any:
    """The area the beads of *paths* cover: each segment buffered by half its width, round
    caps and joins, unioned; a region (:mod:`fabpore.offset`), empty when there are none.

    Consecutive segments of a path whose widths stay within :data:`WIDTH_TOL` of the first
    are buffered as one line by their mean half width (a loop or a line of one width is one
    piece, its self-overlaps resolved by the buffer): 20-30 × fewer pieces than one a
    segment, for what E's five decimals make a width noise of microns anyway. The pieces
    are merged by Clipper (non-zero winding), 5-10 × faster than GEOS's union of the
    overlapping lines of solid infill.

    Parameters
    ----------
    paths : sequence of ReadPath
        Runs of extruding moves; ``xy`` (k, 2) and ``width`` (k − 1,) each.

    Returns
    -------
    CrossSection
    """
    coords: list[np.ndarray] = []
    half: list[float] = []
    for p in paths:
        w = p.width
        ok = np.isfinite(w) & (w > 0)  # a bead of unknown width is left out
        start, n = 0, len(w)
        while start < n:
            if not ok[start]:
                start += 1
                continue
            ref = w[start]
            stop = start + 1
            while stop < n and ok[stop] and abs(w[stop] - ref) <= WIDTH_TOL:
                stop += 1
            coords.append(p.xy[start : stop + 1])
            half.append(0.5 * float(w[start:stop].mean()))
            start = stop
    if not coords:
        return offset.empty()
    lines = shapely.linestrings(
        np.concatenate(coords), indices=np.repeat(np.arange(len(coords)), [len(c) for c in coords])
    )
    pieces = shapely.orient_polygons(shapely.buffer(lines, np.array(half), quad_segs=3))
    return offset.union_paths(offset.ring_paths(pieces))


def beads(dep: Any) -> Any:
    """A deposit region (:func:`deposit_region`) as shapely polygons (a MultiPolygon)."""
    return shapely.multipolygons(list(offset.polygons(dep)[0]))


def holes(section: Any, min_area: float = MIN_PORE_AREA) -> np.ndarray:
    """The holes of *section*'s polygons as polygons, (k,) object array, each at least
    *min_area* mm²."""
    parts = shapely.get_parts(section)
    rings = [r for p in parts if isinstance(p, shapely.Polygon) for r in p.interiors]
    if not rings:
        return np.empty(0, dtype=object)
    polys = shapely.polygons(rings)
    return polys[shapely.area(polys) >= min_area]


@dataclass(frozen=True)
class LayerFidelity:
    """One layer of a file against the design.

    Attributes
    ----------
    index : int
        The file's layer (``;LAYER:`` as read).
    z, height : float
        Its extrusions' height and thickness, mm.
    section_area, deposit_area, covered_area : float
        The section's area, the deposit's, and their intersection's, mm².
    pores, pores_open : int
        The section's pores, and those left open.
    pore_area, pore_area_open : float
        Their area, and the part of it left uncovered, mm².
    outline, outline_covered : float
        The length of the section's edges (outer and the holes'), and of the part of them
        within :data:`OUTLINE_TOL` of the deposit, mm: where the walls are, with or without
        infill.
    pore_shapes : (pores,) object
        The pores (shapely polygons, moved into place), for :meth:`Fidelity.columns`.
    pore_open : (pores,) bool
        Which of them are open.
    ray_design, ray_print : (n_θ,) bool
        The rays from the design's axis (:func:`axis_of`) at each angle that meet the
        section (its parts at least :data:`WINDOW_MIN_WALL` wide), and the deposit, between
        the axis's radii: a ray that meets neither is a window the print keeps (empty
        without an axis).
    """

    index: int
    z: float
    height: float
    section_area: float
    deposit_area: float
    covered_area: float
    pores: int
    pores_open: int
    pore_area: float
    pore_area_open: float
    outline: float
    outline_covered: float
    pore_shapes: np.ndarray = field(
        default_factory=lambda: np.empty(0, dtype=object), repr=False, compare=False
    )
    pore_open: np.ndarray = field(
        default_factory=lambda: np.empty(0, dtype=bool), repr=False, compare=False
    )
    ray_design: np.ndarray = field(
        default_factory=lambda: np.empty(0, dtype=bool), repr=False, compare=False
    )
    ray_print: np.ndarray = field(
        default_factory=lambda: np.empty(0, dtype=bool), repr=False, compare=False
    )

    @property
    def iou(self) -> float:
        """Intersection over union of section and deposit (1 when both are empty)."""
        union = self.section_area + self.deposit_area - self.covered_area
        return self.covered_area / union if union > 0 else 1.0

    @property
    def covered_share(self) -> float:
        """The share of the section the beads cover (0 for an empty section)."""
        return self.covered_area / self.section_area if self.section_area > 0 else 0.0

    @property
    def outside_share(self) -> float:
        """The share of the deposit outside the section (0 for an empty deposit)."""
        dep = self.deposit_area
        return (dep - self.covered_area) / dep if dep > 0 else 0.0

    @property
    def outline_share(self) -> float:
        """The share of the section's edges the beads reach (1 when it has none)."""
        return self.outline_covered / self.outline if self.outline else 1.0

    def as_dict(self) -> dict[str, Any]:
        """The ``info --json`` entry of the layer (areas in mm², rounded)."""
        return {
            "layer": self.index,
            "z": round(self.z, 4),
            "iou": round(self.iou, 5),
            "section_area": round(self.section_area, 4),
            "deposit_area": round(self.deposit_area, 4),
            "covered_area": round(self.covered_area, 4),
            "pores": self.pores,
            "pores_open": self.pores_open,
            "outline_share": round(self.outline_share, 5),
        }


@dataclass(frozen=True)
class Fidelity:
    """A whole file against the design.

    Attributes
    ----------
    layers : list of LayerFidelity
        The file's layers that extrude, in order.
    shift : (2,) float64
        What was added to the design's XY to put it where the file prints it, mm.
    height : float
        The design's height (its solids' base to top), mm.
    excluded_mm : float
        Filament of the moves left out (EXCLUDED_KINDS), mm.
    extruded_mm : float
        Filament of the moves compared, mm.
    voxels : dict or None
        The print's voxel figures against the design's (:func:`fabpore.printed.compare`),
        when :func:`compare` was given a grid.
    """

    layers: list[LayerFidelity]
    shift: np.ndarray
    height: float
    excluded_mm: float
    extruded_mm: float
    voxels: dict[str, Any] | None = None

    @property
    def printed_height(self) -> float:
        """The top of the file's last extruding layer, mm."""
        return max((lay.z for lay in self.layers), default=0.0)

    @property
    def iou_mean(self) -> float:
        """Mean of the layers' IoU."""
        return float(np.mean([lay.iou for lay in self.layers])) if self.layers else 0.0

    @property
    def iou_min(self) -> tuple[float, int]:
        """The lowest layer IoU and its layer."""
        if not self.layers:
            return 0.0, -1
        worst = min(self.layers, key=lambda lay: lay.iou)
        return worst.iou, worst.index

    def _sum(self, name: str, weighted: bool = True) -> float:
        return float(
            sum(getattr(lay, name) * (lay.height if weighted else 1.0) for lay in self.layers)
        )

    @property
    def iou_volume(self) -> float:
        """IoU of the volumes: layer areas weighted by their thickness."""
        union = self._sum("section_area") + self._sum("deposit_area") - self._sum("covered_area")
        return self._sum("covered_area") / union if union > 0 else 1.0

    @property
    def covered_share(self) -> float:
        """The share of the design's volume (over the layers printed) the beads cover."""
        sec = self._sum("section_area")
        return self._sum("covered_area") / sec if sec > 0 else 0.0

    @property
    def outside_share(self) -> float:
        """The share of the deposited volume outside the design."""
        dep = self._sum("deposit_area")
        return (dep - self._sum("covered_area")) / dep if dep > 0 else 0.0

    @property
    def outline_share(self) -> float:
        """The share of the design's walls (edge length × layer thickness) the beads reach."""
        total = self._sum("outline")
        return self._sum("outline_covered") / total if total > 0 else 0.0

    @property
    def pores(self) -> int:
        """Pores over all layers."""
        return int(self._sum("pores", weighted=False))

    @property
    def pores_open(self) -> int:
        """Of which left open."""
        return int(self._sum("pores_open", weighted=False))

    @property
    def pore_volume_open_share(self) -> float:
        """The share of the pores' volume left uncovered (1 when there are no pores)."""
        total = self._sum("pore_area")
        return self._sum("pore_area_open") / total if total > 0 else 1.0

    def ray_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Every layer's rays, (layers, n_θ) bool each: ``(design, print)`` meet material."""
        lay = [x for x in self.layers if len(x.ray_design)]
        if not lay:
            return np.zeros((0, 0), dtype=bool), np.zeros((0, 0), dtype=bool)
        return np.stack([x.ray_design for x in lay]), np.stack([x.ray_print for x in lay])

    def windows(self) -> dict[str, float | None]:
        """The windows through the wall seen from the design's axis, over all layers: the
        shares of rays that meet no material, designed and printed (``see_through_design``,
        ``see_through_print``), of the design's windows the print keeps (``windows_kept``)
        and of the design's wall it has (``wall_kept``); None where there is none to share."""
        d, p = self.ray_map()

        def share(a: np.ndarray, b: np.ndarray) -> float | None:
            n = int(np.count_nonzero(b))
            return round(int(np.count_nonzero(a & b)) / n, 5) if n else None

        every = np.ones_like(d)
        return {
            "see_through_design": share(~d, every),
            "see_through_print": share(~p, every),
            "windows_kept": share(~p, ~d),
            "wall_kept": share(p, d),
        }

    def columns(self) -> tuple[int, int, int, int]:
        """The pores as columns through the layers: ``(columns, columns open in every layer
        they cross, columns from the file's first part layer to its last, open paths from
        the first layer to the last)``.

        A pore of one layer and one of the next belong to one column when they overlap
        (their intersection has area); a column is its pores linked that way, so a channel
        that splits or merges is one column. A column from the first layer to the last is a
        vertical through-pore of the print (a ring's bore among them); it stays open when
        its open pores alone still link the first layer to the last (a closed cell beside it
        that a slicer fills does not shut it; a layer that fills the channel does).
        """
        from fabpore.graph import components

        pores = [lay.pores for lay in self.layers]
        n = sum(pores)
        if not n:
            return 0, 0, 0, 0
        base = np.cumsum([0, *pores])
        here, there = [], []  # overlapping pores of consecutive layers, as global indices
        for k in range(len(self.layers) - 1):
            a, b = self.layers[k], self.layers[k + 1]
            if not (a.pores and b.pores):
                continue
            i, j = shapely.STRtree(b.pore_shapes).query(a.pore_shapes, predicate="intersects")
            if len(i):
                ok = shapely.area(shapely.intersection(a.pore_shapes[i], b.pore_shapes[j])) > 0
                here.append(base[k] + i[ok])
                there.append(base[k + 1] + j[ok])
        ea = np.concatenate(here) if here else np.empty(0, dtype=np.int64)
        eb = np.concatenate(there) if there else np.empty(0, dtype=np.int64)
        is_open = np.concatenate([lay.pore_open for lay in self.layers if lay.pores])
        layer_of = np.repeat(np.arange(len(self.layers)), pores)
        last = len(self.layers) - 1

        def spanning(count: int, labels: np.ndarray, keep: np.ndarray) -> int:
            """Columns whose *keep* pores reach from the first layer to the last."""
            lo, hi = np.full(count, last + 1), np.full(count, -1)
            np.minimum.at(lo, labels[keep], layer_of[keep])
            np.maximum.at(hi, labels[keep], layer_of[keep])
            return int(((lo == 0) & (hi == last)).sum())

        count, labels = components(n, ea, eb)
        shut = np.bincount(labels, weights=~is_open, minlength=count) > 0
        both = is_open[ea] & is_open[eb]  # the open pores' own links
        o_count, o_labels = components(n, ea[both], eb[both])
        every = np.ones(n, dtype=bool)
        return (
            count,
            int((~shut).sum()),
            spanning(count, labels, every),
            spanning(o_count, o_labels, is_open),
        )

    def summary(self) -> dict[str, Any]:
        """The ``info --json`` figures of the file (without its per-layer list)."""
        worst, at = self.iou_min
        cols, cols_open, through, through_open = self.columns()
        return {
            "layers": len(self.layers),
            "height": round(self.height, 4),
            "printed_height": round(self.printed_height, 4),
            "shift": [round(float(v), 4) for v in self.shift],
            "iou_mean": round(self.iou_mean, 5),
            "iou_min": round(worst, 5),
            "iou_min_layer": at,
            "iou_volume": round(self.iou_volume, 5),
            "covered_share": round(self.covered_share, 5),
            "outside_share": round(self.outside_share, 5),
            "outline_share": round(self.outline_share, 5),
            "pores": self.pores,
            "pores_open": self.pores_open,
            "pore_volume_open_share": round(self.pore_volume_open_share, 5),
            "pore_columns": cols,
            "pore_columns_open": cols_open,
            "through_columns": through,
            "through_columns_open": through_open,
            **self.windows(),
            "extruded_mm": round(self.extruded_mm, 3),
            "excluded_mm": round(self.excluded_mm, 3),
            **({} if self.voxels is None else {"voxels": self.voxels}),
        }


def axis_of(solids: Sequence[Any]) -> tuple[np.ndarray, float, float]:
    """The axis the windows are seen from, and the radii between which a ray looks for
    material: ``(centre (2,), r_in, r_out)`` in design coordinates — the envelopes' annulus
    (the first's centre; the least inner and the largest outer radius), else the middle of
    the points' XY extent, from 0 to the farthest point."""
    rings = [s.meta.get("envelope") for s in solids]
    annuli = [e for e in rings if e is not None and e.kind == "annulus"]
    if annuli and len(annuli) == len(rings):
        return (
            np.asarray(annuli[0].center, dtype=np.float64),
            float(min(e.r_inner for e in annuli)),
            float(max(e.r_outer for e in annuli)),
        )
    xy = np.concatenate([s.points[:, :2] for s in solids])
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    return centre, 0.0, float(np.hypot(*(xy - centre).T).max())


def rays(axis: tuple[np.ndarray, float, float]) -> np.ndarray:
    """The rays of the windows (:func:`axis_of`): (n_θ,) shapely LineStrings from the inner
    to the outer radius, :data:`WINDOW_STEP` apart on the outer one (at least 64), at
    angles (k + ½) 2π / n_θ."""
    centre, r_in, r_out = axis
    n = max(64, math.ceil(2 * math.pi * r_out / WINDOW_STEP))
    theta = 2 * math.pi * (np.arange(n) + 0.5) / n
    u = np.c_[np.cos(theta), np.sin(theta)]
    ends = np.stack([centre + r_in * u, centre + r_out * u], axis=1)
    return shapely.linestrings(ends)


def _layer(
    index: int, z: float, height: float, section: Any, dep: Any, lines: np.ndarray | None = None
) -> LayerFidelity:
    """One layer's figures: *section* (shapely, moved into place) against the deposit *dep*
    (a region); with the windows' *lines* (:func:`rays`, moved into place), which of them
    meet each."""
    sec = offset.region(section)
    sec_area, dep_area = float(sec.area()), float(dep.area())
    covered = float((sec ^ dep).area()) if sec_area > 0 and dep_area > 0 else 0.0
    h = holes(section)
    n_open, pore_area, open_area = 0, 0.0, 0.0
    is_open = np.zeros(len(h), dtype=bool)
    if len(h):
        areas = shapely.area(h)
        pore_area = float(areas.sum())
        filled = np.zeros(len(h))
        if dep_area > 0:
            # one boolean for all the holes, its pieces given back to the holes they lie in
            inside, _ = offset.polygons(offset.region(h) ^ dep)
            if len(inside):
                reps = shapely.point_on_surface(inside)
                piece, hole_of = shapely.STRtree(h).query(reps, predicate="within")
                np.add.at(filled, hole_of, shapely.area(inside)[piece])
        left = np.clip(areas - filled, 0.0, None)
        is_open = left >= PORE_OPEN_SHARE * areas
        n_open = int(np.count_nonzero(is_open))
        open_area = float(left.sum())
    # the edges' pieces whose point OUTLINE_TOL inside the section (to the left of a ring
    # oriented with its material on the left) lies in a bead: the walls are there
    edge = shapely.segmentize(shapely.boundary(shapely.orient_polygons(section)), OUTLINE_STEP)
    outline = float(shapely.length(edge))
    reached = 0.0
    zone = None  # the beads as shapely polygons, prepared: for the edges and the rays
    if dep_area > 0 and (outline > 0 or lines is not None):
        zone = beads(dep)
        shapely.prepare(zone)
    if outline > 0 and zone is not None:
        line = shapely.get_parts(edge)
        xy = shapely.get_coordinates(line)
        starts = np.ones(len(xy), dtype=bool)
        starts[np.cumsum(shapely.get_num_coordinates(line)) - 1] = False  # a part's last vertex
        i = np.flatnonzero(starts)
        d = xy[i + 1] - xy[i]
        length = np.hypot(d[:, 0], d[:, 1])
        ok = length > 0
        i, d, length = i[ok], d[ok], length[ok]
        probe = xy[i] + 0.5 * d + OUTLINE_TOL * np.c_[-d[:, 1], d[:, 0]] / length[:, None]
        reached = float(length[shapely.contains_xy(zone, probe[:, 0], probe[:, 1])].sum())
    ray_d = ray_p = np.empty(0, dtype=bool)
    if lines is not None:
        ray_d, ray_p = np.zeros(len(lines), dtype=bool), np.zeros(len(lines), dtype=bool)
        wall = offset.opening(sec, 0.5 * WINDOW_MIN_WALL, "round") if sec_area > 0 else sec
        if not wall.is_empty():
            solid = beads(wall)
            shapely.prepare(solid)
            ray_d = shapely.intersects(solid, lines)
        if zone is not None:
            ray_p = shapely.intersects(zone, lines)
    return LayerFidelity(
        index, z, height, sec_area, dep_area, covered, len(h), n_open, pore_area, open_area,
        outline, reached, h, is_open, ray_d, ray_p,
    )  # fmt: skip


@dataclass(frozen=True)
class Aligned:
    """A file's part layers with the design's sections moved onto them (:func:`align`).

    Attributes
    ----------
    layers : list of (ReadLayer, list of ReadPath)
        The file's layers that extrude part of the design, each with those paths.
    sections : list of shapely geometry
        The design's section at each of those layers' mid-heights, moved by *shift*.
    shift : (2,) float64
        What was added to the design's XY, mm.
    height : float
        The design's height, mm.
    excluded_mm, extruded_mm : float
        Filament left out (:data:`EXCLUDED_KINDS`) and compared, mm.
    base : float
        The design's lowest z (the file's z = 0), mm.
    axis : (centre (2,), r_in, r_out)
        The design's axis for the windows (:func:`axis_of`), design coordinates.
    """

    layers: list[tuple[Any, list[ReadPath]]]
    sections: list[Any]
    shift: np.ndarray
    height: float
    excluded_mm: float
    extruded_mm: float
    base: float
    axis: tuple[np.ndarray, float, float]


def align(solids: Sequence[Any], read: GcodeRead, *, where: str) -> Aligned:
    """The layers of the file *read* (paths kept) and the union of *solids* (design
    coordinates) sliced at their mid-heights and moved onto them by the shift of most overlap.

    Raises
    ------
    InputError
        The file has no layer comments, extrudes nothing of a part, or its deposit spans
        more than the design by over :data:`EXTENT_SLACK` mm a side (exit code 2).
    """
    from fabpore.pipeline import sections_at

    if not read.layers:
        raise InputError(
            where,
            "has no ;LAYER: or ;LAYER_CHANGE comments: which layer a move belongs to is "
            "unknown (fabpore, PrusaSlicer and Cura write them)",
        )
    kept: list[tuple[Any, list[ReadPath]]] = []
    excluded_mm = extruded_mm = 0.0
    for lay in read.layers:
        if math.isnan(lay.z) or not lay.paths:
            continue
        if not lay.height > 0:
            raise InputError(where, f"layer {lay.index} at Z{lay.z:g} is not above the one before")
        mine = []
        for p in lay.paths:
            if excluded(p.kind):
                excluded_mm += float(p.e.sum())
            else:
                mine.append(p)
                extruded_mm += float(p.e.sum())
        if mine:
            kept.append((lay, mine))
    if not kept:
        raise InputError(where, "extrudes nothing of a part inside its layers")
    tets = [s.points[np.unique(s.tets)] for s in solids if len(s.tets)]
    if not tets:
        raise InputError(where, "the design has no solid to compare with")
    pts = np.concatenate(tets)
    z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
    mids = np.array([z0 + lay.z - 0.5 * lay.height for lay, _ in kept])
    sections = list(sections_at(list(solids), mids))
    lo_s, hi_s = _extent(sections)
    if lo_s is None:
        raise InputError(
            where, "its layers and the design's do not meet (no section at its heights)"
        )
    lo_d, hi_d = _path_extent([paths for _, paths in kept])
    span_s, span_d = hi_s - lo_s, hi_d - lo_d
    if np.any(span_d > span_s + 2 * EXTENT_SLACK):
        raise InputError(
            where,
            f"its extrusions span {span_d[0]:.1f} × {span_d[1]:.1f} mm, the design "
            f"{span_s[0]:.1f} × {span_s[1]:.1f} mm: not a print of this design alone "
            "(another design, or several parts or objects in one file?)",
        )
    n = len(kept)
    pick = np.unique(np.linspace(0.1 * n, 0.9 * n, min(ALIGN_LAYERS, n)).astype(int).clip(0, n - 1))
    shift = _best_shift(
        [sections[i] for i in pick.tolist()],
        [deposit_region(kept[i][1]) for i in pick.tolist()],
        0.5 * (lo_d + hi_d) - 0.5 * (lo_s + hi_s),
    )
    moved = shapely.transform(np.asarray(sections, dtype=object), lambda c: c + shift)
    return Aligned(
        kept, moved.tolist(), shift, z1 - z0, excluded_mm, extruded_mm, z0, axis_of(solids)
    )


def compare(
    solids: Sequence[Any],
    read: GcodeRead,
    *,
    where: str,
    workers: int | None = None,
    grid: VoxelGrid | None = None,
    design_figures: dict[str, Any] | None = None,
) -> Fidelity:
    """The file *read* (paths kept) against the union of *solids* (design coordinates).

    Parameters
    ----------
    solids : sequence of Solid
        The part(s) the file prints, together (one part, or a cascade's parts nested).
    read : GcodeRead
        :func:`fabpore.gcodeio.read_gcode` of the file, with ``paths=True``.
    where : str
        The file, for error messages.
    workers : int, optional
        Processes measuring the layers (forked; default: the cores, 1: in this process).
        The figures do not depend on it.
    grid : VoxelGrid, optional
        Also put the print on this voxel grid and compare it with the design's voxels
        (:mod:`fabpore.printed`): ``Fidelity.voxels``.
    design_figures : dict, optional
        The design's :func:`fabpore.metrics.voxel_figures` on *grid*, if known (``info
        --detailed``'s of a single part: the same grid), not computed again.

    Returns
    -------
    Fidelity

    Raises
    ------
    InputError
        As :func:`align`.
    """
    a = align(solids, read, where=where)
    layers, deposit = measure(a, workers, grid)
    voxels = None
    if grid is not None:
        from fabpore import printed

        assert deposit is not None
        env, design = printed.design_masks(solids, grid)
        voxels = printed.compare(env, design, deposit, grid, design_figures)
    return Fidelity(layers, a.shift, a.height, a.excluded_mm, a.extruded_mm, voxels)


def measure(
    a: Aligned, workers: int | None = None, grid: VoxelGrid | None = None
) -> tuple[list[LayerFidelity], np.ndarray | None]:
    """Every layer's figures of *a*, and with a *grid* the printed voxels on it.

    Returns
    -------
    list of LayerFidelity
        One per layer of ``a.layers``.
    (nx, ny, nz) bool or None
        The voxels of *grid* (design coordinates) the file prints
        (:func:`fabpore.printed.print_mask` of each layer's deposit on the grid's cells at
        least half covered); None without a grid.
    """
    cells = None if grid is None else grid.xy(a.shift)
    lines = _window_lines(a)
    tasks = [
        (lay.index, lay.z, lay.height, sec, paths, cells, lines)
        for (lay, paths), sec in zip(a.layers, a.sections, strict=True)
    ]
    measured = _measure(tasks, workers)
    layers = [lay for lay, _ in measured]
    if grid is None:
        return layers, None
    from fabpore.printed import print_mask

    nx, ny = grid.shape[:2]
    rasters = []
    for _, bits in measured:
        assert bits is not None  # the tasks had the grid's cells
        rasters.append(np.unpackbits(bits, count=nx * ny).reshape(nx, ny).astype(bool))
    tops = np.array([lay.z for lay in layers])
    heights = np.array([lay.height for lay in layers])
    return layers, print_mask(tops, heights, rasters, a.base, grid)


def measure_layer(a: Aligned, k: int) -> tuple[LayerFidelity, Any]:
    """The figures of *a*'s layer *k* (an index into ``a.layers``) and its deposit (shapely
    polygons), for a picture."""
    lay, paths = a.layers[k]
    dep = deposit_region(paths)
    return _layer(lay.index, lay.z, lay.height, a.sections[k], dep, _window_lines(a)), beads(dep)


def _window_lines(a: Aligned) -> np.ndarray:
    """The windows' rays (:func:`rays`) of the design's axis, moved onto the file."""
    centre, r_in, r_out = a.axis
    return rays((centre + a.shift, r_in, r_out))


#: Layers a worker measures at a time (:func:`_measure`).
MEASURE_CHUNK = 8


def _measure_one(task: tuple[Any, ...]) -> tuple[LayerFidelity, np.ndarray | None]:
    index, z, height, section, paths, cells, lines = task
    dep = deposit_region(paths)
    bits = None
    if cells is not None:  # the grid's cells at least half covered, packed for the way back
        from fabpore.raster import covered

        bits = np.packbits(covered(dep.to_polygons(), *cells) >= 0.5)
    return _layer(index, z, height, section, dep, lines), bits


def _measure(
    tasks: list[tuple[Any, ...]], workers: int | None
) -> list[tuple[LayerFidelity, np.ndarray | None]]:
    """:func:`_layer` of each task ``(index, z, height, section, paths, cells, lines)``, in order,
    with the deposit on the *cells* ``(origin, h, shape)`` (bit-packed; None without): in
    this process, or by *workers* forked processes (default: the cores) when there are
    enough."""
    import os

    n = (os.cpu_count() or 1) if workers is None else int(workers)
    n = min(n, -(-len(tasks) // MEASURE_CHUNK))
    if n <= 1:
        return [_measure_one(t) for t in tasks]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(_measure_one, tasks, chunksize=MEASURE_CHUNK))


def _path_extent(groups: Sequence[Sequence[ReadPath]]) -> tuple[np.ndarray, np.ndarray]:
    """XY min and max (2,) each of the beads of *groups*: their vertices ± half their width."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for paths in groups:
        for p in paths:
            half = 0.5 * float(np.nanmax(p.width)) if np.isfinite(p.width).any() else 0.0
            lo = np.minimum(lo, p.xy.min(axis=0) - half)
            hi = np.maximum(hi, p.xy.max(axis=0) + half)
    return lo, hi


def _best_shift(sections: Sequence[Any], deps: Sequence[Any], start: np.ndarray) -> np.ndarray:
    """The XY shift of *sections* (shapely) that covers the most of *deps* (regions), so the
    highest IoU, from *start* (the extents' centres); :func:`compare` gives it
    :data:`ALIGN_LAYERS` layers spread over the part.

    A pattern search: the eight neighbours a step away, the best taken while it gains, the
    step halved otherwise, from :data:`ALIGN_STEP` down to :data:`ALIGN_TOL` (mm). The
    extents' centres alone can be off by tenths of a millimetre: a slicer's beads do not
    reach a section's sharp tips, more of them on one side than the other.
    """
    pairs = [(offset.region(a), b) for a, b in zip(sections, deps, strict=True)]
    pairs = [(a, b) for a, b in pairs if not (a.is_empty() or b.is_empty())]
    if not pairs:
        return start

    def covered(s: np.ndarray) -> float:
        t = (float(s[0]), float(s[1]))
        return float(sum((a.translate(t) ^ b).area() for a, b in pairs))

    best, value, step = np.asarray(start, dtype=np.float64), covered(start), ALIGN_STEP
    ring = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j], dtype=np.float64)
    while step >= ALIGN_TOL:
        top, k = max((covered(best + step * d), k) for k, d in enumerate(ring))
        if top > value:
            best, value = best + step * ring[k], top
        else:
            step /= 2
    return best


def _extent(geoms: Sequence[Any]) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """XY min and max over the non-empty shapely *geoms*, (2,) each; (None, None) if all are
    empty."""
    b = shapely.bounds(np.asarray(geoms, dtype=object))
    b = b[np.all(np.isfinite(b), axis=1)]
    if not len(b):
        return None, None
    return b[:, :2].min(axis=0), b[:, 2:].max(axis=0)


def percent(x: float | None) -> str:
    """A share as text: ``"97.1 %"``, or ``"–"`` for None (nothing to share)."""
    return "–" if x is None else f"{100 * x:.1f} %"


def describe(f: Fidelity, s: dict[str, Any], name: str, parts: str) -> list[str]:
    """Lines for ``info``'s text output about file *name* printing *parts*; *s*: the file's
    :meth:`Fidelity.summary` (its columns are not counted twice)."""
    worst, at = f.iou_min
    dx, dy = s["shift"]
    lines = [
        f"gcode {name} ({parts}): {len(f.layers)} layers, {f.printed_height:.2f} of "
        f"{f.height:.2f} mm printed, the design moved by X{dx:+.3f} Y{dy:+.3f}",
        f"  IoU          {f.iou_mean:.4f} mean, {worst:.4f} lowest (layer {at}), "
        f"{f.iou_volume:.4f} by volume",
        f"  covered      {100 * f.covered_share:.2f} % of the design; "
        f"{100 * f.outside_share:.2f} % of the beads outside it",
        f"  walls        {100 * f.outline_share:.2f} % of the sections' edges reached",
    ]
    if f.pores:
        lines += [
            f"  pores        {f.pores_open:,} of {f.pores:,} open in their layers "
            f"({100 * f.pore_volume_open_share:.1f} % of their volume bare)",
            f"  columns      {s['pore_columns_open']} of {s['pore_columns']} open in every "
            f"layer; {s['through_columns']} through the print, {s['through_columns_open']} open",
        ]
    else:
        lines.append("  pores        none in its layers' sections")
    if s.get("windows_kept") is not None:
        lines.append(
            f"  windows      seen from the axis, {percent(s['see_through_design'])} of the "
            f"wall see-through designed, {percent(s['see_through_print'])} printed: "
            f"{percent(s['windows_kept'])} of the windows kept, {percent(s['wall_kept'])} of "
            "the wall"
        )
    else:
        lines.append("  windows      none through the wall, seen from the axis")
    lines.append(
        f"  filament     {f.extruded_mm / 1000:.3f} m compared, {f.excluded_mm / 1000:.3f} m "
        "left out (skirt, brim, support, purge)"
    )
    if f.voxels is not None:
        from fabpore.printed import describe as voxel_lines

        lines += voxel_lines(f.voxels)
    return lines
