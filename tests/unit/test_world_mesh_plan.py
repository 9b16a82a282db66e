"""End to end in the mesh city (tests/unit/mesh_city.py): a GLB file named by a mission, loaded,
planned by ``gcs-planner plan``, and the flown legs measured against the true triangles. The gate
under the skybridge is the only way north: with the mesh the vehicle flies under the bridge; with
the prisms of the same buildings there is no path."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from mesh_city import brute_segment, city_glb, city_mesh, mission_yaml

from gcs_planner.cli import main
from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.loader import load_mission
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import check_endpoints, geometry_for, plan
from gcs_planner.world.mesh import MeshWorld

SAFETY_M = 8.0  # planner.safety_m.building of mission_yaml


@pytest.fixture(scope="module")
def mission_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("mesh_city")
    (d / "city.glb").write_bytes(city_glb())
    (d / "m.yaml").write_text(mission_yaml("city.glb"))
    return d / "m.yaml"


def test_plan_flies_under_the_bridge_and_clear_of_the_true_shapes(mission_file):
    out = mission_file.parent / "out"
    assert main(["plan", str(mission_file), "--out", str(out), "--quiet", "--seed", "5"]) == 0
    (v,) = json.loads((out / "report.json").read_text())["vehicles"]
    assert v["feasible"]
    w = np.array(v["waypoints_enu_m"])
    # the leg that crosses the wall's middle plane (y = 100) passes under the bridge (z 35..80)
    k = int(np.flatnonzero((w[:-1, 1] < 100) & (w[1:, 1] >= 100))[0])
    t = (100 - w[k, 1]) / (w[k + 1, 1] - w[k, 1])
    x, z = w[k, 0] + t * (w[k + 1, 0] - w[k, 0]), w[k, 2] + t * (w[k + 1, 2] - w[k, 2])
    assert abs(x) < 20 - SAFETY_M and z < 35 - SAFETY_M
    # every flown leg keeps the safety distance from the triangles: by the reference brute force
    # on the mesh as generated (not as loaded), and by the exact query a validator would call
    airborne = w[1:]  # the first leg is the vertical take-off from the launch pad
    mesh = city_mesh()
    ref = brute_segment(mesh, airborne[:-1], airborne[1:])
    assert ref.min() >= SAFETY_M - 1e-6
    exact = MeshWorld([(mesh.vertices, mesh.faces)])
    got = [exact.segment_distance_m(p, q) for p, q in zip(airborne[:-1], airborne[1:], strict=True)]
    np.testing.assert_allclose(got, ref, atol=1e-6)
    assert v["min_clearance_m"] == pytest.approx(brute_segment(mesh, w[:-1], w[1:]).min(), abs=0.01)


def test_the_same_buildings_as_prisms_leave_no_way_north(mission_file):
    mission = load_mission(mission_file)
    assert all(b.solid is not None for b in mission.world.buildings)
    prisms = replace(
        mission,
        world=replace(
            mission.world, buildings=tuple(replace(b, solid=None) for b in mission.world.buildings)
        ),
    )
    (v,) = prisms.vehicles
    geo = geometry_for(prisms, PlannerConfig(settings=prisms.planner))
    check_endpoints(v, v.start_m, geo)  # both ends are clear of the prisms: the path is not
    with pytest.raises(InfeasibleMissionError) as err:
        plan(prisms, np.random.default_rng(5))
    assert err.value.vehicle == "a"


def test_reference_bounds_refuse_a_mesh_world(mission_file, capsys):
    """Its lower bound would be computed on the enclosing prisms, which fill the gate."""
    assert main(["reference", str(mission_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "world.mesh" in err and "prism" in err and "\n" not in err
