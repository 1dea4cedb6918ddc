"""Shared test helpers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def run_cli(
    *args: str, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """Run ``python -m fabpore ARGS`` in a subprocess, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "fabpore", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


def python_output(code: str, *, timeout: float = 120) -> str:
    """Run ``python -c CODE`` in a fresh interpreter (what it imports is its own); its stdout,
    after checking that it succeeded."""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def assert_clean_error(proc: subprocess.CompletedProcess, code: int = 2) -> str:
    """Exit *code*, exactly one stderr line starting ``fabpore: error:``, no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("fabpore: error: "), lines[0]
    assert "Traceback" not in proc.stderr
    return lines[0]


@pytest.fixture
def write_design(tmp_path: Path):
    """Write a design TOML text to a file and return its path."""

    def _write(text: str, name: str = "d.toml") -> Path:
        p = tmp_path / name
        p.write_text(text, encoding="utf-8")
        return p

    return _write
