"""Benchmark scenarios: the paper's scene, seeded cities, the GeoJSON world, pop-up zones.

A scenario is a ``Mission`` plus which of its vehicles the per-vehicle optimiser benchmark plans
(all of them for the small worlds, the first for the large ones, to keep a 20-seed run short).
Seeded cities (``gcs_planner.sweep.families.city_mission``, also what ``gcs-planner sweep``
generates) vary one ``CitySpec`` knob at a time around a 2 km base: ``dense``/``sparse`` (lot
density), ``towers`` (heavy-tailed heights), ``narrow``/``wide`` (street canyon width).

``popup_states`` flies a plan for ``t_s`` seconds at its cruise speeds (straight legs, the
takeoff included) and returns the ``VehicleState`` list ``emergency.replan`` takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs_planner.mission.loader import load_mission
from gcs_planner.mission.model import Mission
from gcs_planner.planning.emergency import VehicleState
from gcs_planner.planning.result import Plan
from gcs_planner.sweep.families import CITY_VARIANTS, city_mission
from gcs_planner.world.model import NoFlyZone

__all__ = [
    "CITY_VARIANTS",
    "Scenario",
    "city_mission",
    "popup_states",
    "popup_zone",
    "scenario",
    "zone_on_path",
]


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    mission: Mission
    vehicles: tuple[int, ...]  # indices into mission.vehicles used by the per-vehicle benchmark
    description: str


def scenario(name: str) -> Scenario:
    """``paper``, ``small``, ``downtown`` or ``city-VARIANT`` (see CITY_VARIANTS)."""
    if name == "paper":
        m = load_mission("paper")
        return Scenario(
            name, m, (0, 1, 2), "paper.yaml: 5 km x 5 km, 6690 buildings 20-180 m, Table 1/2"
        )
    if name == "paper-uav1":
        m = load_mission("paper")
        return Scenario(name, m, (0,), "paper.yaml, UAV1 only: (0,0,0) -> (4900,5000,50)")
    if name in ("small", "downtown"):
        m = load_mission(name)
        return Scenario(name, m, tuple(range(len(m.vehicles))), f"{name}.yaml ({m.name})")
    if name.startswith("city-"):
        variant = name.split("-", 1)[1]
        if variant not in CITY_VARIANTS:
            raise ValueError(f"unknown city variant {variant!r}: {', '.join(CITY_VARIANTS)}")
        m = city_mission(variant)
        knobs = ", ".join(f"{k}={v:g}" for k, v in CITY_VARIANTS[variant].items()) or "base"
        return Scenario(name, m, (0,), f"seeded 2 km city ({knobs}), UAV1 corner to corner")
    raise ValueError(f"unknown scenario {name!r}")


def popup_zone(mission: Mission) -> tuple[NoFlyZone, float]:
    """The mission's first scheduled pop-up zone and its time (the paper's Fig. 4 event)."""
    for ev in mission.events:
        if ev.kind == "add_no_fly_zone":
            return ev.zone, float(ev.at_s)
    raise ValueError(f"mission {mission.name} schedules no pop-up zone")


def popup_states(plan: Plan, t_s: float) -> list[VehicleState]:
    """Where each vehicle is after ``t_s`` seconds of flying its legs at its cruise speed."""
    out = []
    for vp in plan.vehicles:
        w = vp.waypoints_m
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        d = min(vp.cruise_speed_mps * t_s, float(cum[-1]))
        k = int(np.searchsorted(cum, d, side="right"))
        if k >= len(w):
            out.append(VehicleState(vp.sysid, w[-1].copy(), np.zeros(3), len(w) - 1, arrived=True))
            continue
        u = (w[k] - w[k - 1]) / max(seg[k - 1], 1e-9)
        pos = w[k - 1] + u * (d - cum[k - 1])
        out.append(VehicleState(vp.sysid, pos, u * vp.cruise_speed_mps, k))
    return out


def zone_on_path(
    plan: Plan, states: list[VehicleState], index: int, fraction: float, like: NoFlyZone
) -> NoFlyZone:
    """A circular zone like ``like`` centred ``fraction`` of the way along vehicle ``index``'s
    remaining path (from its current position): a pop-up that certainly affects it."""
    vp, st = plan.vehicles[index], states[index]
    w = np.concatenate([st.position_m[None], vp.waypoints_m[st.next_waypoint_index :]])
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = fraction * float(cum[-1])
    k = min(int(np.searchsorted(cum, d, side="right")), len(w) - 1)
    u = (w[k] - w[k - 1]) / max(seg[k - 1], 1e-9)
    c = w[k - 1] + u * (d - cum[k - 1])
    return NoFlyZone(
        name="on-path",
        center_m=c[:2].copy(),
        radius_m=like.radius_m,
        floor_m=0.0,
        ceiling_m=max(like.ceiling_m, 500.0),
    )
