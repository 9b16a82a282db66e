"""The asyncio edge of a replanned vehicle's resume (``supervisor.hold.ResumeGate``).

``gated_apply`` uploads a new mission to a vehicle that holds (verified on board, as every
upload), feeds the gate its telemetry (GLOBAL_POSITION_INT with the vehicle's boot time, the
HEARTBEAT's mode), and does what the gate answers: make its chosen waypoint current (confirmed
through MISSION_CURRENT), then, only on a RESUME for that same waypoint, switch back to the
mission mode. A hold that never shows in telemetry is asked for again; a vehicle whose
connecting leg cannot be made safe, or whose hold is never confirmed, keeps holding and the
caller is told why (a REFUSE). ``leg_check`` is the daemon's check of a connecting leg against
buildings, zones (as the planner checks them) and the other vehicles (3-D and 4-D, as the
planner's separation does).
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.errors import GcsPlannerError
from gcs_planner.mavlink.items import waypoint_seqs
from gcs_planner.mavlink.retry import RetryPolicy
from gcs_planner.planning.separation import closest_approach, path_distance
from gcs_planner.supervisor import vehicle_mission as vm
from gcs_planner.supervisor.hold import (
    ResumeGate,
    Sample,
    Step,
    StopBound,
    StopLimits,
    hold_confirmed,
    stop_bound,
    stop_error,
)

log = logging.getLogger("gcs_planner.daemon.orchestrator")

HOLD_RESEND_S = 1.0  # ask for the hold again when telemetry has not shown it for this long
GIVE_UP_S = 20.0  # wall seconds without a safe way back: refused (it keeps holding)
# the new plan starts this much of a vehicle's speed (vehicle seconds) past its expected stop:
# its first sample seen braking may come that late after the hold took effect, and it still
# resumes straight on (supervisor.hold's lead_s)
HOLD_LEAD_S = 0.5


def sample_now(vc: VehicleControl) -> Sample | None:
    """The vehicle's last position and velocity, and whether its mode is the hold."""
    t = vc.track
    if t.position_m is None:
        return None
    return Sample(
        t.time_boot_ms / 1000.0,
        np.asarray(t.position_m, dtype=float).copy(),
        np.asarray(t.velocity_mps, dtype=float).copy(),
        t.custom_mode == vc.mode_for(FlightRole.HOLD).custom_mode,
    )


def bound_now(vc: VehicleControl, lim: StopLimits, time_scale: float = 1.0) -> StopBound | None:
    """Where it comes to rest once the hold, sent now, takes effect: the lag is the link's
    retransmission timeout (the command's way there and its ACK) plus the sample's age, in the
    vehicle's seconds (``time_scale`` of them per wall second: a SITL sped up)."""
    s = sample_now(vc)
    if s is None:
        return None
    age_s = max(0.0, vc.registry.clock() - vc.track.position_time_s)
    lag_s = (vc.hub.quality(vc.sysid).rtt.rto_s() + age_s) * time_scale
    b = stop_bound(s, lim, lag_s=lag_s, lead_s=HOLD_LEAD_S)
    log.debug(
        "vehicle %s: stopping point bounded at %.1f m/s (%s, lag %.2f s): %.1f m ahead, "
        "radius %.1f m",
        vc.vehicle.name,
        float(np.linalg.norm(s.velocity_mps)),
        "holding" if s.holding else "not holding yet",
        lag_s,
        float(np.linalg.norm(b.point_m - b.from_m)),
        b.radius_m,
    )
    return b


@dataclass
class Outcome:
    ok: bool  # resumed on the new mission
    refused: str | None = None  # why it keeps holding (an unsafe way back, a failed upload)
    deferred: str | None = None  # verified and safe, but the team or an operator holds it
    current_at_s: float | None = None  # monotonic: its new current item confirmed
    resumed_at_s: float | None = None  # monotonic: the mission mode acknowledged
    uploaded_at_s: float | None = None
    confirmed: bool = False  # resumed from a confirmed hold (else from the bounded stop)
    waits: int = 0
    # where its hold was first confirmed, against the bound the plan started from: metres past
    # the new plan's start along its braking line (negative: short of it)
    stop_past_m: float | None = None


