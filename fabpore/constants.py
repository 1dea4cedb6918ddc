"""Tolerances and fixed numbers, in one place (machine and material numbers live in profiles)."""

#: Relative tolerance for geometric comparisons (scaled by the cloud's extent).
GEOM_RTOL = 1e-9

#: G-code: segments shorter than this (mm) are not extrusions of their own (reader, writer).
GCODE_MIN_SEGMENT = 1e-6

#: G-code: runs over air printed with the overhang fan less than this far apart (mm of
#: extrusion, a few hundredths of a second) are one run: the fan is not switched back for it.
GCODE_FAN_JOIN = 2.0
#: A pause (``--pause-at``) lifts the nozzle to this height over the bed before it parks, mm,
#: and at least :data:`PAUSE_Z_RAISE_MIN` above the last layer (never above the build volume):
#: Marlin's default ``NOZZLE_PARK_POINT`` Z and ``NOZZLE_PARK_Z_RAISE_MIN``.
PAUSE_PARK_Z = 20.0
PAUSE_Z_RAISE_MIN = 2.0

#: Safety envelope: slack allowed beyond the build volume for rounding, mm.
SAFETY_SLACK = 1e-3

#: Marlin's default most Z accelerates (``DEFAULT_MAX_ACCELERATION``'s Z, ``M201 Z``), mm/s²:
#: a printer profile's ``[motion] z_accel`` when it gives none.
MARLIN_Z_ACCEL = 100.0

# --- host (print-now) -----------------------------------------------------------------------
#: The user's pause (print-now's ``pause``): the retraction, mm, and the feed rates, mm/min,
#: of Marlin's ``PAUSE_PARK_RETRACT_LENGTH``, its E maximum (25 mm/s), ``NOZZLE_PARK_Z_FEEDRATE``
#: and ``NOZZLE_PARK_XY_FEEDRATE``.
HOST_PAUSE_RETRACT = 2.0
HOST_PAUSE_E_FEED = 1500.0
HOST_PAUSE_Z_FEED = 300.0
HOST_PAUSE_XY_FEED = 6000.0
#: Marlin's ``EXTRUDE_MINTEMP`` (°C): below this hotend target the pause does not retract (the
#: firmware would refuse the cold extrusion).
EXTRUDE_MINTEMP = 170.0
#: Seconds without progress (an ``ok``, a resend, a busy or heating report) before an M105 poke.
HOST_POKE_AFTER = 3.0
#: Seconds without progress before the printer is given up as dead (``--timeout``).
HOST_TIMEOUT = 20.0
#: The same, while a long command (G28, G29, M109, M190, M400, G4 …) is unacknowledged.
HOST_LONG_TIMEOUT = 900.0
#: Seconds to wait for ``start`` after opening a port (boards that reset on open).
HOST_BOOT_WAIT = 2.5
#: Seconds to get the first answer to ``M110`` before giving up on the port.
HOST_CONNECT_TIMEOUT = 15.0
#: Bytes of the firmware's serial receive buffer (Marlin's HAL default).
HOST_RX_BUFFER = 128
#: Command slots assumed when ADVANCED_OK does not tell (conservative; Marlin's default is 4).
HOST_DEFAULT_SLOTS = 2
#: Numbered lines kept for resends; must exceed the largest window.
HOST_HISTORY = 512
#: Identical consecutive resend requests before the link is declared stuck.
HOST_MAX_RESENDS = 10
#: Marlin's MAX_CMD_SIZE − 1: longer lines are truncated by the firmware.
HOST_MAX_LINE = 95
#: Characters a numbered line adds to its command: ``N``, the space after the number, ``*`` and
#: up to three checksum digits (``N<number> <command>*<checksum>``).
HOST_LINE_FRAMING = 6
#: Digits of the largest line number Marlin takes (its ``long``: 2,147,483,647).
MARLIN_LINE_NUMBER_DIGITS = 10
#: mm a move may lie outside the build volume (purge lines at Y−3 and the like).
HOST_SAFETY_MARGIN = 5.0

