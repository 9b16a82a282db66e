"""supervisor.hold: the stopping-point bound, hold confirmation, and the replan's resume sequence
property-tested in virtual time with a virtual vehicle behind a link that loses, delays,
duplicates and reorders both ways."""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.supervisor.hold import (
    ResumeGate,
    Sample,
    Step,
    StopLimits,
    braking_distance_m,
    hold_confirmed,
    stop_bound,
    stop_error,
)

LIM = StopLimits(decel_mps2=2.5, speed_max_mps=12.0, stopped_mps=0.3, lateral_m=1.0)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    n2 = float(d @ d)
    t = 0.0 if n2 < 1e-12 else min(1.0, max(0.0, float((p - a) @ d) / n2))
    return float(np.linalg.norm(a + t * d - p))


def test_hold_is_confirmed_only_by_the_hold_mode_and_near_zero_speed() -> None:
    p = np.array([0.0, 0.0, 30.0])
    assert hold_confirmed(Sample(1.0, p, np.array([0.1, 0.1, 0.0]), True), LIM)
    assert not hold_confirmed(Sample(1.0, p, np.array([0.1, 0.1, 0.0]), False), LIM)  # AUTO
    assert not hold_confirmed(Sample(1.0, p, np.array([2.0, 0.0, 0.0]), True), LIM)  # braking


def test_stop_bound_seen_holding_is_the_braking_line() -> None:
    p, v = np.array([10.0, 0.0, 30.0]), np.array([0.0, 10.0, 0.0])
    b = stop_bound(Sample(0.0, p, v, True), LIM)
    assert np.allclose(b.point_m, p + np.array([0.0, 20.0, 0.0]))  # 10^2 / (2 * 2.5)
    assert b.radius_m == LIM.lateral_m
    nb = stop_bound(Sample(0.0, p, v, False), LIM, lag_s=0.5)
    assert np.allclose(nb.point_m, p + np.array([0.0, 25.0, 0.0]))
    assert nb.radius_m == pytest.approx(12.0 * 0.5 + 144.0 / 5.0 + 1.0)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    speed=st.floats(0.0, 12.0),
    heading=st.floats(0.0, 2 * math.pi),
    lag=st.floats(0.0, 2.0),
    decel_factor=st.floats(1.0, 2.0),
    turn_rate=st.floats(-0.5, 0.5),
    speed_rate=st.floats(-2.5, 2.5),
    response=st.sampled_from([0.0, 1.5]),
    lead=st.floats(0.0, 1.0),
)
def test_a_vehicle_comes_to_rest_within_its_bound(
    speed: float,
    heading: float,
    lag: float,
    decel_factor: float,
    turn_rate: float,
    speed_rate: float,
    response: float,
    lead: float,
) -> None:
    """Flying on for ``lag`` (turning, speeding up or slowing within its limits), then for its
    hold's response, then braking at no less than the declared deceleration: it rests inside
    the bound the GCS computed (whatever lead the plan's start has)."""
    lim = StopLimits(2.5, 12.0, 0.3, 1.0, response_s=response)
    p = np.array([0.0, 0.0, 40.0])
    v = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
    b = stop_bound(Sample(0.0, p, v, False), lim, lag_s=lag, lead_s=lead)
    dt, t, h, s = 0.01, 0.0, heading, speed
    q = p.copy()
    while t < lag:
        h += turn_rate * dt
        s = min(LIM.speed_max_mps, max(0.0, s + speed_rate * dt))
        q = q + s * dt * np.array([math.cos(h), math.sin(h), 0.0])
        t += dt
    q = q + s * response * np.array([math.cos(h), math.sin(h), 0.0])
    decel = LIM.decel_mps2 * decel_factor
    while s > 0.0:
        s_new = max(0.0, s - decel * dt)
        q = q + 0.5 * (s + s_new) * dt * np.array([math.cos(h), math.sin(h), 0.0])
        s = s_new
    assert _seg_dist(q, b.from_m, b.point_m) <= b.radius_m + 1e-6


