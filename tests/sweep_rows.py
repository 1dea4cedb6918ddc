"""Row functions for the sweep tests: cheap, deterministic, importable by Dask workers."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np

from fabpore.errors import GeometryError


def fake_metrics(mapping: dict, params: dict, realization: int) -> dict:
    """Metrics that depend only on (design, parameters, seed, realization), like the real ones."""
    seed = int(mapping.get("seed", 0))
    rng = np.random.default_rng([seed, realization, len(mapping["name"])])
    r = mapping["cloud"][0]["radius"]
    scale = float(r.get("b", r.get("mu", 30.0))) if isinstance(r, dict) else float(r)
    return {
        "volume": float(rng.random() * scale * 1000),
        "betti": [1, int(rng.integers(0, 5)), int(rng.integers(0, 3))],
        "porosity": float(rng.random()),
        "watertight": True,
    }


class CountingRow:
    """Appends one line per call to a log file (calls are counted across processes)."""

    def __init__(self, log: Path, fail_at: int | None = None) -> None:
        self.log = log
        self.fail_at = fail_at

    def __call__(self, mapping: dict, params: dict, realization: int) -> dict:
        with open(self.log, "a") as f:
            f.write(f"{mapping['name']} {params} {realization}\n")
        if realization == self.fail_at:
            raise GeometryError("cloud", "degenerate for this realization")
        return fake_metrics(mapping, params, realization)


class KillOnce:
    """Kills its own worker process (SIGKILL) the first time it meets *realization*."""

    def __init__(self, marker: Path, realization: int) -> None:
        self.marker = marker
        self.realization = realization

    def __call__(self, mapping: dict, params: dict, realization: int) -> dict:
        if realization == self.realization:
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.close(fd)
                os.kill(os.getpid(), signal.SIGKILL)
        return fake_metrics(mapping, params, realization)
