"""Fixes of what a fuzzer found: absurd sweep grids, template arithmetic, template line lengths.

Each case failed before its fix: a sweep that filled memory without a line of output, a
traceback (or ``Znan``) from a start G-code placeholder, a G-code file that ``print-now``
then refused line by line.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import assert_clean_error, run_cli

from fabpore import resources
from fabpore.constants import HOST_MAX_LINE, SWEEP_MAX_POINTS, SWEEP_MAX_ROWS, SWEEP_MAX_VALUES
from fabpore.design import load_design
from fabpore.errors import InputError, ProfileError
from fabpore.profiles import (
    TEMPLATE_MAX_COMMAND,
    TEMPLATE_VARIABLES,
    load_printer,
    render_template,
)
from fabpore.sweep import Axis, make_plan, parse_vary

TINY = """\
name = "tiny"
seed = 3

[[cloud]]
shape = "circle"
center = [100, 100]
n = 12
radius = { process = "uniform", a = 5.0, b = 8.0 }
heights = { start = 1.0, step = 1.0, count = 4 }

[hull]
kind = "concave"
"""

ENV = dict.fromkeys(TEMPLATE_VARIABLES, 1.0)


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY, encoding="utf-8")
    return path


#: The G-code of the printers below (the shipped profiles' may change).
GCODE = '''
[gcode]
start = """
G90
M140 S{first_layer_bed_temp}
M104 S{first_layer_hotend_temp}
G28
G1 Z5 F600
M190 S{first_layer_bed_temp}
M109 S{first_layer_hotend_temp}
"""
end = """
G1 Z{min(print_max_z + 2, max_z)} F600
M104 S0
M140 S0
M84
"""
'''


def _printer(tmp_path: Path, old: str, new: str, name: str = "edited.toml") -> Path:
    """generic-marlin with the G-code :data:`GCODE`, *old* in it replaced by *new*."""
    text = (resources.profiles_root() / "printers" / "generic-marlin.toml").read_text()
    assert old in GCODE
    path = tmp_path / name
    gcode = GCODE.replace(old, new, 1)
    path.write_text(text[: text.index("[gcode]")] + gcode.lstrip(), encoding="utf-8")
    return path


def _left(tmp_path: Path) -> list[str]:
    """Files other than the inputs in *tmp_path*: nothing half-written may stay."""
    return sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".toml")


# -- 1. sweep grids are counted before they are built --------------------------------------


def test_a_tiny_step_is_refused_at_once(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    vary = "cloud.0.radius.b=8:9:1e-9"
    proc = run_cli(
        "sweep", str(tiny), "--realizations", "0:2", "-o", str(out), "--vary", vary, timeout=60
    )
    msg = assert_clean_error(proc)
    assert f"--vary {vary}: 1,000,000,001 values" in msg
    assert f"{SWEEP_MAX_VALUES:,}" in msg
    assert _left(tmp_path) == []


@pytest.mark.parametrize(
    "text, count",
    [
        ("x=0:1:1e-6", "1,000,001"),
        ("x=0:100000:1", "100,001"),
        ("x=0:1:1e-99999999999", "about 1E+99999999999"),  # beyond decimal's exponents
        ("x=-1e999999:1e999999:1", "about 2.00E+999999"),
        ("x=" + ",".join(map(str, range(SWEEP_MAX_VALUES + 1))), "100,001"),
    ],
)
def test_too_many_values_of_one_vary(text: str, count: str) -> None:
    with pytest.raises(InputError) as e:
        parse_vary(text)
    assert e.value.where == f"--vary {text}"
    assert e.value.what.startswith(f"{count} values, more than the 100,000")


@pytest.mark.parametrize(
    "text, values",
    [
        ("x=0:1:0.1", tuple(i / 10 for i in range(11))),  # STOP included, as before
        ("x=0.1:0.3:0.1", (0.1, 0.2, 0.3)),
        ("x=0:1:0.3", (0.0, 0.3, 0.6, 0.9)),
        ("x=1:1.2:0.05", (1.0, 1.05, 1.1, 1.15, 1.2)),
        ("x=0:0.7:0.1", (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)),
        ("x=5:5:1e-9", (5.0,)),
        # 31-digit integers: exact (28-digit decimals rounded them into repeats)
        (
            "x=1000000000000000000000000000000:1000000000000000000000000000002",
            (10**30, 10**30 + 1, 10**30 + 2),
        ),
    ],
)
def test_normal_grids_count_right(text: str, values: tuple) -> None:
    axis = parse_vary(text)
    assert axis.values == values
    assert all(type(a) is type(b) for a, b in zip(axis.values, values, strict=True))


def test_the_limit_itself_is_accepted() -> None:
    axis = parse_vary(f"x=1:{SWEEP_MAX_VALUES}")
    assert len(axis.values) == SWEEP_MAX_VALUES
    assert axis.values[-1] == SWEEP_MAX_VALUES
    assert len(parse_vary("x=0:0.99999:0.00001").values) == SWEEP_MAX_VALUES


def test_too_many_rows_or_grid_points_before_the_grid_is_built(tiny: Path) -> None:
    design = load_design(tiny)
    with pytest.raises(InputError) as e:
        make_plan([design], [], range(SWEEP_MAX_ROWS + 1))
    assert e.value.where == f"--realizations 0:{SWEEP_MAX_ROWS + 1}"
    assert "1,000,001 realizations × 1 grid point = 1,000,001 rows" in e.value.what
    make_plan([design], [parse_vary("seed=1:2")], range(SWEEP_MAX_ROWS // 2))  # the limit: fine
    axes = [Axis("seed", tuple(range(1000))), Axis("cloud.0.n", tuple(range(3, 1003)))]
    with pytest.raises(InputError) as e:  # would validate a million designs first
        make_plan([design], axes, range(1))
    assert e.value.where == "--vary"
    assert "1,000,000 points (1,000 × 1,000)" in e.value.what
    assert f"{SWEEP_MAX_POINTS:,}" in e.value.what


@pytest.mark.parametrize(
    "args, where, what",
    [
        (["-r", "0:2000", "--vary", "seed=1:1000"], "--realizations 0:2000", "2,000,000 rows"),
        (["-r", "0:1", "--vary", "seed=1:1000", "--vary", "cloud.0.n=3:1000"], "--vary", "998,000"),
        (["-r", f"0:{10**25}"], f"--realizations 0:{10**25}", "about 1.00E+25 rows"),
    ],
)
def test_sweep_cli_refuses_absurd_sizes(tiny: Path, tmp_path: Path, args, where, what) -> None:
    out = tmp_path / "s.csv"
    proc = run_cli("sweep", str(tiny), "-o", str(out), "--workers", "0", *args, timeout=60)
    msg = assert_clean_error(proc)
    assert msg.startswith(f"fabpore: error: {where}: ") and what in msg
    assert _left(tmp_path) == []


# -- 2. every failure of a placeholder is a ProfileError -----------------------------------


PLACEHOLDER_FAILURES = [
    ("round(1e309)", "overflows"),
    ("1" + "0" * 400, "overflows"),  # an int too large for a float
    ("0x" + "f" * 300, "overflows"),
    ("1e308 * 10", "overflows"),
    ("1e308 * 10 - 1e308 * 10", "overflows"),  # would be nan
    ("min(1e309, 5)", "overflows"),
    ("1 / 0", "divides by zero"),
    ("bed_x / (layers - 1)", "divides by zero"),
    ("-" * 100_000 + "1", "nested too deeply"),  # the parser's stack
    ("1" + " + 1" * 5000, "nested too deeply"),  # a deep tree
    ("(" * 300 + "1" + ")" * 300, "not simple arithmetic"),
    ("1" + "0" * 5000, "not simple arithmetic"),  # beyond int's digits
    ("round(1.5, 1e9)", "not simple arithmetic"),
    ("max()", "not simple arithmetic"),
    ("min(*[1])", "not simple arithmetic"),
    ("1j", "not simple arithmetic"),
    ("2 ** 2", "not simple arithmetic"),
    ("'a' * 3", "not simple arithmetic"),
]


@pytest.mark.parametrize(
    "expr, what", PLACEHOLDER_FAILURES, ids=[e[:24] for e, _ in PLACEHOLDER_FAILURES]
)
def test_placeholder_failures_are_profile_errors(expr: str, what: str) -> None:
    with pytest.raises(ProfileError) as e:
        render_template(f"G1 Z{{{expr}}} F600", ENV, where="p.toml: [gcode] start")
    assert e.value.where == "p.toml: [gcode] start"
    assert what in e.value.what
    assert e.value.what.startswith("{") and "\n" not in e.value.what
    assert len(e.value.what) < 200  # the placeholder is quoted shortened


def test_a_placeholder_over_lines_is_named_on_one_line() -> None:
    with pytest.raises(ProfileError) as e:
        render_template("G1 Z{(1 /\n   0)}", ENV)
    assert e.value.what == "{(1 / 0)} divides by zero"


def test_round_of_a_large_finite_number_still_renders() -> None:
    assert render_template("G1 Z{round(1e15 / 3)}", ENV) == ["G1 Z333333333333333"]
    assert render_template("G1 Z{-(0 * 1)}", ENV) == ["G1 Z0"]
    assert render_template("G1 Z{" + "-(" * 150 + "2" + ")" * 150 + "}", ENV) == ["G1 Z2"]


def test_gcode_refuses_an_overflowing_placeholder(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "o.gcode"
    for i, value in enumerate(["{round(1e309)}", "{1" + "0" * 400 + "}"]):
        printer = _printer(tmp_path, "G1 Z5 F600", f"G1 Z{value} F600", f"p{i}.toml")
        proc = run_cli("gcode", str(tiny), "-o", str(out), "--printer", str(printer))
        msg = assert_clean_error(proc)
        assert msg.startswith(f"fabpore: error: {printer}: [gcode] start: {value[:20]}")
        assert "overflows" in msg
        assert _left(tmp_path) == []


def test_a_value_that_fails_only_with_the_printers_numbers(tiny: Path, tmp_path: Path) -> None:
    """Loads (every variable at 1 gives 5), fails when the job's G-code is rendered (bed_x is
    220: inf − inf), before anything is sliced or written."""
    expr = "bed_x * 1e307 - bed_x * 1e307 + 5"
    printer = _printer(tmp_path, "M104 S0", f"G1 Z{{{expr}}}")
    assert load_printer(printer).end_gcode
    out = tmp_path / "o.gcode"
    msg = assert_clean_error(run_cli("gcode", str(tiny), "-o", str(out), "--printer", str(printer)))
    assert msg.startswith(f"fabpore: error: {printer}: [gcode] end: {{bed_x * 1e307")
    assert "overflows" in msg
    assert _left(tmp_path) == []


# -- 3. rendered lines fit Marlin's line buffer with any line number -----------------------


def test_the_template_limit_is_the_hosts_rule_at_marlins_last_line_number() -> None:
    from fabpore.host.job import Job

    def sent(command: str) -> bool:
        job = Job([command])
        job.number = 2**31 - 2  # the next is Marlin's largest line number
        try:
            return job.next_command() == command
        except InputError:
            return False

    assert TEMPLATE_MAX_COMMAND == 79
    assert sent("M117 " + "x" * (TEMPLATE_MAX_COMMAND - 5))
    assert not sent("M117 " + "x" * (TEMPLATE_MAX_COMMAND - 4))


def test_line_length_counts_the_command_without_its_comment() -> None:
    fits = "M117 " + "x" * (TEMPLATE_MAX_COMMAND - 5)
    assert render_template(f"{fits}   ; {'c' * 200}", ENV) == [f"{fits}   ; {'c' * 200}"]
    with pytest.raises(ProfileError) as e:
        render_template(f"G28\n{fits}x ; short", ENV, where="p.toml: [gcode] end")
    assert e.value.where == "p.toml: [gcode] end"
    assert e.value.what.startswith("the line 'M117 xxxx")
    assert f"is {TEMPLATE_MAX_COMMAND + 1} characters without its comment" in e.value.what
    assert f"at most {TEMPLATE_MAX_COMMAND}; {HOST_MAX_LINE} with the line number" in e.value.what


def test_gcode_refuses_a_line_print_now_would_refuse(tiny: Path, tmp_path: Path) -> None:
    printer = _printer(tmp_path, "G1 Z5 F600", "G1 Z5 F{1e300}")
    out = tmp_path / "o.gcode"
    msg = assert_clean_error(run_cli("gcode", str(tiny), "-o", str(out), "--printer", str(printer)))
    assert msg.startswith(f"fabpore: error: {printer}: [gcode] start: the line 'G1 Z5 F1000")
    assert "is 308 characters" in msg
    assert _left(tmp_path) == []
    # nor does print-now send the start G-code's first lines before it meets that one
    proc = run_cli("print-now", str(tiny), "--printer", str(printer))
    assert "is 308 characters" in assert_clean_error(proc)


def test_a_line_too_long_only_with_the_printers_numbers(tiny: Path, tmp_path: Path) -> None:
    """78 characters with travel_feed at 1 (the profile loads), 81 at the printer's 9000
    (× 1e72: 8999…, 76 digits)."""
    printer = _printer(tmp_path, "M84", "M84\nM117 {travel_feed * 1e72}")
    assert load_printer(printer).end_gcode
    out = tmp_path / "o.gcode"
    msg = assert_clean_error(run_cli("gcode", str(tiny), "-o", str(out), "--printer", str(printer)))
    assert msg.startswith(f"fabpore: error: {printer}: [gcode] end: the line 'M117 8999")
    assert "is 81 characters" in msg
    assert _left(tmp_path) == []


@pytest.mark.parametrize("name", ["generic-marlin", "prusa-mk3s", "creality-ender3"])
def test_shipped_profiles_render_within_the_limit(name: str) -> None:
    p = load_printer(name)
    env = dict.fromkeys(TEMPLATE_VARIABLES, 1.0) | {
        "hotend_temp": 500.0,
        "first_layer_hotend_temp": 500.0,
        "bed_x": 2000.0,
        "bed_y": 2000.0,
        "max_z": 2000.0,
        "print_max_z": 2000.0,
        "travel_feed": 60000.0,
        "layers": 100000.0,
    }
    for text in (p.start_gcode, p.end_gcode):
        assert all(len(ln.split(";")[0].strip()) <= 40 for ln in render_template(text, env))


def test_a_template_line_print_now_could_not_send_is_refused(tmp_path) -> None:
    text = (Path(__file__).parents[1] / "profiles" / "printers" / "generic-marlin.toml").read_text()
    bad = tmp_path / "accents.toml"
    bad.write_text(text.replace("G1 Z5 F600\n", "G1 Z5 F600\nM117 Préchauffage\n", 1))
    out = tmp_path / "x.gcode"
    proc = run_cli("gcode", "fig1a", "-o", str(out), "--printer", str(bad))
    assert "is not ASCII: print-now could not send it" in assert_clean_error(proc)
    assert not out.exists()
    # in a comment it is fine
    ok = tmp_path / "comment.toml"
    ok.write_text(text.replace("G1 Z5 F600\n", "G1 Z5 F600 ; préchauffage\n", 1))
    assert run_cli("gcode", "fig1a", "-o", str(out), "--printer", str(ok), "-q").returncode == 0
