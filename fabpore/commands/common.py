"""Options shared by several commands."""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator
from typing import Any

from fabpore.argtypes import nonneg_int


def add_design_arguments(p: argparse.ArgumentParser) -> None:
    """DESIGN plus the common ``--realization``, ``--seed`` and ``-q`` options."""
    p.add_argument("design", metavar="DESIGN", help="a design .toml file or a built-in name")
    p.add_argument(
        "--realization",
        "-t",
        type=nonneg_int,
        default=None,
        metavar="T",
        help="the paper's time t: selects the random stream (overrides the design)",
    )
    p.add_argument("--seed", type=nonneg_int, default=None, metavar="S", help="override the seed")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler``: where the z-slabs of a large alpha complex run."""
    g = p.add_argument_group(
        "parallel work (gcode's toolpath planning; with Qhull, the z-slabs of ≥ 100k-point clouds)"
    )
    g.add_argument(
        "--workers",
        type=nonneg_int,
        default=None,
        metavar="N",
        help="processes planning toolpaths or computing slabs (default: one per core; "
        "1 = in this process)",
    )
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="compute the slabs on an existing Dask cluster (tcp://host:8786)",
    )


@contextlib.contextmanager
def slab_executor(args: argparse.Namespace) -> Iterator[Any]:
    """The executor the options ask for (``None``: in this process), closed afterwards.

    The local process pool is made at the first slab (:class:`LazyProcessPool`): a cloud the
    HXT backend tetrahedralises at once, or a small one, never pays for it.
    """
    if getattr(args, "scheduler", None):
        from fabpore.sweep import connect, executor

        client = connect(args.scheduler)
        try:
            yield executor(client)
        finally:
            client.close()
        return
    workers = getattr(args, "workers", None)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers <= 1:
        yield None
        return
    pool = LazyProcessPool(workers)
    try:
        yield pool
    finally:
        pool.shutdown()


class LazyProcessPool:
    """A forked process pool of *workers* processes, made at the first :meth:`map`.

    Importing :mod:`concurrent.futures.process` and making the pool cost ≈ 30 ms before the
    design's solid is built, where nothing runs beside them; with HXT no slab runs at all
    (and :func:`fabpore.pipeline.gcode_jobs` imports the module on its warm-up thread).
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: Any = None

    def map(self, fn: Any, *iterables: Any, **kwargs: Any) -> Iterator[Any]:
        """``ProcessPoolExecutor.map``, the pool made first if need be."""
        if self._pool is None:
            import concurrent.futures
            import multiprocessing

            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("fork")
            )
        return self._pool.map(fn, *iterables, **kwargs)

    @property
    def started(self) -> bool:
        """Whether the pool has been made (a slab was mapped)."""
        return self._pool is not None

    def shutdown(self) -> None:
        """Shut the pool down, if made: wait for its workers, cancel what is queued."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def progress_bar(**kwargs: Any) -> Any:
    """A tqdm bar on stderr (``kwargs`` are tqdm's), drawn also on a 0 × 0 pseudo-terminal.

    A terminal that reports no size (script(1), some IDE consoles) gets no bar from tqdm, which
    hides bars below the last row: 80 × 24 is assumed there.
    """
    import sys

    from tqdm import tqdm

    try:
        size = os.get_terminal_size(sys.stderr.fileno())
        sized = bool(size.columns and size.lines)
    except (OSError, ValueError):
        sized = False
    if not sized:
        kwargs.update(ncols=80, nrows=24, dynamic_ncols=False)
    return tqdm(file=sys.stderr, **kwargs)
