"""Per-vehicle control: verified uploads, current-item changes, mode changes, launch and hold.

A :class:`VehicleControl` serialises everything sent to one vehicle behind a lock (ArduPilot takes
one transfer at a time and DENIES the rest), runs the sans-IO machines through ``machines.py``,
and keeps the bookkeeping the report needs (uploads, failures, what the vehicle is flying).

Every upload is verified: by the vehicle's opaque mission id where it streams one (PX4), otherwise
by downloading the mission back and comparing it with a tolerance (ArduPilot). A transfer that
failed after every item went out (a lost final ACK) is also checked by download before retrying.

What differs between firmwares (mode numbers, the launch sequence, the hold mode, fence
parameters, the home placeholder) comes from the vehicle's autopilot personality
(``gcs_planner.autopilots``); whether it may be launched at all from its lifecycle
(``supervisor.lifecycle``): a vehicle that came down away from its goal is launched again only
after an operator confirmed it, and one that arrived never.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.autopilots import Autopilot, FlightRole, LaunchStep, ModeRequest
from gcs_planner.daemon.link import LinkHub, mavlink2
from gcs_planner.daemon.machines import run_machine
from gcs_planner.daemon.registry import Registry, VehicleTrack
from gcs_planner.errors import CommandError, GcsPlannerError, MissionTransferError
from gcs_planner.mavlink import command as cmd
from gcs_planner.mavlink.items import MissionItem, waypoint_seqs
from gcs_planner.mavlink.param import ParamRead, ParamSet
from gcs_planner.mavlink.transfer import MissionDownload, MissionUpload, SetCurrent
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.supervisor.lifecycle import Lifecycle, Phase

log = logging.getLogger(__name__)

ARM_BACKOFF_S = (1.0, 2.0, 3.0, 5.0)  # between refused arming attempts, then 5 s each
# Every machine runs on the link's retransmission timeout (``hub.quality(sysid).rtt``, fed by the
# machines' own exchanges and the hub's pings): a lost item, request or answer costs about one
# round trip, not the vehicle's 0.25-1 s re-request. Quick retries backing off to 1 s: an upload
# gives up after ~5 s without a word from the vehicle (PX4's abort time), a download after ~15 s.
DOWNLOAD_ITEM_TIMEOUT_S, DOWNLOAD_RETRIES = 0.25, 20
UPLOAD_ITEM_TIMEOUT_S, UPLOAD_RETRIES = 0.5, 10


@dataclass
class FlownMission:
    """What a vehicle flies (or should): items plus how they map onto the plan's waypoints."""

    rev: int
    items: list[MissionItem]
    waypoints_m: np.ndarray  # (K, 3) the plan's waypoints these items were built from
    wp_offset: int  # NAV_WAYPOINT k flies to waypoints_m[k + wp_offset]
    in_flight: bool = False  # uploaded while flying: make the first waypoint current after upload
    speed_mps: float = 0.0  # the cruise speed its DO_CHANGE_SPEED carries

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
    lifecycle: Lifecycle = field(default_factory=Lifecycle)
    hold_mode_name: str | None = None  # None: the autopilot's own hold mode
    arrival_time_s: float | None = None
    arm_attempts: int = 0
    vertical_limits_mps: tuple[float, float] | None = None  # climb, descent (its parameters)
    entered_no_fly_zone: bool = False
    zones_entered: set[str] = field(default_factory=set)
    upload_times_s: list[float] = field(default_factory=list)
    fence_enabled: bool = False
    breach_pending: bool = False
    verified_by_id: int = 0
    verified_by_download: int = 0
    next_wp: int | None = None  # index into next_wp_of.waypoints_m it was last flying to
    next_wp_of: FlownMission | None = None  # (the very mission object: revisions are shared)

    @property
    def sysid(self) -> int:
        return self.vehicle.sysid

    @property
    def autopilot(self) -> Autopilot:
        return self.track.personality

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

    async def run(self, machine: Any) -> Any:
        if getattr(machine, "rtt", False) is None:  # a machine that can time itself by the link
            machine.rtt = self.hub.quality(self.sysid).rtt
        return await run_machine(machine, self.hub, self.registry, self.sysid)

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

    async def _verify(self, items: list[MissionItem], opaque_id: int, mission_type: int) -> None:
        """The vehicle's opaque id for this mission type in MISSION_CURRENT equal to the ACK's
        (PX4 and the simulator stream one); else (ArduPilot: 0) download and compare."""
        attr = {0: "mission_id", 1: "fence_id"}.get(mission_type)
        if opaque_id and attr is not None and self.track.streams_opaque_ids:
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                if getattr(self.track, attr) == opaque_id:
                    self.verified_by_id += 1
                    return
                await asyncio.sleep(0.02)
            log.info(
                "vehicle %s: opaque id %d not confirmed; verifying by download",
                self.vehicle.name,
                opaque_id,
            )
        got = await self.download(mission_type)
        problems = items_match(items, got, autopilot=self.autopilot.name)
        if problems:
            raise MissionTransferError(
                f"verification failed: {'; '.join(problems[:3])}", sysid=self.sysid
            )
        self.verified_by_download += 1

    async def upload_verified(self, items: list[MissionItem], mission_type: int = 0) -> None:
        """One upload plus verification; raises MissionTransferError."""
        t0 = time.monotonic()
        up = MissionUpload(
            items,
            item_timeout_s=UPLOAD_ITEM_TIMEOUT_S,
            max_retries=UPLOAD_RETRIES,
            target_system=self.sysid,
            target_component=self.track.compid,
            mission_type=mission_type,
        )
        try:
            opaque = await self.run(up)
        except MissionTransferError:
            if not up.all_items_sent:
                raise
            opaque = 0  # every item went out: perhaps only the final ACK was lost; check
            log.info(
                "vehicle %s: upload ended without ACK after the last item; checking",
                self.vehicle.name,
            )
        await self._verify(items, int(opaque or 0), mission_type)
        self.upload_times_s.append(time.monotonic() - t0)

    async def upload_with_retries(
        self,
        items: list[MissionItem],
        mission_type: int = 0,
        *,
        attempts: int = 3,
        wait_link_s: float = 15.0,
    ) -> None:
        last: GcsPlannerError | None = None
        for attempt in range(1, attempts + 1):
            if not await self.wait_connected(wait_link_s):
                last = MissionTransferError("vehicle not connected", sysid=self.sysid)
                continue
            try:
                await self.upload_verified(items, mission_type)
                return
            except (MissionTransferError, CommandError) as exc:
                last = exc
                self.upload_failures += 1
                log.warning(
                    "vehicle %s: %s upload attempt %d/%d failed: %s",
                    self.vehicle.name,
                    "fence" if mission_type == 1 else "mission",
                    attempt,
                    attempts,
                    exc,
                )
                await asyncio.sleep(0.3 * attempt)
        assert last is not None
        raise last

    async def wait_connected(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not self.track.connected:
            if time.monotonic() >= end:
                return False
            await asyncio.sleep(0.1)
        return True

    async def set_current(self, seq: int) -> None:
        await self.run(
            SetCurrent(seq, target_system=self.sysid, target_component=self.track.compid)
        )

    # -- commands -----------------------------------------------------------------------------
    async def command(self, machine: cmd.CommandLong) -> None:
        await self.run(machine)

    def mode_for(self, role: FlightRole) -> ModeRequest:
        if role is FlightRole.HOLD and self.hold_mode_name:
            return self.autopilot.mode(self.hold_mode_name)
        return self.autopilot.role_mode(role)

    async def set_mode(self, role: FlightRole, confirm: bool = True) -> None:
        req = self.mode_for(role)
        self.commanded_mode = req.custom_mode
        await self.command(
            cmd.set_mode(req.params, target_system=self.sysid, target_component=self.track.compid)
        )
        if not confirm:
            return
        # the heartbeat is the confirmation; fence logic must not mistake our own change for a breach
        end = time.monotonic() + 3.0
        while self.track.custom_mode != req.custom_mode and time.monotonic() < end:
            await asyncio.sleep(0.05)

    async def arm(self, deadline_s: float) -> None:
        """Arm, retrying refusals with backoff until ``deadline_s`` (monotonic); each refusal is
        logged with the autopilot's own STATUSTEXT reasons; the last refusal is raised."""
        n = 0
        while True:
            t0 = time.monotonic()
            self.arm_attempts += 1
            try:
                await self.command(
                    cmd.arm(target_system=self.sysid, target_component=self.track.compid)
                )
                return
            except CommandError as exc:
                await asyncio.sleep(0.2)  # the reasons follow the refusal
                why = (
                    "; ".join(dict.fromkeys(self.track.readiness.last_refusals(t0))) or "no reason"
                )
                wait_s = ARM_BACKOFF_S[min(n, len(ARM_BACKOFF_S) - 1)]
                n += 1
                if time.monotonic() + wait_s > deadline_s:
                    raise CommandError(
                        f"vehicle {self.vehicle.name}: arming refused {n} times ({exc}); "
                        f"the autopilot says: {why}"
                    ) from exc
                log.warning(
                    "vehicle %s: arming refused (%s): %s; retrying in %.0f s",
                    self.vehicle.name,
                    exc,
                    why,
                    wait_s,
                )
                await asyncio.sleep(wait_s)

    async def launch(self, deadline_s: float) -> None:
        """The autopilot's launch sequence (ArduCopter: GUIDED, arm, AUTO, MISSION_START; PX4:
        LOITER, arm, MISSION). Refused (LaunchRefused) unless the lifecycle allows it."""
        confirmed = self.lifecycle.phase is Phase.CONFIRMED
        self.lifecycle.launching()
        try:
            async with self.lock:
                self.state = "launching"
                for step in self.autopilot.launch_steps:
                    if step is LaunchStep.MODE_ARM:
                        await self.set_mode(FlightRole.ARM)
                    elif step is LaunchStep.ARM:
                        await self.arm(deadline_s)
                    elif step is LaunchStep.MODE_MISSION:
                        await self.set_mode(FlightRole.MISSION)
                    elif step is LaunchStep.MISSION_START:
                        await self.command(
                            cmd.mission_start(
                                target_system=self.sysid, target_component=self.track.compid
                            )
                        )
                self.lifecycle.ever_armed_in_launch = True
                self.state = "flying"
        except BaseException:
            self.lifecycle.launch_failed(confirmed)
            self.state = "launch failed"
            raise

    async def set_speed(self, speed_mps: float) -> bool:
        """DO_CHANGE_SPEED as a command: a current item set past the mission's DO_CHANGE_SPEED
        item (or a mode change back to AUTO) would otherwise leave the vehicle at another speed."""
        try:
            await self.command(
                cmd.CommandLong(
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
        for p in wanted:
            await self.run(
                ParamSet(
                    p.name, p.value, target_system=self.sysid, target_component=self.track.compid
                )
            )
        for p in wanted:
            got = await self.run(
                ParamRead(p.name, target_system=self.sysid, target_component=self.track.compid)
            )
            if abs(float(got) - p.value) > 1e-3:
                raise MissionTransferError(
                    f"{p.name} reads back {got:g}, not {p.value:g}", sysid=self.sysid
                )
        log.info(
            "vehicle %s: fence enabled (%s)",
            self.vehicle.name,
            ", ".join(f"{p.name}={p.value:g}" for p in wanted),
        )
        self.fence_enabled = True

    async def read_vertical_limits(self) -> None:
        """The autopilot's own climb and descent speeds in missions (ArduCopter 2.5 / 1.5 m/s by
        default): the arrival trim must not expect the vehicle's nominal rates on steep legs."""
        out = []
        for name, factor in self.autopilot.vertical_speed_params:
            try:
                value = await self.run(
                    ParamRead(
                        name,
                        target_system=self.sysid,
                        target_component=self.track.compid,
                        max_retries=2,
                    )
                )
            except GcsPlannerError as exc:
                log.info("vehicle %s: %s unknown (%s)", self.vehicle.name, name, exc)
                return
            out.append(float(value) * factor)
        if all(v > 0 for v in out):
            self.vertical_limits_mps = (out[0], out[1])

    async def hold(self, confirm: bool = True) -> None:
        await self.set_mode(FlightRole.HOLD, confirm=confirm)
        self.held = True

    def describe(self) -> dict[str, Any]:
        d = self.track.as_dict()
        d.update(
            state=self.state,
            lifecycle=self.lifecycle.phase.value,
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
