"""``fabpore sweep --print``: every realization sliced by fabpore and its G-code measured
against its solid, as ``info --gcode`` measures a file."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from fabpore.design import load_design
from fabpore.sweep import (
    PRINT_FIGURES,
    PRINT_VOXEL_FIGURES,
    MetricsRow,
    PrintRow,
    flatten,
    fmt,
    make_plan,
    run_sweep,
)
from tests.conftest import run_cli


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def _info(design: str, *gcode: Path, detailed: bool = False) -> dict:
    args = ["info", design, "--json", *(["--detailed"] if detailed else [])]
    for g in gcode:
        args += ["--gcode", str(g)]
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_the_print_columns_are_info_gcode_of_fabpores_own_file(tmp_path: Path) -> None:
    fig5 = load_design("fig5")
    plan = make_plan([fig5], [], range(2), detailed=True, row_name="print-detailed")
    out = tmp_path / "p.csv"
    outcome = run_sweep(plan, out, row=PrintRow(detailed=True))
    assert outcome.computed == 2
    rows = _rows(out)
    assert [r["realization"] for r in rows] == ["0", "1"] and not any(r["error"] for r in rows)
    # realization 0 is the design's own: the columns are info --gcode --detailed's of the
    # file fabpore gcode writes, and the solid's columns MetricsRow's
    g = tmp_path / "fig5.gcode"
    assert run_cli("gcode", "fig5", "-o", str(g), "-q").returncode == 0
    doc = _info("fig5", g, detailed=True)
    entry = doc["gcode"][0]
    for k in PRINT_FIGURES:
        assert float(rows[0][f"print_{k}"]) == pytest.approx(entry[k], rel=1e-9, abs=1e-12), k
    for k in PRINT_VOXEL_FIGURES:
        assert float(rows[0][f"print_{k}"]) == pytest.approx(entry["voxels"][k]), k
    assert float(rows[0]["print_voxel_porosity"]) == pytest.approx(
        entry["voxels"]["print"]["voxel_porosity"]
    )
    metrics = flatten(MetricsRow(detailed=True)(plan.points[0].mapping, {}, 0)[0])
    assert {k: rows[0][k] for k in metrics} == {k: fmt(v) for k, v in metrics.items()}
    # the estimate and the thin features dropped (fig5: about 1 % of its sliced area)
    assert 100 < float(rows[0]["print_time_s"]) < 400
    assert 0 < float(rows[0]["print_dropped_share"]) < 0.05
    # another realization, another print
    assert rows[1]["print_iou_mean"] != rows[0]["print_iou_mean"]


def test_a_cascade_has_a_print_a_part_and_the_cli_runs_it_on_dask(tmp_path: Path) -> None:
    out = tmp_path / "c.csv"
    proc = run_cli(
        "sweep", "fig6", "--realizations", "0:1", "--print", "--workers", "1", "-q",
        "-o", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out)
    assert [r["part"] for r in rows] == ["1", "2", "3"] and not any(r["error"] for r in rows)
    g = tmp_path / "fig6.gcode"
    assert run_cli("gcode", "fig6", "-o", str(g), "-q").returncode == 0
    files = [tmp_path / f"fig6-{k}.gcode" for k in (1, 2, 3)]
    entries = _info("fig6", *files)["gcode"]
    for row, entry in zip(rows, entries, strict=True):
        assert float(row["print_iou_mean"]) == pytest.approx(entry["iou_mean"])
        assert float(row["print_outline_share"]) == pytest.approx(entry["outline_share"])
        assert float(row["print_wall_kept"]) == pytest.approx(entry["wall_kept"])
        assert "print_pore_kept" not in row  # the voxel figures: only with --detailed
    # a metrics sweep's CSV is not a print sweep's: refused, not mixed
    proc = run_cli("sweep", "fig6", "--realizations", "0:1", "--workers", "1", "-q", "-o", str(out))
    assert proc.returncode == 2 and "fabpore: error:" in proc.stderr
