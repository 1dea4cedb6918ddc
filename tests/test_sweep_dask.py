"""``fabpore.sweep`` on a 2-worker LocalCluster: same rows as serial; dead workers."""

from __future__ import annotations

import pytest
from sweep_rows import CountingRow, KillOnce, fake_metrics

from fabpore.design import load_design
from fabpore.sweep import executor, local_cluster, make_plan, parse_vary, run_sweep


@pytest.fixture(scope="module")
def client():
    cluster, client = local_cluster(2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def plan():
    d = load_design("fig3a")
    return make_plan([d], [parse_vary("cloud.0.radius.b=30:40:5")], range(8), row_name="fake")


def test_cluster_sweep_equals_serial_sweep(tmp_path, client, plan):
    serial, dask1, dask2 = tmp_path / "s.csv", tmp_path / "d1.csv", tmp_path / "d2.csv"
    run_sweep(plan, serial, row=fake_metrics)
    run_sweep(plan, dask1, row=fake_metrics, client=client, batch_size=1)
    outcome = run_sweep(plan, dask2, row=fake_metrics, client=client)
    assert outcome.computed == 24
    assert dask1.read_text() == serial.read_text() == dask2.read_text()
    assert (tmp_path / "d2.summary.csv").read_text() == (tmp_path / "s.summary.csv").read_text()


def test_killed_worker_still_gives_every_row_once(tmp_path, client, plan):
    out, marker = tmp_path / "k.csv", tmp_path / "killed"
    outcome = run_sweep(plan, out, row=KillOnce(marker, realization=5), client=client, batch_size=2)
    assert marker.exists()  # a worker did die mid-task
    assert outcome.computed == 24
    reference = tmp_path / "s.csv"
    run_sweep(plan, reference, row=fake_metrics)
    assert out.read_text() == reference.read_text()  # every row, exactly once, in order


def test_resume_on_the_cluster_computes_only_missing_rows(tmp_path, client, plan):
    out, log = tmp_path / "r.csv", tmp_path / "calls.log"
    half = make_plan(
        [load_design("fig3a")], [parse_vary("cloud.0.radius.b=30:40:5")], range(4), row_name="fake"
    )
    run_sweep(half, out, row=CountingRow(log), client=client)
    outcome = run_sweep(plan, out, row=CountingRow(log), client=client)
    assert (outcome.computed, outcome.reused) == (12, 12)
    calls = log.read_text().splitlines()
    assert len(calls) == 24 == len(set(calls))


def test_executor_adapter_maps_in_order(client):
    ex = executor(client)
    assert list(ex.map(pow, [2, 3, 4], [2, 2, 2])) == [4, 9, 16]


def test_interrupted_cluster_sweep_leaves_a_valid_file_and_resumes(tmp_path, client, plan):
    out, log = tmp_path / "i.csv", tmp_path / "calls.log"

    def ctrl_c(done, total):
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(plan, out, row=CountingRow(log), client=client, batch_size=2, progress=ctrl_c)
    lines = out.read_text().splitlines()
    assert lines[0].startswith("# fabpore sweep") and len(lines) >= 4  # comment, header, rows
    written = len(lines) - 2
    outcome = run_sweep(plan, out, row=fake_metrics, client=client)
    assert outcome.reused == written and outcome.computed == 24 - written
    reference = tmp_path / "s.csv"
    run_sweep(plan, reference, row=fake_metrics)
    assert out.read_text() == reference.read_text()


# -- with the real metrics (fabpore.model.design_info) ------------------------------------


def test_real_metrics_on_the_cluster_equal_serial(tmp_path, client):
    d = load_design("fig3a")
    grid = make_plan([d], [parse_vary("cloud.0.n=30:50:20")], range(3))
    serial, dask = tmp_path / "s.csv", tmp_path / "d.csv"
    run_sweep(grid, serial)
    run_sweep(grid, dask, client=client, batch_size=1)
    assert dask.read_text() == serial.read_text()
    header = serial.read_text().splitlines()[1].split(",")
    assert header[:4] == ["design", "cloud.0.n", "realization", "part"]
    assert {"volume", "betti1", "through_pores", "closed_cells", "porosity", "alpha"} <= set(header)


def test_uniform_gives_more_pores_than_normal(tmp_path, client):
    """Paper Fig. 4, over 40 realizations each (benchmarks/bench_sweep.py compare: 200).

    Measured (t 0..39): through-pores U 3.10 [2.30, 3.90] vs N 0.23 [0.03, 0.42];
    closed cells U 3.30 [2.65, 3.95] vs N 0.40 [0.16, 0.64] (95 % t-intervals of the mean).
    The intervals are far apart, so the direction is robust to the realizations chosen.
    """
    plan2 = make_plan([load_design("fig3a"), load_design("fig3b")], [], range(40))
    outcome = run_sweep(plan2, tmp_path / "uvn.csv", client=client)
    stats = {(r["design"], r["metric"]): r for r in outcome.summary.rows}
    for metric in ("through_pores", "closed_cells"):
        u, n = stats["fig3a", metric], stats["fig3b", metric]
        assert u["n"] == n["n"] == 40
        assert u["ci_low"] > n["ci_high"], (metric, u, n)  # disjoint intervals
        assert u["mean"] > 3 * n["mean"]


def test_cli_on_an_existing_scheduler(tmp_path, client):
    from conftest import run_cli

    out = tmp_path / "r.csv"
    address = client.scheduler.address
    proc = run_cli("sweep", "fig3b", "-r", "0:4", "-o", str(out), "--scheduler", address)
    assert proc.returncode == 0, proc.stderr
    assert "4 rows (4 computed, 0 resumed)" in proc.stderr
    assert client.nthreads()  # the command closed its client, not the cluster
