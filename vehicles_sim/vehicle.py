"""One simulated vehicle's MAVLink personality: message handlers and telemetry streams.

Glue between the endpoint (bytes), the pure core (autopilot, mission store, params) and the
shared simulation clock. Handles COMMAND_LONG / COMMAND_INT (with COMMAND_ACK), SET_MODE,
MISSION_SET_CURRENT, the parameter protocol, TIMESYNC, guided position targets and the mission
protocol; turns autopilot events into MISSION_ITEM_REACHED, MISSION_CURRENT, STATUSTEXT,
FENCE_STATUS and an immediate HEARTBEAT on mode or arming changes. Messages addressed to another
system id are ignored and counted (``counters["other_target"]``).

Message builders live in ``telemetry.py``. Telemetry intervals are in wall-clock seconds: a 20x
simulation streams as often as a 1x one (each message just shows more flight), so ground stations
see their usual rates. Except the position stream (``SIM_CLOCK_STREAMS``): its interval counts in
simulated seconds, so a track recorded from telemetry has the spacing a real flight would give it
(a 20x flight at 5 Hz wall would be sampled every 4 s, 60 m apart at 15 m/s, and a ground station
checking flown clearance could not see what happened between); it is sent at most once per
telemetry tick (50 Hz wall).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from . import items as it
from . import telemetry
from .autopilot import ArmedChanged, Autopilot, FenceBreached, ItemReached, Mode, ModeChanged, Text
from .endpoint import Addr, VehicleEndpoint
from .geo import GeoOrigin, lla_to_enu
from .mission_store import MissionStore
from .params import Params
from .personality import ARDUPILOT, Personality
from .telemetry import FAST_STREAMS, SIM_CLOCK_STREAMS, SLOW_STREAMS, Kinematics

log = logging.getLogger("vehicles_sim")


class SimVehicle:
    """Message handling and telemetry of one vehicle (its physics lives in the fleet arrays)."""

    def __init__(
        self,
        index: int,
        sysid: int,
        name: str,
        origin: GeoOrigin,
        params: Params,
        autopilot: Autopilot,
        store: MissionStore,
        endpoint: VehicleEndpoint,
        sim_time: Callable[[], float],
        wall_time: Callable[[], float],
        telemetry_hz: float,
        personality: Personality = ARDUPILOT,
    ) -> None:
        self.index, self.sysid, self.name = index, sysid, name or f"vehicle{sysid}"
        self.personality = personality
        self.origin = origin
        self.params = params
        self.ap = autopilot
        self.store = store
        self.endpoint = endpoint
        self.sim_time = sim_time
        self.wall_time = wall_time
        self.boot_sim_s = sim_time()
        self.kin: Kinematics | None = None
        self.counters = {"other_target": 0, "commands": 0}
        self.on_reboot: Callable[[], None] | None = None  # set by the runner
        self.intervals: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self.default_intervals(telemetry_hz)
        self.next_heartbeat = 0.0
        self._last_current: tuple[int, int, int] = (-1, -1, -1)
        self.ekf_origin_m = autopilot.pos_m.copy()

    def default_intervals(self, telemetry_hz: float) -> None:
        fast = 1.0 / telemetry_hz if telemetry_hz > 0 else 0.0
        slow = 1.0 / min(1.0, telemetry_hz) if telemetry_hz > 0 else 0.0
        self.defaults = {m: fast for m in FAST_STREAMS} | {m: slow for m in SLOW_STREAMS}
        self.intervals = dict(self.defaults)

    @property
    def boot_ms(self) -> int:
        return int((self.sim_time() - self.boot_sim_s) * 1000.0) & 0xFFFFFFFF

    def send(self, msg: mav.MAVLink_message) -> None:
        self.endpoint.send(msg)

    def _log(self, level: int, fmt: str, *args: object) -> None:
        if log.isEnabledFor(level):
            log.log(level, "t=%7.1fs %s: " + fmt, self.sim_time(), self.name, *args)

    # ================================================================ inbound
    def handle(self, msg: mav.MAVLink_message, addr: Addr) -> None:
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.counters["other_target"] += 1
            return
        kind = msg.get_type()
        now_wall = self.wall_time()
        if kind.startswith("MISSION_") and kind not in ("MISSION_SET_CURRENT", "MISSION_ACK"):
            for out in self.store.receive(msg, now_wall):
                self.send(out)
            self.apply_store_changes()
            return
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(msg)

    def apply_store_changes(self) -> None:
        now = self.sim_time()
        for mtype in self.store.drain_changes():
            if mtype == it.MISSION:
                self.ap.set_mission(self.store.items(it.MISSION), now)
                self.params.set("MIS_TOTAL", self.ap.n_commands)
                self._log(logging.INFO, "mission stored, %d items", len(self.store.items()))
                self.send_mission_current(force=True)
            elif mtype == it.FENCE:
                self.ap.set_fence(self.store.items(it.FENCE))
                self._log(logging.INFO, "fence stored, %d items", len(self.store.items(it.FENCE)))
            else:
                self._log(logging.INFO, "rally stored, %d items", len(self.store.items(it.RALLY)))
        self.flush_events()

    def _ack(self, msg: mav.MAVLink_message, command: int, result: int) -> None:
        self.send(
            mav.MAVLink_command_ack_message(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_command_long(self, msg: mav.MAVLink_message) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg, int(msg.command), p, None)

    def _on_command_int(self, msg: mav.MAVLink_message) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self._command(msg, int(msg.command), p, int(msg.frame))

    def _command(
        self, msg: mav.MAVLink_message, cmd: int, p: list[float], frame: int | None
    ) -> None:
        self.counters["commands"] += 1
        now = self.sim_time()
        result = it.RESULT_ACCEPTED
        reason = ""
        if cmd == it.COMPONENT_ARM_DISARM:
            force = abs(p[1] - 21196.0) < 0.5
            result, reason = self.ap.arm(now, force) if p[0] > 0.5 else self.ap.disarm(now, force)
        elif cmd == it.NAV_TAKEOFF:
            result, reason = self.ap.takeoff(p[6], now)
        elif cmd == it.DO_SET_MODE:
            # MAVSDK sends p1 = 129 (custom-mode flag plus armed): the personality tests the flag
            wanted = self.personality.requested_mode(p[0], p[1], p[2])
            ok = wanted is not None and self.ap.set_mode(wanted, now)
            result = it.RESULT_ACCEPTED if ok else it.RESULT_DENIED
        elif cmd == it.MISSION_START:
            result, reason = self.ap.mission_start(now, max(0, _int(p[0])))
        elif cmd == it.DO_SET_MISSION_CURRENT:
            # p1 = -1 means "no change" (only p2, reset jump counters, would apply).
            seq = _int(p[0])
            ok = seq < 0 or self.ap.set_current(seq, now)
            result = it.RESULT_ACCEPTED if ok else it.RESULT_DENIED
            self._ack(msg, cmd, result)
            self.send_mission_current(force=True)
            self.flush_events()
            return
        elif cmd == it.NAV_RETURN_TO_LAUNCH:
            result = it.RESULT_ACCEPTED if self.ap.set_mode(Mode.RTL, now) else it.RESULT_FAILED
        elif cmd == it.NAV_LAND:
            result = it.RESULT_ACCEPTED if self.ap.set_mode(Mode.LAND, now) else it.RESULT_FAILED
        elif cmd == it.DO_CHANGE_SPEED:
            if 0 < p[1] < 1e4:
                self.ap.speed_mps = float(p[1])
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(_int(p[0]), p[1])
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            out = self.build(_int(p[0]))
            result = it.RESULT_ACCEPTED if out is not None else it.RESULT_UNSUPPORTED
            self._ack(msg, cmd, result)
            if out is not None:
                self.send(out)
            return
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, cmd, result)
            self.send(self.autopilot_version())
            return
        elif cmd == mav.MAV_CMD_GET_HOME_POSITION:
            self._ack(msg, cmd, result)
            self.send(self.build(mav.MAVLINK_MSG_ID_HOME_POSITION))
            return
        elif cmd == mav.MAV_CMD_DO_FENCE_ENABLE:
            self.params.set("FENCE_ENABLE", 1.0 if _int(p[0]) == 1 else 0.0)
        elif cmd == mav.MAV_CMD_DO_SET_HOME:
            result = self._set_home(p, frame)
        elif cmd == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if _int(p[0]) != 1 or self.on_reboot is None:
                result = it.RESULT_UNSUPPORTED
            elif self.ap.armed:
                result, reason = it.RESULT_DENIED, "Reboot: disarm first"
            else:
                self._ack(msg, cmd, it.RESULT_ACCEPTED)
                self.on_reboot()  # replaces this vehicle object in the simulation
                return
        elif cmd == mav.MAV_CMD_DO_REPOSITION:
            result = self._reposition(p[4], p[5], p[6], frame)
        else:
            result = it.RESULT_UNSUPPORTED
        self._log(
            logging.DEBUG,
            "command %d %s -> result %d %s",
            cmd,
            [round(x, 3) for x in p],
            result,
            reason,
        )
        if reason and result != it.RESULT_ACCEPTED:
            self.send(
                mav.MAVLink_statustext_message(mav.MAV_SEVERITY_WARNING, reason[:50].encode())
            )
        self._ack(msg, cmd, result)
        self.flush_events()

    def _reposition(self, lat: float, lon: float, alt: float, frame: int | None) -> int:
        if not all(math.isfinite(float(v)) for v in (lat, lon, alt)):
            return it.RESULT_DENIED
        scale = 1e-7 if frame is not None else 1.0
        target = self._global_to_enu(lat * scale, lon * scale, alt, frame)
        return it.RESULT_ACCEPTED if self.ap.goto(target) else it.RESULT_FAILED

    def _set_home(self, p: list[float], frame: int | None) -> int:
        """DO_SET_HOME: p1 = 1 here, else p5-p7 (absolute altitude, as ArduPilot reads it)."""
        if _int(p[0]) == 1:
            self.ap.home_m = self.ap.pos_m.copy()
        else:
            scale = 1e-7 if frame is not None else 1.0
            lat, lon, alt = p[4] * scale, p[5] * scale, p[6]
            if not all(math.isfinite(float(x)) for x in (lat, lon, alt)):
                return it.RESULT_DENIED
            self.ap.home_m = self._global_to_enu(lat, lon, alt, it.FRAME_GLOBAL)
        self.send(self.build(mav.MAVLINK_MSG_ID_HOME_POSITION))
        return it.RESULT_ACCEPTED

    def _global_to_enu(self, lat: float, lon: float, alt: float, frame: int | None) -> np.ndarray:
        enu = lla_to_enu([lat, lon, self.origin.alt_m], self.origin)
        home_up = 0.0 if self.ap.home_m is None else float(self.ap.home_m[2])
        up = alt - self.origin.alt_m if frame in it.ABSOLUTE_FRAMES else home_up + alt
        return np.array([enu[0], enu[1], up])

    def _on_set_position_target_global_int(self, msg: mav.MAVLink_message) -> None:
        if msg.type_mask & 0b111 == 0b111 or not math.isfinite(msg.alt):
            return  # position ignored: velocity targets are not simulated
        target = self._global_to_enu(
            msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt, msg.coordinate_frame
        )
        self.ap.goto(target)

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if self.build(msg_id) is None and msg_id != mav.MAVLINK_MSG_ID_HEARTBEAT:
            return it.RESULT_UNSUPPORTED
        if interval_us < 0:
            self.intervals[msg_id] = 0.0
        elif interval_us == 0:
            self.intervals[msg_id] = self.defaults.get(msg_id, 1.0)
        else:
            self.intervals[msg_id] = float(interval_us) * 1e-6
        self.next_due[msg_id] = 0.0
        return it.RESULT_ACCEPTED

    def _on_set_mode(self, msg: mav.MAVLink_message) -> None:
        ok = msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and self.ap.set_mode(
            int(msg.custom_mode), self.sim_time()
        )
        self._ack(msg, mav.MAVLINK_MSG_ID_SET_MODE, it.RESULT_ACCEPTED if ok else it.RESULT_DENIED)
        self.flush_events()

    def _on_mission_set_current(self, msg: mav.MAVLink_message) -> None:
        self.ap.set_current(int(msg.seq), self.sim_time())
        self.send_mission_current(force=True)
        self.flush_events()

    def _on_param_request_list(self, msg: mav.MAVLink_message) -> None:
        for name in self.params.names():
            self.send(self.param_value(name))

    def _on_param_request_read(self, msg: mav.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            spec = self.params.by_index(int(msg.param_index))
            name = spec.name if spec is not None else ""
        if name in self.params:
            self.send(self.param_value(name))

    def _on_param_set(self, msg: mav.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if math.isfinite(msg.param_value) and self.params.set(name, float(msg.param_value)):
            self._log(logging.INFO, "param %s = %g", name, self.params[name])
            self.send(self.param_value(name))

    def _on_timesync(self, msg: mav.MAVLink_message) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.wall_time() * 1e9)
            self.send(mav.MAVLink_timesync_message(now_ns, msg.ts1))

    def param_value(self, name: str) -> mav.MAVLink_message:
        return mav.MAVLink_param_value_message(
            name.encode(),
            self.params[name],
            self.params.ptype(name),
            len(self.params),
            self.params.index(name),
        )

    # ================================================================ outbound
    def flush_events(self) -> None:
        for ev in self.ap.drain_events():
            if isinstance(ev, ItemReached):
                self._log(logging.INFO, "reached item %d", ev.seq)
                self.send(mav.MAVLink_mission_item_reached_message(ev.seq))
            elif isinstance(ev, ModeChanged):
                self._log(logging.INFO, "mode %s (%s)", ev.mode.name, ev.reason)
                self.send(self.heartbeat())
            elif isinstance(ev, ArmedChanged):
                self._log(logging.INFO, "%s (%s)", "ARMED" if ev.armed else "DISARMED", ev.reason)
                self.send(self.heartbeat())
            elif isinstance(ev, Text):
                self._log(logging.INFO, "%s", ev.text)
                self.send(mav.MAVLink_statustext_message(ev.severity, ev.text[:50].encode()))
            elif isinstance(ev, FenceBreached):
                self._log(logging.WARNING, "FENCE BREACH type %d", ev.breach_type)
                self.send(self.build(mav.MAVLINK_MSG_ID_FENCE_STATUS))
        self.send_mission_current()
        self.store.mission_busy = self.ap.running

    def send_mission_current(self, force: bool = False) -> None:
        key = (self.ap.current_seq, self.ap.mission_total(), self.ap.mission_state)
        if force or key != self._last_current:
            self._last_current = key
            self.send(self.build(mav.MAVLINK_MSG_ID_MISSION_CURRENT))

    def tick_telemetry(self, now_wall: float) -> None:
        """Send whatever stream is due (called by the runner every few wall milliseconds)."""
        now_sim = self.sim_time()
        for out in self.store.on_timer(now_wall):
            self.send(out)
        if self.endpoint.down:
            return
        if now_wall >= self.next_heartbeat:
            self.next_heartbeat = now_wall + 1.0
            self.send(self.heartbeat())
        for msg_id, interval in self.intervals.items():
            now = now_sim if msg_id in SIM_CLOCK_STREAMS else now_wall
            if interval <= 0.0 or now < self.next_due.get(msg_id, -math.inf):
                continue
            self.next_due[msg_id] = now + interval
            out = self.build(msg_id)
            if out is not None:
                self.send(out)

    def heartbeat(self) -> mav.MAVLink_message:
        return telemetry.heartbeat(self)

    def autopilot_version(self) -> mav.MAVLink_message:
        return telemetry.autopilot_version(self)

    def home_item(self) -> it.MissionItem:
        """What a download returns at seq 0: the real home, absolute altitude (ArduPilot)."""
        return telemetry.home_item(self)

    def build(self, msg_id: int) -> mav.MAVLink_message | None:
        return telemetry.build(self, msg_id)


def _int(x: float) -> int:
    """A command parameter as an integer; NaN, infinities and absurd values become -1."""
    return int(x) if math.isfinite(x) and abs(x) < 2**31 else -1


def _param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).rstrip("\x00")
