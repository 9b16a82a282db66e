"""The package imports and its kernels run when numba has no writable cache location.

numba's default places are ``__pycache__`` beside the source and the user cache dir; here both
are unwritable (a plain file where ``__pycache__`` would go, as root ignores permissions, and
``HOME`` under ``/dev/null``) and ``NUMBA_CACHE_DIR`` is unset: the import must not raise
``no locator available`` and the compiled machine code must land in a private temporary dir.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gcs_planner

_PROBE = """
import numpy as np, numba
import gcs_planner.daemon.orchestrator  # the daemon's whole import graph
from gcs_planner.world import kernels
p = np.zeros((2, 3)); table = np.zeros((1, 1), np.int64); box = np.zeros((1, 6))
print(kernels.min_sd(p, table, 0.0, 0.0, 1.0, 1, 1, box, 0).tolist())
print(numba.config.CACHE_DIR)
print(kernels.__file__)
"""


def _read_only_copy(tmp_path: Path) -> Path:
    root = tmp_path / "site"
    src = Path(gcs_planner.__file__).parent
    shutil.copytree(src, root / "gcs_planner", ignore=shutil.ignore_patterns("__pycache__"))
    for d in (root / "gcs_planner").rglob("*"):
        if d.is_dir():
            (d / "__pycache__").write_text("not a dir")  # no in-tree cache, even for root
    for f in sorted((root / "gcs_planner").rglob("*"), reverse=True):
        f.chmod(0o555 if f.is_dir() else 0o444)
    return root


def test_imports_and_runs_with_no_writable_cache(tmp_path: Path) -> None:
    root = _read_only_copy(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(
        HOME="/dev/null/nohome", TMPDIR=str(tmp), PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1"
    )
    try:
        r = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr[-2000:]
        values, cache_dir, source = r.stdout.split("\n")[:3]
        assert Path(source).is_relative_to(root)  # the read-only copy ran, not the checkout
        assert values == "[inf, inf]"  # the padding prism is skipped: no candidate, no distance
        assert Path(cache_dir).parent == tmp
        assert any(Path(cache_dir).rglob("*.nbi"))  # the kernel really was cached there
        assert (Path(cache_dir).stat().st_mode & 0o077) == 0  # nobody else can plant code in it
    finally:
        for f in root.rglob("*"):
            f.chmod(0o755)
