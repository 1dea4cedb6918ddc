"""``fabpore.sweep`` without a cluster: grids, plans, the CSV, resume, summary."""

from __future__ import annotations

import csv
import math

import pytest
from sweep_rows import CountingRow, fake_metrics

from fabpore.design import load_design
from fabpore.errors import DesignError, InputError
from fabpore.sweep import (
    SWEEP_FORMAT,
    Axis,
    RowStore,
    auto_batch_size,
    batches_for,
    describe,
    make_plan,
    parse_realizations,
    parse_vary,
    plot_summary,
    run_sweep,
    set_key,
    summary_path,
)


@pytest.fixture(scope="module")
def fig3a():
    return load_design("fig3a")


@pytest.fixture(scope="module")
def fig3b():
    return load_design("fig3b")


def _rows(path):
    with open(path, encoding="utf-8") as f:
        lines = [line for line in f if not line.startswith("#")]
    return list(csv.DictReader(lines))


# -- grids ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, key, values",
    [
        ("cloud.0.radius.b=22:40:2", "cloud.0.radius.b", tuple(range(22, 41, 2))),
        ("hull.alpha.scale=1:1.2:0.05", "hull.alpha.scale", (1.0, 1.05, 1.1, 1.15, 1.2)),
        ("cloud.0.n=30:80:10", "cloud.0.n", (30, 40, 50, 60, 70, 80)),
        ("cloud.0.n=30:33", "cloud.0.n", (30, 31, 32, 33)),
        ("cloud.0.radius.b=30:31:0.4", "cloud.0.radius.b", (30.0, 30.4, 30.8)),
        ("seed=1,2,7", "seed", (1, 2, 7)),
        ("hull.kind=convex,concave", "hull.kind", ("convex", "concave")),
        ("cloud.0.radius.b=40:40:1", "cloud.0.radius.b", (40,)),
    ],
)
def test_parse_vary(text, key, values):
    axis = parse_vary(text)
    assert axis.key == key and axis.values == values
    assert all(type(a) is type(b) for a, b in zip(axis.values, values, strict=True))


@pytest.mark.parametrize(
    "text, what",
    [
        ("cloud.0.radius.b", "expected KEY="),
        ("cloud.0.radius.b=40:22:2", "empty range"),
        ("cloud.0.radius.b=22:40:0", "step must be > 0"),
        ("cloud.0.radius.b=22:40:-2", "step must be > 0"),
        ("cloud.0.radius.b=a:40:2", "not a number"),
        ("cloud.0.radius.b=1:2:3:4", "START:STOP:STEP"),
        ("=1:2", "expected KEY="),
        ("cloud..b=1:2", "not a dotted design key"),
        ("seed=1,1", "repeat"),
    ],
)
def test_parse_vary_refuses(text, what):
    with pytest.raises(InputError, match=what):
        parse_vary(text)


def test_parse_realizations():
    assert parse_realizations("0:1000") == range(1000)
    assert parse_realizations("5:8") == range(5, 8)
    assert parse_realizations("12") == range(12)
    for bad in ("3:3", "4:2", "-1:3", "a:b", "1:2:3", ""):
        with pytest.raises(InputError):
            parse_realizations(bad)


def test_set_key(fig3a):
    raw = fig3a.raw
    set_key(raw, "cloud.0.radius.b", 33)
    assert raw["cloud"][0]["radius"] == {"process": "uniform", "a": 20.0, "b": 33}
    set_key(raw, "hull.alpha.scale", 1.1)  # "auto" becomes {scale = …}
    assert raw["hull"]["alpha"] == {"scale": 1.1}
    raw2 = {"cloud": {"n": 5, "radius": 3.0, "heights": [1.0]}}  # no [hull], cloud as a table
    set_key(raw2, "hull.alpha.scale", 1.2)
    set_key(raw2, "cloud.0.n", 7)
    assert raw2["hull"] == {"alpha": {"scale": 1.2}} and raw2["cloud"] == [
        {"n": 7, "radius": 3.0, "heights": [1.0]}
    ]


@pytest.mark.parametrize(
    "key, what",
    [
        ("cloud.1.radius.b", "not an index 0..0"),
        ("cloud.x.n", "not an index"),
        ("cloud.0.radius.b.c", "not a table"),
        ("print.layer_height.x", "no 'print'"),
        ("nope.x", "no 'nope'"),
        ("realization", "--realizations"),
    ],
)
def test_set_key_refuses_unknown_paths(fig3a, key, what):
    with pytest.raises(InputError, match=what):
        set_key(fig3a.raw, key, 1.0)


