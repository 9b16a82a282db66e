"""The example missions reach an installed package: build the wheel, install it into a fresh
virtual environment, and run ``gcs-planner check small`` / ``check downtown`` there, from a directory
that is not the checkout and without the checkout on the path."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # a copy of what the build reads, so the build's own files never land in the checkout
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for name in ("gcs_planner", "vehicles_sim", "missions"):
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    # no build isolation: the `test` extra declares setuptools and wheel, so no index is needed
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["--disable-pip-version-check", "-w", str(out), str(src)],
        check=True,
        timeout=150,
        cwd=out,
    )
    (whl,) = out.glob("gcs_planner-*.whl")
    return whl


def test_wheel_contains_the_example_missions_and_every_package(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {p.name for p in (ROOT / "missions").iterdir() if p.is_file()}
    assert {"small.yaml", "paper.yaml", "downtown.yaml", "downtown.geojson"} <= shipped
    for f in shipped:
        assert f"gcs_planner/missions/{f}" in names
    assert not any(n.startswith("missions/") for n in names)  # no top-level "missions" package
    for top in ("gcs_planner", "vehicles_sim"):
        for init in (ROOT / top).rglob("__init__.py"):
            assert init.relative_to(ROOT).as_posix() in names, init


def test_check_small_runs_from_the_installed_wheel(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    # the dependencies come from the system site-packages; only gcs-planner itself is installed
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run(
        [str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q"]
        + ["--disable-pip-version-check", str(wheel)],
        check=True,
        timeout=120,
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run(
        [str(py), "-c", "import gcs_planner, sys; print(gcs_planner.__file__)"],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=60,
    ).stdout.strip()
    assert Path(where).is_relative_to(env_dir), f"gcs_planner imported from {where}"
    for name, expect in (("small", "small-city"), ("downtown", "downtown")):
        r = subprocess.run(
            [str(env_dir / "bin" / "gcs-planner"), "check", name],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env=env,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        assert expect in r.stdout
