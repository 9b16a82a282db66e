"""vehicles_sim.mission_store driven by a pymavlink GCS stub over an impaired in-memory link."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from vehicles_sim import items as it
from vehicles_sim.codec import Codec
from vehicles_sim.mission_store import MissionStore, item_from_message

SYSID = 3
HOME = it.MissionItem(0, 0, it.NAV_WAYPOINT, x=473977420, y=85455940, z=488.0)


def mission(n: int, lat0: int = 473977420) -> list[it.MissionItem]:
    out = [it.MissionItem(0, 6, it.NAV_WAYPOINT)]  # home placeholder
    out += [
        it.MissionItem(
            i, 6, it.NAV_WAYPOINT, param2=2.0, x=lat0 + 100 * i, y=85455940 + 50 * i, z=20.0 + i
        )
        for i in range(1, n)
    ]
    return out


class Link:
    """Datagrams between a GCS and the store, with seeded loss, duplication and reordering."""

    def __init__(
        self, rng: np.random.Generator, loss: float = 0.0, dup: float = 0.0, reorder: float = 0.0
    ) -> None:
        self.rng, self.loss, self.dup, self.reorder = rng, loss, dup, reorder
        self.queue: list[tuple[float, int, bytes, str]] = []
        self.n = 0

    def send(self, data: bytes, to: str, now: float) -> None:
        copies = 0 if self.rng.random() < self.loss else 1
        copies += int(copies and self.rng.random() < self.dup)
        for _ in range(copies):
            delay = 0.01 + (0.2 * self.rng.random() if self.rng.random() < self.reorder else 0.0)
            self.n += 1
            self.queue.append((now + delay, self.n, data, to))

    def due(self, now: float) -> list[tuple[bytes, str]]:
        ready = sorted(q for q in self.queue if q[0] <= now)
        self.queue = [q for q in self.queue if q[0] > now]
        return [(d, to) for _, _, d, to in ready]


class GcsStub:
    """Upload/download like MAVProxy's wp module: answers whatever the vehicle requests."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.codec = Codec(sysid, compid)
        self.upload: list[it.MissionItem] = []
        self.mission_type = 0
        self.acks: list[int] = []
        self.downloaded: dict[int, it.MissionItem] = {}
        self.count: int | None = None
        self.count_opaque: int = 0
        self.outbox: list[object] = []
        self.last_sent: object | None = None
        self.last_heard_s = 0.0

    def tick(self, now: float) -> None:
        """On silence, repeat the last upload message (COUNT or the last item), like real GCSs."""
        if (
            self.upload
            and not self.acks
            and self.last_sent is not None
            and now - self.last_heard_s > 0.5
        ):
            self.outbox.append(self.last_sent)
            self.last_heard_s = now

    def start_upload(self, items: list[it.MissionItem], mission_type: int = 0) -> None:
        self.upload, self.mission_type = items, mission_type
        self.last_sent = mav.MAVLink_mission_count_message(SYSID, 1, len(items), mission_type)
        self.outbox.append(self.last_sent)

    def start_download(self, mission_type: int = 0) -> None:
        self.mission_type = mission_type
        self.outbox.append(mav.MAVLink_mission_request_list_message(SYSID, 1, mission_type))

    def handle(self, msg: object) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            i = self.upload[msg.seq]
            fields = (i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z, self.mission_type)
            self.last_sent = mav.MAVLink_mission_item_int_message(
                SYSID, 1, i.seq, i.frame, i.command, i.current, i.autocontinue, *fields
            )
            self.outbox.append(self.last_sent)
        elif kind == "MISSION_ACK":
            self.acks.append(msg.type)
        elif kind == "MISSION_COUNT":
            self.count = msg.count
        elif kind == "MISSION_ITEM_INT":
            self.downloaded[msg.seq] = item_from_message(msg)

    def poll_download(self) -> None:
        """Request missing items (the GCS drives downloads); called on its own timer."""
        if self.count is None:
            self.start_download(self.mission_type)
            return
        missing = [s for s in range(self.count) if s not in self.downloaded]
        for s in missing[:1]:
            self.outbox.append(
                mav.MAVLink_mission_request_int_message(SYSID, 1, s, self.mission_type)
            )


