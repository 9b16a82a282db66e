"""Where a sweep's cells run: this process, a local process pool, or Ray (local or a cluster).

Every executor yields ``CellResult``s as cells finish (completion order, not cell order: the
table puts them in order at the end). Ray gets at most a few cells per CPU in flight, so a sweep
of a hundred thousand cells neither floods the object store nor loses more than those on an
interruption.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from gcs_planner.sweep.cells import CellResult, execute
from gcs_planner.sweep.spec import Cell


def _lost(key: str, exc: BaseException) -> CellResult:
    """A cell whose worker died: an error row (the next run retries it)."""
    return CellResult(key, None, 0.0, "?", f"worker lost: {type(exc).__name__}: {exc}")


class Executor(Protocol):
    label: str

    def run(self, cells: Sequence[Cell]) -> Iterator[CellResult]: ...

    def close(self) -> None: ...


class InProcess:
    label = "in-process (--workers 1)"

    def run(self, cells: Sequence[Cell]) -> Iterator[CellResult]:
        for c in cells:
            yield execute(c)

    def close(self) -> None:
        pass


class ProcessPool:
    """``workers`` local processes (no Ray)."""

    def __init__(self, workers: int) -> None:
        self.workers = max(int(workers), 1)
        self.label = f"{self.workers} local processes (no Ray)"
        self._pool: ProcessPoolExecutor | None = None

    def run(self, cells: Sequence[Cell]) -> Iterator[CellResult]:
        self._pool = ProcessPoolExecutor(max_workers=self.workers)
        todo = iter(cells)
        running: dict[Future[CellResult], str] = {}
        window = 4 * self.workers
        while True:
            while len(running) < window:
                c = next(todo, None)
                if c is None:
                    break
                try:
                    running[self._pool.submit(execute, c)] = c.key
                except BrokenProcessPool:  # a worker died: the cells in flight are lost, go on
                    self._pool.shutdown(wait=False)
                    self._pool = ProcessPoolExecutor(max_workers=self.workers)
                    running[self._pool.submit(execute, c)] = c.key
            if not running:
                return
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in done:
                key = running.pop(f)
                try:
                    yield f.result()
                except Exception as exc:  # the worker process died (a crash, the OOM killer)
                    yield _lost(key, exc)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class RayCells:
    """Each cell a Ray task (one CPU), on a local instance or the cluster at ``address``."""

    def __init__(self, address: str = "local", *, num_cpus: int | None = None) -> None:
        from gcs_planner.cluster import cluster_cpus, connect

        self.ray: Any = connect(address, num_cpus=num_cpus)
        self.cpus = cluster_cpus(self.ray)
        where = "local" if address == "local" else address
        self.label = f"Ray {where} ({self.cpus} CPUs)"
        self._remote = self.ray.remote(num_cpus=1)(execute)
        self._running: list[Any] = []

    def run(self, cells: Sequence[Cell]) -> Iterator[CellResult]:
        todo = iter(cells)
        window = 4 * self.cpus
        keys: dict[Any, str] = {}
        while True:
            while len(self._running) < window:
                c = next(todo, None)
                if c is None:
                    break
                ref = self._remote.remote(c)
                keys[ref] = c.key
                self._running.append(ref)
            if not self._running:
                return
            done, self._running = self.ray.wait(self._running, num_returns=1)
            for ref in done:
                key = keys.pop(ref)
                try:
                    yield self.ray.get(ref)
                except Exception as exc:  # the worker or its node died after Ray's retries
                    yield _lost(key, exc)

    def close(self) -> None:
        for ref in self._running:  # an interrupted sweep: its queued cells are not wanted
            self.ray.cancel(ref, force=True)
        self._running = []
