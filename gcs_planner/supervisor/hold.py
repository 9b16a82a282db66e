"""A replanned vehicle's way back to its mission: hold confirmed, stopping point, checked resume.

Pure: typed inputs, no I/O, no clock (times are the caller's, on the vehicle's boot clock).

A replan holds each vehicle that gets a new mission in flight (ArduCopter BRAKE) while the path is
planned and uploaded. :class:`ResumeGate` decides, from the telemetry it is fed, when and onto
which waypoint it may go back to the mission mode:

- **Hold confirmed** (:func:`hold_confirmed`): the latest sample shows the hold mode *and* a speed
  below ``StopLimits.stopped_mps``. The vehicle rests where that sample says; it rejoins the new
  path from there (``rejoin``: never a vertex behind it), and that connecting leg is checked.
- **Not confirmed in time**: the plan started from :func:`stop_bound`, a stopping point bounded from
  the measured state and the vehicle's limits. A vehicle seen braking (hold mode, still moving)
  resumes onto that point only when it lies ahead along its velocity, no nearer than its own
  braking distance (never a turn back), on its braking line (within ``lateral_m``) or at most
  ``RESUME_TURN_MAX_DEG`` off its heading with the speed across the leg shed within
  ``lateral_m`` (so AUTO flies within ``lateral_m`` of the leg), and the leg is checked with
  ``lateral_m`` to spare. Otherwise the gate waits for the hold to be confirmed.
- **Refused**: no clear connecting leg from where the vehicle rests. It keeps holding, and the
  caller says so loudly.

The mission mode is never asked for before the new mission is verified on board and its current
item confirmed on the waypoint the gate chose: :meth:`ResumeGate.step` answers ``SET_CURRENT``
first, then ``RESUME`` only for that same target, re-checked against the latest sample.

The bound (documented, conservative). A hold mode brakes within ``d(v) = v r + v^2/(2a)`` from
speed ``v``: ``r`` its response (it flies on about that long at its speed before its braking
shows) and ``a`` the deceleration it is sure of once braking, both the autopilot's
(``autopilots``: ArduCopter's BRAKE measured in SITL; otherwise the smaller of its braking
parameter and the daemon's ``brake_decel_mps2``, no response). With ``v`` the measured velocity,
``p`` the measured position and ``lag`` the time until the hold can take effect (its command
still in flight, plus the sample's age):

- seen holding: it brakes straight along ``v`` and rests on the segment ``p -> p + d(v) v/|v|``,
  within ``lateral_m`` of it;
- not seen holding: it may fly on for ``lag`` at up to ``speed_max_mps`` and in any direction its
  mission turns, then brake: it rests within ``vmax lag + d(vmax) + lateral_m`` of ``p``. The
  plan's start (``point_m``) is ``p + v(|v| (lag + lead_s) + d(|v|))/|v|``: ``lead_s`` of its
  speed past the expected stop, so that a vehicle first seen braking up to ``lead_s`` after its
  hold took effect still has that start ahead of its braking distance, and resumes straight on
  instead of waiting for its stop (the gate's condition below).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from gcs_planner.supervisor.rejoin import rejoin

FloatArray = NDArray[np.float64]
# (a, b, extra_m): the leg a -> b clear of buildings, zones and the other vehicles with extra_m to
# spare beyond the required distances
LegCheck = Callable[[FloatArray, FloatArray, float], bool]


@dataclass(frozen=True)
class StopLimits:
    decel_mps2: float = 2.5  # the deceleration it brakes with at least (WPNAV_ACCEL)
    speed_max_mps: float = 15.0  # the fastest it flies (WPNAV_SPEED)
    stopped_mps: float = 0.3  # slower than this (and in the hold mode) counts as stopped
    lateral_m: float = 1.0  # how far off its velocity line a braking vehicle may come to rest
    response_s: float = 0.0  # the hold's response: it flies on this long before braking shows
    # the lateral acceleration the mission mode turns onto a new leg with (WPNAV_ACCEL)
    turn_accel_mps2: float = 2.5


# a vehicle still braking may be sent on to a start at most this far off its braking line's
# heading (the lag before its hold took effect can turn that line a little from the one the
# plan predicted): it turns onto the leg while it shakes off its speed across it
RESUME_TURN_MAX_DEG = 30.0


@dataclass(frozen=True)
class Sample:
    """One telemetry sample: where the vehicle was at ``t_s`` (its clock), how fast, in which mode."""

    t_s: float
    position_m: FloatArray
    velocity_mps: FloatArray
    holding: bool  # its heartbeat showed the hold mode at the time of this sample


@dataclass(frozen=True)
class StopBound:
    """The vehicle comes to rest within ``radius_m`` of the segment ``from_m -> point_m``;
    ``point_m`` is where it is expected to (the new plan's start)."""

    from_m: FloatArray
    point_m: FloatArray
    radius_m: float


def hold_confirmed(s: Sample, lim: StopLimits) -> bool:
    """The hold mode and (near) zero speed, both from telemetry."""
    return s.holding and float(np.linalg.norm(s.velocity_mps)) <= lim.stopped_mps


def braking_distance_m(speed_mps: float, lim: StopLimits) -> float:
    return speed_mps * lim.response_s + speed_mps * speed_mps / (2.0 * lim.decel_mps2)


def stop_bound(s: Sample, lim: StopLimits, lag_s: float = 0.0, lead_s: float = 0.0) -> StopBound:
    """Where a vehicle told to hold comes to rest, and where its new plan starts (see the module
    docstring)."""
    p = np.asarray(s.position_m, dtype=float)
    v = np.asarray(s.velocity_mps, dtype=float)
    speed = float(np.linalg.norm(v))
    u = v / speed if speed > 1e-9 else np.zeros(3)
    if s.holding:
        return StopBound(p, p + u * braking_distance_m(speed, lim), lim.lateral_m)
    lag = max(0.0, lag_s)
    expected = p + u * (speed * (lag + max(0.0, lead_s)) + braking_distance_m(speed, lim))
    worst = lim.speed_max_mps * lag + braking_distance_m(lim.speed_max_mps, lim)
    return StopBound(p, expected, worst + lim.lateral_m)


def stop_error(b: StopBound, rest_m: FloatArray) -> tuple[float, float]:
    """Where a vehicle came to rest against its bound: how far past ``b.point_m`` along the
    braking line (negative: short of it), and how far off that line."""
    a, e, r = (np.asarray(x, dtype=float) for x in (b.from_m, b.point_m, rest_m))
    line = e - a
    n = float(np.linalg.norm(line))
    if n < 1e-9:
        return 0.0, float(np.linalg.norm(r - e))
    u = line / n
    along = float((r - a) @ u)
    return along - n, float(np.linalg.norm((r - a) - along * u))


def _turns_onto(along_m: float, off_m: float, speed_mps: float, lim: StopLimits) -> bool:
    """A vehicle braking at ``speed_mps`` whose target lies ``along_m`` ahead on its line and
    ``off_m`` beside it stays within ``lim.lateral_m`` of the straight leg to it: the heading
    change is at most ``RESUME_TURN_MAX_DEG``, and the speed across the leg is shed within
    ``lateral_m`` at ``turn_accel_mps2`` (``v_perp^2 / 2a``)."""
    angle = np.arctan2(off_m, along_m)
    across = speed_mps * float(np.sin(angle))
    return bool(
        angle <= np.radians(RESUME_TURN_MAX_DEG)
        and across * across / (2.0 * lim.turn_accel_mps2) <= lim.lateral_m
    )


class Step(Enum):
    WAIT = "wait"  # feed it more telemetry (the hold is not confirmed, nothing safe yet)
    SET_CURRENT = "set current"  # make ``Decision.first_index`` the current waypoint
    RESUME = "resume"  # back to the mission mode: every condition holds
    REFUSE = "refuse"  # no safe connecting leg: keep holding, say so


@dataclass(frozen=True)
class Decision:
    step: Step
    first_index: int = -1  # into the mission's path: the waypoint it flies to first
    leg_m: tuple[FloatArray, FloatArray] | None = None  # the connecting leg, checked
    confirmed: bool = False  # from a confirmed hold (else from the bounded stopping point)
    reason: str = ""


@dataclass
class ResumeGate:
    """One vehicle's resume after a replan. Feed it samples (any order, duplicates welcome: the
    latest by ``t_s`` counts), the verified mission, the confirmed current item; ask ``step``."""

    limits: StopLimits
    leg_ok: LegCheck
    latest: Sample | None = None
    # the verified mission's waypoints (None: not verified): ``path_m[0]`` where the vehicle was
    # told to hold (no item), ``path_m[first_item]`` the first waypoint item (the planned start)
    path_m: FloatArray | None = None
    first_item: int = 1
    current_index: int = -1  # confirmed current waypoint (-1: none yet)
    chosen: Decision | None = None
    resumed: bool = False
    refused: str | None = None
    checked_legs: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)

    def observe(self, s: Sample) -> None:
        if self.latest is None or s.t_s >= self.latest.t_s:
            self.latest = s

    def verified(self, path_m: FloatArray, first_item: int = 1) -> None:
        """The mission whose waypoints are ``path_m`` is verified on board (a new one resets)."""
        self.path_m, self.first_item = np.asarray(path_m, dtype=float), first_item
        self.current_index, self.chosen = -1, None

    def current_confirmed(self, index: int) -> None:
        self.current_index = index

    def mark_resumed(self) -> None:
        self.resumed = True

    def step(self) -> Decision:
        if self.resumed:
            return Decision(Step.WAIT, reason="resumed")
        if self.path_m is None or len(self.path_m) <= self.first_item:
            return Decision(Step.WAIT, reason="no verified mission on board")
        if self.latest is None:
            return Decision(Step.WAIT, reason="no telemetry")
        if self.chosen is not None and self.current_index == self.chosen.first_index:
            # its current item is the one chosen: resume onto it if the latest sample still
            # allows that leg (no change of target once confirmed unless it must)
            kept = self._valid(self.latest, self.chosen.first_index)
            if kept is not None:
                return Decision(Step.RESUME, kept.first_index, kept.leg_m, kept.confirmed)
        d = self._choose(self.latest)
        if d.step is not Step.SET_CURRENT:
            if d.step is Step.REFUSE:
                self.refused = d.reason
            return d
        self.chosen = d
        if self.current_index != d.first_index:
            return d
        return Decision(Step.RESUME, d.first_index, d.leg_m, d.confirmed)

    def _check(self, a: FloatArray, b: FloatArray, extra_m: float) -> bool:
        ok = self.leg_ok(a, b, extra_m)
        if ok:
            self.checked_legs.append((a.copy(), b.copy()))
        return ok

    def _valid(self, s: Sample, j: int) -> Decision | None:
        """Waypoint ``j`` as the first one from the state in ``s``: a SET_CURRENT decision with
        its checked connecting leg, or None. At rest, any clear leg; braking, only onto a point
        on its braking line no nearer than its braking distance (AUTO then flies that line and
        never turns back)."""
        assert self.path_m is not None
        lim, target = self.limits, self.path_m[j]
        p = np.asarray(s.position_m, dtype=float)
        if hold_confirmed(s, lim):
            if self._check(p, target, 0.0):
                return Decision(Step.SET_CURRENT, j, (p, target.copy()), True)
            return None
        if not s.holding:
            return None
        v = np.asarray(s.velocity_mps, dtype=float)
        speed = float(np.linalg.norm(v))
        u = v / speed
        d = target - p
        along = float(d @ u)
        off = float(np.linalg.norm(d - along * u))
        if along < braking_distance_m(speed, lim):
            return None
        if off > lim.lateral_m and not _turns_onto(along, off, speed, lim):
            return None
        if not self._check(p, target, lim.lateral_m):
            return None
        return Decision(Step.SET_CURRENT, j, (p, target.copy()), False)

    def _choose(self, s: Sample) -> Decision:
        assert self.path_m is not None
        path, f = self.path_m, self.first_item
        p = np.asarray(s.position_m, dtype=float)
        if hold_confirmed(s, self.limits):
            # at rest: rejoin the path (its braking line first) from here, the nearest vertex
            # not behind it first, earlier ones if that leg is not clear, then later ones (a
            # checked straight leg past a vertex it cannot reach beats holding for ever)
            _, first = rejoin(path, p) if len(path) >= 2 else (path, f)
            k = max(f, first)
            for j in [k, *range(k - 1, f - 1, -1), *range(k + 1, len(path))]:
                d = self._valid(s, j)
                if d is not None:
                    return d
            return Decision(
                Step.REFUSE,
                reason=f"no clear leg from where it holds ({np.round(p, 1).tolist()}) to its new path",
            )
        if not s.holding:
            return Decision(Step.WAIT, reason="the hold mode is not in telemetry yet")
        d = self._valid(s, f)  # braking: onto the planned start, if it lies ahead on its line
        if d is not None:
            return d
        return Decision(Step.WAIT, reason="still braking, its stop not on the planned start")
