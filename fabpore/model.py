"""From a design to its solids: one :class:`~fabpore.solid.Solid` per part.

A cascade (paper Fig. 6/7) has one part per radius interval; :func:`cascade_clearances`
measures the radial gap between neighbouring parts exactly (see
:func:`fabpore.metrics.radial_extent`): the outer part's smallest distance to the axis minus
the inner part's largest. A positive gap means the parts are separated by a cylindrical
shell of that thickness, so they cannot intersect.
"""

from __future__ import annotations

import itertools
from typing import Any

from fabpore.errors import GeometryError
from fabpore.hull import Executor, hull_solid
from fabpore.metrics import radial_extent
from fabpore.solid import Solid

__all__ = ["build_solids", "cascade_clearances", "design_info", "detailed_line_width"]


def build_solids(
    design: Any,
    *,
    realization: int | None = None,
    seed: int | None = None,
    executor: Executor | None = None,
) -> list[Solid]:
    """Build the solid of every part of *design*, in the order of its parts.

    Parameters
    ----------
    design : fabpore.design.Design
    realization, seed
        Override the design's values.
    executor
        Runs the z-slab tasks of large clouds (``.map``), see :mod:`fabpore.hull`: a
        process pool or a Dask client's executor (Qhull holds the GIL, so threads do not
        help); ``None`` runs them one after another here.

    Returns
    -------
    list of Solid
        ``meta`` also holds ``envelope`` (the part's :class:`~fabpore.design.Envelope`),
        ``layers``, ``index`` and ``clearance`` (the declared one, or None).

    Raises
    ------
    GeometryError
        Where a part's hull cannot be built (e.g. the degenerate concave hull of a
        deterministic cloud), named by the design file and ``hull``.
    """
    parts = design.parts(realization=realization, seed=seed)
    return _build(design, parts, executor)


def _build(design: Any, parts: Any, executor: Executor | None) -> list[Solid]:
    out = []
    for part in parts:
        try:
            solid = hull_solid(part.cloud.points, part.hull, name=part.name, executor=executor)
        except GeometryError as e:
            where = f"{design.source}: {e.where}"
            if design.cascade is not None:
                where += f" (part {part.index}, {part.name})"
            raise GeometryError(where, e.what) from e
        solid.meta.update(
            envelope=part.envelope,
            layers=part.cloud.n_layers,
            index=part.index,
            clearance=part.clearance,
        )
        out.append(solid)
    return out


def cascade_clearances(solids: list[Solid]) -> list[dict]:
    """Radial gaps between neighbouring parts of a cascade (ordered by radius).

    Parameters
    ----------
    solids
        Built by :func:`build_solids`, with ``meta["envelope"]`` (annulus) set.

    Returns
    -------
    list of dict
        One per neighbouring pair: ``outer`` and ``inner`` (part names), ``gap`` (mm):
        the outer part's smallest radius minus the inner part's largest radius.
    """
    if len(solids) < 2:
        return []
    env = [s.meta["envelope"] for s in solids]
    center = env[0].center
    order = sorted(range(len(solids)), key=lambda i: env[i].r_inner)
    ext = {i: radial_extent(solids[i], center) for i in order}
    pairs = []
    for inner, outer in itertools.pairwise(order):
        pairs.append(
            {
                "outer": solids[outer].name,
                "inner": solids[inner].name,
                "gap": ext[outer][0] - ext[inner][1],
            }
        )
    return pairs


def detailed_line_width(design: Any, line_width: float | None = None) -> float:
    """The line width of ``info --detailed``'s thin-wall share, mm: *line_width*, else the
    design's ``[print] line_width``, else its printer profile's (``generic-marlin`` if none
    is named), else 0.45."""
    lw = line_width or getattr(design.print, "line_width", None)
    if lw is None:
        from fabpore.profiles import load_printer

        printer = load_printer(getattr(design.print, "printer", None) or "generic-marlin")
        lw = printer.defaults.get("line_width", 0.45)
    return float(lw or 0.45)


def design_info(
    design: Any,
    *,
    realization: int | None = None,
    seed: int | None = None,
    detailed: bool = False,
    line_width: float | None = None,
    executor: Executor | None = None,
    solids: list[Solid] | None = None,
    voxel: float | None = None,
) -> dict:
    """The ``info --json`` document of a design (keys as DESIGN.md lists them).

    *solids*: the design's, if built already (else built here). ``detailed`` adds each
    part's voxel figures under ``"detailed"`` (:func:`fabpore.metrics.detailed_metrics`, on
    voxels of *voxel* mm if given), with :func:`detailed_line_width`.
    """
    from fabpore.metrics import detailed_metrics, part_metrics

    if solids is None:
        solids = build_solids(design, realization=realization, seed=seed, executor=executor)
    parts = []
    lw = detailed_line_width(design, line_width) if detailed else None
    for s in solids:
        entry = part_metrics(s, s.meta["envelope"], layers=s.meta["layers"])
        if lw is not None:
            entry["detailed"] = detailed_metrics(s, s.meta["envelope"], line_width=lw, voxel=voxel)
        parts.append(entry)
    doc: dict = {"design": design.name, "parts": parts}
    if design.cascade is not None:
        gaps = cascade_clearances(solids)
        doc["clearance"] = min(g["gap"] for g in gaps) if gaps else None
        doc["declared_clearance"] = design.cascade.clearance
        doc["gaps"] = gaps
    return doc
