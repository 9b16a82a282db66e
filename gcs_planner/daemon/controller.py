"""The orchestrator's face to the control API (status, plan, zones, replan, hold, resume) and
its final report.

Operations that make the daemon work are recorded (journalled where they must survive a restart)
and answered with an event id at once (the journalled ones as intents of the team supervisor,
``supervisor.team``). The operator's hold and resume of the team or one vehicle set the team
supervisor's holds first (a vehicle it holds is never sent back to its mission by a re-upload or
a replan), then command and confirm each vehicle in the background.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.api import HttpError
from gcs_planner.daemon.config import DaemonEvent, EventKind, EventSource
from gcs_planner.daemon.events import Record
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.errors import GcsPlannerError
from gcs_planner.supervisor.team import Intent, IntentKind, ZoneNameTaken
from gcs_planner.world.mesh import building_obstacles
from gcs_planner.world.model import NoFlyZone

if TYPE_CHECKING:
    pass

log = logging.getLogger("gcs_planner.daemon.orchestrator")


class Outcome(Enum):
    """What became of one vehicle in an operator's hold or resume."""

    DONE = "done"  # confirmed by its heartbeat
    DEFERRED = "deferred"  # the daemon does it itself later (link back, upload verified)
    FAILED = "failed"  # refused or not confirmed