class _Feed:
    """Raw telemetry of one vehicle into its gate: a position sample counts as holding only if
    it is newer (vehicle time) than every sample heard before the hold showed in a heartbeat."""

    def __init__(self, vc: VehicleControl, gate: ResumeGate) -> None:
        self.vc, self.gate = vc, gate
        self.hold_mode = vc.mode_for(FlightRole.HOLD).custom_mode
        self.newest_s = -1.0
        self.hold_after_s: float | None = None
        self.changed = asyncio.Event()
        if vc.track.custom_mode == self.hold_mode:
            self.hold_after_s = vc.track.time_boot_ms / 1000.0
        self.unsubscribe = vc.registry.subscribe(vc.sysid, self.on_message)

    def on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        t = self.vc.track
        if kind == "HEARTBEAT" and msg.get_srcComponent() == t.compid:
            if msg.custom_mode == self.hold_mode:
                if self.hold_after_s is None:
                    self.hold_after_s = self.newest_s
            else:
                self.hold_after_s = None
        elif kind == "GLOBAL_POSITION_INT" and t.position_m is not None:
            ts = msg.time_boot_ms / 1000.0
            holding = self.hold_after_s is not None and ts > self.hold_after_s
            self.newest_s = max(self.newest_s, ts)
            self.gate.observe(
                Sample(
                    ts,
                    np.asarray(t.position_m, dtype=float).copy(),
                    np.asarray(t.velocity_mps, dtype=float).copy(),
                    holding,
                )
            )
            self.changed.set()

    async def wait(self, timeout_s: float) -> None:
        self.changed.clear()
        try:
            await asyncio.wait_for(self.changed.wait(), timeout_s)
        except asyncio.TimeoutError:
            pass


async def gated_apply(
    vc: VehicleControl,
    fm: FlownMission,
    lim: StopLimits,
    leg_ok: Any,
    *,
    policy: RetryPolicy,
    may_resume: Any = lambda: True,
    upload: bool = True,
    bound: StopBound | None = None,
) -> Outcome:
    """Upload ``fm`` to the holding ``vc``, then resume it as its gate allows (module docstring).
    ``may_resume()`` False (the team or an operator holds it) leaves it holding, mission on board.
    ``upload=False``: ``fm`` is already verified on board (a restarted daemon completing a
    replan): only the gate's part."""
    gate = ResumeGate(lim, leg_ok)
    feed = _Feed(vc, gate)
    out = Outcome(ok=False)
    try:
        vc.wanted = fm
        # the vehicle's supervisor knows what it wants and holds; its own retries of a failed
        # upload are not asked for (they resume without a gate): the caller retries through one
        vc.mission_state.handle(vm.Wanted(time.monotonic(), fm.serial))
        if fm.unsafe is not None:  # never uploaded: it keeps holding
            out.refused = f"mission revision {fm.rev} not uploaded: its {fm.unsafe}"
            log.error("vehicle %s: %s", vc.vehicle.name, out.refused)
            vc.state = "holding: " + out.refused
            return out
        async with vc.lock:
            if upload or vc.mission is not fm:
                vc.mission_state.handle(vm.UploadStarted(time.monotonic(), fm.serial))
                vc.state = "uploading"
                vc.mission = None
                await vc.upload_verified(fm.items, policy=policy)
                vc.track.reached.clear()
                vc.track.last_reached = -1
                vc.mission = fm
                vc.mission_state.handle(vm.UploadVerified(time.monotonic(), fm.serial))
                vc.uploads += 1
            out.uploaded_at_s = time.monotonic()
            log.info(
                "vehicle %s: mission revision %d verified (%d items); holding until its way "
                "back is checked",
                vc.vehicle.name,
                fm.rev,
                len(fm.items),
            )
            gate.verified(fm.waypoints_m, fm.wp_offset)
            seqs = waypoint_seqs(fm.items)
            end = time.monotonic() + GIVE_UP_S
            last_hold_s = time.monotonic()
            last_reason = ""
            while True:
                if bound is not None and out.stop_past_m is None:
                    _measure_stop(vc, gate, bound, out)
                d = gate.step()
                if d.step is Step.REFUSE:
                    out.refused = d.reason
                    break
                if d.step is Step.SET_CURRENT:
                    await vc.set_current(seqs[d.first_index - fm.wp_offset])
                    gate.current_confirmed(d.first_index)
                    out.current_at_s = time.monotonic()
                    continue
                if d.step is Step.RESUME:
                    if not may_resume():
                        out.deferred = "held by the team or an operator: resumes with them"
                        break
                    await vc.set_mode(FlightRole.MISSION, confirm=False)
                    gate.mark_resumed()
                    vc.held = False
                    out.resumed_at_s = time.monotonic()
                    out.confirmed = d.confirmed
                    out.ok = True
                    await vc.set_speed(fm.speed_mps)  # entering AUTO may reset the speed
                    break
                out.waits += 1
                if d.reason != last_reason:  # what it waits for, once per change
                    last_reason = d.reason
                    log.debug("vehicle %s: the resume waits: %s", vc.vehicle.name, d.reason)
                now = time.monotonic()
                if now >= end:
                    out.refused = f"no safe way back within {GIVE_UP_S:g} s ({d.reason})"
                    break
                if vc.track.custom_mode != feed.hold_mode and now - last_hold_s > HOLD_RESEND_S:
                    last_hold_s = now
                    await vc.hold(confirm=False)
                await feed.wait(0.5)
            vc.state = "flying" if out.ok else "holding: " + (out.refused or "")
    except GcsPlannerError as exc:
        out.refused = f"{type(exc).__name__}: {exc}"
        vc.state = "upload failed" if vc.mission is not fm else "holding: " + out.refused
    finally:
        feed.unsubscribe()
    return out