def _clear(obstacles: list[tuple[np.ndarray, float]]):  # noqa: ANN202
    def ok(a: np.ndarray, b: np.ndarray, extra_m: float) -> bool:
        return all(_seg_dist(c, a, b) >= r + extra_m for c, r in obstacles)

    return ok


def test_the_gate_waits_for_a_verified_mission_and_ignores_stale_samples() -> None:
    path = np.array([[0.0, 0, 30], [0, 20, 30], [0, 60, 30], [40, 100, 30]])
    gate = ResumeGate(LIM, _clear([]))
    gate.observe(Sample(5.0, np.array([0.0, 19.0, 30.0]), np.zeros(3), True))
    assert gate.step().step is Step.WAIT  # nothing verified on board yet
    gate.verified(path, 1)
    gate.observe(Sample(4.0, np.array([0.0, 0.0, 30.0]), np.array([0, 10.0, 0]), False))  # late
    d = gate.step()
    assert d.step is Step.SET_CURRENT and d.first_index == 1 and d.confirmed
    assert np.allclose(d.leg_m[0], [0.0, 19.0, 30.0])
    gate.current_confirmed(1)
    assert gate.step().step is Step.RESUME


def test_the_gate_refuses_a_connecting_leg_it_cannot_clear() -> None:
    path = np.array([[0.0, 0, 30], [0, 20, 30], [0, 60, 30]])
    wall = [(np.array([0.0, 25.0, 30.0]), 3.0), (np.array([0.0, 45.0, 30.0]), 3.0)]
    gate = ResumeGate(LIM, _clear(wall))
    gate.verified(path, 1)
    gate.observe(Sample(1.0, np.array([0.0, 18.0, 30.0]), np.zeros(3), True))
    d = gate.step()  # the planned start, 2 m ahead, is clear
    assert d.step is Step.SET_CURRENT and d.first_index == 1
    gate = ResumeGate(LIM, _clear(wall))
    gate.verified(path, 1)
    # it came to rest between two obstacles: neither the next vertex nor the one before
    gate.observe(Sample(1.0, np.array([0.0, 30.0, 30.0]), np.zeros(3), True))
    d = gate.step()
    assert d.step is Step.REFUSE and "no clear leg" in d.reason and gate.refused
    assert not gate.checked_legs


def test_the_gate_rejoins_further_on_when_the_next_vertices_are_blocked() -> None:
    path = np.array([[0.0, 0, 30], [0, 20, 30], [0, 60, 30], [30, 60, 30]])
    # at rest at (0, 30): the vertex ahead (0, 60) and the one behind (0, 20) are both walled
    # off; the straight leg to (30, 60) is clear, and is the one taken
    wall = [(np.array([0.0, 25.0, 30.0]), 3.0), (np.array([0.0, 45.0, 30.0]), 3.0)]
    gate = ResumeGate(LIM, _clear(wall))
    gate.verified(path, 1)
    gate.observe(Sample(1.0, np.array([0.0, 30.0, 30.0]), np.zeros(3), True))
    d = gate.step()
    assert d.step is Step.SET_CURRENT and d.first_index == 3 and d.confirmed
    assert all(_seg_dist(c, *d.leg_m) >= r for c, r in wall)


def test_a_braking_vehicle_resumes_only_onto_the_stop_ahead_of_its_braking_distance() -> None:
    path = np.array([[0.0, 0, 30], [0, 30, 30], [30, 60, 30]])
    gate = ResumeGate(LIM, _clear([]))
    gate.verified(path, 1)
    gate.observe(Sample(1.0, np.array([0.0, 5.0, 30.0]), np.array([0, 10.0, 0]), True))
    d = gate.step()  # 20 m to stop, 25 m to the planned start: straight on
    assert d.step is Step.SET_CURRENT and d.first_index == 1 and not d.confirmed
    gate.observe(Sample(1.2, np.array([0.0, 15.0, 30.0]), np.array([0, 12.0, 0]), True))
    assert gate.step().step is Step.WAIT  # 28.8 m to stop, 15 m to it: it would turn back


