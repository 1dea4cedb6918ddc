"""The planning pool's one stream of tasks across the parts of a cascade."""

from __future__ import annotations

from pathlib import Path

import pytest

from fabpore.pipeline import PLAN_AHEAD, PlanningPool, SliceOptions, gcode_jobs


@pytest.fixture(scope="module")
def fig6_jobs() -> list:
    import fabpore

    jobs = gcode_jobs(fabpore.load_design("fig6"), SliceOptions(layer_height=0.4))
    assert len(jobs) == 3
    return jobs


def test_the_next_part_is_planned_while_a_part_ends(fig6_jobs: list, tmp_path: Path) -> None:
    with PlanningPool(fig6_jobs, 2) as pool:
        first = len(pool._tasks[0])
        assert first >= 2
        results = pool.results(0)
        for _ in range(first):
            kind, _plans = next(results)
            assert kind == "ok"
        # job 0 read to its end: the window already holds job 1's first tasks
        ahead = PLAN_AHEAD * pool.workers
        assert pool._next == first + ahead
        assert not pool._futures[0]
        assert len(pool._futures[1]) == min(len(pool._tasks[1]), ahead)
        assert sum(map(len, pool._futures)) == ahead
        with pytest.raises(StopIteration):
            next(results)


def test_a_job_read_twice_is_planned_twice_the_same(fig6_jobs: list, tmp_path: Path) -> None:
    job = fig6_jobs[1]
    with PlanningPool(fig6_jobs, 2) as pool:
        a = job.write(tmp_path / "a.gcode", pool=pool)
        b = job.write(tmp_path / "b.gcode", pool=pool)
    assert (tmp_path / "a.gcode").read_bytes() == (tmp_path / "b.gcode").read_bytes()
    assert a.layers == b.layers == job.layers


def test_never_more_processes_than_tasks(fig6_jobs: list, tmp_path: Path) -> None:
    # a fork pool starts every worker at its first task, each with the solids in memory
    job = fig6_jobs[0]
    with PlanningPool([job], 64) as pool:
        tasks = len(pool._tasks[0])
        assert 1 < tasks < 64
        job.write(tmp_path / "a.gcode", pool=pool)
        assert len(pool._pool._processes) == tasks
