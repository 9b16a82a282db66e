"""Per-vehicle control: verified uploads, current-item changes, mode changes, launch and hold.

A :class:`VehicleControl` serialises everything sent to one vehicle behind a lock (ArduPilot takes
one transfer at a time and DENIES the rest), runs the sans-IO machines through ``machines.py``,
and keeps the bookkeeping the report needs (uploads, failures, what the vehicle is flying).

Every upload is the one sans-IO upload-and-verify machine (``mavlink.verified_upload``), timed by
the vehicle's link round trip: verified by the vehicle's opaque mission id where it streams one
(PX4, the simulator), otherwise by downloading the mission back and comparing it with a tolerance
(ArduPilot); a transfer that failed after every item went out (a lost final ACK) is checked by
download before anything is sent again. Uploads, parameter sets and commands are tried again
under the one retry policy (``mavlink.retry``); arming is the same policy with a time budget.

What differs between firmwares (mode numbers, the launch sequence, the hold mode, fence
parameters, the home placeholder) comes from the vehicle's autopilot personality
(``gcs_planner.autopilots``); whether it may be launched at all from its lifecycle, which its pure
supervisor (``mission_state``, ``supervisor.vehicle_mission``) owns with what it should hold: a
vehicle that came down away from its goal is launched again only after an operator confirmed it,
and one that arrived never.
"""

from __future__ import annotations

import asyncio
import functools
import itertools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.autopilots import Autopilot, FlightRole, LaunchStep, ModeRequest
from gcs_planner.daemon.link import LinkHub, mavlink2
from gcs_planner.daemon.machines import run_machine
from gcs_planner.daemon.registry import Registry, VehicleTrack
from gcs_planner.errors import (
    CommandError,
    GcsPlannerError,
    MissionTransferError,
    ParameterError,
)
from gcs_planner.mavlink import command as cmd
from gcs_planner.mavlink.items import MissionItem, waypoint_seqs
from gcs_planner.mavlink.param import ParamRead, ParamSet
from gcs_planner.mavlink.protocol import Retry
from gcs_planner.mavlink.retry import (
    COMMANDS,
    PARAMS,
    UPLOADS,
    Retryable,
    Retrying,
    RetryPolicy,
    not_ready,
    transient,
)
from gcs_planner.mavlink.transfer import MissionDownload, SetCurrent
from gcs_planner.mavlink.verified_upload import (
    IdProof,
    VerifiedBy,
    VerifiedUpload,
    VerifiedUploadResult,
)
from gcs_planner.mission.model import Vehicle
from gcs_planner.supervisor.lifecycle import LaunchRefused, Lifecycle, Phase
from gcs_planner.supervisor.vehicle_mission import VehicleMission

log = logging.getLogger(__name__)

# Every machine runs on the link's retransmission timeout (``hub.quality(sysid).rtt``, fed by the
# machines' own exchanges and the hub's pings): a lost item, request or answer costs about one
# round trip, not the vehicle's 0.25-1 s re-request. Quick retries backing off to 1 s: an upload
# gives up after ~5 s without a word from the vehicle (PX4's abort time), a download after ~15 s.
DOWNLOAD_ITEM_TIMEOUT_S, DOWNLOAD_RETRIES = 0.25, 20
UPLOAD_ITEM_TIMEOUT_S, UPLOAD_RETRIES = 0.5, 10
MODE_CONFIRM_S = 3.0  # a mode change is done when the heartbeat shows it within this
WAIT_LINK_S = 15.0  # an upload waits this long for a lost link to come back before it starts


_serials = itertools.count(1)


