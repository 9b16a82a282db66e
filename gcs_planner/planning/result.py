"""PURE result types of planning: what the exporters, the MAVLink item builder and the daemon consume."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class VehiclePlan:
    name: str
    sysid: int
    waypoints_m: FloatArray  # (K, 3) ENU: what is flown, straight legs, start first, goal last
    length_m: float  # length of the flown legs (what speeds and arrival times use)
    cruise_speed_mps: float
    feasible: bool
    cost: float
    min_clearance_m: float  # to buildings along the flown legs
    smoothed_m: FloatArray  # (S, 3) the B-spline the candidate was scored on (for plots)
    control_points_m: FloatArray  # (D + 2, 3) the optimiser's waypoints incl. start and goal
    convergence: FloatArray = field(default_factory=lambda: np.zeros(0))  # best cost per iteration
    evaluations: int = 0
    infeasible_reason: str | None = None
    convergence_evaluations: FloatArray = field(
        default_factory=lambda: np.zeros(0)
    )  # x of convergence
    loiter_m: float = 0.0  # length added by a coordination loiter (laps flown as straight legs)
    min_no_fly_clearance_m: float = float("inf")  # to the no-fly zones grown by the margin
    start_hold_s: float = 0.0  # wait at the top of the takeoff column (arrival coordination)


@dataclass(frozen=True, eq=False)
class Plan:
    vehicles: tuple[VehiclePlan, ...]
    arrival_time_s: float  # common arrival time from the moment the plan starts being flown
    min_separation_m: float  # smallest 3D distance between any two vehicles' flown paths
    min_approach_4d_m: float  # closest approach in time at the assigned speeds (4d rule: with
    # the timing buffer, planning.separation.buffered_approach)
    algorithm: str
    seed: int
    evaluations: int
    settings: dict[str, object] = field(default_factory=dict)  # every reading/ablation switch used
    notes: tuple[str, ...] = ()  # what the planner did beyond the plain method (loiters, replans)

    def vehicle(self, sysid: int) -> VehiclePlan:
        for v in self.vehicles:
            if v.sysid == sysid:
                return v
        raise KeyError(sysid)

    def replace_vehicle(self, vp: VehiclePlan) -> Plan:
        return replace(
            self, vehicles=tuple(vp if v.sysid == vp.sysid else v for v in self.vehicles)
        )
