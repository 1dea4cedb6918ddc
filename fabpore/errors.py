"""The error root of fabpore and its few specific kinds.

Every error the library raises on purpose is a :class:`FabporeError`. Each carries
*where* (a file, key, layer, port …) and *what* went wrong, and the exit code the
CLI returns for it. Only :mod:`fabpore.cli` catches them.
"""

from __future__ import annotations


class FabporeError(Exception):
    """Root of every error fabpore raises on purpose."""

    exit_code = 2

    def __init__(self, where: str, what: str) -> None:
        super().__init__(f"{where}: {what}")
        self.where = where
        self.what = what


class InputError(FabporeError):
    """Bad input from the user: usage, design, profile or file (exit 2)."""

    exit_code = 2


class DesignError(InputError):
    """A design file is malformed or holds a value out of range."""


class ProfileError(InputError):
    """A printer or material profile is malformed or out of range."""


class GeometryError(InputError):
    """The requested solid cannot be built from this cloud (e.g. a degenerate hull)."""


class SafetyError(InputError):
    """A move or temperature lies outside what the printer allows."""


class WorkError(FabporeError):
    """The work itself failed: printer error, disconnect, firmware halt (exit 1)."""

    exit_code = 1


class PrinterError(WorkError):
    """The firmware reported a fault, or the protocol could not continue."""


class DisconnectError(WorkError):
    """The port went away during a job."""


class Cancelled(FabporeError):
    """The user cancelled the work (exit 130)."""

    exit_code = 130
