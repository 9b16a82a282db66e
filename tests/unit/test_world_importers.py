"""GeoJSON and mesh importers, GeoJSON export and their round trips (world.importers, geojson)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.errors import MissionFileError
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.geojson import world_to_geojson
from gcs_planner.world.importers import (
    buildings_from_geojson,
    buildings_from_mesh,
    parse_height_m,
    world_to_mesh,
)
from gcs_planner.world.model import Building, NoFlyZone, WindZone, World

ORIGIN = Origin(47.3977, 8.5456, 488.0)


def _world() -> World:
    city = generate_city(
        CitySpec(size_m=(400, 300), keep_clear_m=((0, 0, 30),)), np.random.default_rng(4)
    )
    ell = Building(
        np.array([[500.0, 0], [540, 0], [540, 15], [515, 15], [515, 40], [500, 40]]), 33.5, "ell"
    )
    return World(
        buildings=(*city, ell),
        bounds_min_m=np.array([-50.0, -50, 0]),
        bounds_max_m=np.array([600.0, 400, 150]),
        wind_zones=(WindZone(np.array([200.0, 150]), 30.0, 20.0, name="gust"),),
        no_fly_zones=(
            NoFlyZone("fire", center_m=np.array([100.0, 100]), radius_m=40.0, ceiling_m=300.0),
            NoFlyZone("stadium", polygon_m=np.array([[300.0, 0], [350, 0], [330, 60]])),
        ),
    )


def test_geojson_round_trip_recovers_footprints_and_heights():
    world = _world()
    data = json.loads(json.dumps(world_to_geojson(world, ORIGIN)))  # must be plain JSON
    kinds = [f["properties"]["kind"] for f in data["features"]]
    assert kinds.count("building") == len(world.buildings)
    assert kinds.count("wind_zone") == 1 and kinds.count("no_fly_zone") == 2
    assert kinds.count("bounds") == 1
    nfz = [f for f in data["features"] if f["properties"]["kind"] == "no_fly_zone"]
    assert nfz[0]["properties"]["radius_m"] == 40.0 and nfz[1]["properties"]["ceiling_m"] is None
    back = buildings_from_geojson(data, ORIGIN)
    assert len(back) == len(world.buildings)
    for a, b in zip(world.buildings, back, strict=True):
        assert a.height_m == b.height_m
        assert a.footprint_m.shape == b.footprint_m.shape
        assert np.max(np.abs(a.footprint_m - b.footprint_m)) < 0.01
    lon0, lat0, lon1, lat1 = data["bbox"]
    assert lon0 < ORIGIN.lon_deg < lon1 and lat0 < ORIGIN.lat_deg < lat1


def _fc(*features):
    return {"type": "FeatureCollection", "features": list(features)}


def _poly(props, ring=None, kind="Polygon"):
    ring = ring or [[8.5456, 47.3977], [8.5458, 47.3977], [8.5458, 47.3979], [8.5456, 47.3977]]
    coords = [ring] if kind == "Polygon" else [[ring], [[[lon + 0.001, lat] for lon, lat in ring]]]
    return {
        "type": "Feature",
        "properties": props,
        "geometry": {"type": kind, "coordinates": coords},
    }


@pytest.mark.parametrize(
    ("props", "height"),
    [
        ({"height": 12}, 12.0),
        ({"height": "12 m"}, 12.0),
        ({"height": "40 ft"}, 12.192),
        ({"height": "7.5"}, 7.5),
        ({"building:levels": "4"}, 12.0),
        ({"building:levels": 3}, 9.0),
        ({}, 10.0),
        ({"height": 20, "building:levels": 2}, 20.0),
    ],
)
def test_height_conventions(props, height):
    (b,) = buildings_from_geojson(_fc(_poly(props)), ORIGIN)
    assert b.height_m == pytest.approx(height)
    assert len(b.footprint_m) == 3  # closing vertex dropped
    assert shapely.Polygon(b.footprint_m).exterior.is_ccw  # clockwise input is reversed


def test_multipolygon_points_and_zones():
    data = _fc(
        _poly({"height": 5, "name": "twin"}, kind="MultiPolygon"),
        {
            "type": "Feature",
            "properties": {"name": "tree"},
            "geometry": {"type": "Point", "coordinates": [8.5, 47.3]},
        },
        _poly({"kind": "no_fly_zone"}),
    )
    bs = buildings_from_geojson(data, ORIGIN)
    assert [b.name for b in bs] == ["twin#0", "twin#1"]
    assert bs[1].footprint_m[:, 0].min() > bs[0].footprint_m[:, 0].max()


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        ({"type": "Topology"}, "type", "FeatureCollection"),
        (
            _fc(_poly({}), _poly({"height": "tall"})),
            "features[1].properties.height",
            "not a height",
        ),
        (_fc(_poly({"height": -3})), "features[0].properties.height", "positive"),
        (
            _fc(_poly({"building:levels": "many"})),
            "features[0].properties.building:levels",
            "positive",
        ),
        (
            _fc(_poly({}, ring=[[8.5, 47.3], [8.6, 47.3], [8.5, 47.3]])),
            "features[0].geometry.coordinates",
            "3 distinct",
        ),
        (
            _fc(_poly({}, ring=[[47.3, 8.5], [47.3, 95.0], [47.4, 8.5]])),
            "features[0].geometry.coordinates",
            "out of range",
        ),
        (
            _fc(_poly({}, ring=[[8.5, 47.3], [8.501, 47.301], [8.501, 47.3], [8.5, 47.301]])),
            "features[0].geometry.coordinates",
            "simple polygon",
        ),
        (
            _fc(
                {
                    "type": "Feature",
                    "properties": {},
                    "geometry": {"type": "Polygon", "coordinates": [["x"]]},
                }
            ),
            "features[0].geometry.coordinates",
            "number pairs",
        ),
        (_fc("nope"), "features[0]", "Feature"),
    ],
)
def test_bad_features_name_the_feature(data, field, words):
    with pytest.raises(MissionFileError) as err:
        buildings_from_geojson(data, ORIGIN)
    assert err.value.field == field
    assert words in err.value.message


def test_parse_height_rejects_bools_and_nan():
    for bad in (True, "nan", float("inf"), "12 furlongs"):
        with pytest.raises(ValueError):
            parse_height_m(bad)


def test_mesh_round_trip_keeps_outlines_and_roofs():
    world = _world()
    mesh = world_to_mesh(world.buildings)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(
        sum(shapely.Polygon(b.footprint_m).area * b.height_m for b in world.buildings), rel=1e-9
    )
    ground = np.array([[-100.0, -100, 0], [700, -100, 0], [700, 500, 0], [-100, 500, 0]])
    import trimesh

    plane = trimesh.Trimesh(ground, [[0, 1, 2], [0, 2, 3]])
    back = buildings_from_mesh(trimesh.util.concatenate([mesh, plane]))
    assert len(back) == len(world.buildings)  # the ground plane is not a building
    key = lambda b: tuple(np.round(b.footprint_m.min(axis=0), 3))  # noqa: E731
    for a, b in zip(sorted(world.buildings, key=key), sorted(back, key=key), strict=True):
        assert b.height_m == pytest.approx(a.height_m)
        pa, pb = shapely.Polygon(a.footprint_m), shapely.Polygon(b.footprint_m)
        assert pa.symmetric_difference(pb).area < 1e-4
        assert len(b.footprint_m) == len(a.footprint_m)  # no spurious vertices


def test_empty_mesh_and_world():
    assert buildings_from_mesh(world_to_mesh([])) == ()


def test_shipped_downtown_extract_imports():
    from gcs_planner.mission.loader import missions_dir

    data = json.loads((missions_dir() / "downtown.geojson").read_text(encoding="utf-8"))
    bs = buildings_from_geojson(data, ORIGIN)
    assert 30 <= len(bs) <= 80
    heights = {b.height_m for b in bs}
    assert 10.0 in heights and len(heights) > 10  # default, levels and explicit heights all occur
    xy = np.concatenate([b.footprint_m for b in bs])
    assert np.all(np.abs(xy) < 600)  # metres about the origin, not degrees
    union = shapely.union_all([shapely.Polygon(b.footprint_m) for b in bs])
    assert union.distance(shapely.Point(0, 0)) >= 40  # the launch plaza is open


@pytest.mark.parametrize("file_type", ["stl", "obj", "ply"])
def test_mesh_file_formats_round_trip(file_type):
    import io

    import trimesh

    world = _world()
    blob = world_to_mesh(world.buildings).export(file_type=file_type)
    data = io.BytesIO(blob.encode() if isinstance(blob, str) else blob)
    mesh = trimesh.load(data, file_type=file_type, force="mesh")  # as the mission loader does
    back = buildings_from_mesh(mesh)
    assert len(back) == len(world.buildings)
    assert sorted(b.height_m for b in back) == pytest.approx(
        sorted(b.height_m for b in world.buildings)
    )
    area = sum(shapely.Polygon(b.footprint_m).area for b in back)
    assert area == pytest.approx(sum(shapely.Polygon(b.footprint_m).area for b in world.buildings))


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-70, 70),
    st.floats(-179, 179),
    st.lists(
        st.tuples(
            st.floats(-2500, 2500),
            st.floats(-2500, 2500),
            st.floats(0, np.pi),
            st.floats(2, 60),
            st.floats(2, 60),
            st.floats(0.5, 300),
        ),
        min_size=1,
        max_size=8,
    ),
)
def test_geojson_round_trip_anywhere(lat, lon, specs):
    origin = Origin(lat, lon, 100.0)
    buildings = []
    for x, y, a, w, h, height in specs:
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        fp = np.array([[0, 0], [w, 0], [w, h / 2], [w / 2, h / 2], [w / 2, h], [0, h]]) @ rot.T
        buildings.append(Building(fp + [x, y], height))
    world = World(tuple(buildings), np.array([-3000.0, -3000, 0]), np.array([3000.0, 3000, 300]))
    back = buildings_from_geojson(json.loads(json.dumps(world_to_geojson(world, origin))), origin)
    for a_, b_ in zip(buildings, back, strict=True):
        assert a_.height_m == b_.height_m
        assert np.max(np.abs(a_.footprint_m - b_.footprint_m)) < 0.01