# --- slicer (fabpore.slicer) ---
#: A slicing plane closer than this × the solid's extent to a vertex height is moved up by it.
SLICE_NUDGE_RTOL = 1e-7
#: Section rings and pieces with |area| below this × extent² are degenerate and dropped.
SLICE_AREA_RTOL = 1e-14
#: Where a layer's tet sections do not tile (degenerate clouds), the overlay of them is closed
#: by this × extent to seal zero-width slits (1e-9: a nanometre on a 1 m part).
SLICE_CLOSE_RTOL = 1e-9
#: A layer whose Clipper region (even-odd) differs in area from its rings' signed area by more
#: than this × their total |area| (a hole outside its contour, rings that cross) is redone; the
#: planning's check in place of GEOS's validity. Clipper's grid of 1e-8 mm moves a 2000 mm²
#: section's area by about 1e-9 of it.
SLICE_REGION_RTOL = 1e-8
#: Slicing heights that reach fewer than this fraction of a solid's tetrahedra (a planning
#: task's layers) get the boundary of those tetrahedra alone, not the whole solid's.
SLICE_SUBCOMPLEX_FRACTION = 0.5
#: A top remainder of at least this × layer height becomes its own (thinner) last layer;
#: a smaller one is added to the last layer.
LAST_LAYER_MIN_FRACTION = 0.5

#: Preview: a height within this of a layer's top belongs to that layer (``--z``), mm.
PREVIEW_Z_TOL = 1e-6

# --- toolpath (fabpore.toolpath) ---
#: Segments per quarter circle in rounded offsets (shapely ``quad_segs``).
TOOLPATH_ARC_SEGMENTS = 3
#: Default narrowest feature printed (``min_width``), as a fraction of the line width; thinner
#: features are dropped and reported. (PrusaSlicer Arachne's min_feature_size is 25 % of d.)
TOOLPATH_MIN_FEATURE_FRACTION = 0.05
#: Default narrowest bead extruded (``min_bead``), as a fraction of the line width; features
#: between min_width and this are widened to it. PrusaSlicer's thin walls use nozzle/3, which
#: is 0.296 w at its default width w = 1.125 × nozzle (callers that know the nozzle pass it).
TOOLPATH_MIN_BEAD_FRACTION = 0.3
#: Path simplification tolerance, mm (PrusaSlicer's ``gcode_resolution``).
TOOLPATH_RESOLUTION = 0.0125
#: Boundary sampling of a thin wall or gap for its medial axis (fractions of the line width
#: w): each part's mean width (2 · area / perimeter), clipped to this range. A wall much
#: thinner than its sampling has a medial axis in pieces (a 2.5 mm sliver 0.04 mm wide of
#: fig5 came out as seven pieces of 0.06–0.15 mm at w/4, two of them printed); sampling at
#: its width joins them (fig5's dropped area 2.01 → 1.20 %). Samples δ ≤ t apart on a strip
#: t wide put its medial nodes within δ²/(8t) ≤ t/8 of the centre line, which the smoothing
#: of :func:`fabpore.medial._smooth` cancels; wide parts sampled at up to w/2 take fewer
#: samples than at w/4 (the beads' widths come from distances to the boundary, not from the
#: samples).
TOOLPATH_MEDIAL_STEP = (0.0625, 0.5)
#: Combed travels (``travel = "comb"``) run at least this × the line width inside the section:
#: over the outer perimeter's inner half, clear of the pore's edge. A route is simplified
#: within half of it, so that it stays inside.
TOOLPATH_COMB_MARGIN = 0.25
#: A bead's end this × the line width or less outside the comb region (a thin wall's, a gap
#: fill's) joins it by the shortest line, when the section covers that line.
TOOLPATH_COMB_REACH = 1.0

# --- Solids (hull, topology, mesh, metrics) -------------------------------------------

#: A tetrahedron is *flat* when |6·volume| ≤ FLAT_TET_RTOL × (longest edge from its first vertex)³.
FLAT_TET_RTOL = 1e-10

#: The concave hull is *degenerate* when every solid tetrahedron of the Delaunay
#: tetrahedralisation has the same circumradius within this relative tolerance.
DEGENERATE_ALPHA_RTOL = 1e-6

#: Clouds with at least this many points get the alpha complex by overlapping z-slabs.
SLAB_MIN_POINTS = 100_000

#: Target number of points per z-slab (before the overlap).
SLAB_POINTS = 50_000

#: Distance (mm) by which the copies of a split non-manifold vertex are moved apart along
#: their own sheet (0.2 µm), so that they stay distinct in float32 STL and after a vertex merge.
MESH_SPLIT_OFFSET = 2e-4

#: Largest relative difference allowed between the exported mesh volume and the solid's.
MESH_VOLUME_RTOL = 5e-3

#: ``info``'s overhangs: boundary facing down more steeply than this from the vertical
#: (degrees; the 45° rule of thumb for what prints without support).
INFO_OVERHANG_ANGLE = 45.0

