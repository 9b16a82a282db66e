"""How a copter told to hold (BRAKE) comes to rest: ArduCopter SITL and vehicles_sim (run by hand).

One copter of each takes off in GUIDED, flies straight at each speed of ``--speeds`` until it is
steady (at that speed, or as fast as GUIDED flies it), and is switched to BRAKE. From its LOCAL_POSITION_NED stream: how far it flew on along its
line before it came to rest, how long until it was slower than 0.3 m/s (the daemon's "stopped"),
and the daemon's bound of that distance for an ArduPilot vehicle (``autopilots.ardupilot``'s
hold model through ``supervisor.hold.braking_distance_m``), which must not be smaller.

    python bench/brake.py [--speeds 1.5,3,5,7,10] [--speedup 5] [--only sitl|sim]

Prints a Markdown table. SITL is ``../shared/ardupilot-sitl/arducopter`` (or ``GCS_PLANNER_SITL``).

SITL flies a speed above its WPNAV_SPEED (default 10 m/s) only with its limits raised first: before
such a run WPNAV_SPEED is set to that speed + 2 m/s and ANGLE_MAX (its lean limit, which really
caps it: at the default 30 degrees its "+" frame flies no faster than 10.2 m/s; 15 m/s takes about
45) to 55 degrees, each PARAM_SET confirmed by its PARAM_VALUE. Runs within the default fly with
the defaults (put back if an earlier run raised them). The table says what each rig really flew.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from gcs_planner.autopilots.ardupilot import ArduPilot
from gcs_planner.console import HelpFormatter
from gcs_planner.supervisor.hold import StopLimits, braking_distance_m

ROOT = Path(__file__).resolve().parents[1]
HOME = (47.397742, 8.545594, 488.0)
STOPPED_MPS = 0.3
# SITL, asked to fly faster than its WPNAV_SPEED: that speed + this, and ANGLE_MAX (centidegrees)
SPEED_MARGIN_MPS = 2.0
RAISED_ANGLE_MAX_CDEG = 5500.0
M = mavutil.mavlink
ACM = {name: num for num, name in mavutil.mode_mapping_acm.items()}


@dataclass
class Stop:
    speed_mps: float
    distance_m: float
    to_stopped_s: float  # vehicle seconds from the BRAKE request to slower than STOPPED_MPS
    profile: list[tuple[float, float, float]]  # (s since the request, metres on, speed m/s)
    raised: dict[str, float]  # parameters raised above their defaults for this run


def _free_instance() -> int:
    for i in range(20, 60):
        ok = True
        for port in (5760 + 10 * i, 5762 + 10 * i, 5763 + 10 * i):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind(("0.0.0.0", port))
                except OSError:
                    ok = False
        if ok:
            return i
    raise SystemExit("no free SITL instance ports")


@contextlib.contextmanager
def _process(cmd: list[str], cwd: str | None = None) -> Iterator[subprocess.Popen[bytes]]:
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)


@contextlib.contextmanager
def sim(speedup: float) -> Iterator[mavutil.mavfile]:
    """One vehicles_sim copter (its own process group) sending to a free UDP port of ours."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cmd = [sys.executable, "-m", "vehicles_sim.cli", "--vehicles", "1"]
    cmd += ["--origin", ",".join(str(x) for x in HOME), "--gcs", f"127.0.0.1:{port}"]
    cmd += ["--base-port", "0", "--speedup", str(speedup), "--telemetry-hz", "25"]
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
    )
    try:
        with _process(cmd):
            yield m
    finally:
        m.close()


@contextlib.contextmanager
def sitl(speedup: float) -> Iterator[mavutil.mavfile]:
    binary = Path(
        os.environ.get("GCS_PLANNER_SITL", ROOT.parent / "shared/ardupilot-sitl/arducopter")
    )
    if not binary.is_file():
        raise SystemExit(f"no ArduCopter SITL binary at {binary} (set GCS_PLANNER_SITL)")
    i = _free_instance()
    home = ",".join(str(x) for x in (*HOME, 0))
    with tempfile.TemporaryDirectory() as wd:
        cmd = (
            f"exec {binary} --model + --speedup {speedup} --defaults {binary.parent}/copter.parm "
            f"-I {i} --sysid 1 --home {home} --serial0 tcp:0"
        )
        with _process(["bash", "-c", cmd], cwd=wd):
            end = time.monotonic() + 20
            while True:
                try:
                    m = mavutil.mavlink_connection(
                        f"tcp:127.0.0.1:{5760 + 10 * i}",
                        source_system=255,
                        source_component=190,
                        autoreconnect=False,
                    )
                    break
                except OSError:
                    if time.monotonic() > end:
                        raise
                    time.sleep(0.2)
            try:
                yield m
            finally:
                m.close()