@pytest.mark.parametrize("late_s", [0.0, 0.25, 0.5])
def test_a_vehicle_first_seen_braking_within_the_lead_resumes_straight_on(late_s: float) -> None:
    """The plan starts ``lead_s`` of its speed past the expected stop: a vehicle whose first
    sample in the hold comes up to that late (still at full speed: the hold's response) is
    resumed onto it at once; later than that, the gate waits for its stop."""
    lim = StopLimits(5.0, 12.0, 0.3, 1.0, response_s=1.5)
    p0, v = np.array([0.0, 0.0, 30.0]), np.array([0.0, 8.0, 0.0])
    lag_s, lead_s = 0.2, 0.5
    b = stop_bound(Sample(0.0, p0, v, False), lim, lag_s=lag_s, lead_s=lead_s)
    path = np.array([p0, b.point_m, b.point_m + np.array([30.0, 30.0, 0.0])])

    def first(late: float) -> Step:
        gate = ResumeGate(lim, _clear([]))
        gate.verified(path, 1)
        gate.observe(Sample(lag_s + late, p0 + v * (lag_s + late), v, True))
        return gate.step().step

    assert first(late_s) is Step.SET_CURRENT
    assert first(lead_s + 0.1) is Step.WAIT  # its stop lies past the start: no turn back


def test_stop_error_is_measured_along_and_off_the_braking_line() -> None:
    p, v = np.array([0.0, 0.0, 30.0]), np.array([0.0, 10.0, 0.0])
    b = stop_bound(Sample(0.0, p, v, True), LIM)  # 20 m ahead
    assert stop_error(b, np.array([0.0, 23.0, 30.0])) == pytest.approx((3.0, 0.0))
    assert stop_error(b, np.array([2.0, 15.0, 30.0])) == pytest.approx((-5.0, 2.0))


# -- the sequence in virtual time -----------------------------------------------------------


@dataclass
class Link:
    """One direction: loss, a base delay with jitter (reordering), duplicates."""

    rng: random.Random
    loss: float
    delay_s: float
    jitter_s: float
    dup: float
    q: list[tuple[float, int, object]] = field(default_factory=list)
    n: int = 0

    def send(self, now: float, msg: object) -> None:
        copies = 2 if self.rng.random() < self.dup else 1
        for _ in range(copies):
            if self.rng.random() < self.loss:
                continue
            self.n += 1
            at = now + self.delay_s + self.rng.random() * self.jitter_s
            heapq.heappush(self.q, (at, self.n, msg))

    def due(self, now: float) -> list[object]:
        out = []
        while self.q and self.q[0][0] <= now:
            out.append(heapq.heappop(self.q)[2])
        return out


