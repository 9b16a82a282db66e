"""tests/conftest.py marks tests by directory: ``-m integration`` selects exactly tests/integration,
``-m interop`` exactly tests/interop."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _collected(marker: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"]
        + ["-m", marker, "tests/integration", "tests/interop", "tests/unit/test_packaging.py"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    ).stdout
    return {line.split("::")[0] for line in out.splitlines() if "::" in line}


def test_markers_follow_the_directory() -> None:
    integration, interop = _collected("integration"), _collected("interop")
    assert integration and interop
    assert all(f.startswith("tests/integration/") for f in integration), integration
    assert all(f.startswith("tests/interop/") for f in interop), interop
    on_disk = {str(p.relative_to(ROOT)) for p in (ROOT / "tests" / "integration").glob("test_*.py")}
    assert integration == on_disk


def test_every_design_note_the_code_cites_is_in_the_repository() -> None:
    import re

    cited: set[str] = set()
    for top in ("gcs_planner", "vehicles_sim", "bench"):
        for f in (ROOT / top).rglob("*.py"):
            cited |= set(re.findall(r"docs/[\w-]+\.md", f.read_text(encoding="utf-8")))
        for name in ("ALGORITHM.md", "MAVLINK.md", "DESIGN.md"):  # notes that lived outside
            assert not any(
                name in f.read_text(encoding="utf-8") for f in (ROOT / top).rglob("*.py")
            ), name
    assert {"docs/algorithm.md", "docs/mavlink.md"} <= cited
    missing = [c for c in sorted(cited) if not (ROOT / c).is_file()]
    assert not missing, missing
