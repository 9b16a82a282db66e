"""supervisor: reboot vs link loss, loss timeouts from heartbeat gaps, the lifecycle that cannot
re-arm a landed vehicle, breach classification and readiness, in virtual time."""

from __future__ import annotations

import random

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.autopilots import ARDUPILOT, PX4_AUTOPILOT, FlightRole, autopilot_for
from gcs_planner.supervisor.breach import BreachKind, classify
from gcs_planner.supervisor.lifecycle import LaunchRefused, Lifecycle, Observation, Phase
from gcs_planner.supervisor.liveness import BootClock, LinkMonitor
from gcs_planner.supervisor.readiness import EKF_NEEDED, PREARM_BIT, Readiness


def _feed(clock: BootClock, t0: float, t1: float, rate: float, boot0: int, step: float = 0.2):
    t, hits = t0, []
    while t < t1:
        hits.append(clock.observe(int(boot0 + (t - t0) * 1000 * rate), t))
        t += step
    return hits


@pytest.mark.parametrize("rate", [1.0, 5.0, 20.0])  # SITL speed-ups
def test_a_silence_is_not_a_reboot_but_a_boot_clock_gone_back_is(rate: float) -> None:
    c = BootClock()
    assert not any(_feed(c, 0.0, 10.0, rate, 30_000))
    boot_at_10 = int(30_000 + 10_000 * rate)
    # 7 s of silence, then the clock has run on: a link loss
    assert not c.observe(boot_at_10 + int(7000 * rate), 17.0)
    # a reboot: the clock starts again from ~0
    assert c.observe(500, 18.0)
    assert not any(_feed(c, 18.1, 25.0, rate, 600))


def test_reboot_during_a_long_silence_is_seen_although_the_clock_is_not_lower() -> None:
    c = BootClock()
    _feed(c, 0.0, 10.0, 1.0, 5_000)  # boot clock ~15 s at t=10
    # silent for 60 s; it rebooted 40 s ago: its clock reads 40 s, more than before, far less
    # than the 75 s it would read had it run on
    assert c.observe(40_000, 70.0)


def test_a_stalled_clock_is_no_reboot() -> None:
    c = BootClock()
    _feed(c, 0.0, 10.0, 1.0, 30_000)
    assert not c.observe(40_200, 20.0)  # 10 s stall of the simulator: its clock stood still


def test_reordered_and_duplicated_boot_times_are_no_reboot() -> None:
    rng = random.Random(3)
    c = BootClock()
    samples = [(t * 0.1, int(20_000 + t * 100)) for t in range(600)]
    noisy = []
    for i, s in enumerate(samples):
        noisy.append(s)
        if rng.random() < 0.2:
            noisy.append(samples[max(0, i - rng.randint(1, 10))])  # late duplicates
    assert not any(c.observe(b, t) for t, b in noisy)


def test_loss_timeout_grows_with_the_gaps_of_a_lossy_link() -> None:
    rng = random.Random(1)
    m = LinkMonitor(base_s=5.0)
    t, losses = 0.0, 0
    for _ in range(600):  # 30 % of 1 Hz heartbeats lost: gaps of 1, 2, 3 ... s
        t += 1.0
        while rng.random() < 0.3:
            t += 1.0
        for probe in range(1, 20):
            losses += m.check(t - 1.0 + probe * 0.05)
        m.heartbeat(t)
    assert losses == 0 and m.timeout_s() >= 5.0
    steady = LinkMonitor(base_s=5.0)
    for k in range(30):
        steady.heartbeat(float(k))
    assert steady.timeout_s() == 5.0
    assert not steady.check(33.9) and steady.check(35.1) and not steady.check(36.0)  # once
    assert steady.heartbeat(36.5)  # back


def _obs(armed: bool, ground: bool, near: bool = False, reached: bool = False) -> Observation:
    return Observation(armed=armed, on_ground=ground, near_goal=near, reached_goal=reached)


def test_lifecycle_never_relaunches_a_landed_vehicle_without_confirmation() -> None:
    lc = Lifecycle()
    assert lc.may_launch()
    lc.launching()
    lc.observe(_obs(False, True))  # the arm command not through yet
    assert lc.phase is Phase.LAUNCHING
    lc.observe(_obs(True, True))
    lc.observe(_obs(True, False))
    assert lc.phase is Phase.AIRBORNE
    lc.rebooted(on_ground=True)
    assert lc.phase is Phase.LANDED_AWAY and not lc.may_launch()
    with pytest.raises(LaunchRefused):
        lc.launching()
    lc.observe(_obs(False, True))
    assert lc.needs_confirmation
    assert lc.confirm() and lc.may_launch()
    lc.launching()
    lc.launch_failed(was_confirmed=True)  # refused to arm: still confirmed, may try again
    assert lc.phase is Phase.CONFIRMED
    lc.launching()
    lc.observe(_obs(True, False))
    lc.observe(_obs(True, False, near=True, reached=True))
    assert lc.arrived
    assert not lc.confirm() and not lc.may_launch()
    lc.observe(_obs(False, True))
    assert lc.arrived  # final


