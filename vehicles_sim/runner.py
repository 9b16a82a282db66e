"""In-process API of the simulator: one shared clock, one vectorised physics step, N endpoints.

    from vehicles_sim.runner import SimConfig, SimVehicleSpec, Simulation
    sim = Simulation(SimConfig(47.39, 8.54, 488.0, [SimVehicleSpec(1, (0.0, 0.0, 0.0))]))
    await sim.start(); sim.ports  # {sysid: udp port on 127.0.0.1}
    ...; await sim.stop()

Time: the simulated clock advances ``speedup`` times faster than the wall clock, in fixed
physics steps of ``physics_dt_s`` (all vehicles in one numpy call per step). In ``lockstep``
mode nothing advances by itself: tests call :meth:`Simulation.step` or
:meth:`Simulation.advance`. Telemetry rates, heartbeats and mission-protocol timeouts are in
wall-clock time in every mode (see ``vehicle.py``), so a fast simulation does not flood a
ground station and does not time out its transfers. If the host cannot keep up, simulated time
falls behind ``speedup`` x wall time rather than skipping physics (``bench/sim.py`` measures it).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, replace

import numpy as np

from . import model
from .autopilot import Autopilot
from .codec import SimSigning
from .endpoint import Impairment, VehicleEndpoint
from .geo import GeoOrigin, enu_to_lla
from .mission_store import MissionStore
from .params import FENCE_ACTIONS, Params, default_specs
from .personality import PERSONALITIES
from .vehicle import Kinematics, SimVehicle

log = logging.getLogger("vehicles_sim")

TELEMETRY_TICK_S = 0.02
PHYSICS_BUDGET_S = 0.02


@dataclass
class SimVehicleSpec:
    sysid: int
    start_enu_m: tuple[float, float, float]
    name: str = ""
    speed_max_mps: float = 15.0
    turn_radius_m: float = 15.0
    climb_rate_mps: float = 5.0
    descent_rate_mps: float = 3.0


@dataclass
class SimConfig:
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    vehicles: list[SimVehicleSpec]
    gcs_host: str = "127.0.0.1"
    gcs_port: int = 14550  # 0: no fixed ground station, answer peers only
    base_port: int = 0  # 0: ephemeral ports; else vehicle i (0-based) binds base_port + i
    speedup: float = 1.0
    telemetry_hz: float = 10.0
    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    seed: int = 0
    fence_action: str = "report"
    home_placeholder: bool = True  # (a PX4 personality never has one)
    legacy_requests: bool = False
    autopilot: str = "ardupilot"  # or "px4": what the vehicles say they are (personality.py)
    # Additions beyond the first published API (all optional).
    lockstep: bool = False
    physics_dt_s: float = 0.1
    wind_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.0
    bind_host: str = "127.0.0.1"
    rerequest_s: float = 0.5
    stall_timeout_s: float = 8.0
    accel_mps2: float = 2.5
    ardupilot_frames: bool = False  # downloads map 5->0, 6->3, 11->10, frame 2 -> 0 (ArduCopter)
    rerequest_on_duplicate: bool = True  # a resent item we hold: ask for the next again (PX4)
    signing_key: bytes | None = None  # MAVLink 2 signing: sign all, drop unsigned (see codec.py)
    signing_require: bool = True  # False: accept unsigned frames too (counted)


class Simulation:
    """Simulated vehicles sharing one clock and one event loop."""

    def __init__(self, cfg: SimConfig) -> None:
        sysids = [v.sysid for v in cfg.vehicles]
        if len(set(sysids)) != len(sysids) or not all(1 <= s <= 254 for s in sysids):
            bad = sorted({s for s in sysids if sysids.count(s) > 1 or not 1 <= s <= 254})
            raise ValueError(
                f"vehicle system ids must be unique and in 1..254; offending: {bad[:10]}"
            )
        if cfg.speedup <= 0 or cfg.physics_dt_s <= 0:
            raise ValueError("speedup and physics_dt_s must be positive")
        if cfg.fence_action not in FENCE_ACTIONS:
            raise ValueError(
                f"fence_action must be one of {sorted(FENCE_ACTIONS)}, not {cfg.fence_action!r}"
            )
        self.cfg = cfg
        self.origin = GeoOrigin(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_alt_m)
        specs = cfg.vehicles
        self.fleet = model.make_fleet(
            np.array([s.start_enu_m for s in specs], dtype=float).reshape(-1, 3),
            np.array([s.speed_max_mps for s in specs]),
            np.array([s.turn_radius_m for s in specs]),
            np.array([s.climb_rate_mps for s in specs]),
            np.array([s.descent_rate_mps for s in specs]),
            accel_mps2=np.full(len(specs), cfg.accel_mps2),
        )
        self.wind = model.Wind(cfg.wind_mps, cfg.gust_sigma_mps)
        self.rng = np.random.default_rng(cfg.seed)
        self._sim_t = 0.0
        self._wall0 = 0.0
        self._sim0 = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.vehicles: dict[int, SimVehicle] = {}
        self.ports: dict[int, int] = {}
        self.steps = 0
        self._param_revs: tuple[int, ...] = ()

    # ------------------------------------------------------------------ clock
    @property
    def sim_time_s(self) -> float:
        return self._sim_t

    def _wall(self) -> float:
        return self._loop.time() if self._loop is not None else 0.0

    def _make_vehicle(
        self, i: int, spec: SimVehicleSpec, params: Params | None = None
    ) -> SimVehicle:
        cfg = self.cfg
        params = params or Params(
            default_specs(
                spec.sysid,
                spec.speed_max_mps,
                cfg.fence_action,
                climb_rate_mps=spec.climb_rate_mps,
                descent_rate_mps=spec.descent_rate_mps,
            )
        )
        pos = self.fleet.pos_m[i].copy()
        personality = PERSONALITIES[cfg.autopilot]
        home_placeholder = cfg.home_placeholder and personality.home_placeholder
        ap = Autopilot(self.origin, params, float(self.fleet.ground_m[i]), pos, home_placeholder)
        holder: list[SimVehicle] = []
        store = MissionStore(
            spec.sysid,
            home_item=lambda: holder[0].home_item(),
            home_placeholder=home_placeholder,
            legacy_requests=cfg.legacy_requests,
            rerequest_s=cfg.rerequest_s,
            stall_s=cfg.stall_timeout_s,
            ardupilot_frames=cfg.ardupilot_frames,
            rerequest_on_duplicate=cfg.rerequest_on_duplicate,
        )
        old = self.vehicles.get(spec.sysid)
        if old is not None:
            endpoint = old.endpoint
        else:
            gcs = (cfg.gcs_host, cfg.gcs_port) if cfg.gcs_port else None
            imp = Impairment(cfg.loss, cfg.latency_s, cfg.duplicate, cfg.reorder)
            rng = np.random.default_rng([cfg.seed, spec.sysid])
            signing = (
                None
                if cfg.signing_key is None
                else SimSigning(cfg.signing_key, require=cfg.signing_require)
            )
            endpoint = VehicleEndpoint(
                spec.sysid, gcs, self._dispatch(spec.sysid), imp, rng, signing
            )
        v = SimVehicle(
            i, spec.sysid, spec.name, self.origin, params, ap, store, endpoint,
            lambda: self._sim_t, self._wall, cfg.telemetry_hz, personality,
        )  # fmt: skip
        holder.append(v)
        v.on_reboot = lambda: self.reboot(spec.sysid)
        return v

    def _dispatch(self, sysid: int):  # noqa: ANN202
        def on_message(msg, addr) -> None:  # noqa: ANN001
            self.vehicles[sysid].handle(msg, addr)

        return on_message

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        for i, spec in enumerate(self.cfg.vehicles):
            v = self._make_vehicle(i, spec)
            self.vehicles[spec.sysid] = v
            port = self.cfg.base_port + i if self.cfg.base_port else 0
            self.ports[spec.sysid] = await v.endpoint.open(self.cfg.bind_host, port)
            log.info(
                "%s: sysid %d on udp %s:%d",
                v.name,
                spec.sysid,
                self.cfg.bind_host,
                self.ports[spec.sysid],
            )
        self._refresh_kinematics()
        self._wall0, self._sim0 = self._wall(), self._sim_t
        if not self.cfg.lockstep:
            self._tasks.append(asyncio.create_task(self._physics_loop()))
        self._tasks.append(asyncio.create_task(self._telemetry_loop()))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()
        for v in self.vehicles.values():
            v.endpoint.close()

    async def __aenter__(self) -> Simulation:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # ------------------------------------------------------------------ physics
    def step(self, n: int = 1) -> None:
        """Advance the simulated clock by ``n`` fixed steps (all vehicles at once)."""
        for _ in range(n):
            self._step()

    async def advance(self, seconds: float) -> None:
        """Lockstep: advance ``seconds`` of simulated time, letting the event loop run."""
        n = int(round(seconds / self.cfg.physics_dt_s))
        for k in range(n):
            self._step()
            if k % 10 == 9:
                await asyncio.sleep(0)
        self._refresh_kinematics()

    def _vertical_rates(self, vs: list[SimVehicle]) -> None:
        """The climb and descent rates each vehicle flies are its personality's parameters
        (ArduCopter's WPNAV_SPEED_UP/DN in cm/s, PX4's MPC_Z_VEL_MAX_UP/DN in m/s): a ground
        station that sets them changes how fast it climbs and descends."""
        revs = tuple(v.params.revision for v in vs)
        if revs == self._param_revs:
            return
        self._param_revs = revs
        (up_name, up_unit), (down_name, down_unit) = PERSONALITIES[
            self.cfg.autopilot
        ].vertical_speed_params
        climb = self.fleet.climb_rate_mps.copy()
        descent = self.fleet.descent_rate_mps.copy()
        for v in vs:
            up = v.params.get(up_name, 0.0) * up_unit
            down = v.params.get(down_name, 0.0) * down_unit
            if up > 0.0:
                climb[v.index] = up
            if down > 0.0:
                descent[v.index] = down
        self.fleet = replace(self.fleet, climb_rate_mps=climb, descent_rate_mps=descent)

    def _step(self) -> None:
        vs = list(self.vehicles.values())
        self._vertical_rates(vs)
        fleet, t = self.fleet, self._sim_t
        ground = model.ground_velocity_mps(fleet, self.wind)
        guidance = [v.ap.update(t, fleet.pos_m[v.index], ground[v.index]) for v in vs]
        targets = np.array([g.target_m for g in guidance]).reshape(-1, 3)
        speeds = np.array([g.speed_mps for g in guidance])
        stops = np.array([g.stop for g in guidance], dtype=bool)
        active = np.array([g.active for g in guidance], dtype=bool)
        origins = np.array(
            [g.origin_m if g.origin_m is not None else np.full(3, np.nan) for g in guidance]
        ).reshape(-1, 3)
        climbs = np.array([np.nan if g.climb_mps is None else g.climb_mps for g in guidance])
        cmd = model.pursuit_velocity(fleet, targets, speeds, stops, active, origins, climbs)
        cmd = model.into_wind(cmd, fleet, self.wind)
        brake_s = np.array([np.nan if g.brake_s is None else g.brake_s for g in guidance])
        self.fleet = model.step(
            fleet,
            model.Commands(cmd, brake_s=brake_s if np.isfinite(brake_s).any() else None),
            self.cfg.physics_dt_s,
            self.wind,
            self.rng,
        )
        self._sim_t = t + self.cfg.physics_dt_s
        self.steps += 1
        for v in vs:
            if v.ap.events:
                v.flush_events()

    async def _physics_loop(self) -> None:
        dt, speedup = self.cfg.physics_dt_s, self.cfg.speedup
        tick = max(0.002, min(0.05, dt / speedup))
        while True:
            target = self._sim0 + (self._wall() - self._wall0) * speedup
            # Catch up, but never hold the loop longer than PHYSICS_BUDGET_S: telemetry and
            # protocol answers are wall-clock bound and must not starve when physics lags.
            budget_end = time.perf_counter() + PHYSICS_BUDGET_S
            behind = False
            while self._sim_t + dt <= target + 1e-9:
                if time.perf_counter() > budget_end:
                    behind = True
                    break
                self._step()
            await asyncio.sleep(0 if behind else tick)

    def _refresh_kinematics(self) -> None:
        fleet = self.fleet
        lla = enu_to_lla(fleet.pos_m, self.origin).reshape(-1, 3)
        ground = model.ground_velocity_mps(fleet, self.wind)  # as GLOBAL_POSITION_INT has it
        for v in self.vehicles.values():
            i = v.index
            v.kin = Kinematics(fleet.pos_m[i], ground[i], float(fleet.yaw_rad[i]), lla[i])

    async def _telemetry_loop(self) -> None:
        while True:
            self._refresh_kinematics()
            now = self._wall()
            for v in self.vehicles.values():
                v.tick_telemetry(now)
                if v.store.drain_changes():  # changes arrive with messages; this is a guard
                    v.apply_store_changes()
            await asyncio.sleep(TELEMETRY_TICK_S)

    # ------------------------------------------------------------------ control
    def snapshot(self) -> dict[int, dict[str, object]]:
        out: dict[int, dict[str, object]] = {}
        for sysid, v in self.vehicles.items():
            i = v.index
            out[sysid] = {
                "name": v.name,
                "port": self.ports.get(sysid),
                "position_enu_m": tuple(float(x) for x in self.fleet.pos_m[i]),
                "velocity_enu_mps": tuple(float(x) for x in self.fleet.vel_mps[i]),
                "yaw_deg": float(np.degrees(self.fleet.yaw_rad[i])),
                "mode": v.ap.mode.name,
                "armed": v.ap.armed,
                "landed": v.ap.landed,
                "current_seq": v.ap.current_seq,
                "mission_state": v.ap.mission_state,
                "mission_count": len(v.store.items()),
                "fence_count": len(v.store.items(1)),
                "fence_breached": v.ap.breached,
                "breach_count": v.ap.breach_count,
                "speed_setpoint_mps": v.ap.speed_mps,
                "link_down": v.endpoint.down,
                "bad_frames": v.endpoint.bad_frames,
                "other_target": v.counters["other_target"],
            }
        return out

    def set_link_down(self, sysid: int, down: bool) -> None:
        """Stop (or resume) all traffic of one vehicle; it keeps flying."""
        self.vehicles[sysid].endpoint.down = bool(down)
        log.info("%s: link %s", self.vehicles[sysid].name, "DOWN" if down else "up")

    def set_impairment(
        self,
        sysid: int,
        loss: float = 0.0,
        latency_s: float = 0.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
    ) -> None:
        """Change one vehicle's link impairment while running (both directions)."""
        self.vehicles[sysid].endpoint.impairment = Impairment(loss, latency_s, duplicate, reorder)

    def reboot(self, sysid: int) -> None:
        """Reset one vehicle as a reboot would: on the ground, disarmed, no mission; params kept."""
        old = self.vehicles[sysid]
        i = old.index
        pos = self.fleet.pos_m.copy()
        vel = self.fleet.vel_mps.copy()
        pos[i, 2] = self.fleet.ground_m[i]
        vel[i] = 0.0
        self.fleet = replace(self.fleet, pos_m=pos, vel_mps=vel)
        v = self._make_vehicle(i, self.cfg.vehicles[i], params=old.params)
        v.endpoint.reset_codec()
        self.vehicles[sysid] = v
        self._refresh_kinematics()
        log.info("%s: rebooted", v.name)
