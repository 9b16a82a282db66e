"""``report.json``: what a plan is, in plain JSON (ENU and WGS84 waypoints, speeds, settings).

Keys: ``mission``, ``planner`` {algorithm, seed, evaluations, wall_time_s, settings},
``arrival_time_s``, ``min_separation_m``, ``min_approach_4d_m``, ``notes`` and ``vehicles``: one
object per vehicle with name, sysid, feasible, length_m, cruise_speed_mps, cost, min_clearance_m,
min_no_fly_clearance_m, loiter_m, evaluations, waypoints_enu_m, waypoints_lla. Infinities and NaNs
become ``null`` so the file is strict JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan
from gcs_planner.world.geodesy import enu_to_lla


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def report(mission: Mission, plan: Plan, *, wall_time_s: float | None = None) -> dict[str, Any]:
    vehicles = []
    for vp in plan.vehicles:
        w = np.asarray(vp.waypoints_m, dtype=float)
        ground = w.copy()
        ground[:, 2] = 0.0  # as uploaded: the ground point's lat/lon, the height above the datum
        lla = enu_to_lla(ground, mission.origin)
        vehicles.append(
            {
                "name": vp.name,
                "sysid": vp.sysid,
                "feasible": vp.feasible,
                "length_m": round(vp.length_m, 3),
                "cruise_speed_mps": vp.cruise_speed_mps,
                "cost": vp.cost,
                "min_clearance_m": round(vp.min_clearance_m, 3),
                "min_no_fly_clearance_m": vp.min_no_fly_clearance_m,
                "loiter_m": vp.loiter_m,
                "start_hold_s": vp.start_hold_s,
                "evaluations": vp.evaluations,
                "waypoints_enu_m": np.round(w, 3),
                # altitudes AMSL on the mission's datum (ground = origin altitude), as uploaded
                "waypoints_lla": [
                    [round(a, 8), round(b, 8), round(mission.origin.alt_m + z, 3)]
                    for (a, b, _), z in zip(lla, w[:, 2], strict=True)
                ],
            }
        )
    doc = {
        "mission": mission.name,
        "source": mission.source,
        "planner": {
            "algorithm": plan.algorithm,
            "seed": plan.seed,
            "evaluations": plan.evaluations,
            "wall_time_s": wall_time_s,
            "settings": plan.settings,
        },
        "arrival_time_s": plan.arrival_time_s,
        "min_separation_m": plan.min_separation_m,
        "min_approach_4d_m": plan.min_approach_4d_m,
        "notes": list(plan.notes),
        "vehicles": vehicles,
    }
    return _clean(doc)


def write_report(
    path: str | Path, mission: Mission, plan: Plan, *, wall_time_s: float | None = None
) -> dict[str, Any]:
    doc = report(mission, plan, wall_time_s=wall_time_s)
    Path(path).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return doc