def run(
    store: MissionStore,
    gcs: GcsStub,
    link: Link,
    seconds: float,
    t0: float = 0.0,
    poll: bool = False,
    stop=None,
) -> float:  # noqa: ANN001
    codec = Codec(SYSID)
    t = t0
    next_poll = t0
    while t < t0 + seconds:
        for msg in gcs.outbox:
            link.send(gcs.codec.encode(msg), "vehicle", t)
        gcs.outbox.clear()
        out: list[object] = []
        for data, to in link.due(t):
            if to == "vehicle":
                for m in codec.decode(data):
                    out += store.receive(m, t)
            else:
                for m in gcs.codec.decode(data):
                    gcs.last_heard_s = t
                    gcs.handle(m)
        out += store.on_timer(t)
        for m in out:
            link.send(codec.encode(m), "gcs", t)
        gcs.tick(t)
        if poll and t >= next_poll:
            gcs.poll_download()
            next_poll = t + 0.3
        if stop is not None and stop():
            return t
        t += 0.02
    return t


def new_store(**kw: object) -> MissionStore:
    return MissionStore(SYSID, home_item=lambda: HOME, **kw)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_upload_and_download_over_lossy_duplicating_reordering_link(seed: int) -> None:
    store = new_store()
    gcs = GcsStub()
    link = Link(np.random.default_rng(seed), loss=0.2, dup=0.2, reorder=0.3)
    items = mission(12)
    gcs.start_upload(items)
    t = run(store, gcs, link, 30.0, stop=lambda: bool(gcs.acks))
    assert gcs.acks[:1] == [it.MISSION_ACCEPTED]
    stored = store.items(0)
    assert stored[0] == HOME  # the placeholder was discarded, home served instead
    assert stored[1:] == items[1:]
    gcs.start_download()
    run(
        store,
        gcs,
        link,
        30.0,
        t0=t,
        poll=True,
        stop=lambda: gcs.count is not None and len(gcs.downloaded) == gcs.count,
    )
    assert gcs.count == 12
    assert [gcs.downloaded[s] for s in range(1, 12)] == items[1:]
    assert gcs.downloaded[0].x == HOME.x and gcs.downloaded[0].z == HOME.z


def test_second_uploader_is_denied_and_first_completes() -> None:
    store = new_store()
    a, b = GcsStub(255, 190), GcsStub(245, 190)
    link_a, link_b = Link(np.random.default_rng(0)), Link(np.random.default_rng(1))
    a.start_upload(mission(5))
    # Let the first upload begin (its COUNT reaches the vehicle), then the intruder starts.
    codec = Codec(SYSID)
    first = store.receive(Codec(SYSID).decode(a.codec.encode(a.outbox.pop()))[0], 0.0)
    assert first[0].get_type() == "MISSION_REQUEST_INT"
    a.handle(first[0])
    b.start_upload(mission(3, lat0=400000000))
    denied = store.receive(codec.decode(b.codec.encode(b.outbox.pop()))[0], 0.1)
    assert denied[0].get_type() == "MISSION_ACK" and denied[0].type == it.MISSION_DENIED
    run(store, a, link_a, 10.0, t0=0.2, stop=lambda: bool(a.acks))
    assert a.acks == [it.MISSION_ACCEPTED] and len(store.items(0)) == 5
    assert link_b.n == 0


def test_stalled_upload_is_cancelled_and_old_mission_kept() -> None:
    store = new_store(stall_s=8.0)
    gcs = GcsStub()
    gcs.start_upload(mission(6))
    run(store, gcs, Link(np.random.default_rng(0)), 10.0, stop=lambda: bool(gcs.acks))
    old = store.items(0)
    old_id = store.opaque_id(0)
    # A GCS that goes silent after three items.
    gcs2 = GcsStub()
    gcs2.upload = mission(9, lat0=400000000)
    requests = 0
    codec = Codec(SYSID)
    out = store.receive(
        codec.decode(gcs2.codec.encode(mav.MAVLink_mission_count_message(SYSID, 1, 9, 0)))[0], 20.0
    )
    t = 20.0
    for _ in range(3):
        gcs2.handle(out[0])
        out = store.receive(codec.decode(gcs2.codec.encode(gcs2.outbox.pop()))[0], t)
    cancelled = []
    while t < 40.0 and not cancelled:
        t += 0.1
        for m in store.on_timer(t):
            if m.get_type() == "MISSION_REQUEST_INT":
                requests += 1
                assert m.seq == 3  # re-requests the item it is waiting for
            else:
                cancelled.append(m)
    assert cancelled and cancelled[0].type == it.MISSION_OPERATION_CANCELLED
    assert 27.9 <= t <= 28.5 and requests >= 5
    assert store.items(0) == old and store.opaque_id(0) == old_id


