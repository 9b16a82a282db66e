"""The vehicle registry: who is out there, and what each vehicle last told us.

Vehicles are discovered by their autopilot heartbeat and matched to the mission's vehicles by system
id (an unknown system id is ignored and logged once). Each :class:`VehicleTrack` keeps the latest
telemetry in mission terms (ENU metres about the mission origin, z above home), the mission
progress, fence status and flight mode. A vehicle is *lost* when nothing from its autopilot
(heartbeat or any other frame) has been heard for a timeout scaled to its link's heartbeat gaps
(``supervisor.liveness.LinkMonitor``, at least ``lost_after_s``); a reboot is
told only from its boot clock (``BootClock``: SYSTEM_TIME and the position messages), never from a
silence. Readiness to arm (SYS_STATUS, EKF_STATUS_REPORT, HOME_POSITION) and the autopilot's
STATUSTEXT are kept per vehicle; mode names come from its autopilot personality.

ArduPilot streams nothing until asked, so on discovery (and whenever position stops arriving) the
registry requests the streams it needs with SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.autopilots import Autopilot, autopilot_for
from gcs_planner.daemon.link import GCS_COMPID, GCS_SYSID, LinkHub, mavlink2
from gcs_planner.daemon.trust import BootClock, ClockVerdict
from gcs_planner.supervisor.liveness import BootClock as UptimeCheck
from gcs_planner.supervisor.liveness import LinkMonitor
from gcs_planner.supervisor.readiness import Readiness
from gcs_planner.world.geodesy import Origin, lla_to_enu

log = logging.getLogger(__name__)

WATCH_S = 0.25  # the liveness watchdog's period
STALL_S = 1.0  # a watchdog tick this much later than due: the daemon itself stalled

# message id -> rate in Hz (vehicle clock). Position drives replanning; the rest is bookkeeping.
DEFAULT_STREAMS_HZ: dict[int, float] = {
    33: 5.0,  # GLOBAL_POSITION_INT
    32: 5.0,  # LOCAL_POSITION_NED
    42: 2.0,  # MISSION_CURRENT
    162: 1.0,  # FENCE_STATUS
    1: 1.0,  # SYS_STATUS
    2: 1.0,  # SYSTEM_TIME (the boot clock that tells a reboot)
    193: 1.0,  # EKF_STATUS_REPORT (readiness; ArduPilot only)
    245: 1.0,  # EXTENDED_SYS_STATE
    242: 0.2,  # HOME_POSITION
}
_NO_MISSION = 65535  # MISSION_CURRENT.total when the vehicle holds no mission


@dataclass
class VehicleTrack:
    """What one mission vehicle last reported (mutable; the registry updates it in place)."""

    sysid: int
    name: str
    compid: int = 1
    connected: bool = False
    ever_seen: bool = False
    last_heartbeat_s: float = -math.inf
    autopilot: int = 0  # MAV_AUTOPILOT (3 ArduPilot, 12 PX4)
    vehicle_type: int = 0
    base_mode: int = 0
    custom_mode: int = -1
    system_status: int = 0
    armed: bool = False
    time_boot_ms: int = 0
    position_lla: tuple[float, float, float] | None = None  # lat, lon deg, relative alt m
    position_m: np.ndarray | None = None  # (3,) ENU about the mission origin
    velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    heading_deg: float | None = None
    position_time_s: float = -math.inf
    current_seq: int = -1
    mission_total: int = 0  # as MISSION_CURRENT reports it (0 unsupported, 65535 none)
    mission_state: int = 0
    mission_id: int = 0  # opaque ids streamed in MISSION_CURRENT (0: unsupported)
    fence_id: int = 0
    streams_opaque_ids: bool = False  # its MISSION_CURRENT has carried a nonzero id
    reached: set[int] = field(default_factory=set)
    last_reached: int = -1
    fence_breach: int = 0
    fence_breach_count: int = 0
    landed_state: int = 0
    reboots: int = 0
    losses: int = 0
    streams_requested_s: float = -math.inf
    boot_clock: BootClock = field(default_factory=BootClock)
    no_mission_reports: int = 0  # consecutive MISSION_CURRENT saying it holds no mission
    autopilot_override: str | None = None  # the mission's ``autopilot:``
    link: LinkMonitor = field(default_factory=LinkMonitor)
    boot: UptimeCheck = field(default_factory=UptimeCheck)
    readiness: Readiness = field(default_factory=Readiness)
    last_text: str | None = None
    last_text_s: float = -math.inf
    breach_type: int = 0

    @property
    def personality(self) -> Autopilot:
        return autopilot_for(self.autopilot if self.ever_seen else None, self.autopilot_override)

    @property
    def mode_name(self) -> str:
        return self.personality.mode_name(self.custom_mode)

    def as_dict(self) -> dict[str, Any]:
        return {
            "sysid": self.sysid,
            "name": self.name,
            "connected": self.connected,
            "mode": self.mode_name,
            "armed": self.armed,
            "position_enu_m": None
            if self.position_m is None
            else [round(float(x), 2) for x in self.position_m],
            "position_lla": None if self.position_lla is None else list(self.position_lla),
            "velocity_enu_mps": [round(float(x), 2) for x in self.velocity_mps],
            "heading_deg": self.heading_deg,
            "current_seq": self.current_seq,
            "mission_total": self.mission_total,
            "last_reached": self.last_reached,
            "fence_breach": self.fence_breach,
            "fence_breach_count": self.fence_breach_count,
            "reboots": self.reboots,
            "losses": self.losses,
            "autopilot": self.personality.name,
            "lost_after_s": round(self.link.timeout_s(), 2),
            "ready_to_arm": self.readiness.ready(),
            "not_ready": self.readiness.reasons(),
            "last_text": self.last_text,
        }


# listener(kind, track, info): kinds discovered, lost, back, rebooted, mission_lost, mode, armed,
# fence_breach, reached, current, text
Listener = Callable[[str, VehicleTrack, dict[str, Any]], None]


class Registry:
    def __init__(
        self,
        hub: LinkHub,
        vehicles: dict[int, str],
        origin: Origin,
        *,
        lost_after_s: float = 5.0,
        streams_hz: dict[int, float] | None = None,
        clock: Callable[[], float] = time.monotonic,
        autopilots: dict[int, str | None] | None = None,
    ) -> None:
        self.hub = hub
        self.origin = origin
        self.lost_after_s = lost_after_s
        self.streams_hz = dict(DEFAULT_STREAMS_HZ if streams_hz is None else streams_hz)
        self.clock = clock
        self.tracks = {
            sysid: VehicleTrack(
                sysid,
                name,
                autopilot_override=(autopilots or {}).get(sysid),
                link=LinkMonitor(base_s=lost_after_s),
            )
            for sysid, name in vehicles.items()
        }
        self._listeners: list[Listener] = []
        self._raw: dict[int, list[Callable[[Any], None]]] = {}
        self._unknown_logged: set[int] = set()
        self.unknown_messages = 0
        self._task: asyncio.Task[None] | None = None
        self._unsub = hub.subscribe(self._on_message)
        self._changed = asyncio.Event()

    # -- subscriptions ------------------------------------------------------------------------
    def listen(self, fn: Listener) -> None:
        self._listeners.append(fn)

    def subscribe(self, sysid: int, fn: Callable[[Any], None]) -> Callable[[], None]:
        """Raw messages from ``sysid`` (what a transfer machine consumes)."""
        self._raw.setdefault(sysid, []).append(fn)

        def unsubscribe() -> None:
            with contextlib.suppress(ValueError):
                self._raw[sysid].remove(fn)

        return unsubscribe

    def _emit(self, kind: str, track: VehicleTrack, **info: Any) -> None:
        self._changed.set()
        for fn in list(self._listeners):
            try:
                fn(kind, track, info)
            except Exception:
                log.exception("registry listener failed on %s", kind)

    # -- receiving ----------------------------------------------------------------------------
    def _on_message(self, msg: Any) -> None:
        sysid = msg.get_srcSystem()
        if sysid == GCS_SYSID:
            return
        track = self.tracks.get(sysid)
        if track is None:
            self.unknown_messages += 1
            if sysid not in self._unknown_logged:
                self._unknown_logged.add(sysid)
                log.warning("ignoring system %d: not a vehicle of this mission", sysid)
            return
        mtype = msg.get_type()
        now = self.clock()
        if mtype == "HEARTBEAT":
            self._heartbeat(track, msg, now)
        elif track.ever_seen:
            if msg.get_srcComponent() == track.compid:
                track.link.heard(now)  # any frame of its autopilot proves the link up
            handler = _HANDLERS.get(mtype)
            if handler is not None:
                handler(self, track, msg, now)
        for fn in list(self._raw.get(sysid, ())):
            try:
                fn(msg)
            except Exception:
                log.exception("raw subscriber of %d failed on %s", sysid, mtype)

    def _heartbeat(self, t: VehicleTrack, msg: Any, now: float) -> None:
        if msg.type == mavlink2.MAV_TYPE_GCS or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # a companion or another ground station using the vehicle's system id
        if t.ever_seen and msg.get_srcComponent() != t.compid:
            return
        t.last_heartbeat_s = now
        first = not t.ever_seen
        back = t.link.heartbeat(now) and t.ever_seen
        t.ever_seen = t.connected = True
        t.compid = msg.get_srcComponent()
        t.autopilot, t.vehicle_type, t.system_status = msg.autopilot, msg.type, msg.system_status
        armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        old_mode, old_armed = t.custom_mode, t.armed
        t.base_mode, t.custom_mode, t.armed = msg.base_mode, msg.custom_mode, armed
        if first:
            log.info("vehicle %s (system %d) discovered", t.name, t.sysid)
            self.request_streams(t)
            self._emit("discovered", t)
        elif back:
            log.info("vehicle %s (system %d) is back", t.name, t.sysid)
            self.request_streams(t)
            self._emit("back", t)
        if not first and old_mode != t.custom_mode:
            self._emit("mode", t, old=old_mode, new=t.custom_mode)
        if not first and old_armed != armed:
            self._emit("armed", t, armed=armed)

    def _boot_clock(self, t: VehicleTrack, time_boot_ms: int) -> None:
        # daemon.trust.BootClock: small steps forward are taken, small ones back are reordered
        # packets; a jump either way (a reboot, a clock far ahead) only once frames confirm it.
        # On the clock it accepts, supervisor.liveness.BootClock adds continuity: after a
        # silence, an uptime shorter than the silence is a reboot too. A silence alone never is.
        old = t.boot_clock.ms
        verdict = t.boot_clock.update(int(time_boot_ms))
        t.time_boot_ms = t.boot_clock.ms
        booted_meanwhile = t.boot.observe(t.time_boot_ms, self.clock())
        if verdict == ClockVerdict.REBOOT or booted_meanwhile:
            t.reboots += 1
            log.warning("vehicle %s rebooted (boot clock %d -> %d ms)", t.name, old, t.time_boot_ms)
            t.reached.clear()
            t.last_reached = -1
            self._emit("rebooted", t, reason="boot clock went back")

    def _system_time(self, t: VehicleTrack, msg: Any, now: float) -> None:
        self._boot_clock(t, msg.time_boot_ms)

    def _sys_status(self, t: VehicleTrack, msg: Any, now: float) -> None:
        t.readiness.sys_status(
            msg.onboard_control_sensors_present,
            msg.onboard_control_sensors_enabled,
            msg.onboard_control_sensors_health,
        )

    def _ekf_status(self, t: VehicleTrack, msg: Any, now: float) -> None:
        t.readiness.ekf(msg.flags)

    def _home(self, t: VehicleTrack, msg: Any, now: float) -> None:
        if msg.latitude or msg.longitude:
            t.readiness.home()

    def _statustext(self, t: VehicleTrack, msg: Any, now: float) -> None:
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        text = text.rstrip("\x00")
        t.last_text, t.last_text_s = text, now
        notable = t.readiness.text(now, int(msg.severity), text)
        self._emit("text", t, text=text, severity=int(msg.severity), notable=notable)

    def _global_position(self, t: VehicleTrack, msg: Any, now: float) -> None:
        self._boot_clock(t, msg.time_boot_ms)
        lat, lon, rel = msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3
        enu = lla_to_enu(np.array([lat, lon, self.origin.alt_m]), self.origin)
        t.position_lla = (lat, lon, rel)
        t.position_m = np.array([enu[0], enu[1], rel])
        t.velocity_mps = np.array([msg.vy, msg.vx, -msg.vz], dtype=float) * 0.01  # NED cm/s -> ENU
        if msg.hdg != 65535:
            t.heading_deg = msg.hdg * 0.01
        t.position_time_s = now

    def _local_position(self, t: VehicleTrack, msg: Any, now: float) -> None:
        self._boot_clock(t, msg.time_boot_ms)
        if now - t.position_time_s > 1.0:  # only when GLOBAL_POSITION_INT is not streamed
            t.velocity_mps = np.array([msg.vy, msg.vx, -msg.vz], dtype=float)

    def _mission_current(self, t: VehicleTrack, msg: Any, now: float) -> None:
        old_seq, old_total = t.current_seq, t.mission_total
        t.current_seq, t.mission_total = msg.seq, msg.total
        t.mission_state = getattr(msg, "mission_state", 0)
        t.mission_id = getattr(msg, "mission_id", 0)
        t.fence_id = getattr(msg, "fence_id", 0)
        t.streams_opaque_ids = t.streams_opaque_ids or bool(t.mission_id or t.fence_id)
        # 0 means "unsupported" in the spec, but a vehicle that reported a count before and now
        # says 0 (the simulator, some firmwares) or UINT16_MAX has lost its mission
        # (twice in a row: one forged or corrupted frame must not fake it). Not a reboot by
        # itself (the boot clock says that): its mission is gone and it is re-synchronised.
        if msg.total in (0, _NO_MISSION):
            t.no_mission_reports += 1
            if t.no_mission_reports < 2:
                t.mission_total = old_total
            elif t.no_mission_reports == 2 and old_total not in (0, _NO_MISSION):
                self._emit("mission_lost", t)
        else:
            t.no_mission_reports = 0
        if old_seq != msg.seq:
            self._emit("current", t, seq=msg.seq)

    def _item_reached(self, t: VehicleTrack, msg: Any, now: float) -> None:
        if msg.seq not in t.reached:
            t.reached.add(msg.seq)
            t.last_reached = max(t.last_reached, msg.seq)
            self._emit("reached", t, seq=msg.seq)

    def _fence_status(self, t: VehicleTrack, msg: Any, now: float) -> None:
        old = t.fence_breach
        t.fence_breach, t.fence_breach_count = msg.breach_status, msg.breach_count
        t.breach_type = msg.breach_type
        if msg.breach_status and not old:
            self._emit("fence_breach", t, breach_type=msg.breach_type, count=msg.breach_count)

    def _extended_state(self, t: VehicleTrack, msg: Any, now: float) -> None:
        t.landed_state = msg.landed_state

    def _attitude(self, t: VehicleTrack, msg: Any, now: float) -> None:
        self._boot_clock(t, msg.time_boot_ms)

    # -- streams and liveness -----------------------------------------------------------------
    def request_streams(self, t: VehicleTrack) -> None:
        t.streams_requested_s = self.clock()
        for msg_id, hz in self.streams_hz.items():
            cmd = mavlink2.MAVLink_command_long_message(
                t.sysid,
                t.compid,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                msg_id,
                1e6 / hz if hz > 0 else -1,
                0,
                0,
                0,
                0,
                0,
            )
            self.hub.send(cmd, t.sysid)

    def start(self) -> None:
        self._task = asyncio.create_task(self._watch(), name="registry watchdog")

    async def _watch(self) -> None:
        last = self.clock()
        while True:
            await asyncio.sleep(WATCH_S)
            now = self.clock()
            stalled_s = now - last - WATCH_S
            last = now
            if stalled_s > STALL_S:
                # this process did not run (CPU starved, a long GC, a suspended VM): the frames
                # of that time wait unread in the socket, and a check now would read them as a
                # silence; it is excused, and the check waits a tick for them to be read
                log.warning(
                    "the daemon itself stalled for %.1f s: not counted as link silence", stalled_s
                )
                for t in self.tracks.values():
                    t.link.excuse(stalled_s)
                continue
            self.check(now)

    def check(self, now: float) -> None:
        for t in self.tracks.values():
            if t.link.check(now):
                t.connected = False
                t.losses += 1
                log.warning(
                    "vehicle %s (system %d) lost: nothing heard for %.1f s (no heartbeat for "
                    "%.1f s; timeout %.1f s)",
                    t.name,
                    t.sysid,
                    t.link.silence_s(now),
                    now - t.link.last_heartbeat_s,
                    t.link.timeout_s(),
                )
                self._emit("lost", t)
            elif (
                t.connected and now - t.position_time_s > 3.0 and now - t.streams_requested_s > 3.0
            ):
                self.request_streams(t)  # the request (or the vehicle's reply) was lost

    async def wait_connected(self, sysids: set[int], timeout_s: float) -> set[int]:
        """Wait until every one of ``sysids`` is connected (or the timeout); returns the connected."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while True:
            ok = {s for s in sysids if self.tracks[s].connected}
            if ok == sysids or loop.time() >= end:
                return ok
            self._changed.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._changed.wait(), min(0.5, end - loop.time()))

    async def close(self) -> None:
        self._unsub()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


_HANDLERS: dict[str, Callable[[Registry, VehicleTrack, Any, float], None]] = {
    "GLOBAL_POSITION_INT": Registry._global_position,
    "LOCAL_POSITION_NED": Registry._local_position,
    "MISSION_CURRENT": Registry._mission_current,
    "MISSION_ITEM_REACHED": Registry._item_reached,
    "FENCE_STATUS": Registry._fence_status,
    "EXTENDED_SYS_STATE": Registry._extended_state,
    "ATTITUDE": Registry._attitude,
    "SYSTEM_TIME": Registry._system_time,
    "SYS_STATUS": Registry._sys_status,
    "EKF_STATUS_REPORT": Registry._ekf_status,
    "HOME_POSITION": Registry._home,
    "STATUSTEXT": Registry._statustext,
}

__all__ = ["Registry", "VehicleTrack", "GCS_COMPID"]
