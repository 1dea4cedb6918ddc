"""``fabpore sweep`` as a user runs it."""

from __future__ import annotations

import pytest
from conftest import assert_clean_error, run_cli


@pytest.mark.parametrize(
    "args, what",
    [
        (["--vary", "cloud.0.radius.b=18:40:2"], "cloud.0.radius.b: must be greater than a"),
        (["--vary", "cloud.0.radius.zz=1:2"], "cloud.0.radius.zz: unknown key"),
        (["--realizations", "5:5"], "empty range"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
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


def test_sweep_writes_rows_summary_plot_and_resumes(tmp_path):
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    args = ["sweep", "fig3a", "-r", "0:3", "--vary", "hull.alpha.scale=1:1.2:0.2", "-o", str(out)]
    proc = run_cli(*args, "--workers", "0", "--plot", str(png))
    assert proc.returncode == 0, proc.stderr
    assert "6 rows (6 computed, 0 resumed)" in proc.stderr
    assert "Traceback" not in proc.stderr and "\r" not in proc.stderr  # no bar off a TTY
    assert "95% CI of mean" in proc.stdout and "through_pores" in proc.stdout
    lines = out.read_text().splitlines()
    assert len(lines) == 2 + 6 and lines[1].startswith("design,hull.alpha.scale,realization,part")
    assert [line.split(",")[1] for line in lines[2:]] == ["1.0"] * 3 + ["1.2"] * 3
    header = lines[1].split(",")
    share = [float(line.split(",")[header.index("overhang_share")]) for line in lines[2:]]
    assert all(0.0 < v < 0.5 for v in share)  # fig3a's alpha complex leans over somewhere
    summary = (tmp_path / "r.summary.csv").read_text().splitlines()
    assert summary[0] == "design,hull.alpha.scale,part,metric,n,mean,std,ci_low,ci_high,p2.5,p97.5"
    assert png.read_bytes()[:4] == b"\x89PNG"
    again = run_cli(*args, "--workers", "0", "-q")
    assert again.returncode == 0 and again.stderr == "" and again.stdout == ""
    assert out.read_text().splitlines() == lines  # nothing recomputed, same file


def test_a_sweep_of_the_older_format_is_not_resumed(tmp_path):
    out = tmp_path / "r.csv"
    run = ["sweep", "fig3a", "-r", "0:1", "-o", str(out), "--workers", "0", "-q"]
    assert run_cli(*run).returncode == 0
    text = out.read_text()
    old = text.replace("# fabpore sweep format=2 ", "# fabpore sweep format=1 ", 1)
    assert old != text
    out.write_text(old)
    assert "another design, grid or row set" in assert_clean_error(run_cli(*run), 2)
    assert out.read_text() == old


def test_progress_bar_shows_rows_rate_and_eta(capsys):
    from fabpore.commands.sweep import _Bar

    bar = _Bar(enabled=True)
    bar(3, 10)  # resumed: 3 rows were in the file
    bar(7, 10)
    bar.close()
    err = capsys.readouterr().err
    assert "7/10" in err and "row/s" in err and "<" in err  # rows, rate, ETA
    quiet = _Bar(enabled=False)
    quiet(1, 10)
    assert quiet.bar is None and capsys.readouterr().err == ""
