"""Tolerances and fixed numbers, in one place (machine and material numbers live in profiles)."""

#: Relative tolerance for geometric comparisons (scaled by the cloud's extent).
GEOM_RTOL = 1e-9

#: G-code: segments shorter than this (mm) are not extrusions of their own (reader, writer).
GCODE_MIN_SEGMENT = 1e-6

#: Safety envelope: slack allowed beyond the build volume for rounding, mm.
SAFETY_SLACK = 1e-3

# --- host (print-now) -----------------------------------------------------------------------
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
#: Command slots assumed when ADVANCED_OK does not tell (Marlin's BUFSIZE default is 4).
HOST_DEFAULT_SLOTS = 4
#: Numbered lines kept for resends; must exceed the largest window.
HOST_HISTORY = 512
#: Identical consecutive resend requests before the link is declared stuck.
HOST_MAX_RESENDS = 10
#: Marlin's MAX_CMD_SIZE − 1: longer lines are truncated by the firmware.
HOST_MAX_LINE = 95
#: mm a move may lie outside the build volume (purge lines at Y−3 and the like).
HOST_SAFETY_MARGIN = 5.0

# --- slicer (fabpore.slicer) ---
#: A slicing plane closer than this × the solid's extent to a vertex height is moved up by it.
SLICE_NUDGE_RTOL = 1e-7
#: Section rings and pieces with |area| below this × extent² are degenerate and dropped.
SLICE_AREA_RTOL = 1e-14
#: A top remainder of at least this × layer height becomes its own (thinner) last layer;
#: a smaller one is added to the last layer.
LAST_LAYER_MIN_FRACTION = 0.5

#: Preview: a height within this of a layer's top belongs to that layer (``--z``), mm.
PREVIEW_Z_TOL = 1e-6
