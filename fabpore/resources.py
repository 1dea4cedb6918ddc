"""Where the built-in designs and profiles live, installed or in a checkout.

In a wheel they are package data under ``fabpore/profiles``; in a source checkout
(editable install) they are the repository's top-level ``profiles/`` folder.
"""

from __future__ import annotations

from pathlib import Path

from fabpore.errors import InputError

KINDS = ("designs", "printers", "materials")


def profiles_root() -> Path:
    """The folder holding ``designs/``, ``printers/`` and ``materials/``."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "profiles", here.parent / "profiles"):
        if (candidate / "designs").is_dir():
            return candidate
    raise InputError("fabpore", "built-in profiles not found: the installation is incomplete")


def builtin_names(kind: str) -> list[str]:
    """Sorted names of the built-in entries of *kind* (``designs``, ``printers``, ``materials``)."""
    folder = profiles_root() / kind
    return sorted(p.stem for p in folder.glob("*.toml"))


def resolve(kind: str, name_or_path: str | Path) -> Path:
    """The TOML file for a built-in name or a path.

    Raises
    ------
    InputError
        When it is neither an existing file nor a built-in name.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in str(name_or_path):
        if p.is_dir():
            raise InputError(str(p), "is a directory, not a file")
        if not p.is_file():
            raise InputError(str(p), "no such file")
        return p
    candidate = profiles_root() / kind / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    known = ", ".join(builtin_names(kind))
    raise InputError(str(name_or_path), f"not a file and not a built-in {kind[:-1]} ({known})")
