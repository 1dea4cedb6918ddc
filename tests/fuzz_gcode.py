"""Random designs × random slicing options through ``fabpore gcode``'s library path.

Not a test (pytest does not collect it): a robustness sweep to run by hand, e.g. after a change
to the slicer or the toolpath stage::

    python tests/fuzz_gcode.py 0 200      # cases 0 … 199: the first case, then how many

Each case ``i`` draws (from ``random.Random(i)``, so a failure is reproducible by its number) a
circle or polygon cloud — deterministic or stochastic radii and offsets, 3–12 layers 0.5–5 mm
apart, sometimes jittered heights and a two-part cascade — a convex or concave hull (α auto or
scaled), and slicing options (printer, layer height, line width, perimeters, infill, solid
layers, seam, slicer, nested, pauses, 1 or 2 workers); builds the jobs, writes the G-code,
reads it back and checks every line as ``print-now`` does before it streams a file.
A fabpore error (a refused design) is fine; anything else is printed with its design and
counted. Prints one line per case and the number of failures (the exit code).
"""

from __future__ import annotations

import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

from fabpore.design import load_design
from fabpore.errors import FabporeError
from fabpore.gcodeio import read_gcode
from fabpore.host.job import Limits, open_gcode
from fabpore.pipeline import SliceOptions, gcode_jobs
from fabpore.printspec import Pause
from fabpore.safety import CommandChecker


def design_text(rng: random.Random) -> str:
    """A random design file."""
    shape = rng.choice(["circle", "circle", "polygon"])
    n = rng.choice([12, 30, 50, 80, 150])
    count = rng.choice([3, 5, 8, 12])
    step = rng.choice([0.5, 1.0, 2.5, 5.0])
    t = ['name = "fz"', f"seed = {rng.randrange(10**6)}", "", "[[cloud]]", f'shape = "{shape}"']
    t.append("center = [100.0, 100.0]")
    if shape == "circle":
        t.append(f"n = {n}")
        a = rng.uniform(5, 30)
        b = a + rng.choice([0.5, 1, 4, 10, 20])
        t.append(
            "radius = "
            + rng.choice(
                [
                    f'{{ process = "uniform", a = {a:.2f}, b = {b:.2f} }}',
                    f'{{ process = "normal", mu = {a + 5:.2f}, sigma = {rng.uniform(0.2, 4):.2f} }}',
                    f"{a:.2f}",
                ]
            )
        )
    else:
        t += [f"n = {max(3, n // 10)}", "vertices = [[80, 80], [125, 82], [100, 120]]"]
        if rng.random() < 0.7:
            sigma = rng.uniform(0.2, 3)
            t.append(f'offset = {{ process = "normal", mu = 0.0, sigma = {sigma:.2f} }}')
    t.append(f"heights = {{ start = {step}, step = {step}, count = {count} }}")
    if rng.random() < 0.3:
        j = step * 0.2
        t.append(f'height_jitter = {{ process = "uniform", a = -{j:.3f}, b = {j:.3f} }}')
    if shape == "circle" and rng.random() < 0.3:
        lo, w1, w2 = rng.uniform(8, 20), rng.uniform(0.5, 4), rng.uniform(0.5, 3)
        t += [
            "",
            "[cascade]",
            f"intervals = [[{lo + w2:.2f}, {lo + w2 + w1:.2f}], [{lo:.2f}, {lo + w2:.2f}]]",
            f"clearance = {rng.choice([0.2, 0.3, 0.5])}",
        ]
    kind = rng.choice(["concave", "concave", "convex"])
    t += ["", "[hull]", f'kind = "{kind}"']
    if kind == "concave":
        t.append(
            rng.choice(
                [
                    'alpha = "auto"',
                    "alpha = { scale = 0.8 }",
                    "alpha = { scale = 1.5 }",
                    "alpha = { scale = 3 }",
                ]
            )
        )
    return "\n".join(t) + "\n"


def options(rng: random.Random, height: float) -> SliceOptions:
    """Random slicing options (pauses up to just below *height*, the cloud's top)."""
    pauses = None
    if rng.random() < 0.3:
        pauses = tuple(
            Pause(round(rng.uniform(0.3, 0.95 * height), 2))
            if rng.random() < 0.7
            else Pause(None, "", rng.randrange(1, max(2, int(height / 0.3))))
            for _ in range(rng.choice([1, 2]))
        )
    return SliceOptions(
        printer=rng.choice(["generic-marlin", "creality-ender3", "prusa-mk3s"]),
        pause_at=pauses,
        layer_height=rng.choice([0.1, 0.2, 0.3]),
        line_width=rng.choice([0.4, 0.45, 0.6]),
        perimeters=rng.choice([1, 2, 3, 5]),
        infill=rng.choice([0.0, 0.0, 0.15, 0.5, 1.0]),
        top_layers=rng.choice([0, 0, 2, 4]),
        bottom_layers=rng.choice([0, 0, 2, 4]),
        seam=rng.choice(["aligned", "nearest", "random", "rear"]),
        infill_angle=rng.choice([None, 0.0, 30.0]),
        slicer=rng.choice(["solid", "solid", "layers"]),
        nested=rng.random() < 0.3,
    )


def main(start: int, count: int) -> int:
    out = Path(tempfile.mkdtemp(prefix="fabpore-fuzz-"))
    fails = 0
    for i in range(start, start + count):
        rng = random.Random(i)
        text = design_text(rng)
        top = float(text.split("start = ")[1].split(",")[0]) * int(
            text.split("count = ")[1].split(" ")[0]
        )
        opts = options(rng, top)
        path = out / f"d{i}.toml"
        path.write_text(text)
        t = time.perf_counter()
        try:
            for k, job in enumerate(gcode_jobs(load_design(path), opts)):
                gcode = out / f"d{i}-{k}.gcode"
                stats = job.write(gcode, workers=rng.choice([1, 2]))
                g = read_gcode(gcode)
                if g.bad_lines or len(g.layers) != stats.layers:
                    raise AssertionError(f"{gcode} does not read back: {g.bad_lines[:3]}")
                if stats.pauses != len(job.gcode_settings.pauses):
                    raise AssertionError(f"{gcode}: {stats.pauses} pauses written")
                # every line as print-now checks it before it streams the file
                limits = Limits.from_printer(job.printer)
                open_gcode(gcode, check=CommandChecker(limits).check, limits=limits)
            status = "ok"
        except FabporeError as e:
            status = f"refused: {e}"
        except Exception as e:
            fails += 1
            status = "FAILED " + "".join(traceback.format_exception_only(e)).strip()
            (out / f"d{i}.traceback").write_text(traceback.format_exc())
        print(f"{i} {time.perf_counter() - t:.1f}s {status}", flush=True)
        if status.startswith("FAILED"):
            print(opts, text, sep="\n", flush=True)
    print(f"failures: {fails} (files in {out})")
    return fails


if __name__ == "__main__":
    sys.exit(
        min(
            main(
                int(sys.argv[1]) if len(sys.argv) > 1 else 0,
                int(sys.argv[2]) if len(sys.argv) > 2 else 50,
            ),
            1,
        )
    )
