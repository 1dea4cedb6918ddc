"""The wheel carries the built-in designs and profiles (not only an editable checkout)."""

from __future__ import annotations

import zipfile

from conftest import REPO


def test_wheel_contains_profiles(tmp_path):
    from hatchling.builders.wheel import WheelBuilder

    builder = WheelBuilder(str(REPO))
    wheel = next(iter(builder.build(directory=str(tmp_path), versions=["standard"])))
    names = zipfile.ZipFile(wheel).namelist()
    for design in ("fig1a", "fig1c", "fig3a", "fig3b", "fig5", "fig6"):
        assert f"fabpore/profiles/designs/{design}.toml" in names
    assert "fabpore/cli.py" in names
    meta = next(n for n in names if n.endswith("entry_points.txt"))
    assert "fabpore = fabpore.cli:run" in zipfile.ZipFile(wheel).read(meta).decode()
