"""fabpore's direct slicing against the STL + slicer workflow (PrusaSlicer, CuraEngine).

Run: ``python benchmarks/bench_slicing.py [--rounds 5] [--designs fig3a,big50k] [--keep DIR]
[--solid N] [--infill D] [--cura-set KEY=VALUE ...]``.

Needs ``apt-get install -y prusa-slicer cura-engine cura`` (CuraEngine's ``fdmprinter.def.json``
comes in Debian's ``cura`` package, under ``/usr/share/cura/resources``; or set
``CURA_ENGINE_SEARCH_PATH``). Prints a Markdown table.

Every cell is a whole process, timed wall-clock (median of the rounds; rounds are interleaved,
so every tool sees the same background load), with the same settings: 0.2 mm layers (first layer
0.2), 2 perimeters, no infill, no solid top/bottom layers (fabpore's default: pores stay open;
``--solid N`` and ``--infill D`` set both for every tool, rectilinear/lines infill), no skirt,
0.4 mm nozzle, 1.75 mm filament, 210/60 °C:

1. ``fabpore gcode DESIGN`` — the whole pipeline, design to G-code file;
2. ``fabpore model DESIGN -o part.stl`` followed by a slicer on ``part.stl`` (the user's
   workflow without fabpore's slicer): the model time plus the slicer time of the same round;
3. the slicers alone on ``part.stl``;
4. in-process: fabpore's slicing stage alone (solid → layer polygons, ``slice_solid``).

The header gives the CPU time of a fixed pure-Python loop before and after the rounds
(:func:`python_speed`): compare runs on machines whose loop times agree. Within a round,
``fabpore gcode`` runs right before ``fabpore model`` + CuraEngine (+ PrusaSlicer) in even
rounds and right after ``model`` + CuraEngine in odd ones, so that a machine whose speed
drifts within minutes gives each round's ratio from runs seconds apart; the summary gives
those per-round ratios (median, min–max) next to the ratio of the medians. On Linux each
row also gives the CPU time the hypervisor took from the machine during the runs
(:func:`host_steal`): a shared VM's slow spells are mostly that.

A cascade (fig6) has one STL and one G-code file per part; the slicers run once per part and
their times are summed. Filament is the E fed by extruding moves, read back with
:mod:`fabpore.gcodeio` (the same reader for all three).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUILTIN = ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6")

BIG50K = """# 50k points: 500 points × 100 layers 0.5 mm apart, r ~ U[20, 40]
name = "big50k"
seed = {seed}

