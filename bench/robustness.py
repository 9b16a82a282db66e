"""Fuzz and fault benchmark of the daemon (run by hand; prints Markdown rows for bench/RESULTS.md).

Real processes throughout: ``vehicles-sim`` flying the small mission (tiny planner budget) and
``gcs-planner run --launch`` on loopback.

1. ``api``: schemathesis (positive and negative cases from ``/openapi.json``) over every operation
   while the team flies, N requests in all: 5xx answers, accepted zones the mission schema (or
   the bounds rule) refuses, status codes not in the description, the daemon's peak RSS, and how
   long SIGTERM takes to end it afterwards.
2. ``kill``: kill -9 the daemon at K points of a flight, each a little after a zone across a path
   was accepted (so the kills land before, during and after its replan), restart it on the same
   state directory: zones lost, vehicles that never arrive, launches sent twice.
3. ``forge``: D datagrams (garbage, and CRC-valid frames carrying the vehicles' system ids: BRAKE
   heartbeats, far positions, reset and far-ahead boot clocks, "no mission", the goal "reached")
   from another address while flying: route changes, reboots believed, mission-clock jumps.

    python bench/robustness.py [--requests 5000] [--kills 20] [--datagrams 100000] [--only api]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "missions" / "small.yaml"
SPEEDUP = 10.0


def tiny_mission(d: Path) -> Path:
    txt = SMALL.read_text()
    txt = re.sub(r"pigeons: \d+", "pigeons: 10", txt)
    txt = re.sub(r"iterations: \{[^}]*\}", "iterations: {geomagnetic: 15, landmark: 8}", txt)
    txt = re.sub(r"waypoints: \d+", "waypoints: 5", txt)
    if "events:" in txt:
        txt = txt[: txt.index("events:")]
    p = d / "tiny.yaml"
    p.write_text(txt)
    return p


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _popen(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        stdout=open(log, "a"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


@contextlib.contextmanager
def simulator(mission: Path, port: int, d: Path) -> Iterator[subprocess.Popen]:
    ports = d / "sim-ports.json"
    proc = _popen(
        [
            "vehicles_sim.cli",
            str(mission),
            "--gcs",
            f"127.0.0.1:{port}",
            "--base-port",
            "0",
            "--speedup",
            str(SPEEDUP),
            "--fence-action",
            "brake",
            "--ports-file",
            str(ports),
            "--track-file",
            str(d / TRUTH),
        ],
        d / "sim.log",
    )
    try:
        end = time.monotonic() + 30
        while not ports.exists():
            assert proc.poll() is None and time.monotonic() < end, "simulator did not start"
            time.sleep(0.05)
        yield proc
    finally:
        _end(proc)


TRUTH = "truth.jsonl"  # the simulator's own record of where every vehicle really was


def truth_tracks(d: Path) -> tuple[dict[int, list[tuple[float, float, float, float]]], list[float]]:
    """The simulator's tracks (sysid -> [(sim t, e, n, u)]) and each line's wall time."""
    tracks: dict[int, list[tuple[float, float, float, float]]] = {}
    walls: list[float] = []
    with contextlib.suppress(FileNotFoundError):
        for line in (d / TRUTH).read_text().splitlines():
            try:
                rec = json.loads(line)
            except ValueError:  # the last line, cut by the SIGKILL
                continue
            walls.append(float(rec["wall_s"]))
            for sid, (e, n, u) in rec["enu_m"].items():
                tracks.setdefault(int(sid), []).append((float(rec["t_s"]), e, n, u))
    return tracks, walls


def truth_check(
    mission_path: Path, d: Path, zone: dict[str, Any] | None, accepted_wall_s: float | None
) -> dict[str, Any]:
    """Safety of the true flight (not the daemon's telemetry, which stops while it is dead):
    ``analysis.flown`` on the simulator's tracks (buildings, separation), and which vehicles
    entered ``zone`` (a circle, as journalled) after it was accepted without being inside it
    then (one inside when it appears is flown out)."""
    from gcs_planner.analysis import exact
    from gcs_planner.analysis.flown import flown_safety
    from gcs_planner.mission import load

    tracks, walls = truth_tracks(d)
    fs = flown_safety(load(str(mission_path)), tracks)
    entered: list[int] = []
    if zone is not None and accepted_wall_s is not None and walls:
        k0 = int(np.searchsorted(np.asarray(walls), accepted_wall_s))
        c = zone["circle"]
        top = zone.get("ceiling_m")
        top = float("inf") if top is None else float(top)
        for sid, tr in sorted(tracks.items()):
            p = np.asarray(tr, dtype=float)[k0:, 1:]
            if not len(p):
                continue
            inside = (
                exact.point_cylinder_m(
                    p, np.asarray(c["center_m"], float), float(c["radius_m"]), zone["floor_m"], top
                )
                < 0.0
            )
            if inside[1:].any() and not inside[0]:
                entered.append(sid)
    return {
        "truth_violations": fs.violations,
        "truth_min_clearance_m": min(fs.clearance_m.values(), default=None),
        "truth_min_separation_m": min(fs.separation_m.values(), default=None),
        "truth_max_gap_s": round(fs.max_sample_gap_s, 2),
        "truth_entered_zone": entered,
        "truth_unobserved": len(fs.unobserved),  # gaps (a stalled simulator) that could hide one
    }


def daemon(mission: Path, port: int, state: Path, log: Path, *extra: str) -> subprocess.Popen:
    return _popen(
        [
            "gcs_planner.cli",
            "-v",
            "run",
            str(mission),
            "--link",
            f"udpin:127.0.0.1:{port}",
            "--launch",
            "--state-dir",
            str(state),
            "--api-port",
            "0",
            "--time-scale",
            str(SPEEDUP),
            "--report",
            str(state / "report.json"),
            *extra,
        ],
        log,
    )


class Api:
    def __init__(self, state: Path) -> None:
        self.url = json.loads((state / "api.json").read_text())["url"]
        self.token = (state / "api-token").read_text().strip()

    def __call__(self, path: str, method: str = "GET", body: Any = None) -> tuple[int, Any]:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, method=method, data=data)
        req.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"null")


def wait_api(state: Path, proc: subprocess.Popen, log: Path, timeout_s: float = 90) -> Api:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError("daemon exited:\n" + log.read_text()[-2000:])
        with contextlib.suppress(OSError, ValueError, KeyError, urllib.error.URLError):
            api = Api(state)
            if api("/status")[0] == 200:
                return api
        time.sleep(0.2)
    raise RuntimeError("daemon API never came up:\n" + log.read_text()[-2000:])


def wait_flying(
    api: Api, proc: subprocess.Popen, min_s: float = 5.0, timeout_s: float = 120
) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        assert proc.poll() is None, "daemon exited"
        st = api("/status")[1]
        if st["phase"] == "flying" and st["mission_time_s"] >= min_s:
            return st
        time.sleep(0.2)
    raise RuntimeError("never flying")


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def sigterm_s(proc: subprocess.Popen) -> float:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(60)
    return time.monotonic() - t0


# -- 1. API fuzz ----------------------------------------------------------------------------------
def run_api(n_requests: int, d: Path) -> dict[str, Any]:
    import schemathesis
    from hypothesis import HealthCheck, given, settings

    from gcs_planner.daemon.api import check_zone_reach
    from gcs_planner.daemon.journal import zone_from_json
    from gcs_planner.mission import load

    mission = tiny_mission(d)
    world = load(str(mission)).world
    lo, hi = np.asarray(world.bounds_min_m), np.asarray(world.bounds_max_m)
    port = free_udp_port()
    state, log = d / "state-api", d / "daemon-api.log"
    with simulator(mission, port, d):
        proc = daemon(mission, port, state, log)
        try:
            api = wait_api(state, proc, log)
            wait_flying(api, proc)
            schema = schemathesis.openapi.from_url(api.url + "/openapi.json")
            doc = json.loads(urllib.request.urlopen(api.url + "/openapi.json").read())
            ops = [(p, m) for p, item in doc["paths"].items() for m in item]
            per_op = max(1, n_requests // (2 * len(ops)))
            codes: Counter[int] = Counter()
            undocumented: Counter[str] = Counter()
            bad_accepted: list[str] = []
            peak = [rss_mb(proc.pid)]
            sent = [0]
            headers = {"Authorization": f"Bearer {api.token}"}

            def validate_accepted(zone_json: dict[str, Any]) -> None:
                try:
                    z = zone_from_json(zone_json)
                    check_zone_reach(z, lo, hi)
                except Exception as exc:  # noqa: BLE001 - counted, not raised
                    bad_accepted.append(f"{zone_json}: {exc}")

            codes_of = {(p, m): {int(c) for c in doc["paths"][p][m]["responses"]} for p, m in ops}
            for path, method in ops:
                op = schema[path][method.upper()]
                for mode in (
                    schemathesis.GenerationMode.POSITIVE,
                    schemathesis.GenerationMode.NEGATIVE,
                ):

                    @settings(
                        max_examples=per_op,
                        deadline=None,
                        suppress_health_check=list(HealthCheck),
                        database=None,
                    )
                    @given(case=op.as_strategy(generation_mode=mode))
                    def one(case: Any) -> None:
                        try:
                            resp = case.call(base_url=api.url, headers=headers, timeout=10)
                        except Exception:  # noqa: BLE001 - a refused connection is a failure too
                            codes[-1] += 1
                            return
                        sent[0] += 1
                        codes[resp.status_code] += 1
                        where = (case.operation.path, case.method.lower())
                        if resp.status_code not in codes_of[where]:
                            undocumented[f"{where} {resp.status_code}"] += 1
                        if where == ("/nofly", "post") and resp.status_code == 202:
                            validate_accepted(resp.json()["zone"])
                        if sent[0] % 50 == 0:
                            peak[0] = max(peak[0], rss_mb(proc.pid))

                    one()
            # and every zone the daemon holds now
            for z in api("/nofly")[1]["zones"]:
                validate_accepted(z)
            alive = proc.poll() is None
            stop_s = sigterm_s(proc) if alive else float("nan")
        finally:
            _end(proc)
    return {
        "requests": sent[0],
        "codes": dict(sorted(codes.items())),
        "5xx": sum(v for k, v in codes.items() if k >= 500),
        "no_answer": codes.get(-1, 0),
        "accepted_invalid_zones": len(bad_accepted),
        "accepted_invalid_examples": bad_accepted[:3],
        "undocumented_codes": dict(undocumented),
        "peak_rss_mb": round(peak[0], 1),
        "daemon_alive": alive,
        "sigterm_s": round(stop_s, 2),
    }


# -- 2. kill -9 at K points -----------------------------------------------------------------------
def _events(state: Path) -> list[dict[str, Any]]:
    out = []
    with contextlib.suppress(FileNotFoundError):
        for line in (state / "events.jsonl").read_text().splitlines():
            with contextlib.suppress(ValueError):
                out.append(json.loads(line))
    return out


ZONE_RADIUS_M = 25.0
KEEP_CLEAR_M = ZONE_RADIUS_M + 5.0 + 15.0  # radius, the no-fly margin, room to manoeuvre


def zone_centre(plan: dict[str, Any], v: dict[str, Any], index: int) -> np.ndarray:
    """A point on vehicle ``v``'s path, near its waypoint ``index``, for a zone across that path:
    never on a start or a goal of the team (a zone over a goal leaves no path to finish on: the
    daemon then holds that vehicle and reports it, a different test than a kill)."""
    w = np.asarray(v["waypoints_m"], dtype=float)
    ends = np.asarray(
        [p for u in plan["vehicles"] for p in (u["waypoints_m"][0], u["waypoints_m"][-1])],
        dtype=float,
    )
    pts = []  # the path every 10 m, from the first waypoint in the air
    for a, b in zip(w[1:-1], w[2:], strict=True):
        n = max(1, int(np.linalg.norm(b - a) // 10.0))
        pts += [a + (b - a) * (j / n) for j in range(n)]
    pts.append(w[-1])
    want = w[min(len(w) - 2, index)]
    order = sorted(range(len(pts)), key=lambda i: float(np.linalg.norm(pts[i] - want)))
    for i in order:
        if np.min(np.hypot(*(ends[:, :2] - pts[i][:2]).T)) > KEEP_CLEAR_M:
            return pts[i]
    raise RuntimeError(f"no point on {v['name']}'s path clear of the starts and goals")


def run_kills(
    k_points: int, d: Path, seed: int = 1, only_points: set[int] | None = None
) -> dict[str, Any]:
    rng = random.Random(seed)
    delays_s = [rng.uniform(0.0, 2.5) for _ in range(k_points)]  # before, during, after the replan
    mission = tiny_mission(d)
    rows = []
    for k in range(k_points):
        if only_points is not None and k not in only_points:
            continue
        kd = d / f"kill-{k}"
        kd.mkdir()
        port = free_udp_port()
        state, log = kd / "state", kd / "daemon.log"
        row: dict[str, Any] = {"point": k}
        accepted_wall_s: float | None = None
        with simulator(mission, port, kd):
            first = daemon(mission, port, state, log)
            try:
                api = wait_api(state, first, log)
                st = wait_flying(api, first, min_s=3.0 + 4.0 * (k % 5))
                plan = api("/plan")[1]["plan"]
                v = plan["vehicles"][k % len(plan["vehicles"])]
                c = zone_centre(plan, v, 2 + k % 3)
                code, out = api(
                    "/nofly",
                    "POST",
                    {
                        "name": f"k{k}",
                        "circle": {"center_m": [c[0], c[1]], "radius_m": ZONE_RADIUS_M},
                    },
                )
                row["accepted"] = code == 202
                accepted_wall_s = time.time() if code == 202 else None
                delay_s = delays_s[k]
                time.sleep(delay_s)
                row["delay_s"] = round(delay_s, 2)
                row["phase_at_kill"] = st["phase"]
                row["event_state"] = api(out["status_url"])[1]["state"] if code == 202 else None
            finally:
                _end(first)  # SIGKILL, the whole group
            second = daemon(mission, port, state, log, "--exit-when-done")
            try:
                second.wait(240)
                row["exit"] = second.returncode
            except subprocess.TimeoutExpired:
                row["exit"] = None
            finally:
                _end(second)
        report: dict[str, Any] = {"vehicles": []}
        journal: dict[str, Any] = {"zones": []}
        with contextlib.suppress(OSError, ValueError):
            report = json.loads((state / "report.json").read_text())
        with contextlib.suppress(OSError, ValueError):
            journal = json.loads((state / "state.json").read_text())
        ev = _events(state)
        row["zone_lost"] = bool(row["accepted"]) and f"k{k}" not in {
            z["name"] for z in journal.get("zones", [])
        }
        # without a report (the restarted daemon never finished) count the journal's vehicles
        row["stuck"] = (
            sum(not x["arrived"] for x in report["vehicles"])
            if report["vehicles"]
            else sum(not v.get("arrived") for v in journal.get("vehicles", {}).values())
        )
        # a vehicle the daemon could not finish and said so (exit 1, the report's not_finished)
        row["reported_unfinished"] = [x["name"] for x in report.get("not_finished", [])]
        # the flown-safety check of --exit-when-done (analysis.flown, from telemetry)
        row["unsafe"] = (report.get("flown_safety") or {}).get("violations", [])
        row["entered_zone"] = [x["name"] for x in report["vehicles"] if x["entered_no_fly_zone"]]
        zone = next((z for z in journal.get("zones", []) if z["name"] == f"k{k}"), None)
        row.update(truth_check(mission, kd, zone, accepted_wall_s))
        row["launches"] = sum(e["kind"] == "launch" for e in ev)
        row["relaunches"] = sum(e["kind"] == "relaunch" for e in ev)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {
        "points": len(rows),
        "zones_lost": sum(r["zone_lost"] for r in rows),
        "vehicles_stuck": sum(r["stuck"] for r in rows),
        "relaunches": sum(max(r["launches"] - 1, 0) + r["relaunches"] for r in rows),
        "daemon_never_exited": sum(r["exit"] is None for r in rows),
        "unsafe_flights": sum(bool(r["unsafe"]) for r in rows),
        "unsafe_true_flights": sum(bool(r["truth_violations"]) for r in rows),
        "entered_zone_telemetry": sum(bool(r["entered_zone"]) for r in rows),
        "entered_zone_truth": sum(bool(r["truth_entered_zone"]) for r in rows),
        "truth_min_clearance_m": min(
            (r["truth_min_clearance_m"] for r in rows if r["truth_min_clearance_m"] is not None),
            default=None,
        ),
        "truth_min_separation_m": min(
            (r["truth_min_separation_m"] for r in rows if r["truth_min_separation_m"] is not None),
            default=None,
        ),
        "exit_codes": dict(Counter(str(r["exit"]) for r in rows)),
        "event_states_at_kill": dict(Counter(str(r.get("event_state")) for r in rows)),
    }


# -- 3. forged datagrams --------------------------------------------------------------------------
def _forged_frames(rng: random.Random, sysids: list[int], goal_seq: int) -> list[bytes]:
    out = []
    for s in sysids:
        mav = mavlink2.MAVLink(None, srcSystem=s, srcComponent=1)
        msgs = [
            mavlink2.MAVLink_heartbeat_message(2, 3, 0x80 | 1, 17, 4, 3),  # BRAKE
            mavlink2.MAVLink_global_position_int_message(
                rng.choice([0, 10, 2**31]), 473000000, 85000000, 0, 99000, 0, 0, 0, 0
            ),
            mavlink2.MAVLink_mission_current_message(0, 0),
            mavlink2.MAVLink_mission_item_reached_message(goal_seq),
            mavlink2.MAVLink_attitude_message(rng.choice([0, 5, 2**31]), 0, 0, 0, 0, 0, 0),
        ]
        out += [m.pack(mav) for m in msgs]
    return out


def run_forge(n_datagrams: int, d: Path, seed: int = 2) -> dict[str, Any]:
    rng = random.Random(seed)
    mission = tiny_mission(d)
    port = free_udp_port()
    state, log = d / "state-forge", d / "daemon-forge.log"
    with simulator(mission, port, d):
        proc = daemon(mission, port, state, log, "--exit-when-done")
        try:
            api = wait_api(state, proc, log)
            st = wait_flying(api, proc, min_s=3.0)
            sysids = [v["sysid"] for v in st["vehicles"]]
            rev0 = st["plan_revision"]
            frames = _forged_frames(rng, sysids, 200)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            clock_jumps, last_t, last_wall = 0, st["mission_time_s"], time.monotonic()
            sent = 0
            try:
                while sent < n_datagrams and proc.poll() is None:
                    for _ in range(500):
                        if rng.random() < 0.5:
                            data = rng.randbytes(rng.randint(1, 300))
                        else:
                            data = rng.choice(frames)
                        sock.sendto(data, ("127.0.0.1", port))
                        sent += 1
                    time.sleep(0.01)  # ~50k datagrams/s at most: a flood, not a socket overflow
                    if sent % 5000 == 0:
                        code, st = api("/status")
                        now = time.monotonic()
                        t = st["mission_time_s"]
                        # mission time runs at ~SPEEDUP x wall; a jump is a step far off that
                        if t < last_t or t - last_t > SPEEDUP * (now - last_wall) + 5.0:
                            clock_jumps += 1
                        last_t, last_wall = t, now
            finally:
                sock.close()
            code, st = api("/status")
            reboots = sum(v["reboots"] for v in st["vehicles"])
            route_changes = st["plan_revision"] - rev0
            foreign = sum(link.get("rx_foreign", 0) for link in st["links"].values())
            proc.wait(240)
            report = json.loads((state / "report.json").read_text())
        finally:
            _end(proc)
    return {
        "datagrams": sent,
        "route_changes": route_changes,
        "reboots_believed": reboots,
        "clock_jumps": clock_jumps,
        "foreign_frames_dropped": foreign,
        "arrived": f"{sum(v['arrived'] for v in report['vehicles'])}/{len(report['vehicles'])}",
        "entered_zone": sum(v["entered_no_fly_zone"] for v in report["vehicles"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=5000)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--datagrams", type=int, default=100_000)
    ap.add_argument("--only", choices=["api", "kill", "forge"], action="append")
    ap.add_argument(
        "--points",
        help="kill: run only these of the --kills points (comma-separated indices, e.g. 1,3)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        help="keep every run's logs and state directories here (default: a temporary directory, "
        "deleted at the end)",
    )
    args = ap.parse_args()
    parts = args.only or ["api", "kill", "forge"]
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    print(f"commit {commit}, {os.cpu_count()} cores, python {sys.version.split()[0]}")
    with contextlib.ExitStack() as stack:
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=False)
            d = args.out
        else:
            d = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="gcs-robust-")))
        print(f"logs and state directories in {d}", flush=True)
        if "api" in parts:
            t0 = time.monotonic()
            r = run_api(args.requests, d)
            print(f"api ({time.monotonic() - t0:.0f} s): {json.dumps(r)}", flush=True)
        if "kill" in parts:
            t0 = time.monotonic()
            only = None if not args.points else {int(x) for x in args.points.split(",")}
            r = run_kills(args.kills, d, only_points=only)
            print(f"kill ({time.monotonic() - t0:.0f} s): {json.dumps(r)}", flush=True)
        if "forge" in parts:
            t0 = time.monotonic()
            r = run_forge(args.datagrams, d)
            print(f"forge ({time.monotonic() - t0:.0f} s): {json.dumps(r)}", flush=True)


if __name__ == "__main__":
    main()
