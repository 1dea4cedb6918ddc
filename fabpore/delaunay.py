"""Delaunay tetrahedralisations of clouds: Qhull (scipy) or HXT (gmsh).

Two backends give the same tetrahedra for points in general position (every stochastic
cloud): the Delaunay tetrahedralisation is unique there, and both use exact predicates.

* **Qhull** (``scipy.spatial.Delaunay``): lifts the points to a 4D paraboloid and takes the
  lower convex hull. Robust for degenerate input (cospherical layers of Eq. 1 give flat,
  zero-volume tetrahedra, which :mod:`fabpore.hull` handles), but it holds the GIL and costs
  ≈ 28 s of CPU for 400k points on this project's machine.
* **HXT** (gmsh's ``algorithm.tetrahedralize`` with ``Mesh.Algorithm3D = 10``; Marot,
  Pellerin & Remacle 2019): a Bowyer–Watson insertion along a Hilbert curve, 1.6 s for the
  same 400k points, 0.24 s for 50k (``benchmarks/RESULTS.md``), with the identical set of
  tetrahedra (checked in ``tests/test_delaunay.py`` and by the benchmark).

``backend="auto"`` (the default, or the environment variable ``FABPORE_DELAUNAY``) takes HXT
when gmsh is installed, Qhull otherwise. Small clouds too: HXT is as fast there (crossover
≈ 3000 points) and importing gmsh (≈ 0.04 s) costs far less than ``scipy.spatial`` (≈ 0.24 s,
a quarter of ``fabpore gcode``'s time on the paper's designs). On those designs both give the
same metrics to the last digits but one (Eq. 1's cospherical layers are triangulated
differently, with the same hull). HXT's output is checked (index range, no Steiner point,
every point a vertex); a failed check falls back to Qhull, so the result is always a Delaunay
tetrahedralisation. ``FABPORE_DELAUNAY=qhull`` pins Qhull.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator

import numpy as np

from fabpore.errors import GeometryError, InputError

__all__ = [
    "BACKENDS",
    "check_volume",
    "have_hxt",
    "hxt_tets",
    "need_points",
    "qhull_tets",
    "resolve_backend",
    "use_hxt",
]

#: Accepted values of ``backend`` and of ``FABPORE_DELAUNAY``.
BACKENDS = ("auto", "qhull", "hxt")

NO_VOLUME = (
    "the cloud spans no volume (a single layer, or all points coplanar or collinear): "
    "there is no solid to build"
)

_log = logging.getLogger(__name__)

# gmsh keeps one global model per process and is not thread-safe.
_GMSH_LOCK = threading.Lock()

#: Callables :func:`hxt_tets` calls (once each, then forgets) just before it tetrahedralises:
#: gmsh's C call releases the GIL, so a thread they start can run Python meanwhile
#: (:func:`fabpore.pipeline.gcode_jobs` imports the G-code writer's and the planners' modules
#: then). See :func:`on_hxt`.
_ON_HXT: list[Callable[[], None]] = []
_ON_HXT_LOCK = threading.Lock()


def on_hxt(start: Callable[[], None], *, remove: bool = False) -> None:
    """Have *start* called once when HXT next begins (with *remove*: no longer)."""
    with _ON_HXT_LOCK:
        if remove:
            if start in _ON_HXT:
                _ON_HXT.remove(start)
        else:
            _ON_HXT.append(start)


def _hxt_starting() -> None:
    with _ON_HXT_LOCK:
        todo = list(_ON_HXT)
        _ON_HXT.clear()
    for start in todo:
        with contextlib.suppress(RuntimeError):  # no thread to be had: the work waits
            start()


_GMSH_PID: int | None = None


def need_points(points: np.ndarray) -> None:
    """Refuse clouds of fewer than 4 points (GeometryError): no solid has fewer vertices."""
    if len(points) < 4:
        raise GeometryError("hull", f"a solid needs at least 4 points, the cloud has {len(points)}")


def check_volume(points: np.ndarray) -> None:
    """Refuse clouds of fewer than 4 points, or all on one plane or line (GeometryError).

    Parameters
    ----------
    points : (N, 3) float64
    """
    need_points(points)
    c = points - points.mean(axis=0)
    sv = np.linalg.svd(c[:: max(1, len(c) // 20000)], compute_uv=False)
    if sv[-1] <= 1e-12 * sv[0]:
        raise GeometryError("hull", NO_VOLUME)


def qhull_tets(points: np.ndarray) -> np.ndarray:
    """Delaunay tetrahedra of *points* by Qhull.

    Parameters
    ----------
    points : (N, 3) float64

    Returns
    -------
    (M, 4) int64
        Vertex indices (orientation arbitrary; flat tetrahedra included).

    Raises
    ------
    GeometryError
        Fewer than 4 points, or a cloud spanning no volume.
    """
    from scipy.spatial import Delaunay, QhullError

    need_points(points)
    try:
        centred = points - points.mean(axis=0)
        return np.asarray(Delaunay(centred).simplices, dtype=np.int64)
    except QhullError as e:
        raise GeometryError("hull", NO_VOLUME) from e


def have_hxt() -> bool:
    """Whether gmsh (and so HXT) can be imported."""
    try:
        import gmsh  # noqa: F401
    except (ImportError, OSError):  # OSError: libgmsh present but not loadable
        return False
    return True


def _gmsh_ready() -> object:
    """The gmsh module, initialised once per process: quiet, one thread, HXT, SIGINT untouched."""
    global _GMSH_PID
    import gmsh

    if os.getpid() != _GMSH_PID or not gmsh.isInitialized():
        # interruptible=False: gmsh would otherwise reset SIGINT to its default action, and
        # Ctrl-C must reach fabpore (a print's cancel, a sweep's shutdown).
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 0)
        # One thread: measured faster than two on 400k points (1.6 s vs 1.8 s).
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)  # HXT
        _GMSH_PID = os.getpid()
    _one_openmp_thread()
    return gmsh


def _one_openmp_thread() -> None:
    """Keep HXT's OpenMP regions on the calling thread.

    gmsh's ``General.NumThreads = 1`` still lets GNU OpenMP start a worker thread, and a
    process forked after that (fabpore's planning and slab pools fork) hangs in its first
    OpenMP region. ``omp_set_num_threads(1)`` on the calling thread prevents the pool; it
    changes nothing for other threads. A gmsh built on another OpenMP runtime is left as it is.
    """
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libgomp.so.1").omp_set_num_threads(1)


@contextlib.contextmanager
def _captured_stderr() -> Iterator[None]:
    """Send file descriptor 2 to a temporary file meanwhile; its text goes to the debug log.

    HXT writes warnings (``/!\\ Warning : skipping supposedly duplicate point``) straight to
    the C stderr, past gmsh's own logger: they must not reach a user's terminal, and what they
    warn about is caught by the checks of :func:`hxt_tets` anyway.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace").strip()
            if text:
                _log.debug("HXT said: %s", text)


def hxt_tets(points: np.ndarray) -> np.ndarray | None:
    """Delaunay tetrahedra of *points* by HXT, or None when HXT is missing or its output fails.

    Parameters
    ----------
    points : (N, 3) float64
        Clouds with duplicate points get None: HXT drops all but one of equal points (with a
        warning), which the check that every point is a vertex catches. Sorting the points
        to find them first cost 13 ms at 50k, before HXT, where nothing runs beside it.

    Returns
    -------
    (M, 4) int64 or None
        Vertex indices, 0-based.

    Raises
    ------
    GeometryError
        Fewer than 4 points, or a cloud spanning no volume (HXT would never return).
    """
    check_volume(points)
    if not have_hxt():
        return None
    n = len(points)
    centred = np.ascontiguousarray(points - points.mean(axis=0), dtype=np.float64)
    with _GMSH_LOCK:
        gmsh = _gmsh_ready()
        try:
            with _captured_stderr():
                _hxt_starting()
                tets, steiner = gmsh.algorithm.tetrahedralize(centred.ravel())  # type: ignore[attr-defined]
        except Exception as e:  # gmsh raises a bare Exception with its last error message
            _log.debug("HXT failed, Qhull instead: %s", e)
            return None
    tets = np.asarray(tets)
    if len(steiner) or len(tets) == 0 or len(tets) % 4 or tets.dtype.itemsize != 8:
        return None
    # 1-based size_t indices in gmsh's memory (a writeable view, freed with it): made 0-based
    # int64 in place (n < 2**63), not copied (10 MB at 50k)
    tets = tets.view(np.int64).reshape(-1, 4)
    tets = np.subtract(tets, 1, out=tets) if tets.flags.writeable else tets - 1
    if tets.min() < 0 or tets.max() >= n:
        return None
    if np.bincount(tets.ravel(), minlength=n).min() == 0:  # a point left out: not trusted
        return None
    return tets


def resolve_backend(backend: str | None = None) -> str:
    """The backend asked for: *backend*, else ``$FABPORE_DELAUNAY``, else ``"auto"``."""
    value = backend if backend is not None else os.environ.get("FABPORE_DELAUNAY", "auto")
    value = value.strip().lower()
    if value not in BACKENDS:
        where = "delaunay backend" if backend is not None else "FABPORE_DELAUNAY"
        raise InputError(where, f"must be one of {', '.join(BACKENDS)}, got {value!r}")
    return value


def use_hxt(n: int, backend: str | None = None) -> bool:
    """Whether a cloud of *n* points goes to HXT first (see the module docstring).

    Parameters
    ----------
    n : int
        Number of points.
    backend : {"auto", "qhull", "hxt"}, optional
        ``None``: ``$FABPORE_DELAUNAY`` or ``"auto"``.
    """
    if resolve_backend(backend) == "qhull" or n < 4:
        return False
    return have_hxt()
