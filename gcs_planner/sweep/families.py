"""Generated mission families: seeded cities with a corner-to-corner trio or a large fleet.

``city_mission`` is the benchmark's seeded city (``bench/scenarios.py`` uses it): one
``CitySpec`` knob varied at a time around a 2 km base (density 0.7, heights 20-160 m with spread
1, 25 m streets), see ``CITY_VARIANTS``; every city has towers above the 120 m ceiling, so paths
must thread between them as well as climb over the rest. With ``vehicles=3`` (the default) the
team is three corner-to-corner UAVs; with any other count N the team flies N parallel lanes across
the city from its west edge to its east edge (starts and goals in the open margin outside the
blocks), one east-west street each: the blocks are then sized so that the city has N streets
(5 km, 50 vehicles: 75 m blocks, 25 m streets). That is how a large fleet is benchmarked.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gcs_planner.mission.loader import load_mission
from gcs_planner.mission.model import Mission
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.model import World

CITY_VARIANTS: dict[str, dict[str, float]] = {
    "base": {},
    "dense": {"density": 0.9},
    "sparse": {"density": 0.45},
    "towers": {"height_spread": 3.0, "height_max_m": 220.0},
    "narrow": {"street_m": 22.0},
    "wide": {"street_m": 40.0},
}

MARGIN_M = 100.0  # world bounds reach this far beyond the blocks on every side


def _legs(size_m: float, vehicles: int) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    if vehicles == 3:
        return [
            ((0, 0, 0), (size_m, size_m, 50)),
            ((0, 300, 0), (size_m - 300, size_m, 50)),
            ((300, 0, 0), (size_m, size_m - 300, 50)),
        ]
    pitch = size_m / vehicles  # one street per vehicle (see _fleet_block_m); street k at k x pitch
    ys = [pitch * k for k in range(vehicles)]
    edge = MARGIN_M / 2
    return [((-edge, y, 0), (size_m + edge, y, 50)) for y in ys]


def _fleet_block_m(size_m: float, vehicles: int, street_m: float) -> float:
    block = size_m / vehicles - street_m
    if block < 10.0:
        raise ValueError(
            f"{vehicles} vehicles need {vehicles} streets: a {size_m:g} m city has room for "
            f"{int(size_m // (street_m + 10))} (make it larger)"
        )
    return block


def city_mission(
    variant: str = "base", *, size_m: float = 2000.0, city_seed: int = 11, vehicles: int = 3
) -> Mission:
    """A seeded city of ``size_m`` (see the module docstring) with ``vehicles`` UAVs."""
    if variant not in CITY_VARIANTS:
        raise ValueError(f"unknown city variant {variant!r}: {', '.join(CITY_VARIANTS)}")
    if vehicles < 1:
        raise ValueError("a city mission needs at least one vehicle")
    base = load_mission("small")
    legs = _legs(size_m, vehicles)
    keep = (
        (
            (0, 0, 45),
            (0, 300, 45),
            (300, 0, 45),
            (size_m, size_m, 45),
            (size_m - 300, size_m, 45),
            (size_m, size_m - 300, 45),
        )
        if vehicles == 3
        else ()
    )
    spec = CitySpec(
        size_m=(size_m, size_m),
        block_m=80
        if vehicles == 3
        else _fleet_block_m(size_m, vehicles, CITY_VARIANTS[variant].get("street_m", 25.0)),
        street_m=25,
        height_min_m=20,
        height_max_m=160,
        density=0.7,
        keep_clear_m=keep,
        seed=city_seed,
    )
    spec = replace(spec, **CITY_VARIANTS[variant])  # type: ignore[arg-type]
    b = generate_city(spec, np.random.default_rng(city_seed))
    world = World(
        b,
        np.array([-MARGIN_M, -MARGIN_M, 0]),
        np.array([size_m + MARGIN_M, size_m + MARGIN_M, 150]),
    )
    v0 = base.vehicles[0]
    vs = tuple(
        replace(
            v0,
            name=f"uav{i + 1}",
            sysid=i + 1,
            start_m=np.array(a, float),
            goal_m=np.array(g, float),
            range_m=4 * size_m,
            speed_min_mps=8,
            speed_max_mps=16,
        )
        for i, (a, g) in enumerate(legs)
    )
    s = replace(
        base.planner,
        pigeons=50,
        iterations_geomagnetic=100,
        iterations_landmark=50,
        waypoints=10,
        building_safety_m=10,
        separation_m=30,
        altitude_max_m=120,
    )
    return replace(base, name=f"city-{variant}", world=world, vehicles=vs, planner=s)
