"""Printer and material profiles: built-ins load; bad files are refused naming file, table, key."""

from __future__ import annotations

from pathlib import Path

import pytest

from fabpore import resources
from fabpore.errors import ProfileError
from fabpore.profiles import (
    TEMPLATE_VARIABLES,
    effective_retraction,
    load_material,
    load_printer,
    render_template,
)

PRINTERS = ("generic-marlin", "prusa-mk3s", "creality-ender3")
MATERIALS = ("pla", "petg")


@pytest.mark.parametrize("name", PRINTERS)
def test_builtin_printers_load(name: str) -> None:
    p = load_printer(name)
    assert p.name == name
    assert all(v > 0 for v in p.build_volume)
    assert p.max_hotend_temp > 200
    env = dict.fromkeys(TEMPLATE_VARIABLES, 1.0)
    assert render_template(p.start_gcode, env)
    assert render_template(p.end_gcode, env)


@pytest.mark.parametrize("name", MATERIALS)
def test_builtin_materials_load(name: str) -> None:
    m = load_material(name)
    assert m.name == name and 150 < m.hotend_temp < 300


@pytest.mark.parametrize("kind", ["printers", "materials"])
def test_every_profile_has_a_summary_line(kind: str) -> None:
    names = resources.builtin_names(kind)
    assert set(PRINTERS if kind == "printers" else MATERIALS) <= set(names)
    for name in names:
        first = (resources.profiles_root() / kind / f"{name}.toml").read_text().splitlines()[0]
        assert first.startswith("# ") and len(first) > 10


def test_known_profile_values() -> None:
    mk3s = load_printer("prusa-mk3s")
    assert mk3s.relative_e and mk3s.build_volume == (250.0, 210.0, 210.0)
    assert not load_printer("generic-marlin").relative_e
    assert not any(load_printer(name).cancel_objects for name in PRINTERS)  # Marlin's default
    r = effective_retraction(load_printer("creality-ender3"), load_material("petg"))
    assert r.length == 5.0 and r.speed == 30.0  # PETG overrides only the speed


def _copy(tmp_path: Path, name: str, kind: str = "printers") -> tuple[Path, str]:
    text = (resources.profiles_root() / kind / f"{name}.toml").read_text()
    return tmp_path / f"my-{name}.toml", text


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda t: t.replace("baud = 115200", "baud = 115200\nbauds = 3"), "[printer] bauds"),
        (lambda t: t.replace("nozzle_diameter = 0.4\n", ""), "[printer] nozzle_diameter"),
        (lambda t: t.replace("max_bed_temp = 110.0", "max_bed_temp = 900.0"), "max_bed_temp"),
        (lambda t: t.replace('seam = "aligned"', 'seam = "left"'), "[defaults] seam"),
        (lambda t: t.replace("perimeters = 2", "perimeters = 2.5"), "[defaults] perimeters"),
        (lambda t: t.replace("relative_e = false", 'relative_e = "no"'), "relative_e"),
        (
            lambda t: t.replace("baud = 115200", "baud = 115200\ncancel_objects = 1"),
            "[printer] cancel_objects: expected true",
        ),
        (lambda t: t.replace("[motion]", "[motoin]"), "[motoin]"),
        (lambda t: t.replace("G28\n", "G28 {bed_temperature}\n"), "[gcode] start"),
        (lambda t: t.replace("G28\n", "G28 {__import__('os')}\n"), "[gcode] start"),
        (lambda t: t.replace("line_width = 0.45", "line_width = 2.0"), "[defaults] line_width"),
        (lambda t: t + "\n[printer\n", "not valid TOML"),
    ],
)
def test_bad_printer_profiles_are_refused(tmp_path: Path, edit, expect: str) -> None:
    path, text = _copy(tmp_path, "generic-marlin")
    path.write_text(edit(text))
    with pytest.raises(ProfileError) as e:
        load_printer(path)
    assert str(path) in str(e.value)
    assert expect in str(e.value)


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda t: t.replace("fan = 1.0", "fan = 1.5"), "[material] fan"),
        (lambda t: t.replace("flow = 1.0", "flow = 1.0\ncolour = 'red'"), "[material] colour"),
        (lambda t: t.replace("bed_temp = 60.0\n", "", 1), "[material] bed_temp"),
        (lambda t: t + "\n[retraction]\nlength = -1\n", "[retraction] length"),
        (lambda t: t + "\n[retraction]\nlift = 1\n", "[retraction] lift"),
    ],
)
def test_bad_material_profiles_are_refused(tmp_path: Path, edit, expect: str) -> None:
    path, text = _copy(tmp_path, "pla", "materials")
    path.write_text(edit(text))
    with pytest.raises(ProfileError) as e:
        load_material(path)
    assert str(path) in str(e.value) and expect in str(e.value)


def test_unknown_profile_name() -> None:
    with pytest.raises(ProfileError, match="generic-marlin"):
        load_printer("no-such-printer")


@pytest.mark.parametrize(
    ("text", "lines"),
    [
        ("M104 S{hotend_temp}", ["M104 S210"]),
        ("G1 Z{min(print_max_z + 50, max_z)}", ["G1 Z60.2"]),
        ("G1 Y{0.8 * bed_y}\n\n  M84  ", ["G1 Y176", "M84"]),
        ("; {{literal}}", ["; {literal}"]),
        ("G1 Z{-layer_height / 2}", ["G1 Z-0.1"]),
    ],
)
def test_templates(text: str, lines: list[str]) -> None:
    env = dict.fromkeys(TEMPLATE_VARIABLES, 1.0)
    env.update(hotend_temp=210.0, print_max_z=10.2, max_z=250.0, bed_y=220.0, layer_height=0.2)
    assert render_template(text, env) == lines


def test_a_material_chooses_its_travel_mode(tmp_path: Path) -> None:
    """PETG combs (it strings across pores); PLA goes straight; the design and the command
    line win over the material, and the material over the printer's [defaults]."""
    from fabpore import load_design
    from fabpore.pipeline import SliceOptions, resolve_settings
    from fabpore.printspec import PrintSpec

    assert load_material("petg").travel == "comb" and load_material("pla").travel is None

    def travel(spec: PrintSpec | None = None, **opts: str) -> str:
        return resolve_settings(spec, SliceOptions(**opts)).travel

    assert travel(material="petg") == "comb"
    assert travel(material="pla") == "straight"
    assert travel(material="petg", travel="straight") == "straight"
    assert travel(PrintSpec(material="petg", travel="straight")) == "straight"
    path, text = _copy(tmp_path, "generic-marlin")
    path.write_text(text.replace("\nseam = ", '\ntravel = "comb"\nseam = ', 1))
    assert travel(printer=str(path)) == "comb"
    assert travel(printer=str(path), material="pla") == "comb"  # PLA says nothing: the printer's
    mpath, mtext = _copy(tmp_path, "pla", "materials")
    mpath.write_text(mtext.replace("\nflow = ", '\ntravel = "straight"\nflow = ', 1))
    assert travel(printer=str(path), material=str(mpath)) == "straight"
    mpath.write_text(mtext.replace("\nflow = ", '\ntravel = "zigzag"\nflow = ', 1))
    with pytest.raises(ProfileError, match=r"\[material\] travel.*not one of straight, comb"):
        load_material(str(mpath))
    assert load_design("fig3a").print.travel is None  # the built-ins leave it to the profiles
