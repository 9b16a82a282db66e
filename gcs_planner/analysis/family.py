"""PURE a seeded family of hard-but-fair missions for validation tests and benchmarks.

``generated_mission(seed, vehicles=None)``: a city of 1-2 km (20-40 m streets, roofs 20-140 m
under a 150 m ceiling), 3-10 vehicles (or ``vehicles``) taking off from cleared spots on the
city's edge, flying in the patterns that stress separation - crossings, swaps, head-on pairs and
converging goals - to goals at 30-60 m beside buildings (a few metres beyond the safety distance,
landing column clear). Everything derives from ``seed``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import World
from gcs_planner.world.query import PrismSet

SAFETY_M = 8.0
SEPARATION_M = 15.0
CEILING_M = 150.0


def _edge_points(size: float, n: int, rng: np.random.Generator) -> list[tuple[float, float]]:
    """``n`` spread-out points on the city's boundary (take-off spots)."""
    per = 4 * size
    offs = (np.arange(n) + rng.random()) * per / n
    out = []
    for s in offs % per:
        side, t = int(s // size), float(s % size)
        out.append([(t, -60.0), (size + 60.0, t), (size - t, size + 60.0), (-60.0, size - t)][side])
    return out


def _goal_beside(
    prisms: PrismSet, near: np.ndarray, size: float, rng: np.random.Generator, taken: list
) -> np.ndarray:
    """A goal near ``near`` that is beside a building: clearance (at the goal and down its
    landing column) between safety + 1 and safety + 12 m, apart from goals already taken."""
    best = None
    for _ in range(400):
        p = near + rng.normal(0.0, 60.0, 2)
        p = np.clip(p, 20.0, size - 20.0)
        z = float(rng.uniform(30.0, 60.0))
        col = np.array([[p[0], p[1], z], [p[0], p[1], 0.0]])
        c = float(prisms.segment_clearance(col[:1], col[1:], 60.0)[0])
        if any(np.linalg.norm(p - q[:2]) < 2 * SEPARATION_M + 5 for q in taken):
            continue
        if SAFETY_M + 1.0 <= c <= SAFETY_M + 12.0:
            return np.array([p[0], p[1], z])
        if c > SAFETY_M + 1.0 and best is None:
            best = np.array([p[0], p[1], z])
    if best is None:
        raise ValueError("no goal spot found")
    return best


def generated_mission(
    seed: int, vehicles: int | None = None, *, planner: PlannerSettings | None = None
) -> Mission:
    """One member of the family (see module docstring)."""
    rng = np.random.default_rng(seed)
    size = float(rng.uniform(1000.0, 2000.0))
    n = int(vehicles if vehicles is not None else rng.integers(3, 11))
    starts = _edge_points(size, n, rng)
    spec = CitySpec(
        size_m=(size, size),
        block_m=float(rng.uniform(70.0, 100.0)),
        street_m=float(rng.uniform(20.0, 40.0)),
        height_min_m=20.0,
        height_max_m=140.0,
        height_spread=float(rng.uniform(1.0, 2.5)),
        density=float(rng.uniform(0.45, 0.7)),
        keep_clear_m=tuple((x, y, 50.0) for x, y in starts),
        seed=seed,
    )
    buildings = generate_city(spec, rng)
    world = World(
        buildings,
        np.array([-150.0, -150.0, 0.0]),
        np.array([size + 150.0, size + 150.0, CEILING_M]),
    )
    prisms = PrismSet.from_buildings(buildings)
    centre = np.array([size / 2, size / 2])
    goals: list[np.ndarray] = []
    for i, (x, y) in enumerate(starts):
        a = np.array([x, y])
        pattern = i % 4
        if pattern == 0:  # crossing: straight through the centre to the far side
            target = centre + 0.8 * (centre - a)
        elif pattern == 1 and i > 0:  # swap with the previous vehicle: go to its start
            target = np.array(starts[i - 1])
        elif pattern == 2:  # converging: near the centre, close to the others
            target = centre + rng.normal(0.0, 40.0, 2)
        else:  # head-on with vehicle i - 2 (or across)
            target = np.array(starts[i - 2]) if i >= 2 else size - a
        target = np.clip(target, 60.0, size - 60.0)
        goals.append(_goal_beside(prisms, target, size, rng, goals))
    vs = tuple(
        Vehicle(
            name=f"v{i + 1}",
            sysid=i + 1,
            start_m=np.array([x, y, 0.0]),
            goal_m=g,
            speed_min_mps=4.0,
            speed_max_mps=12.0,
            range_m=6.0 * size,
            turn_radius_m=15.0,
        )
        for i, ((x, y), g) in enumerate(zip(starts, goals, strict=True))
    )
    s = planner or PlannerSettings(
        pigeons=20,
        iterations_geomagnetic=40,
        iterations_landmark=20,
        waypoints=8,
        building_safety_m=SAFETY_M,
        separation_m=SEPARATION_M,
        altitude_min_m=10.0,
        altitude_max_m=CEILING_M,
        no_fly_margin_m=5.0,
        seed=seed,
    )
    return Mission(
        name=f"family-{seed}",
        origin=Origin(47.397742, 8.545594, 488.0),
        world=world,
        vehicles=vs,
        planner=replace(s, seed=seed),
    )
