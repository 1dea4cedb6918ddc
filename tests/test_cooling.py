"""Cooling: a layer that would print faster than ``min_layer_time`` has its extruding moves
slowed, and the emulator's firmware takes that long to print it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, run_cli

from fabpore import load_design
from fabpore.emulator.firmware import Firmware, MarlinConfig
from fabpore.gcode import GcodeStats, fixed_time, start_lines
from fabpore.gcodeio import parse_words
from fabpore.pipeline import SliceOptions, gcode_jobs
from fabpore.printspec import MIN_LAYER_TIME, MIN_PRINT_SPEED
from fabpore.profiles import load_material

# a 12 mm cylinder, 5 mm tall: two perimeters print in about 2.5 s a layer
TINY = """
name = "tiny"

[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 24
radius = 6.0
heights = { start = 1.0, step = 1.0, count = 5 }

[hull]
kind = "convex"
"""

MATERIALS = Path(__file__).parents[1] / "profiles" / "materials"


@pytest.fixture
def tiny(write_design) -> Path:
    return write_design(TINY, "tiny.toml")


def _layer_estimates(design: Path, **options) -> tuple[np.ndarray, GcodeStats]:
    """The writer's estimate of each layer's time (s), from its running total."""
    job = gcode_jobs(load_design(design), SliceOptions(**options))[0]
    s = job.gcode_settings
    # the running total starts with the start G-code's moves (fixed_time): not a layer's
    stats, times, before = GcodeStats(), [], fixed_time(start_lines(s), s.printer)
    for _ in job.body_blocks(stats, workers=1):
        times.append(stats.time_s - before)
        before = stats.time_s
    return np.array(times[:-1]), stats  # the last block: the closing retraction


def _emulated_layer_times(path: Path) -> np.ndarray:
    """Each layer's time on the emulator's firmware (the profile's acceleration), s.

    Lines go one at a time, each after the last one's ``ok``; an ``M400`` (wait for the moves
    to finish) before each ``;LAYER:`` and at the end marks the layers' ends.
    """
    fw = Firmware(MarlinConfig(acceleration=1000.0))
    fw.run_until(0.0)
    fw.out.clear()

    def send(line: str) -> float:
        fw.receive(line.encode() + b"\n", fw.now)
        while True:
            done = any(reply.startswith(b"ok") for _, reply in fw.out)
            fw.out.clear()
            if done:
                return fw.now
            fw.run_until(fw.now + 3600.0, stop_on_output=True)

    marks = []
    for line in path.read_text().splitlines():
        if line.startswith(";LAYER:"):
            marks.append(send("M400"))
        body = line.split(";")[0].strip()
        if body:
            send(body)
    marks.append(send("M400"))
    return np.diff(marks)


def _feeds(path: Path) -> tuple[list[float], list[float]]:
    """The feed rates (mm/min) of the extruding XY moves and of the travels."""
    prints, travels = [], []
    f = float("nan")
    for line in path.read_text().splitlines():
        cmd, w = parse_words(line)
        f = w.get("F", f)
        if cmd == "G1" and "E" in w and ("X" in w or "Y" in w):
            prints.append(f)
        elif cmd == "G0":
            travels.append(f)
    return prints, travels


def test_short_layers_are_slowed_to_the_minimum_layer_time(tiny: Path) -> None:
    fast, fast_stats = _layer_estimates(tiny, min_layer_time=0.0)
    slow, stats = _layer_estimates(tiny)  # the default: 5 s
    assert MIN_LAYER_TIME == 5.0
    assert fast.max() < 0.75 * MIN_LAYER_TIME  # every layer would print too fast
    # each reaches 5 s, and not much more (the bisection's tolerance, whole mm/min feeds)
    assert np.all(slow >= MIN_LAYER_TIME - 1e-9)
    assert np.all(slow <= MIN_LAYER_TIME * 1.01)
    assert stats.slowed_layers == len(slow) == fast_stats.layers
    assert stats.slowed_s == pytest.approx(stats.time_s - fast_stats.time_s)
    assert stats.filament_mm == pytest.approx(fast_stats.filament_mm)


def test_the_emulated_printer_takes_the_minimum_layer_time(tiny: Path, tmp_path: Path) -> None:
    cooled, plain = tmp_path / "c.gcode", tmp_path / "p.gcode"
    assert run_cli("gcode", str(tiny), "-o", str(cooled), "-q").returncode == 0
    args = ("gcode", str(tiny), "-o", str(plain), "-q", "--min-layer-time", "0")
    assert run_cli(*args).returncode == 0
    # layer 0 starts with the travel from the start G-code's corner, the last ends with the
    # end G-code: the layers between are the part's alone
    slow = _emulated_layer_times(cooled)[1:-1]
    fast = _emulated_layer_times(plain)[1:-1]
    assert len(slow) == len(fast) >= 15
    assert slow.min() >= 0.98 * MIN_LAYER_TIME, slow
    assert slow.max() <= 1.15 * MIN_LAYER_TIME, slow
    assert fast.max() < 0.8 * MIN_LAYER_TIME, fast

    # the same moves, E and all; only the extruding moves' feeds change, none below 10 mm/s
    def moves(p: Path) -> list[str]:
        return [ln.split(" F")[0] for ln in p.read_text().splitlines() if not ln.startswith(";")]

    assert moves(cooled) == moves(plain)
    (p_slow, t_slow), (p_fast, t_fast) = _feeds(cooled), _feeds(plain)
    assert t_slow == t_fast
    assert all(a <= b for a, b in zip(p_slow, p_fast, strict=True))
    assert min(p_slow) >= 60 * MIN_PRINT_SPEED and p_slow != p_fast
    text = cooled.read_text()
    assert "; min_layer_time = 5\n; min_print_speed = 10\n" in text
    assert "; layers slowed for cooling = 20\n" in text
    assert "min_layer_time" not in plain.read_text()


def test_a_layer_slow_enough_is_left_as_it_is(tiny: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a.gcode", tmp_path / "b.gcode"
    assert run_cli("gcode", str(tiny), "-o", str(a), "-q", "--min-layer-time", "1").returncode == 0
    assert run_cli("gcode", str(tiny), "-o", str(b), "-q", "--min-layer-time", "0").returncode == 0

    def body(p: Path) -> list[str]:
        return [ln for ln in p.read_text().splitlines() if not ln.startswith(";")]

    assert body(a) == body(b)
    assert "; layers slowed for cooling = 0" in a.read_text()


def test_the_slowdown_stops_at_the_minimum_print_speed(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.gcode"
    args = ("--min-layer-time", "60", "--min-print-speed", "12")
    proc = run_cli("gcode", str(tiny), "-o", str(out), *args)
    assert proc.returncode == 0, proc.stderr
    assert "20 layers slowed for cooling (to 60 s, or 12 mm/s)" in proc.stderr
    prints, _ = _feeds(out)
    assert set(prints) == {12 * 60.0}  # every speed was above 12 mm/s: all at 12
    times, stats = _layer_estimates(tiny, min_layer_time=60.0, min_print_speed=12.0)
    assert np.all(times < 60.0) and stats.slowed_layers == 20


def test_the_material_design_and_command_line_set_it_in_that_order(
    tmp_path: Path, write_design
) -> None:
    text = (MATERIALS / "pla.toml").read_text()
    text = text.replace("min_layer_time = 5.0", "min_layer_time = 12.0")
    mat = tmp_path / "cool.toml"
    mat.write_text(text)
    assert load_material(str(mat)).min_layer_time == 12.0
    # a material without the keys: the defaults
    bare = tmp_path / "bare.toml"
    bare.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("min_")))
    assert load_material(str(bare)).min_layer_time is None
    d = load_design("fig1a")
    s = gcode_jobs(d, SliceOptions(material=str(bare)))[0].settings
    assert (s.min_layer_time, s.min_print_speed) == (MIN_LAYER_TIME, MIN_PRINT_SPEED)
    assert gcode_jobs(d, SliceOptions(material=str(mat)))[0].settings.min_layer_time == 12.0
    fig1a = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1a.toml").read_text()
    design = write_design(f'{fig1a}\n[print]\nmaterial = "{mat}"\nmin_layer_time = 7.0\n')
    got = gcode_jobs(load_design(design), SliceOptions())[0].settings
    assert got.min_layer_time == 7.0
    got = gcode_jobs(load_design(design), SliceOptions(min_layer_time=0.0))[0]
    assert got.settings.min_layer_time == 0.0
    assert got.gcode_settings.min_layer_time == 0.0


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--min-layer-time", "-1"], "--min-layer-time: must be a number 0..600 (seconds)"),
        (["--min-layer-time", "601"], "--min-layer-time: must be a number 0..600"),
        (["--min-print-speed", "0"], "--min-print-speed: must be a number in (0, 1000]"),
        (["--min-print-speed", "nan"], "--min-print-speed"),
    ],
)
def test_bad_cooling_options_are_refused(tmp_path: Path, args: list[str], says: str) -> None:
    out = tmp_path / "x.gcode"
    proc = run_cli("gcode", "fig1a", "-o", str(out), *args)
    assert says in assert_clean_error(proc)
    assert not out.exists()


def test_bad_cooling_in_a_design_or_material_is_refused(tmp_path: Path, write_design) -> None:
    fig1a = (Path(__file__).parents[1] / "profiles" / "designs" / "fig1a.toml").read_text()
    path = write_design(f"{fig1a}\n[print]\nmin_layer_time = 1000\n")
    proc = run_cli("gcode", str(path), "-o", str(tmp_path / "a.gcode"))
    assert "print.min_layer_time: must be ≤ 600" in assert_clean_error(proc)
    mat = tmp_path / "bad.toml"
    mat.write_text((MATERIALS / "pla.toml").read_text().replace("= 10.0 ", "= 0.5 "))
    proc = run_cli("gcode", "fig1a", "--material", str(mat), "-o", str(tmp_path / "b.gcode"))
    err = assert_clean_error(proc)
    assert "[material] min_print_speed" in err and "bad.toml" in err
    assert not (tmp_path / "a.gcode").exists() and not (tmp_path / "b.gcode").exists()


# --------------------------------------------------------------------------- fan for short layers

# a frustum of a cone, r 20 → 4 mm over 8 mm: its layers take from about 7 s to about 1.5 s
FRUSTUM = """
name = "frustum"

[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 64
radius = 20.0
heights = { start = 0.5, step = 0.5, count = 2 }

[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 64
radius = 4.0
heights = { start = 8.0, step = 1.0, count = 1 }

[hull]
kind = "convex"
"""


def _fan_material(tmp_path: Path, **keys: float) -> Path:
    """pla.toml at fan 0.3 from layer 1, with the given fan keys."""
    text = (MATERIALS / "pla.toml").read_text().replace("fan = 1.0 ", "fan = 0.3 ")
    extra = "".join(f"{k} = {v}\n" for k, v in keys.items())
    path = tmp_path / "fanned.toml"
    path.write_text(text.replace("flow = 1.0", extra + "flow = 1.0"))
    return path


def _fan_by_layer(path: Path) -> tuple[list[int], list[float]]:
    """Each layer's fan (its M106 S value in force, 0 off) and time (from ;TIME_ELAPSED:)."""
    fans, elapsed, s = [], [0.0], 0
    for line in path.read_text().splitlines():
        if line.startswith("M106"):
            s = int(parse_words(line)[1]["S"])
        elif line.startswith("M107"):
            s = 0
        elif line.startswith(";TIME_ELAPSED:"):
            fans.append(s)
            elapsed.append(float(line.split(":")[1]))
    return fans, list(np.diff(elapsed))


def test_short_layers_get_more_fan_in_proportion(tmp_path: Path, write_design) -> None:
    from fabpore.gcode import fan_duty

    design = write_design(FRUSTUM, "frustum.toml")
    mat = _fan_material(tmp_path, fan_max=0.9, fan_below_layer_time=30.0)
    out = tmp_path / "f.gcode"
    proc = run_cli(
        "gcode", str(design), "--material", str(mat), "--min-layer-time", "0", "-o", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "; fan_below_layer_time = 30" in text and "; fan_max = 0.9" in text
    fans, times = _fan_by_layer(out)
    assert fans[0] == 0  # fan_from_layer = 1
    times_up = np.array(times[1:])
    assert times_up.max() > 2 * times_up.min()  # the layers do shorten
    want = [round(255 * fan_duty(t, 0.3, 0.9, 30.0, 0.0)) for t in times_up]
    # the writer's layer time to the comment's 0.01 s: the same S but at a rounding edge
    assert np.abs(np.array(fans[1:]) - want).max() <= 1
    assert fans[-1] > fans[1] > round(255 * 0.3)  # shorter layers up the cone: more fan
    layers = int(text.split("; layers with more fan = ")[1].split()[0])
    assert layers == sum(s > round(255 * 0.3) for s in fans)


def test_layers_under_the_minimum_layer_time_get_the_full_short_layer_fan(
    tmp_path: Path, write_design
) -> None:
    design = write_design(FRUSTUM, "frustum.toml")
    mat = _fan_material(tmp_path, fan_max=0.9, fan_below_layer_time=20.0)
    out = tmp_path / "f.gcode"
    proc = run_cli(
        "gcode", str(design), "--material", str(mat), "--min-layer-time", "10", "-o", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    fans, times = _fan_by_layer(out)
    # every layer but the first (12 s) is under 10 s, and slowed (to 10 s, or as far as the
    # minimum print speed lets the smallest go); its fan goes by its time before that
    assert min(times[1:]) > 5.0 and max(times[1:]) < 10.02
    assert set(fans[1:]) == {round(255 * 0.9)}


def test_without_fan_below_layer_time_the_fan_stays_put(tmp_path: Path, write_design) -> None:
    design = write_design(FRUSTUM, "frustum.toml")
    for keys in ({}, {"fan_max": 0.9}, {"fan_below_layer_time": 30.0}):
        mat = _fan_material(tmp_path, **keys)
        out = tmp_path / "f.gcode"
        proc = run_cli("gcode", str(design), "--material", str(mat), "-o", str(out))
        assert proc.returncode == 0, proc.stderr
        text = out.read_text()
        # one M106 (and the end G-code's M107)
        assert [ln for ln in text.splitlines() if ln.startswith("M106")] == [
            f"M106 S{round(255 * 0.3)}"
        ]
        assert "layers with more fan" not in text or keys == {"fan_below_layer_time": 30.0}


def test_a_short_layer_fan_below_the_regular_one_is_refused(tmp_path: Path) -> None:
    mat = _fan_material(tmp_path, fan_max=0.2)
    out = tmp_path / "x.gcode"
    proc = run_cli("gcode", "fig1a", "--material", str(mat), "-o", str(out))
    err = assert_clean_error(proc)
    assert "[material] fan_max" in err and "below fan 0.3" in err
    assert not out.exists()


def test_a_layer_no_faster_than_the_minimum_speed_is_not_counted_as_slowed(
    tiny: Path, tmp_path: Path
) -> None:
    # every move already at or below 1000 mm/s: nothing can be slowed, nothing is claimed
    plain, capped = tmp_path / "p.gcode", tmp_path / "c.gcode"
    assert (
        run_cli("gcode", str(tiny), "-o", str(plain), "-q", "--min-layer-time", "0").returncode == 0
    )
    args = ("--min-layer-time", "600", "--min-print-speed", "1000")
    proc = run_cli("gcode", str(tiny), "-o", str(capped), *args)
    assert proc.returncode == 0, proc.stderr
    assert "slowed" not in proc.stderr
    assert "; layers slowed for cooling = 0" in capped.read_text()

    def moves(p: Path) -> list[str]:
        return [ln for ln in p.read_text().splitlines() if not ln.startswith(";")]

    assert moves(capped) == moves(plain)
