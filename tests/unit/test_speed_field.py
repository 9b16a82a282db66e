"""The slack field's fast paths give bit-identical tables to the straightforward arithmetic."""

from __future__ import annotations

import numpy as np
from tolerances import ATOL_FLOAT32_M, assert_close

from gcs_planner.planning import field as field_mod
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world import sdf
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.model import WindZone, World


def city_geometry(wind: tuple[WindZone, ...] = ()) -> WorldGeometry:
    spec = CitySpec(
        size_m=(400.0, 400.0),
        block_m=70.0,
        street_m=30.0,
        height_min_m=15.0,
        height_max_m=120.0,  # towers above the band and low blocks below it
        density=0.6,
        keep_clear_m=((0, 0, 30), (400, 400, 30)),
    )
    b = generate_city(spec, np.random.default_rng(7))
    world = World(b, np.array([-50.0, -50, 0]), np.array([450.0, 450, 150]), wind, ())
    return WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)


def columns(n: int = 200) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    xy = np.stack([400 * t, 400 * t], -1)
    lat = np.linspace(-30.0, 30.0, 31)
    normal = np.array([-1.0, 1.0]) / np.sqrt(2.0)
    return (xy[:, None] + lat[None, :, None] * normal).reshape(-1, 2)


def plain_box_slack(geo: WorldGeometry, cxy: np.ndarray, z: np.ndarray, req: float, cap: float):
    """The per-pair combine over all altitudes, reduced row by row (the reference)."""
    b = geo.buildings
    out = np.full((len(cxy), len(z)), cap)
    ground = np.concatenate([cxy, np.zeros((len(cxy), 1))], axis=1)
    ip, ib, _ = b.near_pairs(ground, req + cap)
    bx = b._box[ib]
    dh = sdf.box_sd(cxy[ip, 0], cxy[ip, 1], bx[:, 0], bx[:, 1], bx[:, 2], bx[:, 3])
    dv = sdf.vertical_sd(z[None, :], bx[:, 4:5], bx[:, 5:6])
    d = np.minimum(sdf.combine_3d(np.broadcast_to(dh[:, None], dv.shape), dv), req + cap) - req
    for k in range(ip.size):
        out[ip[k]] = np.minimum(out[ip[k]], d[k])
    return out, (dh > 0) & (bx[:, 4] <= z.min()) & (bx[:, 5] >= z.max())


def test_box_slack_equals_the_plain_per_pair_combine() -> None:
    geo = city_geometry()
    cxy = columns()
    z = np.minimum(10.0 + 2.0 * np.arange(50), 100.0)
    want, flat = plain_box_slack(geo, cxy, z, 8.0, 8.0)
    assert flat.any() and (~flat).any()  # both the one-value pairs and the others occur
    got = field_mod._box_building_slack(geo, cxy, z, 8.0, 8.0)
    assert got is not None and (got < 0).any()
    assert_close(got, want)


def test_wind_columns_beyond_the_cap_are_skipped_without_changing_the_table() -> None:
    wind = (
        WindZone(np.array([200.0, 200.0]), 40.0, 20.0, 0.0, 1000.0),
        WindZone(np.array([120.0, 100.0]), 25.0, 20.0, 30.0, 70.0),
    )
    geo = city_geometry(wind)
    n = 200
    t = np.linspace(0.0, 1.0, n)
    route = np.stack([400 * t, 400 * t], -1)
    normal = np.tile(np.array([[-1.0, 1.0]]) / np.sqrt(2.0), (n, 1))
    f = SlackField.build(geo, route, normal, 30.0, 10.0, 100.0, step_m=2.0)
    bare = SlackField.build(city_geometry(), route, normal, 30.0, 10.0, 100.0, step_m=2.0)
    s, nl, nz = f.slack.shape
    lat = -30.0 + 2.0 * np.arange(nl)
    z = np.minimum(10.0 + 2.0 * np.arange(nz), 100.0)
    xy = route[:, None, :] + normal[:, None, :] * lat[None, :, None]
    want = bare.slack.astype(float)
    for zone in wind:  # every column, as before the skip
        dh = np.hypot(xy[..., 0] - zone.center_m[0], xy[..., 1] - zone.center_m[1]) - zone.radius_m
        dv = sdf.vertical_sd(z, np.full_like(z, zone.floor_m), np.full_like(z, zone.ceiling_m))
        want = np.minimum(want, np.minimum(sdf.combine_3d(dh[:, :, None], dv[None, None]), 8.0))
    assert (want < bare.slack).any()  # the zones matter somewhere
    assert_close(f.slack, want.astype(np.float32), atol=ATOL_FLOAT32_M)


def test_deficit_sum_with_a_lateral_bound_skips_only_no_ops() -> None:
    geo = city_geometry()
    s = 150
    t = np.linspace(0.0, 1.0, s)
    route = np.stack([400 * t, 400 * t], -1)
    normal = np.tile(np.array([[-1.0, 1.0]]) / np.sqrt(2.0), (s, 1))
    f = SlackField.build(geo, route, normal, 32.0, 10.0, 100.0, step_m=2.0)
    rng = np.random.default_rng(3)
    lat = rng.uniform(-30.0, 30.0, (9, s))
    alt = rng.uniform(0.0, 110.0, (9, s))  # some altitudes off the grid
    need = rng.uniform(0.5, 3.0, 9)
    want = f.deficit_sum(lat, alt, need)
    assert want.max() > 0.0
    assert_close(f.deficit_sum(lat, alt, need, 30.0), want)
    # a bound reaching the grid's edge keeps the full path
    assert_close(f.deficit_sum(lat, alt, need, 32.0), want)


def test_tube_slack_is_the_exact_distance_to_the_other_paths_less_the_radius() -> None:
    """The field's tube term (compiled, with columns far from a segment skipped) against the
    plain point-to-segment distance of every node to every segment."""
    from gcs_planner.planning import kernels
    from gcs_planner.planning.separation import segment_distances

    rng = np.random.default_rng(3)
    cxy = columns(60)
    z = np.linspace(10.0, 100.0, 19)
    a = rng.uniform([0, 0, 10], [400, 400, 100], (12, 3))
    b = a + rng.uniform(-120, 120, (12, 3))
    b[3] = a[3]  # a degenerate segment (a point) too
    cap, radius = 8.0, 16.0
    before = np.minimum(rng.uniform(-3.0, 12.0, (len(cxy), len(z))), cap)  # other terms
    got = before.copy()
    kernels.tube_column_slack(got, cxy, z, a, b, radius)
    nodes = np.concatenate([np.repeat(cxy, len(z), axis=0), np.tile(z, len(cxy))[:, None]], axis=1)
    d = segment_distances(nodes[:, None], nodes[:, None], a[None], b[None]).min(axis=1)
    want = np.minimum(before, (d - radius).reshape(len(cxy), len(z)))
    assert (want < before).any() and (want == before).any()  # both near and far nodes occur
    assert_close(got, want, atol=1e-9)
