"""fabpore: porous structures from stochastic layered point clouds, printed directly.

The pipeline (see ``docs/ARCHITECTURE.md``)::

    Design ─► LayeredCloud ─► Solid ─► Slices ─► Toolpath ─► G-code lines ─► Host ─► port

Examples
--------
>>> import fabpore
>>> design = fabpore.load_design("fig3a")
>>> cloud = design.cloud(realization=2)
>>> cloud.points.shape
(500, 3)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import serial as _serial

from fabpore._version import __version__

# pyserial finds URL handlers as ``<package>.protocol_<scheme>``: this makes
# ``serial.serial_for_url("marlinsim://")`` work once fabpore is imported.
if "fabpore.emulator" not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append("fabpore.emulator")

if TYPE_CHECKING:
    from fabpore.design import Design

__all__ = ["__version__", "load_design"]


def load_design(path_or_name: Any) -> Design:
    """Load a design from a ``.toml`` path or a built-in name (``fabpore list``).

    See :func:`fabpore.design.load_design`.
    """
    from fabpore.design import load_design as _load

    return _load(path_or_name)