@dataclass
class FlownMission:
    """What a vehicle flies (or should): items plus how they map onto the plan's waypoints."""

    rev: int
    items: list[MissionItem]
    waypoints_m: np.ndarray  # (K, 3) the plan's waypoints these items were built from
    wp_offset: int  # NAV_WAYPOINT k flies to waypoints_m[k + wp_offset]
    in_flight: bool = False  # uploaded while flying: make the first waypoint current after upload
    speed_mps: float = 0.0  # the cruise speed its DO_CHANGE_SPEED carries
    serial: int = field(default_factory=_serials.__next__)  # this mission, for the supervisor
    # why it must never be uploaded (a leg through a building or zone), None: it may
    unsafe: str | None = None

    def next_waypoint_index(self, current_seq: int) -> int:
        seqs = waypoint_seqs(self.items)
        if not seqs:
            return len(self.waypoints_m) - 1
        if current_seq in seqs:
            k = seqs.index(current_seq)
        elif current_seq < seqs[0]:
            k = 0
        else:
            k = len(seqs) - 1
        return min(k + self.wp_offset, len(self.waypoints_m) - 1)

    @property
    def goal_seq(self) -> int:
        seqs = waypoint_seqs(self.items)
        return seqs[-1] if seqs else len(self.items) - 1


