"""Object labels: a ``--realizations`` job's beads are labelled per object and layer, as
PrusaSlicer labels them for OctoPrint's Cancel Objects."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from fabpore import load_design
from fabpore.gcodeio import parse_words
from fabpore.pipeline import SliceOptions, gcode_jobs


def _labelled(path: Path) -> tuple[list[tuple[int, str | None, str, float, float]], list[list]]:
    """Every extruding XY move (layer, its object or None, ;TYPE:, x, y), and each layer's
    labelled objects in order."""
    moves, per_layer = [], []
    layer, obj, kind = -1, None, ""
    x = y = float("nan")
    e_last = 0.0
    for line in path.read_text().splitlines():
        if line.startswith(";LAYER:"):
            assert obj is None, f"layer {layer} ends inside {obj}"
            layer = int(line[7:])
            per_layer.append([])
        elif line.startswith(";TYPE:"):
            kind = line[6:]
        elif line.startswith("; printing object "):
            assert obj is None, line
            obj = line[len("; printing object ") :]
            per_layer[-1].append(obj)
        elif line.startswith("; stop printing object "):
            assert obj == line[len("; stop printing object ") :], line
            obj = None
        cmd, w = parse_words(line)
        if cmd not in ("G0", "G1"):
            continue
        nx, ny = w.get("X", x), w.get("Y", y)
        if cmd == "G1" and "E" in w and ("X" in w or "Y" in w) and w["E"] > e_last:
            moves.append((layer, obj, kind, nx, ny))
        if "E" in w:
            e_last = w["E"]
        x, y = nx, ny
    assert obj is None
    return moves, per_layer


def test_each_realization_is_an_object_in_every_layer(tmp_path: Path) -> None:
    job = gcode_jobs(load_design("fig1a"), SliceOptions(realizations="0:3", skirt=1, brim=3.0))[0]
    objects = job.gcode_settings.objects
    assert [o[0] for o in objects] == ["fig1a-r0", "fig1a-r1", "fig1a-r2"]
    out = tmp_path / "r.gcode"
    job.write(out, workers=1)
    moves, per_layer = _labelled(out)
    boxes = {name: box for name, *box in objects}
    # every extruding move inside its object's label and footprint, but the skirt's and the
    # brim's (the first layer's first island, round them all: outside every label)
    for layer, obj, kind, x, y in moves:
        if kind in ("skirt", "brim"):
            assert obj is None
            continue
        assert obj is not None, (layer, kind, x, y)
        x0, y0, x1, y1 = boxes[obj]
        assert x0 <= x <= x1 and y0 <= y <= y1, (obj, x, y)
    # each layer labels each object once (a prism's sections: one island each)
    assert len(per_layer) == job.layers
    assert all(sorted(objs) == sorted(boxes) for objs in per_layer)
    # the footprints are apart: no bead could be taken for another object's
    b = np.array(list(boxes.values()))
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            apart = b[i, 2] < b[j, 0] or b[j, 2] < b[i, 0] or b[i, 3] < b[j, 1] or b[j, 3] < b[i, 1]
            assert apart
    # the labels are comments: the same commands as without them
    plain = tmp_path / "p.gcode"
    job.gcode_settings = dataclasses.replace(job.gcode_settings, objects=())
    job.write(plain, workers=1)

    def commands(p: Path) -> list[str]:
        return [ln for ln in p.read_text().splitlines() if not ln.startswith(";")]

    assert commands(out) == commands(plain)
    assert "printing object" not in plain.read_text()


def test_a_cascades_realizations_are_objects_whole_or_part_by_part() -> None:
    d = load_design("fig6")
    nested = gcode_jobs(d, SliceOptions(realizations="2:4", nested=True))[0]
    assert [o[0] for o in nested.gcode_settings.objects] == ["fig6-r2", "fig6-r3"]
    apart = gcode_jobs(d, SliceOptions(realizations="2:3"))[0]
    names = [o[0] for o in apart.gcode_settings.objects]
    assert names == ["fig6-1-r2", "fig6-2-r2", "fig6-3-r2"]


def test_a_single_part_has_no_labels(tmp_path: Path) -> None:
    (job,) = gcode_jobs(load_design("fig1a"), SliceOptions())
    assert job.gcode_settings.objects == ()
    out = tmp_path / "a.gcode"
    job.write(out, workers=1)
    assert "printing object" not in out.read_text()


def test_gcode_json_lists_a_batch_s_objects(tmp_path: Path, capsys) -> None:
    import json

    from fabpore.cli import main

    rc = main(["gcode", "fig1a", "--realizations", "0:2", "-o", str(tmp_path / "b.gcode")])
    assert rc == 0
    capsys.readouterr()
    assert main(["gcode", "fig1a", "--realizations", "0:2", "-o", str(tmp_path / "b.gcode"),
                 "--json", "-q"]) == 0  # fmt: skip
    (part,) = json.loads(capsys.readouterr().out)["parts"]
    job = gcode_jobs(load_design("fig1a"), SliceOptions(realizations="0:2"))[0]
    assert part["objects"] == [
        {"name": n, "footprint": [round(v, 3) for v in box]}
        for n, *box in job.gcode_settings.objects
    ]
    assert main(["gcode", "fig1a", "-o", str(tmp_path / "a.gcode"), "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["parts"][0]["objects"] == []
