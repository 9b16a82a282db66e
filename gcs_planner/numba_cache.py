"""Where numba keeps the compiled kernels (``cache=True``), decided once before they are defined.

numba picks a cache location when an ``@njit(cache=True)`` decorator runs (at import): the
``NUMBA_CACHE_DIR`` the user set, else ``__pycache__`` beside the source, else the user-wide
cache dir (``$XDG_CACHE_HOME`` or ``~/.cache/numba``). When none is writable (a wheel in a
read-only site-packages run by a service user with no writable HOME) it raises ``RuntimeError:
cannot cache function ...: no locator available`` and the package cannot be imported.

``cache_enabled(source_file)`` checks the same places numba would. If none is writable it points
numba at a private temporary dir (created by and owned only by this user, so another user cannot
plant machine code in it); if even that fails it returns False and the kernels compile in memory
(each process pays the compile, but everything works). The kernels modules call it and pass the
result as ``cache=``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numba
from numba.misc.appdirs import AppDirs

__all__ = ["cache_enabled"]


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
    except OSError:
        return False
    return True


def _private_dir(directory: Path) -> bool:
    """A dir only this user can write: made here with mode 0700, or an existing one we own."""
    try:
        directory.mkdir(mode=0o700, exist_ok=True)
        st = directory.lstat()
    except OSError:
        return False
    getuid = getattr(os, "getuid", None)
    if getuid is not None and (st.st_uid != getuid() or st.st_mode & 0o022):
        return False
    return _writable(directory)


def _temporary_cache_dir() -> Path | None:
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    shared = Path(tempfile.gettempdir()) / f"gcs-planner-numba-{uid}"
    if _private_dir(shared):
        return shared
    try:  # someone else holds that name: a fresh dir of our own (no reuse across runs)
        return Path(tempfile.mkdtemp(prefix="gcs-planner-numba-"))
    except OSError:
        return None


def cache_enabled(source_file: str) -> bool:
    """True when numba can cache the kernels of ``source_file``; sets ``numba.config.CACHE_DIR``
    to a private temporary dir when neither ``__pycache__`` nor the user cache dir is writable."""
    configured = getattr(numba.config, "CACHE_DIR", "")  # set from NUMBA_CACHE_DIR at import
    if configured and _writable(Path(configured)):
        return True
    if _writable(Path(source_file).resolve().parent / "__pycache__"):
        return True
    if _writable(Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)):
        return True
    fallback = _temporary_cache_dir()
    if fallback is None:
        return False
    setattr(numba.config, "CACHE_DIR", str(fallback))  # noqa: B010 - untyped module attribute
    return True