def test_plan_checks_every_grid_point(fig3a, fig3b):
    plan = make_plan([fig3a], [parse_vary("cloud.0.radius.b=30:40:5")], range(3))
    assert [p.params for p in plan.points] == [(30,), (35,), (40,)]
    assert plan.n_tasks == 9 and plan.key_columns[1] == "cloud.0.radius.b"
    # a value the design refuses: b ≤ a
    with pytest.raises(DesignError, match=r"cloud\.0\.radius\.b.*at cloud\.0\.radius\.b=18"):
        make_plan([fig3a], [parse_vary("cloud.0.radius.b=18:40:2")], range(3))
    # an unknown leaf key: the design's validation refuses it
    with pytest.raises(DesignError, match=r"cloud\.0\.radius\.mu: unknown key"):
        make_plan([fig3a], [parse_vary("cloud.0.radius.mu=1:2")], range(3))
    # a key one of the compared designs lacks
    with pytest.raises(DesignError, match="fig3b"):
        make_plan([fig3a, fig3b], [parse_vary("cloud.0.radius.b=30:40:5")], range(3))
    with pytest.raises(DesignError, match=r"hull\.alpha\.scale: must be > 0"):
        make_plan([fig3a], [parse_vary("hull.alpha.scale=0:1:0.5")], range(3))
    with pytest.raises(DesignError, match=r"cloud\.0\.n: must be ≥ 3"):
        make_plan([fig3a], [parse_vary("cloud.0.n=1:4")], range(3))
    with pytest.raises(InputError, match="share a name"):
        make_plan([fig3a, fig3a], [], range(3))


def test_fingerprint_names_designs_and_grid_not_realizations(fig3a, fig3b):
    a = make_plan([fig3a], [parse_vary("cloud.0.n=30:50:10")], range(10))
    assert make_plan([fig3a], [parse_vary("cloud.0.n=30:50:10")], range(99)).fingerprint == (
        a.fingerprint
    )
    others = [
        make_plan([fig3a], [parse_vary("cloud.0.n=30:60:10")], range(10)),
        make_plan([fig3b], [parse_vary("cloud.0.n=30:50:10")], range(10)),
        make_plan([fig3a], [parse_vary("cloud.0.n=30:50:10")], range(10), seed=3),
        make_plan([fig3a], [parse_vary("cloud.0.n=30:50:10")], range(10), detailed=True),
    ]
    assert len({a.fingerprint, *(p.fingerprint for p in others)}) == 5


def test_batches():
    assert auto_batch_size(1000, 2) == 32 and auto_batch_size(40, 2) == 3
    assert auto_batch_size(1, 8) == 1
    todo = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 5)]
    assert batches_for(None, todo, 2) == [(0, [0, 1]), (0, [2]), (1, [0, 5])]


def test_describe():
    d = describe([1.0, 2.0, 3.0, 4.0])
    assert d["n"] == 4 and d["mean"] == 2.5
    assert math.isclose(d["std"], 1.2909944487358056)
    half = 3.182446305284263 * d["std"] / 2  # t(0.975, 3)
    assert math.isclose(d["ci_low"], 2.5 - half) and math.isclose(d["ci_high"], 2.5 + half)
    assert math.isclose(d["p2.5"], 1.075) and math.isclose(d["p97.5"], 3.925)
    one = describe([5.0])
    assert one["mean"] == 5.0 and math.isnan(one["std"]) and math.isnan(one["ci_low"])


# -- the CSV, serially ------------------------------------------------------------------


def test_serial_sweep_writes_rows_and_summary(tmp_path, fig3a, fig3b):
    plan = make_plan([fig3a, fig3b], [], range(5), row_name="fake")
    out = tmp_path / "r.csv"
    outcome = run_sweep(plan, out, row=fake_metrics)
    assert (outcome.total, outcome.computed, outcome.reused) == (10, 10, 0)
    first = out.read_text().splitlines()[0]
    assert first.startswith(f"# fabpore sweep format={SWEEP_FORMAT} fingerprint={plan.fingerprint}")
    rows = _rows(out)
    assert [(r["design"], r["realization"]) for r in rows] == [
        (d, str(t)) for d in ("fig3a", "fig3b") for t in range(5)
    ]
    assert list(rows[0])[:8] == [
        "design",
        "realization",
        "part",
        "volume",
        "betti0",
        "betti1",
        "betti2",
        "porosity",
    ]
    assert rows[0]["watertight"] == "1" and rows[0]["error"] == ""
    assert float(rows[3]["volume"]) == fake_metrics(plan.points[0].mapping, {}, 3)["volume"]
    summary = _rows(summary_path(out))
    assert {(r["design"], r["metric"]) for r in summary} >= {
        ("fig3a", "betti1"),
        ("fig3b", "porosity"),
    }
    assert all(r["n"] == "5" for r in summary)
    text = outcome.summary.table()
    assert "95% CI of mean" in text and "fig3b" in text


