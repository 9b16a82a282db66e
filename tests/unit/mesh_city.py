"""A small city only a mesh describes, generated with trimesh (imported by tests; not a test file).

ENU metres, z up. North of the launch area a wall (80 m high, 10 m thick at y 95..105) spans the
whole world from x -100 to 100; its gate is a skybridge: piers up to x = -20 and from x = 20, a
bridge body across x -20..20 from z 35 to 80, open beneath. Prisms of the bridge's projection
close the gate (from the ground to its top): with prisms no path crosses the wall.

West of the route to the gate stands a cantilever: a body whose ground floor is x 25..45 but
whose floors from 12 m to 40 m reach west to x = 5 (y 30..70). The prism of its ground footprint
(what an OpenStreetMap footprint gives) is 25 m from the line x = 0; the true building is 5 m
from it.

``brute_point`` / ``brute_segment`` are the reference the exact queries are tested against:
closed-form distances to every triangle, written apart from ``world.mesh`` (which asks fcl).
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
    solid = prism_solid(Building(np.array(PROFILE), 40.0))  # (x, z) profile, extruded along w 0..40
    u, v, w = solid.vertices_m.T
    # (u, v, w) -> (u, 70 - w, v): a rotation about x (keeps the faces outward) and a shift
    return trimesh.Trimesh(np.c_[u, 70.0 - w, v], solid.faces, process=True)


PROFILE = [(25.0, 0.0), (45, 0), (45, 40), (5, 40), (5, 12), (25, 12)]  # cantilever, x-z
BOXES = [((-100, 95, 0), (-20, 105, 80)), ((20, 95, 0), (100, 105, 80))]
BOXES.append(((-20, 95, 35), (20, 105, 80)))  # the bridge


def inside_city(p: np.ndarray) -> np.ndarray:
    """Whether points (N, 3) are strictly inside a building, from the shapes' definitions."""
    import shapely

    inside = np.zeros(len(p), dtype=bool)
    for lo, hi in BOXES:
        inside |= np.all((p > lo) & (p < hi), axis=1)
    in_profile = shapely.contains_xy(shapely.Polygon(PROFILE), p[:, 0], p[:, 2])
    return inside | (in_profile & (p[:, 1] > 30) & (p[:, 1] < 70))


def city_mesh() -> trimesh.Trimesh:
    """Wall with the skybridge gate, and the cantilever (ENU metres, z up)."""
    parts = [*(_box(lo, hi) for lo, hi in BOXES), cantilever()]  # piers, bridge, cantilever
    return trimesh.util.concatenate(parts)


Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # ENU -> glTF


def city_glb() -> bytes:
    """The city as a glTF binary the way the format has it: +Y up, north along -Z. Each part is
    its own node whose translation (in glTF axes) places it, so loading must apply the scene
    graph as well as turn the axes."""
    scene = trimesh.Scene()
    # odd parts are also turned in their node (30 degrees about the file's up axis, +Y), their
    # vertices stored turned back: only a loader that applies node rotations gets the city
    turn = trimesh.transformations.rotation_matrix(np.pi / 6, [0, 1, 0])
    for k, body in enumerate(city_mesh().split(only_watertight=False)):
        centre = body.bounds.mean(axis=0)
        local = body.copy()
        local.apply_translation(-centre)
        local.apply_transform(Y_UP)
        place = trimesh.transformations.translation_matrix(Y_UP[:3, :3] @ centre)
        if k % 2:
            local.apply_transform(np.linalg.inv(turn))
            place = place @ turn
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


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...k,...k", u, v)


def _point_segment(p, a, b):
    ab = b - a
    t = np.clip(_dot(p - a, ab) / np.maximum(_dot(ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _segment_segment(p1, q1, p2, q2):
    """Distance between segments: the clamped closest pair of the two lines, and (for parallel
    and clamped cases) the four end point to segment distances."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, b = _dot(d1, d1), _dot(d2, d2), _dot(d1, d2)
    c, f = _dot(d1, r), _dot(d2, r)
    den = a * e - b * b
    s = np.where(den > 1e-12 * a * e, np.clip((b * f - c * e) / np.where(den > 0, den, 1), 0, 1), 0)
    t = (b * s + f) / np.maximum(e, 1e-300)
    aa = np.where(a > 0, a, 1.0)  # a zero-length first segment: s = 0 (its ends cover it)
    s = np.where(t < 0, np.clip(-c / aa, 0, 1), np.where(t > 1, np.clip((b - c) / aa, 0, 1), s))
    t = np.clip(t, 0.0, 1.0)
    d = np.linalg.norm(p1 + s[..., None] * d1 - (p2 + t[..., None] * d2), axis=-1)
    ends = [_point_segment(p1, p2, q2), _point_segment(q1, p2, q2)]
    ends += [_point_segment(p2, p1, q1), _point_segment(q2, p1, q1)]
    return np.minimum.reduce([d, *ends])


def _in_triangle(x, t0, t1, t2, n):
    c0 = _dot(np.cross(t1 - x, t2 - x), n)
    c1 = _dot(np.cross(t2 - x, t0 - x), n)
    c2 = _dot(np.cross(t0 - x, t1 - x), n)
    return (c0 >= 0) & (c1 >= 0) & (c2 >= 0)


def _point_triangle(p, t0, t1, t2):
    n = np.cross(t1 - t0, t2 - t0)
    n = n / np.linalg.norm(n, axis=-1)[..., None]
    h = _dot(p - t0, n)
    foot = p - h[..., None] * n
    edges = [_point_segment(p, t0, t1), _point_segment(p, t1, t2), _point_segment(p, t2, t0)]
    return np.where(_in_triangle(foot, t0, t1, t2, n), np.abs(h), np.minimum.reduce(edges))


def brute_point(mesh: trimesh.Trimesh, p: np.ndarray) -> np.ndarray:
    """Unsigned distance of points (N, 3) to the nearest triangle."""
    t = mesh.triangles
    return _point_triangle(p[:, None], t[None, :, 0], t[None, :, 1], t[None, :, 2]).min(axis=1)


def brute_segment(mesh: trimesh.Trimesh, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of segments (M, 3) -> (M, 3) to the nearest triangle (0 when one crosses)."""
    t = mesh.triangles[None]
    t0, t1, t2 = t[:, :, 0], t[:, :, 1], t[:, :, 2]
    a, b = a[:, None], b[:, None]
    n = np.cross(t1 - t0, t2 - t0)
    da, db = _dot(a - t0, n), _dot(b - t0, n)
    x = a + (da / np.where(da != db, da - db, 1.0))[..., None] * (b - a)
    hit = (da * db <= 0) & (da != db) & _in_triangle(x, t0, t1, t2, n)
    d = np.minimum.reduce(
        [
            _point_triangle(a, t0, t1, t2),
            _point_triangle(b, t0, t1, t2),
            _segment_segment(a, b, t0, t1),
            _segment_segment(a, b, t1, t2),
            _segment_segment(a, b, t2, t0),
        ]
    )
    return np.where(hit, 0.0, d).min(axis=1)
