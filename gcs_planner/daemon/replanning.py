"""Replanning around a pop-up zone, re-coordinating the team's arrival, and keeping it.

Affected vehicles (whose remaining path meets the zone) are told to hold (BRAKE) and planned at
once, in parallel with the hold, from the stopping point bounded from their state at the event
(``supervisor.hold.stop_bound``; ``replan_hold=False`` lets them fly on and predicts where they
will be). An infeasible replan is tried again with other seeds while they hold; a vehicle
whose goal lies in a zone is never sent to the planner (no path can end there). A replan that
still fails leaves its vehicles holding and is retried (``supervisor.replan_retry``: journalled,
on a backoff, at once when the zones change, with a larger search each time, from where they
hold); after three failures they are stranded: an error and a ``stranded`` event, their
state says so, and ``--exit-when-done`` ends (exit 1) reporting them in ``not_finished``. A vehicle the
planner had to move as well to keep the paths apart (``ReplanResult.replanned``) is planned from
where it is predicted to be and flies on into its new path, uploaded while it flies, once the leg
from where it is onto that path is checked (buildings, zones, the others' new paths; the record's
``flown_on``); with no such leg it is held as the affected are. Every held vehicle gets its
new mission uploaded and verified while it holds, then goes back to AUTO only as its
``ResumeGate`` allows (``daemon.resume``): the hold confirmed from telemetry (mode and speed) and
the leg from where it rests to its new path checked against buildings, zones and the other
vehicles, or, still braking, straight on to its bounded stopping point. A connecting leg that
cannot be made safe keeps it holding, with an error, a ``replan_refused`` event and the reason in
the replan's record. The others keep their missions and only get a new speed for the team's new
arrival time, from where they really are once the new paths are on board. While flying, a slow
loop trims every vehicle's speed towards that common arrival time (turns and acceleration make
vehicles late). A vehicle inside a zone (it popped up on top of it, or a breach) is first flown
out by the nearest way whose point and straight leg keep the safety distance (``exit_point``:
around the grown outline, or over its ceiling); with none it holds there, with an error and a
``no_way_out`` event, and the replan fails (retried while it holds).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Coroutine, Mapping
from dataclasses import replace as dc_replace
from typing import Any

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.config import DaemonEvent, EventKind, EventSource
from gcs_planner.daemon.events import Record
from gcs_planner.daemon.progress import predict_state
from gcs_planner.daemon.resume import Outcome, bound_now, gated_apply, other_paths, separated
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.errors import GcsPlannerError, InfeasibleMissionError
from gcs_planner.mavlink.items import ON_GROUND_BELOW_M, waypoint_seqs
from gcs_planner.mavlink.retry import UPLOADS
from gcs_planner.planning import flight
from gcs_planner.planning.deconflict import ARRIVES_EARLY
from gcs_planner.planning.result import Plan
from gcs_planner.supervisor import arrival_trim, replan_retry
from gcs_planner.supervisor.hold import LegCheck, StopBound, StopLimits, braking_distance_m
from gcs_planner.supervisor.zone_exit import (
    CONNECT_TOLERANCE_M,
    LegClear,
    exit_point,
    goal_blocked,
    inside_margin,
    leaves_no_closer,
    way_out_check,
)
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger("gcs_planner.daemon.orchestrator")
REPLAN_SEEDS = 3  # an infeasible replan is tried again with another seed, this many in all
ARRIVAL_SLIDE_LOG_S = 1.0  # the arrival trim logs a later common arrival in steps of this
ARRIVAL_SLIDE_MARGIN_S = 5.0  # of the 4d buffer, kept for tracking when the arrival slides
# an affected vehicle whose stop is not clear flies on when the zone is farther than this many
# (wall) seconds at its top speed beyond where its guard would hold it (a replan takes 0.2-0.5 s
# at 0 % loss; a slower one, the guard holds)
FLY_ON_HORIZON_S = 1.0
FLY_ON_GUARD_STEP_S = 0.05  # how often the guard of a vehicle flying on looks (wall seconds)
REJOINS = 3  # a vehicle whose way back was refused is replanned from where it holds, at most


class ReplanMixin(DaemonState):
    async def _arrival_control(self) -> None:
        """Closed-loop trim of each vehicle's speed towards the team's common arrival time:
        planned speeds assume ideal legs; turns, acceleration and wind make vehicles late or
        early, and a small DO_CHANGE_SPEED now and then keeps them arriving together. The
        period is in mission (vehicle) seconds: a SITL at speed-up 5 is trimmed five times as
        often in wall time, as often per metre flown."""
        assert self.cfg.arrival_control_s is not None
        last_s = -float("inf")
        slide_logged_s = -math.inf
        while True:
            await asyncio.sleep(0.1)
            if self.mission_time_s() - last_s < self.cfg.arrival_control_s:
                continue
            last_s = self.mission_time_s()
            if (
                not self.clock.launched
                or self.phase != "flying"
                or self.team.team_held
                or self.team.plan is None
                or self._busy
                or not self._events.empty()
            ):
                continue
            planned_s = self.team.plan_t0_s + self.team.plan.arrival_time_s
            decision = arrival_trim.trim(
                self.mission_time_s(),
                planned_s,
                [self._trim_vehicle(vc) for vc in self._trim_candidates()],
                [self._trim_vehicle(vc) for vc in self._held_aloft()],
                self._arrival_slide_max_s(),
            )
            if decision is None:
                continue
            if decision.slide_s > ARRIVAL_SLIDE_LOG_S and (
                decision.arrival_s - slide_logged_s > ARRIVAL_SLIDE_LOG_S
            ):
                slide_logged_s = decision.arrival_s
                log.info(
                    "arrival together moved %.1f s later: a vehicle cannot arrive sooner at its "
                    "top speed",
                    decision.slide_s,
                )
            for cmd in decision.commands:
                vc = self.vehicles[cmd.sysid]
                fm = vc.mission
                assert fm is not None
                async with vc.lock:
                    if await vc.set_speed(cmd.speed_mps):
                        fm.speed_mps = cmd.speed_mps

    async def _resume_after_restart(
        self, skip: set[int] | frozenset[int] = frozenset()
    ) -> list[int]:
        """Completing a replan a killed daemon had started: the vehicles it held whose new
        mission is on board (verified) resume it; the others stay held for an operator.
        ``skip``: those the redone replan itself brought through their gates."""
        out: list[int] = []
        if self.team.team_held or not self.clock.launched:
            return out
        for vc in self.vehicles.values():
            if vc.sysid in skip:
                continue
            fm, want = vc.mission, vc.wanted
            # held by the killed daemon, even when its journal did not learn it (killed between
            # the hold and the next save: kill bench point 15 sat in BRAKE for ever)
            braked = vc.track.custom_mode == vc.mode_for(FlightRole.HOLD).custom_mode
            if not (vc.held or braked) or vc.arrived or fm is None or want is None:
                continue
            if fm.rev != want.rev:
                continue
            if vc.sysid in self.team.operator_held:
                continue  # held by the operator: only the operator's resume lets it go
            if vc.sysid in self.team.failed_replans.waiting():
                continue  # its replan failed: what it has on board may cross the zone
            # through its gate: from where it holds now, on a checked leg
            res = await self._through_gate(vc, fm, upload=False)
            if res.deferred:
                log.info("vehicle %s: keeps holding: %s", vc.vehicle.name, res.deferred)
                continue
            if not res.ok:
                log.error("vehicle %s: keeps holding: %s", vc.vehicle.name, res.refused)
                self._event_record(Record.REPLAN_REFUSED, affected=[vc.sysid], reason=res.refused)
                self._request_rejoin(vc, res.refused)  # a new path from where it holds
                continue
            out.append(vc.sysid)
            log.warning("vehicle %s resumes its verified mission through its gate", vc.vehicle.name)
        return out

    def _position_unknown(self) -> list[str]:
        """Flying vehicles the daemon has no position of (it would plan them from their start)."""
        return [
            vc.vehicle.name
            for vc in self.vehicles.values()
            if self.clock.launched
            and vc.track.armed
            and not vc.arrived
            and vc.track.position_m is None
        ]

    def _nearest_zone(self, vc: VehicleControl) -> NoFlyZone | None:
        here = vc.track.position_m
        if here is None or not self.team.zones:
            return None
        p = here

        def dist(z: NoFlyZone) -> float:
            c = np.asarray(z.center_m if z.is_circle else np.mean(np.asarray(z.polygon_m), axis=0))
            return float(np.hypot(p[0] - c[0], p[1] - c[1]))

        return min((z for z, _ in self.team.zones), key=dist)

    def plan_view(self) -> Plan:
        """The plan as the vehicles fly it: each vehicle's waypoints are those of the mission on
        board (what ``next_waypoint_index`` in its state counts in)."""
        assert self.team.plan is not None
        p = self.team.plan
        for vc in self.vehicles.values():
            fm = vc.mission or vc.wanted
            if fm is not None:
                p = p.replace_vehicle(dc_replace(p.vehicle(vc.sysid), waypoints_m=fm.waypoints_m))
        return p

    def vehicle_states(
        self, lead_s: float, braking: Mapping[int, StopBound] | None = None
    ) -> list[Any]:
        """Planner states: vehicles in ``braking`` at rest at the stopping point of their
        ``supervisor.hold.stop_bound``, moving on along its braking line (their course: the
        new start lies straight ahead on it, where the resume gate lets a vehicle still braking
        go on without stopping), the others walked ``lead_s`` (wall) ahead along their paths."""
        from gcs_planner.planning.emergency import VehicleState

        assert self.team.plan is not None
        out = []
        for s, vc in self.vehicles.items():
            fm, t = vc.mission or vc.wanted, vc.track
            vp = self.team.plan.vehicle(s)
            if fm is None or t.position_m is None:
                wp0 = np.asarray(vp.waypoints_m[0], float)
                out.append(VehicleState(s, wp0, np.zeros(3), 1, arrived=vc.arrived))
                continue
            k = fm.next_waypoint_index(t.current_seq)
            if braking and s in braking:
                b = braking[s]
                stop = np.asarray(b.point_m, dtype=float)
                line = (stop - np.asarray(b.from_m, dtype=float))[:2]
                course = line if float(np.hypot(*line)) > 1e-6 else None
                out.append(VehicleState(s, stop, np.zeros(3), k, arrived=vc.arrived, course=course))
                continue
            speed = fm.speed_mps or vp.cruise_speed_mps
            lead = lead_s * self.cfg.time_scale
            stops = flight.stops(fm.waypoints_m, vc.vehicle.speed_max_mps)
            pos, vel, idx = predict_state(
                t.position_m, t.velocity_mps, fm.waypoints_m, k, lead, speed, stops
            )
            out.append(VehicleState(s, pos, vel, idx, arrived=vc.arrived))
        return out

    def _remaining_path_m(self, vc: VehicleControl) -> np.ndarray:
        fm, t = vc.mission, vc.track
        if fm is None or t.position_m is None:
            return np.zeros((0, 3))
        k = fm.next_waypoint_index(t.current_seq)
        return np.vstack([t.position_m[None, :], fm.waypoints_m[k:]])

    def _trim_candidates(self) -> list[VehicleControl]:
        """The vehicles the arrival trim may adjust: flying their mission past its takeoff and
        start hold, connected, not held, not busy."""
        out = []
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
            first = next((i for i in fm.items if i.seq == seqs[0]), None)
            if (
                vc.track.current_seq == seqs[0]
                and first is not None
                and first.param1 > (flight.STOP_HOLD_S)
            ):
                continue  # its start hold: the planned arrival already counts the wait
            out.append(vc)
        return out

    def _held_aloft(self) -> list[VehicleControl]:
        """Vehicles held in the air with a mission to finish: not trimmed, but each second they
        hold makes their earliest arrival later, and the others start slowing for them then
        (counted only once they resumed, test_arrival_slide's uav3 was too near its goal by
        then to slow enough, even at its slowest, and arrived 15 s before the held uav1)."""
        return [
            vc
            for vc in self.vehicles.values()
            if vc.held
            and not vc.arrived
            and vc.mission is not None
            and vc.mission.waypoints_m.size
            and vc.track.connected
            and vc.track.armed
        ]

    def _vertical_rates_mps(self, vc: VehicleControl) -> tuple[float, float]:
        v = vc.vehicle
        climb, descent = v.climb_rate_mps, v.descent_rate_mps
        if vc.vertical_limits_mps is not None:  # what the autopilot will really do
            climb = min(climb, vc.vertical_limits_mps[0])
            descent = min(descent, vc.vertical_limits_mps[1])
        return climb, descent

    def _trim_vehicle(self, vc: VehicleControl) -> arrival_trim.TrimVehicle:
        """What the arrival trim needs of ``vc`` (its mission is on board)."""
        assert vc.mission is not None
        v = vc.vehicle
        climb, descent = self._vertical_rates_mps(vc)
        return arrival_trim.TrimVehicle(
            vc.sysid,
            self._remaining_path_m(vc),
            vc.mission.speed_mps,
            math.hypot(*vc.track.velocity_mps[:2]),
            float(np.linalg.norm(vc.track.velocity_mps)),
            v.speed_min_mps,
            v.speed_max_mps,
            climb,
            descent,
        )

    def _arrival_slide_max_s(self) -> float:
        """How much later than planned the trim may bring the team in: under the 4d rule its
        timing buffer less ``ARRIVAL_SLIDE_MARGIN_S`` (the plan's separation holds while every
        vehicle keeps within the buffer of its timeline, and a slid vehicle is at most the
        slide behind it), under 3d any (the separation is in space)."""
        p = self.mission.planner
        if p.separation_rule != "4d":
            return math.inf
        return max(p.separation_buffer_s - ARRIVAL_SLIDE_MARGIN_S, 0.0)

    def _speed_for_arrival_mps(self, vc: VehicleControl, time_left_s: float) -> float:
        return self._trim_vehicle(vc).speed_for_mps(time_left_s)

    async def _replan(
        self, ev: DaemonEvent, zone: NoFlyZone, force: list[int] | None = None
    ) -> dict[str, Any]:
        """Replan around ``zone`` (already in force: ``team.zones``). See the module docstring."""
        from gcs_planner.planning import emergency

        assert self.team.plan is not None
        t_event = ev.raised_wall_s
        at_s = ev.at_s if ev.at_s is not None else self.mission_time_s()
        if self.clock.launched:  # planned from where each flying one is, never from its start
            await asyncio.gather(
                *(
                    self._wait_position(vc)
                    for vc in self.vehicles.values()
                    if vc.track.armed and not vc.arrived
                )
            )
        view = self.plan_view()
        now_states = self.vehicle_states(0.0)
        affected = set(emergency.affected_vehicles(view, now_states, zone, self.mission.planner))
        affected |= set(force or ())
        affected = {s for s in affected if not self.vehicles[s].arrived}
        if not affected:
            await self._upload_fences()
            log.info("zone %s crosses no remaining path; fence updated", zone.name)
            resumed = await self._resume_after_restart() if ev.source is EventSource.JOURNAL else []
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
        # Hold the affected vehicles and plan at once, in parallel: the plan starts from each
        # one's stopping point bounded from its state now (supervisor.hold), not from where a
        # hold confirmed seconds later would tell.
        breach = ev.kind is EventKind.FENCE_BREACH
        bounds, targets, flies_on, hold_task = self._hold_affected(affected, zone, breach)
        t_snapshot_s = self.mission_time_s()
        # the ones flying on are planned from where they will be when the new plan takes
        # effect, ``lead_s`` (wall) from now: the plan's clock starts then
        lead_mission_s = self.lead_s * self.cfg.time_scale
        states = self.vehicle_states(self.lead_s, bounds)
        exits, trapped = self._ways_out(states, affected, zone, at_s)
        seed = self.mission.planner.seed * 1000 + self.team.plan_rev
        # a retry of a failed replan searches harder (and with other seeds)
        failure = (
            self.team.failed_replans.failures.get(ev.id or "")
            if ev.source is EventSource.RETRY
            else None
        )
        tries = 0 if failure is None else failure.attempts
        seed += 104729 * tries
        planning_mission = replan_retry.relaxed(self.mission_now(), tries)
        t0 = time.monotonic()
        held: set[int] = set()
        hold_s: float | None = None
        try:
            # never ask the planner for the impossible: a goal in a zone has no path to it
            blocked = self._goals_blocked(affected)
            if blocked:
                raise InfeasibleMissionError("; ".join(blocked.values()))
            unknown = self._position_unknown()
            if unknown:
                raise GcsPlannerError(f"no position from {', '.join(unknown)} yet")
            if trapped:
                raise InfeasibleMissionError("; ".join(trapped.values()))
            # a rejoin (and its retries): the held vehicle is planned anew from where it holds,
            # whether or not the zone meets its path (its way back was refused, not crossed)
            rejoin = ev.kind is EventKind.REJOIN or (
                failure is not None and failure.kind == EventKind.REJOIN
            )
            also = tuple(sorted(force or ())) if rejoin else ()

            def plan(attempt: int) -> Coroutine[Any, Any, Any]:
                return self.pool.replan(
                    planning_mission,
                    view,
                    states,
                    zone,
                    seed + 7919 * attempt,
                    force=True,
                    also=also,
                    exits=exits,
                )

            planning = asyncio.ensure_future(plan(0))
            if hold_task is not None:
                res = await hold_task
                hold_s = time.monotonic() - t_event
                held = {
                    vc.sysid
                    for vc, r in zip(targets, res, strict=True)
                    if not isinstance(r, BaseException)
                }
            for attempt in range(1, REPLAN_SEEDS + 1):
                try:
                    _, result = await planning
                    break
                except InfeasibleMissionError as exc:
                    # the vehicles hold: another seed costs a planning time, not a vehicle
                    if attempt == REPLAN_SEEDS:
                        raise
                    log.warning("replan around %s: %s; trying another seed", zone.name, exc)
                    planning = asyncio.ensure_future(plan(attempt))
        except Exception as exc:  # a failed, killed or timed-out planner is a reported failure
            # the others fly on with paths that are clear of the zone; these hold, and the
            # replan is tried again (supervisor.replan_retry) until it succeeds
            log.error(
                "replanning around %s failed: %s; holding %s", zone.name, exc, sorted(affected)
            )
            if hold_task is not None and not hold_task.done():
                with contextlib.suppress(Exception):
                    await hold_task
            for s in sorted(affected):
                vc = self.vehicles[s]
                if vc.track.armed and not vc.held:
                    with contextlib.suppress(GcsPlannerError):
                        await vc.hold(confirm=False)
            retry = self._replan_failed(ev, zone, sorted(affected), str(exc))
            return self._event_record(
                ev.kind,
                at_s,
                zone=zone.name,
                source=ev.source,
                affected=sorted(affected),
                error=str(exc),
                **retry,
            )
        planning_s = time.monotonic() - t0
        new_plan: Plan = result.plan
        for note in result.notes:  # the team does not arrive together: the operator hears it
            if ARRIVES_EARLY in note:
                log.warning("replan around %s: %s", zone.name, note)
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
        rev = self.team.new_revision()
        applies = []
        flying_on: set[int] = set()
        for vc in self.vehicles.values():
            if vc.arrived or vc.sysid not in replanned:
                continue
            vc.replans += 1
            vp = new_plan.vehicle(vc.sysid)
            wps = np.asarray(vp.waypoints_m, dtype=float)
            if vc.sysid in exits:  # from where it is, out of the zone, then the planned path
                fm = self._flown(vc, wps, vp.cruise_speed_mps, rev)
                vc.wanted = fm
                applies.append((vc.sysid, self._plain_apply(vc, fm)))
                continue
            # moved by separation only (its old path is clear of the zone), or affected but
            # not held (its stop is not clear, the zone far: its guard holds it should the new
            # mission be slow): it flies on into its new one (no braking to a hold first)
            # where the leg from where it is checks out, as a held vehicle's way back would
            fly_on = (vc.sysid not in affected or vc.sysid in flies_on) and (
                vc.sysid not in held and not vc.held
            )
            if fly_on:
                flying_on.add(vc.sysid)
            applies.append(
                (
                    vc.sysid,
                    self._apply_replanned(
                        vc,
                        wps,
                        vp.cruise_speed_mps,
                        rev,
                        bounds.get(vc.sysid),
                        vc.sysid in held,
                        fly_on=fly_on,
                    ),
                )
            )
        # intent before acting: a daemon killed during the uploads restarts wanting the new
        # missions (it completes them), never the old ones that cross the zone
        self.save()
        results = await asyncio.gather(*(a for _, a in applies))
        ok = {s: r[0] for (s, _), r in zip(applies, results, strict=True)}
        done_at = {s: r[1] for (s, _), r in zip(applies, results, strict=True)}
        outcomes = {s: r[2] for (s, _), r in zip(applies, results, strict=True) if r[2]}
        flown_on = sorted(s for s in flying_on if ok[s] and s not in outcomes)
        latency_s = max(done_at.values(), default=time.monotonic()) - t_event
        resumed_at = [o.resumed_at_s for o in outcomes.values() if o.resumed_at_s is not None]
        uploaded_at = [o.uploaded_at_s for o in outcomes.values() if o.uploaded_at_s is not None]
        refused = {s: o.refused for s, o in outcomes.items() if o.refused}
        # those refused a way back are replanned from where they hold (rejoin), and handed to
        # the failed-replan retry once those run out: only the others are done with it
        self._replan_succeeded(ev, replanned, set(refused))
        # Held vehicles start their new paths now, not at the snapshot: the team's arrival moves
        # with them, and the others' speeds are set for it from where they really are.
        t_start_s = self.mission_time_s() if held else t_snapshot_s + lead_mission_s
        arrival_s = t_start_s + new_plan.arrival_time_s
        for s in held - replanned - self.team.operator_held:
            await self.vehicles[s].set_mode(FlightRole.MISSION, confirm=False)
            self.vehicles[s].held = False
        speeds, repathed = await self._recoordinate(replanned, arrival_s, new_plan)
        self.team.adopt(new_plan, arrival_s - new_plan.arrival_time_s)
        # completing a killed daemon's replan: a vehicle it held that this replan did not move
        # (its mission on board is what is wanted) resumes through its gate too
        resumed = (
            await self._resume_after_restart(replanned) if ev.source is EventSource.JOURNAL else []
        )
        # the next replan's lead: how long this one took to take effect (each new first item
        # confirmed), not the whole handler (re-coordination, fences)
        self.lead_s = max(0.5 * self.lead_s + 0.5 * latency_s, 0.2)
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
            hold_s=None if hold_s is None else round(hold_s, 3),
            uploaded_s=round(max(uploaded_at) - t_event, 3) if uploaded_at else None,
            resumed_s=round(max(resumed_at) - t_event, 3) if resumed_at else None,
            resumed_from={
                str(s): "hold" if o.confirmed else "stopping point"
                for s, o in outcomes.items()
                if o.ok
            },
            flown_on=flown_on,
            stop_past_m={
                str(s): round(o.stop_past_m, 2)
                for s, o in outcomes.items()
                if o.stop_past_m is not None
            },
            refused={str(k): v for k, v in refused.items()},
            deferred={str(s): o.deferred for s, o in outcomes.items() if o.deferred},
            uploads_ok={str(k): v for k, v in ok.items()},
            speeds_mps={str(k): round(v, 2) for k, v in speeds.items()},
            recoordinated_paths=sorted(repathed),
            plan_revision=rev,
            arrival_time_s=round(arrival_s, 2),
            notes=list(result.notes),
            **({"resumed": resumed} if resumed else {}),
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

    def _hold_affected(
        self, affected: set[int], zone: NoFlyZone, breach: bool
    ) -> tuple[
        dict[int, StopBound], list[VehicleControl], set[int], asyncio.Future[list[Any]] | None
    ]:
        """Tell the affected vehicles that fly to hold (not waiting for it: the plan starts from
        each one's stopping point bounded from its state now), or to fly on: the bounds, the
        vehicles told to hold, those flying on, and the holds' task (None: nobody is held).

        A breach of our zone is held in fly-on mode too: the autopilot's fence already took
        the vehicle out of its mission (brake, RTL), and only a vehicle the daemon holds is
        sent back to it once its way out is verified on board (it stayed in BRAKE for good).
        An affected vehicle far from the zone whose stop would come close to a building (a
        BRAKE on a climbing leg over a roof ends below the leg) flies on along its checked
        path instead, guarded, and into the new one as a vehicle moved by separation does."""
        bounds: dict[int, StopBound] = {}
        flies_on: set[int] = set()
        if not ((self.cfg.replan_hold or breach) and self.clock.launched):
            return bounds, [], flies_on, None
        targets = [self.vehicles[s] for s in sorted(affected) if self.vehicles[s].track.armed]
        for vc in targets:
            b = bound_now(vc, self._stop_limits(vc), self.cfg.time_scale)
            if b is not None and not breach and self._flies_on_instead(vc, b, zone):
                flies_on.add(vc.sysid)
                guard = self._guard_flying_on(vc, zone, vc.mission)
                self._tasks.append(asyncio.create_task(guard))
            elif b is not None:
                bounds[vc.sysid] = b
        targets = [vc for vc in targets if vc.sysid not in flies_on]
        hold_task = asyncio.gather(
            *(vc.hold(confirm=False) for vc in targets), return_exceptions=True
        )
        return bounds, targets, flies_on, hold_task

    def _ways_out(
        self, states: list[Any], affected: set[int], zone: NoFlyZone, at_s: float
    ) -> tuple[dict[int, np.ndarray], dict[int, str]]:
        """Per affected vehicle inside ``zone``'s margin, the point its way out ends at (the
        planner starts its path there), or why it has none (``trapped``: it holds there)."""
        # A vehicle inside the zone (it popped up on top of it, or a fence breach) cannot be
        # planned from there: plan it from the nearest point outside, and fly it out first.
        # The way out is checked as a flown leg (buildings, the other zones, its end clear of
        # every zone); a vehicle with no safe way out holds where it is, loudly, and the
        # replan fails (retried while it holds) rather than fly it an unchecked leg.
        exits: dict[int, np.ndarray] = {}
        trapped: dict[int, str] = {}
        margin_m = self.mission.planner.no_fly_margin_m + 3.0
        clear: LegClear | None = None
        for st in states:
            pos = np.asarray(st.position_m, dtype=float)
            if st.sysid not in affected or not inside_margin(zone, pos, margin_m):
                continue
            if clear is None:
                clear = way_out_check(self.world(), zone, self.mission.planner)
            name = self.vehicles[st.sysid].vehicle.name
            try:
                ps = self.mission.planner
                out = exit_point(zone, pos, margin_m, clear, (ps.altitude_min_m, ps.altitude_max_m))
            except InfeasibleMissionError as exc:
                trapped[st.sysid] = f"vehicle {name}: {exc.reason}"
                log.error(
                    "vehicle %s is within %.0f m of %s and has NO SAFE WAY OUT (%s): it holds "
                    "there for an operator",
                    name,
                    margin_m,
                    zone.name,
                    exc.reason,
                )
                self._event_record(
                    Record.NO_WAY_OUT, at_s, zone=zone.name, affected=[st.sysid], error=exc.reason
                )
                continue
            if out is not None:  # the planner starts its path there, after this first leg
                exits[st.sysid] = out
                log.warning(
                    "vehicle %s is within %.0f m of %s: leaving it by (%.0f, %.0f) first",
                    self.vehicles[st.sysid].vehicle.name,
                    margin_m,
                    zone.name,
                    out[0],
                    out[1],
                )
        return exits, trapped

    async def _recoordinate(
        self, replanned: set[int], arrival_s: float, new_plan: Plan
    ) -> tuple[dict[int, float], set[int]]:
        """Vehicles whose path did not change keep their mission and get a new speed so that they
        arrive at ``arrival_s`` from where they are now (re-uploaded only if the planner changed
        their path, e.g. added a loiter). Returns each one's speed, and those re-uploaded."""
        out: dict[int, float] = {}
        repathed: set[int] = set()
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
                wps = np.asarray(vp.waypoints_m, dtype=float)
                apply = self._apply_replanned(
                    vc, wps, vp.cruise_speed_mps, self.team.plan_rev, None, False
                )
                # intent before acting, as for the replanned ones: killed during this upload,
                # a restart must want this new path, not re-upload the one it replaces
                self.save()
                await apply
                out[vc.sysid] = vp.cruise_speed_mps
                repathed.add(vc.sysid)
                continue
            speed = self._speed_for_arrival_mps(vc, max(arrival_s - now, 1e-3))
            if abs(speed - fm.speed_mps) > 0.05 and await vc.set_speed(speed):
                fm.speed_mps = speed
            out[vc.sysid] = fm.speed_mps
        return out, repathed

    # -- a replan that failed: held, retried, given up on loudly (supervisor.replan_retry) -------
    def _goals_blocked(self, sysids: set[int] | list[int]) -> dict[int, str]:
        """The vehicles among ``sysids`` whose goal lies in a zone in force (within the planner's
        no-fly margin): sysid -> why they cannot finish while that zone stands."""
        margin_m = self.mission.planner.no_fly_margin_m
        out: dict[int, str] = {}
        for s in sorted(sysids):
            v = self.vehicles[s].vehicle
            for z, _ in self.team.zones:
                if goal_blocked(z, v.goal_m, margin_m):
                    out[s] = (
                        f"vehicle {v.name}: its goal {np.round(v.goal_m, 1).tolist()} lies in "
                        f"no-fly zone {z.name!r} (or its {margin_m:g} m margin): no path can end "
                        "there while the zone stands"
                    )
                    break
        return out

    def _replan_failed(
        self,
        ev: DaemonEvent,
        zone: NoFlyZone | None,
        sysids: list[int],
        reason: str,
        attempts: int | None = None,
    ) -> dict[str, Any]:
        """Journal the failed replan as an intent (the held vehicles, the zone, why, how often),
        to be tried again; say loudly when its vehicles are given up on. Fields for its record."""
        from gcs_planner.daemon import journal as jn

        sysids = [s for s in sysids if not self.vehicles[s].arrived]
        if not sysids:
            return {}
        if ev.id is None:  # a scheduled zone: no API ticket yet, but a retry needs an id
            ev.id = self._ticket(ev.kind)
        before = self.team.failed_replans.failures.get(ev.id)
        kind = before.kind if before is not None else ev.kind
        zone_json: dict[str, Any] | None
        if zone is not None:
            zone_json = jn.zone_to_json(zone)
        else:
            zone_json = before.zone if before is not None else None
        now_s = self.mission_time_s()  # the backoff counts in mission seconds (a sped-up SITL's)
        was_stranded = (
            before is not None
            and before.attempts >= self.team.failed_replans.schedule.stranded_after
        )
        f = self.team.failed_replans.failed(ev.id, kind, sysids, reason, now_s, zone_json, attempts)
        wait_s = f.due_s - now_s
        stranded = f.attempts >= self.team.failed_replans.schedule.stranded_after
        for s in f.sysids:
            vc = self.vehicles[s]
            vc.state = (
                f"STRANDED, holding: {reason}"
                if stranded
                else f"holding: replan failed ({f.attempts}x), retry in {wait_s:.0f} s: {reason}"
            )
        if stranded and not was_stranded:
            t = self.mission_time_s()
            where = []
            for s in f.sysids:
                p = self.vehicles[s].track.position_m
                inside = [] if p is None else self.zone_check.inside(p, t)
                where.append(
                    f"{self.vehicles[s].vehicle.name} at "
                    f"{'?' if p is None else np.round(p, 1).tolist()}"
                    + (f" INSIDE {', '.join(sorted(inside))}" if inside else "")
                )
            log.error(
                "VEHICLE(S) %s CANNOT FINISH: the replan failed %d times (%s); they hold where "
                "they stopped; retried every %.0f s (mission time) and at once when the zones "
                "change (remove or move the zone, or take them over)",
                "; ".join(where),
                f.attempts,
                reason,
                self.team.failed_replans.schedule.max_s,
            )
            self._event_record(
                Record.STRANDED,
                affected=list(f.sysids),
                reason=reason,
                rejoins=f.attempts,
                where=where,
            )
        self.save()
        return {"retry": {"attempts": f.attempts, "in_s": round(wait_s, 1), "stranded": stranded}}

    def _replan_succeeded(self, ev: DaemonEvent, replanned: set[int], refused: set[int]) -> None:
        """The vehicles with a new path that were not refused their way back (``refused``: the
        rejoin replans take those on) no longer wait for a failed replan's retry."""
        f = (
            self.team.failed_replans.failures.get(ev.id or "")
            if ev.source is EventSource.RETRY
            else None
        )
        done = None
        if f is not None and not set(f.sysids) & refused:
            done = self.team.failed_replans.succeeded(f.id)
        for s in replanned - refused:
            self.team.failed_replans.forget_vehicle(s)
        if done is not None:
            log.warning(
                "replan %s succeeded after %d failed attempt(s): %s fly on",
                done.id,
                done.attempts,
                ", ".join(self.vehicles[s].vehicle.name for s in done.sysids),
            )
            self._event_record(Record.REPLAN_RETRY_SUCCEEDED, affected=list(done.sysids))

    def _queue_due_retries(self) -> None:
        """Queue the failed replans that are due again (the scheduler's tick)."""
        if not self.clock.launched or self.phase != "flying":
            return
        for f in self.team.failed_replans.due(self.mission_time_s()):
            f.sysids = tuple(s for s in f.sysids if not self.vehicles[s].arrived)
            if not f.sysids:
                self.team.failed_replans.succeeded(f.id)
                continue
            self.team.failed_replans.taken(f.id)
            log.info("retrying replan %s for %s (attempt %d)", f.id, list(f.sysids), f.attempts + 1)
            self._queue(DaemonEvent(EventKind.RETRY_REPLAN, source=EventSource.RETRY, id=f.id))

    async def _retry_replan(self, ev: DaemonEvent) -> dict[str, Any]:
        """One more attempt at a failed replan: its held vehicles planned anew from where they
        hold, in the world as it is now (a zone removed since is not avoided any more)."""
        f = self.team.failed_replans.failures.get(ev.id or "")
        if f is None:
            return {"ignored": "no longer needed"}
        try:
            sysids = [s for s in f.sysids if not self.vehicles[s].arrived]
            if not sysids:
                self.team.failed_replans.succeeded(f.id)
                return {"ignored": "its vehicles arrived"}
            named = None if f.zone is None else f.zone.get("name")
            zone = self.team.zone(named) or self.team.latest_zone()
            if zone is None:  # no zone left at all: back onto the missions they hold
                return await self._resume_held_on_board(ev, sysids)
            return await self._replan(ev, zone, force=sysids)
        finally:
            g = self.team.failed_replans.failures.get(f.id)
            if g is not None and g.running:  # the attempt ended without a verdict: due later
                g.running = False
                g.due_s = self.mission_time_s() + self.team.failed_replans.schedule.delay_s(
                    g.attempts
                )

    async def _resume_held_on_board(self, ev: DaemonEvent, sysids: list[int]) -> dict[str, Any]:
        """With no zone in force, the held vehicles' own missions are clear: each resumes the one
        on board, through its gate (from where it holds, on a checked leg)."""
        resumed, refused = [], {}
        for s in sysids:
            vc = self.vehicles[s]
            fm = vc.mission
            if fm is None or vc.sysid in self.team.operator_held:
                refused[s] = "no verified mission on board" if fm is None else "operator hold"
                continue
            out = await self._through_gate(vc, fm, upload=False)
            if out.ok:
                resumed.append(s)
            else:
                refused[s] = out.refused or out.deferred or "not resumed"
        if refused:
            rec = self._event_record(
                ev.kind, affected=sysids, error="; ".join(f"{k}: {v}" for k, v in refused.items())
            )
            rec.update(self._replan_failed(ev, None, sorted(refused), rec["error"]))
            return rec
        done = self.team.failed_replans.succeeded(ev.id or "")
        if done is not None:
            self._event_record(Record.REPLAN_RETRY_SUCCEEDED, affected=list(done.sysids))
        return self._event_record(ev.kind, affected=sysids, resumed=resumed)

    # -- resuming a replanned vehicle (supervisor.hold through daemon.resume) ---------------------
    def _stop_limits(self, vc: VehicleControl) -> StopLimits:
        """How its hold mode brakes (its autopilot's model, or the smaller of its braking
        parameter and ``brake_decel_mps2``) and its top speed (the larger of its WPNAV_SPEED
        and the mission's)."""
        ap = vc.autopilot
        decel, speed = self.cfg.brake_decel_mps2, vc.vehicle.speed_max_mps
        read = self.stop_limits_read.get(vc.sysid)
        if read is not None:
            decel, speed = min(decel, read[0]), max(speed, read[1])
        if ap.hold_decel_mps2 is not None:
            decel = ap.hold_decel_mps2
        return StopLimits(decel_mps2=decel, speed_max_mps=speed, response_s=ap.hold_response_s)

    async def _read_stop_limits(self, vc: VehicleControl) -> None:
        """The autopilot's braking acceleration and top speed parameters (in the background)."""
        out = await vc.read_optional_params(vc.autopilot.stop_params)
        if out and all(v > 0 for v in out):
            self.stop_limits_read[vc.sysid] = (out[0], out[1])

    async def _through_gate(
        self, vc: VehicleControl, fm: FlownMission, *, upload: bool = True
    ) -> Outcome:
        """``fm`` onto the holding ``vc`` (uploaded first unless ``upload`` is False: it is on
        board, verified) and back to AUTO only as its resume gate allows: from where it holds,
        on a connecting leg checked against buildings, zones and the others' paths, and only
        while neither the team nor the operator holds it."""
        return await gated_apply(
            vc,
            fm,
            self._stop_limits(vc),
            self._leg_check(vc, fm.speed_mps),
            policy=UPLOADS.with_attempts(self.cfg.upload_attempts),
            may_resume=lambda: self.team.may_resume(vc.sysid),
            upload=upload,
        )

    def _flies_on_instead(self, vc: VehicleControl, b: StopBound, zone: NoFlyZone) -> bool:
        """Better not held: its stop (the braking line from ``b``, and the same stop level at
        the altitude it brakes at, since ArduCopter stops climbing or descending well before it
        stops moving on) is not clear by the bound's lateral spread, while the zone is farther
        than FLY_ON_HORIZON_S of its speed (plus the margin): its checked path is the safer
        place to be while the replan runs. Logged."""
        if vc.held or not vc.flying_mission:
            return False  # not flying along its checked path: there is nothing to fly on
        lim = self._stop_limits(vc)
        level = np.asarray(b.point_m, dtype=float).copy()
        level[2] = float(b.from_m[2])
        a = np.repeat(np.asarray(b.from_m, dtype=float)[None], 2, axis=0)
        ends = np.stack([np.asarray(b.point_m, dtype=float), level])
        if bool(self._geometry().legs_clear(a, ends, -lim.lateral_m).all()):
            return False
        p = vc.track.position_m
        if p is None:
            return False
        speed = max(float(np.linalg.norm(vc.track.velocity_mps)), vc.vehicle.speed_max_mps)
        ahead_m = speed * FLY_ON_HORIZON_S * self.cfg.time_scale  # (time_scale: a sped-up sim)
        reach_m = self._guard_reach_m(vc) + ahead_m
        if inside_margin(zone, np.asarray(p, dtype=float), reach_m):
            return False  # the zone is near: it holds, however close the stop comes
        log.warning(
            "vehicle %s: braking here would come close to a building; %s is more than %.0f m "
            "away, so it flies on along its checked path while its new one is planned",
            vc.vehicle.name,
            zone.name,
            reach_m,
        )
        return True

    def _guard_reach_m(self, vc: VehicleControl) -> float:
        """How near the zone a vehicle flying on (``_flies_on_instead``) may come before it is
        held after all: the margin, its hold's stopping distance at its top speed, and what it
        flies in two of the guard's looks."""
        v = vc.vehicle.speed_max_mps
        stop_m = braking_distance_m(v, self._stop_limits(vc))
        look_m = v * 2.0 * FLY_ON_GUARD_STEP_S * self.cfg.time_scale
        return self.mission.planner.no_fly_margin_m + stop_m + look_m

    async def _guard_flying_on(self, vc: VehicleControl, zone: NoFlyZone, old: Any) -> None:
        """While a vehicle flies on along ``old`` (its mission when the zone came) during a
        replan: hold it once it comes within ``_guard_reach_m`` of the zone, should the new
        mission be slow to come (a long or retried replan, a lossy upload). Ends when another
        mission is wanted on board, it holds, or it lands."""
        reach_m = self._guard_reach_m(vc)
        while not self._stop.is_set():
            if vc.mission is not old or vc.held or not vc.track.armed:
                return
            p = vc.track.position_m
            if p is not None and inside_margin(zone, np.asarray(p, dtype=float), reach_m):
                log.warning(
                    "vehicle %s: within %.0f m of %s before its new mission is on board: holds",
                    vc.vehicle.name,
                    reach_m,
                    zone.name,
                )
                with contextlib.suppress(GcsPlannerError):
                    await vc.hold(confirm=False)
                return
            await asyncio.sleep(FLY_ON_GUARD_STEP_S)

    def _leg_check(self, vc: VehicleControl, speed_mps: float) -> LegCheck:
        """A connecting leg as the planner checks a leg: clear of buildings and zones (within
        CONNECT_TOLERANCE_M, ``extra_m`` more), and ``separation_m`` (+ ``extra_m``) from the
        others. (A vehicle holds on its path, which passes buildings at the safety distance: a
        leg from there onto the next vertex may undercut it by centimetres.) A vehicle at rest
        (slower than ``stopped_mps``, no ``extra_m`` asked) closer than that to a building,
        within the tracking tolerance it flew its path by, may leave by a leg that comes no
        closer to the buildings than it is and keeps clear of the zones (``leaves_no_closer``)."""
        sep = self.mission.planner.separation_m

        def ok(a: np.ndarray, b: np.ndarray, extra_m: float) -> bool:
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            tol_m = CONNECT_TOLERANCE_M - extra_m
            geo = self._geometry()
            if not bool(geo.legs_clear(a[None], b[None], tol_m)[0]):
                speed = float(np.linalg.norm(vc.track.velocity_mps))
                at_rest = extra_m <= 0.0 and speed <= self._stop_limits(vc).stopped_mps
                if not (at_rest and leaves_no_closer(geo, a, b, tol_m)):
                    return False
            return separated(a, b, speed_mps, other_paths(self.vehicles, vc.sysid), sep + extra_m)

        return ok

    async def _plain_apply(
        self, vc: VehicleControl, fm: FlownMission
    ) -> tuple[bool, float, Outcome | None]:
        ok, t = await self._timed_apply(vc, fm)
        return ok, t, None

    async def _plain_then_takeoff(
        self, vc: VehicleControl, fm: FlownMission
    ) -> tuple[bool, float, Outcome | None]:
        """A vehicle held (BRAKE) early in its takeoff, below ``ON_GROUND_BELOW_M``: its new
        mission (a NAV_TAKEOFF from where it is first) uploaded and verified, then back to the
        mission mode, as a launch would (the team or an operator holding it keeps it held).
        Without this it stayed in BRAKE a metre up for good (a replan right after a launch)."""
        ok, t = await self._timed_apply(vc, fm)
        if ok and vc.mission is fm and self.team.may_resume(vc.sysid):
            await vc.set_mode(FlightRole.MISSION, confirm=False)
            vc.held = False
            log.info("vehicle %s: takes off again on mission revision %d", vc.vehicle.name, fm.rev)
        return ok, t, None

    async def _gated_once(
        self,
        vc: VehicleControl,
        fm: FlownMission,
        lim: StopLimits,
        speed_mps: float,
        bound: StopBound | None = None,
    ) -> Outcome:
        """One gated upload and resume; a failed upload is retried in the background (it holds
        meanwhile), a refused resume is reported (it holds for an operator)."""
        out = await gated_apply(
            vc,
            fm,
            lim,
            self._leg_check(vc, speed_mps),
            policy=UPLOADS.with_attempts(self.cfg.upload_attempts),
            may_resume=lambda: self.team.may_resume(vc.sysid),
            bound=bound,
        )
        if fm.unsafe is not None:  # never to be uploaded: planned anew from where it holds
            self._event_record(Record.UPLOAD_FAILED, affected=[vc.sysid], error=out.refused)
            self._request_rejoin(vc, out.refused)
        elif out.uploaded_at_s is None and out.refused:
            vc.state = "upload failed"
            log.error(
                "vehicle %s: mission revision %d failed: %s; it holds, retrying",
                vc.vehicle.name,
                fm.rev,
                out.refused,
            )
            self._event_record(Record.UPLOAD_FAILED, affected=[vc.sysid], error=out.refused)
            self._tasks.append(asyncio.create_task(self._retry_gated(vc, fm, lim, speed_mps)))
        elif out.deferred:
            log.info(
                "vehicle %s: mission revision %d verified; it keeps holding: %s",
                vc.vehicle.name,
                fm.rev,
                out.deferred,
            )
            self._event_record(Record.RESUME_DEFERRED, affected=[vc.sysid], reason=out.deferred)
        elif out.refused:
            log.error(
                "vehicle %s: not resumed on mission revision %d, it keeps holding: %s",
                vc.vehicle.name,
                fm.rev,
                out.refused,
            )
            self._event_record(Record.REPLAN_REFUSED, affected=[vc.sysid], reason=out.refused)
            self._request_rejoin(vc, out.refused)
        elif out.ok:
            self.team.rejoined(vc.sysid)
        return out

    def _request_rejoin(self, vc: VehicleControl, reason: str | None) -> None:
        """Its way back onto the new path was refused (no clear straight leg from where it
        holds): plan it a new path from there (a ``rejoin`` replan, journalled as an intent),
        at most REJOINS times in a row; after that it holds for an operator, loudly."""
        n = self.team.rejoins(vc.sysid)
        if n >= REJOINS or not self.team.zones:
            log.error(
                "vehicle %s: no safe way back after %d replans from where it holds; it keeps "
                "holding (POST /replan, or a zone removed)",
                vc.vehicle.name,
                n,
            )
            # stranded (the event, --exit-when-done's not_finished), and still retried: one
            # failure per vehicle, its count going on when a retry is refused again
            known = self.team.failed_replans.of_vehicle(vc.sysid)
            self._replan_failed(
                DaemonEvent(
                    EventKind.REJOIN,
                    sysid=vc.sysid,
                    source=EventSource.DAEMON,
                    id=None if known is None else known.id,
                ),
                None,
                [vc.sysid],
                f"no safe way back after {n} replans from where it holds: {reason}",
                attempts=None
                if known
                else max(self.team.failed_replans.schedule.stranded_after, n),
            )
            return
        self.team.count_rejoin(vc.sysid)
        ev = DaemonEvent(EventKind.REJOIN, sysid=vc.sysid, source=EventSource.DAEMON)
        self._intend(ev, sysid=vc.sysid, reason=reason)
        self._queue(ev)
        log.warning(
            "vehicle %s: replanning it from where it holds (attempt %d of %d)",
            vc.vehicle.name,
            n + 1,
            REJOINS,
        )

    async def _retry_gated(
        self, vc: VehicleControl, fm: FlownMission, lim: StopLimits, speed_mps: float
    ) -> None:
        while vc.wanted is fm and vc.mission is not fm and not self._stop.is_set():
            await asyncio.sleep(3.0)
            if not (vc.wanted is fm and vc.track.connected):
                continue
            out = await gated_apply(
                vc,
                fm,
                lim,
                self._leg_check(vc, speed_mps),
                policy=UPLOADS.with_attempts(self.cfg.upload_attempts),
                may_resume=lambda: self.team.may_resume(vc.sysid),
            )
            if out.ok:
                log.info("vehicle %s: resumed on mission revision %d", vc.vehicle.name, fm.rev)
            elif out.refused and out.uploaded_at_s is not None:
                log.error("vehicle %s: keeps holding: %s", vc.vehicle.name, out.refused)
                self._event_record(Record.REPLAN_REFUSED, affected=[vc.sysid], reason=out.refused)
                self._request_rejoin(vc, out.refused)
            if out.uploaded_at_s is not None:
                return

    def _apply_replanned(
        self,
        vc: VehicleControl,
        wps: np.ndarray,
        speed_mps: float,
        rev: int,
        bound: StopBound | None,
        held: bool,
        *,
        fly_on: bool = False,
    ) -> Coroutine[Any, Any, tuple[bool, float, Outcome | None]]:
        """The new path ``wps`` (planned from ``bound.point_m`` or a predicted position) onto a
        flying vehicle: held (if not yet), uploaded while it holds, and resumed only as its
        ``ResumeGate`` allows. With ``replan_hold`` off (or on the ground), or ``fly_on`` (a
        vehicle moved only to keep the paths apart, or one affected but not held), from
        where it is, uploaded while it flies on, once the leg from there onto the new path is
        checked like a way back (buildings, zones, the others' paths); else held. Builds
        ``vc.wanted`` now (the journal's intent); the coroutine does the rest: (resumed, when
        its current item was confirmed, outcome)."""
        p = vc.track.position_m
        flying = self.clock.launched and vc.track.armed and p is not None
        airborne = flying and p is not None and p[2] >= ON_GROUND_BELOW_M
        on = fly_on or not (self.cfg.replan_hold and airborne)
        here = self._from_here(vc, wps) if on else None
        if here is not None:
            fm = self._flown(vc, here, speed_mps, rev)
            vc.wanted = fm
            if flying and not airborne and (held or vc.held):
                # held in its takeoff, still on the ground: the new mission takes off from here
                return self._plain_then_takeoff(vc, fm)
            if not (fly_on and self.cfg.replan_hold and airborne):
                return self._plain_apply(vc, fm)

            async def flown_on() -> tuple[bool, float, Outcome | None]:
                # checked once every new path is wanted (the others' are what it must keep
                # clear of), from where it is by then
                now = self._from_here(vc, wps)
                if now is not None and self._leg_check(vc, speed_mps)(now[0], now[1], 0.0):
                    log.info("vehicle %s: flies on into its new path", vc.vehicle.name)
                    return await self._plain_apply(vc, self._flown(vc, now, speed_mps, rev))
                log.warning(
                    "vehicle %s: the leg from where it is onto its new path is not clear of "
                    "the others; it holds and rejoins on a checked leg",
                    vc.vehicle.name,
                )
                return await self._held_apply(vc, wps, speed_mps, rev, None, False)

            return flown_on()
        # held (replan_hold, or flying on with no clear leg from where it is): through its gate
        return self._held_apply(vc, wps, speed_mps, rev, bound, held)

    def _held_apply(
        self,
        vc: VehicleControl,
        wps: np.ndarray,
        speed_mps: float,
        rev: int,
        bound: StopBound | None,
        held: bool,
    ) -> Coroutine[Any, Any, tuple[bool, float, Outcome | None]]:
        """``_apply_replanned`` for a vehicle brought onto ``wps`` from a hold: ``vc.wanted`` now,
        the hold, upload and gated resume in the coroutine."""
        p = vc.track.position_m
        lim = self._stop_limits(vc)
        b = bound if bound is not None else bound_now(vc, lim, self.cfg.time_scale)
        from_m = p if b is None else b.from_m
        fm = self._flown(
            vc, np.vstack([np.asarray(from_m, dtype=float)[None, :], wps]), speed_mps, rev
        )
        vc.wanted = fm

        async def gated() -> tuple[bool, float, Outcome | None]:
            if not held and not vc.held:
                try:
                    await vc.hold(confirm=False)
                except GcsPlannerError as exc:
                    log.error(
                        "vehicle %s: hold before its re-upload refused: %s", vc.vehicle.name, exc
                    )
            if (
                b is not None
                and not self._geometry().legs_clear(
                    b.from_m[None], b.point_m[None], -lim.lateral_m
                )[0]
            ):
                log.warning(
                    "vehicle %s: its braking line to %s comes close to a building or zone",
                    vc.vehicle.name,
                    np.round(b.point_m, 1).tolist(),
                )
            out = await self._gated_once(vc, fm, lim, speed_mps, b)
            return out.ok, out.current_at_s or time.monotonic(), out

        return gated()