@dataclass
class VirtualVehicle:
    """A copter in AUTO (turns at most v/R when moving, accelerates straight when hovering) or
    HOLD (brakes along its velocity at ``decel``, then holds); it stores missions it is sent."""

    p: np.ndarray
    v: np.ndarray
    decel: float
    path: np.ndarray
    target: int = 1
    mode: str = "AUTO"
    mission: int = 0  # id of the mission stored
    cruise: float = 10.0
    turn_radius: float = 10.0
    auto_entries: list[tuple[float, int, int, np.ndarray, np.ndarray]] = field(default_factory=list)

    def command(self, now: float, cmd: tuple) -> tuple:
        kind = cmd[0]
        if kind == "hold":
            self.mode = "HOLD"
        elif kind == "upload":
            self.mission, self.path = cmd[1], cmd[2]
        elif kind == "current":
            self.target = cmd[1]
            if self.mode == "AUTO":  # a late set-current while flying: a new leg from here
                self.auto_entries.append(
                    (now, self.mission, self.target, self.p.copy(), self.v.copy())
                )
        elif kind == "auto" and self.mode != "AUTO":
            self.mode = "AUTO"
            self.auto_entries.append((now, self.mission, self.target, self.p.copy(), self.v.copy()))
        return ("ack", *cmd[:2])

    def step(self, dt: float) -> None:
        speed = float(np.linalg.norm(self.v))
        if self.mode == "HOLD":
            new = max(0.0, speed - self.decel * dt)
            self.v = self.v * (new / speed) if speed > 1e-9 else np.zeros(3)
        else:
            d = self.path[self.target] - self.p
            dist = float(np.linalg.norm(d))
            if dist < 1.0 and self.target < len(self.path) - 1:
                self.target += 1
                d = self.path[self.target] - self.p
                dist = float(np.linalg.norm(d))
            want = d / dist * min(self.cruise, dist) if dist > 1e-6 else np.zeros(3)
            if speed > 0.5:  # moving: turn and change speed within limits
                h = math.atan2(self.v[1], self.v[0])
                hw = math.atan2(want[1], want[0])
                err = (hw - h + math.pi) % (2 * math.pi) - math.pi
                turn = speed / self.turn_radius * dt
                h += max(-turn, min(turn, err))
                sw = float(np.linalg.norm(want)) * max(0.0, min(1.0, 1.5 * math.cos(err) + 0.5))
                s = speed + max(-2.5 * dt, min(2.5 * dt, sw - speed))
                self.v = s * np.array([math.cos(h), math.sin(h), 0.0])
            else:
                dv = want - self.v
                n = float(np.linalg.norm(dv))
                self.v = self.v + (dv if n <= 2.5 * dt else dv / n * 2.5 * dt)
        self.p = self.p + self.v * dt


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 10_000),
    loss=st.floats(0.0, 0.4),
    delay=st.floats(0.0, 0.3),
    jitter=st.floats(0.0, 0.5),
    dup=st.floats(0.0, 0.3),
    planning_s=st.floats(0.1, 4.0),
    turn_deg=st.floats(-120.0, 120.0),
    lag_s=st.floats(0.0, 1.5),
    corner=st.booleans(),
)
def test_the_replan_sequence_is_safe_under_loss_delay_duplication_and_reordering(
    seed: int,
    loss: float,
    delay: float,
    jitter: float,
    dup: float,
    planning_s: float,
    turn_deg: float,
    lag_s: float,
    corner: bool,
) -> None:
    """Never AUTO on an unverified mission; never a first waypoint behind a moving vehicle; from
    the moment it is back in AUTO until it reaches the waypoint it was sent to, it flies the
    connecting leg the gate checked (within the lateral tolerance) and never meets an obstacle."""
    rng = random.Random(seed)
    up = Link(rng, loss, delay, jitter, dup)
    down = Link(rng, loss, delay, jitter, dup)
    # with ``corner`` the old path turns right just ahead: the vehicle turns on while its hold
    # is on the way, so it brakes along a line turned from the one the plan predicted
    old = (
        np.array([[0.0, -200, 30], [0, 4, 30], [150, 80, 30]])
        if corner
        else np.array([[0.0, -200, 30], [0, 300, 30]])
    )
    veh = VirtualVehicle(
        np.array([0.0, 0, 30]), np.array([0.0, 10, 0]), 2.5 * rng.uniform(1, 1.6), old
    )
    # what the GCS knows at the event: a sample ``delay`` old; the plan from its bound, with a
    # guessed lag that the link (lost or late holds) may well exceed: it may stop past the start
    event = Sample(0.0, veh.p - veh.v * delay, veh.v.copy(), False)
    bound = stop_bound(event, LIM, lag_s=lag_s)
    a = math.radians(90.0 + turn_deg)
    heading = np.array([math.cos(a), math.sin(a), 0.0])
    new = np.vstack(
        [bound.from_m, bound.point_m, bound.point_m + 20 * heading, bound.point_m + 80 * heading]
    )
    obstacles = []
    while len(obstacles) < 6:  # obstacles off the planned legs, anywhere else
        c = np.array([rng.uniform(-60, 60), rng.uniform(-20, 120), 30.0])
        r = rng.uniform(2.0, 6.0)
        if all(_seg_dist(c, new[i], new[i + 1]) > r + 3.0 for i in range(1, len(new) - 1)):
            obstacles.append((c, r))
    gate = ResumeGate(LIM, _clear(obstacles))
    dt, t = 0.05, 0.0
    sent: dict[str, float] = {}
    acked: set[str] = set()
    verified = False
    resumed_at = None
    traj: list[tuple[float, np.ndarray]] = []
    while t < 40.0:
        # ground station: hold until acked, upload after planning (and the hold) until acked,
        # then what the gate says, each resent every 0.4 s until acked
        want: list[tuple] = [("hold",)]
        if t >= planning_s and "hold" in acked:
            want.append(("upload", 7, new))
        if verified:
            d = gate.step()
            if d.step is Step.SET_CURRENT:
                want.append(("current", d.first_index))
            elif d.step is Step.RESUME and resumed_at is None:
                want.append(("auto",))
            elif d.step is Step.REFUSE:
                break
        for cmd in want:
            key = cmd[0] if cmd[0] != "current" else f"current {cmd[1]}"
            if key not in acked and t - sent.get(key, -1.0) >= 0.4:
                sent[key] = t
                up.send(t, cmd)
        if resumed_at is None and veh.mode == "AUTO" and veh.mission == 7:
            resumed_at = t  # (its ACK may yet be lost: the vehicle is what counts)
        for cmd in up.due(t):
            down.send(t, veh.command(t, cmd))  # type: ignore[arg-type]
        if round(t / dt) % 4 == 0:  # 5 Hz telemetry, with the current item (MISSION_CURRENT)
            sample = Sample(t, veh.p.copy(), veh.v.copy(), veh.mode == "HOLD")
            down.send(t, (sample, veh.target if veh.mission == 7 else -1))
        for msg in down.due(t):
            if isinstance(msg[0], Sample):  # type: ignore[index]
                sample, current = msg  # type: ignore[misc]
                newest = gate.latest is None or sample.t_s >= gate.latest.t_s
                gate.observe(sample)
                if newest and verified and current >= 0:
                    gate.current_confirmed(current)
                continue
            kind = msg[1]  # type: ignore[index]
            if kind in acked or kind == "current":
                continue  # the current item is confirmed by telemetry, not by the ACK
            acked.add(kind)
            if kind == "upload":
                gate.verified(new, 1)
                verified = True
            elif kind == "auto":
                gate.mark_resumed()
                resumed_at = t
        veh.step(dt)
        traj.append((t, veh.p.copy()))
        if veh.auto_entries and veh.target >= 2 and veh.mode == "AUTO":
            break
        t += dt
    assert veh.auto_entries or not verified or t >= 40.0 or gate.refused
    for when, mission, target, p, v in veh.auto_entries:
        assert mission == 7, "AUTO on a mission that was not the verified one"
        if float(np.linalg.norm(v)) > LIM.stopped_mps:
            assert float((new[target] - p) @ v) >= 0.0, "sent to a waypoint behind it"
        # the leg it flies from here was checked, from (about) where it really is
        legs = [(a_, b_) for a_, b_ in gate.checked_legs if np.allclose(b_, new[target])]
        assert any(_seg_dist(p, a_, b_) <= LIM.lateral_m + 0.5 for a_, b_ in legs), (
            "an unchecked leg"
        )
        flown = [q for tq, q in traj if tq >= when]
        worst = max(_seg_dist(q, p, new[target]) for q in flown)
        assert worst <= LIM.lateral_m + 0.5, f"off the checked leg by {worst:.2f} m"
        for q in flown:
            assert all(float(np.linalg.norm(q - c)) >= r for c, r in obstacles)


def test_braking_distance() -> None:
    assert braking_distance_m(10.0, LIM) == pytest.approx(20.0)
    # a hold with a response flies on that long first (ArduCopter's BRAKE)
    assert braking_distance_m(10.0, StopLimits(5.0, response_s=1.5)) == pytest.approx(25.0)
