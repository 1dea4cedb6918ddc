"""Atomic output files: written to a temporary file beside the target, then renamed."""

from __future__ import annotations

import contextlib
import os
import re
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
    target = check_writable(path)
    directory = target.parent if str(target.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=directory)
    except OSError as e:
        raise InputError(str(target), f"cannot write here: {e.strerror or e}") from e
    os.close(fd)
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs follow the umask
        try:
            os.replace(tmp, target)
        except OSError as e:  # e.g. the target became a directory meanwhile
            raise InputError(str(target), f"cannot write here: {e.strerror or e}") from e
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def check_writable(path: str | os.PathLike[str]) -> Path:
    """*path* as a Path, if an output file can be written there; checked before any work.

    Raises
    ------
    InputError
        Its directory does not exist or cannot be written to, or *path* is a directory.
    """
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(str(target), f"directory {str(directory)!r} does not exist")
    if target.is_dir():
        raise InputError(str(target), "is a directory, not a file")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise InputError(str(target), f"directory {str(directory)!r} is not writable")
    return target


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_stem(name: str) -> str:
    """*name* (a design's) as a file name in the current folder: no directories, no hidden file.

    Characters other than letters, digits, ``-``, ``_`` and ``.`` become ``_``, and leading dots
    go: a design named ``../x`` must not write outside the folder it is sliced in.

    >>> file_stem("fig3a-uniform"), file_stem("../../etc/x"), file_stem("a b/c")
    ('fig3a-uniform', '_.._etc_x', 'a_b_c')
    """
    stem = re.sub(r"[^\w.-]", "_", name, flags=re.ASCII).lstrip(".")
    return stem or "design"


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
