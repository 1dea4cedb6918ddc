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
            assert kind == "packed"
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
        # the pool is retired once no task is left (its workers exit while the last layers
        # are written): it was made for as many processes as tasks
        assert pool._pool is None and len(pool._retired) == 1
        assert pool._retired[0][0]._max_workers == tasks


def test_plans_travel_packed_and_come_back_the_same(fig6_jobs: list) -> None:
    import pickle

    import numpy as np

    from fabpore.paths import LayerPlan, pack_plans, unpack_plans

    plans = list(fig6_jobs[0].plans(workers=1))
    empty = LayerPlan(len(plans), 99.0, 0.2, None, (), 0.0, 0.0)
    for batch in (plans, [*plans, empty], [empty], []):
        back = unpack_plans(pickle.loads(pickle.dumps(pack_plans(batch))))
        assert len(back) == len(batch)
        for a, b in zip(batch, back, strict=True):
            assert (a.index, a.z, a.height, a.section_area, a.dropped_area) == (
                b.index, b.z, b.height, b.section_area, b.dropped_area
            )  # fmt: skip
            assert (a.region is None) == (b.region is None)
            assert a.region is None or a.region.equals_exact(b.region, 0.0)
            assert [len(i) for i in a.islands] == [len(i) for i in b.islands]
            for x, y in zip(
                [q for i in a.islands for q in i], [q for i in b.islands for q in i], strict=True
            ):
                assert (x.kind, x.closed) == (y.kind, y.closed)
                assert np.array_equal(x.xy, y.xy) and np.array_equal(x.width, y.width)
    assert sum(len(i) for p in plans for i in p.islands) > 10


def test_packed_plans_write_the_same_lines_without_making_their_beads(fig6_jobs: list) -> None:
    import dataclasses

    import numpy as np

    from fabpore.gcode import GcodeStats, body_blocks
    from fabpore.paths import flat_beads, pack_plans, unpack_plans

    job = fig6_jobs[0]
    plans = list(job.plans(workers=1))
    back = unpack_plans(pack_plans(plans))
    for a, b in zip(plans, back, strict=True):
        fa, fb = flat_beads(a), flat_beads(b)
        for f in ("xy", "width", "n_xy", "n_width", "kind", "closed"):
            assert np.array_equal(getattr(fa, f), getattr(fb, f)), f
    sa, sb = GcodeStats(), GcodeStats()
    lines_a = [x for block in body_blocks(iter(plans), job.gcode_settings, sa) for x in block]
    lines_b = [x for block in body_blocks(iter(back), job.gcode_settings, sb) for x in block]
    assert lines_a == lines_b and sa == sb
    assert all("_islands" not in p.__dict__ for p in back)  # the writer made no Bead
    # a packed plan is still a LayerPlan: replace() and its islands work as for any other
    moved = dataclasses.replace(back[1], index=7)
    assert moved.index == 7 and moved.islands == back[1].islands
    other = dataclasses.replace(back[1], islands=())
    assert other.islands == () and len(flat_beads(other)) == 0


def _worker_gc_state() -> tuple[int, int]:
    import gc

    return gc.get_freeze_count(), gc.get_threshold()[0]


def test_workers_fork_with_the_parents_objects_frozen_and_the_parent_unfreezes(
    fig6_jobs: list,
) -> None:
    import gc

    from fabpore import pipeline

    assert gc.get_freeze_count() == 0
    with PlanningPool(fig6_jobs, 2) as pool:
        next(pool.results(0))
        assert gc.get_freeze_count() == 0  # the parent's objects are collectable again
        frozen, threshold = pool._pool.submit(_worker_gc_state).result()
    assert frozen > 0  # the workers' collections never walk what they inherited
    assert threshold == pipeline.WORKER_GC_THRESHOLD


def test_close_waits_for_the_retired_pools_threads(fig6_jobs: list) -> None:
    """Once closed, no pool thread is left: :func:`fabpore.cli.exit_now` can skip Python's
    teardown (a manager thread still alive sent the exit through concurrent.futures' hook,
    which could write to the pipe the thread was closing: "Bad file descriptor")."""
    import threading

    before = set(threading.enumerate())
    for _ in range(3):
        with PlanningPool(fig6_jobs[1:2], 2) as pool:
            for kind, _plans in pool.results(0):
                assert kind == "packed"
            assert pool._pool is None  # retired after its last task
        left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        assert left == []
