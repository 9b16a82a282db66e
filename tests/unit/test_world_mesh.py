"""Buildings flown as meshes (world.mesh): exact fcl distances checked against a brute force, the
inside test, the planner's leg checks in a city with a bridge and an overhang, and the GLB
(Y-up) import."""

from __future__ import annotations

import io
import json
import struct
from dataclasses import replace

import numpy as np
import pytest
import shapely
import trimesh
from mesh_city import (
    GROUND_FOOTPRINT,
    brute_point,
    brute_segment,
    cantilever,
    city_glb,
    city_mesh,
    inside_city,
)

from gcs_planner.errors import MissionFileError
from gcs_planner.mission.loader import load_mission_text
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.importers import (
    buildings_from_mesh,
    mesh_to_enu,
    mesh_up_axis,
    prism_solid,
)
from gcs_planner.world.mesh import MeshWorld, building_obstacles
from gcs_planner.world.model import Building, World
from gcs_planner.world.query import PrismSet


def test_brute_force_agrees_with_dense_sampling():
    """The reference itself: a segment's distance is at most its densest sample's, and within
    half a sample spacing of it."""
    mesh = city_mesh()
    rng = np.random.default_rng(0)
    a = rng.uniform([-60, 0, 0], [60, 120, 60], (12, 3))
    b = a + rng.normal(0, 20, (12, 3))
    exact = brute_segment(mesh, a, b)
    t = np.linspace(0, 1, 1001)
    for i in range(len(a)):
        pts = a[i] + t[:, None] * (b[i] - a[i])
        sampled = brute_point(mesh, pts).min()
        step = np.linalg.norm(b[i] - a[i]) / 1000
        assert exact[i] <= sampled + 1e-9
        assert exact[i] >= sampled - step / 2 - 1e-9


# ---- exactness ------------------------------------------------------------------------------------


