"""Vehicles yield to a vehicle holding in the air on their path (``supervisor.obstruction``).

A vehicle that holds in the air (its way back refused, a replan failed, the operator holds it,
its autopilot stopped it) stays where it stopped, perhaps on another vehicle's path, whatever
the plan's timing said. The scheduler calls :meth:`YieldMixin._check_yields` every tick: a
vehicle flying its mission whose path ahead (``obstruction.LOOK_S`` of flight and its stopping
distance) comes within the separation of one that holds is told to hold too, before it gets
there (a ``yield`` event), and goes on through its resume gate (a checked leg, as after a
replan) once its path ahead is clear again (``yield_end``). A vehicle the operator or the team
hold stays held; a yielding vehicle is itself an obstacle for the others while it holds.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import numpy as np

from gcs_planner.daemon.events import Record
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.errors import GcsPlannerError
from gcs_planner.mavlink.items import ON_GROUND_BELOW_M
from gcs_planner.supervisor.obstruction import Flying, clear_of_held, obstructions, reach_m

log = logging.getLogger("gcs_planner.daemon.orchestrator")

RECHECK_S = 0.25  # wall seconds between a yielding vehicle's looks at its way ahead
# a yielding vehicle goes on only once the held one is this much more than the separation from
# its way ahead: a vehicle holding drifts by about a metre, and one hovering on the limit (14.5 m
# against 15 m, seen in CI) set the yielding one going again while it still held there
CLEAR_MARGIN_M = 2.0


class YieldMixin(DaemonState):
    def _airborne(self, vc: VehicleControl) -> np.ndarray | None:
        p = vc.track.position_m
        if vc.arrived or p is None or not vc.track.armed or not vc.track.connected:
            return None
        if float(p[2]) < ON_GROUND_BELOW_M:
            return None
        return np.asarray(p, dtype=float)

    def _held_in_air(self) -> dict[int, np.ndarray]:
        """Where each airborne vehicle that is not flying its mission is."""
        out = {}
        for s, vc in self.vehicles.items():
            p = self._airborne(vc)
            if p is not None and not vc.flying_mission:
                out[s] = p
        return out

    def _flying(self, vc: VehicleControl) -> Flying | None:
        p = self._airborne(vc)
        fm = vc.mission
        if p is None or fm is None or not vc.flying_mission or not len(fm.waypoints_m):
            return None
        k = fm.next_waypoint_index(vc.track.current_seq)
        speed = max(float(np.hypot(*vc.track.velocity_mps[:2])), fm.speed_mps or 0.0)
        return Flying(
            np.vstack([p[None, :], fm.waypoints_m[k:]]), speed, self._stop_limits(vc).decel_mps2
        )

    def _check_yields(self) -> None:
        """Hold every vehicle about to fly within the separation of one holding in the air."""
        if not self.clock.launched or self.phase != "flying":
            return
        held = self._held_in_air()
        if not held:
            return
        flying = {
            s: f
            for s, vc in self.vehicles.items()
            if s not in self.yielding and (f := self._flying(vc)) is not None
        }
        sep = self.mission.planner.separation_m
        for ob in obstructions(held, flying, sep):
            vc = self.vehicles[ob.flying]
            other = self.vehicles[ob.held]
            log.warning(
                "vehicle %s yields: %s holds %.1f m from its path ahead (%.0f m separation); "
                "it holds until the way is clear",
                vc.vehicle.name,
                other.vehicle.name,
                ob.distance_m,
                sep,
            )
            self._event_record(
                Record.YIELD, affected=[ob.flying], to=ob.held, distance_m=round(ob.distance_m, 1)
            )
            task = asyncio.create_task(self._yield(vc), name=f"yield {ob.flying}")
            self.yielding[ob.flying] = task
            self._tasks.append(task)

    async def _yield(self, vc: VehicleControl) -> None:
        sep = self.mission.planner.separation_m
        try:
            with contextlib.suppress(GcsPlannerError):
                await vc.hold(confirm=False)
            while not self._stop.is_set():
                await asyncio.sleep(RECHECK_S)
                fm = vc.mission
                p = self._airborne(vc)
                if fm is None or p is None:
                    return  # it landed, arrived or was lost: nothing to go on with
                held = {s: q for s, q in self._held_in_air().items() if s != vc.sysid}
                k = fm.next_waypoint_index(vc.track.current_seq)
                path = np.vstack([p[None, :], fm.waypoints_m[k:]])
                reach = reach_m(Flying(path, fm.speed_mps or 0.0, self._stop_limits(vc).decel_mps2))
                if not clear_of_held(path, held, sep + CLEAR_MARGIN_M, reach):
                    continue
                if vc.flying_mission:
                    return  # something else (a replan, the operator) sent it on meanwhile
                out = await self._through_gate(vc, fm, upload=False)
                if out.refused:  # no clear leg from where it holds: planned anew from there
                    self._request_rejoin(vc, out.refused)
                self._event_record(
                    Record.YIELD_END,
                    affected=[vc.sysid],
                    resumed=out.ok,
                    **({} if out.ok else {"reason": out.refused or out.deferred}),
                )
                return
        finally:
            self.yielding.pop(vc.sysid, None)