def test_repeated_last_item_gets_the_ack_again() -> None:
    store = new_store()
    gcs = GcsStub()
    gcs.start_upload(mission(4))
    run(store, gcs, Link(np.random.default_rng(0)), 5.0, stop=lambda: bool(gcs.acks))
    last = mission(4)[3]
    codec = Codec(SYSID)
    again = mav.MAVLink_mission_item_int_message(
        SYSID, 1, 3, last.frame, last.command, 0, 1, 0, 2.0, 0, 0, last.x, last.y, last.z, 0
    )
    out = store.receive(codec.decode(gcs.codec.encode(again))[0], 6.0)
    assert [m.get_type() for m in out] == ["MISSION_ACK"] and out[0].type == it.MISSION_ACCEPTED
    assert out[0]._opaque_id == store.opaque_id(0) != 0


def test_opaque_id_on_count_and_ack_and_changes_with_content() -> None:
    store = new_store()
    gcs = GcsStub()
    codec = Codec(SYSID)
    gcs.start_upload(mission(4))
    run(store, gcs, Link(np.random.default_rng(0)), 5.0, stop=lambda: bool(gcs.acks))
    first = store.opaque_id(0)
    count = store.receive(
        codec.decode(gcs.codec.encode(mav.MAVLink_mission_request_list_message(SYSID, 1, 0)))[0],
        9.0,
    )
    assert count[0].count == 4 and count[0]._opaque_id == first != 0
    gcs.acks.clear()
    gcs.start_upload(mission(4, lat0=400000000))
    run(store, gcs, Link(np.random.default_rng(0)), 5.0, t0=10.0, stop=lambda: bool(gcs.acks))
    assert store.opaque_id(0) not in (0, first)


