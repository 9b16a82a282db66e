"""The arrival trim's decision (supervisor.arrival_trim), in virtual time.

Vehicles fly straight paths, accelerating and braking at ``flight.ACCEL_MPS2``, at their commanded
speed times a factor the model does not know (wind, tracking); every trim period ``trim`` is given their state and its SetSpeed commands are
delivered to the vehicles, with loss and duplication. The team must arrive together with the
trim and not without it.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.planning import flight
from gcs_planner.supervisor.arrival_trim import (
    DEADBAND_MPS,
    MIN_TIME_LEFT_S,
    MOVING_MPS,
    SetSpeed,
    TrimVehicle,
    trim,
)

ALT_M = 60.0
SPEED_MIN_MPS, SPEED_MAX_MPS = 3.0, 15.0
CLIMB_MPS, DESCENT_MPS = 5.0, 3.0
LENGTHS_M = (700.0, 900.0, 1100.0)
FACTORS = (1.08, 0.88, 1.0)  # how each flies against its command
HELD = 2  # the vehicle held in test_a_held_vehicle_...: the longest path
PERIOD_S = 2.0
DT_S = 0.1


def _path(length_m: float, y_m: float) -> np.ndarray:
    return np.array([[0.0, y_m, ALT_M], [length_m, y_m, ALT_M]])


def _vehicle(sysid: int, remaining: np.ndarray, speed: float, ground: float) -> TrimVehicle:
    return TrimVehicle(
        sysid,
        remaining,
        speed,
        ground,
        ground,
        SPEED_MIN_MPS,
        SPEED_MAX_MPS,
        CLIMB_MPS,
        DESCENT_MPS,
    )


def _fly(
    trimmed: bool, loss: float = 0.0, duplicate: float = 0.0, seed: int = 0, hold_s: float = 0.0
) -> tuple[list[float], list[float]]:
    """Arrival times, and the slides the trim reported. Vehicle ``HELD`` holds (at rest, not
    trimmed) for ``hold_s`` from t = 20 s."""
    rng = np.random.default_rng(seed)
    paths = [_path(n, 50.0 * i) for i, n in enumerate(LENGTHS_M)]
    arrival_s = max(flight.arrival_time_s(p, 10.0, CLIMB_MPS, DESCENT_MPS) for p in paths)
    confirmed = [
        flight.speed_for_time_mps(
            p, arrival_s, SPEED_MIN_MPS, SPEED_MAX_MPS, CLIMB_MPS, DESCENT_MPS
        )
        for p in paths
    ]
    flown = [0.0] * len(paths)  # metres along each path
    speed = [0.0] * len(paths)  # over the ground
    arrived: list[float | None] = [None] * len(paths)
    slides: list[float] = []
    t, last_trim = 0.0, -np.inf
    while t < 3 * arrival_s and any(a is None for a in arrived):
        held0 = 20.0 <= t < 20.0 + hold_s
        for i, p in enumerate(paths):
            want = 0.0 if (i == HELD and held0) else FACTORS[i] * confirmed[i]
            want = min(want, np.sqrt(2.0 * flight.ACCEL_MPS2 * max(p[1, 0] - flown[i], 0.0)))
            dv = flight.ACCEL_MPS2 * DT_S
            speed[i] = min(want, speed[i] + dv) if want > speed[i] else max(want, speed[i] - dv)
        grounds = speed
        if trimmed and t - last_trim >= PERIOD_S:
            last_trim = t
            states = [
                _vehicle(
                    i,
                    np.vstack([[flown[i], 50.0 * i, ALT_M], paths[i][1:]]),
                    confirmed[i],
                    grounds[i],
                )
                for i in range(len(paths))
                if arrived[i] is None
            ]
            flying = [s for s in states if not (s.sysid == HELD and held0)]
            held = [s for s in states if s.sysid == HELD and held0]
            decision = trim(t, arrival_s, flying, held, slide_max_s=25.0)
            if decision is not None:
                slides.append(decision.slide_s)
                for cmd in decision.commands:
                    if rng.random() < loss:
                        continue  # the command or its ACK is lost: the speed stays confirmed
                    for _ in range(2 if rng.random() < duplicate else 1):
                        confirmed[cmd.sysid] = cmd.speed_mps  # a duplicate changes nothing
        for i, p in enumerate(paths):
            if arrived[i] is None:
                flown[i] += grounds[i] * DT_S
                if flown[i] >= p[1, 0] - 0.05:
                    arrived[i] = t
        t += DT_S
    assert all(a is not None for a in arrived)
    return [float(a) for a in arrived if a is not None], slides


def test_without_the_trim_the_team_spreads() -> None:
    arr, _ = _fly(trimmed=False)
    assert max(arr) - min(arr) > 10.0


@pytest.mark.parametrize("seed", range(4))
def test_the_trim_brings_them_in_together_through_loss_and_duplicates(seed: int) -> None:
    # (here 1.5 s, lossy 1.5-1.6 s; timed from rest, which adds a ramp-up to every time left,
    # 2.2 and 1.2-3.1 s; these vehicles ramp on a trapezoid, the model on ArduCopter's S-curve)
    arr, _ = _fly(trimmed=True)
    assert max(arr) - min(arr) < 2.0
    lossy, _ = _fly(trimmed=True, loss=0.3, duplicate=0.2, seed=seed)
    assert max(lossy) - min(lossy) < 2.5


def test_a_held_vehicle_moves_the_common_arrival_later_within_the_slide() -> None:
    free, free_slides = _fly(trimmed=True)
    held, slides = _fly(trimmed=True, hold_s=40.0)
    assert max(free_slides) < 1.0  # (0 s; timed from rest, the last seconds slid it 1.6 s)
    assert 5.0 < max(slides) <= 25.0  # the others were slowed for it, by at most the slide
    assert max(held) - min(held) < 2.0
    assert min(held) > min(free) + 5.0


def test_no_command_at_rest_within_the_deadband_or_near_the_arrival() -> None:
    path = _path(600.0, 0.0)
    t_left = flight.arrival_time_s(
        path, 8.0, CLIMB_MPS, DESCENT_MPS, stop_speed_mps=SPEED_MAX_MPS, start_speed_mps=8.0
    )
    on_time = _vehicle(1, path, 8.0, 8.0)
    d = trim(0.0, t_left, [on_time], [], slide_max_s=25.0)
    assert d is not None and d.commands == ()  # already on time: within the deadband
    late = trim(0.0, t_left - 10.0, [on_time], [], slide_max_s=25.0)
    assert late is not None and len(late.commands) == 1
    cmd = late.commands[0]
    assert isinstance(cmd, SetSpeed) and cmd.sysid == 1 and cmd.speed_mps > 8.0 + DEADBAND_MPS
    resting = _vehicle(1, path, 8.0, MOVING_MPS / 2)
    d = trim(0.0, t_left - 10.0, [resting], [], slide_max_s=25.0)
    assert d is not None and d.commands == ()
    assert trim(0.0, MIN_TIME_LEFT_S / 2, [on_time], [], slide_max_s=0.0) is None
