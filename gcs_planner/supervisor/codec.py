"""PURE the JSON of plans and zones, as the journal writes them (``daemon.journal``) and the team
supervisor (``supervisor.team``) serialises what it owns: zones in the mission schema's vocabulary
(``ZoneModel``, ENU metres, validated on the way back), plans with their vehicles' paths. No I/O."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from gcs_planner.mission.schema import ZoneModel
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.world.model import NoFlyZone


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _arr(a: np.ndarray | None) -> list[Any] | None:
    return None if a is None else np.asarray(a, dtype=float).round(4).tolist()


def zone_to_json(z: NoFlyZone) -> dict[str, Any]:
    """A zone in the mission schema's vocabulary (``ZoneModel``, ENU metres)."""
    out: dict[str, Any] = {"name": z.name, "floor_m": z.floor_m, "ceiling_m": _num(z.ceiling_m)}
    if z.polygon_m is not None:
        out["polygon_m"] = np.asarray(z.polygon_m, dtype=float).tolist()
    else:
        assert z.center_m is not None
        out["circle"] = {
            "center_m": np.asarray(z.center_m, dtype=float).tolist(),
            "radius_m": z.radius_m,
        }
    return out


def zone_from_json(d: dict[str, Any]) -> NoFlyZone:
    """The inverse of :func:`zone_to_json`, validated by the same model as a mission file's zones
    (so a journal cannot bring back a zone the API would refuse). Raises ValueError."""
    d = {k: v for k, v in d.items() if k not in ("since_s", "until_s")}
    if "center_m" in d:  # journals written before zones used the mission vocabulary
        d["circle"] = {"center_m": d.pop("center_m"), "radius_m": d.pop("radius_m")}
    try:
        z = ZoneModel.model_validate(d)
    except ValidationError as exc:
        raise ValueError(f"zone {d.get('name')!r}: {exc.errors()[0]['msg']}") from exc
    ceiling = z.ceiling_or_inf_m
    if z.circle is not None:
        assert z.circle.center_m is not None
        return NoFlyZone(
            z.name,
            center_m=np.asarray(z.circle.center_m, dtype=float),
            radius_m=z.circle.radius_m,
            floor_m=z.floor_m,
            ceiling_m=ceiling,
        )
    return NoFlyZone(
        z.name, polygon_m=np.asarray(z.polygon_m, dtype=float), floor_m=z.floor_m, ceiling_m=ceiling
    )


def vehicle_plan_to_json(v: VehiclePlan) -> dict[str, Any]:
    return {
        "name": v.name,
        "sysid": v.sysid,
        "waypoints_m": _arr(v.waypoints_m),
        "length_m": v.length_m,
        "cruise_speed_mps": v.cruise_speed_mps,
        "feasible": v.feasible,
        "cost": _num(v.cost),
        "min_clearance_m": _num(v.min_clearance_m),
        "smoothed_m": _arr(v.smoothed_m),
        "control_points_m": _arr(v.control_points_m),
        "evaluations": v.evaluations,
        "infeasible_reason": v.infeasible_reason,
    }


def vehicle_plan_from_json(d: dict[str, Any]) -> VehiclePlan:
    def arr(key: str) -> np.ndarray:
        return np.asarray(d.get(key) or np.zeros((0, 3)), dtype=float)

    return VehiclePlan(
        name=d["name"],
        sysid=int(d["sysid"]),
        waypoints_m=arr("waypoints_m"),
        length_m=float(d["length_m"]),
        cruise_speed_mps=float(d["cruise_speed_mps"]),
        feasible=bool(d["feasible"]),
        cost=math.inf if d.get("cost") is None else float(d["cost"]),
        min_clearance_m=math.inf
        if d.get("min_clearance_m") is None
        else float(d["min_clearance_m"]),
        smoothed_m=arr("smoothed_m"),
        control_points_m=arr("control_points_m"),
        evaluations=int(d.get("evaluations", 0)),
        infeasible_reason=d.get("infeasible_reason"),
    )


def plan_to_json(p: Plan) -> dict[str, Any]:
    return {
        "vehicles": [vehicle_plan_to_json(v) for v in p.vehicles],
        "arrival_time_s": p.arrival_time_s,
        "min_separation_m": _num(p.min_separation_m),
        "min_approach_4d_m": _num(p.min_approach_4d_m),
        "algorithm": p.algorithm,
        "seed": p.seed,
        "evaluations": p.evaluations,
        "settings": json.loads(json.dumps(p.settings, default=str)),
    }


def plan_from_json(d: dict[str, Any]) -> Plan:
    def f(key: str) -> float:
        return math.inf if d.get(key) is None else float(d[key])

    return Plan(
        vehicles=tuple(vehicle_plan_from_json(v) for v in d["vehicles"]),
        arrival_time_s=float(d["arrival_time_s"]),
        min_separation_m=f("min_separation_m"),
        min_approach_4d_m=f("min_approach_4d_m"),
        algorithm=str(d.get("algorithm", "")),
        seed=int(d.get("seed", 0)),
        evaluations=int(d.get("evaluations", 0)),
        settings=dict(d.get("settings") or {}),
    )
