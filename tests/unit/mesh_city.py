"""A small city only a mesh describes, generated with trimesh (imported by tests; not a test file).

ENU metres, z up. North of the launch area a wall (80 m high, 10 m thick at y 95..105) spans the
whole world from x -100 to 100; its gate is a skybridge: piers up to x = -20 and from x = 20, a
bridge body across x -20..20 from z 35 to 80, open beneath. Prisms of the bridge's projection
close the gate (from the ground to its top): with prisms no path crosses the wall.

West of the route to the gate stands a cantilever: a body whose ground floor is x 25..45 but
whose floors from 12 m to 40 m reach west to x = 5 (y 30..70). The prism of its ground footprint
(what an OpenStreetMap footprint gives) is 25 m from the line x = 0; the true building is 5 m
from it.
"""

from __future__ import annotations

import numpy as np
import trimesh

from gcs_planner.world.importers import prism_solid
from gcs_planner.world.model import Building

GROUND_FOOTPRINT = np.array([[25.0, 30], [45, 30], [45, 70], [25, 70]])  # the cantilever's base
BOUNDS_MIN = np.array([-100.0, -20, 0])
BOUNDS_MAX = np.array([100.0, 220, 100])


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        hi_a - lo_a, trimesh.transformations.translation_matrix((lo_a + hi_a) / 2)
    )


def cantilever() -> trimesh.Trimesh:
    """The overhanging building as one closed body: its x-z profile extruded along y 30..70."""
    profile = np.array([[25.0, 0], [45, 0], [45, 40], [5, 40], [5, 12], [25, 12]])
    solid = prism_solid(Building(profile, 40.0))  # (x, z) profile, extruded along w 0..40
    u, v, w = solid.vertices_m.T
    # (u, v, w) -> (u, 70 - w, v): a rotation about x (keeps the faces outward) and a shift
    return trimesh.Trimesh(np.c_[u, 70.0 - w, v], solid.faces, process=True)


def city_mesh() -> trimesh.Trimesh:
    """Wall with the skybridge gate, and the cantilever (ENU metres, z up)."""
    parts = [
        _box((-100, 95, 0), (-20, 105, 80)),  # west pier
        _box((20, 95, 0), (100, 105, 80)),  # east pier
        _box((-20, 95, 35), (20, 105, 80)),  # the bridge over the gate
        cantilever(),
    ]
    return trimesh.util.concatenate(parts)


Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # ENU -> glTF


def city_glb() -> bytes:
    """The city as a glTF binary the way the format has it: +Y up, north along -Z. Each part is
    its own node whose translation (in glTF axes) places it, so loading must apply the scene
    graph as well as turn the axes."""
    scene = trimesh.Scene()
    for k, body in enumerate(city_mesh().split(only_watertight=False)):
        centre = body.bounds.mean(axis=0)
        local = body.copy()
        local.apply_translation(-centre)
        local.apply_transform(Y_UP)
        place = trimesh.transformations.translation_matrix(Y_UP[:3, :3] @ centre)
        scene.add_geometry(local, node_name=f"part{k}", transform=place)
    return bytes(scene.export(file_type="glb"))


def mission_yaml(mesh_file: str, *, extra_world: str = "") -> str:
    """One vehicle from the launch area through the gate to the north."""
    return f"""
name: mesh-city
origin: {{lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}}
world:
  bounds: {{min_m: {BOUNDS_MIN.tolist()}, max_m: {BOUNDS_MAX.tolist()}}}
  mesh: {mesh_file}
{extra_world}vehicles:
  - {{name: a, sysid: 1, start_m: [0, 0, 0], goal_m: [0, 200, 20], speed_mps: {{min: 4, max: 12}},
     range_m: 2000, turn_radius_m: 10, takeoff_altitude_m: 20}}
planner:
  pigeons: 12
  iterations: {{geomagnetic: 15, landmark: 8}}
  waypoints: 5
  safety_m: {{building: 8, wind: 30, no_fly: 5}}
  separation_m: 15
  altitude_m: {{min: 10, max: 25}}
  seed: 2
"""
