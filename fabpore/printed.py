"""The printed part as voxels, against the design's: ``info --gcode FILE --detailed``.

:mod:`fabpore.fidelity` compares a G-code file with the design layer by layer; a pore that
crosses a wall sideways (fig5's, fig6's windows) has no hole in any section, so a layer
figure cannot say whether it survives. Here the whole print is put on the voxel grid of
``info --detailed`` (:func:`fabpore.metrics.voxel_grid`, in design coordinates): a voxel is
printed when the deposit (:func:`fabpore.fidelity.deposit_region`) of the file's layer
whose thickness holds its centre's height covers at least half its cell (3 × 3 samples,
:func:`fabpore.raster.covered`: a notch between two beads' round ends is not a void of a
whole voxel), after the file's shift (:func:`fabpore.fidelity.align`). The design's
voxels are the solid's exact ones (:func:`fabpore.metrics.voxelize`), inside the same
envelope. Both get the same figures (:func:`fabpore.metrics.voxel_figures`: porosity,
interconnectivity, open and closed pore components, pore diameter and wall thickness
percentiles), and side by side:

- ``solid_iou``: the voxels of design and print, intersection over union;
- ``design_covered``: the share of the design's voxels printed;
- ``pore_kept``: the share of the designed pore space the print leaves empty;
- ``open_pore_kept``: the share of the designed *open* pore space (connected to the
  outside) that is still open in the print: what a cell culture's medium or a fluid reaches.

(The windows through a wall, sideways, are measured exactly, layer by layer, from the
sections and the beads: :meth:`fabpore.fidelity.Fidelity.windows`.)

A scaffold's figures of merit (ASTM F2450: porosity, interconnectivity, pore size) of the
part a printer makes from the file, not of the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "VoxelGrid",
    "compare",
    "describe",
    "design_masks",
    "grid_for",
    "print_mask",
]


@dataclass(frozen=True)
class VoxelGrid:
    """A voxel grid in design coordinates.

    Attributes
    ----------
    origin : (3,) float64
        The centre of voxel (0, 0, 0), mm.
    shape : (nx, ny, nz)
    h : float
        The voxels' size, mm.
    line_width : float
        The printer's line width, mm (walls thinner count in ``thin_wall_share``).
    """

    origin: np.ndarray
    shape: tuple[int, int, int]
    h: float
    line_width: float

    def xy(self, shift: np.ndarray) -> tuple[np.ndarray, float, tuple[int, int]]:
        """The grid's XY cells moved by *shift* (2,): ``(origin (2,), h, (nx, ny))``, what
        :func:`fabpore.raster.fill` takes."""
        return self.origin[:2] + np.asarray(shift, dtype=np.float64), self.h, self.shape[:2]


def grid_for(solids: Sequence[Any], *, line_width: float, voxel: float | None) -> VoxelGrid:
    """``info --detailed``'s grid over *solids* (their envelopes), at *voxel* mm if given.

    Raises
    ------
    InputError
        As :func:`fabpore.metrics.voxel_grid`.
    """
    from fabpore.metrics import voxel_grid

    parts = [(s.points, s.meta.get("envelope")) for s in solids]
    origin, shape, h = voxel_grid(parts, line_width=line_width, voxel=voxel)
    return VoxelGrid(origin, shape, h, float(line_width))


def design_masks(solids: Sequence[Any], grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray]:
    """The envelope and the material of the design: ``(env, material)``, (nx, ny, nz) bool
    each, the union over *solids* of each one's envelope and exact voxels."""
    from fabpore.metrics import envelope_mask, voxelize

    env = np.zeros(grid.shape, dtype=bool)
    material = np.zeros(grid.shape, dtype=bool)
    for s in solids:
        env |= envelope_mask(s, s.meta.get("envelope"), grid.origin, grid.shape, grid.h)
        material |= voxelize(s, grid.origin, grid.shape, grid.h)
    return env, material


