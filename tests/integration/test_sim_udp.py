"""vehicles-sim as a real subprocess over UDP, driven by pymavlink like MAVProxy's wp module."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
MISSION_YAML = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"
ORIGIN = (47.397742, 8.545594, 488.0)

pytestmark = pytest.mark.timeout(90)


def start_sim(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[bytes], dict[int, int]]:
    ports_file = tmp_path / "ports.json"
    cmd = [
        sys.executable,
        "-m",
        "vehicles_sim.cli",
        *extra,
        "--base-port",
        "0",
        "--ports-file",
        str(ports_file),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 20
    while not ports_file.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(
                f"simulator did not start: {proc.communicate()[1].decode()[-2000:]}"
            )
        time.sleep(0.05)
    return proc, {int(k): v for k, v in json.loads(ports_file.read_text()).items()}


@pytest.fixture
def sim(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> Iterator[tuple[subprocess.Popen[bytes], dict[int, int], int]]:
    gcs_port = free_udp_port()
    proc, ports = start_sim(
        tmp_path,
        str(MISSION_YAML),
        "--speedup",
        "25",
        "--gcs",
        f"127.0.0.1:{gcs_port}",
        "--track-file",
        str(tmp_path / "truth.jsonl"),
    )
    try:
        yield proc, ports, gcs_port
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def connect(port: int, sysid: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
    )
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # GCS heartbeat: the vehicle learns our address
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == sysid:
            conn.target_system, conn.target_component = sysid, 1
            return conn
    raise AssertionError("no heartbeat from the vehicle")


def enu_item(seq: int, cmd: int, e: float, n: float, u: float, **p: float) -> dict[str, float]:
    from vehicles_sim.geo import GeoOrigin, enu_to_lla  # test helper only

    lat, lon, _ = enu_to_lla([e, n, u], GeoOrigin(*ORIGIN))
    return {
        "seq": seq,
        "frame": 6,
        "command": cmd,
        "x": int(round(lat * 1e7)),
        "y": int(round(lon * 1e7)),
        "z": u,
        **p,
    }


def mission_items() -> list[dict[str, float]]:
    return [
        {"seq": 0, "frame": 0, "command": 16, "x": 0, "y": 0, "z": 0},  # home placeholder
        {"seq": 1, "frame": 3, "command": 22, "x": 0, "y": 0, "z": 15.0},
        {
            "seq": 2,
            "frame": 2,
            "command": 178,
            "x": 0,
            "y": 0,
            "z": 0,
            "param1": 1,
            "param2": 12.0,
            "param3": -1,
        },
        enu_item(3, 16, 60, 0, 20, param2=2.0),
        enu_item(4, 16, 60, 60, 25, param2=2.0),
        enu_item(5, 16, 0, 60, 25, param2=2.0),
        enu_item(6, 21, 5, 5, 0),
    ]


def send_item(conn: mavutil.mavfile, item: dict[str, float], mission_type: int = 0) -> None:
    conn.mav.mission_item_int_send(
        conn.target_system, 1, int(item["seq"]), int(item["frame"]), int(item["command"]), 0, 1,
        float(item.get("param1", 0)), float(item.get("param2", 0)), float(item.get("param3", 0)),
        float(item.get("param4", 0)), int(item["x"]), int(item["y"]), float(item["z"]), mission_type,
    )  # fmt: skip


def upload(conn: mavutil.mavfile, items: list[dict[str, float]], mission_type: int = 0) -> int:
    """The wp-module loop: send COUNT, answer each request, until the ACK (retries on silence)."""
    conn.mav.mission_count_send(conn.target_system, 1, len(items), mission_type)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        m = conn.recv_match(
            type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1
        )
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return int(m.type)
        if m.mission_type == mission_type:
            send_item(conn, items[m.seq], mission_type)
    raise AssertionError("upload timed out")


def download(conn: mavutil.mavfile, mission_type: int = 0) -> list[object]:
    conn.mav.mission_request_list_send(conn.target_system, 1, mission_type)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
    assert count is not None
    got: dict[int, object] = {}
    deadline = time.monotonic() + 20
    while len(got) < count.count and time.monotonic() < deadline:
        seq = min(set(range(count.count)) - set(got))
        conn.mav.mission_request_int_send(conn.target_system, 1, seq, mission_type)
        m = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=1)
        if m is not None and m.mission_type == mission_type:
            got[m.seq] = m
    conn.mav.mission_ack_send(conn.target_system, 1, 0, mission_type)
    return [got[s] for s in range(count.count)]


def command(conn: mavutil.mavfile, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(5):
        conn.mav.command_long_send(conn.target_system, 1, cmd, confirmation, *p)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
        if ack is not None and ack.command == cmd:
            return int(ack.result)
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


def test_upload_download_fly_mission_and_exit_cleanly(
    sim: tuple[subprocess.Popen[bytes], dict[int, int], int], tmp_path: Path
) -> None:
    proc, ports, gcs_port = sim
    assert sorted(ports) == [1, 2, 3]
    # The vehicles also stream to the configured ground-station address.
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        listener.bind(("127.0.0.1", gcs_port))
        listener.settimeout(3)
        data, _ = listener.recvfrom(2048)
        assert data[0] == 0xFD  # MAVLink 2
    finally:
        listener.close()

    conn = connect(ports[2], 2)
    items = mission_items()
    assert upload(conn, items) == 0
    stored = download(conn)
    assert len(stored) == len(items)
    assert stored[0].x != 0 and stored[0].frame == 0  # seq 0 is the real home
    for want, got in zip(items[1:], stored[1:], strict=True):
        assert (got.command, got.frame, got.x, got.y) == (
            want["command"],
            want["frame"],
            want["x"],
            want["y"],
        )
        assert got.z == pytest.approx(want["z"]) and got.param2 == pytest.approx(
            want.get("param2", 0)
        )

    # Garbage on the vehicle's port is ignored, and so is a command for another system.
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for blob in (b"\xfd\x09garbage", os.urandom(300), b"\xfe" * 40, b""):
            raw.sendto(blob, ("127.0.0.1", ports[2]))
    finally:
        raw.close()
    conn.mav.command_long_send(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm sysid 3 through vehicle 2
    assert command(conn, 176, 1, 4) == 0  # GUIDED
    assert command(conn, 400, 1) == 0  # arm
    assert command(conn, 176, 1, 3) == 0  # AUTO starts the mission
    reached: list[int] = []
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and (not reached or reached[-1] != 6):
        m = conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=1)
        if m is not None and m.get_srcSystem() == 2:
            reached.append(m.seq)
    assert reached == [1, 2, 3, 4, 5, 6]
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
    assert hb is not None and not hb.base_mode & 128  # disarmed after landing
    conn.close()

    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err.decode()[-2000:]
    log = err.decode()
    assert "reached item 6" in log and "ARMED" in log
    assert "uav3: ARMED" not in log  # the command for sysid 3 sent to vehicle 2 was not obeyed
    # --track-file: the true positions, in simulated time; only vehicle 2 flew
    lines = [json.loads(x) for x in (tmp_path / "truth.jsonl").read_text().splitlines()]
    t = [x["t_s"] for x in lines]
    assert len(lines) > 20 and t == sorted(t) and t[-1] > 20.0
    up = {s: max(x["enu_m"][s][2] for x in lines) for s in ("1", "2", "3")}
    assert up["2"] > 5.0 and up["1"] == 0.0 and up["3"] == 0.0, up


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("origin: {lat_deg: 1}\nvehicles: []\n")
    r = subprocess.run(
        [sys.executable, "-m", "vehicles_sim.cli", str(bad)], capture_output=True, timeout=30
    )
    assert r.returncode == 2 and b"origin" in r.stderr and b"Traceback" not in r.stderr


def test_sigint_exits_cleanly(tmp_path: Path) -> None:
    proc, ports = start_sim(tmp_path, "--vehicles", "2", "--origin", "47.39,8.54", "--gcs", "none")
    try:
        assert sorted(ports) == [1, 2] and ports[1] != ports[2]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0 and b"Traceback" not in err
