"""Whole-mission consistency checks that no single schema object can make.

Duplicate ids and names, starts and goals outside the bounds or inside a building or a no-fly zone,
altitudes outside the band, ranges shorter than the straight line. Each failure is a
MissionFileError pointing at the offending field's line.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from shapely.geometry import Point, Polygon

from gcs_planner.errors import MissionFileError
from gcs_planner.mission.model import Mission
from gcs_planner.mission.yaml_lines import format_path, line_of


def _inside_building(mission: Mission, p: np.ndarray) -> int | None:
    pt = Point(float(p[0]), float(p[1]))
    for i, b in enumerate(mission.world.buildings):
        lo, hi = b.footprint_m.min(axis=0), b.footprint_m.max(axis=0)
        if not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]):
            continue
        if p[2] <= b.height_m and Polygon(b.footprint_m).covers(pt):
            return i
    return None


def _inside_zone(mission: Mission, p: np.ndarray) -> str | None:
    for z in mission.world.no_fly_zones:
        if not (z.floor_m <= p[2] <= z.ceiling_m):
            continue
        if z.is_circle:
            assert z.center_m is not None and z.radius_m is not None
            if np.hypot(*(p[:2] - z.center_m)) <= z.radius_m:
                return z.name
        elif Polygon(z.outline_m()).covers(Point(float(p[0]), float(p[1]))):
            return z.name
    return None


def check_mission(
    mission: Mission, *, lines: dict[tuple[Any, ...], int] | None = None, file: str | None = None
) -> None:
    lines = lines or {}

    def fail(path: tuple[Any, ...], message: str) -> None:
        raise MissionFileError(
            message, file=file, line=line_of(lines, path), field=format_path(path)
        )

    seen_ids: dict[int, int] = {}
    seen_names: dict[str, int] = {}
    lo, hi = mission.world.bounds_min_m, mission.world.bounds_max_m
    band = (mission.planner.altitude_min_m, mission.planner.altitude_max_m)
    for i, v in enumerate(mission.vehicles):
        if v.sysid in seen_ids:
            fail(
                ("vehicles", i, "sysid"),
                f"duplicate system id {v.sysid} (also vehicles[{seen_ids[v.sysid]}])",
            )
        seen_ids[v.sysid] = i
        if v.name in seen_names:
            fail(
                ("vehicles", i, "name"),
                f"duplicate name '{v.name}' (also vehicles[{seen_names[v.name]}])",
            )
        seen_names[v.name] = i
        for key, p in (("start", v.start_m), ("goal", v.goal_m)):
            field = (
                f"{key}_m" if (("vehicles", i, f"{key}_m") in lines or not lines) else f"{key}_lla"
            )
            path = ("vehicles", i, field)
            if np.any(p[:2] < lo[:2]) or np.any(p[:2] > hi[:2]):
                fail(
                    path,
                    f"{key} ({p[0]:.0f}, {p[1]:.0f}) is outside the world bounds "
                    f"[{lo[0]:.0f}, {hi[0]:.0f}] x [{lo[1]:.0f}, {hi[1]:.0f}]",
                )
            on_ground = p[2] < 1.0
            if not on_ground and not band[0] <= p[2] <= band[1]:
                fail(
                    path,
                    f"{key} altitude {p[2]:.1f} m is outside the altitude band "
                    f"[{band[0]:.0f}, {band[1]:.0f}] m (use 0 for a point on the ground)",
                )
            b = _inside_building(mission, p)
            if b is not None:
                name = mission.world.buildings[b].name or f"#{b}"
                fail(
                    path,
                    f"{key} is inside building {name} (height {mission.world.buildings[b].height_m:.0f} m)",
                )
            z = _inside_zone(mission, p)
            if z is not None:
                fail(path, f"{key} is inside no-fly zone '{z}'")
        straight = float(np.linalg.norm(v.goal_m - v.start_m))
        if v.range_m < straight:
            fail(
                ("vehicles", i, "range_m"),
                f"{v.range_m:.0f} m is shorter than the straight-line distance {straight:.0f} m from start to goal",
            )
        if v.final_action == "rtl":
            fail(
                ("vehicles", i, "final_action"),
                "final_action 'rtl' is not supported: the return home would be flown at the "
                "autopilot's RTL altitude along a line the planner never checked; use 'land' "
                "(at the goal) or 'loiter'",
            )
        if v.takeoff_altitude_m > band[1]:
            fail(
                ("vehicles", i, "takeoff_altitude_m"),
                f"{v.takeoff_altitude_m:.0f} m is above the altitude band's ceiling {band[1]:.0f} m",
            )
