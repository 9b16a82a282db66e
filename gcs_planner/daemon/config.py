"""The daemon's configuration and the events its orchestrator handles one at a time."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.api import DEFAULT_API_PORT
from gcs_planner.daemon.events import EventKind, EventSource
from gcs_planner.daemon.link import DEFAULT_UDP_LISTEN
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

__all__ = ["DaemonConfig", "DaemonEvent", "EventKind", "EventSource"]


@dataclass
class DaemonConfig:
    links: list[str] = field(default_factory=lambda: [DEFAULT_UDP_LISTEN])
    launch: bool = False
    api_port: int | None = DEFAULT_API_PORT  # None: no control API
    state_dir: Path = field(default_factory=jn.default_state_dir)
    token: str | None = None
    token_file: Path | None = None
    wait_vehicles_s: float = 60.0
    time_scale: float = 1.0  # mission seconds per wall second when no vehicle clock is heard
    planner: str = "process"  # or "thread"
    exit_when_done: bool = False
    upload_attempts: int = 3
    streams_hz: dict[int, float] | None = None
    fresh: bool = False  # ignore the journal
    hold_mode: str | None = None  # a mode name (e.g. "LOITER"); None: the autopilot's hold
    lost_after_s: float = 5.0
    replan_lead_s: float = 1.0  # wall seconds a replan is expected to take (grows with experience)
    replan_hold: bool = True  # affected vehicles hold (BRAKE) while their new paths are planned
    # split legs steeper than this (sync.densify_slopes) for autopilots that climb to the next
    # altitude first instead of along the leg; ArduCopter and vehicles_sim track the 3-D leg
    max_leg_climb_m: float | None = None
    # to predict where a braking vehicle stops, where its autopilot has no hold model of its own
    # (autopilots: ArduPilot's BRAKE has one)
    brake_decel_mps2: float = 2.5
    arrival_control_s: float | None = 2.0  # mission-time period of the speed trim (None: off)
    plan: Plan | None = None  # a precomputed plan (tests, benchmarks)
    planner_memory_limit_bytes: int | None = 4 << 30  # RLIMIT_AS of a planner worker process
    planner_time_limit_s: float = 300.0  # a plan or replan taking longer is a failure
    ray: str | None = None  # plan on this Ray cluster ("local": here), local worker as fallback
    ray_connect_timeout_s: float = 30.0  # a job waits this long after start for the cluster
    # MAVLink 2 signing (mavlink/signing.py): the team's 32-byte key, never logged or shown
    signing_key: bytes | None = field(default=None, repr=False)
    signing_keys: dict[int, bytes] = field(default_factory=dict, repr=False)  # per sysid
    signing_require: bool = True  # drop unsigned frames (False: accept and count them)
    signing_provision: bool = False  # send SETUP_SIGNING to unsigned vehicles on TCP links
    forward: list[str] = field(default_factory=list)  # udpout:HOST:PORT watchers (forward.py)
    landed_near_goal_m: float = 15.0  # disarmed on the ground this close to its goal: arrived
    # before a launch, set each vehicle's climb/descent limits in missions to the mission's rates
    # (False: keep the autopilot's own, read and planned with: --keep-vehicle-rates)
    set_vertical_rates: bool = True


@dataclass
class DaemonEvent:
    kind: EventKind  # a str from the journal is converted (an unknown one is a ValueError)
    zone: NoFlyZone | None = None
    sysid: int | None = None
    source: EventSource = EventSource.API
    raised_wall_s: float = field(default_factory=time.monotonic)
    at_s: float | None = None  # mission time it was raised
    done: asyncio.Future[dict[str, Any]] | None = None
    id: str | None = None  # accepted through the API (GET /events/{id}); journalled while pending

    def __post_init__(self) -> None:
        self.kind = EventKind(self.kind)
        self.source = EventSource(self.source)