def print_mask(
    tops: np.ndarray, heights: np.ndarray, cells: Sequence[np.ndarray], base: float, grid: VoxelGrid
) -> np.ndarray:
    """The printed voxels: each voxel row at height z (design coordinates) takes the cells
    (nx, ny) of the file's layer whose extrusions span ``[top − height, top]`` at
    ``z − base`` (the file's z: its part's base on the bed; the lower layer's where two
    meet); rows between or beyond the layers stay empty.

    Parameters
    ----------
    tops, heights : (L,) float64
        The file's layers (ascending): their extrusions' Z and thickness, mm.
    cells : sequence of (nx, ny) bool
        Each layer's deposit on the grid's XY cells (:meth:`VoxelGrid.xy`).
    base : float
        The design's lowest z, mm (at the file's z = 0).
    grid : VoxelGrid

    Returns
    -------
    (nx, ny, nz) bool
    """
    out = np.zeros(grid.shape, dtype=bool)
    if not len(tops):
        return out
    z = grid.origin[2] + grid.h * np.arange(grid.shape[2]) - base
    k = np.searchsorted(tops, z, side="left")  # the first layer whose top is at or above z
    ok = k < len(tops)
    # a row on the part's base (the grid's first, on the design's lowest face) is the first
    # layer's, as a voxel centre on the solid's face is the solid's
    ok[ok] = z[ok] > tops[k[ok]] - heights[k[ok]] - 1e-9
    for row in np.flatnonzero(ok).tolist():
        out[:, :, row] = cells[int(k[row])]
    return out


def compare(
    env: np.ndarray,
    design: np.ndarray,
    printed: np.ndarray,
    grid: VoxelGrid,
    design_figures: dict[str, Any] | None = None,
) -> dict:
    """The figures of the design's voxels and the print's on one grid (``info --json``'s
    ``"voxels"`` entry of a ``--gcode`` file).

    Parameters
    ----------
    env, design, printed : (nx, ny, nz) bool
        The envelope, the design's material, the print's material.
    grid : VoxelGrid
    design_figures : dict, optional
        :func:`fabpore.metrics.voxel_figures` of *env* and *design*, if known.

    Returns
    -------
    dict
        ``voxel`` (mm), ``line_width``, ``design`` and ``print`` (each
        :func:`fabpore.metrics.voxel_figures` without its ``voxel`` and ``line_width``),
        ``solid_iou``, ``design_covered``, ``pore_kept``, ``open_pore_kept``.
    """
    from fabpore.metrics import open_pores, voxel_figures

    h, lw = grid.h, grid.line_width
    figures = {}
    for name, material in (("design", design), ("print", printed)):
        known = design_figures if name == "design" else None
        f = known if known is not None else voxel_figures(env, material, h, lw)
        figures[name] = {k: v for k, v in f.items() if k not in ("voxel", "line_width")}
    both = int(np.count_nonzero(design & printed))
    either = int(np.count_nonzero(design | printed))
    n_design = int(np.count_nonzero(design))
    pore_d, pore_p = env & ~design, env & ~printed
    open_d = open_pores(pore_d, env)[0]
    open_p = open_pores(pore_p, env)[0]
    n_pore, n_open = int(pore_d.sum()), int(open_d.sum())

    def share(a: int, b: int) -> float | None:
        return round(a / b, 5) if b else None

    return {
        "voxel": round(h, 6),
        "line_width": lw,
        **figures,
        "solid_iou": share(both, either),
        "design_covered": share(both, n_design),
        "pore_kept": share(int(np.count_nonzero(pore_d & pore_p)), n_pore),
        "open_pore_kept": share(int(np.count_nonzero(open_d & open_p)), n_open),
    }


def describe(v: dict) -> list[str]:
    """Lines for ``info``'s text output of a file's ``"voxels"`` entry (:func:`compare`)."""
    from fabpore.fidelity import percent as pct

    d, p = v["design"], v["print"]

    def p50(q: list[float] | None) -> str:
        return "–" if q is None else f"{q[1]:.2f}"

    return [
        f"  voxels       {v['voxel']:.3g} mm: solid IoU {v['solid_iou']:.4f}, "
        f"{pct(v['design_covered'])} of the design's printed",
        f"  porosity     {pct(d['voxel_porosity'])} designed, {pct(p['voxel_porosity'])} printed; "
        f"interconnected {pct(d['interconnectivity'])} and {pct(p['interconnectivity'])}",
        f"  pore space   {pct(v['pore_kept'])} of it left empty, {pct(v['open_pore_kept'])} of "
        "its open part still open to the outside",
        f"  pore comps   {d['open_pore_components']} open + {d['closed_pore_components']} closed "
        f"designed, {p['open_pore_components']} + {p['closed_pore_components']} printed",
        f"  sizes (p50)  pores {p50(d['pore_diameter'])} designed, {p50(p['pore_diameter'])} "
        f"printed; walls {p50(d['wall_thickness'])} and {p50(p['wall_thickness'])} mm",
    ]