def _mode(m: mavutil.mavfile, name: str) -> None:
    m.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ACM[name])


def _goto(m: mavutil.mavfile, north_m: float, alt_m: float) -> None:
    """GUIDED: fly to ``north_m`` of home (SET_POSITION_TARGET_GLOBAL_INT)."""
    lat = HOME[0] + north_m / 111_320.0
    m.mav.set_position_target_global_int_send(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
        int(lat * 1e7), int(HOME[1] * 1e7), alt_m, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def _param(m: mavutil.mavfile, name: str, value: float | None = None) -> float:
    """Read ``name`` (PARAM_REQUEST_READ), or set it to ``value`` (PARAM_SET); its PARAM_VALUE."""
    for _ in range(10):
        if value is None:
            m.mav.param_request_read_send(1, 1, name.encode(), -1)
        else:
            m.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        end = time.monotonic() + 1.0
        while (left := end - time.monotonic()) > 0:
            p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=left)
            if p is not None and p.param_id == name:
                if value is None or abs(p.param_value - value) < 0.5:
                    return float(p.param_value)
                break  # not (yet) the value asked for: again
    raise RuntimeError(f"no PARAM_VALUE {name}" + ("" if value is None else f" = {value:g}"))


def _limits(
    m: mavutil.mavfile, v: float, defaults: dict[str, float], now: dict[str, float]
) -> dict[str, float]:
    """Set the SITL speed limits ``v`` needs (the defaults when within WPNAV_SPEED); ``now`` (what
    is set) is updated. Returns those raised above their defaults."""
    want = dict(defaults)
    if v > defaults["WPNAV_SPEED"] / 100.0:
        want["WPNAV_SPEED"] = round((v + SPEED_MARGIN_MPS) * 100.0)
        want["ANGLE_MAX"] = max(defaults["ANGLE_MAX"], RAISED_ANGLE_MAX_CDEG)
    for name, value in want.items():
        if now.get(name) != value:
            now[name] = _param(m, name, value)
    return {k: x for k, x in want.items() if x != defaults[k]}


def _lpos(m: mavutil.mavfile, timeout_s: float = 2.0) -> mavutil.mavlink.MAVLink_message:
    msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=timeout_s)
    if msg is None:
        raise RuntimeError("no LOCAL_POSITION_NED")
    return msg


