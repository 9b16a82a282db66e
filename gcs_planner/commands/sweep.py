"""``gcs-planner sweep SWEEP.yaml``: run a sweep of planning experiments, resumably, on Ray.

Reads the sweep file (``gcs_planner.sweep.spec``), skips the cells whose rows ``OUT/results.csv``
already holds, runs the rest (Ray local by default when Ray is installed, ``--ray ADDRESS`` on a
cluster, ``--workers 1`` in this process), streams each finished row to the table, and writes
``OUT/summary.md``. Progress on stderr: a tqdm bar on a terminal, a plain line now and then
otherwise. Exit 1 when cells failed (``OUT/errors.csv``; rerunning retries them).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

HELP = "run a sweep file's planning experiments (Ray or local), resumable, with a summary"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep YAML file (see gcs_planner/sweep/spec.py and sweeps/)")
    p.add_argument("--out", default=None, help="output directory (default: ./sweep-NAME)")
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="'local' (the default when Ray is installed): a Ray instance on this machine; "
        "ADDRESS (host:port, ray://..., auto): a running cluster; 'off': local processes",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="1: every cell in this process; N: N local CPUs (Ray local, or processes)",
    )
    p.add_argument(
        "--format",
        choices=["csv", "parquet"],
        default="csv",
        help="parquet: also OUT/results.parquet at the end (needs pyarrow)",
    )
    p.add_argument("--dry-run", action="store_true", help="count the cells to run, run none")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _executor(args: argparse.Namespace) -> Any:
    from gcs_planner.cluster import ClusterError, ray_available
    from gcs_planner.sweep.executors import InProcess, ProcessPool, RayCells

    if args.workers is not None and args.workers < 1:
        raise ClusterError("--workers takes a count >= 1")
    if args.workers == 1:
        if args.ray not in (None, "off"):
            raise ClusterError("--workers 1 runs every cell in this process: drop --ray")
        return InProcess()
    if args.ray == "off" or (args.ray is None and not ray_available()):
        return ProcessPool(args.workers or os.cpu_count() or 1)
    address = args.ray or "local"
    if address != "local" and args.workers is not None:
        raise ClusterError("--workers sizes a local run; a cluster has the CPUs it has")
    return RayCells(address, num_cpus=args.workers)


class _Progress:
    """tqdm on a terminal, else a plain line every ~5 % or 30 s."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.n, self.failed = total, enabled, 0, 0
        self.t0 = self.last = time.monotonic()
        self.bar: Any = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(
                total=total, desc="sweep", unit="cell", file=sys.stderr, dynamic_ncols=True
            )

    def step(self, ok: bool) -> None:
        self.n += 1
        self.failed += not ok
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(1)
            if self.failed:
                self.bar.set_postfix_str(f"{self.failed} failed")
            return
        now = time.monotonic()
        every = max(self.total // 20, 1)
        if (
            self.n == self.total
            or (self.n % every == 0 and now - self.last >= 2)
            or now - self.last > 30
        ):
            self.last = now
            rate = self.n / max(now - self.t0, 1e-9)
            eta = (self.total - self.n) / rate if rate > 0 else float("nan")
            print(
                f"sweep: {self.n}/{self.total} cells, {self.failed} failed, "
                f"{now - self.t0:.0f} s, {rate:.2f} cells/s, eta {eta:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _timing(
    label: str,
    slots: int,
    results: list[Any],
    wall_s: float,
    startup_s: float,
    load: tuple[float, float],
) -> str:
    n = len(results)
    if not n:
        return "No cell ran in this invocation (all were in the table already)."
    cell = sum(r.wall_s for r in results)
    mean = cell / n
    per = wall_s * slots / n
    return (
        f"This invocation: {n} cells on {label} in {wall_s:.1f} s wall "
        f"({n / wall_s:.3f} cells/s); cells took {mean:.3f} s each on average inside their "
        f"worker ({cell:.1f} s in all); overhead per cell {per - mean:+.3f} s "
        f"(= wall x {slots} slots / cells - mean cell time); {startup_s:.1f} s to start the "
        f"workers before that; load average "
        f"{load[0]:.2f} at the start, {load[1]:.2f} at the end on {os.cpu_count()} cores."
    )


def run(args: argparse.Namespace) -> int:
    from gcs_planner.sweep.spec import load_sweep
    from gcs_planner.sweep.summary import summary_md
    from gcs_planner.sweep.table import (
        ERROR_COLUMNS,
        TIMING_COLUMNS,
        Log,
        Table,
        record,
        write_parquet,
    )

    sweep = load_sweep(args.sweep)
    out = Path(args.out or f"sweep-{sweep.name}")
    if args.format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            from gcs_planner.cluster import ClusterError

            raise ClusterError("--format parquet needs pyarrow (pip install pyarrow)") from None
    out.mkdir(parents=True, exist_ok=True)
    try:
        tables = {sweep.kind: Table(out / "results.csv", sweep.kind)}
        tables["reference"] = Table(out / "reference.csv", "reference")
    except ValueError as exc:
        from gcs_planner.errors import MissionFileError

        raise MissionFileError(f"{exc}: use another --out", file=args.sweep) from None
    cells = [c for c in (*sweep.references, *sweep.cells) if c.key not in tables[c.kind].rows]
    done = len(sweep.references) + len(sweep.cells) - len(cells)
    print(
        f"sweep {sweep.name}: {len(sweep.cells)} cells"
        + (f" + {len(sweep.references)} reference" if sweep.references else "")
        + f", {done} already in {out}, {len(cells)} to run",
        file=sys.stderr,
        flush=True,
    )
    if args.dry_run:
        return 0
    results: list[Any] = []
    label, slots, startup_s = "-", 1, 0.0
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    timings = Log(out / "timings.csv", TIMING_COLUMNS)
    errors = Log(out / "errors.csv", ERROR_COLUMNS)
    info = {c.key: (c.kind, (c.scenario, c.method, c.seed)) for c in cells}
    ex = None
    interrupted = False
    started_ray = False
    try:
        if cells:
            from gcs_planner.cluster import ray_available

            was = False
            if ray_available():
                import ray

                was = ray.is_initialized()
            t_start = time.perf_counter()
            ex = _executor(args)
            startup_s = time.perf_counter() - t_start
            t0 = time.perf_counter()  # the sweep's wall time starts once the workers can take cells
            started_ray = getattr(ex, "ray", None) is not None and not was
            label = ex.label
            slots = getattr(ex, "cpus", None) or getattr(ex, "workers", 1)
            print(f"running on {label}", file=sys.stderr, flush=True)
            bar = _Progress(len(cells), not args.quiet)
            try:
                for res in ex.run(cells):
                    kind, ident = info[res.key]
                    record(tables, timings, errors, kind, ident, res)
                    results.append(res)
                    bar.step(res.error is None)
            finally:
                bar.close()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall = time.perf_counter() - t0
        if ex is not None:
            ex.close()
        if started_ray:
            import ray

            ray.shutdown()
        timings.close()
        errors.close()
        order = {
            k: [c.key for c in (sweep.cells if k == sweep.kind else sweep.references)]
            for k in tables
        }
        for k, t in tables.items():
            t.finish(order[k])
    failed = [r for r in results if r.error is not None]
    rows = [tables[sweep.kind].rows[c.key] for c in sweep.cells if c.key in tables[sweep.kind].rows]
    refs = [
        tables["reference"].rows[c.key]
        for c in sweep.references
        if c.key in tables["reference"].rows
    ]
    if not sweep.references:
        (out / "reference.csv").unlink(missing_ok=True)
    missing = len(sweep.cells) - len(rows)
    md = summary_md(
        sweep,
        rows,
        refs,
        timing=_timing(label, slots, results, wall, startup_s, (load0, os.getloadavg()[0])),
        missing=missing,
        failed=len(failed),
    )
    (out / "summary.md").write_text(md)
    if args.format == "parquet":
        write_parquet(tables[sweep.kind], order[sweep.kind], out / "results.parquet")
    if interrupted:
        raise KeyboardInterrupt
    for r in failed[:5]:
        print(f"failed cell {r.key}: {r.error}", file=sys.stderr)
    print(
        f"{len(rows)}/{len(sweep.cells)} cells in {out / 'results.csv'}, summary {out / 'summary.md'}"
        + (f"; {len(failed)} failed (errors.csv; rerun to retry)" if failed else ""),
        flush=True,
    )
    return 1 if failed else 0
