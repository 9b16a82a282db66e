"""VehicleControl + machines adapter against the simulator's pure mission store, in memory.

Frames are really encoded and decoded on both sides; the 'link' is a queue on the event loop that
can duplicate packets. No sockets.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.link import Link, mavlink2, new_codec
from gcs_planner.daemon.registry import Registry
from gcs_planner.daemon.vehicle import MODE_CONFIRM_S, FlownMission, VehicleControl
from gcs_planner.errors import CommandError, MissionTransferError
from gcs_planner.mavlink.items import MissionItem, mission_items_from_waypoints, waypoint_seqs
from gcs_planner.mavlink.link_quality import LinkQuality
from gcs_planner.mission.model import Vehicle
from gcs_planner.supervisor import vehicle_mission as vm
from gcs_planner.supervisor.lifecycle import LaunchRefused, Phase
from gcs_planner.world.geodesy import Origin
from vehicles_sim import items as vit
from vehicles_sim.codec import Codec as SimCodec
from vehicles_sim.mission_store import MissionStore

ORIGIN = Origin(47.397742, 8.545594, 488.0)
VEHICLE = Vehicle("uav1", 1, np.zeros(3), np.array([500.0, 500, 40]), 4, 12, 4000, 15)


class MemoryHub:
    """Stands in for LinkHub: our messages go, encoded, to a MissionStore; its answers come back."""

    def __init__(self, store: MissionStore, registry_box: list, duplicate: bool = False) -> None:
        self.store = store
        self.box = registry_box
        self.duplicate = duplicate
        self.enc = mavlink2.MAVLink(None, 255, 190)
        self.store_parser = mavlink2.MAVLink(None)
        self.sim = SimCodec(1)
        self.back = new_codec()
        self.sent: list[str] = []
        self.drop_acks = 0
        self.ack_commands = False
        self.link = LinkQuality()

    def subscribe(self, fn):
        return lambda: None

    def quality(self, sysid: int) -> LinkQuality:
        return self.link

    def link_quality(self, sysid: int) -> dict:
        return self.link.as_dict()

    def send(self, msg, sysid: int) -> bool:
        self.sent.append(msg.get_type())
        if msg.get_type() == "COMMAND_LONG" and self.ack_commands:
            # an autopilot that ACCEPTs every command but never changes its mode
            ack = mavlink2.MAVLink_command_ack_message(msg.command, 0, 0, 0, 255, 190)
            data = ack.pack(mavlink2.MAVLink(None, 1, 1))
            asyncio.get_running_loop().call_later(0.001, self._answer, data)
            return True
        frame = msg.pack(self.enc)
        loop = asyncio.get_running_loop()
        for copy in range(2 if self.duplicate else 1):
            loop.call_later(0.001 * (copy + 1), self._deliver, frame)
        return True

    def _deliver(self, frame: bytes) -> None:
        now = asyncio.get_running_loop().time()
        for m in self.store_parser.parse_buffer(frame) or []:
            for out in self.store.receive(m, now):
                if out.get_type() == "MISSION_ACK" and self.drop_acks > 0:
                    self.drop_acks -= 1
                    continue
                data = self.sim.encode(out)
                asyncio.get_running_loop().call_later(0.001, self._answer, data)

    def _answer(self, data: bytes) -> None:
        for m in self.back.decode(data):
            self.box[0]._on_message(m)


def _home() -> vit.MissionItem:
    return vit.MissionItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 473977420, 85455940, 488.0, 0)


def _setup(duplicate: bool = False):
    store = MissionStore(1, _home, rerequest_s=0.05)
    box: list = []
    hub = MemoryHub(store, box, duplicate)
    reg = Registry(hub, {1: "uav1"}, ORIGIN)  # type: ignore[arg-type]
    box.append(reg)
    vc = VehicleControl(VEHICLE, reg.tracks[1], hub, reg)  # type: ignore[arg-type]
    return store, hub, reg, vc


def _items() -> list[MissionItem]:
    wps = np.array([[0.0, 0, 0], [100, 0, 30], [200, 100, 40], [500, 500, 40]])
    return mission_items_from_waypoints(wps, 9.0, VEHICLE, ORIGIN, takeoff=True)


@pytest.mark.timeout(10)
@pytest.mark.parametrize("duplicate", [False, True])
def test_upload_is_verified_by_download(duplicate: bool) -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup(duplicate)
        items = _items()
        await vc.upload_verified(items)
        stored = store.items(0)
        assert len(stored) == len(items)
        assert [s.command for s in stored[1:]] == [i.command for i in items[1:]]
        assert "MISSION_REQUEST_LIST" in hub.sent  # no streamed opaque id: verified by download
        assert vc.verified_by_download == 1

    asyncio.run(main())


@pytest.mark.timeout(10)
def test_lost_final_ack_is_recovered_by_resending_the_last_item() -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup()
        hub.drop_acks = 1  # the final ACK is lost: we resend the last item, the store ACKs again
        up_items = _items()
        await vc.upload_verified(up_items)
        assert len(store.items(0)) == len(up_items)

    asyncio.run(main())


@pytest.mark.timeout(10)
def test_denied_upload_raises_with_result() -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup()
        # another ground station is mid-upload: the store denies us
        other = mavlink2.MAVLink(None, 245, 190)
        count = mavlink2.MAVLink_mission_count_message(1, 1, 5, 0)
        p = mavlink2.MAVLink(None)
        for m in p.parse_buffer(count.pack(other)):
            store.receive(m, asyncio.get_running_loop().time())
        with pytest.raises(MissionTransferError) as err:
            await vc.upload_verified(_items())
        assert err.value.result == 14 and err.value.sysid == 1

    asyncio.run(main())


def test_flown_mission_maps_seqs_to_plan_waypoints() -> None:
    items = _items()
    wps = np.array([[0.0, 0, 0], [100, 0, 30], [200, 100, 40], [500, 500, 40]])
    fm = FlownMission(1, items, wps, 1)
    seqs = waypoint_seqs(items)
    assert fm.next_waypoint_index(1) == 1  # on the takeoff: flying to the first waypoint
    assert [fm.next_waypoint_index(s) for s in seqs] == [1, 2, 3]
    assert fm.next_waypoint_index(seqs[-1] + 1) == 3  # landing at the goal
    assert fm.goal_seq == seqs[-1]
    assert isinstance(Link, type)


async def _verified(vc: VehicleControl) -> None:
    """vc holds a mission uploaded and verified through the store, as sync._apply leaves it."""
    items = _items()
    wps = np.array([[0.0, 0, 0], [100, 0, 30], [200, 100, 40], [500, 500, 40]])
    await vc.upload_verified(items)
    vc.mission = FlownMission(1, items, wps, 1)
    for ev in (
        vm.Syncing(0.0),
        vm.Wanted(0.0, 1),
        vm.UploadStarted(0.0, 1),
        vm.UploadVerified(0.0, 1),
    ):
        vc.mission_state.handle(ev)
    assert vc.mission_state.verified


@pytest.mark.timeout(10)
def test_launch_refused_without_a_verified_mission() -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup()
        with pytest.raises(LaunchRefused, match="no verified mission"):
            await vc.launch(asyncio.get_running_loop().time() + 5)
        assert "COMMAND_LONG" not in hub.sent  # not even the mode for arming
        assert vc.lifecycle.phase is Phase.WAITING  # may be launched once a mission is verified

    asyncio.run(main())


@pytest.mark.timeout(10)
def test_launch_refused_when_the_mission_is_lost_while_it_waits_for_the_lock() -> None:
    """A resync during readiness holds the lock, fails its re-upload and drops the mission: the
    launch queued behind it must not arm on what the vehicle holds now."""

    async def main() -> None:
        store, hub, reg, vc = _setup()
        await _verified(vc)
        async with vc.lock:
            launch = asyncio.create_task(vc.launch(asyncio.get_running_loop().time() + 5))
            await asyncio.sleep(0.01)
            assert not launch.done()  # waiting for the lock
            vc.mission = None  # sync._apply: the re-upload started...
            vc.mission_state.handle(vm.UploadStarted(1.0, 1))
            vc.mission_state.handle(vm.UploadFailed(1.0, 1, airborne=False, held=False))
        with pytest.raises(LaunchRefused, match="no verified mission"):
            await launch
        assert "COMMAND_LONG" not in hub.sent

    asyncio.run(main())


@pytest.mark.timeout(10)
def test_launch_with_a_verified_mission_goes_on_to_the_mode_command() -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup()
        await _verified(vc)
        launch = asyncio.create_task(vc.launch(asyncio.get_running_loop().time() + 5))
        while "COMMAND_LONG" not in hub.sent and not launch.done():
            await asyncio.sleep(0.01)
        assert "COMMAND_LONG" in hub.sent  # the store never answers it: stop here
        launch.cancel()
        with pytest.raises(asyncio.CancelledError):
            await launch

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_a_mode_change_the_heartbeat_never_shows_is_an_error_and_not_held() -> None:
    async def main() -> None:
        store, hub, reg, vc = _setup()
        hub.ack_commands = True
        with pytest.raises(CommandError, match="not confirmed by its heartbeat"):
            await vc.hold()
        assert "COMMAND_LONG" in hub.sent  # it was asked, and ACKed
        assert not vc.held  # so the supervisor orders the hold again

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_a_mode_change_not_shown_in_time_is_asked_for_again_and_then_confirmed() -> None:
    # under load (or a lossy link) the heartbeat that shows the new mode comes late, or the
    # change itself was lost: the mode is asked for once more before it is called refused
    async def main() -> None:
        store, hub, reg, vc = _setup()
        hub.ack_commands = True
        want = vc.mode_for(FlightRole.HOLD).custom_mode
        asks = []

        def send(msg, sysid: int) -> bool:  # noqa: ANN001
            if msg.get_type() == "COMMAND_LONG":
                asks.append(asyncio.get_running_loop().time())
                if len(asks) == 2:  # the second request is flown (the first one was lost)
                    vc.track.custom_mode = want
            return MemoryHub.send(hub, msg, sysid)

        hub.send = send  # type: ignore[method-assign]
        await vc.hold()
        assert vc.held and len(asks) == 2
        assert asks[1] - asks[0] >= vc.mode_confirm_s() - 0.1

    asyncio.run(main())


def test_the_mode_confirmation_window_grows_with_the_links_heartbeat_gaps() -> None:
    store, hub, reg, vc = _setup()
    assert vc.mode_confirm_s() == MODE_CONFIRM_S
    for k in range(40):  # a heartbeat every 2.5 s
        vc.track.link.heartbeat(2.5 * k)
    assert vc.mode_confirm_s() == pytest.approx(7.5)


@pytest.mark.timeout(20)
def test_an_unanswered_parameter_read_is_a_parameter_error_not_a_mission_transfer() -> None:
    """The store answers no PARAM_REQUEST_READ: the optional read gives None, and a retried
    read fails as a parameter transfer (the log says so), not as a mission transfer."""
    from gcs_planner.errors import ParameterError
    from gcs_planner.mavlink.param import ParamRead
    from gcs_planner.mavlink.retry import PARAMS

    async def main() -> None:
        store, hub, reg, vc = _setup()
        assert await vc.read_optional_params([("WPNAV_ACCEL", 0.01)]) is None
        with pytest.raises(ParameterError) as err:
            await vc.retrying(
                lambda: ParamRead(
                    "WPNAV_ACCEL", target_system=1, target_component=1, max_retries=1
                ),
                PARAMS.with_attempts(2),
                "reading WPNAV_ACCEL",
            )
        assert err.value.sysid == 1 and "parameter transfer failed" in str(err.value)
        assert not isinstance(err.value, MissionTransferError)

    asyncio.run(main())
