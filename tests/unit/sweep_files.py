"""A tiny mission and sweep files the sweep tests share (imported by them; not a test file)."""

from __future__ import annotations

from pathlib import Path

MISSION = """
name: sweep-test
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-60, -60, 0], max_m: [460, 460, 120]}
  city: {seed: 3, size_m: [400, 400], block_m: 70, street_m: 30, height_m: [15, 60], density: 0.5,
         keep_clear_m: [[0, 0, 30], [400, 400, 30], [400, 0, 30], [0, 400, 30]]}
vehicles:
  - {name: a, sysid: 1, start_m: [0, 0, 0], goal_m: [400, 400, 40], speed_mps: {min: 4, max: 12},
     range_m: 3000, turn_radius_m: 10}
  - {name: b, sysid: 2, start_m: [400, 0, 0], goal_m: [0, 400, 40], speed_mps: {min: 4, max: 12},
     range_m: 3000, turn_radius_m: 10}
planner:
  pigeons: 8
  iterations: {geomagnetic: 6, landmark: 3}
  waypoints: 5
  safety_m: {building: 8, wind: 30, no_fly: 5}
  separation_m: 15
  altitude_m: {min: 10, max: 100}
  seed: 2
"""

VEHICLE_SWEEP = """\
name: tiny
scenarios:
  - {mission: tiny.yaml}
seeds: {first: 1, count: 3}
methods: [ecm-pio, pio]
settings:
  polish_evaluations: [20]
  waypoints: [4, 5]
reference: {levels: 1}
"""

TEAM_SWEEP = """\
name: tiny-team
kind: team
scenarios:
  - {mission: tiny.yaml}
seeds: [1, 2, 3]
methods: [ecm-pio, pio, ecm-pio+shortest]
settings:
  polish_evaluations: [20]
"""


def write(tmp: Path, sweep: str, name: str = "sweep.yaml") -> Path:
    (tmp / "tiny.yaml").write_text(MISSION)
    p = tmp / name
    p.write_text(sweep)
    return p
