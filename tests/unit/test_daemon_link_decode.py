"""The daemon's links keep every good frame that arrives among garbage, per peer address."""

from __future__ import annotations

import numpy as np

from gcs_planner.daemon.link import Link, mavlink2
from gcs_planner.mavlink.codec import Codec


def _frames(n: int, sysid: int) -> list[bytes]:
    vehicle = Codec(sysid, 1)
    return [vehicle.encode(mavlink2.MAVLink_mission_current_message(seq)) for seq in range(n)]


def test_good_frames_survive_garbage_between_them() -> None:
    rng = np.random.default_rng(5)
    link = Link("udpin:127.0.0.1:0", "127.0.0.1", 0)
    frames = _frames(300, sysid=3)
    got = []
    for f in frames:
        # garbage rich in start markers, sometimes glued to the frame in the same datagram
        junk = bytes(rng.choice([0xFD, 0xFE, 0x00, 0x55], size=int(rng.integers(1, 40))))
        if rng.random() < 0.5:
            got += link._feed(junk + f, ("127.0.0.1", 5000))
        else:
            got += link._feed(junk, ("127.0.0.1", 5000)) + link._feed(f, ("127.0.0.1", 5000))
    assert [m.seq for m in got] == list(range(300))
    assert link.stats.rx_packets == 300 and link.stats.rx_bad > 0


def test_peers_half_frames_are_never_spliced() -> None:
    link = Link("udpin:127.0.0.1:0", "127.0.0.1", 0)
    a, b = _frames(1, 1)[0], _frames(1, 2)[0]
    got = link._feed(a[:7], ("127.0.0.1", 1)) + link._feed(b[:9], ("127.0.0.1", 2))
    got += link._feed(a[7:], ("127.0.0.1", 1)) + link._feed(b[9:], ("127.0.0.1", 2))
    assert sorted(m.get_srcSystem() for m in got) == [1, 2]
