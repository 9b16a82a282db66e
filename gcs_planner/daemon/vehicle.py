"""Per-vehicle control: verified uploads, current-item changes, mode changes, launch and hold.

A :class:`VehicleControl` serialises everything sent to one vehicle behind a lock (ArduPilot takes
one transfer at a time and DENIES the rest), runs the sans-IO machines through ``machines.py``,
and keeps the bookkeeping the report needs (uploads, failures, what the vehicle is flying).

Every upload is verified: by the vehicle's opaque mission id where it streams one (PX4), otherwise
by downloading the mission back and comparing it with a tolerance (ArduPilot). A transfer that
failed after every item went out (a lost final ACK) is also checked by download before retrying.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.daemon.link import LinkHub
from gcs_planner.daemon.machines import run_machine
from gcs_planner.daemon.registry import Registry, VehicleTrack
from gcs_planner.errors import CommandError, GcsPlannerError, MissionTransferError
from gcs_planner.mavlink import command as cmd
from gcs_planner.mavlink.items import MissionItem, waypoint_seqs
from gcs_planner.mavlink.param import ParamSet
from gcs_planner.mavlink.transfer import MissionDownload, MissionUpload, SetCurrent
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle

log = logging.getLogger(__name__)

MODE_AUTO, MODE_GUIDED, MODE_LOITER, MODE_BRAKE = 3, 4, 5, 17
MAV_CMD_DO_CHANGE_SPEED = 178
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
    arrived: bool = False
    arrival_time_s: float | None = None
    entered_no_fly_zone: bool = False
    zones_entered: set[str] = field(default_factory=set)
    upload_times_s: list[float] = field(default_factory=list)
    fence_enabled: bool = False
    breach_pending: bool = False
    verified_by_id: int = 0
    verified_by_download: int = 0
    next_wp: int | None = None  # plan waypoint index it was last flying to (and of which revision)
    next_wp_rev: int = -1

    @property
    def sysid(self) -> int:
        return self.vehicle.sysid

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
        problems = items_match(items, got, autopilot=self.vehicle.autopilot)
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

    async def set_mode(self, mode: int, confirm: bool = True) -> None:
        self.commanded_mode = mode
        await self.command(
            cmd.set_mode_copter(mode, target_system=self.sysid, target_component=self.track.compid)
        )
        if not confirm:
            return
        # the heartbeat is the confirmation; fence logic must not mistake our own change for a breach
        end = time.monotonic() + 3.0
        while self.track.custom_mode != mode and time.monotonic() < end:
            await asyncio.sleep(0.05)

    async def arm(self, attempts: int = 5) -> None:
        for attempt in range(attempts):
            try:
                await self.command(
                    cmd.arm(target_system=self.sysid, target_component=self.track.compid)
                )
                return
            except CommandError as exc:
                if attempt == attempts - 1:
                    raise
                log.info("vehicle %s: arming refused (%s); retrying", self.vehicle.name, exc)
                await asyncio.sleep(1.0)

    async def launch(self) -> None:
        """ArduCopter's order: GUIDED, arm, AUTO, MISSION_START (arming in AUTO is refused)."""
        async with self.lock:
            self.state = "launching"
            await self.set_mode(MODE_GUIDED)
            await self.arm()
            await self.set_mode(MODE_AUTO)
            await self.command(
                cmd.mission_start(target_system=self.sysid, target_component=self.track.compid)
            )
            self.state = "flying"

    async def set_speed(self, speed_mps: float) -> bool:
        """DO_CHANGE_SPEED as a command: a current item set past the mission's DO_CHANGE_SPEED
        item (or a mode change back to AUTO) would otherwise leave the vehicle at another speed."""
        try:
            await self.command(
                cmd.CommandLong(
                    MAV_CMD_DO_CHANGE_SPEED,
                    [1, float(speed_mps), -1, 0],
                    target_system=self.sysid,
                    target_component=self.track.compid,
                )
            )
            return True
        except CommandError as exc:
            log.warning("vehicle %s: speed command refused (%s)", self.vehicle.name, exc)
            return False

    async def enable_fence(self, alt_max_m: float) -> None:
        """FENCE_ALT_MAX above the mission's ceiling, then FENCE_ENABLE=1 (ArduPilot semantics)."""
        for name, value in (("FENCE_ALT_MAX", alt_max_m), ("FENCE_ENABLE", 1.0)):
            await self.run(
                ParamSet(name, value, target_system=self.sysid, target_component=self.track.compid)
            )
        self.fence_enabled = True

    async def hold(self, mode: int = MODE_BRAKE, confirm: bool = True) -> None:
        await self.set_mode(mode, confirm=confirm)
        self.held = True

    def describe(self) -> dict[str, Any]:
        d = self.track.as_dict()
        d.update(
            state=self.state,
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
