"""LinkMonitor in virtual time on a lossy link: heartbeats alone are too few to tell a loss.

The flown matrix declared vehicles lost on 2 of 66 lossy flights that then arrived. Caught
(family-4, 10 vehicles, 30 % loss): v9 was discovered, one heartbeat gap later (timeout still
the 5 s base: nothing learnt yet) its next 5 heartbeats were all dropped (0.3^5, 1 in 400), and
it was declared lost 5.02 s after its last heartbeat, while 354 of its other frames had come in
meanwhile (never more than 0.11 s apart). The telemetry streamed beside the heartbeats proves
the link up; only silence of everything is a loss.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.supervisor.liveness import LinkMonitor

WATCH_S = 0.25  # the registry checks this often
HEARTBEAT_S = 1.02


def _fly(
    rng: np.random.Generator, loss: float, duration_s: float, telemetry_hz: float
) -> tuple[int, int]:
    """One flight over a link losing ``loss`` of the frames independently; the vehicle sends a
    heartbeat every 1.02 s (vehicles_sim: one second after the 50 Hz tick that sent the last)
    and ``telemetry_hz`` other frames. Returns the losses declared by a monitor hearing
    everything, and by one hearing heartbeats alone (the judgement before)."""
    m, heartbeats_only = LinkMonitor(base_s=5.0), LinkMonitor(base_s=5.0)
    frames = [(k * HEARTBEAT_S, True) for k in range(1, int(duration_s / HEARTBEAT_S))]
    frames += [((k + 0.5) / telemetry_hz, False) for k in range(int(duration_s * telemetry_hz))]
    frames.sort()
    m.heartbeat(0.0)  # discovered
    heartbeats_only.heartbeat(0.0)
    declared = fooled = 0
    tick = WATCH_S
    for t, is_heartbeat in frames:
        if rng.random() < loss:
            continue
        while tick < t:
            declared += m.check(tick)
            fooled += heartbeats_only.check(tick)
            tick += WATCH_S
        if is_heartbeat:
            m.heartbeat(t)
            heartbeats_only.heartbeat(t)
        else:
            m.heard(t)
    return declared, fooled


@pytest.mark.parametrize("loss", [0.1, 0.2, 0.3])
def test_a_lossy_link_streaming_telemetry_is_never_declared_lost(loss: float) -> None:
    rng = np.random.default_rng(14)
    declared = fooled = 0
    for _ in range(300):  # 300 flights of 120 s, 5 Hz of telemetry beside the heartbeats
        d, f = _fly(rng, loss, 120.0, 5.0)
        declared += d
        fooled += f
    assert declared == 0
    if loss == 0.3:
        # the same flights held heartbeat silences longer than the timeout: a monitor of
        # heartbeats alone declared these vehicles lost
        assert fooled >= 1


def test_the_caught_false_loss_replayed() -> None:
    """v9's first 7 s on the flown matrix's lossy link (times from its discovery)."""
    m = LinkMonitor(base_s=5.0)
    assert m.heartbeat(0.0)
    m.heartbeat(0.99)
    # its heartbeats at 2.01, 3.02, 4.04, 5.04 and 6.06 s were dropped; its telemetry was not
    for k in range(11, 70):
        m.heard(0.1 * k)
        assert not m.check(0.1 * k + 0.05)
    assert not m.check(6.03)  # where the heartbeat-only monitor declared it lost
    assert not m.heartbeat(7.06)  # no "back": it was never gone
    assert m.connected


def test_silence_of_everything_is_a_loss_declared_once_and_only_a_heartbeat_brings_it_back() -> (
    None
):
    m = LinkMonitor(base_s=5.0)
    for k in range(20):
        m.heartbeat(float(k))
        for j in range(1, 5):
            m.heard(k + 0.2 * j)
    # heartbeats stop at 19 s; telemetry goes on to 30 s: alive
    for k in range(95, 150):
        m.heard(0.2 * k)
    assert not any(m.check(t) for t in np.arange(19.0, 34.8, 0.25))
    assert m.silence_s(34.0) == pytest.approx(34.0 - 29.8)
    # then nothing: lost 5 s after the last frame, exactly once
    assert m.check(35.0)
    assert not m.check(40.0) and not m.connected
    m.heard(41.0)  # a telemetry frame does not bring it back (the registry resyncs on a heartbeat)
    assert not m.connected
    assert m.heartbeat(42.0) and m.connected


def test_a_stall_of_our_own_excuses_the_telemetry_silence_too() -> None:
    m = LinkMonitor(base_s=5.0)
    for k in range(10):
        m.heartbeat(float(k))
        m.heard(k + 0.5)
    m.excuse(8.0)  # we did not run from 9.6 s to 17.6 s
    assert not m.check(17.9)
    assert m.check(9.5 + 8.0 + 5.1)