def test_restart_after_landing_tells_arrival_from_landing_elsewhere() -> None:
    at_goal, elsewhere, flying = Lifecycle(), Lifecycle(), Lifecycle()
    for lc in (at_goal, elsewhere, flying):
        lc.resumed_in_flight()
    at_goal.observe(_obs(False, True, near=True))  # ArduCopter reset its mission on disarm
    elsewhere.observe(_obs(False, True, near=False))
    flying.observe(_obs(True, False))
    assert at_goal.arrived and elsewhere.needs_confirmation and flying.phase is Phase.AIRBORNE


def test_breaches_of_the_home_circle_or_altitude_are_not_ours() -> None:
    b = mavlink2.FENCE_BREACH_BOUNDARY
    assert classify(b, "Circle fence breached", 400.0, 20.0) is BreachKind.HOME_CIRCLE
    assert classify(mavlink2.FENCE_BREACH_MAXALT, None, 2.0, 20.0) is BreachKind.ALTITUDE
    assert classify(b, "Polygon fence breached", 3.0, 20.0) is BreachKind.OWN_ZONE
    assert classify(b, None, 300.0, 20.0) is BreachKind.UNKNOWN
    assert classify(b, None, None, 20.0) is BreachKind.UNKNOWN


def test_readiness_waits_for_prearm_ekf_and_home() -> None:
    r = Readiness()
    assert "no SYS_STATUS yet" in r.reasons()
    r.sys_status(PREARM_BIT, PREARM_BIT, 0)
    r.ekf(mavlink2.EKF_UNINITIALIZED)
    assert len(r.reasons()) == 3
    assert r.text(1.0, mavlink2.MAV_SEVERITY_CRITICAL, "Arm: AHRS: waiting for home")
    r.sys_status(PREARM_BIT, PREARM_BIT, PREARM_BIT)
    r.ekf(EKF_NEEDED)
    r.home()
    assert r.ready() and r.last_refusals(0.5) == ["Arm: AHRS: waiting for home"]


def test_autopilots_take_their_modes_from_pymavlink() -> None:
    assert autopilot_for(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA) is ARDUPILOT
    assert autopilot_for(mavlink2.MAV_AUTOPILOT_PX4) is PX4_AUTOPILOT
    assert autopilot_for(mavlink2.MAV_AUTOPILOT_PX4, "ardupilot") is ARDUPILOT
    assert ARDUPILOT.role_mode(FlightRole.MISSION).custom_mode == 3
    assert ARDUPILOT.mode_name(17) == "BRAKE"
    px4 = PX4_AUTOPILOT.role_mode(FlightRole.MISSION)
    assert px4.params[1:] == (4.0, 4.0) and PX4_AUTOPILOT.mode_name(px4.custom_mode) == "MISSION"
    fence = {p.name: p.value for p in ARDUPILOT.fence_params(altitude_max_m=None)}
    assert fence == {"FENCE_TYPE": 4.0, "FENCE_ENABLE": 1.0}  # no home circle, no ceiling
    names = [p.name for p in ARDUPILOT.fence_params(altitude_max_m=90.0)]
    assert names.index("FENCE_TYPE") < names.index("FENCE_ENABLE")
    assert not PX4_AUTOPILOT.home_placeholder and ARDUPILOT.home_placeholder


def test_rejoin_never_starts_behind_the_vehicle() -> None:
    from gcs_planner.supervisor.rejoin import rejoin

    path = np.array([[0.0, 0, 30], [100, 0, 30], [100, 100, 30], [200, 100, 30]])
    # the plan assumed it at (0, 0); it is already 150 m along, on the second leg
    out, first = rejoin(path, np.array([101.0, 50.0, 30.0]))
    assert first == 2 and np.allclose(out[1], path[2]) and len(out) == 3
    # exactly on a vertex: the next one
    out, first = rejoin(path, np.array([100.0, 0.0, 30.0]))
    assert first == 2
    # at the start: the whole path
    out, first = rejoin(path, np.array([0.0, 0.0, 30.0]))
    assert first == 1 and len(out) == 4
    # a path doubling back on itself: a tie goes to the earlier leg (no planned part skipped)
    loop = np.array([[0.0, 0, 30], [100, 0, 30], [100, 0.5, 30], [0, 0.5, 30]])
    out, first = rejoin(loop, np.array([50.0, 0.25, 30.0]))
    assert first == 1


def test_a_stall_of_our_own_is_no_silence_of_the_vehicle() -> None:
    m = LinkMonitor(base_s=5.0)
    for k in range(10):
        m.heartbeat(float(k))
    # we did not run from 9.2 s to 17.2 s: the heartbeats of that time wait in the socket
    m.excuse(8.0)
    assert not m.check(17.3)  # not lost: 0.1 s of silence after the excused stall
    assert m.check(17.0 + 5.1)  # a real silence after it still is
