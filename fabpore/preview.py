"""Pictures: previews of clouds, solids and toolpaths (PNG, matplotlib's Agg backend).

Four views of a design, one of a G-code file:

``cloud``
    The layered point cloud: a 3D orthogonal view and the top view side by side, coloured by
    layer height (the paper's Fig. 1a and the upper rows of Fig. 3).
``model``
    Each part's solid, its boundary faces shaded, pores visible; volume, α, through pores and
    porosity in the caption (the lower rows of Fig. 3, Fig. 4).
``layers``
    One printer layer of each G-code job: the section filled, outer/inner perimeters, thin-wall
    beads, infill and travels in distinct colours, the dropped area marked.
``all``
    One sheet with the three.

A G-code file (fabpore's or another slicer's) is drawn layer by layer from
:func:`fabpore.gcodeio.parse_gcode`.

Every picture is exactly ``width_px × height_px`` pixels; ``dpi`` scales text and lines only.
Nothing here touches pyplot's global state: figures are :class:`matplotlib.figure.Figure`
objects rendered by :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`.

Examples
--------
>>> import fabpore
>>> from fabpore.preview import render_design
>>> png = render_design(fabpore.load_design("fig3a"), view="cloud")  # doctest: +SKIP
>>> png[:8]  # doctest: +SKIP
b'\\x89PNG\\r\\n\\x1a\\n'
"""

from __future__ import annotations

import io
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fabpore.constants import INFO_OVERHANG_ANGLE, PREVIEW_DROPPED_RTOL, PREVIEW_Z_TOL
from fabpore.errors import InputError

#: The views of a design, in the order ``--help`` lists them.
VIEWS = ("cloud", "model", "layers", "all")

#: Default picture size of each view, (width, height) in pixels. A picture is always exactly
#: the size asked for; the DPI scales text and lines only.
PREVIEW_SIZES: dict[str, tuple[int, int]] = {
    "cloud": (1600, 800),
    "model": (1400, 1000),
    "layers": (1200, 1000),
    "all": (1800, 1500),
}

#: Default DPI: text and line scale (100 → 10 pt text is about 14 px high).
PREVIEW_DPI = 100.0

#: Smallest and largest side accepted, pixels.
PREVIEW_MIN_SIDE_PX, PREVIEW_MAX_SIDE_PX = 200, 8000

#: File suffixes read as G-code rather than as a design.
GCODE_SUFFIXES = (".gcode", ".gco", ".g")

#: Colours of the toolpath picture, by bead kind (plus "other", "travel", "section", "dropped").
COLOURS: dict[str, str] = {
    "outer": "#d62728",  # red
    "inner": "#ff7f0e",  # orange
    "thin": "#9467bd",  # purple
    "infill": "#2ca02c",  # green
    "solid": "#17becf",  # cyan
    "skirt": "#e377c2",  # pink (and other slicers' skirts and brims: Cura's SKIRT …)
    "brim": "#bcbd22",  # olive
    "other": "#8c564b",  # brown: supports … from other slicers
    "travel": "#1f77b4",  # blue, thin dashed
    "open_travel": "#000000",  # black, dotted: a travel across open space (a string may form)
    "section": "#dcdcdc",  # light grey fill
    "section_edge": "#9a9a9a",
    "dropped": "#e377c2",  # pink, hatched
}

#: Base colour of shaded solids (a pale steel blue, like the paper's CAD renderings).
SOLID_COLOUR = (0.62, 0.72, 0.85)

#: Colour of overhanging faces (``--overhangs``): an orange, as slicers mark overhangs.
OVERHANG_COLOUR = (0.95, 0.55, 0.2)

#: Background of every picture.
BACKGROUND = "#ffffff"

#: Camera of the 3D views: elevation and azimuth, degrees (matplotlib's ``view_init``).
VIEW_ELEV, VIEW_AZIM = 26.0, -60.0

#: The light of the model view, relative to the camera: this much higher and further left, deg.
LIGHT_OFFSET = (25.0, -40.0)

#: Line width of travel moves, points.
TRAVEL_LW = 0.5


# --------------------------------------------------------------------------- figure and PNG


def default_size(view: str) -> tuple[int, int]:
    """The default picture size of *view* in pixels, (width, height)."""
    return PREVIEW_SIZES[view]


def check_size(width_px: int, height_px: int, dpi: float) -> None:
    """Refuse picture sizes outside what the tool draws sensibly.

    Raises
    ------
    InputError
        A side outside [PREVIEW_MIN_SIDE_PX, PREVIEW_MAX_SIDE_PX] or a DPI ≤ 0.
    """
    for name, v in (("width", width_px), ("height", height_px)):
        if not PREVIEW_MIN_SIDE_PX <= v <= PREVIEW_MAX_SIDE_PX:
            raise InputError(
                "--size",
                f"{name} must be {PREVIEW_MIN_SIDE_PX}..{PREVIEW_MAX_SIDE_PX} px, got {v}",
            )
    if not (dpi > 0 and math.isfinite(dpi)):
        raise InputError("--dpi", f"must be > 0, got {dpi}")


def new_figure(width_px: int, height_px: int, dpi: float = PREVIEW_DPI) -> Any:
    """A Figure of exactly *width_px* × *height_px* pixels when saved at *dpi*."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, facecolor=BACKGROUND)
    FigureCanvasAgg(fig)
    return fig


def figure_png(fig: Any, *, palette: bool = False) -> bytes:
    """Render *fig* to PNG bytes at its exact pixel size (no tight bounding box).

    Parameters
    ----------
    fig : Figure
    palette : bool
        Write a 256-colour palette PNG (no dithering): about a third of the size, for documents;
        gradients (the colour bar) show steps. Default: 24-bit RGB.
    """
    from PIL import Image

    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    img = Image.fromarray(np.ascontiguousarray(rgba[..., :3]))
    if palette:
        img = img.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


# --------------------------------------------------------------------------- geometry helpers


def boundary_faces(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Faces that belong to exactly one tetrahedron, oriented outwards.

    Parameters
    ----------
    points : (N, 3) float
    tets : (M, 4) int

    Returns
    -------
    (F, 3) int64
        Vertex indices; the right-hand normal of each face points out of the solid.
    """
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    if len(tets) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    faces = tets[:, local].reshape(-1, 3)  # (4M, 3)
    opposite = tets.reshape(-1)  # the vertex of its tet that each face leaves out
    key = np.sort(faces, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inv.reshape(-1)] == 1
    faces, opposite = faces[once], opposite[once]
    p = np.asarray(points, dtype=float)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    n = np.cross(b - a, c - a)
    inward = np.einsum("ij,ij->i", n, p[opposite] - a) > 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    return faces


