"""Point-cloud files: ``.csv`` (x,y,z with a header), ``.xyz``, ``.ply`` (binary), ``.npy``."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from fabpore.errors import InputError
from fabpore.fileio import atomic_write

FORMATS = (".csv", ".xyz", ".ply", ".npy")


def check_format(path: str | Path) -> str:
    """The lower-case suffix of *path*, if it is a cloud format; else InputError."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise InputError(
            str(path), f"unknown point-cloud format {suffix!r} (use {', '.join(FORMATS)})"
        )
    return suffix


def encode(points: np.ndarray, suffix: str) -> bytes:
    """The file content for *points* (N, 3) float64 in the format *suffix*."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if suffix == ".npy":
        raw = io.BytesIO()
        np.save(raw, pts)
        return raw.getvalue()
    if suffix == ".ply":
        header = (
            "ply\nformat binary_little_endian 1.0\ncomment made by fabpore\n"
            f"element vertex {len(pts)}\nproperty double x\nproperty double y\n"
            "property double z\nend_header\n"
        )
        return header.encode("ascii") + pts.astype("<f8").tobytes()
    buf = io.StringIO()
    if suffix == ".csv":
        buf.write("x,y,z\n")
        np.savetxt(buf, pts, fmt="%.9g", delimiter=",")
    else:
        np.savetxt(buf, pts, fmt="%.9g", delimiter=" ")
    return buf.getvalue().encode("ascii")


def write_cloud(points: np.ndarray, path: str | Path) -> Path:
    """Write *points* (N, 3) to *path* atomically; the format follows the suffix."""
    data = encode(points, check_format(path))
    with atomic_write(path, "wb") as f:
        f.write(data)
    return Path(path)


def read_cloud(path: str | Path) -> np.ndarray:
    """Read a file written by :func:`write_cloud` back as (N, 3) float64."""
    suffix = check_format(path)
    if suffix == ".npy":
        return np.load(path)
    if suffix == ".ply":
        data = Path(path).read_bytes()
        end = data.index(b"end_header\n") + len(b"end_header\n")
        return np.frombuffer(data[end:], dtype="<f8").reshape(-1, 3).copy()
    skip = 1 if suffix == ".csv" else 0
    delim = "," if suffix == ".csv" else None
    return np.loadtxt(path, delimiter=delim, skiprows=skip, ndmin=2)
