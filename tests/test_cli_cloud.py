"""The CLI frame and ``fabpore cloud`` as a user runs them."""

from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import run_cli

import fabpore
from fabpore.cloudio import read_cloud


def test_version_and_help():
    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"fabpore {fabpore.__version__}"
    proc = run_cli("--help")
    assert proc.returncode == 0 and "cloud" in proc.stdout and "list" in proc.stdout


def test_list_names_every_builtin_design():
    proc = run_cli("list")
    assert proc.returncode == 0
    for name in ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"):
        assert f"  {name} " in proc.stdout


@pytest.mark.parametrize("suffix", [".csv", ".xyz", ".ply", ".npy"])
def test_cloud_export_round_trips(tmp_path, suffix):
    out = tmp_path / f"c{suffix}"
    proc = run_cli("cloud", "fig3a", "-o", str(out), "--realization", "5")
    assert proc.returncode == 0, proc.stderr
    expected = fabpore.load_design("fig3a").cloud(realization=5).points
    got = read_cloud(out)
    np.testing.assert_allclose(
        got, expected, rtol=1e-8, atol=1e-6 if suffix in (".csv", ".xyz") else 0
    )
    if suffix == ".csv":
        assert out.read_text().splitlines()[0] == "x,y,z"


def test_cascade_writes_one_file_per_part(tmp_path):
    proc = run_cli("cloud", "fig6", "-o", str(tmp_path / "ring.npy"), "-q")
    assert proc.returncode == 0 and proc.stderr == ""
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ring-1.npy", "ring-2.npy", "ring-3.npy"]


def test_seed_and_realization_override(tmp_path):
    a, b, c = (tmp_path / n for n in ("a.npy", "b.npy", "c.npy"))
    run_cli("cloud", "fig3b", "-o", str(a), "--seed", "9", "--realization", "2")
    run_cli("cloud", "fig3b", "-o", str(b), "--seed", "9", "--realization", "2")
    run_cli("cloud", "fig3b", "-o", str(c), "--seed", "9", "--realization", "3")
    assert a.read_bytes() == b.read_bytes() != c.read_bytes()
    assert np.array_equal(
        np.load(a), fabpore.load_design("fig3b").cloud(seed=9, realization=2).points
    )


def test_output_files_follow_the_umask(tmp_path):
    out = tmp_path / "c.csv"
    assert run_cli("cloud", "fig3a", "-o", str(out), "-q").returncode == 0
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask
