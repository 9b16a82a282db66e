"""The sweep's output directory: result rows streamed to CSV as cells finish, and resume.

``OUT/results.csv`` (the sweep's kind) and ``OUT/reference.csv`` hold one row per finished cell,
keyed by the cell's hash in the ``cell`` column; rows are appended and flushed as results arrive,
so an interrupted sweep keeps everything it finished and the next run skips those cells.
``finish`` rewrites each table in the sweep's cell order (atomically), so two runs of the same
sweep give byte-identical tables however their cells were scheduled. Timing (wall seconds and
which worker) goes to ``OUT/timings.csv``, failures to ``OUT/errors.csv``: neither is part of the
results. Floats are written with ``repr`` (exact round trip).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO

from gcs_planner.sweep.cells import COLUMNS, CellResult
from gcs_planner.sweep.spec import Scalar

TIMING_COLUMNS = ("cell", "kind", "wall_s", "worker")
ERROR_COLUMNS = ("cell", "kind", "scenario", "method", "seed", "error")


def _text(v: Scalar) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)


def _parse(text: str, kind: type) -> Scalar:
    if kind is bool:
        return text == "True"
    if kind is int:
        return int(text)
    if kind is float:
        return float(text) if text else math.nan
    return text


class Table:
    """One CSV table of a kind: the rows on disk (typed), appended to as cells finish."""

    def __init__(self, path: Path, kind: str) -> None:
        self.path = path
        self.kind = kind
        self.columns = COLUMNS[kind]
        self.rows: dict[str, dict[str, Scalar]] = {}
        self._fh: IO[str] | None = None
        if path.exists():
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                names = [c for c, _ in self.columns]
                if reader.fieldnames != names:
                    raise ValueError(
                        f"{path}: columns {reader.fieldnames} are not a {kind} sweep's {names}"
                    )
                for rec in reader:
                    if None in rec.values():  # a line cut short by an interruption
                        continue
                    row = {c: _parse(rec[c], t) for c, t in self.columns}
                    self.rows[str(row["cell"])] = row

    def append(self, row: dict[str, Scalar]) -> None:
        if self._fh is None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._fh = self.path.open("a", newline="")
            if not new and not self.path.read_bytes().endswith(b"\n"):
                self._fh.write("\n")  # the interrupted line stays alone and is skipped
            if new:
                csv.writer(self._fh).writerow([c for c, _ in self.columns])
        csv.writer(self._fh).writerow([_text(row[c]) for c, _ in self.columns])
        self._fh.flush()
        self.rows[str(row["cell"])] = row

    def finish(self, order: Iterable[str]) -> None:
        """Rewrite in ``order`` (cell keys); rows of cells no longer in the sweep go last."""
        self.close()
        keys = list(order)
        known = set(keys)
        ordered = [k for k in keys if k in self.rows] + sorted(
            k for k in self.rows if k not in known
        )
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c for c, _ in self.columns])
            for k in ordered:
                w.writerow([_text(self.rows[k][c]) for c, _ in self.columns])
        os.replace(tmp, self.path)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class Log:
    """An append-only CSV (timings, errors) with a fixed header."""

    def __init__(self, path: Path, columns: tuple[str, ...]) -> None:
        self.path = path
        self.columns = columns
        new = not path.exists() or path.stat().st_size == 0
        self._fh = path.open("a", newline="")
        if new:
            csv.writer(self._fh).writerow(columns)

    def write(self, values: Iterable[Scalar]) -> None:
        csv.writer(self._fh).writerow([_text(v) for v in values])
        self._fh.flush()

    def read(self) -> list[dict[str, str]]:
        with self.path.open(newline="") as fh:
            return list(csv.DictReader(fh))

    def close(self) -> None:
        self._fh.close()


def record(
    tables: dict[str, Table],
    timings: Log,
    errors: Log,
    cell_kind: str,
    cell_info: tuple[str, str, int],
    res: CellResult,
) -> None:
    """File one finished cell: its row (or its error) and its timing."""
    timings.write((res.key, cell_kind, res.wall_s, res.worker))
    if res.row is None:
        scenario, method, seed = cell_info
        errors.write((res.key, cell_kind, scenario, method, seed, res.error))
    else:
        tables[cell_kind].append(res.row)


def write_parquet(table: Table, order: Iterable[str], path: Path) -> None:
    """The table as Parquet (needs pyarrow), in cell order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    keys = [k for k in order if k in table.rows]
    data = {c: [table.rows[k][c] for k in keys] for c, _ in table.columns}
    pq.write_table(pa.table(data), path)
