"""Progress in the G-code: Cura's ``;TIME_ELAPSED:`` after each layer, and ``M73 P R`` before
each layer for printers whose display shows it (``[printer] progress``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fabpore import load_design
from fabpore.gcode import end_lines, fixed_time, start_lines
from fabpore.pipeline import SliceOptions, gcode_jobs, progress_line
from fabpore.profiles import load_printer


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def test_m73_before_every_layer_counts_down_to_the_end(tmp_path: Path) -> None:
    assert load_printer("prusa-mk3s").progress and not load_printer("generic-marlin").progress
    (job,) = gcode_jobs(load_design("fig5"), SliceOptions(printer="prusa-mk3s"))
    stats = job.write(tmp_path / "p.gcode")
    lines = _lines(tmp_path / "p.gcode")
    m73 = [i for i, ln in enumerate(lines) if ln.startswith("M73 ")]
    layers = [i for i, ln in enumerate(lines) if ln.startswith(";LAYER:")]
    # one right before each layer, one before the closing retraction, one at the very end
    assert len(m73) == len(layers) + 2 == stats.layers + 2
    assert all(m73[k] + 1 == layers[k] for k in range(len(layers)))
    assert lines[m73[-1] + 1 :] and lines[m73[-1]] == "M73 P100 R0"
    words = [dict((w[0], int(w[1:])) for w in lines[i].split()[1:]) for i in m73]
    p = [w["P"] for w in words]
    r = [w["R"] for w in words]
    assert p == sorted(p) and r == sorted(r, reverse=True)
    assert p[0] == 0 and r[0] == math.ceil(stats.time_s / 60)
    # what each says: the estimate up to its layer (the ;TIME_ELAPSED: of the layer before)
    elapsed = [float(ln.split(":")[1]) for ln in lines if ln.startswith(";TIME_ELAPSED:")]
    for k in range(1, len(layers)):
        assert lines[m73[k]] == progress_line(elapsed[k - 1], stats.time_s)


def test_time_elapsed_after_every_layer_and_no_m73_by_default(tmp_path: Path) -> None:
    (job,) = gcode_jobs(load_design("fig3a"), SliceOptions())
    stats = job.write(tmp_path / "g.gcode")
    lines = _lines(tmp_path / "g.gcode")
    assert not any(ln.startswith("M73") for ln in lines)
    elapsed = [float(ln.split(":")[1]) for ln in lines if ln.startswith(";TIME_ELAPSED:")]
    assert len(elapsed) == stats.layers and elapsed == sorted(elapsed)
    # the total adds the closing retraction and the end G-code's moves (fixed_time), and the
    # first layer's mark the start G-code's
    s = job.gcode_settings
    end = fixed_time(end_lines(s), s.printer, (100.0, 100.0, stats.layers * 0.2))
    assert end > 1.0
    assert elapsed[-1] + end == pytest.approx(stats.time_s, abs=0.5)
    assert elapsed[0] > fixed_time(start_lines(s), s.printer) > 0.5
    # each closes its layer: the next line starts the next one
    ends = [i for i, ln in enumerate(lines) if ln.startswith(";TIME_ELAPSED:")]
    assert all(lines[i + 1].startswith(";LAYER:") for i in ends[:-1])
    # a streamed job (print-now) has them too, but no M73: its totals come at the end
    streamed = list(gcode_jobs(load_design("fig5"), SliceOptions(printer="prusa-mk3s"))[0].lines)
    assert any(ln.startswith(";TIME_ELAPSED:") for ln in streamed)
    assert not any(ln.startswith("M73") for ln in streamed)


@pytest.mark.parametrize(
    ("t", "total", "line"),
    [(0.0, 7312.0, "M73 P0 R122"), (3656.0, 7312.0, "M73 P50 R61"), (7312.0, 7312.0, "M73 P100 R0"),
     (7311.9, 7312.0, "M73 P99 R1"), (0.0, 0.0, "M73 P100 R0")],
)  # fmt: skip
def test_progress_line_rounds_done_down_and_time_left_up(t: float, total: float, line: str) -> None:
    assert progress_line(t, total) == line
