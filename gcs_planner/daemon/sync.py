"""Getting each vehicle to hold the mission the plan wants it to fly, verified.

``_sync`` first downloads and compares when the vehicle may already hold it (a resumed daemon, a
vehicle back from a link loss), and never re-flies a finished leg: a vehicle that is flying (or
rebooted mid-mission) gets only what is left of its path from where it is. ``_apply`` uploads with
retries, makes the first new waypoint current in flight (confirmed through MISSION_CURRENT) and
repeats the speed as a command; when it keeps failing the vehicle's supervisor
(``supervisor.vehicle_mission``) has it held and retried on the retry policy's backoff. Fences go
to every vehicle after the missions.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.events import Record
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.errors import GcsPlannerError, UnsafeMissionError
from gcs_planner.mavlink.fence import fence_items
from gcs_planner.mavlink.items import (
    ON_GROUND_BELOW_M,
    first_waypoint_seq,
    mission_items_from_waypoints,
)
from gcs_planner.mavlink.protocol import Retry
from gcs_planner.mavlink.retry import UPLOADS, RetryPolicy
from gcs_planner.mavlink.verify import items_match
from gcs_planner.supervisor import vehicle_mission as vm
from gcs_planner.supervisor.rejoin import rejoin

log = logging.getLogger("gcs_planner.daemon.orchestrator")
UNSAFE_LEG_M = 1.0  # a mission leg this far inside the safety distance is never uploaded
POSITION_WAIT_S = 5.0  # how long a flying vehicle's first position is waited for (a restart)


def densify_slopes(wps: np.ndarray, max_dz_m: float | None, takeoff: bool) -> np.ndarray:
    """Split legs that climb or descend more than ``max_dz_m`` into equal pieces.

    The planner's clearances hold along straight 3D legs; an autopilot (or the simulator) that
    reaches the next waypoint's altitude early instead of along the leg can cut a roof. Pieces
    keep the altitude profile within ``max_dz_m`` of the leg. Vertical legs and the first leg of
    a mission that takes off (NAV_TAKEOFF climbs there) are left alone."""
    if not max_dz_m or len(wps) < 2:
        return wps
    out = [wps[0]]
    for i in range(1, len(wps)):
        a, b = wps[i - 1], wps[i]
        dz = abs(float(b[2] - a[2]))
        flat = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        if dz > max_dz_m and flat > 1.0 and not (takeoff and i == 1):
            n = int(np.ceil(dz / max_dz_m))
            out += [a + (b - a) * (j / n) for j in range(1, n)]
        out.append(b)
    return np.asarray(out)


class SyncMixin(DaemonState):
    async def _sync(self, vc: VehicleControl) -> bool:
        """Make sure the vehicle holds ``vc.wanted`` (download and compare first if it may)."""
        fm = vc.wanted
        if fm is None or vc.mission is fm:
            return True
        if self.resumed or vc.uploads:
            with contextlib.suppress(GcsPlannerError):
                async with vc.lock:
                    got = await vc.download()
                if not items_match(fm.items, got, autopilot=vc.autopilot.name):
                    vc.mission = fm
                    vc.mission_state.handle(vm.Wanted(time.monotonic(), fm.serial))
                    vc.mission_state.handle(vm.UploadVerified(time.monotonic(), fm.serial))
                    vc.state = "flying" if self.clock.launched and not vc.arrived else "ready"
                    log.info(
                        "vehicle %s already holds mission revision %d", vc.vehicle.name, fm.rev
                    )
                    return True
            if self.clock.launched and not vc.arrived:
                if vc.track.armed and not await self._wait_position(vc):
                    # what is left is counted from where it is: never from the path's start
                    log.error(
                        "vehicle %s: no position within %.0f s; its mission is left as it is",
                        vc.vehicle.name,
                        POSITION_WAIT_S,
                    )
                    return False
                return await self._apply_remaining(vc, fm)  # never re-fly a finished leg
        return await self._apply(vc, fm)

    async def _wait_position(self, vc: VehicleControl, timeout_s: float = POSITION_WAIT_S) -> bool:
        """Its first position (a restarted daemon may have heard only heartbeats yet)."""
        end = time.monotonic() + timeout_s
        while vc.track.position_m is None and time.monotonic() < end:
            await asyncio.sleep(0.05)
        return vc.track.position_m is not None

    async def _apply_remaining(self, vc: VehicleControl, fm: FlownMission) -> bool:
        """What is left of ``fm`` from where the vehicle is. When the leg from there to its next
        waypoint is not clear and it is airborne, it is held and brought back through its gate
        (``daemon.resume``: a checked leg from where it comes to rest, or it keeps holding and
        says so), never flown across the unchecked leg."""
        rem, clear = self._remaining(vc, fm)
        p = vc.track.position_m
        airborne = vc.track.armed and p is not None and p[2] >= ON_GROUND_BELOW_M
        if clear or not airborne or not self.cfg.replan_hold:
            return await self._apply(vc, rem)
        with contextlib.suppress(GcsPlannerError):
            await vc.hold(confirm=False)
        out = await self._gated_once(vc, rem, self._stop_limits(vc), rem.speed_mps or 0.0)
        return out.ok

    def _remaining_mission(self, vc: VehicleControl, fm: FlownMission) -> FlownMission:
        return self._remaining(vc, fm)[0]

    def _remaining(self, vc: VehicleControl, fm: FlownMission) -> tuple[FlownMission, bool]:
        """What is left of ``fm`` from the vehicle's position, and whether the leg from there to
        its next waypoint is clear of buildings and zones."""
        t = vc.track
        if vc.next_wp is not None and vc.next_wp_of is fm:
            k = vc.next_wp
        else:
            k = fm.next_waypoint_index(t.current_seq) if t.current_seq >= 0 else fm.wp_offset
        pos = t.position_m if t.position_m is not None else fm.waypoints_m[0]
        wps = np.vstack([pos[None, :], fm.waypoints_m[k:]])
        clear = True
        if len(wps) > 1 and t.position_m is not None and not self.leg_clear(wps[0], wps[1]):
            clear = False
            log.error(
                "vehicle %s: the leg from where it is to its next waypoint is not clear; it "
                "holds and rejoins on a checked leg",
                vc.vehicle.name,
            )
            self._event_record(Record.UNCLEAR_REJOIN_LEG, affected=[vc.sysid])
        assert self.team.plan is not None
        speed = fm.speed_mps or self.team.plan.vehicle(vc.sysid).cruise_speed_mps
        return self._flown(vc, wps, speed, fm.rev), clear

    def _geometry(self):  # noqa: ANN202 - planning.geometry.WorldGeometry, imported lazily
        """The world's hard constraints as the planner checks them (cached per zone set)."""
        from gcs_planner.planning.geometry import WorldGeometry

        key = tuple(sorted(z.name for z, _ in self.team.zones))
        cached = getattr(self, "_geometry_cache", None)
        if cached is None or cached[0] != key:
            s = self.mission.planner
            geom = WorldGeometry.build(
                self.world(),
                building_required_m=s.building_safety_m,
                no_fly_margin_m=s.no_fly_margin_m,
            )
            cached = self._geometry_cache = (key, geom)
        return cached[1]

    def leg_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """A connecting leg the planner did not plan: clear of buildings and zones?"""
        ok = self._geometry().legs_clear(
            np.asarray(a, float)[None], np.asarray(b, float)[None], 0.5
        )
        return bool(ok[0])

    def _from_here(self, vc: VehicleControl, wps: np.ndarray) -> np.ndarray | None:
        """``wps`` (a plan path for a flying vehicle) from where the vehicle is now: never a
        start behind it. None when the leg from here to the rest of the path is not clear: the
        caller must hold the vehicle and bring it back on a checked leg, never send it across
        an unchecked one to the plan's own start."""
        p = vc.track.position_m
        if p is None or len(wps) < 2 or not vc.track.armed or p[2] < ON_GROUND_BELOW_M:
            return wps
        out, _ = rejoin(wps, p)
        if not self.leg_clear(out[0], out[1]):
            log.warning(
                "vehicle %s: the leg from where it is to its new path is not clear; it holds "
                "and rejoins on a checked leg",
                vc.vehicle.name,
            )
            return None
        return out

    def _flown(self, vc: VehicleControl, wps: np.ndarray, speed: float, rev: int) -> FlownMission:
        airborne = vc.track.position_m is not None and vc.track.position_m[2] >= ON_GROUND_BELOW_M
        in_flight = self.clock.launched and vc.track.armed and airborne
        return self._build(vc, wps, speed, rev, takeoff=not airborne, in_flight=in_flight)

    def _build(
        self,
        vc: VehicleControl,
        wps: np.ndarray,
        speed: float,
        rev: int,
        *,
        takeoff: bool,
        in_flight: bool,
        start_hold_s: float = 0.0,
    ) -> FlownMission:
        """The mission to fly ``wps`` at ``speed``; ``start_hold_s`` (the plan's start delay, flown
        at the takeoff column's top) only for the launch upload: the planned arrival counts it."""
        dense = densify_slopes(np.asarray(wps, dtype=float), self.cfg.max_leg_climb_m, takeoff)
        items = mission_items_from_waypoints(
            dense,
            speed,
            vc.vehicle,
            self.mission.origin,
            takeoff=takeoff,
            home_placeholder=vc.autopilot.home_placeholder,
            start_hold_s=start_hold_s,
        )
        return FlownMission(
            rev,
            items,
            dense,
            1,
            in_flight=in_flight,
            speed_mps=speed,
            unsafe=self._unsafe_leg(vc, np.asarray(wps, dtype=float)),
        )

    def _unsafe_leg(self, vc: VehicleControl, wps: np.ndarray) -> str | None:
        """Why the path ``wps`` must not be uploaded, or None: a leg after the first (the first
        is the way from where the vehicle is, which its resume gate or ``_from_here`` checks)
        more than the tracking tolerance inside the safety distance of a building or a zone in
        force. The planner's legs pass by construction; this is the daemon's own last check,
        so that no path the planner did not check (a bug, a stale path) is ever flown."""
        if len(wps) < 3:
            return None
        a, b = wps[1:-1], wps[2:]
        m = self._geometry().leg_margins(a, b)
        bad = np.flatnonzero(m < -UNSAFE_LEG_M)
        if not bad.size:
            return None
        k = int(bad[np.argmin(m[bad])])
        return (
            f"leg {k + 1} from {np.round(a[k], 1).tolist()} to {np.round(b[k], 1).tolist()} comes "
            f"{-float(m[k]):.1f} m inside the safety distance of a building or zone"
        )

    async def _apply(self, vc: VehicleControl, fm: FlownMission, save: bool = True) -> bool:
        """Upload ``fm`` (verified) and, in flight, make its first waypoint current; what a
        failure leads to (hold, a later retry) is the vehicle supervisor's decision."""
        vc.wanted = fm
        vc.mission_state.handle(vm.Wanted(time.monotonic(), fm.serial))
        async with vc.lock:
            if vc.wanted is not fm:
                return False  # superseded while waiting for the lock
            vc.mission_state.handle(vm.UploadStarted(time.monotonic(), fm.serial))
            vc.state = "uploading"
            vc.mission = None

            def retrying(_r: Retry) -> None:
                # ArduPilot dropped the old mission at MISSION_COUNT: holding now, not after
                # the retries are spent, keeps it from flying AUTO on a partial mission
                self._feed(
                    vc,
                    vm.UploadRetrying(
                        time.monotonic(),
                        fm.serial,
                        airborne=self.clock.launched and vc.track.armed,
                        held=vc.held,
                        truncated=not vc.autopilot.atomic_upload,
                    ),
                )

            try:
                if fm.unsafe is not None:
                    raise UnsafeMissionError(f"not uploaded: its {fm.unsafe}")
                await vc.upload_verified(fm.items, policy=self._upload_policy(), on_retry=retrying)
                if fm.in_flight:
                    if vc.hold_task is not None:  # a hold ordered meanwhile: done before resuming
                        await asyncio.wait([vc.hold_task])
                    await vc.set_current(first_waypoint_seq(fm.items))
                    if vc.held and self.team.may_resume(vc.sysid):
                        await vc.set_mode(FlightRole.MISSION, confirm=False)
                        vc.held = False
                    # the current item is past the DO_CHANGE_SPEED item, and entering AUTO may
                    # reset the speed: say it as a command
                    await vc.set_speed(fm.speed_mps)
                vc.track.reached.clear()
                vc.track.last_reached = -1
                vc.mission = fm
                vc.mission_state.handle(vm.UploadVerified(time.monotonic(), fm.serial))
                vc.uploads += 1
                vc.state = "flying" if self.clock.launched else "ready"
                log.info(
                    "vehicle %s: mission revision %d verified (%d items)",
                    vc.vehicle.name,
                    fm.rev,
                    len(fm.items),
                )
                ok = True
            except GcsPlannerError as exc:
                vc.state = "upload failed"
                log.error(
                    "vehicle %s: mission revision %d failed: %s", vc.vehicle.name, fm.rev, exc
                )
                self._event_record(Record.UPLOAD_FAILED, affected=[vc.sysid], error=str(exc))
                failed = vm.UploadFailed(
                    time.monotonic(),
                    fm.serial,
                    airborne=self.clock.launched and vc.track.armed,
                    held=vc.held,
                )
                # it must not fly on with what it holds: the supervisor orders a hold (carried
                # out, confirmed or reported failed, by Orchestrator._execute); retried on the
                # policy's backoff by the supervisor's timer (Orchestrator._supervise)
                self._feed(vc, failed)
                if isinstance(exc, UnsafeMissionError) and failed.airborne:
                    self._request_rejoin(vc, str(exc))  # a checked path from where it holds
                ok = False
        if save:
            self.save()
        return ok

    async def _timed_apply(self, vc: VehicleControl, fm: FlownMission) -> tuple[bool, float]:
        ok = await self._apply(vc, fm, save=False)
        return ok, time.monotonic()

    def _upload_policy(self) -> RetryPolicy:
        return UPLOADS.with_attempts(self.cfg.upload_attempts)

    async def _upload_fences(self, new_revision: bool = True) -> None:
        items = fence_items(self.team.zones_in_force(), self.mission.origin)
        rev = self.team.new_fence_revision() if new_revision else self.team.fence_rev

        async def one(vc: VehicleControl) -> None:
            if vc.fence_rev == rev or not vc.track.connected:
                return
            async with vc.lock:
                try:
                    await vc.upload_verified(items, mission_type=1, policy=self._upload_policy())
                    vc.fence_items, vc.fence_rev = items, rev
                    vc.fence_uploads += 1
                    if items and not vc.fence_enabled:
                        await vc.enable_fence()
                except GcsPlannerError as exc:
                    log.error("vehicle %s: fence upload failed: %s", vc.vehicle.name, exc)
                    self._event_record(
                        Record.FENCE_UPLOAD_FAILED, affected=[vc.sysid], error=str(exc)
                    )

        await asyncio.gather(*(one(vc) for vc in self.vehicles.values()))
