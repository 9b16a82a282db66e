"""The orchestrator's face to the control API (status, plan, zones, replan, hold, resume) and
its final report."""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.api import HttpError
from gcs_planner.daemon.config import DaemonEvent
from gcs_planner.daemon.state import DaemonState
from gcs_planner.world.mesh import building_obstacles
from gcs_planner.world.model import NoFlyZone

if TYPE_CHECKING:
    pass

log = logging.getLogger("gcs_planner.daemon.orchestrator")


class ControllerMixin(DaemonState):
    def status(self) -> dict[str, Any]:
        return {
            "mission": self.mission.name,
            "phase": self.phase,
            "plan_revision": self.plan_rev,
            "mission_time_s": round(self.mission_time_s(), 2),
            "launched": self.clock.launched,
            "planned_arrival_s": None
            if self.plan is None
            else round(self.plan_t0_s + self.plan.arrival_time_s, 2),
            "zones": [z.name for z, _ in self.zones],
            "vehicles": [vc.describe() for vc in self.vehicles.values()],
            "events": self.history[-20:],
            "links": self.hub.stats(),
            "journal": {"ok": self.journal_error is None, "error": self.journal_error},
            "pending": [p["id"] for p in self.pending],
        }

    def plan_json(self) -> dict[str, Any]:
        if self.plan is None:
            return {"revision": 0, "plan": None}
        return {
            "revision": self.plan_rev,
            "t0_s": self.plan_t0_s,
            "plan": jn.plan_to_json(self.plan),
        }

    def zones_json(self) -> list[dict[str, Any]]:
        return [{**jn.zone_to_json(z), "since_s": t} for z, t in self.zones]

    # -- operations the API submits: recorded (journal) before they are queued ------------------
    def next_zone_name(self) -> str:
        taken = {z.name for z, _ in self.zones} | {p["zone"]["name"] for p in self.pending}
        n = len(taken) + 1
        while f"zone-{n}" in taken:
            n += 1
        return f"zone-{n}"

    def _accept(self, ev: DaemonEvent, intent: dict[str, Any] | None) -> str:
        """Journal ``intent`` (with the event's id) and queue ``ev``; HttpError 503 when the
        daemon has no plan yet or cannot journal the operation (it is then not taken)."""
        if self.plan is None:
            raise HttpError(503, f"the daemon has no plan yet (phase {self.phase}); retry later")
        self._next_event += 1
        ev.id = f"{self._next_event}"
        if intent is not None:
            self.pending.append({"id": ev.id, **intent})
            if not self.save():
                self.pending.pop()
                raise HttpError(
                    503,
                    f"refused: the journal cannot be written ({self.journal_error}); the "
                    "operation could not survive a restart",
                )
        self.tickets[ev.id] = {"id": ev.id, "kind": ev.kind, "state": "queued", "result": None}
        while len(self.tickets) > 1000:
            self.tickets.pop(next(iter(self.tickets)))
        self._queue(ev)
        return ev.id

    def submit_zone(self, zone: NoFlyZone) -> str:
        taken = {z.name for z, _ in self.zones} | {p["zone"]["name"] for p in self.pending}
        if zone.name in taken:
            raise HttpError(
                409, f"a zone named '{zone.name}' exists; remove it first or pick another name"
            )
        ev = DaemonEvent("add_no_fly_zone", zone=zone, source="api")
        return self._accept(ev, {"kind": ev.kind, "zone": jn.zone_to_json(zone)})

    def submit_remove_zone(self, name: str) -> str | None:
        zone = next((z for z, _ in self.zones if z.name == name), None)
        if zone is None:
            return None
        ev = DaemonEvent("remove_no_fly_zone", zone=zone)
        return self._accept(ev, {"kind": ev.kind, "zone": jn.zone_to_json(zone)})

    def submit_replan(self) -> str:
        return self._accept(DaemonEvent("replan"), None)

    def event_json(self, event_id: str) -> dict[str, Any] | None:
        return self.tickets.get(event_id)

    async def add_zone(self, zone: NoFlyZone) -> dict[str, Any]:
        """Submit a zone and wait for its replan (tests, benchmarks; the API does not wait)."""
        event_id = self.submit_zone(zone)
        return {"zone": jn.zone_to_json(zone), "result": await self.wait_event(event_id)}

    async def wait_event(self, event_id: str) -> dict[str, Any]:
        while self.tickets[event_id]["state"] in ("queued", "running"):
            self._ticket_changed.clear()
            await self._ticket_changed.wait()
        return dict(self.tickets[event_id]["result"] or {})

    def submit_relaunch(self, sysid: int) -> str:
        """The operator's go-ahead to launch again a vehicle that came down away from its goal
        (after a reboot, a failsafe landing): its remaining path is uploaded and it is launched.
        Refused (409) for any vehicle that is not on the ground waiting for exactly this."""
        vc = self.vehicles.get(sysid)
        if vc is None:
            raise HttpError(404, f"no vehicle with system id {sysid}")
        if not vc.lifecycle.confirm():
            raise HttpError(
                409, f"vehicle {vc.vehicle.name} is {vc.lifecycle.phase.value}: not relaunched"
            )
        self._event_record("relaunch_confirmed", affected=[sysid])
        return self._accept(DaemonEvent("relaunch", sysid=sysid, source="api"), None)

    async def confirm_relaunch(self, sysid: int) -> dict[str, Any]:
        """``submit_relaunch`` and wait for it (tests); {"error": ...} when refused."""
        try:
            event_id = self.submit_relaunch(sysid)
        except HttpError as exc:
            return {"error": str(exc)}
        return await self.wait_event(event_id)

    async def hold(self) -> dict[str, Any]:
        self._team_held = True
        targets = [vc for vc in self.vehicles.values() if vc.track.connected and not vc.arrived]
        res = await asyncio.gather(*(vc.hold() for vc in targets), return_exceptions=True)
        failed = [vc.sysid for vc, r in zip(targets, res, strict=True) if isinstance(r, Exception)]
        self._event_record("hold", affected=[vc.sysid for vc in targets], failed=failed)
        return {"held": [vc.sysid for vc in targets if vc.sysid not in failed], "failed": failed}

    async def resume(self) -> dict[str, Any]:
        self._team_held = False
        targets = [vc for vc in self.vehicles.values() if vc.held and vc.mission is not None]
        res = await asyncio.gather(
            *(vc.set_mode(FlightRole.MISSION) for vc in targets), return_exceptions=True
        )
        failed = []
        for vc, r in zip(targets, res, strict=True):
            if isinstance(r, Exception):
                failed.append(vc.sysid)
            else:
                vc.held = False
        self._event_record("resume", affected=[vc.sysid for vc in targets], failed=failed)
        return {"resumed": [vc.sysid for vc in targets if vc.sysid not in failed], "failed": failed}

    # -- results ------------------------------------------------------------------------------
    def _flown_clearance_m(self, traj: np.ndarray) -> float | None:
        """Smallest distance of the flown track (above 2 m) to any building, from telemetry."""
        air = traj[traj[:, 2] > 2.0] if len(traj) else traj
        if not len(air) or not self.mission.world.buildings:
            return None
        solids = building_obstacles(self.mission.world.buildings)  # triangles in a mesh world
        return round(float(solids.signed_distance(air, 100.0).min()), 2)

    def _flown_separation_m(self) -> float | None:
        """Closest two airborne vehicles came, from telemetry resampled at 0.5 s of mission time."""
        tracks = [np.asarray(t) for t in self.trajectories.values() if len(t) > 1]
        if len(tracks) < 2:
            return None
        t0 = max(t[0, 0] for t in tracks)
        t1 = min(t[-1, 0] for t in tracks)
        if t1 <= t0:
            return None
        grid = np.arange(t0, t1, 0.5)
        pos = np.stack(
            [
                np.column_stack([np.interp(grid, t[:, 0], t[:, k]) for k in (1, 2, 3)])
                for t in tracks
            ]
        )  # (V, T, 3)
        d = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)  # (V, V, T)
        air = (pos[:, None, :, 2] > 2.0) & (pos[None, :, :, 2] > 2.0)
        d = np.where(air & ~np.eye(len(tracks), dtype=bool)[:, :, None], d, np.inf)
        best = float(d.min())
        return None if not np.isfinite(best) else round(best, 2)

    def report(self) -> dict[str, Any]:
        vehicles = []
        for s, vc in self.vehicles.items():
            vp0 = self.initial_plan.vehicle(s) if self.initial_plan else None
            vp = self.plan.vehicle(s) if self.plan else None
            traj = (
                np.asarray([p[1:] for p in self.trajectories[s]])
                if self.trajectories[s]
                else np.zeros((0, 3))
            )
            flown = (
                float(np.sum(np.linalg.norm(np.diff(traj, axis=0), axis=1)))
                if len(traj) > 1
                else 0.0
            )
            vehicles.append(
                {
                    "name": vc.vehicle.name,
                    "sysid": s,
                    "path_length_m": None if vp0 is None else round(vp0.length_m, 1),
                    "flown_length_m": round(flown, 1),
                    "cruise_speed_mps": None if vp is None else round(vp.cruise_speed_mps, 2),
                    "initial_cruise_speed_mps": None
                    if vp0 is None
                    else round(vp0.cruise_speed_mps, 2),
                    "planned_arrival_time_s": None
                    if self.plan is None
                    else round(self.plan_t0_s + self.plan.arrival_time_s, 2),
                    "initial_planned_arrival_time_s": None
                    if self.initial_plan is None
                    else round(self.initial_plan.arrival_time_s, 2),
                    "min_clearance_m": None
                    if vp0 is None
                    else round(min(vp0.min_clearance_m, vp.min_clearance_m if vp else 1e9), 2),
                    "arrived": vc.arrived,
                    "arrival_time_s": vc.arrival_time_s,
                    "entered_no_fly_zone": vc.entered_no_fly_zone,
                    "zones_entered": sorted(vc.zones_entered),
                    "replans": vc.replans,
                    "uploads": vc.uploads,
                    "fence_uploads": vc.fence_uploads,
                    "upload_failures": vc.upload_failures,
                    "upload_times_s": [round(x, 3) for x in vc.upload_times_s],
                    "flown_min_clearance_m": self._flown_clearance_m(traj),
                }
            )
        return {
            "mission": self.mission.name,
            "phase": self.phase,
            "plan_revision": self.plan_rev,
            "vehicles": vehicles,
            "flown_min_separation_m": self._flown_separation_m(),
            "events": self.history,
            "links": self.hub.stats(),
        }
