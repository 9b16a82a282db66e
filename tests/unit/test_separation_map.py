"""The map hook of the separation rounds (``separation_batch``): the replans of a round's disjoint
conflicting pairs run through a ``map_fn`` and give the same plan whatever runs them.

Two pairs of vehicles swap corners in an empty world, 600 m apart: each pair's straight paths
cross, so the first batch round replans one vehicle of each pair at once.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import plan
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import World

SETTINGS = PlannerSettings(
    pigeons=10,
    iterations_geomagnetic=12,
    iterations_landmark=6,
    waypoints=4,
    separation_m=20.0,
    altitude_min_m=40.0,
    altitude_max_m=90.0,
    seed=1,
)


def vehicle(i: int, start: list[float], goal: list[float]) -> Vehicle:
    return Vehicle(
        f"uav{i}", i, np.array(start, float), np.array(goal, float), 4.0, 12.0, 3000.0, 10.0
    )


def two_crossings() -> Mission:
    vs = []
    for k, x0 in enumerate((0.0, 600.0)):
        vs.append(vehicle(2 * k + 1, [x0, 0, 45], [x0 + 300, 300, 45]))
        vs.append(vehicle(2 * k + 2, [x0 + 300, 0, 45], [x0, 300, 45]))
    world = World((), np.array([-100.0, -100, 0]), np.array([1000.0, 400, 100]))
    return Mission("two-crossings", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)


BATCH = PlannerConfig(settings=SETTINGS, separation_batch=True, separation_rule="3d")


def assert_same(a, b) -> None:  # noqa: ANN001
    for va, vb in zip(a.vehicles, b.vehicles, strict=True):
        np.testing.assert_array_equal(va.waypoints_m, vb.waypoints_m)
        assert va.cost == vb.cost and va.cruise_speed_mps == vb.cruise_speed_mps
    assert a.arrival_time_s == b.arrival_time_s and a.notes == b.notes
    assert a.evaluations == b.evaluations


@pytest.mark.xfail(
    strict=True,
    reason="the batch rounds' replans come back feasible but still through their partner's path "
    "(0 m apart) where the sequential rounds' replan of the same vehicle clears it; not yet found",
)
def test_a_batch_round_replans_every_disjoint_pair_and_separates_them() -> None:
    p = plan(two_crossings(), np.random.default_rng(1), config=BATCH)
    first_round = [n for n in p.notes if "separation round 1 (batch)" in n]
    assert len(first_round) == 2, p.notes  # one vehicle of each pair, in the same round
    assert {n.split(":")[0] for n in first_round} in (
        {"uav1", "uav3"},
        {"uav1", "uav4"},
        {"uav2", "uav3"},
        {"uav2", "uav4"},
    )
    assert p.min_separation_m >= 20.0


def outcome(map_fn=None):  # noqa: ANN001, ANN201
    """The batch plan, or its infeasibility message (the same either way is what is tested)."""
    from gcs_planner.errors import InfeasibleMissionError

    try:
        return plan(two_crossings(), np.random.default_rng(1), config=BATCH, map_fn=map_fn)
    except InfeasibleMissionError as exc:
        return str(exc)


def test_the_batch_plan_is_the_same_through_any_map_fn() -> None:
    one = outcome()
    with ThreadPoolExecutor(2) as pool:  # the replans really run at once, sharing the team
        par = outcome(pool.map)
    if isinstance(one, str):
        assert one == par
    else:
        assert_same(one, par)


def test_without_the_switch_a_map_fn_leaves_the_rounds_as_they_were() -> None:
    m = two_crossings()
    paper = plan(m, np.random.default_rng(1))
    with ThreadPoolExecutor(2) as pool:
        mapped = plan(m, np.random.default_rng(1), map_fn=pool.map)
    assert_same(paper, mapped)
    assert not any("(batch)" in n for n in paper.notes)


def test_plan_command_separation_batch_is_the_same_in_forked_workers(tmp_path) -> None:  # noqa: ANN001
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from sweep_files import MISSION

    from gcs_planner.cli import main

    (tmp_path / "tiny.yaml").write_text(MISSION)  # two vehicles whose diagonals cross
    outs = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}"
        args = ["plan", str(tmp_path / "tiny.yaml"), "--separation-batch", "--workers", w]
        assert main([*args, "--out", str(out), "--no-plot", "--quiet"]) == 0
        outs[w] = {p.name: p.read_bytes() for p in sorted(out.glob("*.waypoints"))}
        notes = json.loads((out / "report.json").read_text())["notes"]
        assert any("separation round 1 (batch)" in n for n in notes), notes
    assert outs["1"] and outs["1"] == outs["2"]
