"""Replanning around a pop-up zone, re-coordinating the team's arrival, and keeping it.

Affected vehicles (whose remaining path meets the zone) hold (BRAKE) while the planner's emergency
function plans them from where they stop (by default; ``replan_hold=False`` lets them fly on and
predicts where they will be); each gets its new path uploaded, made current, and is resumed. A
vehicle the planner had to move as well to keep the paths apart (``ReplanResult.replanned``)
flies on while it is planned, from where it is predicted to be, and gets its new path the same
way; should the upload take longer than it needs to reach the new start (one turning radius
ahead), it turns back to it along its own track. The others keep their missions and only get a
new speed for the team's new arrival time, from where they really are once the new paths are on
board. While flying, a slow loop trims every vehicle's
speed towards that common arrival time (turns and acceleration make vehicles late).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import replace as dc_replace
from typing import TYPE_CHECKING, Any

import numpy as np
from shapely.geometry import Point, Polygon

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.config import DaemonEvent
from gcs_planner.daemon.progress import predict_state
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.errors import GcsPlannerError
from gcs_planner.mavlink.items import waypoint_seqs
from gcs_planner.planning import flight
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

if TYPE_CHECKING:
    pass

log = logging.getLogger("gcs_planner.daemon.orchestrator")


def exit_point(zone: NoFlyZone, p: np.ndarray, margin_m: float) -> np.ndarray | None:
    """The nearest point ``margin_m`` outside the zone's footprint, when ``p`` is closer than
    that to it within its height band; None when ``p`` is clear."""
    if not (zone.floor_m - margin_m <= p[2] <= zone.ceiling_m + margin_m):
        return None
    shape = Polygon(zone.outline_m(96)).buffer(margin_m)
    here = Point(float(p[0]), float(p[1]))
    if not shape.contains(here):
        return None
    edge = shape.exterior.interpolate(shape.exterior.project(here))
    d = np.array([edge.x - p[0], edge.y - p[1]])
    n = float(np.linalg.norm(d))
    step = d / n if n > 1e-6 else np.array([1.0, 0.0])
    return np.array([edge.x + 2.0 * step[0], edge.y + 2.0 * step[1], p[2]])


class ReplanMixin(DaemonState):
    async def _arrival_control(self) -> None:
        """Closed-loop trim of each vehicle's speed towards the team's common arrival time:
        planned speeds assume ideal legs; turns, acceleration and wind make vehicles late or
        early, and a small DO_CHANGE_SPEED now and then keeps them arriving together. The
        period is in mission (vehicle) seconds: a SITL at speed-up 5 is trimmed five times as
        often in wall time, as often per metre flown."""
        assert self.cfg.arrival_control_s is not None
        last_s = -float("inf")
        while True:
            await asyncio.sleep(0.1)
            if self.mission_time_s() - last_s < self.cfg.arrival_control_s:
                continue
            last_s = self.mission_time_s()
            if (
                not self.clock.launched
                or self.phase != "flying"
                or self._team_held
                or self.plan is None
                or self._busy
                or not self._events.empty()
            ):
                continue
            arrival_s = self.plan_t0_s + self.plan.arrival_time_s
            now = self.mission_time_s()
            if arrival_s - now < 5.0:
                continue
            for vc in self.vehicles.values():
                fm = vc.mission
                if (
                    fm is None
                    or vc.arrived
                    or vc.held
                    or not vc.track.connected
                    or vc.lock.locked()
                    or not vc.flying_mission
                    or not fm.waypoints_m.size
                ):
                    continue
                seqs = waypoint_seqs(fm.items)
                if not seqs or vc.track.current_seq < seqs[0]:
                    continue  # still taking off: the mission's own speed item comes first
                speed = self._speed_for_arrival_mps(vc, arrival_s - now)
                if abs(speed - fm.speed_mps) > 0.05:  # 0.15 m/s let a vehicle end 4-5 s late
                    async with vc.lock:
                        if await vc.set_speed(speed):
                            fm.speed_mps = speed

    async def _resume_after_restart(self) -> list[int]:
        """Completing a replan a killed daemon had started: the vehicles it held whose new
        mission is on board (verified) resume it; the others stay held for an operator."""
        out: list[int] = []
        if self._team_held or not self.clock.launched:
            return out
        for vc in self.vehicles.values():
            fm, want = vc.mission, vc.wanted
            if not vc.held or vc.arrived or fm is None or want is None or fm.rev != want.rev:
                continue
            try:
                await vc.set_mode(FlightRole.MISSION, confirm=False)
            except GcsPlannerError:
                continue
            vc.held = False
            out.append(vc.sysid)
            log.warning("vehicle %s resumes the mission its replan uploaded", vc.vehicle.name)
        return out

    def _nearest_zone(self, vc: VehicleControl) -> NoFlyZone | None:
        here = vc.track.position_m
        if here is None or not self.zones:
            return None
        p = here

        def dist(z: NoFlyZone) -> float:
            c = np.asarray(z.center_m if z.is_circle else np.mean(np.asarray(z.polygon_m), axis=0))
            return float(np.hypot(p[0] - c[0], p[1] - c[1]))

        return min((z for z, _ in self.zones), key=dist)

    def plan_view(self) -> Plan:
        """The plan as the vehicles fly it: each vehicle's waypoints are those of the mission on
        board (what ``next_waypoint_index`` in its state counts in)."""
        assert self.plan is not None
        p = self.plan
        for vc in self.vehicles.values():
            fm = vc.mission or vc.wanted
            if fm is not None:
                p = p.replace_vehicle(dc_replace(p.vehicle(vc.sysid), waypoints_m=fm.waypoints_m))
        return p

    def vehicle_states(
        self, lead_s: float, braking: set[int] | frozenset[int] = frozenset()
    ) -> list[Any]:
        """Planner states: vehicles in ``braking`` where they will come to rest (straight ahead,
        at ``brake_decel_mps2``), the others walked ``lead_s`` (wall) ahead along their paths."""
        from gcs_planner.planning.emergency import VehicleState

        assert self.plan is not None
        out = []
        for s, vc in self.vehicles.items():
            fm, t = vc.mission or vc.wanted, vc.track
            vp = self.plan.vehicle(s)
            if fm is None or t.position_m is None:
                wp0 = np.asarray(vp.waypoints_m[0], float)
                out.append(VehicleState(s, wp0, np.zeros(3), 1, arrived=vc.arrived))
                continue
            k = fm.next_waypoint_index(t.current_seq)
            if s in braking:
                v = np.asarray(t.velocity_mps, dtype=float)
                stop = t.position_m + v * np.linalg.norm(v) / (2.0 * self.cfg.brake_decel_mps2)
                out.append(VehicleState(s, stop, np.zeros(3), k, arrived=vc.arrived))
                continue
            speed = fm.speed_mps or vp.cruise_speed_mps
            lead = lead_s * self.cfg.time_scale
            pos, vel, idx = predict_state(
                t.position_m, t.velocity_mps, fm.waypoints_m, k, lead, speed
            )
            out.append(VehicleState(s, pos, vel, idx, arrived=vc.arrived))
        return out

    def _remaining_path_m(self, vc: VehicleControl) -> np.ndarray:
        fm, t = vc.mission, vc.track
        if fm is None or t.position_m is None:
            return np.zeros((0, 3))
        k = fm.next_waypoint_index(t.current_seq)
        return np.vstack([t.position_m[None, :], fm.waypoints_m[k:]])

    def _speed_for_arrival_mps(self, vc: VehicleControl, time_left_s: float) -> float:
        v = vc.vehicle
        climb, descent = v.climb_rate_mps, v.descent_rate_mps
        if vc.vertical_limits_mps is not None:  # what the autopilot will really do
            climb = min(climb, vc.vertical_limits_mps[0])
            descent = min(descent, vc.vertical_limits_mps[1])
        return flight.speed_for_time_mps(
            self._remaining_path_m(vc),
            time_left_s,
            v.speed_min_mps,
            v.speed_max_mps,
            climb,
            descent,
        )

    async def _replan(
        self, ev: DaemonEvent, zone: NoFlyZone, force: list[int] | None = None
    ) -> dict[str, Any]:
        """Replan around ``zone`` (already in self.zones). See the module docstring."""
        from gcs_planner.planning import emergency

        assert self.plan is not None
        t_event = ev.raised_wall_s
        at_s = ev.at_s if ev.at_s is not None else self.mission_time_s()
        view = self.plan_view()
        now_states = self.vehicle_states(0.0)
        affected = set(emergency.affected_vehicles(view, now_states, zone, self.mission.planner))
        affected |= set(force or ())
        affected = {s for s in affected if not self.vehicles[s].arrived}
        if not affected:
            await self._upload_fences()
            log.info("zone %s crosses no remaining path; fence updated", zone.name)
            resumed = await self._resume_after_restart() if ev.source == "journal" else []
            self.save()
            return self._event_record(
                ev.kind,
                at_s,
                zone=zone.name,
                source=ev.source,
                affected=[],
                replan_latency_s=None,
                **({"resumed": resumed} if resumed else {}),
            )
        held: set[int] = set()
        if self.cfg.replan_hold and self.clock.launched:
            # Stop the affected vehicles where they are, rather than let them fly on towards
            # the zone for however long planning takes; the new path starts where they stopped.
            targets = [self.vehicles[s] for s in sorted(affected) if self.vehicles[s].track.armed]
            res = await asyncio.gather(
                *(vc.hold(confirm=False) for vc in targets),
                return_exceptions=True,
            )
            held = {
                vc.sysid for vc, r in zip(targets, res, strict=True) if not isinstance(r, Exception)
            }
        t_snapshot_s = self.mission_time_s()
        states = self.vehicle_states(self.lead_s, frozenset(held))
        # A vehicle inside the zone (it popped up on top of it, or a fence breach) cannot be
        # planned from there: plan it from the nearest point outside, and fly it out first.
        exits: dict[int, np.ndarray] = {}
        margin_m = self.mission.planner.no_fly_margin_m + 3.0
        for i, st in enumerate(states):
            out = exit_point(zone, np.asarray(st.position_m, dtype=float), margin_m)
            if out is not None and st.sysid in affected:
                exits[st.sysid] = np.asarray(st.position_m, dtype=float)
                states[i] = dc_replace(st, position_m=out, velocity_mps=np.zeros(3))
                log.warning(
                    "vehicle %s is within %.0f m of %s: leaving it by (%.0f, %.0f) first",
                    self.vehicles[st.sysid].vehicle.name,
                    margin_m,
                    zone.name,
                    out[0],
                    out[1],
                )
        seed = self.mission.planner.seed * 1000 + self.plan_rev
        t0 = time.monotonic()
        try:
            _, result = await self.pool.replan(
                self.mission_now(), view, states, zone, seed, force=True
            )
        except Exception as exc:  # a failed, killed or timed-out planner is a reported failure
            # the others fly on with paths that are clear of the zone; these wait for an operator
            log.error(
                "replanning around %s failed: %s; holding %s", zone.name, exc, sorted(affected)
            )
            for s in sorted(affected):
                vc = self.vehicles[s]
                if vc.track.armed and not vc.held:
                    with contextlib.suppress(GcsPlannerError):
                        await vc.hold(confirm=False)
            return self._event_record(
                ev.kind,
                at_s,
                zone=zone.name,
                source=ev.source,
                affected=sorted(affected),
                error=str(exc),
            )
        planning_s = time.monotonic() - t0
        new_plan: Plan = result.plan
        self.replans.append(
            {
                "at_s": at_s,
                "zone": zone,
                "before": view,
                "after": new_plan,
                "positions_m": {st.sysid: np.asarray(st.position_m) for st in states},
                "new_starts_m": dict(result.new_start_m),
            }
        )
        # the affected, and any other vehicle separation had to move
        replanned = set(result.replanned) | (affected & set(force or ())) | set(exits)
        self.plan_rev += 1
        rev = self.plan_rev
        applies = []
        for vc in self.vehicles.values():
            if vc.arrived or vc.sysid not in replanned:
                continue
            vc.replans += 1
            vp = new_plan.vehicle(vc.sysid)
            wps = np.asarray(vp.waypoints_m, dtype=float)
            if vc.sysid in exits:  # from where it is, out of the zone, then the planned path
                wps = np.vstack([exits[vc.sysid][None, :], wps])
            else:  # it moved while this was planned: from where it is now, never behind it
                wps = self._from_here(vc, wps)
            fm = self._flown(vc, wps, vp.cruise_speed_mps, rev)
            vc.wanted = fm
            applies.append((vc.sysid, self._timed_apply(vc, fm)))
        # intent before acting: a daemon killed during the uploads restarts wanting the new
        # missions (it completes them), never the old ones that cross the zone
        self.save()
        results = await asyncio.gather(*(a for _, a in applies))
        ok = {s: r[0] for (s, _), r in zip(applies, results, strict=True)}
        done_at = {s: r[1] for (s, _), r in zip(applies, results, strict=True)}
        latency_s = max(done_at.values(), default=time.monotonic()) - t_event
        # Held vehicles start their new paths now, not at the snapshot: the team's arrival moves
        # with them, and the others' speeds are set for it from where they really are.
        t_start_s = self.mission_time_s() if held else t_snapshot_s
        arrival_s = t_start_s + new_plan.arrival_time_s
        for s in held - replanned:
            await self.vehicles[s].set_mode(FlightRole.MISSION, confirm=False)
            self.vehicles[s].held = False
        speeds = await self._recoordinate(replanned, arrival_s, new_plan)
        self.plan, self.plan_t0_s = new_plan, arrival_s - new_plan.arrival_time_s
        self.lead_s = max(0.5 * self.lead_s + 0.5 * (time.monotonic() - t_event), 0.2)
        await self._upload_fences()
        rec = self._event_record(
            ev.kind,
            at_s,
            zone=zone.name,
            source=ev.source,
            affected=sorted(replanned),
            held=sorted(held),
            replan_latency_s=round(latency_s, 3),
            planning_s=round(planning_s, 3),
            uploads_ok={str(k): v for k, v in ok.items()},
            speeds_mps={str(k): round(v, 2) for k, v in speeds.items()},
            plan_revision=rev,
            arrival_time_s=round(arrival_s, 2),
            notes=list(result.notes),
        )
        log.info(
            "replanned around %s: affected %s, latency %.2f s (planning %.2f s)",
            zone.name,
            sorted(replanned),
            latency_s,
            planning_s,
        )
        self.save()
        return rec

    async def _recoordinate(
        self, replanned: set[int], arrival_s: float, new_plan: Plan
    ) -> dict[int, float]:
        """Vehicles whose path did not change keep their mission and get a new speed so that they
        arrive at ``arrival_s`` from where they are now (re-uploaded only if the planner changed
        their path, e.g. added a loiter)."""
        out: dict[int, float] = {}
        now = self.mission_time_s()
        for vc in self.vehicles.values():
            if vc.arrived or vc.sysid in replanned or vc.mission is None:
                continue
            vp = new_plan.vehicle(vc.sysid)
            fm = vc.mission
            k = fm.next_waypoint_index(vc.track.current_seq)
            same = len(vp.waypoints_m) - 1 == len(fm.waypoints_m) - k and np.allclose(
                vp.waypoints_m[1:], fm.waypoints_m[k:], atol=0.5
            )
            if not same:
                vc.replans += 1
                wps = self._from_here(vc, np.asarray(vp.waypoints_m, dtype=float))
                new_fm = self._flown(vc, wps, vp.cruise_speed_mps, self.plan_rev)
                await self._apply(vc, new_fm, save=False)
                out[vc.sysid] = vp.cruise_speed_mps
                continue
            speed = self._speed_for_arrival_mps(vc, max(arrival_s - now, 1e-3))
            if abs(speed - fm.speed_mps) > 0.05 and await vc.set_speed(speed):
                fm.speed_mps = speed
            out[vc.sysid] = fm.speed_mps
        return out
