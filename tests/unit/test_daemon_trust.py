"""What the daemon believes from the wire (virtual time): a source address pinned against forged
frames, a boot clock that no single frame can jump or reset, with loss, duplication and reordering."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.daemon.trust import (
    CONFIRM_FRAMES,
    MOVE_HEARTBEATS,
    STEP_MS,
    AddressPins,
    BootClock,
    ClockVerdict,
)

VEHICLE, STRANGER, NEW = ("127.0.0.1", 5760), ("10.0.0.9", 14550), ("127.0.0.1", 5999)


def test_one_forged_frame_cannot_move_a_pinned_address() -> None:
    pins = AddressPins()
    assert pins.accept(1, VEHICLE, True, 0.0)
    t = 0.0
    for _ in range(50):  # the vehicle keeps talking; a stranger sends its heartbeats too
        t += 0.5
        assert pins.accept(1, VEHICLE, True, t)
        assert not pins.accept(1, STRANGER, True, t + 0.1)
        assert not pins.accept(1, STRANGER, False, t + 0.2)
    assert pins.pinned[1] == VEHICLE and pins.moves == 0 and pins.dropped == 100


def test_a_silent_vehicle_moves_after_a_heartbeat_stream_from_its_new_address() -> None:
    pins = AddressPins()
    pins.accept(1, VEHICLE, True, 0.0)
    # it goes quiet at the old address and comes back at a new one: 1 Hz heartbeats
    got = [pins.accept(1, NEW, True, 1.0 + k) for k in range(MOVE_HEARTBEATS + 2)]
    assert not any(got[: MOVE_HEARTBEATS - 1]) and got[-1]  # a stream, and the old one silent
    assert pins.pinned[1] == NEW and pins.moves == 1
    assert not pins.accept(1, VEHICLE, False, 20.0)  # and now the old one is the stranger


def test_heartbeats_far_apart_are_no_stream() -> None:
    pins = AddressPins()
    pins.accept(1, VEHICLE, True, 0.0)
    assert not any(pins.accept(1, NEW, True, 10.0 * k) for k in range(1, 6))
    assert pins.pinned[1] == VEHICLE


def test_single_frames_neither_jump_the_clock_nor_fake_a_reboot() -> None:
    c = BootClock()
    for ms in range(1000, 60_000, 200):
        c.update(ms)
    assert c.ms == 59_800
    for forged in (59_800 + 30_000, 10, 2**31, 0):
        assert c.update(forged) == ClockVerdict.DOUBTED
        assert c.update(c.ms + 200) == ClockVerdict.FORWARD  # the real stream goes on
    assert c.ms == 59_800 + 4 * 200


def test_a_real_reboot_and_a_real_gap_are_believed_after_confirming_frames() -> None:
    c = BootClock()
    for ms in range(1000, 60_000, 200):
        c.update(ms)
    verdicts = [c.update(500 + 200 * k) for k in range(CONFIRM_FRAMES)]
    assert verdicts[-1] == ClockVerdict.REBOOT and set(verdicts[:-1]) == {ClockVerdict.DOUBTED}
    assert c.ms == 500 + 200 * (CONFIRM_FRAMES - 1)
    base = c.ms + 40_000  # back after a 40 s link loss
    verdicts = [c.update(base + 200 * k) for k in range(CONFIRM_FRAMES)]
    assert verdicts[-1] == ClockVerdict.FORWARD and c.ms == base + 200 * (CONFIRM_FRAMES - 1)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    loss=st.floats(0.0, 0.5),
    dup=st.floats(0.0, 0.3),
    forged=st.lists(st.integers(0, 2**32 - 1), max_size=40),
)
def test_clock_follows_a_lossy_reordered_stream_and_ignores_isolated_forgeries(
    seed: int, loss: float, dup: float, forged: list[int]
) -> None:
    rng = random.Random(seed)
    real = list(range(1000, 120_000, 200))
    frames: list[tuple[int, bool]] = []
    for ms in real:
        if rng.random() < loss:
            continue
        frames.append((ms, True))
        if rng.random() < dup:
            frames.append((ms, True))
    for i in range(1, len(frames) - 1):  # swap neighbours now and then
        if rng.random() < 0.1:
            frames[i], frames[i + 1] = frames[i + 1], frames[i]
    for f in forged:  # isolated: never two forged frames in a row
        at = rng.randrange(1, max(len(frames), 2))
        if not frames[at - 1][1] or (at < len(frames) and not frames[at][1]):
            continue
        frames.insert(at, (f, False))
    c = BootClock()
    reboots = 0
    top = 0
    for ms, is_real in frames:
        reboots += c.update(ms) == ClockVerdict.REBOOT
        if is_real:
            top = max(top, ms)
        assert c.ms <= top + STEP_MS  # never ahead of the real stream by more than a step
    assert reboots == 0
    assert c.ms >= top - 5000