def fly(
    m: mavutil.mavfile, speeds: list[float], speedup: float, raise_limits: bool = False
) -> list[Stop]:
    """Arm, take off, then one straight run and BRAKE per speed (``raise_limits``: SITL's speed
    limits raised for a speed beyond them, see the module docstring)."""
    m.wait_heartbeat(timeout=30)
    defaults: dict[str, float] = {}
    if raise_limits:
        defaults = {name: _param(m, name) for name in ("WPNAV_SPEED", "ANGLE_MAX")}
    now = dict(defaults)
    m.mav.command_long_send(
        1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        20_000, 0, 0, 0, 0, 0,
    )  # fmt: skip
    end = time.monotonic() + 120
    while True:  # SITL refuses to arm until its EKF is ready
        _mode(m, "GUIDED")
        m.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
            break
        if time.monotonic() > end:
            raise RuntimeError("never armed")
        time.sleep(1.0 / speedup)
    m.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 30)
    while -_lpos(m).z < 29.5:
        pass
    out = []
    for k, v in enumerate(speeds):
        raised = _limits(m, v, defaults, now) if raise_limits else {}
        north = _lpos(m).x + (1 if k % 2 == 0 else -1) * 1500.0
        _goto(m, north, 30.0)
        m.mav.command_long_send(1, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, v, -1, 0, 0, 0, 0)
        sent_s = time.monotonic()
        window: list[tuple[int, float]] = []  # (boot ms, speed) of the last 2 s
        give_up = time.monotonic() + 120.0 / speedup + 30
        while True:
            q = _lpos(m)
            speed = math.hypot(q.vx, q.vy)
            window = [w for w in window if q.time_boot_ms - w[0] <= 2000] + [
                (q.time_boot_ms, speed)
            ]
            spread = max(w[1] for w in window) - min(w[1] for w in window)
            # steady: at the speed asked for, or as fast as it gets (its tilt limit), for 2 s
            if (
                window[-1][0] - window[0][0] > 1900
                and spread < 0.1
                and speed > min(v - 0.2, 0.5 * v)
            ):
                break
            if speed < 0.3 and time.monotonic() - sent_s > 1.0:
                # GUIDED ignores a target while a takeoff or mode change completes: again
                _goto(m, north, 30.0)
                m.mav.command_long_send(1, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, v, -1, 0, 0, 0, 0)
                sent_s = time.monotonic()
            if time.monotonic() > give_up:
                raise RuntimeError(f"never steady at {v} m/s")
        p0, v0, t0 = np.array([q.x, q.y]), np.array([q.vx, q.vy]), q.time_boot_ms
        u = v0 / np.linalg.norm(v0)
        _mode(m, "BRAKE")
        stopped_s = None
        profile = []
        while True:
            q = _lpos(m)
            speed = math.hypot(q.vx, q.vy)
            along_m = float((np.array([q.x, q.y]) - p0) @ u)
            profile.append(((q.time_boot_ms - t0) / 1000.0, along_m, speed))
            if stopped_s is None and speed < STOPPED_MPS:
                stopped_s = (q.time_boot_ms - t0) / 1000.0
            if speed < 0.05 and q.time_boot_ms - t0 > 1000:
                break
        along = float((np.array([q.x, q.y]) - p0) @ u)
        out.append(
            Stop(float(np.linalg.norm(v0)), along, stopped_s or float("nan"), profile, raised)
        )
        _mode(m, "GUIDED")
        while (hb := m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)) is None or (
            hb.custom_mode != ACM["GUIDED"]
        ):
            _mode(m, "GUIDED")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--speeds", type=lambda s: [float(x) for x in s.split(",")],
                   default=[1.5, 3.0, 5.0, 7.0, 10.0])  # fmt: skip
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--only", choices=("sitl", "sim"))
    p.add_argument("--profiles", type=Path, help="write every stop's profile here (JSON)")
    args = p.parse_args()
    ap = ArduPilot()
    assert ap.hold_decel_mps2 is not None
    lim = StopLimits(decel_mps2=ap.hold_decel_mps2, response_s=ap.hold_response_s)
    rows: dict[str, list[Stop]] = {}
    for name, rig in (("ArduCopter SITL", sitl), ("vehicles_sim", sim)):
        if args.only is None or (args.only == "sitl") == (rig is sitl):
            with rig(args.speedup) as m:
                rows[name] = fly(m, args.speeds, args.speedup, raise_limits=rig is sitl)
    names = list(rows)
    if args.profiles:
        args.profiles.write_text(
            json.dumps(
                {
                    n: [{"speed_mps": r.speed_mps, "profile": r.profile} for r in rows[n]]
                    for n in names
                }
            )
        )
    print(f"\n### BRAKE from steady flight (speed-up {args.speedup:g})\n")
    head = " | ".join(
        f"{n}: flown m/s | {n}: rest m | {n}: < {STOPPED_MPS} m/s after s" for n in names
    )
    print(f"| asked m/s | {head} | daemon's bound m | bound holds |")
    print("|---:|" + "---:|---:|---:|" * len(names) + "---:|:---:|")
    for i, v in enumerate(args.speeds):
        cells = " | ".join(
            f"{r.speed_mps:.2f} | {r.distance_m:.2f} | {r.to_stopped_s:.2f}"
            for r in (rows[n][i] for n in names)
        )
        flown = max(rows[n][i].speed_mps for n in names)
        bound = braking_distance_m(flown, lim)
        holds = all(
            rows[n][i].distance_m <= braking_distance_m(rows[n][i].speed_mps, lim) for n in names
        )
        print(f"| {v:g} | {cells} | {bound:.2f} | {'yes' if holds else 'NO'} |")
    raised = [
        f"{v:g} m/s: " + ", ".join(f"{k} {x:g}" for k, x in r.raised.items())
        for n in names
        for v, r in zip(args.speeds, rows[n], strict=True)
        if r.raised
    ]
    if raised:
        print(f"\nSITL limits raised for the run at {'; '.join(raised)}.")


if __name__ == "__main__":
    main()
