"""Progress degrades to plain lines off a terminal; tables align; plan's stderr holds no escapes."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import struct
import termios
from pathlib import Path

import pytest

from gcs_planner.console import TaskProgress, is_terminal, table


def test_off_a_terminal_progress_is_plain_lines() -> None:
    out = io.StringIO()
    bar = TaskProgress("uav1", 4, stream=out, interval_s=0.0)
    bar.advance(1, "geomagnetic 1/2")
    bar.note("replanning uav1")
    bar.advance(3, "polish 1/1")
    bar.close()
    bar.close()  # idempotent
    lines = out.getvalue().splitlines()
    assert lines[0] == "uav1: 1/4 geomagnetic 1/2"
    assert lines[1] == "uav1: replanning uav1"
    assert lines[2] == "uav1: 4/4 polish 1/1"
    assert lines[3].startswith("uav1: done 4/4 in ") and lines[3].endswith(" s: polish 1/1")
    assert len(lines) == 4 and "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_plain_lines_are_rate_limited() -> None:
    out = io.StringIO()
    bar = TaskProgress("team", 1000, stream=out, interval_s=3600.0)
    for _ in range(1000):
        bar.advance()
    bar.close()
    assert out.getvalue().splitlines() == [out.getvalue().splitlines()[-1]]  # only the final line
    assert "done 1000/1000" in out.getvalue()


def test_disabled_progress_prints_nothing() -> None:
    out = io.StringIO()
    bar = TaskProgress("x", 3, stream=out, enabled=False, interval_s=0.0)
    bar.advance(3)
    bar.note("hi")
    bar.close()
    assert out.getvalue() == ""


def test_on_a_terminal_it_is_a_tqdm_bar() -> None:
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a 100-column tty
    try:
        with os.fdopen(slave, "w", closefd=True) as tty:
            assert is_terminal(tty)
            bar = TaskProgress("uav1", 2, stream=tty)
            bar.advance(2, "polish")
            bar.close()
        shown = ""
        while "\n" not in shown:
            shown += os.read(master, 65536).decode()
    finally:
        os.close(master)
    assert "\r" in shown and "2/2" in shown and "uav1" in shown


def test_table_aligns_and_right_aligns_numbers() -> None:
    text = table(["name", "km", "note"], [["a", 1.5, None], ["bravo", 12.25, "x"]], right={"km"})
    assert text.splitlines() == [
        "name      km  note",
        "a        1.5  -",
        "bravo  12.25  x",
    ]


def test_plan_to_a_pipe_writes_no_escape_codes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs_planner.cli import main

    assert main(["plan", "small", "--out", str(tmp_path), "--workers", "1", "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\r" not in err
    # each bar ends at its own total: 1 + 60 + 30 iterations, or a separation round's replan
    # budget (PlannerConfig.for_replans: 1 + 60 + 10) for a vehicle replanned last in one
    for name in ("uav1", "uav2", "uav3"):
        assert any(
            line.startswith((f"{name}: done 91/91 in ", f"{name}: done 71/71 in "))
            for line in err.splitlines()
        ), err
