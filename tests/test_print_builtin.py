"""The main job on every built-in design: sliced as it prints, at the default settings, through
the emulator; the executed-command log equals the G-code's command sequence exactly."""

from __future__ import annotations

import json

import pytest

from fabpore import load_design
from fabpore.cli import main
from fabpore.host.job import strip_command
from fabpore.pipeline import SliceOptions, gcode_jobs

CASES = [
    ("fig1a", []),
    ("fig1c", []),
    ("fig3a", []),
    ("fig3b", []),
    ("fig5", []),
    ("fig6", ["--part", "2"]),
    ("fig6", ["--nested"]),
    ("fig3a", ["--travel", "comb"]),
]


@pytest.mark.parametrize("name,extra", CASES, ids=[f"{n}{''.join(e)}" for n, e in CASES])
def test_builtin_design_prints_exactly(tmp_path, capsys, name, extra):
    log = tmp_path / "exec.log"
    port = f"marlinsim://?log={log}&advanced_ok=1&drop_ok=0.002&seed=5"
    code = main(["print-now", name, "--json", "-q", "--port", port, *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)

    options = SliceOptions(nested="--nested" in extra, travel="comb" if "comb" in extra else None)
    jobs = gcode_jobs(load_design(name), options)
    job = jobs[1] if "--part" in extra else jobs[0]
    expected = [c for c in map(strip_command, job.lines) if c]

    executed = log.read_text().splitlines()
    # the handshake comes first; sync probes are the host's own, unnumbered
    body = [c for c in executed[4:] if not c.startswith("M118 fabpore")]
    assert body == expected
    assert summary["lines"] == len(expected)
    assert summary["seconds"] > 0 and summary["filament_mm"] > 0
