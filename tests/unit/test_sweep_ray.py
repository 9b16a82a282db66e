"""Ray: a sweep's cells and a team's initial plans as Ray tasks give what one process gives.

One local Ray instance (2 CPUs, no dashboard) for the module; skipped where Ray is not installed
(the optional ``scale`` extra; CI installs it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip(
    "ray", reason="Ray is the optional 'scale' extra: pip install -e '.[scale]'"
)

sys.path.insert(0, str(Path(__file__).parent))

from sweep_files import MISSION, TEAM_SWEEP, VEHICLE_SWEEP, write  # noqa: E402

from gcs_planner.cli import main  # noqa: E402
from gcs_planner.cluster import RayMap  # noqa: E402
from gcs_planner.mission.loader import load_mission_text  # noqa: E402
from gcs_planner.planning.planner import plan  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


ONE_VARIANT = VEHICLE_SWEEP.replace("waypoints: [4, 5]", "waypoints: [5]")


@pytest.mark.parametrize("sweep_text", [ONE_VARIANT, TEAM_SWEEP], ids=["vehicle", "team"])
def test_sweep_on_ray_is_byte_identical_to_one_process(tmp_path: Path, sweep_text: str) -> None:
    sweep = write(tmp_path, sweep_text)
    a, b = tmp_path / "in-process", tmp_path / "ray"
    assert main(["sweep", str(sweep), "--out", str(a), "--workers", "1", "--quiet"]) == 0
    assert main(["sweep", str(sweep), "--out", str(b), "--ray", "local", "--quiet"]) == 0
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    # the cells really ran in Ray's worker processes, not in this one
    workers = {line.split(",")[-1] for line in (b / "timings.csv").read_text().splitlines()[1:]}
    assert workers and all(not w.endswith(f":{os.getpid()}") for w in workers)
    assert "Ray local (2 CPUs)" in (b / "summary.md").read_text()


def test_team_initial_plans_on_ray_share_the_geometry_and_match(tmp_path: Path) -> None:
    m = load_mission_text(MISSION, file="tiny.yaml")
    m = replace(m, planner=replace(m.planner, seed=4))
    one = plan(m, np.random.default_rng(4))
    rm = RayMap("local")
    dist = plan(m, np.random.default_rng(4), map_fn=rm)
    assert rm.puts == 1 and len(rm.task_s) == len(m.vehicles)  # geometry put once, not per task
    for a, b in zip(one.vehicles, dist.vehicles, strict=True):
        assert np.array_equal(a.waypoints_m, b.waypoints_m)
        assert a.cost == b.cost and a.cruise_speed_mps == b.cruise_speed_mps
    assert one.arrival_time_s == dist.arrival_time_s
    assert one.min_separation_m == dist.min_separation_m


def test_plan_command_on_ray_writes_the_same_missions(tmp_path: Path) -> None:
    (tmp_path / "tiny.yaml").write_text(MISSION)
    outs = {}
    for label, extra in (("one", ["--workers", "1"]), ("ray", ["--ray", "local"])):
        out = tmp_path / label
        args = ["plan", str(tmp_path / "tiny.yaml"), "--out", str(out), "--no-plot", "--quiet"]
        assert main(args + extra) == 0
        outs[label] = {p.name: p.read_bytes() for p in sorted(out.glob("*.waypoints"))}
    assert outs["one"] and outs["one"] == outs["ray"]


def test_batch_separation_rounds_on_ray_give_the_in_process_plan() -> None:
    from test_separation_map import assert_same, outcome

    one = outcome()
    rm = RayMap("local")
    dist = outcome(rm)
    if isinstance(one, str):  # infeasible both ways, with the same message
        assert one == dist
        assert rm.calls[:2] == [4, 2] and rm.puts == 1
        return
    assert_same(one, dist)
    # the initial plans, then the first round's replans, one task per disjoint pair; the
    # geometry went into the store once for the initial plans and the rounds together
    assert rm.calls[:2] == [4, 2] and rm.puts == 1
    assert sum("(batch)" in n for n in dist.notes) >= 2


def test_daemon_planner_jobs_run_on_ray_and_fall_back_when_a_task_fails(
    caplog: pytest.LogCaptureFixture,
) -> None:
    import asyncio
    import logging

    from gcs_planner.daemon.planner_pool import PlannerPool, plan_job

    m = load_mission_text(MISSION, file="tiny.yaml")
    driver = os.getpid()

    def only_here(pid: int) -> int:  # a task that fails on the cluster, not in this process
        if os.getpid() != pid:
            raise RuntimeError("no such input on this node")
        return pid

    async def main() -> tuple[object, int, PlannerPool]:
        pool = PlannerPool("thread", ray="local")
        pool.start()
        try:
            return await pool.plan(m, 5), await pool.call(only_here, driver), pool
        finally:
            pool.close()

    with caplog.at_level(logging.WARNING, logger="gcs_planner.daemon.planner_pool"):
        got, here, pool = asyncio.run(main())
    assert pool.ray is not None and pool.ray.jobs_on_cluster == 1 and pool.ray.fallbacks == 1
    assert here == driver
    assert "the job failed there: RuntimeError: no such input on this node" in caplog.text
    assert "planning on the local worker instead" in caplog.text
    local = plan_job(m, 5)
    for a, b in zip(local.vehicles, got.vehicles, strict=True):  # type: ignore[attr-defined]
        assert np.array_equal(a.waypoints_m, b.waypoints_m) and a.cost == b.cost


def test_flight_cells_fly_in_ray_workers_with_the_in_process_plans(tmp_path: Path) -> None:
    import csv

    flights = (
        TEAM_SWEEP.replace("kind: team", "kind: flight")
        .replace("methods: [ecm-pio, pio, ecm-pio+shortest]", "methods: [ecm-pio]")
        .replace("seeds: [1, 2, 3]", "seeds: [2]")
        + "flight: {speedup: 25, timeout_s: 120}\n"
    )
    sweep = write(tmp_path, flights)
    out = tmp_path / "ray"
    assert main(["sweep", str(sweep), "--out", str(out), "--ray", "local", "--quiet"]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 1 and all(r["flown_ok"] == "True" and r["arrived"] == "2" for r in rows)
    # the planned columns are the team cells' plans: the same as in this process
    from gcs_planner.sweep.cells import execute
    from gcs_planner.sweep.spec import load_sweep

    team = {c.seed: execute(c).row for c in load_sweep(sweep).cells}  # (flies again, here)
    for r in rows:
        here = team[int(r["seed"])]
        assert here is not None
        assert float(r["planned_arrival_s"]) == here["planned_arrival_s"]
        assert float(r["planned_min_separation_m"]) == here["planned_min_separation_m"]