def _measure_stop(vc: VehicleControl, gate: ResumeGate, b: StopBound, out: Outcome) -> None:
    """Its rest point against ``b``, once telemetry confirms the hold: logged, and a warning
    where it came to rest outside the bound."""
    s = gate.latest
    if s is None or not hold_confirmed(s, gate.limits):
        return
    past, off = stop_error(b, s.position_m)
    out.stop_past_m = past
    level = logging.INFO if past <= b.radius_m and off <= b.radius_m else logging.WARNING
    log.log(
        level,
        "vehicle %s: at rest %.1f m %s its new plan's start, %.1f m off its braking line "
        "(bound radius %.1f m)",
        vc.vehicle.name,
        abs(past),
        "past" if past > 0 else "short of",
        off,
        b.radius_m,
    )


def other_paths(vehicles: dict[int, VehicleControl], sysid: int) -> list[tuple[np.ndarray, float]]:
    """Every other airborne vehicle's remaining path from where it is (and its speed). One that
    is not flying its mission (it holds) is there twice: where it is, for as long as it holds
    (a point: it may hold on someone's path for minutes, whatever the plan's timing said), and
    its remaining path from there (it may be resumed at any moment)."""
    out = []
    for s, o in vehicles.items():
        fm, p = o.wanted or o.mission, o.track.position_m
        if s == sysid or o.arrived or p is None:
            continue
        here = np.asarray(p, dtype=float)[None, :]
        if not o.flying_mission and o.track.armed:
            out.append((np.vstack([here, here]), 0.1))
        if fm is None or not len(fm.waypoints_m):
            continue
        k = fm.next_waypoint_index(o.track.current_seq)
        path = np.vstack([here, fm.waypoints_m[k:]])
        out.append((path, max(fm.speed_mps or o.vehicle.speed_min_mps, 0.1)))
    return out


def separated(
    a: np.ndarray,
    b: np.ndarray,
    speed_mps: float,
    others: list[tuple[np.ndarray, float]],
    separation_m: float,
) -> bool:
    """The leg a -> b keeps ``separation_m`` from every other path: in 3-D, or else in 4-D at
    the speeds (flying it from now), as the planner's separation counts a conflict."""
    leg = np.vstack([a, b])
    for path, speed in others:
        if path_distance(leg, path) >= separation_m:
            continue
        if closest_approach(leg, speed_mps, path, speed)[0] < separation_m:
            return False
    return True
