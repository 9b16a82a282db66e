"""MAVProxy routes between a pymavlink client and a vehicles-sim vehicle (upload, download, arm).

vehicle --(gcs address)--> MAVProxy --master=udpin:P1 --out=udpout:P2 --> client udpin:P2
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from mavproxy_peer import start_mavproxy, stop_mavproxy  # noqa: E402
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
pytestmark = pytest.mark.timeout(90)
LAT, LON, ALT = 47.397742, 8.545594, 488.0


def items() -> list[tuple[int, int, int, int, float, float]]:
    """(frame, command, x, y, z, param2) rows; seq 0 is the home placeholder."""
    lat7, lon7 = int(LAT * 1e7), int(LON * 1e7)
    return [
        (0, 16, 0, 0, 0.0, 0.0),
        (3, 22, 0, 0, 10.0, 0.0),
        (3, 16, lat7 + 3000, lon7, 20.0, 2.0),
        (3, 16, lat7 + 3000, lon7 + 4000, 25.0, 3.0),
        (3, 21, lat7, lon7, 0.0, 0.0),
    ]


def upload(conn: mavutil.mavfile, rows: list[tuple[int, int, int, int, float, float]]) -> int:
    conn.mav.mission_count_send(1, 1, len(rows), 0)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        m = conn.recv_match(
            type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1
        )
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return int(m.type)
        frame, cmd, x, y, z, p2 = rows[m.seq]
        conn.mav.mission_item_int_send(1, 1, m.seq, frame, cmd, 0, 1, 0, p2, 0, 0, x, y, z, 0)
    raise AssertionError("upload through MAVProxy timed out")


def download(conn: mavutil.mavfile) -> list[object]:
    conn.mav.mission_request_list_send(1, 1, 0)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
    assert count is not None, "no MISSION_COUNT through MAVProxy"
    got: dict[int, object] = {}
    deadline = time.monotonic() + 20
    while len(got) < count.count and time.monotonic() < deadline:
        seq = min(set(range(count.count)) - set(got))
        conn.mav.mission_request_int_send(1, 1, seq, 0)
        m = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=1)
        if m is not None:
            got[m.seq] = m
    conn.mav.mission_ack_send(1, 1, 0, 0)
    return [got[s] for s in sorted(got)]


def test_mavproxy_routes_upload_download_and_commands(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    master_port, out_port = free_udp_port(), free_udp_port()
    ports_file = tmp_path / "ports.json"
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vehicles_sim.cli",
            "--vehicles",
            "1",
            "--origin",
            f"{LAT},{LON},{ALT}",
            "--base-port",
            "0",
            "--ports-file",
            str(ports_file),
            "--gcs",
            f"127.0.0.1:{master_port}",
            "--speedup",
            "10",
        ],  # fmt: skip
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    proxy = None
    conn = None
    try:
        proxy = start_mavproxy(master_port, out_port, tmp_path)
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{out_port}", source_system=255, source_component=190
        )
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
        if hb is None and proxy.poll() is not None:
            pytest.skip(f"MAVProxy exited at start: {proxy.communicate()[0].decode()[-500:]}")
        assert hb is not None and hb.get_srcSystem() == 1 and hb.autopilot == 3

        rows = items()
        assert upload(conn, rows) == 0
        stored = download(conn)
        assert len(stored) == len(rows)
        assert stored[0].frame == 0 and stored[0].x == int(round(LAT * 1e7))  # the real home
        for (frame, cmd, x, y, z, p2), got in zip(rows[1:], stored[1:], strict=True):
            assert (got.frame, got.command, got.x, got.y) == (frame, cmd, x, y)
            assert got.z == pytest.approx(z) and got.param2 == pytest.approx(p2)

        conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)  # GUIDED
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == 176 and ack.result == 0
        deadline = time.monotonic() + 10
        mode = None
        while time.monotonic() < deadline and mode != 4:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            mode = hb.custom_mode if hb is not None and hb.get_srcSystem() == 1 else mode
        assert mode == 4
    finally:
        if conn is not None:
            conn.close()
        if proxy is not None:
            stop_mavproxy(proxy)
        sim.terminate()
        try:
            _, err = sim.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()  # never leak the simulator; the returncode check below then fails
            _, err = sim.communicate()
    assert sim.returncode == 0, err.decode()[-2000:]
    assert b"mission stored, 5 items" in err
    assert json.loads(ports_file.read_text())
