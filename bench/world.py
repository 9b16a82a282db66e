"""Distance-query throughput of world.query.PrismSet vs brute force, for growing cities, and of
world.mesh.MeshWorld (buildings as triangles, python-fcl) on the same queries.

Cities of about 100, 1,000 and 10,000 buildings at constant density (the area grows), swarms of
random paths through them (50 paths x 400 samples per call, like one cost evaluation of a pigeon
swarm), queries at the building safety radius (10 m). Brute force scores every sample against every
building with the same vectorised kernels (numpy broadcasting, chunked). The mesh rows ask the
100- and 1,000-building cities meshed as their extrusions (12 triangles a box; the answers are
checked against the prisms'), the same buildings as prisms inside a MeshWorld (what a mixed
world does with its prism buildings), and the cities with every building a 320-triangle
icosphere-shaped tower (a detailed mesh). One core, by hand:

    python bench/world.py [--quick]

Prints a Markdown table: buildings, method, samples/s, slowdown vs the 1,000-building city.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable

import numpy as np
import trimesh

from gcs_planner.console import HelpFormatter
from gcs_planner.world import sdf
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.importers import prism_solid
from gcs_planner.world.mesh import MeshWorld
from gcs_planner.world.model import Building
from gcs_planner.world.query import PrismSet

RADIUS_M = 10.0
PATHS, SAMPLES = 50, 400
LEG_M = 50.0


def city(target: int) -> tuple[list, float]:
    spec = CitySpec()
    per_block = spec.lots_per_block**2 * spec.density
    side = (spec.block_m + spec.street_m) * math.ceil(math.sqrt(target / per_block))
    bs = generate_city(CitySpec(size_m=(side, side)), np.random.default_rng(target))
    return list(bs), side


def swarm(side: float, rng: np.random.Generator) -> np.ndarray:
    """(PATHS, SAMPLES, 3) wiggly paths between random points, 10-100 m up."""
    a = np.column_stack([rng.uniform(0, side, (PATHS, 2)), rng.uniform(10, 100, PATHS)])
    b = np.column_stack([rng.uniform(0, side, (PATHS, 2)), rng.uniform(10, 100, PATHS)])
    t = np.linspace(0, 1, SAMPLES)[None, :, None]
    wiggle = 30 * np.sin(np.pi * t * rng.integers(1, 6, (PATHS, 1, 1))) * [1, 1, 0.3]
    return a[:, None] + t * (b - a)[:, None] + wiggle


def brute_near_pairs(ps_box: np.ndarray, points: np.ndarray, radius: float):
    """Every (sample, building) pair: box kernels broadcast over all buildings, chunked."""
    out = []
    chunk = max(1, 2_000_000 // len(ps_box))
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk]
        dh = sdf.box_sd(p[:, :1], p[:, 1:2], ps_box[:, 0], ps_box[:, 1], ps_box[:, 2], ps_box[:, 3])
        d = sdf.combine_3d(dh, sdf.vertical_sd(p[:, 2:3], ps_box[:, 4], ps_box[:, 5]))
        i, k = np.nonzero(d < radius)
        out.append((i + s, k, d[i, k]))
    return out


def queries(
    side: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A swarm's paths, their samples flat, and ``LEG_M`` legs (a, b) from every 20th sample."""
    paths = swarm(side, rng)
    flat = paths.reshape(-1, 3)
    a = flat[::20]
    heading = rng.uniform(0, 2 * np.pi, len(a))
    b = a + LEG_M * np.c_[np.cos(heading), np.sin(heading), np.zeros(len(a))]
    return paths, flat, a, b


def rate(fn: Callable[[], object], n_points: int, budget_s: float) -> float:
    """Points per second of the best call in ``budget_s`` of repeated calls (other helpers'
    load on a shared machine only ever slows calls down)."""
    fn()  # warm: builds and caches the grid for this radius
    times: list[float] = []
    t_end = time.perf_counter() + budget_s
    while time.perf_counter() < t_end or len(times) < 3:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return n_points / min(times)


def timed(
    nb: int, budget_s: float, calls: list[tuple[str, Callable[[], object], int]]
) -> list[tuple[int, str, float]]:
    """Rows (buildings, method, points/s) of ``calls``: (method, call, points a call), in order."""
    return [(nb, method, rate(fn, n_points, budget_s)) for method, fn, n_points in calls]