class ControllerMixin(DaemonState):
    def status(self) -> dict[str, Any]:
        return {
            "mission": self.mission.name,
            "phase": self.phase,
            "plan_revision": self.team.plan_rev,
            "mission_time_s": round(self.mission_time_s(), 2),
            "launched": self.clock.launched,
            "planned_arrival_s": None
            if self.team.plan is None
            else round(self.team.plan_t0_s + self.team.plan.arrival_time_s, 2),
            "zones": [z.name for z, _ in self.team.zones],
            "vehicles": [
                {**vc.describe(), "operator_held": s in self.team.operator_held}
                for s, vc in self.vehicles.items()
            ],
            "team_held": self.team.team_held,
            "events": self.history[-20:],
            "links": self.hub.stats(),
            "journal": {"ok": self.journal_error is None, "error": self.journal_error},
            "pending": [p.id for p in self.team.pending],
        }

    def plan_json(self) -> dict[str, Any]:
        if self.team.plan is None:
            return {"revision": 0, "plan": None}
        return {
            "revision": self.team.plan_rev,
            "t0_s": self.team.plan_t0_s,
            "plan": jn.plan_to_json(self.team.plan),
        }

    def zones_json(self) -> list[dict[str, Any]]:
        return [{**jn.zone_to_json(z), "since_s": t} for z, t in self.team.zones]

    # -- operations the API submits: recorded (journal) before they are queued ------------------
    def next_zone_name(self) -> str:
        return self.team.next_zone_name()

    def _accept(self, ev: DaemonEvent, intent: bool, reason: str | None = None) -> str:
        """Journal the event as an intent (``intent``; with its zone, vehicle and ``reason``)
        and queue it; HttpError 503 when the daemon has no plan yet or cannot journal the
        operation (it is then not taken)."""
        if self.team.plan is None:
            raise HttpError(503, f"the daemon has no plan yet (phase {self.phase}); retry later")
        ev.id = self._ticket(ev.kind)
        if intent:
            self.team.open(Intent(ev.id, IntentKind(ev.kind), ev.zone, ev.sysid, reason))
            if not self.save():
                self.team.close(ev.id)
                self.tickets.pop(ev.id, None)
                raise HttpError(
                    503,
                    f"refused: the journal cannot be written ({self.journal_error}); the "
                    "operation could not survive a restart",
                )
        self._queue(ev)
        return ev.id

    def submit_zone(self, zone: NoFlyZone) -> str:
        try:
            self.team.check_new_zone(zone)
        except ZoneNameTaken as exc:
            raise HttpError(409, str(exc)) from None
        ev = DaemonEvent(EventKind.ADD_ZONE, zone=zone, source=EventSource.API)
        return self._accept(ev, intent=True)

    def submit_remove_zone(self, name: str) -> str | None:
        zone = self.team.zone(name)
        if zone is None:
            return None
        return self._accept(DaemonEvent(EventKind.REMOVE_ZONE, zone=zone), intent=True)

    def submit_replan(self) -> str:
        """The operator's replan: journalled as an intent (so a restart redoes it) and queued."""
        return self._accept(DaemonEvent(EventKind.REPLAN), intent=True, reason="operator")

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
        self._event_record(Record.RELAUNCH_CONFIRMED, affected=[sysid])
        return self._accept(
            DaemonEvent(EventKind.RELAUNCH, sysid=sysid, source=EventSource.API), intent=False
        )

    async def confirm_relaunch(self, sysid: int) -> dict[str, Any]:
        """``submit_relaunch`` and wait for it (tests); {"error": ...} when refused."""
        try:
            event_id = self.submit_relaunch(sysid)
        except HttpError as exc:
            return {"error": str(exc)}
        return await self.wait_event(event_id)

    # -- the operator's hold and resume: answered at once, followed at GET /events/{id} ---------
    def _vehicles_for(self, sysid: int | None) -> list[VehicleControl]:
        """The team (``sysid`` None) or that one vehicle (HttpError 404 when it is not ours)."""
        if sysid is None:
            return list(self.vehicles.values())
        vc = self.vehicles.get(sysid)
        if vc is None:
            raise HttpError(404, f"no vehicle with system id {sysid} in this mission")
        return [vc]

    def _ticket(self, kind: str) -> str:
        """A new event id with its ticket (state ``queued``) for ``GET /events/{id}``."""
        self._next_event += 1
        event_id = f"{self._next_event}"
        self.tickets[event_id] = {"id": event_id, "kind": kind, "state": "queued", "result": None}
        while len(self.tickets) > 1000:
            self.tickets.pop(next(iter(self.tickets)))
        return event_id

    def submit_hold(self, sysid: int | None = None) -> str:
        """The operator holds the team or one vehicle. The hold flag is set (and journalled) at
        once, before any command goes out: from now on no re-upload or replan sends the vehicle
        back to its mission; only :meth:`submit_resume` does. The commands and their
        confirmation (the heartbeat's mode) run in the background; the event says who held.
        A journal that cannot be written does not stop a hold (it is the safe side); the
        result says so."""
        targets = [vc for vc in self._vehicles_for(sysid) if not vc.arrived]
        if sysid is not None and not targets:
            raise HttpError(409, f"vehicle {self.vehicles[sysid].vehicle.name} has arrived")
        self.team.hold([vc.sysid for vc in targets], team=sysid is None)
        journalled = self.save()
        event_id = self._ticket("hold")
        self._spawn_operator(event_id, "hold", sysid, targets, journalled)
        return event_id

    def submit_resume(self, sysid: int | None = None) -> str:
        """The operator resumes the team or one vehicle: its operator hold is cleared (and
        journalled) at once, then each held vehicle whose verified mission is the one the plan
        wants goes back to it (AUTO); the event says who resumed and why the others did not."""
        chosen = self._vehicles_for(sysid)
        if sysid is None:
            targets = [vc for vc in chosen if vc.held or vc.sysid in self.team.operator_held]
        else:
            targets = chosen
        self.team.release(vc.sysid for vc in chosen)  # the team as a whole is no longer held
        journalled = self.save()
        event_id = self._ticket("resume")
        self._spawn_operator(event_id, "resume", sysid, targets, journalled)
        return event_id

    def _spawn_operator(
        self,
        event_id: str,
        action: str,
        sysid: int | None,
        targets: list[VehicleControl],
        journalled: bool,
    ) -> None:
        # not through the event queue: a hold must never wait behind a replan in progress
        task = asyncio.create_task(
            self._operator(event_id, action, sysid, targets, journalled),
            name=f"{action} {event_id}",
        )
        self._tasks.append(task)  # cancelled with the others when the daemon stops

    async def _operator(
        self,
        event_id: str,
        action: str,
        sysid: int | None,
        targets: list[VehicleControl],
        journalled: bool,
    ) -> None:
        ticket = self.tickets.get(event_id)
        if ticket is not None:
            ticket["state"] = "running"
        one = self._hold_one if action == "hold" else self._resume_one
        outs = await asyncio.gather(*(one(vc) for vc in targets), return_exceptions=True)
        done: list[int] = []
        deferred: dict[str, str] = {}
        reasons: dict[str, str] = {}
        for vc, out in zip(targets, outs, strict=True):
            if isinstance(out, BaseException):
                reasons[str(vc.sysid)] = f"{type(out).__name__}: {out}"
            elif out[0] is Outcome.DONE:
                done.append(vc.sysid)
            else:
                (deferred if out[0] is Outcome.DEFERRED else reasons)[str(vc.sysid)] = out[1]
        failed = sorted(int(s) for s in reasons)
        scope = "team" if sysid is None else "vehicle"
        self._event_record(
            Record(action),
            affected=[vc.sysid for vc in targets],
            failed=failed,
            scope=scope,
            reasons=reasons,
            deferred=deferred,
        )
        result: dict[str, Any] = {
            "scope": scope,
            "sysid": sysid,
            "held" if action == "hold" else "resumed": done,
            "deferred": deferred,
            "failed": failed,
            "reasons": reasons,
            "journalled": journalled,
        }
        if not journalled:
            result["warning"] = (
                f"the journal cannot be written ({self.journal_error}): a restarted daemon "
                f"would not know of this {action}"
            )
        if failed:
            result["error"] = "; ".join(
                f"{self.vehicles[s].vehicle.name}: {reasons[str(s)]}" for s in failed
            )
        if ticket is not None:
            ticket["state"] = "failed" if failed else "done"
            ticket["result"] = result
            self._ticket_changed.set()

    async def _hold_one(self, vc: VehicleControl) -> tuple[Outcome, str]:
        """Hold one vehicle, confirmed from its heartbeat's mode."""
        if not vc.track.connected:
            return Outcome.DEFERRED, "not connected: it is told to hold when its link is back"
        try:
            await vc.hold()  # waits for the heartbeat to show the hold mode (a few seconds)
        except GcsPlannerError as exc:
            return Outcome.FAILED, f"the hold command failed: {exc}"
        want = vc.mode_for(FlightRole.HOLD).custom_mode
        if vc.track.custom_mode != want:
            return Outcome.FAILED, f"not confirmed: its heartbeat still says {vc.track.mode_name}"
        return Outcome.DONE, ""

    async def _resume_one(self, vc: VehicleControl) -> tuple[Outcome, str]:
        """Send one vehicle back to its mission (AUTO), confirmed from its heartbeat. Never onto
        a mission that is not the verified one the plan wants (the daemon resumes it itself once
        that is verified: its operator hold is gone), nor in the middle of a replan."""
        if vc.arrived:
            return Outcome.FAILED, "it has arrived"
        if vc.held and (self._busy or not self._events.empty()):
            # a replan running or queued (a zone accepted, a breach) may cross its path or be
            # holding it for a new one: let those finish first (they let go of the vehicles they
            # held, now that the operator does not), then resume what is still held
            if not await self._events_done(self.cfg.planner_time_limit_s + 60.0):
                return Outcome.FAILED, "the replans in progress did not finish"
            if not vc.held and vc.flying_mission:
                return Outcome.DONE, ""
        if vc.mission is None or (vc.wanted is not None and vc.wanted is not vc.mission):
            return Outcome.DEFERRED, "its mission is being uploaded: it resumes once verified"
        if not vc.track.connected:
            return Outcome.FAILED, "not connected"
        if not vc.held and vc.flying_mission:
            return Outcome.DONE, ""  # not held (the operator's hold was never flown): nothing to do
        if not vc.track.armed:
            return (
                Outcome.FAILED,
                "it is on the ground: a relaunch (POST /relaunch) needs your go-ahead",
            )
        # through its gate, as the daemon's own resumes: from where it holds, onto the path on a
        # connecting leg checked against buildings, zones and the others' paths; never across one
        fm = vc.mission
        assert fm is not None  # checked above
        out = await self._through_gate(vc, fm, upload=False)
        if out.deferred:
            return Outcome.DEFERRED, out.deferred
        if not out.ok:
            self._event_record(Record.REPLAN_REFUSED, affected=[vc.sysid], reason=out.refused)
            self._request_rejoin(vc, out.refused)  # a new path from where it holds, then resumed
            return Outcome.FAILED, f"not resumed: {out.refused}; replanning it from where it holds"
        end = time.monotonic() + vc.mode_confirm_s()
        while not vc.flying_mission and time.monotonic() < end:
            await asyncio.sleep(0.05)
        if not vc.flying_mission:
            return Outcome.FAILED, f"not confirmed: its heartbeat still says {vc.track.mode_name}"
        return Outcome.DONE, ""

    async def _events_done(self, limit_s: float) -> bool:
        """Until no event is being handled or waiting; False after ``limit_s``."""
        end = time.monotonic() + limit_s
        while self._busy or not self._events.empty():
            left_s = end - time.monotonic()
            if left_s <= 0:
                return False
            if self._busy:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._worker_idle.wait(), left_s)
            else:
                await asyncio.sleep(0.02)  # the worker takes the next one on its next turn
        return True

    async def hold(self, sysid: int | None = None) -> dict[str, Any]:
        """``submit_hold`` and wait for its result (tests)."""
        return await self.wait_event(self.submit_hold(sysid))

    async def resume(self, sysid: int | None = None) -> dict[str, Any]:
        """``submit_resume`` and wait for its result (tests)."""
        return await self.wait_event(self.submit_resume(sysid))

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
            vp0 = self.team.initial_plan.vehicle(s) if self.team.initial_plan else None
            vp = self.team.plan.vehicle(s) if self.team.plan else None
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
                    if self.team.plan is None
                    else round(self.team.plan_t0_s + self.team.plan.arrival_time_s, 2),
                    "initial_planned_arrival_time_s": None
                    if self.team.initial_plan is None
                    else round(self.team.initial_plan.arrival_time_s, 2),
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
            "plan_revision": self.team.plan_rev,
            "vehicles": vehicles,
            "flown_min_separation_m": self._flown_separation_m(),
            # every zone in force in this flight, with its window (mission s; since -1: the
            # mission's own, until null: still in force): what the flown verdict checks
            "zone_history": [
                {
                    "name": z.name,
                    "since_s": round(t0, 2),
                    "until_s": None if math.isinf(t1) else round(t1, 2),
                }
                for z, t0, t1 in self.team.zone_history()
            ],
            "events": self.history,
            "links": self.hub.stats(),
        }
