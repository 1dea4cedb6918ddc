"""Atomic output files: written to a temporary file beside the target, then renamed."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from fabpore.errors import InputError


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside *path*; rename it onto *path* only on success.

    A failure (any exception, Ctrl-C included) removes the temporary file, so no partial
    output is ever left behind.

    Examples
    --------
    >>> with atomic_write("/tmp/out.csv") as f:  # doctest: +SKIP
    ...     f.write("x,y,z\\n")
    """
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(str(target), f"directory {str(directory)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=directory)
    os.close(fd)
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs follow the umask
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def part_paths(path: str | os.PathLike[str], count: int) -> list[Path]:
    """Output paths for a multi-part result: ``FILE-1.ext``, ``FILE-2.ext`` … (or *path* alone).

    Parameters
    ----------
    path
        The path the user gave.
    count
        Number of parts.
    """
    p = Path(path)
    if count == 1:
        return [p]
    return [p.with_name(f"{p.stem}-{i}{p.suffix}") for i in range(1, count + 1)]
