"""Bad designs and bad usage: exit 2, one line ``fabpore: error: <where>: <what>``, no file."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import assert_clean_error, run_cli

GOOD_CLOUD = """
[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 50
radius = { process = "uniform", a = 20.0, b = 40.0 }
heights = { start = 5.0, step = 5.0, count = 10 }
"""

# (id, design text, substring the message must hold: the key and the value)
BAD = [
    ("n<3", GOOD_CLOUD.replace("n = 50", "n = 2"), "cloud.0.n: must be ≥ 3, got 2"),
    # a newline in the name would start a G-code line in the header's "; title = …"
    ("name\\n", 'name = "x\\nG1 X500"\n' + GOOD_CLOUD, "name: must be one line of printable text"),
    ("a>b", GOOD_CLOUD.replace("a = 20.0, b = 40.0", "a = 40.0, b = 20.0"), "cloud.0.radius.b"),
    ("a=b", GOOD_CLOUD.replace("a = 20.0, b = 40.0", "a = 20.0, b = 20.0"), "cloud.0.radius.b"),
    (
        "sigma<=0",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0', 'process = "normal", mu = 30.0, sigma = 0.0'
        ),
        "cloud.0.radius.sigma: must be > 0, got 0.0",
    ),
    (
        "heights-not-ascending",
        GOOD_CLOUD.replace("{ start = 5.0, step = 5.0, count = 10 }", "[1.0, 3.0, 2.0]"),
        "cloud.0.heights.2",
    ),
    (
        "count<1",
        GOOD_CLOUD.replace("count = 10", "count = 0"),
        "cloud.0.heights.count: must be ≥ 1, got 0",
    ),
    ("step<=0", GOOD_CLOUD.replace("step = 5.0", "step = -1.0"), "cloud.0.heights.step"),
    (
        "empty-heights",
        GOOD_CLOUD.replace("{ start = 5.0, step = 5.0, count = 10 }", "[]"),
        "cloud.0.heights",
    ),
    (
        "empty-vertices",
        GOOD_CLOUD.replace('shape = "circle"', 'shape = "polygon"').replace(
            'radius = { process = "uniform", a = 20.0, b = 40.0 }', "vertices = []"
        ),
        "cloud.0.vertices",
    ),
    (
        "two-vertices",
        GOOD_CLOUD.replace('shape = "circle"', 'shape = "polygon"').replace(
            'radius = { process = "uniform", a = 20.0, b = 40.0 }', "vertices = [[0, 0], [1, 1]]"
        ),
        "cloud.0.vertices",
    ),
    ("nan", GOOD_CLOUD.replace("a = 20.0", "a = nan"), "cloud.0.radius.a: must be finite"),
    (
        "inf",
        GOOD_CLOUD.replace("center = [100.0, 100.0]", "center = [inf, 100.0]"),
        "cloud.0.center.0",
    ),
    ("unknown-key", GOOD_CLOUD + "colour = 3\n", "cloud.0.colour: unknown key"),
    ("unknown-top", "sed = 3\n" + GOOD_CLOUD, "sed: unknown key"),
    ("wrong-type", GOOD_CLOUD.replace("n = 50", 'n = "fifty"'), "cloud.0.n: must be an integer"),
    ("bool-n", GOOD_CLOUD.replace("n = 50", "n = true"), "cloud.0.n: must be an integer"),
    ("float-n", GOOD_CLOUD.replace("n = 50", "n = 50.5"), "cloud.0.n"),
    ("no-cloud", 'name = "x"\n', "cloud: missing"),
    (
        "mostly-negative-radius",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0', 'process = "normal", mu = -5.0, sigma = 2.0'
        ),
        "cloud.0.radius",
    ),
    (
        "unknown-scipy",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0', 'process = "scipy", name = "nosuch"'
        ),
        "cloud.0.radius.name",
    ),
    (
        "bad-scipy-params",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0', 'process = "scipy", name = "gamma", q = 2'
        ),
        "cloud.0.radius",
    ),
    (
        "scipy-missing-shape",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0',
            'process = "scipy", name = "weibull_min", loc = 20',
        ),
        "cloud.0.radius.c: missing",
    ),
    (
        "scipy-unknown-param",
        GOOD_CLOUD.replace(
            'process = "uniform", a = 20.0, b = 40.0',
            'process = "scipy", name = "weibull_min", c = 1.5, mu = 2',
        ),
        "cloud.0.radius.mu: unknown key",
    ),
    (
        "uniform-extra-key",
        GOOD_CLOUD.replace("a = 20.0, b = 40.0", "a = 20.0, b = 40.0, sigma = 1.0"),
        "cloud.0.radius.sigma: unknown key (valid here: a, b, process)",
    ),
    ("unknown-process", GOOD_CLOUD.replace('"uniform"', '"poisson"'), "cloud.0.radius.process"),
    ("negative-seed", "seed = -1\n" + GOOD_CLOUD, "seed: must be ≥ 0"),
    ("hull-kind", GOOD_CLOUD + '[hull]\nkind = "round"\n', "hull.kind"),
    ("alpha<=0", GOOD_CLOUD + "[hull]\nalpha = 0\n", "hull.alpha"),
    ("alpha-scale", GOOD_CLOUD + "[hull]\nalpha = { scale = -1 }\n", "hull.alpha.scale"),
    (
        "cascade-overlap",
        GOOD_CLOUD + "[cascade]\nintervals = [[20.0, 24.0], [18.0, 21.0]]\n",
        "overlaps [18, 21]",
    ),
    (
        "cascade-clearance",
        GOOD_CLOUD + "[cascade]\nintervals = [[20.0, 20.5], [19.8, 20.0]]\nclearance = 2.0\n",
        "cascade.clearance",
    ),
    (
        "cascade-stochastic-n",
        GOOD_CLOUD.replace("n = 50", 'n = { process = "uniform", a = 40.0, b = 60.0 }')
        + "[cascade]\nintervals = [[20.0, 24.0], [18.0, 20.0]]\n",
        "cloud.0.n: a cascade needs a fixed point count",
    ),
    ("print-infill", GOOD_CLOUD + "[print]\ninfill = 1.5\n", "print.infill: must be ≤ 1"),
    ("print-unknown", GOOD_CLOUD + "[print]\nspeed = 3\n", "print.speed: unknown key"),
    (
        "jitter-swaps",
        GOOD_CLOUD.replace(
            "count = 10", 'count = 10 }\nheight_jitter = { process = "uniform", a = -3.0, b = 3.0'
        ).replace("10 } }", "10 }"),
        "cloud.0.height_jitter",
    ),
    ("bad-toml", "[[cloud]\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,needle", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_design_is_refused_cleanly(tmp_path, write_design, text, needle):
    design = write_design(text, "bad.toml")
    out = tmp_path / "out.csv"
    proc = run_cli("cloud", str(design), "-o", str(out))
    line = assert_clean_error(proc)
    assert "bad.toml" in line, line
    assert needle in line, line
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [design]  # no temporary file left behind


@pytest.mark.parametrize(
    "args,needle",
    [
        (["cloud", "no-such-design", "-o", "x.csv"], "no-such-design"),
        (["cloud", "missing.toml", "-o", "x.csv"], "missing.toml: no such file"),
        (["cloud", "fig3a", "-o", "x.stl"], "unknown point-cloud format"),
        (["cloud", "fig3a", "-o", "nodir/x.csv"], "does not exist"),
        (["cloud", "fig3a"], "-o"),
        (["cloud", "fig3a", "-o", "x.csv", "--realization", "-1"], "--realization"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_usage_is_refused_cleanly(tmp_path, args, needle):
    proc = run_cli(*args, cwd=tmp_path)
    line = assert_clean_error(proc)
    assert needle in line
    assert list(tmp_path.iterdir()) == []


def test_debug_shows_the_traceback(tmp_path, write_design):
    design = write_design(GOOD_CLOUD.replace("n = 50", "n = 2"))
    proc = run_cli("--debug", "cloud", str(design), "-o", str(tmp_path / "o.csv"))
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "DesignError" in proc.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["gcode", "fig5", "-o", "out"],
        ["model", "fig5", "-o", "out"],
        ["cloud", "fig5", "-o", "out"],
        ["preview", "fig5", "-o", "out"],
        ["sweep", "fig5", "--realizations", "0:2", "-o", "out"],
    ],
)
def test_an_output_path_that_is_a_directory_is_refused_cleanly(tmp_path, args):
    # was a traceback (IsADirectoryError from the final rename), after all the work
    (tmp_path / "out").mkdir()
    line = assert_clean_error(run_cli(*args, cwd=tmp_path))
    assert line.startswith("fabpore: error: out")
    # model, cloud and preview check the suffix first (no suffix: not one of theirs)
    assert "is a directory" in line or "format" in line or ".png" in line
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and not any((tmp_path / "out").iterdir())


def test_an_output_directory_is_a_directory_named_like_a_file(tmp_path):
    (tmp_path / "part.stl").mkdir()
    line = assert_clean_error(run_cli("model", "fig5", "-o", "part.stl", cwd=tmp_path))
    assert line == "fabpore: error: part.stl: is a directory, not a file"
    (tmp_path / "p.gcode").mkdir()
    line = assert_clean_error(run_cli("gcode", "fig5", "-o", "p.gcode", cwd=tmp_path))
    assert line == "fabpore: error: p.gcode: is a directory, not a file"


def test_binary_and_directory_inputs_are_refused_cleanly(tmp_path):
    # were UnicodeDecodeError tracebacks (tomllib decodes UTF-8), and "no such file"
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe not text")
    (tmp_path / "dir.toml").mkdir()
    for args, want in [
        (["gcode", "bin.toml"], "fabpore: error: bin.toml: not UTF-8 text (byte 0)"),
        (["gcode", "fig5", "--printer", "bin.toml"], "bin.toml: not UTF-8 text (byte 0)"),
        (["gcode", "fig5", "--material", "bin.toml"], "bin.toml: not UTF-8 text (byte 0)"),
        (["info", "dir.toml"], "fabpore: error: dir.toml: is a directory, not a file"),
    ]:
        line = assert_clean_error(run_cli(*args, cwd=tmp_path))
        assert want in line, (args, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin.toml", "dir.toml"]


def test_a_design_past_the_size_limits_is_refused_at_once(tmp_path, write_design):
    many_layers = GOOD_CLOUD.replace("count = 10", "count = 100000000")
    assert "count = 100000000" in many_layers
    line = assert_clean_error(run_cli("info", str(write_design(many_layers)), cwd=tmp_path))
    assert line.endswith("cloud.0.heights.count: at most 100,000 layers, got 100,000,000")
    many_points = GOOD_CLOUD.replace("n = 50", "n = 2000000")
    line = assert_clean_error(run_cli("info", str(write_design(many_points)), cwd=tmp_path))
    assert "cloud: 20,000,000 points (n × layers) is more than fabpore builds solids of" in line


def test_running_out_of_memory_is_one_line(tmp_path, write_design):
    # within the size limits, but not within a 2 GB address space
    import resource

    design = write_design(GOOD_CLOUD.replace("n = 50", "n = 900000"))

    def small() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    proc = subprocess.run(
        [sys.executable, "-m", "fabpore", "info", str(design)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        preexec_fn=small,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert (
        proc.stderr == "fabpore: error: out of memory: the design is too large for this machine\n"
    )


def test_a_design_name_never_writes_outside_the_folder(tmp_path, write_design):
    # gcode's default output is DESIGN-NAME.gcode in the current folder
    work = tmp_path / "work"
    work.mkdir()
    design = write_design('name = "../escaped"\n' + GOOD_CLOUD)
    proc = run_cli("gcode", str(design), "-q", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert [p.name for p in work.iterdir()] == ["_escaped.gcode"]
    assert not (tmp_path / "escaped.gcode").exists()


def test_a_profile_name_cannot_inject_a_gcode_line(tmp_path):
    # profile names are file stems, and a file name may hold a newline
    from conftest import REPO

    evil = tmp_path / "evil\nG1 X500 Y500.toml"
    evil.write_text((REPO / "profiles" / "printers" / "generic-marlin.toml").read_text())
    proc = run_cli("gcode", "fig5", "--printer", str(evil), "-q", "-o", "x.gcode", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = (tmp_path / "x.gcode").read_text().splitlines()
    assert "; printer = evil G1 X500 Y500" in lines
    assert not any(line.startswith("G1 X500") for line in lines)
