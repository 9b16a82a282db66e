"""A virtual-time lossy link between a GCS protocol machine and a scripted vehicle: encoded MAVLink
frames with seeded loss, duplication and random latency, no sockets and no clock. Shared by the
transfer tests and the cross-check against the simulator's mission store (not a test file)."""

from __future__ import annotations

import heapq
import random
from typing import Any

from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.protocol import Done, Failed, Send

VEHICLE = 1
"""System id of the scripted vehicle."""


class Link:
    """Virtual-time loop: machine <-> vehicle with loss, duplication and random latency."""

    def __init__(
        self,
        rng: random.Random,
        loss: float = 0.0,
        dup: float = 0.0,
        latency_s: tuple[float, float] = (0.002, 0.05),
    ) -> None:
        self.rng = rng
        self.loss = loss
        self.dup = dup
        self.latency_s = latency_s
        self.gcs_codec = Codec()  # 255/190
        self.veh_codec: Any = Codec(VEHICLE, 1)
        self.queue: list[tuple[float, int, str, bytes]] = []
        self.order = 0
        self.sent_by_gcs: list[Any] = []

    def _post(self, now: float, dest: str, data: bytes) -> None:
        if self.rng.random() < self.loss:
            return
        copies = 2 if self.rng.random() < self.dup else 1
        for _ in range(copies):
            self.order += 1
            heapq.heappush(
                self.queue, (now + self.rng.uniform(*self.latency_s), self.order, dest, data)
            )

    def run(self, machine: Any, vehicle: Any, *, limit_s: float = 600.0) -> tuple[Any, float]:
        now = 0.0
        result = None
        events = machine.start(now)
        while True:
            for ev in events:
                if isinstance(ev, Send):
                    self.sent_by_gcs.append(ev.message)
                    self._post(now, "veh", self.gcs_codec.encode(ev.message))
                elif isinstance(ev, (Done, Failed)):
                    result = ev
            events = []
            if machine.finished:
                return result, now
            times = [t for t in (machine.deadline(), vehicle.deadline()) if t is not None]
            if self.queue:
                times.append(self.queue[0][0])
            assert times, "deadlock: nothing scheduled"
            # a peer whose deadline stays put after on_timer (float rounding of t + dt - t)
            # must not freeze virtual time
            now = max(now + 1e-6, min(times))
            assert now < limit_s, "machine never finished"
            while self.queue and self.queue[0][0] <= now:
                _, _, dest, data = heapq.heappop(self.queue)
                if dest == "veh":
                    for m in self.veh_codec.decode(data):
                        for r in vehicle.receive(m, now):
                            self._post(now, "gcs", self.veh_codec.encode(r))
                else:
                    for m in self.gcs_codec.decode(data):
                        events += machine.receive(m, now)
            d = vehicle.deadline()
            if d is not None and now >= d:
                for r in vehicle.on_timer(now):
                    self._post(now, "gcs", self.veh_codec.encode(r))
            d = machine.deadline()
            if d is not None and now >= d:
                events += machine.on_timer(now)
