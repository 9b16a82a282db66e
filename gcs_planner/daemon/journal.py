"""The daemon's state directory: what must survive a restart.

``state.json`` is a snapshot (mission identity, current plan, no-fly zones, per-vehicle upload
state, launch clock, the operations accepted but not finished) rewritten atomically (write a
temporary file, fsync it, rename it over the old one, fsync the directory), so a crash leaves either
the old or the new snapshot, never half of one. ``lock`` is held (``flock``, exclusive) by the one
daemon using the directory; a second one gets a clean error. ``events.jsonl`` is the append-only history
(one JSON object a line, fsynced). ``api-token`` holds the control API's bearer token (mode 0600),
``api.json`` where the API listens. Plans and zones are (de)serialised as plain JSON by
``supervisor.codec`` (the team supervisor's journal vocabulary).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
import tempfile
from pathlib import Path
from typing import IO, Any

from gcs_planner.errors import GcsPlannerError

# the journal's vocabulary for plans and zones (pure, shared with the team supervisor)
from gcs_planner.supervisor.codec import (
    plan_from_json,
    plan_to_json,
    vehicle_plan_from_json,
    vehicle_plan_to_json,
    zone_from_json,
    zone_to_json,
)

__all__ = [
    "Journal",
    "StateDirError",
    "default_state_dir",
    "ensure_token",
    "plan_from_json",
    "plan_to_json",
    "vehicle_plan_from_json",
    "vehicle_plan_to_json",
    "write_atomic",
    "zone_from_json",
    "zone_to_json",
]

STATE_FILE = "state.json"
EVENTS_FILE = "events.jsonl"
TOKEN_FILE = "api-token"
API_FILE = "api.json"
LOCK_FILE = "lock"


class StateDirError(GcsPlannerError):
    """The state directory cannot be used (unwritable, or held by another daemon)."""


def default_state_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(
        os.path.expanduser("~"), ".local", "state"
    )
    return Path(base) / "gcs-planner"


def write_atomic(path: Path, text: str, mode: int = 0o644) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new content, never a mix."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(d: Path) -> None:
    """Make a rename in ``d`` durable (the directory entry, not only the file's bytes)."""
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Journal:
    """Snapshot plus append-only event log in one state directory."""

    def __init__(self, state_dir: Path | str) -> None:
        self.dir = Path(state_dir)
        self._lock: IO[str] | None = None
        self.writes = 0  # snapshots and events written (fault injection counts these)
        self.fail_at: set[int] = set()  # tests: the writes (by count) that fail as a full disk
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            if self.dir.stat().st_mode & 0o077:
                os.chmod(self.dir, 0o700)  # the token lives here
        except OSError as exc:
            raise StateDirError(
                f"cannot use the state directory {self.dir}: {exc.strerror or exc}"
            ) from exc

    def lock(self) -> None:
        """Hold the directory for this process (until :meth:`unlock` or exit); a clean error if
        another daemon holds it or the directory is not writable."""
        path = self.dir / LOCK_FILE
        try:
            fh = open(path, "a+", encoding="utf-8")  # noqa: SIM115 (held for the daemon's life)
        except OSError as exc:
            raise StateDirError(
                f"cannot write the state directory {self.dir}: {exc.strerror or exc}"
            ) from exc
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            fh.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise StateDirError(
                    f"the state directory {self.dir} is in use by another daemon (pid {holder}); "
                    "stop it or give another --state-dir"
                ) from exc
            raise StateDirError(f"cannot lock {path}: {exc.strerror or exc}") from exc
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"{os.getpid()}\n")
            fh.flush()
        except OSError:
            pass  # the lock is what matters; the pid is for the error message of a second daemon
        self._lock = fh

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing releases the flock
            self._lock = None

    def _count_write(self) -> None:
        self.writes += 1
        if self.writes in self.fail_at:
            raise OSError(errno.ENOSPC, "No space left on device (injected)")

    @property
    def state_path(self) -> Path:
        return self.dir / STATE_FILE

    def load(self) -> dict[str, Any] | None:
        try:
            return dict(json.loads(self.state_path.read_text(encoding="utf-8")))
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, OSError, ValueError):
            # Atomic writes make this unlikely; keep the evidence rather than crash or overwrite it.
            bad = self.state_path.with_suffix(".corrupt")
            os.replace(self.state_path, bad)
            return None

    def save(self, state: dict[str, Any]) -> None:
        self._count_write()
        write_atomic(self.state_path, json.dumps(state, indent=1, default=str))

    def append_event(self, event: dict[str, Any]) -> None:
        self._count_write()
        with open(self.dir / EVENTS_FILE, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(event, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def events(self) -> list[dict[str, Any]]:
        out = []
        try:
            with open(self.dir / EVENTS_FILE, encoding="utf-8") as fh:
                for line in fh:
                    try:
                        out.append(json.loads(line))
                    except json.JSONDecodeError:
                        continue  # a torn last line after a crash
        except FileNotFoundError:
            pass
        return out

    def clear(self) -> None:
        for name in (STATE_FILE, EVENTS_FILE):
            p = self.dir / name
            if p.exists():
                p.unlink()


def ensure_token(path: Path, token: str | None = None) -> str:
    """The API token: ``token`` if given (also written), else the file's, else a new random one."""
    if token is None and path.exists():
        existing = path.read_text(encoding="utf-8").strip()
        if existing:
            if path.stat().st_mode & 0o077:
                os.chmod(path, 0o600)
            return existing
    token = token or secrets.token_urlsafe(32)
    write_atomic(path, token + "\n", mode=0o600)
    return token