def test_no_space_bad_frame_and_bad_polygon_leave_store_intact() -> None:
    store = new_store(limits={0: 10, 1: 8, 2: 4})
    codec = Codec(SYSID)
    gcs = GcsStub()

    def send(msg: object, now: float = 0.0) -> list[object]:
        return store.receive(codec.decode(gcs.codec.encode(msg))[0], now)

    out = send(mav.MAVLink_mission_count_message(SYSID, 1, 11, 0))
    assert out[0].type == it.MISSION_NO_SPACE
    # LOCAL_NED frame (1) is refused with UNSUPPORTED_FRAME.
    send(mav.MAVLink_mission_count_message(SYSID, 1, 2, 0))
    send(mav.MAVLink_mission_item_int_message(SYSID, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    out = send(
        mav.MAVLink_mission_item_int_message(SYSID, 1, 1, 1, 16, 0, 1, 0, 0, 0, 0, 5, 5, 5, 0)
    )
    assert out[0].type == it.MISSION_UNSUPPORTED_FRAME and store.items(0) == []
    # A fence polygon with two vertices.
    send(mav.MAVLink_mission_count_message(SYSID, 1, 2, 1))
    for s in range(2):
        out = send(
            mav.MAVLink_mission_item_int_message(
                SYSID, 1, s, 5, 5001, 0, 1, 2, 0, 0, 0, 473977420 + s * 1000, 85455940, 0, 1
            )
        )
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == it.MISSION_ERROR
    assert store.items(1) == []
    # A valid triangle is accepted and reported as changed.
    store.drain_changes()
    send(mav.MAVLink_mission_count_message(SYSID, 1, 3, 1))
    for s, (dx, dy) in enumerate([(0, 0), (1000, 0), (0, 1000)]):
        out = send(
            mav.MAVLink_mission_item_int_message(
                SYSID, 1, s, 5, 5001, 0, 1, 3, 0, 0, 0, 473977420 + dx, 85455940 + dy, 0, 1
            )
        )
    assert out[0].type == it.MISSION_ACCEPTED and len(store.items(1)) == 3
    assert store.drain_changes() == [1]


def test_legacy_requests_legacy_items_clear_all_and_other_targets() -> None:
    store = new_store(legacy_requests=True)
    codec = Codec(SYSID)
    gcs = GcsStub()

    def send(msg: object, now: float = 0.0) -> list[object]:
        return store.receive(codec.decode(gcs.codec.encode(msg))[0], now)

    out = send(mav.MAVLink_mission_count_message(SYSID, 1, 2, 0))
    assert out[0].get_type() == "MISSION_REQUEST"
    send(mav.MAVLink_mission_item_message(SYSID, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    out = send(
        mav.MAVLink_mission_item_message(SYSID, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, 47.5, 8.25, 30, 0)
    )
    assert out[0].type == it.MISSION_ACCEPTED
    assert store.items(0)[1].x == 475000000 and store.items(0)[1].y == 82500000
    # A message for another vehicle is ignored and counted.
    assert send(mav.MAVLink_mission_request_list_message(SYSID + 1, 1, 0)) == []
    assert store.counters["ignored"] == 1
    store.mission_busy = True
    assert send(mav.MAVLink_mission_clear_all_message(SYSID, 1, 255))[0].type == it.MISSION_DENIED
    store.mission_busy = False
    assert send(mav.MAVLink_mission_clear_all_message(SYSID, 1, 255))[0].type == it.MISSION_ACCEPTED
    assert store.items(0) == []


def test_ardupilot_frames_option_maps_downloads() -> None:
    store = new_store(ardupilot_frames=True)
    codec = Codec(SYSID)
    gcs = GcsStub()
    rows = mission(3) + [it.MissionItem(3, 2, it.DO_CHANGE_SPEED, param2=7.0, x=5, y=6, z=1.0)]
    gcs.start_upload(rows)
    run(store, gcs, Link(np.random.default_rng(0)), 5.0, stop=lambda: bool(gcs.acks))
    assert store.items(0)[1].frame == 6  # stored as sent

    def fetch(seq: int) -> object:
        msg = mav.MAVLink_mission_request_int_message(SYSID, 1, seq, 0)
        return store.receive(codec.decode(gcs.codec.encode(msg))[0], 9.0)[0]

    assert fetch(1).frame == 3 and fetch(1).x == rows[1].x
    do = fetch(3)
    assert (do.frame, do.x, do.y, do.z, do.param2) == (0, 0, 0, 0.0, 7.0)


@pytest.mark.parametrize("t0", [0.1, 0.7, 1e5 + 0.3, 123456.789])
def test_timer_fired_at_its_own_deadline_always_acts(t0: float) -> None:
    # An event loop sleeps until deadline() and calls on_timer(deadline()); if that call did
    # nothing (float rounding in now - last >= d), the loop would spin on the same deadline.
    store = new_store(rerequest_s=0.1, stall_s=0.3)
    gcs = GcsStub()
    codec = Codec(SYSID)
    count = mav.MAVLink_mission_count_message(SYSID, 1, 3, 0)
    store.receive(codec.decode(gcs.codec.encode(count))[0], t0)
    kinds = []
    for _ in range(10):
        d = store.deadline()
        if d is None:
            break
        out = store.on_timer(d)
        assert out, f"nothing happened at deadline {d!r}"
        kinds.extend(m.get_type() for m in out)
    assert kinds[-1] == "MISSION_ACK" and "MISSION_REQUEST_INT" in kinds


def test_opaque_id_is_zero_only_when_nothing_is_loaded() -> None:
    from vehicles_sim.mission_store import opaque_id

    assert opaque_id([]) == 0  # MISSION_CURRENT: 0 = no mission loaded
    assert opaque_id(mission(1)) != 0
    assert new_store().opaque_id(it.FENCE) == 0


@pytest.mark.parametrize(
    ("mission_type", "lat", "lon", "result"),
    [
        (it.MISSION, 1e30, 8.5, it.MISSION_INVALID_PARAM5_X),  # off the globe, beyond int32 degE7
        (it.MISSION, 91.0, 8.5, it.MISSION_INVALID_PARAM5_X),
        (it.RALLY, 47.4, -1e30, it.MISSION_INVALID_PARAM6_Y),
    ],
)
def test_legacy_item_off_the_globe_ends_the_upload_with_invalid_param(
    mission_type: int, lat: float, lon: float, result: int
) -> None:
    store = new_store()
    gcs, codec = Codec(255, 190), Codec(SYSID)

    def send(msg: object, t: float) -> list[object]:
        return store.receive(codec.decode(gcs.encode(msg))[0], t)

    seq = 1 if mission_type == it.MISSION else 0  # seq 0 of a mission is the home placeholder
    send(mav.MAVLink_mission_count_message(SYSID, 1, seq + 1, mission_type), 0.0)
    if seq:
        send(
            mav.MAVLink_mission_item_message(SYSID, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0), 0.1
        )
    bad = mav.MAVLink_mission_item_message(
        SYSID, 1, seq, 3, 16, 0, 1, 0, 0, 0, 0, lat, lon, 20.0, mission_type
    )
    out = send(bad, 0.2)
    assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", result)]
    assert not store.uploading and store.items(mission_type) == []
