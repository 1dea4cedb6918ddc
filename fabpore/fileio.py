"""Atomic output files: written to a temporary file beside the target, then renamed."""

from __future__ import annotations

import contextlib
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from fabpore.errors import InputError


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside *path*; rename it onto *path* only on success.

    A failure (any exception, Ctrl-C included) removes the temporary file, so no partial
    output is ever left behind. A symbolic link is followed: the file it points to is
    replaced, the link stays. A character device or a FIFO (``/dev/null``, a pipe) is written
    to directly, as a shell's ``>`` would, and stays what it is (a rename would replace it
    with a plain file).

    Examples
    --------
    >>> with atomic_write("/tmp/out.csv") as f:  # doctest: +SKIP
    ...     f.write("x,y,z\\n")
    """
    target = check_writable(path)
    if _special(target):
        with open(target, mode, **kwargs) as f:
            yield f
        return
    directory = target.parent if str(target.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=directory)
    except OSError as e:
        raise InputError(str(path), f"cannot write here: {e.strerror or e}") from e
    os.close(fd)
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs follow the umask
        try:
            os.replace(tmp, target)
        except OSError as e:  # e.g. the target became a directory meanwhile
            raise InputError(str(path), f"cannot write here: {e.strerror or e}") from e
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def check_readable(path: str | os.PathLike[str]) -> Path:
    """*path* as a Path if it names a file that can be read; checked before any work.

    Raises
    ------
    InputError
        No such file, a directory, or no permission to read it (exit code 2).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(str(path), "no such file")
    if p.is_dir():
        raise InputError(str(path), "is a directory, not a file")
    if not os.access(p, os.R_OK):
        raise InputError(str(path), "cannot be read (permission denied)")
    return p


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Where an output file given as *path* is written, if it can be; checked before any work.

    The path itself, or what a symbolic link there points to (followed to the end); an
    existing character device or FIFO must be writable itself, anything else needs a
    writable directory.

    Raises
    ------
    InputError
        Its directory does not exist or cannot be written to, *path* is a directory, a block
        device or a socket, or its name is too long for the system.
    """
    given = Path(path)
    try:
        if _special(given):  # os.stat follows links: /dev/stdout, a link to a FIFO
            if not os.access(given, os.W_OK):
                raise InputError(str(given), "is not writable")
            return given
        target = Path(os.path.realpath(given)) if given.is_symlink() else given
        directory = target.parent if str(target.parent) else Path(".")
        if not directory.is_dir():
            raise InputError(str(given), f"directory {str(directory)!r} does not exist")
        if target.is_dir():
            raise InputError(str(given), "is a directory, not a file")
        if target.exists() and not target.is_file():  # a block device, a socket
            raise InputError(str(given), "is not a regular file, a character device or a FIFO")
        if not os.access(directory, os.W_OK | os.X_OK):
            raise InputError(str(given), f"directory {str(directory)!r} is not writable")
    except OSError as e:  # ENAMETOOLONG, a symlink loop, …
        raise InputError(str(given), f"cannot write here: {e.strerror or e}") from None
    return target


def _special(path: Path) -> bool:
    """Whether *path* is an existing character device or FIFO (written to in place)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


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

    Raises
    ------
    InputError
        Several parts and *path* a character device or FIFO.
    """
    p = Path(path)
    if count == 1:
        return [p]
    if _special(p):  # /dev/null-1 … would be new files beside the device
        raise InputError(
            str(path),
            f"is a device or FIFO, and there are {count} parts: give a file name (the parts go "
            "to FILE-1, FILE-2, …)",
        )
    return [p.with_name(f"{p.stem}-{i}{p.suffix}") for i in range(1, count + 1)]