def test_resume_computes_only_missing_rows(tmp_path, fig3a):
    plan = make_plan([fig3a], [parse_vary("cloud.0.radius.b=30:40:10")], range(6), row_name="c")
    out, log = tmp_path / "r.csv", tmp_path / "calls.log"
    reference = tmp_path / "ref.csv"
    run_sweep(plan, reference, row=fake_metrics, batch_size=2)

    def interrupt_after_two_batches(done, total):
        if done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(
            plan, out, row=CountingRow(log), batch_size=2, progress=interrupt_after_two_batches
        )
    assert len(log.read_text().splitlines()) == 4 and len(_rows(out)) == 4  # a valid file
    outcome = run_sweep(plan, out, row=CountingRow(log), batch_size=2)
    assert (outcome.computed, outcome.reused) == (8, 4)
    calls = log.read_text().splitlines()
    assert len(calls) == 12 and len(set(calls)) == 12  # every task computed exactly once
    assert out.read_text() == reference.read_text()  # rewritten in plan order
    again = run_sweep(plan, out, row=CountingRow(log))
    assert again.computed == 0 and len(log.read_text().splitlines()) == 12
    # more realizations of the same grid resume too
    more = make_plan([fig3a], [parse_vary("cloud.0.radius.b=30:40:10")], range(8), row_name="c")
    assert run_sweep(more, out, row=CountingRow(log)).computed == 4


def test_torn_last_line_is_dropped_and_recomputed(tmp_path, fig3a):
    plan = make_plan([fig3a], [], range(4), row_name="c")
    out, log = tmp_path / "r.csv", tmp_path / "calls.log"
    run_sweep(plan, out, row=fake_metrics)
    whole = out.read_text()
    out.write_text(whole[: whole.rstrip("\n").rfind("\n") + 9])  # cut into the last row
    outcome = run_sweep(plan, out, row=CountingRow(log))
    assert outcome.computed == 1 and log.read_text().split()[-1] == "3"
    assert out.read_text() == whole


def test_refuses_a_csv_of_another_sweep(tmp_path, fig3a, fig3b):
    out = tmp_path / "r.csv"
    run_sweep(make_plan([fig3a], [], range(2), row_name="fake"), out, row=fake_metrics)
    with pytest.raises(InputError, match="another design, grid"):
        RowStore(out, make_plan([fig3b], [], range(2), row_name="fake"))
    with pytest.raises(InputError, match="another design, grid"):
        RowStore(out, make_plan([fig3a], [parse_vary("seed=1,2")], range(2), row_name="fake"))
    other = tmp_path / "data.csv"
    other.write_text("x,y\n1,2\n")
    with pytest.raises(InputError, match="not a fabpore sweep CSV"):
        RowStore(other, make_plan([fig3a], [], range(2)))
    with pytest.raises(InputError, match="does not exist"):
        RowStore(tmp_path / "no" / "r.csv", make_plan([fig3a], [], range(2)))


def test_row_errors_are_recorded_once(tmp_path, fig3a):
    plan = make_plan([fig3a], [], range(4), row_name="c")
    out, log = tmp_path / "r.csv", tmp_path / "calls.log"
    outcome = run_sweep(plan, out, row=CountingRow(log, fail_at=0), batch_size=1)
    assert outcome.errors == 1
    rows = _rows(out)
    assert rows[0]["error"].startswith("cloud: degenerate") and rows[0]["volume"] == ""
    assert next(r for r in outcome.summary.rows if r["metric"] == "volume")["n"] == 3
    assert run_sweep(plan, out, row=CountingRow(log, fail_at=0)).computed == 0


def test_plot(tmp_path, fig3a, fig3b):
    grid = make_plan([fig3a], [parse_vary("cloud.0.radius.b=30:40:5")], range(4), row_name="f")
    s = run_sweep(grid, tmp_path / "g.csv", row=fake_metrics).summary
    plot_summary(s, tmp_path / "g.png")
    pair = make_plan([fig3a, fig3b], [], range(4), row_name="f")
    s2 = run_sweep(pair, tmp_path / "p.csv", row=fake_metrics).summary
    plot_summary(s2, tmp_path / "p.png")
    for name in ("g.png", "p.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_axis_is_plain_data():
    assert Axis("seed", (1, 2)) == Axis("seed", (1, 2))


def test_docstring_examples():
    import doctest

    import fabpore.sweep

    result = doctest.testmod(fabpore.sweep, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
