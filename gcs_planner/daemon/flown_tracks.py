"""The flown track of every vehicle, kept in the state directory next to the journal, so that a
daemon restarted mid-flight (even after SIGKILL) still reports the whole flight: flown lengths,
the flown clearance to buildings and the flown separation cover the part before the restart.

One JSON array per line, ``[sysid, mission_time_s, x_m, y_m, z_m]`` (ENU, z above home),
appended and flushed at most ``flush_every_s`` apart (a kill loses at most that much). A torn
last line is skipped on load. Failing to write is logged once and never stops the daemon: the
report then covers less, the flight is unaffected.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)

TRACKS_FILE = "tracks.jsonl"
Point = tuple[float, float, float, float]  # mission time s, x, y, z (m)


class FlownTracks:
    def __init__(
        self,
        state_dir: Path,
        *,
        flush_every_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(state_dir) / TRACKS_FILE
        self.flush_every_s = flush_every_s
        self.clock = clock
        self._buffer: list[str] = []
        self._last_flush_s = -float("inf")
        self._fh: IO[str] | None = None
        self._failed = False

    def load(self, sysids: set[int]) -> dict[int, list[Point]]:
        """The tracks written before (of ``sysids`` only), in the order they were flown."""
        out: dict[int, list[Point]] = {s: [] for s in sysids}
        try:
            with open(self.path, encoding="utf-8") as fh:
                for line in fh:
                    try:
                        s, t, x, y, z = json.loads(line)
                    except (ValueError, TypeError):
                        continue  # a torn last line after a kill
                    if int(s) in out:
                        out[int(s)].append((float(t), float(x), float(y), float(z)))
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.error("cannot read the flown tracks %s: %s", self.path, exc)
        return out

    def reset(self) -> None:
        """A fresh flight: forget the tracks of the previous one."""
        self.close()
        try:
            self.path.unlink(missing_ok=True)
        except OSError as exc:
            log.error("cannot remove the old flown tracks %s: %s", self.path, exc)

    def append(self, sysid: int, point: Point) -> None:
        t, x, y, z = point
        self._buffer.append(f"[{sysid},{t:.2f},{x:.2f},{y:.2f},{z:.2f}]\n")
        if self.clock() - self._last_flush_s >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        self._last_flush_s = self.clock()
        if not self._buffer or self._failed:
            self._buffer.clear()
            return
        try:
            if self._fh is None:
                self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (kept open)
            self._fh.write("".join(self._buffer))
            self._fh.flush()
        except OSError as exc:
            self._failed = True
            log.error(
                "cannot write the flown tracks %s (%s): the report will not cover the flight "
                "before a restart",
                self.path,
                exc,
            )
        self._buffer.clear()

    def close(self) -> None:
        self.flush()
        if self._fh is not None:
            self._fh.close()
            self._fh = None
