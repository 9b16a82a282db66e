"""What the commands show a person: progress on stderr, aligned text tables on stdout, and ``--help``
texts that show every default.

Progress is a tqdm bar when stderr is a terminal. Anywhere else (a pipe, ``| tee``, a log file, CI)
it is a plain line now and then (at most one per ``interval_s`` per task, plus notable messages and a
final line), so a redirected log holds readable text and no escape codes.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from collections.abc import Collection, Sequence
from typing import Any, TextIO


def is_terminal(stream: TextIO) -> bool:
    """True when ``stream`` is an interactive terminal (where bars can redraw in place)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a real file
        return False


class TaskProgress:
    """Progress of one task of ``total`` steps, named ``desc``: ``advance`` a step, ``note`` a
    message, ``close`` when done. A tqdm bar on a terminal; plain lines elsewhere."""

    def __init__(
        self,
        desc: str,
        total: int | None,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        interval_s: float = 10.0,
        unit: str = "step",
    ) -> None:
        self.desc = desc
        self.total = total
        self.n = 0
        self.enabled = enabled
        self.interval_s = interval_s
        self.stream = stream if stream is not None else sys.stderr
        self.status = ""
        self._t0 = time.monotonic()
        self._last_line = self._t0
        self._bar: Any = None
        self._closed = False
        self._unit = unit
        if enabled and is_terminal(self.stream):
            self._open_bar()

    def _open_bar(self) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=self.total,
            desc=self.desc,
            file=self.stream,
            leave=True,
            dynamic_ncols=True,
            unit=self._unit,
            bar_format="{desc} {bar} {n_fmt}/{total_fmt} [{elapsed}] {postfix}",
        )

    def _line(self, text: str) -> None:
        self.stream.write(f"{self.desc}: {text}\n")
        self.stream.flush()
        self._last_line = time.monotonic()

    def _count(self) -> str:
        return f"{self.n}/{self.total}" if self.total is not None else f"{self.n}"

    def advance(self, n: int = 1, status: str | None = None) -> None:
        """``n`` more steps done; ``status`` (if given) says where the task is."""
        if not self.enabled or self._closed:
            return
        self.n += n
        if status is not None:
            self.status = status
        if self._bar is not None:
            self._bar.update(n)
            if status is not None:
                self._bar.set_postfix_str(status, refresh=False)
        elif time.monotonic() - self._last_line >= self.interval_s:
            self._line(f"{self._count()} {self.status}".rstrip())

    def note(self, message: str) -> None:
        """A message worth a line of its own (a stage change, a replanned vehicle)."""
        if not self.enabled or self._closed:
            return
        self.status = message
        if self._bar is not None:
            self._bar.set_postfix_str(message)
        else:
            self._line(message)

    def restart(self) -> None:
        """The task starts over (a vehicle replanned from scratch): count from 0 again."""
        self.n = 0
        if self._bar is not None:
            self._bar.close()
            self._open_bar()

    def close(self) -> None:
        """The task is finished (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        else:
            took = time.monotonic() - self._t0
            count = f" {self._count()}" if self.n else ""
            tail = f": {self.status}" if self.status else ""
            self._line(f"done{count} in {took:.1f} s{tail}")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` that shows every option's default: appended as ``(default: X)`` unless the help
    already says it; options without a value to show (None, False, counters at 0) are left alone.
    Descriptions keep their line breaks."""

    @staticmethod
    def _shows_default(action: argparse.Action) -> bool:
        d = action.default
        return (
            bool(action.option_strings)
            and d is not None
            and d is not False
            and d != argparse.SUPPRESS
            and not (isinstance(action, argparse._CountAction) and d == 0)
            and "default" not in (action.help or "")
        )

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if self._shows_default(action):
            text += (" " if text else "") + "(default: %(default)s)"
        return text

    def _format_action(self, action: argparse.Action) -> str:
        if not action.help and self._shows_default(action):
            action = copy.copy(action)
            action.help = "(default: %(default)s)"
        return super()._format_action(action)


def table(
    header: Sequence[str], rows: Sequence[Sequence[object]], *, right: Collection[str] = ()
) -> str:
    """An aligned text table: ``header`` then ``rows``, two spaces between columns, ``None`` shown
    as ``-``; the columns named in ``right`` are right-aligned (numbers)."""
    cells = [[str(h) for h in header]] + [["-" if c is None else str(c) for c in r] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = []
    for row in cells:
        parts = [
            c.rjust(w) if header[i] in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


__all__ = ["HelpFormatter", "TaskProgress", "is_terminal", "table"]
