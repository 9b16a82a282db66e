"""The supervisors stay pure: no module of ``gcs_planner.supervisor`` imports the asyncio daemon,
an event loop, a socket, the clock or the file system (times and state are given to them)."""

from __future__ import annotations

import ast
from pathlib import Path

import gcs_planner.supervisor as sup

FORBIDDEN = ("gcs_planner.daemon", "asyncio", "socket", "time", "os", "pathlib", "subprocess")


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
    return out


def test_no_supervisor_module_imports_the_edge() -> None:
    modules = sorted(Path(sup.__file__).parent.glob("*.py"))
    assert any(m.name == "team.py" for m in modules)
    bad = {
        m.name: sorted(
            i for i in _imports(m) if any(i == f or i.startswith(f + ".") for f in FORBIDDEN)
        )
        for m in modules
    }
    assert not {k: v for k, v in bad.items() if v}