def _hard_segments(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random legs plus the degenerate ones: grid-aligned, parallel to faces, mid-points on
    roof diagonals and edges, vertical legs, points (zero length)."""
    a = [rng.uniform([-110, -20, 0], [110, 130, 90], (300, 3))]
    b = [a[0] + rng.normal(0, 25, (300, 3))]
    grid = rng.integers([-110, -20, 0], [110, 130, 90], (300, 3)).astype(float)
    step = rng.integers(-20, 21, (300, 3)).astype(float)
    step[::3, 2] = 0.0  # level legs, parallel to roofs and floors
    step[1::3, :2] = 0.0  # vertical legs
    a.append(grid - step)
    b.append(grid + step)
    # mid-points on the bridge's and the cantilever's roof diagonals and edges, level
    s = rng.integers(1, 10, 200) / 10
    mids = np.c_[-20 + 40 * s, 95 + 10 * s, rng.integers(81, 100, 200)]
    mids[100:] = np.c_[5 + 40 * s[100:], 30 + 40 * s[100:], rng.integers(41, 60, 100)]
    d = np.array([[1.0, 0, 0], [0, 1, 0], [1, -1, 0], [1, 1, 0]])[rng.integers(0, 4, 200)]
    d *= rng.integers(1, 10, 200)[:, None]
    a.append(mids - d)
    b.append(mids + d)
    a.append(grid[:20])
    b.append(grid[:20])  # points
    return np.concatenate(a), np.concatenate(b)


def test_segment_distance_is_exact():
    mesh = city_mesh()
    world = MeshWorld([(mesh.vertices, mesh.faces)])
    a, b = _hard_segments(np.random.default_rng(1))
    ref = brute_segment(mesh, a, b)
    got = np.array([world.segment_distance_m(p, q) for p, q in zip(a, b, strict=True)])
    clear = ref > 1e-9
    assert clear.sum() > 600 and (~clear).sum() > 50  # both kinds are exercised
    np.testing.assert_allclose(np.abs(got[clear]), ref[clear], rtol=0, atol=1e-9)
    # off every surface, a leg is inside a body (negative) exactly when its first end is
    np.testing.assert_array_equal(got[clear] < 0, inside_city(a[clear]))
    assert inside_city(a[clear]).sum() >= 5  # legs wholly inside a body occur
    assert np.all(got[~clear] < 0)  # touching or crossing: a collision, never clear


def test_segment_distance_minus_radius_is_the_swept_sphere():
    mesh = city_mesh()
    world = MeshWorld([(mesh.vertices, mesh.faces)])
    a, b = np.array([0.0, 60, 20]), np.array([0.0, 140, 20])
    d = world.segment_distance_m(a, b)
    assert d == pytest.approx(brute_segment(mesh, a[None], b[None])[0], abs=1e-9)
    assert world.segment_distance_m(a, b, radius_m=2.0) == pytest.approx(d - 2.0)


def test_point_distance_is_exact_and_signed():
    """Exact against the brute force; negative exactly inside the analytic shapes, including
    grid points whose vertical ray runs through edges and corners of the triangles."""
    mesh = city_mesh()
    world = MeshWorld.from_buildings(buildings_from_mesh(mesh))
    rng = np.random.default_rng(2)
    p = np.concatenate(
        [
            rng.uniform([-110, -20, -5], [110, 130, 90], (3000, 3)),
            rng.integers([-105, -20, 0], [106, 130, 90], (3000, 3)).astype(float),
            np.c_[rng.integers(0, 50, (500, 2)), rng.uniform(0, 45, 500)] + [0, 25, 0],
        ]
    )
    d = world.signed_distance(p, 1e6)
    np.testing.assert_allclose(np.abs(d), brute_point(mesh, p), rtol=0, atol=1e-9)
    inside = inside_city(p)
    on_surface = np.abs(d) < 1e-9
    assert inside.sum() > 500
    np.testing.assert_array_equal(d[~on_surface] < 0, inside[~on_surface])


def test_prism_buildings_as_meshes_answer_as_the_prism_set():
    """The same interface, the same meaning: a prism city as the triangles of its extrusions,
    and as a mesh world of prism buildings (which keeps the prism kernels for points), gives the
    prism set's signed distances and near pairs; its exact leg clearances are never above the
    prism set's branch and bound, by at most its 0.05 m tolerance below."""
    bs = generate_city(
        CitySpec(size_m=(200, 200), keep_clear_m=((0, 0, 20),)), np.random.default_rng(3)
    )
    bs = (*bs, Building(np.array([[250.0, 0], [290, 0], [270, 30]]), 22.0, "triangle"))
    prisms = PrismSet.from_buildings(bs)
    solids = [prism_solid(b) for b in bs]
    triangles = MeshWorld([(x.vertices_m, x.faces) for x in solids])  # every body as triangles
    kernels = MeshWorld.from_buildings(bs)  # prism buildings keep the prism kernels
    assert kernels._prism_body[:-1].all() and not triangles._prism_body.any()  # noqa: SLF001
    rng = np.random.default_rng(4)
    p = rng.uniform([-20, -20, 0], [300, 220, 60], (4000, 3))
    want = prisms.signed_distance(p, 30.0)
    ip, ib, d = prisms.near_pairs(p, 8.0)
    pairs = {(int(i), int(k)) for i, k in zip(ip, ib, strict=True)}
    for meshes in (triangles, kernels):
        np.testing.assert_allclose(meshes.signed_distance(p, 30.0), want, atol=1e-9)
        jp, jb, e = meshes.near_pairs(p, 8.0)
        assert {(int(i), int(k)) for i, k in zip(jp, jb, strict=True)} == pairs
        np.testing.assert_allclose(np.sort(d), np.sort(e), atol=1e-9)
    a = rng.uniform([-20, -20, 5], [300, 220, 60], (300, 3))
    b = a + rng.normal(0, 30, (300, 3))
    exact = kernels.segment_clearance(a, b, 15.0)
    np.testing.assert_allclose(triangles.segment_clearance(a, b, 15.0), exact, atol=1e-9)
    approx = prisms.segment_clearance(a, b, 15.0)
    clear = exact > 0
    assert clear.sum() > 100
    assert np.all(approx[clear] - exact[clear] >= -1e-9)
    assert np.all(approx[clear] - exact[clear] <= 0.05)
    assert np.all(approx[~clear] <= 1e-9)


def test_legs_inside_and_open_bodies():
    box = trimesh.creation.box(
        (20.0, 10, 30), trimesh.transformations.translation_matrix((10, 5, 15))
    )
    board = trimesh.Trimesh(
        [[50.0, 0, 0], [60, 0, 0], [60, 0, 20], [50, 0, 20]], [[0, 1, 2], [0, 2, 3]]
    )
    world = MeshWorld([(box.vertices, box.faces), (board.vertices, board.faces)])
    assert world.watertight == (True, False)
    assert world.segment_distance_m([5, 5, 5], [15, 5, 5]) == pytest.approx(-5.0)  # inside
    assert world.segment_distance_m([5, 5, 5], [5, 5, 50]) < 0  # through the roof
    assert world.point_distance_m([10, 5, 20]) == pytest.approx(-5.0)
    # an open surface has no inside: distances are never negative, crossing it is contact
    assert world.point_distance_m([55, 1, 10]) == pytest.approx(1.0)
    assert world.point_distance_m([55, -1, 10]) == pytest.approx(1.0)
    assert world.segment_distance_m([55, -5, 10], [55, 5, 10]) < 0
    assert world.segment_distance_m([40, 0, 10], [45, 0, 10]) == pytest.approx(5.0)
    assert MeshWorld([]).segment_distance_m([0, 0, 0], [1, 1, 1]) == np.inf
    # a closed box with one triangle turned inside out has no trustworthy inside either, and
    # a box whose corners are repeated per face (unshared indices) is still found closed
    flipped = box.faces.copy()
    flipped[0] = flipped[0][::-1]
    assert MeshWorld([(box.vertices, flipped)]).watertight == (False,)
    soup = box.vertices[box.faces].reshape(-1, 3)
    assert MeshWorld([(soup, np.arange(len(soup)).reshape(-1, 3))]).watertight == (True,)


# ---- the city: what prisms forbid and what they wrongly allow -------------------------------


def _world(buildings) -> World:
    return World(tuple(buildings), np.array([-100.0, -20, 0]), np.array([100.0, 220, 100]))


def _geometry(buildings) -> WorldGeometry:
    return WorldGeometry.build(_world(buildings), building_required_m=8.0, no_fly_margin_m=5.0)


def test_only_the_mesh_lets_a_leg_under_the_bridge():
    bs = buildings_from_mesh(city_mesh())
    mesh_geo = _geometry(bs)
    prism_geo = _geometry([replace(b, solid=None) for b in bs])
    assert isinstance(mesh_geo.buildings, MeshWorld)
    assert type(prism_geo.buildings) is PrismSet  # prisms stay the fast path
    a, b = np.array([[0.0, 85, 20]]), np.array([[0.0, 160, 20]])  # through the gate at 20 m
    assert mesh_geo.legs_clear(a, b, 0.0)[0]
    assert mesh_geo.leg_margins(a, b, 10.0)[0] == pytest.approx(15.0 - 8.0)  # deck at 35 m
    assert not prism_geo.legs_clear(a, b, 0.0)[0]  # the bridge's prism stands on the ground
    assert prism_geo.leg_margins(a, b)[0] < -8.0
    over = np.array([[0.0, 85, 90]]), np.array([[0.0, 160, 90]])  # 10 m over the wall: both
    assert mesh_geo.legs_clear(*over, 0.0)[0] and prism_geo.legs_clear(*over, 0.0)[0]


def test_a_ground_footprint_prism_misses_the_overhang():
    """The cantilever's floors reach 20 m beyond its ground footprint. A leg 25 m from the
    footprint passes the prism test of that footprint (an OSM footprint's prism), but it runs
    5 m from the true building: the mesh rejects it. The mesh importer's own prism (outline of
    the whole projection) is conservative and rejects it too."""
    body = cantilever()
    (bld,) = buildings_from_mesh(body)
    ground = Building(GROUND_FOOTPRINT, 40.0, "osm footprint")
    a, b = np.array([[0.0, 0, 20]]), np.array([[0.0, 90, 20]])
    assert _geometry([ground]).legs_clear(a, b, 0.0)[0]  # wrongly allowed
    assert not _geometry([bld]).legs_clear(a, b, 0.0)[0]
    assert _geometry([bld]).buildings.segment_clearance(a, b, 100.0)[0] == pytest.approx(5.0)
    assert not _geometry([replace(bld, solid=None)]).legs_clear(a, b, 0.0)[0]
    # and beneath the overhang, 4 m under its floor and 12 m from the ground floor's wall, the
    # mesh sees 4 m where the projection's prism sees the inside of a building
    under = np.array([8.0, 50, 8])
    assert _geometry([bld]).buildings.signed_distance(under[None], 50.0)[0] == pytest.approx(4.0)
    assert _geometry([replace(bld, solid=None)]).buildings.signed_distance(under[None], 50.0)[0] < 0


def test_building_obstacles_picks_the_backend():
    prism = Building(np.array([[0.0, 0], [10, 0], [10, 10], [0, 10]]), 10.0)
    assert type(building_obstacles([prism])) is PrismSet
    (bld,) = buildings_from_mesh(cantilever())
    mixed = building_obstacles([prism, bld])
    assert isinstance(mixed, MeshWorld) and mixed.n == 2
    assert mixed.point_distance_m([5.0, 5, 15]) == pytest.approx(5.0)  # the prism, meshed


# ---- the GLB import: scene graph and Y-up -------------------------------------------------------


def _glb_json(blob: bytes) -> dict:
    (length,) = struct.unpack("<I", blob[12:16])
    return json.loads(blob[20 : 20 + length])


def test_glb_is_y_up_and_imports_to_the_same_city():
    blob = city_glb()
    # the file is what glTF specifies: heights along +Y, north along -Z (read from its JSON)
    nodes = [n for n in _glb_json(blob)["nodes"] if "matrix" in n or "translation" in n]
    tx = [
        np.array(n["matrix"]).reshape(4, 4).T[:3, 3] if "matrix" in n else n["translation"]
        for n in nodes
    ]
    assert sum("matrix" in n and abs(n["matrix"][0] - 1) > 0.1 for n in nodes) == 2  # turned
    bridge = [t for t in tx if abs(t[0]) < 1e-9 and abs(t[1] - 57.5) < 1e-9]
    assert len(bridge) == 1 and bridge[0][2] == pytest.approx(-100.0)
    loaded = trimesh.load(io.BytesIO(blob), file_type="glb")
    assert isinstance(loaded, trimesh.Scene)
    enu = mesh_to_enu(loaded, up_axis=mesh_up_axis("city.glb"))
    key = lambda b: tuple(np.round(b.footprint_m.min(axis=0), 1))  # noqa: E731
    got = sorted(buildings_from_mesh(enu), key=key)
    want = sorted(buildings_from_mesh(city_mesh()), key=key)
    assert len(got) == len(want) == 4
    for g, w in zip(got, want, strict=True):
        assert g.height_m == pytest.approx(w.height_m)
        assert (
            shapely.Polygon(g.footprint_m).symmetric_difference(shapely.Polygon(w.footprint_m)).area
            < 1e-3  # glTF stores float32: micrometres at 100 m
        )
        assert g.solid is not None and w.solid is not None
        np.testing.assert_allclose(
            np.sort(g.solid.vertices_m, axis=0), np.sort(w.solid.vertices_m, axis=0), atol=1e-4
        )
    # read as z up, the same file would stand the city on its side (heights along y)
    side = mesh_to_enu(loaded, up_axis="z")
    np.testing.assert_allclose(side.bounds[:, 1:], [[0, -105], [80, -30]], atol=1e-4)


def test_mesh_unit_and_up_axis_in_the_mission_file(tmp_path):
    mesh = city_mesh()
    mesh.apply_scale(100.0)  # a file in centimetres
    (tmp_path / "cm.ply").write_bytes(mesh.export(file_type="ply"))
    text = """
name: units
origin: {lat_deg: 47.4, lon_deg: 8.5, alt_m: 400.0}
world:
  mesh: cm.ply
  mesh_unit_m: 0.01
%s
vehicles:
  - {name: a, sysid: 1, start_m: [0, 0, 0], goal_m: [0, 200, 20], speed_mps: {min: 4, max: 12},
     range_m: 2000, turn_radius_m: 10}
"""
    m = load_mission_text(text % "", file="m.yaml", base=tmp_path)
    assert sorted(b.height_m for b in m.world.buildings) == pytest.approx([40, 80, 80, 80])
    with pytest.raises(MissionFileError, match="mesh_up_axis"):
        load_mission_text(text % "  mesh_up_axis: x", file="m.yaml", base=tmp_path)
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(MissionFileError, match="empty.obj") as err:
        load_mission_text((text % "").replace("cm.ply", "empty.obj"), file="m.yaml", base=tmp_path)
    assert "\n" not in str(err.value) and err.value.field == "world.mesh"


def test_inflated_bodies_read_that_much_closer():
    (bld,) = buildings_from_mesh(cantilever())
    plain, grown = MeshWorld.from_buildings([bld]), MeshWorld.from_buildings([bld], inflate_m=2.0)
    p = np.array([[0.0, 50, 20], [8, 50, 8], [60, 50, 50]])
    np.testing.assert_allclose(grown.signed_distance(p, 50.0), plain.signed_distance(p, 50.0) - 2)
    a, b = np.array([[0.0, 0, 20]]), np.array([[0.0, 90, 20]])
    assert grown.segment_clearance(a, b, 50.0)[0] == pytest.approx(3.0)
    assert grown.point_distance_m([0, 50, 20]) == pytest.approx(3.0)
    _, _, d = grown.near_pairs(p, 4.0)
    np.testing.assert_allclose(d, [3.0, 2.0])


def test_sloped_walls_are_where_the_triangles_are():
    """A pyramid (base 40 m x 40 m, apex 40 m up). Legs are measured to its sloped faces
    (exactly, by the brute force); a level leg 15 m north of the axis at 30 m is 8.9 m from the
    north face and clears the 8 m safety distance, where the prism of its base outline and top
    height has it inside."""
    base = [[-20.0, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]]
    pyramid = trimesh.convex.convex_hull(np.array([*base, [0.0, 0, 40]]))
    (bld,) = buildings_from_mesh(pyramid)
    a, b = np.array([[-50.0, 5, 40]]), np.array([[50.0, 5, 40]])
    assert _geometry([bld]).buildings.segment_clearance(a, b, 100.0)[0] == pytest.approx(
        brute_segment(pyramid, a, b)[0], abs=1e-9
    )
    side = (
        np.array([[-50.0, 15, 30]]),
        np.array([[50.0, 15, 30]]),
    )  # 15 m north, 10 m below the apex
    d = float(brute_segment(pyramid, *side)[0])
    assert d > 8.0  # the slope falls away from the leg
    assert _geometry([bld]).legs_clear(*side, 0.0)[0]
    assert not _geometry([replace(bld, solid=None)]).legs_clear(*side, 0.0)[0]


def test_one_body_per_building_and_one_per_shared_solid():
    bs = generate_city(CitySpec(size_m=(300, 300)), np.random.default_rng(6))
    assert MeshWorld.from_buildings(bs).n == len(bs)  # prisms: one extrusion each
    (bld,) = buildings_from_mesh(cantilever())
    parts = [bld, replace(bld, name="second outline of the same body")]
    assert MeshWorld.from_buildings(parts).n == 1


def test_large_and_small_bodies_take_their_paths_and_both_are_exact():
    """Bodies of more than 256 triangles are measured by fcl, smaller ones in numpy: a detailed
    dome (320 triangles) and a 12-triangle box side by side, against the brute force."""
    dome = trimesh.creation.icosphere(subdivisions=2, radius=15.0)
    dome.apply_translation((0, 0, 10))
    box = trimesh.creation.box(
        (10.0, 10, 20), trimesh.transformations.translation_matrix((30, 0, 10))
    )
    world = MeshWorld([(dome.vertices, dome.faces), (box.vertices, box.faces)])
    assert world._tri_bucket.tolist()[0] == -1 and world._tri_bucket.tolist()[1] >= 0  # noqa: SLF001
    rng = np.random.default_rng(7)
    p = rng.uniform([-25, -25, -5], [45, 25, 35], (600, 3))
    d = world.signed_distance(p, 1e3)
    both = trimesh.util.concatenate([dome, box])
    np.testing.assert_allclose(np.abs(d), brute_point(both, p), atol=1e-9)
    inside = (np.linalg.norm(p - (0, 0, 10), axis=1) < 14.5) | np.all(
        (p > (25, -5, 0)) & (p < (35, 5, 20)), axis=1
    )
    outside = (np.linalg.norm(p - (0, 0, 10), axis=1) > 15.0) & ~np.all(
        (p >= (25, -5, 0)) & (p <= (35, 5, 20)), axis=1
    )
    assert np.all(d[inside] < 0) and np.all(d[outside] > 0)
    ip, ib, e = world.near_pairs(p, 5.0)
    for body, mesh in ((0, dome), (1, box)):
        sel = ib == body
        np.testing.assert_allclose(np.abs(e[sel]), brute_point(mesh, p[ip[sel]]), atol=1e-9)