[[cloud]]
shape = "circle"
center = [100.0, 100.0]
n = 500
radius = { process = "uniform", a = 20.0, b = 40.0 }
heights = { start = 0.5, step = 0.5, count = 100 }
"""

PRUSA = [
    "prusa-slicer", "--loglevel", "1", "--export-gcode", "--gcode-flavor", "marlin2",
    "--layer-height", "0.2", "--first-layer-height", "0.2", "--perimeters", "2",
    "--top-solid-layers", "0", "--bottom-solid-layers", "0", "--fill-density", "0%",
    "--skirts", "0", "--nozzle-diameter", "0.4", "--filament-diameter", "1.75",
    "--temperature", "210", "--first-layer-temperature", "210", "--bed-temperature", "60",
    "--first-layer-bed-temperature", "60", "--bed-shape", "0x0,220x0,220x220,0x220",
]  # fmt: skip

CURA_SETTINGS = {
    "machine_width": "220", "machine_depth": "220", "machine_height": "250",
    "machine_heated_bed": "true", "machine_gcode_flavor": "RepRap (Marlin/Sprinter)",
    "layer_height": "0.2", "layer_height_0": "0.2", "wall_line_count": "2",
    "top_layers": "0", "bottom_layers": "0", "initial_bottom_layers": "0",
    "infill_sparse_density": "0", "infill_line_distance": "0",
    "material_print_temperature": "210", "material_print_temperature_layer_0": "210",
    "material_initial_print_temperature": "210", "material_final_print_temperature": "210",
    "material_bed_temperature": "60", "material_bed_temperature_layer_0": "60",
    "adhesion_type": "none",
}  # fmt: skip
CURA_EXTRUDER = {"machine_nozzle_size": "0.4", "material_diameter": "1.75"}


def cura_command(
    stl: Path,
    out: Path,
    defs: Path,
    *,
    solid: int = 0,
    infill: float = 0.0,
    extra: dict[str, str] | None = None,
) -> list[str]:
    """CuraEngine slicing *stl* into *out*: :data:`CURA_SETTINGS`, then *extra* (``-s``)."""
    cmd = ["CuraEngine", "slice", "-j", str(defs / "definitions" / "fdmprinter.def.json")]
    settings = dict(CURA_SETTINGS)
    if solid:
        settings.update(
            top_layers=str(solid), bottom_layers=str(solid), initial_bottom_layers=str(solid)
        )
    if infill > 0:  # lines, as fabpore's; the distance given: CuraEngine alone does not
        # evaluate the definitions' formulas (Cura's front end does), so it would keep the
        # default 2 mm whatever the density
        width = float(CURA_EXTRUDER["machine_nozzle_size"])  # Cura's default line width
        settings.update(
            infill_sparse_density=f"{100 * infill:g}",
            infill_pattern="lines",
            infill_line_distance=f"{width / infill:g}",
        )
    settings.update(extra or {})
    for k, v in settings.items():
        cmd += ["-s", f"{k}={v}"]
    cmd += ["-e0"]
    for k, v in CURA_EXTRUDER.items():
        cmd += ["-s", f"{k}={v}"]
    return [*cmd, "-l", str(stl), "-o", str(out)]


def find_cura_defs() -> Path | None:
    for root in (os.environ.get("CURA_DEFS"), "/usr/share/cura/resources"):
        if root and (Path(root) / "definitions" / "fdmprinter.def.json").is_file():
            return Path(root)
    return None


def host_steal() -> float:
    """CPU seconds the hypervisor has taken from this machine's CPUs so far (NaN if unknown).

    Linux's ``/proc/stat`` (the ``cpu`` line's eighth number, in clock ticks, all CPUs
    summed). On a shared VM the host's other guests take time from ours: a run with two busy
    processes (fabpore's planning) loses more of it than one with a single busy thread (most
    of CuraEngine's export), so the ratios move with it.
    """
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError, AttributeError):
        return math.nan


#: Seconds stolen by the host during each timed process, in the order :func:`timed` ran them.
STEAL: list[float] = []


def timed(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """Wall seconds of one process (and its host steal, appended to :data:`STEAL`)."""
    s0 = host_steal()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    STEAL.append(host_steal() - s0)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return dt


def gcode_facts(paths: list[Path]) -> tuple[float, float, int]:
    """(MB, filament mm, layers of the first file) over the files of one result."""
    from fabpore.gcodeio import read_gcode

    size = sum(p.stat().st_size for p in paths) / 1e6
    filament, layers = 0.0, 0
    for i, p in enumerate(paths):
        g = read_gcode(p, paths=False)
        filament += g.extruded
        if i == 0:
            layers = len(g.layers)
    return size, filament, layers


def slicing_stage_time(design: str, repeat: int) -> tuple[float, int]:
    """fabpore's solid → layer polygons alone, in process (median s, layers)."""
    import numpy as np

    import fabpore
    from fabpore import model
    from fabpore.slicer import layer_levels, slice_solid

    solids = model.build_solids(fabpore.load_design(design))
    times = []
    layers = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        layers = 0
        for s in solids:
            b = np.asarray(s.bounds)
            _, mids = layer_levels(b[0, 2], b[1, 2], layer_height=0.2)
            slice_solid(s, mids)
            layers += len(mids)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), layers


def python_speed() -> float:
    """CPU seconds this machine takes for a fixed pure-Python loop (``sum(range(3e7))``).

    Printed before and after the rounds: machines of one kind differ (0.55 s on one of this
    project's VMs, 1.4–1.9 s on another), and fabpore's run is Python driving C in small calls
    where the slicers are C++, so the ratios move with it.
    """
    t = time.process_time()
    sum(range(3 * 10**7))
    return time.process_time() - t


