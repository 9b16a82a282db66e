"""``gcs-planner check`` and ``plan`` agree on what is infeasible: the same up-front tests, the
same one-line message (a goal inside the safety distance, a landing column through a roof, rtl)."""

from __future__ import annotations

import pytest

from gcs_planner.cli import main

BASE = """
name: agree
origin: {{lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}}
world:
  bounds: {{min_m: [-60, -60, 0], max_m: [460, 460, 120]}}
  buildings:
    - {{footprint_m: [[180, 180], [220, 180], [220, 220], [180, 220]], height_m: {height}}}
vehicles:
  - {{name: a, sysid: 1, start_m: [0, 0, 0], goal_m: {goal}, speed_mps: {{min: 4, max: 12}},
     range_m: 3000, turn_radius_m: 10, final_action: {action}}}
planner:
  pigeons: 8
  iterations: {{geomagnetic: 5, landmark: 3}}
  waypoints: 4
  safety_m: {{building: 8, wind: 30, no_fly: 5}}
  separation_m: 15
"""


@pytest.mark.parametrize(
    "goal,height,action,words",
    [
        ("[225.1, 200, 40]", 60, "land", "closer than the required clearance"),  # 5.1 m off
        ("[200, 200, 76]", 60, "land", "landing column"),  # 16 m above a 60 m roof
        ("[400, 400, 40]", 60, "rtl", "rtl"),
    ],
)
def test_check_and_plan_refuse_with_the_same_message(tmp_path, capsys, goal, height, action, words):  # noqa: ANN001
    f = tmp_path / "m.yaml"
    f.write_text(BASE.format(goal=goal, height=height, action=action))
    assert main(["check", str(f)]) == 2
    check_err = capsys.readouterr().err
    assert main(["plan", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    plan_err = capsys.readouterr().err
    assert words in check_err
    assert check_err == plan_err and check_err.count("\n") == 1


def test_check_accepts_a_goal_beyond_the_safety_distance(tmp_path, capsys) -> None:  # noqa: ANN001
    f = tmp_path / "m.yaml"
    f.write_text(BASE.format(goal="[229, 200, 40]", height=30, action="loiter"))
    assert main(["check", str(f)]) == 0
    assert capsys.readouterr().out.rstrip().endswith("ok")
