"""``fabpore sweep`` as a user runs it."""

from __future__ import annotations

import pytest
from conftest import assert_clean_error, run_cli


@pytest.mark.parametrize(
    "args, what",
    [
        (["--vary", "cloud.0.radius.b=18:40:2"], "cloud.0.radius.b: must be greater than a"),
        (["--vary", "cloud.0.radius.b=40:22:2"], "empty range"),
        (["--vary", "cloud.0.radius.zz=1:2"], "cloud.0.radius.zz: unknown key"),
        (["--vary", "cloud.3.n=30:40:10"], "not an index 0..0"),
        (["--vary", "hull.alpha.scale=0:1:0.5"], "hull.alpha.scale: must be > 0"),
        (["--vary", "cloud.0.n=1:4"], "cloud.0.n: must be ≥ 3"),
        (["--realizations", "5:5"], "empty range"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
        (["--plot", "x.pdf"], "must be a .png"),
    ],
)
def test_bad_grids_exit_2_before_any_work(tmp_path, args, what):
    out = tmp_path / "r.csv"
    base = ["sweep", "fig3a", "--realizations", "0:3", "-o", str(out)]
    proc = run_cli(*base, *args)
    assert what in assert_clean_error(proc, 2)
    assert not out.exists()


def test_refuses_a_foreign_csv(tmp_path):
    out = tmp_path / "r.csv"
    out.write_text("a,b\n1,2\n")
    proc = run_cli("sweep", "fig3a", "-r", "0:3", "-o", str(out), "--workers", "0")
    assert "not a fabpore sweep CSV" in assert_clean_error(proc, 2)
    assert out.read_text() == "a,b\n1,2\n"