def precompile() -> None:
    """Byte-compile fabpore's modules, as ``pip install`` does for a user.

    An editable install under ``PYTHONDONTWRITEBYTECODE=1`` (this project's machine) would
    otherwise compile every module at every start (≈ 0.2 s for ``fabpore gcode``), which no
    installed copy pays. Both fabpore commands of the table profit alike.
    """
    import compileall

    import fabpore

    for folder in fabpore.__path__:
        compileall.compile_dir(folder, quiet=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--designs", default=",".join([*BUILTIN, "big50k", "big50k-s1"]))
    ap.add_argument("--keep", type=Path, help="keep the outputs in this folder")
    ap.add_argument(
        "--solid", type=int, default=0, help="solid top and bottom layers, each (default 0)"
    )
    ap.add_argument(
        "--infill", type=float, default=0.0, help="sparse infill density 0..1 (default 0)"
    )
    ap.add_argument(
        "--cura-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="one more CuraEngine setting (repeatable), e.g. retraction_combing=off",
    )
    ap.add_argument(
        "--travel",
        choices=("straight", "comb"),
        default="straight",
        help="fabpore gcode's --travel (comb: as CuraEngine's default combing)",
    )
    args = ap.parse_args()
    cura_extra = dict(kv.split("=", 1) for kv in args.cura_set)
    designs = args.designs.split(",")
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_slicing."))
    work.mkdir(parents=True, exist_ok=True)
    (work / "big50k.toml").write_text(BIG50K.replace("{seed}", "0"))
    seed1 = BIG50K.replace("{seed}", "1").replace('"big50k"', '"big50k-s1"')
    (work / "big50k-s1.toml").write_text(seed1)
    py = [sys.executable, "-m", "fabpore"]
    precompile()
    speed_before = python_speed()
    defs = find_cura_defs()
    have_prusa = shutil.which("prusa-slicer") is not None
    have_cura = shutil.which("CuraEngine") is not None and defs is not None
    env = dict(os.environ)
    if defs is not None:
        env["CURA_ENGINE_SEARCH_PATH"] = f"{defs / 'definitions'}:{defs / 'extruders'}"

    def src(d: str) -> str:
        return str(work / f"{d}.toml") if d.startswith("big") else d

    slice_flags = ["--layer-height", "0.2", "--perimeters", "2", "--infill", f"{args.infill:g}"]
    slice_flags += ["--top-layers", str(args.solid), "--bottom-layers", str(args.solid), "-q"]
    slice_flags += ["--travel", args.travel]
    prusa = [*PRUSA]
    for flag, value in (
        ("--top-solid-layers", str(args.solid)),
        ("--bottom-solid-layers", str(args.solid)),
        ("--fill-density", f"{100 * args.infill:g}%"),
    ):
        prusa[prusa.index(flag) + 1] = value
    if args.infill > 0:
        prusa += ["--fill-pattern", "rectilinear"]
    times: dict[tuple[str, str], list[float]] = {}
    outputs: dict[tuple[str, str], list[Path]] = {}
    failed: dict[tuple[str, str], str] = {}
    steals: dict[tuple[str, str], list[float]] = {}  # host steal during each timed run
    for r in range(args.rounds):
        for d in designs:
            dd = work / d
            dd.mkdir(exist_ok=True)

            def fabpore_gcode(d: str = d, dd: Path = dd) -> None:
                out = dd / "fabpore.gcode"
                if (d, "fabpore gcode") in failed:
                    return
                try:
                    t = timed([*py, "gcode", src(d), "-o", str(out), *slice_flags])
                    times.setdefault((d, "fabpore gcode"), []).append(t)
                    steals.setdefault((d, "fabpore gcode"), []).append(STEAL[-1])
                    outputs[(d, "fabpore gcode")] = sorted(dd.glob("fabpore*.gcode"))
                except RuntimeError as e:
                    failed[(d, "fabpore gcode")] = str(e).strip().splitlines()[-1][:300]

            def model(d: str = d, dd: Path = dd) -> None:
                for old in dd.glob("part*.stl"):
                    old.unlink()
                t_model = timed([*py, "model", src(d), "-o", str(dd / "part.stl"), "-q"])
                times.setdefault((d, "fabpore model (STL)"), []).append(t_model)
                steals.setdefault((d, "fabpore model (STL)"), []).append(STEAL[-1])

            def slicer(name: str, d: str = d, dd: Path = dd) -> None:
                t_sl = 0.0
                outs = []
                ran = len(STEAL)
                for stl in sorted(dd.glob("part*.stl")):
                    g = dd / f"{name.split()[0].lower()}-{stl.stem}.gcode"
                    if name.startswith("Prusa"):
                        t_sl += timed([*prusa, "--output", str(g), str(stl)])
                    else:
                        assert defs is not None  # have_cura
                        cmd = cura_command(
                            stl, g, defs, solid=args.solid, infill=args.infill, extra=cura_extra
                        )
                        t_sl += timed(cmd, env=env)
                    outs.append(g)
                times.setdefault((d, name), []).append(t_sl)
                st_sl = sum(STEAL[ran:])
                steals.setdefault((d, name), []).append(st_sl)
                t_model = times[(d, "fabpore model (STL)")][-1]
                times.setdefault((d, f"model + {name}"), []).append(t_model + t_sl)
                st_model = steals[(d, "fabpore model (STL)")][-1]
                steals.setdefault((d, f"model + {name}"), []).append(st_model + st_sl)
                outputs[(d, name)] = outs

            # This machine's speed drifts within minutes: fabpore gcode runs right before
            # `fabpore model` + CuraEngine (the fastest workflow) in even rounds and right after
            # them in odd ones, PrusaSlicer last, so that drift cancels in the medians and each
            # round's ratio compares runs seconds apart.
            steps = [model]
            if have_cura:
                steps.append(lambda: slicer("CuraEngine 4.13"))
            steps.insert(0 if r % 2 == 0 else len(steps), fabpore_gcode)
            if have_prusa:
                steps.append(lambda: slicer("PrusaSlicer 2.5"))
            for step in steps:
                step()
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)

    import numpy as np

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.python_implementation()} {platform.python_version()}, "
        f"numpy {np.__version__}; {args.rounds} interleaved rounds; solid layers "
        f"{args.solid} + {args.solid}, infill {args.infill:g}; outputs in {work}; "
        f"fixed Python loop {speed_before:.2f} s CPU before, {python_speed():.2f} s after"
        + (f"; CuraEngine also -s {' -s '.join(args.cura_set)}" if args.cura_set else "")
        + f"; fabpore gcode --travel {args.travel}"
    )
    print()
    print(
        "| design | tool | median s | min s | host steal s (median) | G-code MB | filament mm "
        "| layers |"
    )
    print("|---|---|---|---|---|---|---|---|")
    summary = []
    for d in designs:
        for tool in (
            "fabpore gcode",
            "fabpore model (STL)",
            "PrusaSlicer 2.5",
            "CuraEngine 4.13",
            "model + PrusaSlicer 2.5",
            "model + CuraEngine 4.13",
        ):
            ts = times.get((d, tool))
            if not ts:
                continue
            if outputs.get((d, tool)):
                mb, fil, layers = gcode_facts(outputs[(d, tool)])
                facts = f"{mb:.2f} | {fil:,.0f} | {layers}"
            else:
                facts = "– | – | –"
            st = statistics.median(steals.get((d, tool)) or [math.nan])
            print(
                f"| {d} | {tool} | {statistics.median(ts):.2f} | {min(ts):.2f} | {st:.2f} "
                f"| {facts} |"
            )
        if (d, "fabpore gcode") in failed:
            print(f"| {d} | fabpore gcode | failed: {failed[(d, 'fabpore gcode')]} | | | | | |")
            continue
        fab = statistics.median(times[(d, "fabpore gcode")])
        flows = [
            statistics.median(times[(d, k)])
            for k in ("model + PrusaSlicer 2.5", "model + CuraEngine 4.13")
            if (d, k) in times
        ]
        cura_t = times.get((d, "CuraEngine 4.13"))
        cura = statistics.median(cura_t) if cura_t else None
        stage, layers = slicing_stage_time(src(d), 3)
        # each round's fastest workflow over its fabpore gcode run
        per_round = [
            min(times[(d, k)][i] for k in ("model + PrusaSlicer 2.5", "model + CuraEngine 4.13")
                if (d, k) in times) / f
            for i, f in enumerate(times[(d, "fabpore gcode")])
        ] if flows else []  # fmt: skip
        summary.append((d, fab, min(flows) if flows else None, cura, stage, layers, per_round))
    print()
    print(
        "| design | fabpore gcode s | fastest workflow s | workflow / fabpore | "
        "per round: median (min–max) | slicing stage s (layers) | CuraEngine alone s | "
        "Cura / stage |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for d, fab, flow, cura, stage, layers, per_round in summary:
        ratio = f"{flow / fab:.2f}×" if flow else "–"
        rounds = (
            f"{statistics.median(per_round):.2f}× ({min(per_round):.2f}–{max(per_round):.2f})"
            if per_round
            else "–"
        )
        cr = f"{cura / stage:.1f}×" if cura else "–"
        print(
            f"| {d} | {fab:.2f} | {flow:.2f} | {ratio} | {rounds} | {stage:.3f} ({layers}) | "
            f"{cura:.2f} | {cr} |"
            if flow and cura
            else f"| {d} | {fab:.2f} | – | {ratio} | {rounds} | {stage:.3f} ({layers}) | – | {cr} |"
        )


if __name__ == "__main__":
    main()
