"""The safety envelope: refuse a job before a single line is written or sent.

Two kinds of check:

- **Up front** (:func:`check_job`): from the placed solid's points and the layer heights, every
  printed position lies in the printer's build volume (beads lie inside the sections, and the
  sections inside the solid), z-hops included; every temperature of the material is within the
  printer's limits; and the start/end G-code moves and temperatures pass :class:`LineChecker`.
  This needs no slicing, so streaming can start at once.
- **Per line** (:class:`LineChecker`): a streaming checker a print host feeds each line to
  before sending it; it tracks the position (G90/G91, G92, G28) and refuses moves outside
  ``[min_xy, build_volume]`` and temperatures above the limits.

Both raise :class:`~fabpore.errors.SafetyError` naming the layer or line and by how much.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from fabpore.constants import SAFETY_SLACK
from fabpore.errors import SafetyError
from fabpore.gcodeio import parse_words
from fabpore.profiles import MaterialProfile, PrinterProfile

_HOTEND = ("M104", "M109")
_BED = ("M140", "M190")


def check_temperatures(printer: PrinterProfile, material: MaterialProfile) -> None:
    """Refuse a material hotter than the printer allows.

    Raises
    ------
    SafetyError
        Naming the material key, the value and the excess in °C.
    """
    for key, limit in (
        ("hotend_temp", printer.max_hotend_temp),
        ("first_layer_hotend_temp", printer.max_hotend_temp),
        ("bed_temp", printer.max_bed_temp),
        ("first_layer_bed_temp", printer.max_bed_temp),
    ):
        value = getattr(material, key)
        if value > limit:
            what = "hotend" if "hotend" in key else "bed"
            raise SafetyError(
                f"material {material.name}: {key}",
                f"{value:g} °C exceeds printer {printer.name}'s maximum {what} temperature "
                f"{limit:g} °C by {value - limit:g} °C",
            )


def _mm(v: float) -> str:
    """A length for a message: µm precision, or 4 significant digits when it is absurd."""
    return f"{v:.3f}" if abs(v) < 1e9 else f"{v:.4g}"


def check_placement(
    points: np.ndarray,
    layer_tops: np.ndarray,
    printer: PrinterProfile,
    *,
    lift: float = 0.0,
    where: str = "part",
) -> None:
    """Refuse a placed solid that reaches outside the build volume.

    Parameters
    ----------
    points : (N, 3) float
        The placed solid's points (bed coordinates, z ≥ 0 on the bed).
    layer_tops : (L,) float
        Nozzle height of each layer, ascending.
    printer : PrinterProfile
    lift : float
        Z-hop, mm (the nozzle rises this much above the top layer).
    where : str
        Named in the error (the part).

    Raises
    ------
    SafetyError
        Naming the first layer that leaves the volume, the axis and by how much.
    """
    bx, by, bz = printer.build_volume
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tops = np.asarray(layer_tops, dtype=np.float64)
    if not (np.isfinite(pts).all() and np.isfinite(tops).all()):
        raise SafetyError(where, "the placed part has coordinates that are not finite (NaN or ∞)")
    worst: tuple[int, str] | None = None
    if len(tops) and tops[-1] + lift > bz + SAFETY_SLACK:
        k = int(np.searchsorted(tops + lift, bz + SAFETY_SLACK, side="right"))
        z = tops[k] + lift
        worst = (
            k,
            f"Z {z:.3f} is above the build height {bz:g} mm by {z - bz:.3f} mm "
            f"(the top layer by {tops[-1] + lift - bz:.3f} mm)",
        )
    slack = SAFETY_SLACK
    for axis, hi in ((0, bx), (1, by)):
        c = pts[:, axis]
        for bad, text in (
            (c < -slack, lambda v, a=axis: f"{'XY'[a]} {_mm(v)} is below 0 by {_mm(-v)} mm"),
            (
                c > hi + slack,
                lambda v, a=axis, h=hi: (
                    f"{'XY'[a]} {_mm(v)} is beyond the bed's {h:g} mm by {_mm(v - h)} mm"
                ),
            ),
        ):
            if not bad.any():
                continue
            # the first layer whose section reaches the offending region
            z_bad = pts[bad, 2].min()
            k = min(int(np.searchsorted(tops, z_bad, side="left")), max(len(tops) - 1, 0))
            vals = c[bad]
            extreme = float(vals.min() if vals.min() < 0 else vals.max())
            msg = text(extreme)
            if worst is None or k < worst[0]:
                worst = (k, msg)
    if worst is not None:
        k, msg = worst
        raise SafetyError(
            f"{where}: layer {k}",
            f"{msg} (build volume {bx:g} × {by:g} × {bz:g} mm of printer {printer.name})",
        )


def check_job(
    points: np.ndarray,
    layer_tops: np.ndarray,
    printer: PrinterProfile,
    material: MaterialProfile,
    *,
    lift: float = 0.0,
    fixed_lines: Sequence[str] = (),
    end_lines: Sequence[str] = (),
    where: str = "part",
) -> None:
    """Every up-front check: temperatures, placement, and the fixed (start/end) G-code.

    Parameters
    ----------
    points : (N, 3) float
        The placed solid's points.
    layer_tops : (L,) float
        Nozzle height of each layer.
    printer, material : profiles
    lift : float
        Z-hop, mm.
    fixed_lines : sequence of str
        The rendered start G-code (checked from power-on, the position unknown).
    end_lines : sequence of str
        The rendered end G-code, checked from where the print leaves the head: absolute
        positioning at the top layer's height over the middle of the part (a relative lift
        at the end of a part that reaches the build height goes past it).
    where : str
        The part, named in errors.
    """
    check_temperatures(printer, material)
    check_placement(points, layer_tops, printer, lift=lift, where=where)
    for name, lines in (("start", fixed_lines), ("end", end_lines)):
        checker = LineChecker(printer)
        if name == "end":
            pts = np.asarray(points, dtype=np.float64)
            c = (pts[:, :2].min(axis=0) + pts[:, :2].max(axis=0)) / 2 if len(pts) else (0, 0)
            top = float(layer_tops[-1]) if len(layer_tops) else 0.0
            checker.check_all(["G90", f"G1 X{c[0]:.6f} Y{c[1]:.6f} Z{top:.6f}"])
            checker.line = 0
        try:
            checker.check_all(lines)
        except SafetyError as e:
            raise SafetyError(f"{where}: {name} G-code {e.where}", e.what) from None


@dataclass
class LineChecker:
    """A streaming per-line safety check for a print host.

    Feed it each line before sending it; it raises on the first unsafe one.

    Attributes
    ----------
    printer : PrinterProfile
    line : int
        Lines checked so far.
    layer : int or None
        The last ``;LAYER:k`` seen.

    Examples
    --------
    >>> from fabpore.profiles import load_printer
    >>> c = LineChecker(load_printer("generic-marlin"))
    >>> c.check("G1 X10 Y10 Z0.2")
    >>> c.check("M104 S400")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fabpore.errors.SafetyError: line 2: M104 S400 exceeds the maximum hotend temperature ...
    """

    printer: PrinterProfile
    line: int = 0
    layer: int | None = None
    _pos: list[float] = field(default_factory=lambda: [math.nan, math.nan, math.nan])
    _relative: bool = False

    def _where(self) -> str:
        return f"line {self.line}" + (f" (layer {self.layer})" if self.layer is not None else "")

    def check(self, line: str) -> None:
        """Check one line (with or without newline, comments allowed).

        Raises
        ------
        SafetyError
            A move outside the build volume or a temperature above the limits.
        """
        self.line += 1
        s = line.strip()
        if s.startswith(";LAYER:"):
            with contextlib.suppress(ValueError):
                self.layer = int(s[7:])
            return
        try:
            cmd, p = parse_words(s)
        except ValueError:
            return
        if not cmd:
            return
        if cmd in ("G0", "G1", "G2", "G3"):
            lo = (*self.printer.min_xy, 0.0)
            hi = self.printer.build_volume
            for i, axis in enumerate("XYZ"):
                if axis not in p:
                    continue
                base = self._pos[i] if self._relative else 0.0
                v = (0.0 if math.isnan(base) else base) + p[axis]
                if not math.isfinite(v):
                    raise SafetyError(self._where(), f"{axis} {p[axis]:g} is not a finite number")
                if v < lo[i] - SAFETY_SLACK:
                    raise SafetyError(
                        self._where(),
                        f"{axis} {v:g} is below the build volume's {lo[i]:g} by {lo[i] - v:g} mm",
                    )
                if v > hi[i] + SAFETY_SLACK:
                    raise SafetyError(
                        self._where(),
                        f"{axis} {v:g} is beyond the build volume's {hi[i]:g} by {v - hi[i]:g} mm",
                    )
                self._pos[i] = v
        elif cmd == "G90":
            self._relative = False
        elif cmd == "G91":
            self._relative = True
        elif cmd == "G92":
            for i, axis in enumerate("XYZ"):
                if axis in p:
                    self._pos[i] = p[axis]
        elif cmd == "G28":
            for i, axis in enumerate("XYZ"):
                if axis in p or not any(a in p for a in "XYZ"):
                    self._pos[i] = 0.0
        elif cmd in _HOTEND or cmd in _BED:
            value = p.get("S", p.get("R"))
            if value is None:
                return
            hot = cmd in _HOTEND
            limit = self.printer.max_hotend_temp if hot else self.printer.max_bed_temp
            if not math.isfinite(value):
                raise SafetyError(self._where(), f"{cmd} S{value:g} is not a finite temperature")
            if value > limit:
                raise SafetyError(
                    self._where(),
                    f"{cmd} S{value:g} exceeds the maximum {'hotend' if hot else 'bed'} "
                    f"temperature {limit:g} °C by {value - limit:g} °C",
                )

    def check_all(self, lines: Iterable[str]) -> None:
        """Check every line of *lines*."""
        for line in lines:
            self.check(line)