def _direction(elev: float, azim: float) -> np.ndarray:
    """(3,) unit vector from the scene towards a camera at *elev*, *azim* (degrees)."""
    e, a = math.radians(elev), math.radians(azim)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _shade(
    points: np.ndarray,
    faces: np.ndarray,
    tint: np.ndarray | None = None,
    elev: float = VIEW_ELEV,
) -> np.ndarray:
    """(F, 4) RGBA: Lambert shading of outward faces, light above-left of the camera.

    Faces turned away from the light (the inside walls of pores seen through them) keep a
    soft ambient level, so pores read as darker openings rather than black holes. Faces of
    *tint* (F,) bool are shaded in :data:`OVERHANG_COLOUR`. *elev*: the camera's elevation
    (degrees; negative: from below), the light keeping its place relative to it.
    """
    a, b, c = (points[faces[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    norm[norm == 0] = 1.0
    n /= norm[:, None]
    light = _direction(elev + math.copysign(LIGHT_OFFSET[0], elev), VIEW_AZIM + LIGHT_OFFSET[1])
    d = n @ light
    k = 0.5 + 0.5 * np.clip(d, 0.0, 1.0) + 0.08 * np.clip(-d, 0.0, 1.0)
    base = np.tile(np.asarray(SOLID_COLOUR), (len(k), 1))
    if tint is not None:
        base[tint] = OVERHANG_COLOUR
    rgb = np.clip(k[:, None] * base + 0.08 * np.clip(d, 0, 1)[:, None] ** 8, 0.0, 1.0)
    return np.column_stack([rgb, np.ones(len(rgb))])


def _polygon_path(geom: Any) -> Any:
    """A matplotlib Path of a shapely (Multi)Polygon: exteriors CCW, holes CW."""
    from matplotlib.path import Path as MplPath
    from shapely.geometry.polygon import orient

    verts: list[np.ndarray] = []
    codes: list[np.ndarray] = []
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        poly = orient(poly, 1.0)
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)
            if len(xy) < 3:
                continue
            c = np.full(len(xy), MplPath.LINETO, dtype=np.uint8)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            verts.append(xy)
            codes.append(c)
    if not verts:
        return None
    return MplPath(np.concatenate(verts), np.concatenate(codes))


def _equal_box_3d(ax: Any, lo: np.ndarray, hi: np.ndarray, *, zoom: float = 1.0) -> None:
    """3D axes limits *lo*..*hi* with true proportions (equal aspect in mm), light panes."""
    from matplotlib.ticker import MaxNLocator

    span = np.maximum(hi - lo, 1e-3 * max(float(np.max(hi - lo)), 1.0))
    ax.set_xlim(lo[0], lo[0] + span[0])
    ax.set_ylim(lo[1], lo[1] + span[1])
    ax.set_zlim(lo[2], lo[2] + span[2])
    ax.set_box_aspect(tuple(span), zoom=zoom)
    biggest = float(span.max())
    for axis, sp in zip((ax.xaxis, ax.yaxis, ax.zaxis), span, strict=True):
        axis.set_major_locator(
            MaxNLocator(nbins=max(2, round(7 * sp / biggest)), steps=[1, 2, 5, 10])
        )
        axis.set_pane_color((0.97, 0.97, 0.97, 1.0))
    ax.tick_params(labelsize="small", pad=0)
    ax.set_xlabel("x (mm)", labelpad=2)
    ax.set_ylabel("y (mm)", labelpad=2)
    ax.set_zlabel("z (mm)", labelpad=2)


def _zoom(span: np.ndarray) -> float:
    """3D zoom: flat boxes leave room around them, so draw them larger."""
    flat = float(span[2]) / max(float(np.max(span[:2])), 1e-9)
    return 1.35 if flat < 0.25 else 1.15 if flat < 0.6 else 1.0


def _pad_limits(
    lo: np.ndarray, hi: np.ndarray, frac: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    pad = frac * max(float(np.max(hi - lo)), 1.0)
    return lo - pad, hi + pad


# --------------------------------------------------------------------------- cloud view


def draw_cloud(fig: Any, spec: Any, parts: Sequence[Any], *, title: str = "") -> list[Any]:
    """Draw the parts' layered clouds into *spec*: 3D orthogonal view and top view.

    Parameters
    ----------
    fig : Figure
    spec : SubplotSpec
        The area to draw in (split in two side by side).
    parts : sequence of Part
        Each with ``.cloud`` (:class:`~fabpore.cloud.LayeredCloud`).
    title : str

    Returns
    -------
    list of Axes
        [3D axes, top-view axes].
    """
    from matplotlib.colors import Normalize

    pts = np.concatenate([p.cloud.points for p in parts])
    zs = np.unique(np.concatenate([p.cloud.z for p in parts]))
    norm = Normalize(vmin=float(zs[0]), vmax=float(zs[-1]) if zs[-1] > zs[0] else zs[0] + 1.0)
    cmap = "viridis"
    size = float(np.clip(4000.0 / max(len(pts), 1), 3.0, 24.0))
    sub = spec.subgridspec(1, 2, width_ratios=[1.15, 1.0], wspace=0.18)
    ax3 = fig.add_subplot(sub[0, 0], projection="3d", proj_type="ortho")
    ax3.scatter(*pts.T, c=pts[:, 2], cmap=cmap, norm=norm, s=size, depthshade=False, linewidths=0)
    lo, hi = _pad_limits(pts.min(axis=0), pts.max(axis=0))
    lo[2], hi[2] = pts[:, 2].min(), pts[:, 2].max()
    _equal_box_3d(ax3, lo, hi, zoom=_zoom(hi - lo))
    ax3.view_init(elev=VIEW_ELEV, azim=VIEW_AZIM)
    ax3.set_title("orthogonal view")
    ax2 = fig.add_subplot(sub[0, 1])
    order = np.argsort(pts[:, 2], kind="stable")  # upper layers on top, as seen from above
    sc = ax2.scatter(
        pts[order, 0], pts[order, 1], c=pts[order, 2], cmap=cmap, norm=norm, s=size, linewidths=0
    )
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("x (mm)")
    ax2.set_ylabel("y (mm)")
    ax2.set_title("top view")
    ax2.grid(True, lw=0.3, alpha=0.5)
    cb = fig.colorbar(sc, ax=ax2, fraction=0.046, pad=0.03)
    cb.set_label("layer height z (mm)")
    if title:
        ax3.text2D(0.0, 1.08, title, transform=ax3.transAxes, fontsize="large", weight="bold")
    return [ax3, ax2]


def cloud_caption(parts: Sequence[Any]) -> str:
    """'500 points in 10 layers, z 5–50 mm' ('3 parts: 300 + 300 + 300 points …' for a cascade)."""
    clouds = [p.cloud for p in parts]
    layers = sorted({c.n_layers for c in clouds})
    z0 = min(float(c.z[0]) for c in clouds if c.n_layers)
    z1 = max(float(c.z[-1]) for c in clouds if c.n_layers)
    counts = " + ".join(str(len(c)) for c in clouds)
    lead = f"{len(parts)} parts: " if len(parts) > 1 else ""
    n_layers = "/".join(str(n) for n in layers)
    return f"{lead}{counts} points in {n_layers} layers, z {z0:g}–{z1:g} mm"


# --------------------------------------------------------------------------- model view


@dataclass(frozen=True)
class SolidInfo:
    """What the model view shows of one part: its solid and its metrics.

    Attributes
    ----------
    name : str
    solid : Solid
    volume : float
        mm³.
    alpha : float or None
        mm; None for a convex hull.
    through_pores : int or None
    porosity : float or None
        0..1.
    overhang_share : float or None
        0..1: ``info``'s share of the boundary that overhangs (None: not shown).
    """

    name: str
    solid: Any
    volume: float
    alpha: float | None
    through_pores: int | None
    porosity: float | None
    overhang_share: float | None = None

    @property
    def caption(self) -> str:
        """'V = 45 000 mm³ · α = 7.4 mm · 4 through pores · porosity 0.50' (and a second line,
        '7.4 % overhangs > 45°', when the overhang share is known)."""
        bits = [f"V = {self.volume:,.0f} mm³".replace(",", " ")]
        bits.append("convex hull" if self.alpha is None else f"α = {self.alpha:.3g} mm")
        if self.through_pores is not None:
            bits.append(f"{self.through_pores} through pore{'s' * (self.through_pores != 1)}")
        if self.porosity is not None:
            bits.append(f"porosity {self.porosity:.2f}")
        text = " · ".join(bits)
        if self.overhang_share is not None:  # a line of its own: side by side panels are narrow
            text += f"\n{100 * self.overhang_share:.1f} % overhangs > {INFO_OVERHANG_ANGLE:g}°"
        return text


def draw_model(
    fig: Any,
    spec: Any,
    infos: Sequence[SolidInfo],
    *,
    title: str = "",
    overhangs: bool = False,
) -> list[Any]:
    """Draw each part's solid shaded into *spec*, one 3D panel per part, metrics below.

    Parameters
    ----------
    fig : Figure
    spec : SubplotSpec
    infos : sequence of SolidInfo
    title : str
    overhangs : bool
        Shade the faces that overhang (:func:`fabpore.metrics.overhang_faces`, as ``info``
        counts them) in :data:`OVERHANG_COLOUR`, seen from below (where they face).

    Returns
    -------
    list of Axes
        One 3D axes per part.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from fabpore.metrics import overhang_faces

    n = max(len(infos), 1)
    cols = n if n <= 3 else math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    sub = spec.subgridspec(rows, cols, wspace=0.05, hspace=0.25)
    elev = -VIEW_ELEV if overhangs else VIEW_ELEV
    axes = []
    for i, info in enumerate(infos):
        ax = fig.add_subplot(sub[i // cols, i % cols], projection="3d", proj_type="ortho")
        pts = np.asarray(info.solid.points, dtype=float)
        faces = boundary_faces(pts, info.solid.tets)
        if len(faces):
            tint = overhang_faces(pts, faces) if overhangs else None
            colours = _shade(pts, faces, tint, elev)
            coll = Poly3DCollection(
                pts[faces], facecolors=colours, edgecolors=colours, linewidths=0.15
            )
            ax.add_collection3d(coll)
            used = pts[np.unique(faces)]
            lo, hi = used.min(axis=0), used.max(axis=0)
            _equal_box_3d(ax, lo, hi, zoom=_zoom(hi - lo) * (1.1 if n == 1 else 0.9))
        ax.view_init(elev=elev, azim=VIEW_AZIM)
        ax.set_title(info.name if len(infos) > 1 or not title else title)
        ax.text2D(
            0.5, -0.04, info.caption, transform=ax.transAxes, ha="center", va="top", fontsize=9
        )
        axes.append(ax)
    if title and len(infos) > 1:
        axes[0].text2D(
            0.0, 1.12, title, transform=axes[0].transAxes, fontsize="large", weight="bold"
        )
    return axes


def solid_infos(
    parts: Sequence[Any], solids: Sequence[Any], *, overhangs: bool = False
) -> list[SolidInfo]:
    """The model view's data of each part: its solid and :mod:`fabpore.metrics`' numbers
    (the overhang share too with *overhangs*)."""
    from fabpore import metrics

    out = []
    for part, solid in zip(parts, solids, strict=True):
        m = metrics.part_metrics(solid, part.envelope, layers=part.cloud.n_layers)
        out.append(
            SolidInfo(
                name=part.name,
                solid=solid,
                volume=float(m["volume"]),
                alpha=None if m.get("alpha") is None else float(m["alpha"]),
                through_pores=m.get("through_pores"),
                porosity=m.get("porosity"),
                overhang_share=m.get("overhang_share") if overhangs else None,
            )
        )
    return out


# --------------------------------------------------------------------------- layers view


@dataclass(frozen=True)
class Stroke:
    """One run of extrusion to draw.

    Attributes
    ----------
    kind : str
        A key of :data:`COLOURS` (a bead kind or "other").
    xy : (k, 2) float
        Vertices in print order (a loop repeats its first vertex at the end).
    width : (k − 1,) float
        Width of each segment, mm.
    """

    kind: str
    xy: np.ndarray
    width: np.ndarray


@dataclass(frozen=True)
class LayerPicture:
    """Everything the layers view draws for one layer.

    Attributes
    ----------
    title : str
    z : float
        Nozzle height, mm.
    strokes : list of Stroke
        In print order.
    travels : (t, 2, 2) float
        Travel moves (start, end).
    region : shapely geometry or None
        The layer's section.
    dropped : shapely geometry or None
        The part of the section no bead covers because it is too narrow.
    dropped_area : float
        mm².
    open_travel : (t,) bool or None
        The travels across open space: for a plan, those the section does not cover; for a
        G-code file, those that retracted. None: not known.
    objects : tuple of (str, float, float, float, float)
        A batch's objects (the names ``print-now --cancel-object`` takes) and their XY
        footprints (mm), drawn as dashed boxes with their names; empty for one object.
    """

    title: str
    z: float
    strokes: list[Stroke]
    travels: np.ndarray
    region: Any = None
    dropped: Any = None
    dropped_area: float = 0.0
    open_travel: np.ndarray | None = None
    objects: tuple[tuple[str, float, float, float, float], ...] = ()

    @property
    def bounds(self) -> np.ndarray | None:
        """(2, 2) float: min/max xy of everything drawn (None when nothing is)."""
        chunks = [s.xy for s in self.strokes]
        if len(self.travels):
            chunks.append(self.travels.reshape(-1, 2))
        if self.region is not None and not self.region.is_empty:
            x0, y0, x1, y1 = self.region.bounds
            chunks.append(np.array([[x0, y0], [x1, y1]]))
        for _, x0, y0, x1, y1 in self.objects:
            chunks.append(np.array([[x0, y0], [x1, y1]]))
        if not chunks:
            return None
        a = np.concatenate(chunks)
        return np.array([a.min(axis=0), a.max(axis=0)])


def _travels_between(
    strokes: Sequence[Stroke], routes: Sequence[np.ndarray | None] | None = None
) -> np.ndarray:
    """(t, 2, 2): from the end of each stroke to the start of the next one, segment by
    segment through ``routes[i]`` ((k, 2), the vertices of a combed travel to stroke *i*)
    where one is given."""
    out = []
    for i, (a, b) in enumerate(itertools.pairwise(strokes), start=1):
        via = routes[i] if routes is not None else None
        pts = [a.xy[-1], *(via if via is not None else ()), b.xy[0]]
        for p, q in itertools.pairwise(pts):
            if np.hypot(*(q - p)) > 1e-9:
                out.append((p, q))
    return np.array(out, dtype=float).reshape(-1, 2, 2)


def _plan_routes(plan: Any) -> list[np.ndarray | None] | None:
    """A plan's combed travels, by bead in print order (None: straight)."""
    n_via = getattr(plan, "n_via", None)
    if n_via is None or plan.via is None:
        return None
    ends = np.cumsum(n_via)
    return [plan.via[e - k : e] if k else None for e, k in zip(ends, n_via.tolist(), strict=True)]


def _read_travels(layer: Any) -> tuple[np.ndarray, np.ndarray]:
    """The segments (t, 2, 2) of a read layer's travels (:class:`~fabpore.gcodeio.ReadTravel`)
    from the end of one of its paths (not the way into the layer), and (t,) whether each is
    part of a travel that retracted."""
    ends = {tuple(p.xy[-1].tolist()) for p in layer.paths}
    trips = [t for t in layer.travels if tuple(t.xy[0].tolist()) in ends]
    segs = [np.stack([t.xy[:-1], t.xy[1:]], axis=1) for t in trips]
    moved = [np.hypot(*(s[:, 1] - s[:, 0]).T) > 1e-9 for s in segs]
    if not segs:
        return np.zeros((0, 2, 2)), np.zeros(0, dtype=bool)
    flags = [np.full(int(m.sum()), t.retracted) for t, m in zip(trips, moved, strict=True)]
    segs = [s[m] for s, m in zip(segs, moved, strict=True)]
    return np.concatenate(segs).astype(float), np.concatenate(flags)


def _open_space(region: Any, travels: np.ndarray) -> np.ndarray | None:
    """(t,) bool: the travel segments *region* does not cover (None without a region)."""
    import shapely

    if region is None or region.is_empty or len(travels) == 0:
        return None
    return ~shapely.covers(region, shapely.linestrings(travels))


def dropped_geometry(region: Any, *, min_width: float, min_size: float) -> Any:
    """Where a section is too narrow or too small to print (the toolpath's dropped parts).

    The toolpath stage reports only the dropped *area*; this locates it the same way: the
    parts of *region* narrower than *min_width* (what an opening by ``min_width / 2`` removes)
    and the islands whose bounding-box diagonal is below *min_size*.

    Parameters
    ----------
    region : shapely Polygon or MultiPolygon
    min_width, min_size : float
        mm.

    Returns
    -------
    shapely geometry or None
    """
    import shapely

    if region is None or region.is_empty:
        return None
    r = min_width / 2
    opened = region.buffer(-r, join_style="mitre").buffer(r, join_style="mitre")
    narrow = [
        p for p in _polygons_of(region.difference(opened)) if p.area > min_width**2
    ]  # not the crumbs the opening leaves at sharp corners
    parts = [*narrow]
    for poly in _polygons_of(region):
        x0, y0, x1, y1 = poly.bounds
        if math.hypot(x1 - x0, y1 - y0) < min_size:
            parts.append(poly)
    if not parts:
        return None
    out = shapely.union_all(parts)
    return None if out.is_empty or out.area <= 0 else out


def _polygons_of(geom: Any) -> list[Any]:
    """The polygons of any shapely geometry (collections flattened)."""
    if geom is None or geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    return [p for g in getattr(geom, "geoms", []) for p in _polygons_of(g)]


def plan_picture(
    plan: Any,
    *,
    title: str = "",
    line_width: float | None = None,
    objects: Sequence[tuple[str, float, float, float, float]] = (),
) -> LayerPicture:
    """The picture of a :class:`~fabpore.paths.LayerPlan`.

    Parameters
    ----------
    plan : LayerPlan
    title : str
    line_width : float, optional
        The job's line width (mm), to locate the dropped area when the plan reports some
        (see :func:`dropped_geometry`); default: the widest bead of the plan.
    objects : sequence of (name, x0, y0, x1, y1)
        A batch's objects (:attr:`fabpore.gcode.GcodeSettings.objects`), drawn named.
    """
    from fabpore.constants import TOOLPATH_MIN_FEATURE_FRACTION

    strokes = []
    widths = []
    for island in plan.islands:
        for bead in island:
            xy = np.asarray(bead.xy, dtype=float)
            w = np.broadcast_to(np.asarray(bead.width, dtype=float), (len(bead.segment_lengths),))
            if bead.closed:
                xy = np.vstack([xy, xy[:1]])
            strokes.append(Stroke(bead.kind if bead.kind in COLOURS else "other", xy, w.copy()))
            widths.append(w)
    dropped = None
    dropped_area = float(plan.dropped_area)
    if dropped_area <= PREVIEW_DROPPED_RTOL * max(float(plan.section_area), 1.0):
        dropped_area = 0.0
    if dropped_area > 0:
        if line_width is None:
            line_width = float(np.max(np.concatenate(widths))) if widths else _FALLBACK_WIDTH
        dropped = dropped_geometry(
            plan.region,
            min_width=line_width * TOOLPATH_MIN_FEATURE_FRACTION,
            min_size=line_width,
        )
    travels = _travels_between(strokes, _plan_routes(plan))
    return LayerPicture(
        title=title,
        z=float(plan.z),
        strokes=strokes,
        travels=travels,
        region=plan.region,
        dropped=dropped,
        dropped_area=dropped_area,
        open_travel=_open_space(plan.region, travels),
        objects=tuple(objects) if len(objects) > 1 else (),
    )


def draw_layer(ax: Any, pic: LayerPicture, *, legend: bool = True) -> list[Any]:
    """Draw one layer into a 2D axes: section, beads to scale, travels, dropped area.

    Returns the legend handles (drawn below the axes when *legend* is true).

    Bead lines are drawn with their real width in mm (converted to points from the axes
    scale), so the picture shows how the beads fill the section.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, PathPatch

    b = pic.bounds
    if b is None:
        b = np.array([[0.0, 0.0], [1.0, 1.0]])
    pad = 0.06 * max(float(np.max(b[1] - b[0])), 1.0)
    lo, hi = b[0] - pad, b[1] + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_facecolor(BACKGROUND)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(True, lw=0.3, alpha=0.4)
    ax.set_axisbelow(True)
    sub = f"section {pic.region.area:.0f} mm²" if pic.region is not None else ""
    if pic.dropped_area > 0:
        sub += f", dropped {pic.dropped_area:.2g} mm²"
    ax.set_title(f"{pic.title}\n{sub}" if sub else pic.title, fontsize="medium")
    handles: list[Any] = []
    if pic.region is not None and not pic.region.is_empty:
        path = _polygon_path(pic.region)
        if path is not None:
            ax.add_patch(
                PathPatch(
                    path, facecolor=COLOURS["section"], edgecolor=COLOURS["section_edge"], lw=0.6
                )
            )
            handles.append(
                Patch(facecolor=COLOURS["section"], edgecolor="#9a9a9a", label="section")
            )
    if pic.dropped is not None:
        path = _polygon_path(pic.dropped)
        if path is not None:
            ax.add_patch(
                PathPatch(
                    path,
                    facecolor=COLOURS["dropped"],
                    edgecolor=COLOURS["dropped"],
                    hatch="////",
                    alpha=0.8,
                    lw=1.5,  # slivers narrower than a pixel stay visible
                    zorder=5,
                )
            )
    if pic.dropped_area > 0:
        handles.append(
            Patch(
                facecolor=COLOURS["dropped"],
                hatch="////",
                label="dropped (too narrow)",
            )
        )
    ax.apply_aspect()
    px_per_mm = abs(float(np.diff(ax.transData.transform([[0.0, 0.0], [1.0, 0.0]])[:, 0])[0]))
    pt_per_mm = px_per_mm * 72.0 / ax.figure.dpi
    for kind in (*_KIND_ORDER, "other"):
        segs = []
        lws = []
        for s in pic.strokes:
            if s.kind != kind or len(s.xy) < 2:
                continue
            segs.append(np.stack([s.xy[:-1], s.xy[1:]], axis=1))
            lws.append(s.width)
        if not segs:
            continue
        lw = np.concatenate(lws)
        lw = np.where(np.isfinite(lw) & (lw > 0), lw, _FALLBACK_WIDTH) * pt_per_mm
        ax.add_collection(
            LineCollection(
                list(np.concatenate(segs)),
                colors=COLOURS[kind],
                linewidths=np.maximum(lw, 0.4),
                capstyle="round",
                joinstyle="round",
                zorder=3,
            )
        )
        handles.append(Line2D([], [], color=COLOURS[kind], lw=3, label=_KIND_LABELS[kind]))
    if len(pic.travels):
        jump = pic.open_travel if pic.open_travel is not None else np.zeros(len(pic.travels), bool)
        for which, key, dashes, ls, label in (
            (~jump, "travel", (3, 2), "--", "travel"),
            (jump, "open_travel", (1, 1.5), ":", "travel across open space"),
        ):
            if not which.any():
                continue
            ax.add_collection(
                LineCollection(
                    list(pic.travels[which]),
                    colors=COLOURS[key],
                    linewidths=TRAVEL_LW,
                    linestyles=(0, dashes),
                    zorder=4,
                )
            )
            handles.append(Line2D([], [], color=COLOURS[key], lw=1, ls=ls, label=label))
    _draw_objects(ax, pic.objects)
    if legend and handles:
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.12),
            ncol=min(len(handles), 4 if _axes_px(ax)[0] > 560 else 2),
            fontsize="small",
            frameon=False,
            borderaxespad=0.0,
        )
    return handles


def _draw_objects(ax: Any, objects: Sequence[tuple[str, float, float, float, float]]) -> None:
    """A batch's objects: each footprint a dashed box, its name above it (the names
    ``print-now --cancel-object`` and its console take)."""
    from matplotlib.patches import Rectangle

    for name, x0, y0, x1, y1 in objects:
        ax.add_patch(
            Rectangle(
                (x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.7, ec=OBJECT_EDGE, zorder=6
            )
        )
        ax.text(
            0.5 * (x0 + x1),
            y1,
            name,
            ha="center",
            va="bottom",
            fontsize="small",
            color=OBJECT_EDGE,
            zorder=7,
            clip_on=True,
        )


#: Colour of the objects' boxes and names.
OBJECT_EDGE = "#444444"


def _axes_px(ax: Any) -> tuple[float, float]:
    """Width and height of an axes in pixels."""
    b = ax.get_window_extent()
    return float(b.width), float(b.height)


_KIND_ORDER = ("skirt", "brim", "solid", "infill", "inner", "thin", "outer")
_KIND_LABELS = {
    "outer": "outer perimeter",
    "inner": "inner perimeter",
    "thin": "thin wall",
    "infill": "infill",
    "solid": "solid infill",
    "skirt": "skirt",
    "brim": "brim",
    "other": "other",
}
_FALLBACK_WIDTH = 0.45


# --------------------------------------------------------------------------- G-code


def gcode_kind(type_comment: str) -> str:
    """Map a ``;TYPE:`` value of fabpore, Cura or PrusaSlicer to a key of :data:`COLOURS`.

    Examples
    --------
    >>> [gcode_kind(t) for t in ("outer", "WALL-OUTER", "External perimeter", "Perimeter",
    ...                          "Gap fill", "FILL", "Solid infill", "SKIRT", "SUPPORT", "")]
    ['outer', 'outer', 'outer', 'inner', 'thin', 'infill', 'solid', 'skirt', 'other', 'other']
    """
    t = type_comment.strip().lower()
    if t in COLOURS and t not in ("travel", "section", "section_edge", "dropped"):
        return t
    if "outer" in t or "external" in t or "overhang" in t:
        return "outer"
    if "perimeter" in t or "wall" in t:
        return "inner"
    if "gap" in t or "thin" in t:
        return "thin"
    if "skirt" in t or "brim" in t:
        return "skirt"
    if "solid" in t or "skin" in t or "top" in t or "bottom" in t or "bridge" in t:
        return "solid"
    if "fill" in t:
        return "infill"
    return "other"


def _mark_layers(lines: list[str]) -> list[str]:
    """Insert ``;LAYER:k`` before each move that changes Z, for G-code without layer comments."""
    from fabpore.gcodeio import parse_words

    out = []
    z: float | None = None
    k = 0
    for line in lines:
        s = line.lstrip()
        if s[:2].upper() in ("G0", "G1") and "z" in s.split(";", 1)[0].lower():
            try:
                _, p = parse_words(s)
            except ValueError:
                p = {}
            if "Z" in p and p["Z"] != z:
                z = p["Z"]
                out.append(f";LAYER:{k}")
                k += 1
        out.append(line)
    return out


@dataclass(frozen=True)
class GcodeLayers:
    """The printed layers of a G-code file.

    Attributes
    ----------
    source : str
    layers : list of ReadLayer
        Only layers that extrude, in file order, layers at the same height merged.
    width : float
        Width used where the file does not tell (median of the inferred widths), mm.
    objects : tuple of (name, x0, y0, x1, y1)
        The objects its labels name (:func:`fabpore.labels.object_footprints`), when more
        than one.
    """

    source: str
    layers: list[Any]
    width: float
    objects: tuple[tuple[str, float, float, float, float], ...] = ()

    @property
    def tops(self) -> np.ndarray:
        """(L,) float: the height of each layer, mm."""
        return np.array([layer.z for layer in self.layers], dtype=float)


def read_gcode_layers(path: str | Path) -> GcodeLayers:
    """Read a G-code file for drawing.

    Layers come from ``;LAYER:`` / ``;LAYER_CHANGE`` comments, or, when the file has none,
    from its Z changes. E may be absolute (M82) or relative (M83); G92 resets are followed.

    Raises
    ------
    InputError
        The file cannot be read, or it holds no extruding moves.
    """
    from fabpore.gcodeio import parse_gcode

    p = Path(path)
    try:
        with open(p, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise InputError(str(p), f"cannot read: {e.strerror or e}") from e
    if not any(s.lstrip().startswith((";LAYER:", ";LAYER_CHANGE")) for s in lines):
        lines = _mark_layers(lines)
    g = parse_gcode(lines, paths=True)
    merged: list[Any] = []
    for layer in g.layers:
        if not layer.paths or math.isnan(layer.z):
            continue
        if merged and abs(merged[-1].z - layer.z) < 1e-6:
            merged[-1].paths.extend(layer.paths)
            merged[-1].extruded += layer.extruded
        else:
            merged.append(layer)
    if not merged:
        what = "no G0/G1 moves: not G-code" if g.moves == 0 else "no extruding moves"
        raise InputError(str(p), what)
    ws = np.concatenate([np.asarray(pth.width, dtype=float) for lay in merged for pth in lay.paths])
    ws = ws[np.isfinite(ws) & (ws > 0.05) & (ws < 5.0)]
    width = float(np.median(ws)) if len(ws) else _FALLBACK_WIDTH
    objects: tuple[tuple[str, float, float, float, float], ...] = ()
    if any(_LABEL_HINT.search(line) for line in lines):
        from fabpore.labels import object_footprints

        found = object_footprints(lines)
        objects = tuple(found) if len(found) > 1 else ()
    return GcodeLayers(str(p), merged, width, objects)


#: Lines that may label an object (a quick test before :func:`~fabpore.labels.object_footprints`).
_LABEL_HINT = re.compile(r"^\s*(;\s*printing object |;MESH:|M486 S)", re.IGNORECASE)


def gcode_picture(g: GcodeLayers, k: int) -> LayerPicture:
    """The picture of layer *k* (0-based, among the layers that extrude) of a G-code file."""
    layer = g.layers[k]
    strokes = []
    for pth in layer.paths:
        w = np.asarray(pth.width, dtype=float)
        w = np.where(np.isfinite(w) & (w > 0.05) & (w < 5.0), w, g.width)
        strokes.append(Stroke(gcode_kind(pth.kind), np.asarray(pth.xy, dtype=float), w))
    title = f"{Path(g.source).name}: layer {k} / {len(g.layers) - 1}, z = {layer.z:.3g} mm"
    # the travels as written (a combed one goes round the pores), else between the paths
    open_travel = None
    if layer.travels:
        travels, open_travel = _read_travels(layer)
    else:
        travels = _travels_between(strokes)
    return LayerPicture(
        title=title,
        z=float(layer.z),
        strokes=strokes,
        travels=travels,
        open_travel=open_travel,
        objects=g.objects,
    )


# --------------------------------------------------------------------------- layer choice


def pick_layer(tops: np.ndarray, *, layer: int | None, z: float | None, where: str) -> int:
    """The layer to draw: ``--layer K`` (0-based), ``--z Z`` (the layer printing height Z),
    or the middle layer.

    Parameters
    ----------
    tops : (L,) float
        Nozzle height of each layer, ascending, mm.

    Raises
    ------
    InputError
        K outside 0..L−1, or Z outside (0, top of the last layer].
    """
    n = len(tops)
    if n == 0:
        raise InputError(where, "has no layers to draw")
    if layer is not None:
        if not 0 <= layer < n:
            raise InputError("--layer", f"must be 0..{n - 1} for {where}, got {layer}")
        return layer
    if z is not None:
        k = int(np.searchsorted(tops, z - PREVIEW_Z_TOL))
        if not math.isfinite(z) or z <= 0 or k >= n:
            raise InputError("--z", f"must be in (0, {tops[-1]:g}] mm for {where}, got {z:g}")
        return k
    return n // 2


# --------------------------------------------------------------------------- sheets


def _layout(view: str, fig: Any, *, panels: int = 1) -> dict[str, Any]:
    """SubplotSpecs of each panel of *view*; *panels* is the most parts or jobs drawn."""
    if view == "all" and panels == 1:
        gs = fig.add_gridspec(
            2,
            2,
            height_ratios=[1.0, 1.15],
            width_ratios=[1.5, 1.0],
            left=0.04,
            right=0.97,
            top=0.93,
            bottom=0.1,
            hspace=0.25,
            wspace=0.12,
        )
        return {"cloud": gs[0, :], "model": gs[1, 0], "layers": gs[1, 1]}
    if view == "all":
        gs = fig.add_gridspec(3, 1, left=0.04, right=0.96, top=0.94, bottom=0.11, hspace=0.34)
        return {"cloud": gs[0, 0], "model": gs[1, 0], "layers": gs[2, 0]}
    bottom = 0.12 if view == "layers" else 0.1
    gs = fig.add_gridspec(1, 1, left=0.06, right=0.95, top=0.9, bottom=bottom)
    return {view: gs[0, 0]}


def _layers_panels(fig: Any, spec: Any, pics: Sequence[LayerPicture]) -> list[Any]:
    """One layer panel per picture side by side; one legend for all at the figure's foot."""
    n = len(pics)
    sub = spec.subgridspec(1, n, wspace=0.25)
    axes = []
    handles: dict[str, Any] = {}
    for i, pic in enumerate(pics):
        ax = fig.add_subplot(sub[0, i])
        for h in draw_layer(ax, pic, legend=False):
            handles.setdefault(h.get_label(), h)
        axes.append(ax)
    if handles:
        fig.legend(
            handles=list(handles.values()),
            loc="lower center",
            bbox_to_anchor=(0.5, 0.005),
            ncol=len(handles),
            fontsize="small",
            frameon=False,
        )
    return axes


def design_figure(
    design: Any,
    *,
    view: str = "all",
    realization: int | None = None,
    seed: int | None = None,
    layer: int | None = None,
    z: float | None = None,
    options: Any = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: float = PREVIEW_DPI,
    overhangs: bool = False,
) -> Any:
    """The preview Figure of a design (see :func:`render_design`); *overhangs*: the model
    view marks them (:func:`draw_model`)."""
    if view not in VIEWS:
        raise InputError("--view", f"must be one of {', '.join(VIEWS)}, got {view!r}")
    w, h = default_size(view)
    w, h = width_px or w, height_px or h
    check_size(w, h, dpi)
    parts = design.parts(realization=realization, seed=seed)
    t = design.realization if realization is None else realization
    s = design.seed if seed is None else seed
    head = f"{design.name}  (seed {s}, t = {t})"
    need_solids = view in ("model", "all")
    need_layers = view in ("layers", "all")
    solids = None
    pics: list[LayerPicture] = []
    if need_layers:
        from fabpore.pipeline import SliceOptions, gcode_jobs

        jobs = gcode_jobs(design, options or SliceOptions(), realization=realization, seed=seed)
        for job in jobs:
            k = pick_layer(job.tops, layer=layer, z=z, where=job.name)
            plan = plan_of_layer(job, k)
            title = f"{job.name}: layer {k} / {job.layers - 1}, z = {job.tops[k]:.3g} mm (bed)"
            pics.append(
                plan_picture(
                    plan,
                    title=title,
                    line_width=job.settings.line_width,
                    objects=job.gcode_settings.objects,
                )
            )
    if need_solids:
        from fabpore.model import build_solids

        solids = build_solids(design, realization=realization, seed=seed)
    fig = new_figure(w, h, dpi)
    spots = _layout(view, fig, panels=max(len(parts) if need_solids else 1, len(pics) or 1))
    if "cloud" in spots:
        draw_cloud(fig, spots["cloud"], parts, title=head if view == "cloud" else "")
    if "model" in spots:
        assert solids is not None
        draw_model(
            fig,
            spots["model"],
            solid_infos(parts, solids, overhangs=overhangs),
            title=head if view == "model" else "",
            overhangs=overhangs,
        )
    if "layers" in spots:
        _layers_panels(fig, spots["layers"], pics)
    if view == "all":
        fig.suptitle(f"{head} — {cloud_caption(parts)}", fontsize="large", weight="bold")
    elif view == "cloud":
        fig.text(0.5, 0.02, cloud_caption(parts), ha="center", va="bottom")
    elif view == "layers":
        fig.suptitle(head, fontsize="large", weight="bold")
    return fig


def plan_of_layer(job: Any, k: int) -> Any:
    """The :class:`~fabpore.paths.LayerPlan` of layer *k* of a G-code job."""
    plan = next(itertools.islice(job.plans(), k, k + 1), None)
    if plan is None:
        raise InputError(job.name, f"layer {k} was not planned")
    return plan


#: The 3D overview of a G-code file draws at most this many segments (the rest are thinned).
GCODE_OVERVIEW_SEGMENTS = 150_000

#: Default picture size of a G-code file's views: "layers" as a design's, "all" side by side.
GCODE_SIZES: dict[str, tuple[int, int]] = {"layers": PREVIEW_SIZES["layers"], "all": (1800, 900)}


def draw_gcode_overview(fig: Any, spec: Any, g: GcodeLayers, *, mark: int | None = None) -> Any:
    """Every extrusion of a G-code file in a 3D orthogonal view, coloured by height.

    Parameters
    ----------
    fig : Figure
    spec : SubplotSpec
    g : GcodeLayers
    mark : int, optional
        A layer drawn in the outer-perimeter colour (the one the layers view shows).
    """
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    total = sum(len(p.xy) - 1 for lay in g.layers for p in lay.paths)
    step = max(1, math.ceil(total / GCODE_OVERVIEW_SEGMENTS))
    segs, zs = [], []
    for k, lay in enumerate(g.layers):
        if step > 1 and k != mark and k % step:
            continue  # thin out whole layers: the overview keeps its shape
        for p in lay.paths:
            xy = np.asarray(p.xy, dtype=float)
            z3 = np.full((len(xy), 1), lay.z)
            v = np.hstack([xy, z3])
            segs.append(np.stack([v[:-1], v[1:]], axis=1))
            zs.append(np.full(len(xy) - 1, -1.0 if k == mark else lay.z))
    seg = np.concatenate(segs)
    zc = np.concatenate(zs)
    tops = g.tops
    norm = Normalize(vmin=float(tops.min()), vmax=float(max(tops.max(), tops.min() + 1e-6)))
    colours = colormaps["viridis"](norm(zc))
    colours[zc < 0] = (*to_rgb(COLOURS["outer"]), 1.0)
    ax = fig.add_subplot(spec, projection="3d", proj_type="ortho")
    ax.add_collection3d(Line3DCollection(seg, colors=colours, linewidths=0.4))
    pts = seg.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    lo[2] = 0.0
    _equal_box_3d(ax, lo, hi)
    ax.view_init(elev=VIEW_ELEV, azim=VIEW_AZIM)
    shown = "" if step == 1 else f", every {step}th layer"
    ax.set_title(f"{Path(g.source).name}: {len(g.layers)} layers{shown}")
    return ax


def to_rgb(colour: str) -> tuple[float, float, float]:
    """An RGB triple of a matplotlib colour name or hex string."""
    from matplotlib.colors import to_rgb as _to_rgb

    return _to_rgb(colour)


def gcode_figure(
    path: str | Path,
    *,
    view: str = "layers",
    layer: int | None = None,
    z: float | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: float = PREVIEW_DPI,
) -> Any:
    """The preview Figure of a G-code file (see :func:`render_gcode`).

    ``view="layers"`` draws one layer; ``view="all"`` puts a 3D overview of every layer
    beside it.
    """
    if view not in GCODE_SIZES:
        raise InputError("--view", f"a G-code file has the views 'layers' and 'all', got {view!r}")
    w, h = GCODE_SIZES[view]
    w, h = width_px or w, height_px or h
    check_size(w, h, dpi)
    g = read_gcode_layers(path)
    k = pick_layer(g.tops, layer=layer, z=z, where=str(path))
    pic = gcode_picture(g, k)
    fig = new_figure(w, h, dpi)
    if view == "all":
        gs = fig.add_gridspec(
            1, 2, width_ratios=[1.2, 1.0], left=0.03, right=0.97, top=0.9, bottom=0.16, wspace=0.1
        )
        draw_gcode_overview(fig, gs[0, 0], g, mark=k)
        _layers_panels(fig, gs[0, 1], [pic])
    else:
        _layers_panels(fig, _layout("layers", fig)["layers"], [pic])
    return fig


def _file_and_solids(
    design: Any,
    path: str | Path,
    realization: int | None,
    seed: int | None,
    size: tuple[int | None, int | None],
    default: tuple[int, int],
    dpi: float,
) -> tuple[tuple[int, int], list[Any], Any]:
    """What a picture of a G-code file against its design starts from: its size in pixels
    (*size*, else *default*; checked), the design's solids, and the file read (paths kept).
    The file's readability is checked before the solids are built."""
    from fabpore.fileio import check_readable
    from fabpore.gcodeio import read_gcode
    from fabpore.model import build_solids

    w, h = size[0] or default[0], size[1] or default[1]
    check_size(w, h, dpi)
    check_readable(path)
    solids = build_solids(design, realization=realization, seed=seed)
    return (w, h), solids, read_gcode(path)


#: Colours of the fidelity picture (``preview DESIGN --gcode FILE``).
FIDELITY_COLOURS = {
    "covered": "#66bb6a",  # green: the design, where beads cover it
    "missing": "#ffa726",  # orange: the design, bare
    "outside": "#e53935",  # red: beads outside the design
    "edge": "#202020",
}

#: Default size of the fidelity picture, px.
FIDELITY_SIZE = (1200, 1000)


def fidelity_figure(
    design: Any,
    path: str | Path,
    *,
    layer: int | None = None,
    z: float | None = None,
    realization: int | None = None,
    seed: int | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: float = PREVIEW_DPI,
) -> Any:
    """One layer of a G-code file over the design's exact section there
    (:mod:`fabpore.fidelity`): the section where beads cover it, where it is bare, the beads
    outside it, the section's edges, and the layer's figures in the title.

    Parameters
    ----------
    design : Design
        A single part, or a cascade printed nested (all its parts in the one file).
    path : path
        The G-code file, any slicer's.
    layer : int, optional
        The file's layer (its ``;LAYER:`` number as read; default: the middle one).
    z : float, optional
        Or the layer printing at height Z, mm.

    Raises
    ------
    InputError
        The file cannot be read or compared (see :func:`fabpore.fidelity.align`), no such
        layer, bad size.
    """
    from matplotlib.patches import Patch, PathPatch

    from fabpore import fidelity

    (w, h), solids, read = _file_and_solids(
        design, path, realization, seed, (width_px, height_px), FIDELITY_SIZE, dpi
    )
    a = fidelity.align(solids, read, where=str(path))
    numbers = [lay.index for lay, _ in a.layers]
    if layer is not None:
        if layer not in numbers:
            raise InputError(
                "--layer",
                f"{path} prints the design in layers {numbers[0]}..{numbers[-1]}, not {layer}",
            )
        k = numbers.index(layer)
    else:
        k = pick_layer(np.array([lay.z for lay, _ in a.layers]), layer=None, z=z, where=str(path))
    figs, dep = fidelity.measure_layer(a, k)
    section = a.sections[k]
    import shapely

    fig = new_figure(w, h, dpi)
    ax = fig.add_subplot(fig.add_gridspec(1, 1, left=0.07, right=0.95, top=0.88, bottom=0.12)[0])
    pieces = {
        "covered": shapely.intersection(section, dep),
        "missing": shapely.difference(section, dep),
        "outside": shapely.difference(dep, section),
    }
    for name, geom in pieces.items():
        mp = _polygon_path(geom)
        if mp is not None:
            ax.add_patch(PathPatch(mp, facecolor=FIDELITY_COLOURS[name], edgecolor="none"))
    for line in shapely.get_parts(shapely.boundary(section)):
        xy = np.asarray(line.coords)
        ax.plot(xy[:, 0], xy[:, 1], color=FIDELITY_COLOURS["edge"], lw=0.6)
    b = np.asarray(shapely.bounds(shapely.union(section, dep)), dtype=float)
    pad = 0.04 * max(b[2] - b[0], b[3] - b[1], 1.0)
    ax.set_xlim(b[0] - pad, b[2] + pad)
    ax.set_ylim(b[1] - pad, b[3] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    lay = a.layers[k][0]
    pores = f", pores open {figs.pores_open} of {figs.pores}" if figs.pores else ""
    ax.set_title(
        f"{Path(path).name}, layer {lay.index} (z {lay.z:.2f} mm) over {design.name}'s section\n"
        f"IoU {figs.iou:.4f}: {100 * figs.covered_share:.1f} % of the section covered, "
        f"{100 * figs.outside_share:.1f} % of the beads outside it, "
        f"{100 * figs.outline_share:.1f} % of its edges reached{pores}",
        fontsize=10,
    )
    ax.legend(
        handles=[
            Patch(color=FIDELITY_COLOURS["covered"], label="design, covered by beads"),
            Patch(color=FIDELITY_COLOURS["missing"], label="design, bare"),
            Patch(color=FIDELITY_COLOURS["outside"], label="beads outside the design"),
        ],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.07),
        ncol=3,
        frameon=False,
    )
    return fig


#: Colours of the walls picture (``preview DESIGN --gcode FILE --view walls``).
WINDOWS_COLOURS = {
    "wall": "#9e9e9e",  # grey: the design's wall, printed
    "missing": "#ffa726",  # orange: the design's wall, not printed (see-through in the print)
    "open": "#ffffff",  # white: a window of the design, open in the print
    "closed": "#e53935",  # red: a window of the design, shut by the print
}

#: Default size of the walls picture, px.
WINDOWS_SIZE = (1400, 560)


def windows_figure(
    design: Any,
    path: str | Path,
    *,
    realization: int | None = None,
    seed: int | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: float = PREVIEW_DPI,
) -> Any:
    """A G-code file's print seen from the design's axis, unrolled
    (:meth:`fabpore.fidelity.Fidelity.windows`): for each angle and layer, whether the ray
    through the wall meets the layer's section and its beads — the wall printed, the wall
    missing, the design's windows open or shut — with ``info --gcode``'s window figures in
    the title.

    Raises
    ------
    InputError
        As :func:`fidelity_figure`.
    """
    from matplotlib.patches import Patch

    from fabpore import fidelity

    (w, h), solids, read = _file_and_solids(
        design, path, realization, seed, (width_px, height_px), WINDOWS_SIZE, dpi
    )
    fid = fidelity.compare(solids, read, where=str(path))
    designed, made = (m.T for m in fid.ray_map())  # (n_θ, layers) each
    rgb = np.empty((*designed.shape, 3))
    for name, where in (
        ("wall", designed & made),
        ("missing", designed & ~made),
        ("open", ~designed & ~made),
        ("closed", ~designed & made),
    ):
        rgb[where] = matplotlib_rgb(WINDOWS_COLOURS[name])
    # each layer a row from its base to its top (the file's z)
    edges = np.r_[fid.layers[0].z - fid.layers[0].height, [lay.z for lay in fid.layers]]
    fig = new_figure(w, h, dpi)
    ax = fig.add_subplot(fig.add_gridspec(1, 1, left=0.06, right=0.97, top=0.82, bottom=0.2)[0])
    theta = np.linspace(0.0, 360.0, designed.shape[0] + 1)
    ax.pcolormesh(theta, edges, np.transpose(rgb, (1, 0, 2)), shading="flat", rasterized=True)
    ax.set_xlim(0.0, 360.0)
    ax.set_ylim(edges[0], edges[-1])
    ax.set_xlabel("angle about the axis (°)")
    ax.set_ylabel("z above the bed (mm)")
    ax.set_xticks(np.arange(0, 361, 45))
    win = fid.windows()
    centre, r_in, r_out = fidelity.axis_of(solids)
    pct = fidelity.percent
    ax.set_title(
        f"{Path(path).name} against {design.name}, seen from the axis ({centre[0]:g}, "
        f"{centre[1]:g}) between radii {r_in:g} and {r_out:g} mm, each layer's section and "
        f"beads\nsee-through: {pct(win['see_through_design'])} designed, "
        f"{pct(win['see_through_print'])} printed; {pct(win['windows_kept'])} of the windows "
        f"kept, {pct(win['wall_kept'])} of the wall",
        fontsize=10,
    )
    ax.legend(
        handles=[
            Patch(facecolor=WINDOWS_COLOURS[k], edgecolor="#202020", lw=0.5, label=label)
            for k, label in (
                ("wall", "wall, printed"),
                ("missing", "wall, not printed"),
                ("open", "window, open"),
                ("closed", "window, shut by the print"),
            )
        ],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        ncol=4,
        frameon=False,
    )
    return fig


def matplotlib_rgb(colour: str) -> tuple[float, float, float]:
    """A colour as matplotlib reads it, (r, g, b) in 0..1."""
    from matplotlib.colors import to_rgb

    return to_rgb(colour)


def render_design(design: Any, **kwargs: Any) -> bytes:
    """PNG bytes of a design's preview.

    Parameters
    ----------
    design : Design
    view : {"cloud", "model", "layers", "all"}
    realization, seed : int, optional
        Override the design's.
    layer : int, optional
        Printer layer to draw (0-based), for "layers" and "all".
    z : float, optional
        Or the height that layer prints, mm (bed coordinates).
    options : SliceOptions, optional
        Slicing overrides for "layers" and "all".
    width_px, height_px : int, optional
        Picture size; default :func:`default_size` of the view.
    dpi : float
        Scales text and lines; not the pixel size.

    Raises
    ------
    InputError
        Unknown view, layer out of range, bad size.
    """
    return figure_png(design_figure(design, **kwargs))


def render_gcode(path: str | Path, **kwargs: Any) -> bytes:
    """PNG bytes of one layer of a G-code file (keywords as :func:`gcode_figure`)."""
    return figure_png(gcode_figure(path, **kwargs))


def is_gcode_path(text: str) -> bool:
    """Whether the DESIGN argument names a G-code file (by its suffix)."""
    return Path(text).suffix.lower() in GCODE_SUFFIXES


__all__ = [
    "COLOURS",
    "PREVIEW_SIZES",
    "VIEWS",
    "GcodeLayers",
    "LayerPicture",
    "SolidInfo",
    "Stroke",
    "boundary_faces",
    "default_size",
    "design_figure",
    "draw_cloud",
    "draw_layer",
    "draw_model",
    "figure_png",
    "gcode_figure",
    "gcode_kind",
    "pick_layer",
    "plan_picture",
    "read_gcode_layers",
    "render_design",
    "render_gcode",
    "windows_figure",
]
