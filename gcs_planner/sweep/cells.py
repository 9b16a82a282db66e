"""Running one sweep cell: build (or reuse) its mission and world geometry, plan, measure.

``execute(cell)`` never raises for a cell's own failure: it returns a ``CellResult`` whose
``error`` says what went wrong, so one bad cell does not end a thousand-cell sweep. A mission the
planner proves infeasible is a result (``feasible = False`` with the reason), not an error.
Missions and geometries are cached per process (a Ray worker or pool process runs many cells of
the same scenario and builds each world once). The metrics in ``row`` depend only on the cell,
never on time or place; the wall time and the worker go into ``CellResult`` beside them.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.result import Plan
from gcs_planner.sweep.spec import Cell, Scalar, Source, apply_settings, load_methods_module

# column -> type, per kind; every row of a kind has exactly these columns in this order
_ID = [
    ("cell", str),
    ("scenario", str),
    ("variant", str),
    ("method", str),
    ("seed", int),
]
COLUMNS: dict[str, list[tuple[str, type]]] = {
    "vehicle": [
        *_ID,
        ("vehicle", str),
        ("feasible", bool),
        ("cost", float),
        ("length_m", float),
        ("min_clearance_m", float),
        ("waypoints", int),
        ("evaluations", int),
    ],
    "team": [
        *_ID,
        ("feasible", bool),
        ("total_length_m", float),
        ("lengths_m", str),
        ("arrival_s", float),
        ("arrival_spread_s", float),
        ("speeds_ok", bool),
        ("min_separation_m", float),
        ("min_approach_4d_m", float),
        ("evaluations", int),
        ("reason", str),
    ],
    "flight": [
        *_ID,
        ("loss", float),
        ("planned", bool),
        ("planned_arrival_s", float),
        ("planned_min_separation_m", float),
        ("arrived", int),
        ("vehicles", int),
        ("flown_ok", bool),
        ("flown_clearance_m", float),
        ("flown_no_fly_clearance_m", float),
        ("flown_separation_m", float),
        ("flown_arrival_spread_s", float),
        ("max_sample_gap_s", float),
        ("violations", str),
        ("reason", str),
    ],
    "reference": [
        ("cell", str),
        ("scenario", str),
        ("variant", str),
        ("vehicle", str),
        ("straight_m", float),
        ("lower_m", float),
        ("upper_m", float),
        ("gap", float),
        ("lower_exact", bool),
    ],
}


@dataclass(frozen=True)
class CellResult:
    key: str
    row: dict[str, Scalar] | None  # None when the cell failed
    wall_s: float
    worker: str
    error: str | None = None


_MISSIONS: dict[Source, Mission] = {}
_GEOMETRY: dict[tuple[Any, ...], WorldGeometry] = {}


def mission_of(source: Source) -> Mission:
    if source not in _MISSIONS:
        if source.mission_path is not None:
            from gcs_planner.mission.loader import load_mission

            _MISSIONS[source] = load_mission(source.mission_path)
        else:
            from gcs_planner.sweep.families import city_mission

            c = dict(source.city)
            _MISSIONS[source] = city_mission(
                str(c["variant"]),
                size_m=float(c["size_m"]),
                city_seed=int(c["city_seed"]),
                vehicles=int(c["vehicles"]),
            )
        if len(_MISSIONS) > 8:  # a worker serves a few scenarios at a time: bound the memory
            del _MISSIONS[next(iter(_MISSIONS))]
    return _MISSIONS[source]


def geometry_of(source: Source, mission: Mission, config: PlannerConfig) -> WorldGeometry:
    from gcs_planner.planning.planner import geometry_for

    s = config.settings
    key = (
        source,
        s.building_safety_m,
        s.no_fly_margin_m,
        config.solid_clearance_hard,
        config.wind_inside_infeasible,
    )
    if key not in _GEOMETRY:
        _GEOMETRY[key] = geometry_for(mission, config)
        if len(_GEOMETRY) > 4:
            del _GEOMETRY[next(iter(_GEOMETRY))]
    return _GEOMETRY[key]


def _config(cell: Cell, mission: Mission, base_method: str) -> PlannerConfig:
    cfg = apply_settings(PlannerConfig(settings=mission.planner), cell.settings)
    if cell.kind in ("team", "flight"):
        if cell.methods_from:
            cfg = load_methods_module(cell.methods_from).config_for(base_method, cfg)
        else:
            cfg = cfg.with_settings(algorithm=base_method)
    return cfg


def _vehicle_row(cell: Cell, mission: Mission) -> dict[str, Scalar]:
    from gcs_planner.planning.planner import is_acceptable, plan_vehicle

    assert cell.vehicle is not None
    v = mission.vehicles[cell.vehicle]
    cfg = _config(cell, mission, cell.method)
    geo = geometry_of(cell.source, mission, cfg)
    rng = np.random.default_rng(cell.seed)
    if cell.methods_from:
        res = load_methods_module(cell.methods_from).plan_with(cell.method, v, geo, cfg, rng)
    else:
        res = plan_vehicle(v, v.start_m, geo, cfg.with_settings(algorithm=cell.method), rng)
    w = res.waypoints_m
    return {
        "vehicle": v.name,
        "feasible": bool(res.feasible and is_acceptable(res, cfg)),
        "cost": float(res.cost),
        "length_m": float(res.length_m),
        "min_clearance_m": geo.building_clearance(w),
        "waypoints": len(w),
        "evaluations": int(res.evaluations),
    }


def _team_plan(cell: Cell, mission: Mission) -> Plan:
    from gcs_planner.planning.planner import plan

    base, _, pick = cell.method.partition("+")
    cfg = _config(cell, mission, base)
    if pick:
        cfg = replace(cfg, separation_pick=pick)
    return plan(mission, np.random.default_rng(cell.seed), config=cfg)


def _team_row(cell: Cell, mission: Mission) -> dict[str, Scalar]:
    try:
        p = _team_plan(cell, mission)
    except InfeasibleMissionError as exc:
        nan = float("nan")
        return {
            "feasible": False,
            "total_length_m": nan,
            "lengths_m": "",
            "arrival_s": nan,
            "arrival_spread_s": nan,
            "speeds_ok": False,
            "min_separation_m": nan,
            "min_approach_4d_m": nan,
            "evaluations": 0,
            "reason": str(exc),
        }
    lengths = [float(vp.length_m) for vp in p.vehicles]
    arrivals = [vp.length_m / vp.cruise_speed_mps for vp in p.vehicles]
    speeds_ok = all(
        v.speed_min_mps - 1e-6 <= vp.cruise_speed_mps <= v.speed_max_mps + 1e-6
        for v, vp in zip(mission.vehicles, p.vehicles, strict=True)
    )
    return {
        "feasible": all(vp.feasible for vp in p.vehicles),
        "total_length_m": float(sum(lengths)),
        "lengths_m": ";".join(repr(x) for x in lengths),
        "arrival_s": float(p.arrival_time_s),
        "arrival_spread_s": float(max(arrivals) - min(arrivals)),
        "speeds_ok": speeds_ok,
        "min_separation_m": float(p.min_separation_m),
        "min_approach_4d_m": float(p.min_approach_4d_m),
        "evaluations": int(p.evaluations),
        "reason": "",
    }


def _flight_row(cell: Cell, mission: Mission) -> dict[str, Scalar]:
    """The team's plan (as a team cell makes it), flown by the daemon in vehicles_sim. A flown
    clearance of inf: no building (zone) within its safety distance + 2 m of any telemetry point
    (``analysis.flown`` looks no farther)."""
    from gcs_planner.sweep.flights import fly

    assert cell.loss is not None and cell.speedup is not None and cell.timeout_s is not None
    nan = math.nan
    row: dict[str, Scalar] = {"loss": cell.loss, "vehicles": len(mission.vehicles)}
    try:
        p = _team_plan(cell, mission)
    except InfeasibleMissionError as exc:
        return {
            **row,
            **dict.fromkeys(("planned_arrival_s", "planned_min_separation_m"), nan),
            "planned": False,
            "arrived": 0,
            "flown_ok": False,
            **dict.fromkeys(
                (
                    "flown_clearance_m",
                    "flown_no_fly_clearance_m",
                    "flown_separation_m",
                    "flown_arrival_spread_s",
                    "max_sample_gap_s",
                ),
                nan,
            ),
            "violations": "",
            "reason": str(exc),
        }
    # the daemon plans its replans from the mission's own settings: give it the cell's
    m = replace(mission, planner=_config(cell, mission, cell.method.partition("+")[0]).settings)
    f = fly(m, p, speedup=cell.speedup, loss=cell.loss, seed=cell.seed, timeout_s=cell.timeout_s)
    fs = f.safety
    reason = f"not every vehicle arrived within {cell.timeout_s:.0f} s" if f.timed_out else ""
    return {
        **row,
        "planned": True,
        "planned_arrival_s": float(p.arrival_time_s),
        "planned_min_separation_m": float(p.min_separation_m),
        "arrived": f.arrived,
        "flown_ok": fs.ok and f.arrived == len(mission.vehicles),
        "flown_clearance_m": float(min(fs.clearance_m.values(), default=nan)),
        "flown_no_fly_clearance_m": float(min(fs.zone_clearance_m.values(), default=nan)),
        "flown_separation_m": float(min(fs.separation_m.values(), default=nan)),
        "flown_arrival_spread_s": f.arrival_spread_s,
        "max_sample_gap_s": float(fs.max_sample_gap_s),
        "violations": "; ".join(fs.violations),
        "reason": reason,
    }


def _reference_row(cell: Cell, mission: Mission) -> dict[str, Scalar]:
    from gcs_planner.planning.reference import reference_bounds

    assert cell.vehicle is not None and cell.levels is not None
    v = mission.vehicles[cell.vehicle]
    cfg = apply_settings(PlannerConfig(settings=mission.planner), cell.settings)
    s = cfg.settings
    r = reference_bounds(
        mission.world,
        v.start_m,
        v.goal_m,
        safety_m=s.building_safety_m,
        altitude_min_m=s.altitude_min_m,
        altitude_max_m=min(s.altitude_max_m, float(mission.world.bounds_max_m[2])),
        no_fly_margin_m=s.no_fly_margin_m,
        takeoff_altitude_m=v.takeoff_altitude_m,
        wind_zones_hard=cfg.wind_inside_infeasible,
        levels=cell.levels,
    )
    return {
        "vehicle": v.name,
        "straight_m": float(r.straight_m),
        "lower_m": float(r.lower_m),
        "upper_m": float(r.upper_m),
        "gap": float(r.gap),
        "lower_exact": bool(r.lower_exact),
    }


_ROWS = {
    "vehicle": _vehicle_row,
    "team": _team_row,
    "flight": _flight_row,
    "reference": _reference_row,
}


def execute(cell: Cell) -> CellResult:
    """Run one cell (see the module docstring)."""
    worker = f"{socket.gethostname()}:{os.getpid()}"
    t = time.perf_counter()
    try:
        mission = mission_of(cell.source)
        metrics = _ROWS[cell.kind](cell, mission)
    except Exception as exc:  # one cell's failure is recorded, the sweep goes on
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{os.path.basename(last.filename)}:{last.lineno}"
        return CellResult(
            cell.key,
            None,
            time.perf_counter() - t,
            worker,
            f"{type(exc).__name__}: {exc} ({where})",
        )
    ident: dict[str, Scalar] = {
        "cell": cell.key,
        "scenario": cell.scenario,
        "variant": cell.variant,
    }
    if cell.kind != "reference":
        ident.update(method=cell.method, seed=cell.seed)
    row = {**ident, **metrics}
    return CellResult(
        cell.key, {c: row[c] for c, _ in COLUMNS[cell.kind]}, time.perf_counter() - t, worker
    )