@dataclass
class VehicleControl:
    vehicle: Vehicle
    track: VehicleTrack
    hub: LinkHub
    registry: Registry
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    mission: FlownMission | None = None  # verified on the vehicle
    wanted: FlownMission | None = None  # latest the planner asked for
    fence_items: list[MissionItem] | None = None
    fence_rev: int = -1
    uploads: int = 0  # verified mission uploads
    fence_uploads: int = 0
    upload_failures: int = 0
    replans: int = 0
    commanded_mode: int | None = None
    held: bool = False
    state: str = "waiting"
    # its mission state and lifecycle decisions, pure (supervisor.vehicle_mission)
    mission_state: VehicleMission = field(default_factory=VehicleMission)
    hold_mode_name: str | None = None  # None: the autopilot's own hold mode
    arrival_time_s: float | None = None
    arm_attempts: int = 0
    vertical_limits_mps: tuple[float, float] | None = None  # climb, descent (its parameters)
    entered_no_fly_zone: bool = False
    zones_entered: set[str] = field(default_factory=set)
    upload_times_s: list[float] = field(default_factory=list)
    fence_enabled: bool = False
    verified_by_id: int = 0
    verified_by_download: int = 0
    next_wp: int | None = None  # index into next_wp_of.waypoints_m it was last flying to
    next_wp_of: FlownMission | None = None  # (the very mission object: revisions are shared)
    hold_task: asyncio.Task[None] | None = None  # the supervisor's last Hold order, carried out

    @property
    def sysid(self) -> int:
        return self.vehicle.sysid

    @property
    def autopilot(self) -> Autopilot:
        return self.track.personality

    @property
    def lifecycle(self) -> Lifecycle:
        return self.mission_state.lifecycle

    @property
    def arrived(self) -> bool:
        return self.lifecycle.arrived

    @arrived.setter
    def arrived(self, value: bool) -> None:
        if value:
            self.lifecycle.phase = Phase.ARRIVED

    @property
    def flying_mission(self) -> bool:
        """Its heartbeat shows the autopilot's mission mode."""
        return self.autopilot.is_role(self.track.custom_mode, FlightRole.MISSION)

    def timed(self, machine: Any) -> Any:
        """``machine`` timed by this vehicle's link (its retransmission timeout) if it can be."""
        if getattr(machine, "rtt", False) is None:
            machine.rtt = self.hub.quality(self.sysid).rtt
        return machine

    async def run(self, machine: Any, *, command: bool | None = None, on_retry: Any = None) -> Any:
        return await run_machine(
            self.timed(machine),
            self.hub,
            self.registry,
            self.sysid,
            command=command,
            on_retry=on_retry,
        )

    async def retrying(
        self,
        make: Callable[[], Any],
        policy: RetryPolicy,
        what: str,
        *,
        retryable: Retryable = transient,
        command: bool = False,
        on_retry: Callable[[Retry], None] | None = None,
    ) -> Any:
        """``make()`` (a fresh machine per attempt, timed by the link) under ``policy``; every
        failed attempt that is tried again is logged at warning level, saying why."""

        def said(r: Retry) -> None:
            log.warning(
                "vehicle %s: %s failed (%s); attempt %d in %.1f s",
                self.vehicle.name,
                what,
                r.failed.reason,
                r.attempt + 1,
                r.delay_s,
            )
            if on_retry is not None:
                on_retry(r)

        machine = Retrying(lambda _n: self.timed(make()), policy, retryable=retryable)
        return await self.run(machine, command=command, on_retry=said)

    # -- transfers ----------------------------------------------------------------------------
    async def download(self, mission_type: int = 0) -> list[MissionItem]:
        res = await self.run(
            MissionDownload(
                item_timeout_s=DOWNLOAD_ITEM_TIMEOUT_S,
                max_retries=DOWNLOAD_RETRIES,
                target_system=self.sysid,
                target_component=self.track.compid,
                mission_type=mission_type,
            )
        )
        return list(res.items)

    async def upload_verified(
        self,
        items: list[MissionItem],
        mission_type: int = 0,
        *,
        policy: RetryPolicy = UPLOADS,
        on_retry: Callable[[Retry], None] | None = None,
    ) -> None:
        """The one sans-IO upload-and-verify machine (``mavlink.verified_upload``) on this
        vehicle's link, under ``policy``; waits (bounded) for a lost link to come back first. Raises
        MissionTransferError with the vehicle's reason when the policy's attempts are spent."""
        if self.track.ever_seen and not await self.wait_connected(WAIT_LINK_S):
            self.upload_failures += 1
            raise MissionTransferError("vehicle not connected", sysid=self.sysid)
        t0 = time.monotonic()
        what = {0: "mission", 1: "fence", 2: "rally"}.get(mission_type, "transfer")
        up = VerifiedUpload(
            items,
            target_system=self.sysid,
            target_component=self.track.compid,
            autopilot=self.autopilot.name,
            mission_type=mission_type,
            policy=policy,
            # PX4 and the simulator stream the opaque id they ACK: that is their proof; others
            # (ArduPilot: 0) are downloaded and compared
            id_proof=IdProof.STREAM if self.track.streams_opaque_ids else IdProof.DOWNLOAD,
            item_timeout_s=UPLOAD_ITEM_TIMEOUT_S,
            max_retries=UPLOAD_RETRIES,
            download_item_timeout_s=DOWNLOAD_ITEM_TIMEOUT_S,
            download_max_retries=DOWNLOAD_RETRIES,
            rtt=self.hub.quality(self.sysid).rtt,
        )

        def said(r: Retry) -> None:
            self.upload_failures += 1
            log.warning(
                "vehicle %s: %s upload attempt %d failed: %s; again in %.1f s",
                self.vehicle.name,
                what,
                r.attempt,
                r.failed.reason,
                r.delay_s,
            )
            if on_retry is not None:
                on_retry(r)

        try:
            res: VerifiedUploadResult = await self.run(up, on_retry=said)
        except MissionTransferError:
            self.upload_failures += 1
            raise
        if res.verified_by is VerifiedBy.OPAQUE_ID:
            self.verified_by_id += 1
        else:
            self.verified_by_download += 1
        self.upload_times_s.append(time.monotonic() - t0)

    async def wait_connected(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not self.track.connected:
            if time.monotonic() >= end:
                return False
            await asyncio.sleep(0.1)
        return True

    async def set_current(self, seq: int) -> None:
        await self.retrying(
            lambda: SetCurrent(
                seq,
                target_system=self.sysid,
                target_component=self.track.compid,
                rtt=self.hub.quality(self.sysid).rtt,
            ),
            COMMANDS,
            f"setting current item {seq}",
        )

    # -- commands -----------------------------------------------------------------------------
    async def command(
        self, make: Callable[[], cmd.CommandLong], policy: RetryPolicy = COMMANDS
    ) -> None:
        """A COMMAND_LONG (a fresh one per attempt) under the one retry policy."""
        await self.retrying(make, policy, make().name, command=True)

    def mode_for(self, role: FlightRole) -> ModeRequest:
        if role is FlightRole.HOLD and self.hold_mode_name:
            return self.autopilot.mode(self.hold_mode_name)
        return self.autopilot.role_mode(role)

    def mode_confirm_s(self) -> float:
        """How long a mode change may take to show in the heartbeat: MODE_CONFIRM_S, or three of
        this link's typical (95th percentile) heartbeat gaps when they are longer (a lossy or
        loaded link delays the one heartbeat a second that confirms it)."""
        return max(MODE_CONFIRM_S, 3.0 * self.track.link.typical_gap_s())

    async def set_mode(self, role: FlightRole, confirm: bool = True) -> None:
        req = self.mode_for(role)
        self.commanded_mode = req.custom_mode

        async def send() -> None:
            await self.command(
                lambda: cmd.set_mode(
                    req.params, target_system=self.sysid, target_component=self.track.compid
                )
            )

        await send()
        if not confirm:
            return
        # the heartbeat is the confirmation; fence logic must not mistake our own change for a
        # breach. Not seen in time: asked once more (an ACK can come while the change is lost
        # to a reboot of its mode logic, or the heartbeats that show it were lost), then refused.
        window_s = self.mode_confirm_s()
        for attempt in range(2):
            end = time.monotonic() + window_s
            while self.track.custom_mode != req.custom_mode and time.monotonic() < end:
                await asyncio.sleep(0.05)
            if self.track.custom_mode == req.custom_mode:
                return
            if attempt == 0:
                log.info(
                    "vehicle %s: mode %s not shown by its heartbeat within %.1f s; asking again",
                    self.vehicle.name,
                    req.name,
                    window_s,
                )
                await send()
        raise CommandError(  # ACKed (or not) but never flown
            f"vehicle {self.vehicle.name}: mode {req.name} not confirmed by its heartbeat "
            f"within 2 x {window_s:.1f} s (it shows "
            f"{self.autopilot.mode_name(self.track.custom_mode)})"
        )

    async def arm(self, deadline_s: float) -> None:
        """Arm under the one retry policy with a time budget (``deadline_s``, monotonic):
        ArduCopter refuses (FAILED) until its pre-arm checks pass. Each refusal is logged with
        the autopilot's own STATUSTEXT reasons (they follow the refusal by a moment); the last
        refusal is raised with them."""
        loop = asyncio.get_running_loop()
        t0 = [time.monotonic()]  # when the attempt being judged started

        def reasons(since_s: float) -> str:
            texts = self.track.readiness.last_refusals(since_s)
            return "; ".join(dict.fromkeys(texts)) or "no reason"

        def refused(r: Retry) -> None:
            since, t0[0] = t0[0], time.monotonic() + r.delay_s
            loop.call_later(
                0.2,
                lambda: log.warning(
                    "vehicle %s: arming refused (%s): %s",
                    self.vehicle.name,
                    r.failed.reason,
                    reasons(since),
                ),
            )

        machine = Retrying(
            lambda _n: self.timed(
                cmd.arm(target_system=self.sysid, target_component=self.track.compid)
            ),
            COMMANDS.until(deadline_s),
            retryable=not_ready,
        )
        try:
            await self.run(machine, command=True, on_retry=refused)
        except CommandError as exc:
            await asyncio.sleep(0.2)  # the reasons follow the refusal
            raise CommandError(
                f"vehicle {self.vehicle.name}: arming refused {machine.attempts} times ({exc}); "
                f"the autopilot says: {reasons(t0[0])}"
            ) from exc
        finally:
            self.arm_attempts += machine.attempts

    async def launch(self, deadline_s: float) -> None:
        """The autopilot's launch sequence (ArduCopter: GUIDED, arm, AUTO, MISSION_START; PX4:
        LOITER, arm, MISSION). Refused (LaunchRefused) unless the lifecycle allows it and a
        verified mission is on board right before it arms and again before the mission mode: a
        resync or a retry that failed while we waited for readiness (or for the lock) leaves an
        empty, truncated or unverified mission, which must never be flown."""
        confirmed = self.lifecycle.phase is Phase.CONFIRMED
        self.lifecycle.launching()
        try:
            async with self.lock:
                self.state = "launching"
                for step in self.autopilot.launch_steps:
                    self._require_verified_mission(step)
                    if step is LaunchStep.MODE_ARM:
                        await self.set_mode(FlightRole.ARM)
                    elif step is LaunchStep.ARM:
                        await self.arm(deadline_s)
                    elif step is LaunchStep.MODE_MISSION:
                        await self.set_mode(FlightRole.MISSION)
                    elif step is LaunchStep.MISSION_START:
                        await self.command(
                            lambda: cmd.mission_start(
                                target_system=self.sysid, target_component=self.track.compid
                            )
                        )
                self.lifecycle.ever_armed_in_launch = True
                self.state = "flying"
        except BaseException:
            self.lifecycle.launch_failed(confirmed)
            self.state = "launch failed"
            raise

    def _require_verified_mission(self, step: LaunchStep) -> None:
        if self.mission is None or not self.mission_state.verified:
            raise LaunchRefused(
                f"vehicle {self.vehicle.name}: no verified mission on board "
                f"(mission sync {self.mission_state.sync.value}), not going on to {step.name}"
            )

    async def set_speed(self, speed_mps: float) -> bool:
        """DO_CHANGE_SPEED as a command: a current item set past the mission's DO_CHANGE_SPEED
        item (or a mode change back to AUTO) would otherwise leave the vehicle at another speed."""
        try:
            await self.command(
                lambda: cmd.CommandLong(
                    mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                    [1, float(speed_mps), -1, 0],
                    target_system=self.sysid,
                    target_component=self.track.compid,
                )
            )
            return True
        except CommandError as exc:
            log.warning("vehicle %s: speed command refused (%s)", self.vehicle.name, exc)
            return False

    async def enable_fence(self, alt_max_m: float | None = None) -> None:
        """The autopilot's fence parameters (ArduPilot: FENCE_TYPE polygons and circles only, so
        no home circle, then FENCE_ENABLE=1), each confirmed by its echo and then read back."""
        wanted = self.autopilot.fence_params(altitude_max_m=alt_max_m)
        compid = self.track.compid
        for p in wanted:
            await self.retrying(
                functools.partial(
                    ParamSet, p.name, p.value, target_system=self.sysid, target_component=compid
                ),
                PARAMS,
                f"setting {p.name}",
            )
        for p in wanted:
            got = await self.retrying(
                functools.partial(
                    ParamRead, p.name, target_system=self.sysid, target_component=compid
                ),
                PARAMS,
                f"reading {p.name}",
            )
            if abs(float(got) - p.value) > 1e-3:
                raise ParameterError(
                    f"{p.name} reads back {got:g}, not {p.value:g}", sysid=self.sysid
                )
        log.info(
            "vehicle %s: fence enabled (%s)",
            self.vehicle.name,
            ", ".join(f"{p.name}={p.value:g}" for p in wanted),
        )
        self.fence_enabled = True

    async def read_optional_params(self, params: Sequence[tuple[str, float]]) -> list[float] | None:
        """Each ``(name, factor)`` parameter's value times its factor, one attempt each; None
        (logged) at the first the autopilot does not answer: these are optional, and an
        autopilot without them is fine."""
        out = []
        for name, factor in params:
            try:
                value = await self.retrying(
                    functools.partial(
                        ParamRead,
                        name,
                        target_system=self.sysid,
                        target_component=self.track.compid,
                        max_retries=2,
                    ),
                    PARAMS.with_attempts(1),
                    f"reading {name}",
                )
            except GcsPlannerError as exc:
                log.info("vehicle %s: %s unknown (%s)", self.vehicle.name, name, exc)
                return None
            out.append(float(value) * factor)
        return out

    async def set_vertical_limits(self, climb_mps: float, descent_mps: float) -> bool:
        """The mission's climb and descent rates as the autopilot's own limits in missions
        (ArduPilot WPNAV_SPEED_UP/DN, PX4 its vertical speed limits), each confirmed by its echo
        and read back, so the vehicle climbs and descends at the rates its plan was timed with
        (ArduCopter's defaults, 2.5 / 1.5 m/s, are slower than most missions assume). False,
        logged, when the autopilot refuses or does not answer: its rates are then read instead."""
        (up_name, up_f), (dn_name, dn_f) = self.autopilot.vertical_speed_params
        wanted = ((up_name, climb_mps / up_f), (dn_name, descent_mps / dn_f))
        compid = self.track.compid
        try:
            before = await self.read_optional_params(self.autopilot.vertical_speed_params)
            for name, value in wanted:
                await self.retrying(
                    functools.partial(
                        ParamSet, name, value, target_system=self.sysid, target_component=compid
                    ),
                    PARAMS,
                    f"setting {name}",
                )
                got = await self.retrying(
                    functools.partial(
                        ParamRead, name, target_system=self.sysid, target_component=compid
                    ),
                    PARAMS,
                    f"reading {name}",
                )
                if abs(float(got) - value) > 1e-3 * max(1.0, abs(value)):
                    raise ParameterError(
                        f"{name} reads back {got:g}, not {value:g}", sysid=self.sysid
                    )
        except GcsPlannerError as exc:
            log.warning(
                "vehicle %s: could not set its climb/descent rates to the mission's "
                "%.1f / %.1f m/s (%s); its own rates are read and planned with instead",
                self.vehicle.name,
                climb_mps,
                descent_mps,
                exc,
            )
            return False
        self.vertical_limits_mps = (climb_mps, descent_mps)
        was = "" if before is None else f" (were {before[0]:.1f} / {before[1]:.1f} m/s)"
        log.info(
            "vehicle %s: climb/descent rates in missions set to the mission's %.1f / %.1f m/s "
            "(%s=%g, %s=%g)%s",
            self.vehicle.name,
            climb_mps,
            descent_mps,
            up_name,
            wanted[0][1],
            dn_name,
            wanted[1][1],
            was,
        )
        return True

    async def read_vertical_limits(self) -> None:
        """The autopilot's own climb and descent speeds in missions (ArduCopter 2.5 / 1.5 m/s by
        default): the arrival trim must not expect the vehicle's nominal rates on steep legs."""
        out = await self.read_optional_params(self.autopilot.vertical_speed_params)
        if out and all(v > 0 for v in out):
            self.vertical_limits_mps = (out[0], out[1])

    async def hold(self, confirm: bool = True) -> None:
        """The hold mode; ``held`` only once it is done (with ``confirm``: the heartbeat shows
        it, else CommandError)."""
        await self.set_mode(FlightRole.HOLD, confirm=confirm)
        self.held = True

    def describe(self) -> dict[str, Any]:
        d = self.track.as_dict()
        d.update(
            state=self.state,
            lifecycle=self.lifecycle.phase.value,
            mission_sync=self.mission_state.sync.value,
            needs_confirmation=self.lifecycle.needs_confirmation,
            arm_attempts=self.arm_attempts,
            uploads=self.uploads,
            fence_uploads=self.fence_uploads,
            upload_failures=self.upload_failures,
            verified_by_id=self.verified_by_id,
            verified_by_download=self.verified_by_download,
            replans=self.replans,
            held=self.held,
            arrived=self.arrived,
            arrival_time_s=self.arrival_time_s,
            entered_no_fly_zone=self.entered_no_fly_zone,
            mission_rev=None if self.mission is None else self.mission.rev,
            mission_items=None if self.mission is None else len(self.mission.items),
            link=self.hub.link_quality(self.sysid),
        )
        return d
