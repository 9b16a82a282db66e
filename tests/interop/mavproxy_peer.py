"""MAVProxy as a third-party peer for the interop tests (imported by them; not a test file):
how to run it, started as a router between two UDP ports, and stopped with its process group."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest


def mavproxy_command() -> list[str]:
    """The command that runs MAVProxy here (the test skips, saying why, when there is none)."""
    exe = shutil.which("mavproxy.py")
    if exe is not None:
        return [exe]
    try:
        import MAVProxy.mavproxy  # noqa: F401
    except Exception as exc:
        pytest.skip(f"MAVProxy is not installed or cannot be imported: {exc}")
    return [sys.executable, "-m", "MAVProxy.mavproxy"]


def start_mavproxy(master_port: int, out_port: int, cwd: Path) -> subprocess.Popen[bytes]:
    """MAVProxy routing ``udpin:master_port`` to ``udpout:out_port`` (sysid 254, no modules, no
    state files outside ``cwd``), in its own process group; its output is on ``stdout``."""
    return subprocess.Popen(
        [
            *mavproxy_command(),
            f"--master=udpin:127.0.0.1:{master_port}",
            f"--out=udpout:127.0.0.1:{out_port}",
            "--daemon",
            "--non-interactive",
            "--no-state",
            "--default-modules=",
            "--source-system=254",
        ],  # fmt: skip
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=cwd,
        start_new_session=True,
    )


def stop_mavproxy(proxy: subprocess.Popen[bytes]) -> None:
    """SIGTERM to MAVProxy's process group, SIGKILL if it has not exited within 10 s."""
    try:
        os.killpg(proxy.pid, signal.SIGTERM)
        proxy.communicate(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proxy.pid, signal.SIGKILL)
        proxy.communicate(timeout=5)