def measure(target: int, budget: float, rng: np.random.Generator) -> tuple[list, float]:
    """Rows (buildings, method, samples/s) for one city, and its index build time."""
    bs, side = city(target)
    nb = len(bs)
    t0 = time.perf_counter()
    ps = PrismSet.from_buildings(bs)
    ps._grid(RADIUS_M)  # noqa: SLF001 - the index build, timed apart from the queries
    build_s = time.perf_counter() - t0
    paths, flat, a, b = queries(side, rng)
    n = len(flat)
    box = ps._box[: ps.n]  # noqa: SLF001 - brute force uses the same per-building parameters
    sub = flat[: max(200, 4_000_000 // nb)]
    turn = np.array([[math.cos(0.21), -math.sin(0.21)], [math.sin(0.21), math.cos(0.21)]])
    rot = PrismSet.from_buildings([Building(b.footprint_m @ turn.T, b.height_m) for b in bs])
    flat_rot = np.c_[flat[:, :2] @ turn.T, flat[:, 2]]
    rows = timed(
        nb,
        budget,
        [
            ("indexed near_pairs", lambda: ps.near_pairs(flat, RADIUS_M), n),
            (
                "indexed path_obstacle_distances",
                lambda: ps.path_obstacle_distances(paths, RADIUS_M),
                n,
            ),
            ("indexed signed_distance", lambda: ps.signed_distance(flat, RADIUS_M), n),
            (
                "indexed near_pairs, footprints turned 12 deg (polygon kernel)",
                lambda: rot.near_pairs(flat_rot, RADIUS_M),
                n,
            ),
            (
                f"indexed segment_clearance ({LEG_M:.0f} m legs/s)",
                lambda: ps.segment_clearance(a, b, RADIUS_M),
                len(a),
            ),
            ("brute force near_pairs", lambda: brute_near_pairs(box, sub, RADIUS_M), len(sub)),
        ],
    )
    # the two methods must agree, or the speed-up means nothing
    got = ps.near_pairs(sub, RADIUS_M)
    ref = np.concatenate([np.c_[i, k] for i, k, _ in brute_near_pairs(box, sub, RADIUS_M)])
    assert sorted(map(tuple, np.c_[got[0], got[1]].tolist())) == sorted(map(tuple, ref.tolist()))
    return rows, build_s


def _towers(bs: list) -> MeshWorld:
    """Each building as a 320-triangle ellipsoid tower filling its footprint's box."""
    unit = trimesh.creation.icosphere(subdivisions=2)
    bodies = []
    for b in bs:
        lo, hi = b.footprint_m.min(axis=0), b.footprint_m.max(axis=0)
        half = np.r_[(hi - lo) / 2, b.height_m / 2]
        bodies.append((unit.vertices * half + np.r_[(lo + hi) / 2, b.height_m / 2], unit.faces))
    return MeshWorld(bodies)


def measure_mesh(target: int, budget: float, rng: np.random.Generator) -> tuple[list, float]:
    """Rows (buildings, method, per second) of MeshWorld on one city, and its build time."""
    bs, side = city(target)
    nb = len(bs)
    t0 = time.perf_counter()
    mw = MeshWorld([(s.vertices_m, s.faces) for s in map(prism_solid, bs)])  # all triangles
    build_s = time.perf_counter() - t0
    kernels = MeshWorld.from_buildings(bs)  # prism buildings in a mesh world: prism kernels
    towers = _towers(bs)
    paths, flat, a, b = queries(side, rng)
    n = len(flat)
    ps = PrismSet.from_buildings(bs)
    # the extruded prisms are the prisms: the exact answers must be the prism set's
    np.testing.assert_allclose(
        mw.signed_distance(flat[:4000], RADIUS_M),
        ps.signed_distance(flat[:4000], RADIUS_M),
        atol=1e-9,
    )
    rows = timed(
        nb,
        budget,
        [
            ("mesh near_pairs (prisms as 12 triangles)", lambda: mw.near_pairs(flat, RADIUS_M), n),
            (
                "mesh signed_distance (prisms as 12 triangles)",
                lambda: mw.signed_distance(flat, RADIUS_M),
                n,
            ),
            (
                f"mesh segment_clearance ({LEG_M:.0f} m legs/s, prisms as 12 triangles)",
                lambda: mw.segment_clearance(a, b, RADIUS_M),
                len(a),
            ),
            (
                "mesh near_pairs (prism buildings, prism kernels)",
                lambda: kernels.near_pairs(flat, RADIUS_M),
                n,
            ),
            (
                "mesh signed_distance (towers of 320 triangles)",
                lambda: towers.signed_distance(flat, RADIUS_M),
                n,
            ),
            (
                f"mesh segment_clearance ({LEG_M:.0f} m legs/s, towers of 320 triangles)",
                lambda: towers.segment_clearance(a, b, RADIUS_M),
                len(a),
            ),
        ],
    )
    return rows, build_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter timing budget")
    args = ap.parse_args()
    budget = 0.3 if args.quick else 1.5
    rng = np.random.default_rng(0)
    rows: list[tuple[int, str, float]] = []
    build_s: dict[int, float] = {}
    measure(100, 0.2, np.random.default_rng(1))  # warm-up: first allocations, page faults
    for target in (100, 1_000, 10_000):
        r, t = measure(target, budget, rng)
        rows += r
        build_s[r[0][0]] = t
    mesh_build_s: dict[int, float] = {}
    for target in (100, 1_000):
        r, t = measure_mesh(target, budget, rng)
        rows += r
        mesh_build_s[r[0][0]] = t
    mid = sorted(build_s, key=lambda nb: abs(nb - 1000))[0]
    base = {m: r for nb, m, r in rows if nb == mid}
    print(
        f"radius {RADIUS_M} m, calls of {PATHS} paths x {SAMPLES} samples, "
        f"{len(os.sched_getaffinity(0))} cpus visible, numpy kernels on one core, "
        "best call of repeats\n"
    )
    print("| buildings | method | samples/s | slowdown vs ~1,000 |")
    print("|---:|---|---:|---:|")
    for nb, m, r in rows:
        print(f"| {nb:,} | {m} | {r:,.0f} | {base[m] / r:.2f}x |")
    print("\n| buildings | index build (s) | MeshWorld build (s) |")
    print("|---:|---:|---:|")
    for nb, s in build_s.items():
        mesh_s = f"{mesh_build_s[nb]:.3f}" if nb in mesh_build_s else "-"
        print(f"| {nb:,} | {s:.3f} | {mesh_s} |")


if __name__ == "__main__":
    main()
