"""pyproject.toml lists its packages by hand (the top-level missions/ maps to gcs_planner.missions):
every package directory in the checkout must be in that list, or a wheel would silently lack it."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from 3.11")

ROOT = Path(__file__).resolve().parents[2]


def test_every_package_directory_is_listed_in_pyproject() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"][
        "setuptools"
    ]
    listed = set(config["packages"])
    on_disk = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("gcs_planner", "vehicles_sim")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert on_disk <= listed, f"missing from [tool.setuptools] packages: {sorted(on_disk - listed)}"
    assert config["package-dir"] == {"gcs_planner.missions": "missions"}
    assert listed - on_disk == {"gcs_planner.missions"}
    assert sorted(p.name for p in (ROOT / "missions").glob("*.yaml")) == [
        "downtown.yaml",
        "paper.yaml",
        "small.yaml",
    ]