#: Most voxels used by ``info --detailed`` (the voxel size grows to respect it).
DETAILED_MAX_VOXELS = 3_000_000
#: Most voxels a given voxel size (``info --detailed --voxel``) may make: a bool and a
#: float64 grid of this size take 0.45 GB together.
DETAILED_MAX_GIVEN_VOXELS = 50_000_000
#: Mitre limit of perimeter offsets (sharp corners kept up to this × the offset; PrusaSlicer: 3).
TOOLPATH_MITRE_LIMIT = 3.0
#: Preview: a dropped area below this × the section area is rounding, not marked.
PREVIEW_DROPPED_RTOL = 1e-9
#: Thin parts smaller than this × the line width (bounding-box diagonal) get one straight bead
#: along their long axis instead of a medial-axis path.
TOOLPATH_SMALL_PART = 4.0
#: Emulator: slack (in bytes) when counting how many bytes of a timed write have arrived by
#: a given time, so that float rounding never loses or gains a byte exactly on a boundary.
EMULATOR_BYTE_SLACK = 1e-9
#: Thin parts smaller than this × line width² get no bead of their own (a dab, not a line).
TOOLPATH_MIN_PART_AREA = 0.5
#: The regions subtracted to find thin walls and gaps (the outer loop's reach, the next loop's
#: outside) are grown by this much more, mm (100 units of Clipper's grid): an offset of an
#: offset puts its edges back within a few grid units of where they were, and a difference
#: along those edges is a hairline the whole boundary long (5 × the vertices of the real thin
#: parts at 50k) that the openings after it then had to remove. Costs ≤ this × perimeter of
#: the thin parts' area.
TOOLPATH_REACH_EPS = 1e-6
#: Layers whose thin walls and gap fill :func:`fabpore.toolpath.plan_layers` makes in one pass
#: (the beads are the same for any number; a pass has a fixed cost of some milliseconds). At
#: least a planning task's layers (``fabpore.pipeline.PLAN_CHUNK``, 20): one pass a task.
TOOLPATH_BATCH_LAYERS = 24

#: Layer thicknesses are rounded to this many decimals of a millimetre (a picometre) when a
#: layer's toolpaths are planned: the differences of layer tops carry an ulp or two of noise.
LAYER_HEIGHT_DECIMALS = 9

#: G-code pipeline: when GEOS fails on a layer's toolpath (a TopologyException from floating
#: point noding), the layers are planned again with their sections snapped to this grid, mm.
GEOS_RETRY_GRID = 1e-6

#: Two tetrahedra whose circumradii and circumcentres agree to this relative tolerance share
#: their circumsphere: the cloud has cospherical points and no unique Delaunay
#: tetrahedralisation (:func:`fabpore.hull._cospherical`). Rounding differs by ≈ 1e-13 between
#: vertex subsets of one sphere; distinct spheres of random clouds are never this close.
COSPHERE_RTOL = 1e-9

#: Thin walls and gap fill: a part's beads are ``h(1 − π/4) + k × (wall width)`` wide, with one
#: factor k in [1, TOOLPATH_BALANCE_MAX] per part, so that the part deposits its own area
#: (:func:`fabpore.toolpath._balance`; at most TOOLPATH_BALANCE_STEPS Newton/bisection steps).
TOOLPATH_BALANCE_MAX = 2.0
TOOLPATH_BALANCE_STEPS = 12

#: Largest design accepted: layers of one [[cloud]] set, and points of the whole cloud (its
#: sets' n × points-per-layer × layers, a stochastic n at the top of its nominal range). A
#: typo in ``count`` or ``n`` is refused at once instead of filling memory: the 3D Delaunay of
#: 10 M points would need far more than this machine's 24 GiB (400 k points take 1.2 GB in
#: ``fabpore gcode``).
DESIGN_MAX_LAYERS = 100_000
DESIGN_MAX_POINTS = 10_000_000

#: Largest sweep accepted (``fabpore sweep``): values of one ``--vary``, grid points (designs ×
#: the product of the axes' values) and rows (grid points × realizations). A typo in a STEP
#: (``8:9:1e-9``: 10⁹ values) is refused at once instead of filling memory. Each grid point is
#: a validated design mapping the plan keeps (≈ 0.5 ms and 1.3 kB: 100,000 take a minute and
#: 130 MB before the first row); each row ≈ 1.1 kB of the driver's bookkeeping (its task, its
#: CSV line kept for the final sort: 1 M rows ≈ 1.1 GB) and tens of milliseconds of a core
#: (fig3a ≈ 25 ms: 1 M rows ≈ 3.5 h on 2 cores; the paper's comparisons take 200).
SWEEP_MAX_VALUES = 100_000
SWEEP_MAX_POINTS = 100_000
SWEEP_MAX_ROWS = 1_000_000
