"""The test suite's own layout: tests/conftest.py marks tests by directory (``-m integration``
selects tests/integration, ``-m interop`` tests/interop), and every design note the code cites is
in the repository."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


class _Item:
    """Just what the conftest hook reads and writes of a pytest item."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.markers: list[str] = []

    def add_marker(self, marker: pytest.MarkDecorator) -> None:
        self.markers.append(marker.name)


def test_markers_follow_the_directory() -> None:
    import conftest

    tests = ROOT / "tests"
    files = sorted(tests.glob("*/test_*.py"))
    items = [_Item(f) for f in files] + [_Item(Path("/elsewhere/test_x.py"))]
    conftest.pytest_collection_modifyitems(items)  # type: ignore[arg-type]
    for item in items:
        top = item.path.parent.name if item.path.is_relative_to(tests) else None
        want = [top] if top in ("integration", "interop") else []
        assert item.markers == want, (item.path, item.markers)
    assert {"integration", "interop"} <= {m for item in items for m in item.markers}
    assert sorted(conftest.MARKER_BY_DIRECTORY) == ["integration", "interop"]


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
