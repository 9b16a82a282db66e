"""Corner rounding: real ArduCopter SITL against vehicles_sim and the planner's corner-cut bound.

    python bench/corners.py [--speed 15] [--speedup 5] [--sitl PATH]
    python bench/corners.py --stops [--speeds 4 7 10] [--speedup 5]

``--stops``: the time each stop costs. Per cruise speed one flight (SITL and vehicles_sim) of
legs of 100 m and 40 m with corners of 20-135 degrees and a 3-degree one, built as the planner
builds items (held corners get the 1 s hold); per leg it prints the time from reaching one
vertex (first within 1 m of it) to reaching the next beside the flight-time model's, and per
speed the mean excess over the model per stop, and the takeoff column's time.

One mission with corners of several turn angles is built the way the planner builds items
(``planning.flight.holds`` decides which corners get a 1 s hold, at the vehicle's top speed;
the others are passed through) and flown twice: by ArduCopter SITL (``../shared/ardupilot-sitl``,
one instance, pymavlink over TCP, the track from GLOBAL_POSITION_INT at 20 Hz) and by vehicles_sim's
pure autopilot and model (the same items, 0.1 s steps). Per corner it prints how close each track
came to the vertex (a pass-through corner is cut on the inside by that much at most: the
clearance the flight can lose there), the largest distance from the polyline near the corner
(an overshoot to the outside would show here), the planner's bound (``flight.corner_cut_m`` at
the top speed, 0 for a held corner), and the time of each leg (closest approach to closest
approach) beside ``flight.waypoint_times_s``. The SITL process is stopped (its process group)
whatever happens.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ALT_M = 30.0
LEG_M = 120.0
TURNS_DEG = (3.0, 6.0, 10.0, 12.0, 14.0, 45.0, 90.0, 20.0)


# (turn at the leg's start in degrees, leg length in metres) of the --stops flight
STOP_LEGS = (
    (0.0, 100.0), (20.0, 100.0), (45.0, 100.0), (90.0, 100.0), (135.0, 100.0),
    (90.0, 40.0), (90.0, 40.0), (20.0, 40.0), (3.0, 100.0), (45.0, 100.0),
)  # fmt: skip


def corner_path(
    turns_deg: tuple[float, ...] = TURNS_DEG,
    leg_m: float = LEG_M,
    legs_m: tuple[float, ...] | None = None,
) -> np.ndarray:
    """Waypoints (K, 3): the takeoff top at home, then legs turning alternately right and left
    by each angle, at ``ALT_M`` (``legs_m``: each leg's length, the first one's included)."""
    pts = [np.array([0.0, 0.0, ALT_M])]
    heading = 0.0  # radians from north, clockwise
    lengths = legs_m or (leg_m,) * (len(turns_deg) + 1)
    for k, (th, length) in enumerate(zip((0.0, *turns_deg), lengths, strict=True)):
        heading += math.radians(th) * (1 if k % 2 else -1)
        step = length * np.array([math.sin(heading), math.cos(heading), 0.0])
        pts.append(pts[-1] + step)
    return np.array(pts)


def mission_items(waypoints_m: np.ndarray, speed_mps: float, origin):  # type: ignore[no-untyped-def]
    """vehicles_sim MissionItems (seq 0 home placeholder, takeoff, speed, the waypoints)."""
    from gcs_planner.planning.flight import holds
    from vehicles_sim import items as it
    from vehicles_sim.geo import enu_to_lla

    hold = holds(np.vstack([[0.0, 0.0, 0.0], waypoints_m]), speed_mps)[1:]
    out = [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        it.MissionItem(1, 3, it.NAV_TAKEOFF, z=ALT_M),
        it.MissionItem(2, 2, it.DO_CHANGE_SPEED, param1=1, param2=speed_mps, param3=-1),
    ]
    for k, p in enumerate(waypoints_m[1:], start=1):
        lat, lon, _ = enu_to_lla(np.asarray(p, float), origin)
        out.append(
            it.MissionItem(
                len(out),
                6,
                it.NAV_WAYPOINT,
                param1=1.0 if hold[k] else 0.0,
                x=int(round(lat * 1e7)),
                y=int(round(lon * 1e7)),
                z=float(p[2]),
            )
        )
    return out


def fly_vehicles_sim(  # type: ignore[no-untyped-def]
    items,
    origin,
    speed_mps: float,
    dt_s: float = 0.1,
    *,
    climb_mps: float | None = None,
    descent_mps: float = 3.0,
    speed_max_mps: float | None = None,
) -> np.ndarray:
    """(t, e, n, u) of vehicles_sim flying ``items`` from the ground at home; ``climb_mps``
    and ``descent_mps`` set WPNAV_SPEED_UP/DN as the daemon does (None: the simulator's
    defaults, its fleet climbing at 5 m/s)."""
    from vehicles_sim import model
    from vehicles_sim.autopilot import Autopilot, ItemReached, Mode
    from vehicles_sim.params import Params, default_specs

    top = speed_max_mps or speed_mps
    params = Params(default_specs(1, top, "report"))
    if climb_mps is not None:
        params.set("WPNAV_SPEED_UP", climb_mps * 100.0)
        params.set("WPNAV_SPEED_DN", descent_mps * 100.0)
    state = model.make_fleet(np.zeros((1, 3)), top, 15.0, climb_mps or 5.0, descent_mps)
    ap = Autopilot(origin, params, 0.0, np.zeros(3))
    ap.set_mission(items, 0.0)
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.arm(0.0)
    ap.set_mode(Mode.AUTO, 0.0)
    t, rows = 0.0, []
    rng = np.random.default_rng(0)
    while t < 3000.0:
        g = ap.update(t, state.pos_m[0], state.vel_mps[0])
        origin_m = np.full((1, 3), np.nan) if g.origin_m is None else g.origin_m[None]
        climb = np.array([np.nan if g.climb_mps is None else g.climb_mps])
        cmd = model.pursuit_velocity(
            state,
            g.target_m[None],
            np.array([g.speed_mps]),
            np.array([g.stop]),
            np.array([g.active]),
            origin_m,
            climb,
        )
        state = model.step(state, model.Commands(cmd), dt_s, None, rng)
        t += dt_s
        rows.append((t, *state.pos_m[0]))
        if any(isinstance(e, ItemReached) and e.seq == len(items) - 1 for e in ap.drain_events()):
            break
    return np.array(rows)


def fly_sitl(
    binary: Path,
    items,  # noqa: ANN001
    origin,  # noqa: ANN001
    speedup: float,
    timeout_s: float = 300.0,
    verbose: bool = False,
    params: dict[str, float] | None = None,
) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(t, e, n, u) of ArduCopter SITL flying ``items`` (uploaded as MISSION_ITEM_INT)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    sys.path.insert(0, str(ROOT / "tests" / "integration"))
    from sitl_rig import SitlFleet

    from vehicles_sim.geo import lla_to_enu

    MODES = {name: num for num, name in mavutil.mode_mapping_acm.items()}  # noqa: N806

    from gcs_planner.world.geodesy import Origin

    # SitlFleet reads a mission's origin and its vehicles' sysid and start
    one = SimpleNamespace(
        origin=Origin(origin.lat_deg, origin.lon_deg, origin.alt_m),
        vehicles=[SimpleNamespace(sysid=1, start_m=np.zeros(3))],
    )
    fleet = SitlFleet(binary, one, speedup=speedup)  # type: ignore[arg-type]
    fleet.start()
    rows: list[tuple[float, float, float, float]] = []
    try:
        si = fleet.instances[1]
        c = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{si.port}", source_system=255, source_component=190
        )
        c.wait_heartbeat(timeout=30)
        c.mav.param_set_send(1, 1, b"FENCE_ENABLE", 0, mavutil.mavlink.MAV_PARAM_TYPE_INT8)
        for name, value in (params or {}).items():
            c.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        c.mav.command_long_send(
            1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000, 0, 0, 0, 0, 0,
        )  # fmt: skip
        for attempt in range(10):  # just after boot the storage may refuse (NO_SPACE seen)
            try:
                _upload(c, items)
                break
            except RuntimeError:
                if attempt == 9:
                    raise
                time.sleep(1.0)
        end = time.monotonic() + timeout_s
        armed, auto, next_try = False, False, 0.0
        last = len(items) - 1
        while time.monotonic() < end:
            if not armed and time.monotonic() >= next_try:
                next_try = time.monotonic() + 2.0
                c.mav.command_long_send(
                    1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1,
                    MODES["GUIDED"], 0, 0, 0, 0, 0,
                )  # fmt: skip
                c.mav.command_long_send(
                    1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                )
            msg = c.recv_match(blocking=True, timeout=0.5)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.type != 6:
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if armed and not auto:
                    auto = True
                    c.mav.command_long_send(
                        1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1,
                        MODES["AUTO"], 0, 0, 0, 0, 0,
                    )  # fmt: skip
                    # on the ground AUTO waits for MISSION_START (or a raised throttle)
                    c.mav.command_long_send(
                        1, 1, mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
                    )
            elif kind == "GLOBAL_POSITION_INT" and auto:
                # through the same conversion as the items (not LOCAL_POSITION_NED, whose
                # flat-earth scale differs from vehicles_sim.geo by ~0.1 %: 0.6 m at 600 m)
                e, n, _ = lla_to_enu([msg.lat * 1e-7, msg.lon * 1e-7, origin.alt_m], origin)
                rows.append((msg.time_boot_ms * 1e-3, e, n, msg.relative_alt * 1e-3))
            elif kind == "MISSION_ITEM_REACHED" and msg.seq == last:
                break
            elif kind in ("STATUSTEXT", "COMMAND_ACK", "MISSION_ITEM_REACHED") and verbose:
                print(f"  SITL: {msg}", flush=True)
        else:
            raise RuntimeError(
                f"SITL did not finish the mission within {timeout_s:.0f} s "
                f"({len(rows)} positions, last {rows[-1] if rows else None})"
            )
        c.close()
    finally:
        fleet.close()
    return np.array(rows)


def _upload(c, items) -> None:  # type: ignore[no-untyped-def]
    c.mav.mission_count_send(1, 1, len(items), 0)
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        msg = c.recv_match(
            type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=2
        )
        if msg is None:
            c.mav.mission_count_send(1, 1, len(items), 0)
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != 0:
                raise RuntimeError(f"mission upload refused: MISSION_ACK {msg.type}")
            return
        i = items[msg.seq]
        c.mav.mission_item_int_send(
            1, 1, i.seq, i.frame, i.command, 0, 1,
            i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z, 0,
        )  # fmt: skip
    raise RuntimeError("mission upload did not finish")


def corners(track: np.ndarray, w: np.ndarray) -> list[tuple[float, float, float]]:
    """Per inner waypoint: (closest distance to the vertex, largest distance from the polyline
    within 60 m of the vertex, time of the closest approach)."""
    from gcs_planner.analysis.exact import point_segment_m

    p = track[:, 1:]
    out = []
    for k in range(1, len(w) - 1):
        dv = np.linalg.norm(p - w[k], axis=1)
        near = dv < 60.0
        d_poly = np.min(
            [point_segment_m(p[near], w[j][None], w[j + 1][None]) for j in range(len(w) - 1)],
            axis=0,
        )
        i = int(np.argmin(dv))
        out.append((float(dv[i]), float(d_poly.max(initial=0.0)), float(track[i, 0])))
    return out


def reach_times_s(track: np.ndarray, w: np.ndarray, near_m: float = 1.0) -> np.ndarray:
    """Per waypoint of ``w`` the first time the track came within ``near_m`` of it (after
    reaching the previous one; its closest approach when it never did)."""
    out = []
    i0 = 0
    for k in range(len(w)):
        d = np.linalg.norm(track[i0:, 1:] - w[k], axis=1)
        hit = np.flatnonzero(d <= near_m)
        i = i0 + (int(hit[0]) if len(hit) else int(np.argmin(d)))
        out.append(float(track[i, 0]))
        i0 = i
    return np.array(out)


def stop_timing(speeds: list[float], speedup: float, binary: Path | None) -> None:
    """The --stops measurement (module docstring)."""
    from gcs_planner.planning.flight import stops, waypoint_times_s
    from vehicles_sim.geo import GeoOrigin

    origin = GeoOrigin(47.397742, 8.545594, 488.0)
    turns = tuple(t for t, _ in STOP_LEGS[1:])
    w = corner_path(turns, legs_m=tuple(length for _, length in STOP_LEGS))
    full = np.vstack([[0.0, 0.0, 0.0], w])
    summary = []
    t_col = float(waypoint_times_s(full[:2], 1.0, 5.0, 3.0)[1])
    for v in speeds:
        items = mission_items(w, v, origin)
        st = stops(w, v)
        model_t = waypoint_times_s(w, v, 5.0, 3.0, stop_speed_mps=v)
        tracks = {"vehicles_sim": fly_vehicles_sim(items, origin, v)}
        if binary is not None:
            tracks["SITL"] = fly_sitl(binary, items, origin, speedup)
        reach = {name: reach_times_s(tr, w) for name, tr in tracks.items()}
        print(f"\ncruise {v:g} m/s: leg times, reach (first within 1 m) to reach")
        print(
            f"{'leg':>4} {'m':>5} {'turn at end':>11} {'stop':>5} {'model s':>8} "
            + " ".join(f"{n + ' s':>14}" for n in reach)
        )
        for k in range(len(w) - 1):
            turn_end = turns[k] if k < len(turns) else 0.0
            length = float(np.linalg.norm(w[k + 1] - w[k]))
            m = model_t[k + 1] - model_t[k]
            row = " ".join(
                f"{r[k + 1] - r[k]:8.1f} ({r[k + 1] - r[k] - m:+4.1f})" for r in reach.values()
            )
            print(
                f"{k:4d} {length:5.0f} {turn_end:11.0f} {'yes' if st[k + 1] else 'no':>5} {m:8.1f} {row}"
            )
        n_stops = int(st[1:-1].sum())  # stops between the first and last waypoint
        line = [f"{v:g} m/s"]
        for name, r in reach.items():
            excess = (r[-1] - r[0]) - (model_t[-1] - model_t[0])
            top = tracks[name]
            up = top[np.flatnonzero(top[:, 3] > 0.5)[0] :] if (top[:, 3] > 0.5).any() else top
            t_top = reach_times_s(up, w[:1])[0] - up[0, 0]
            line.append(
                f"{name}: {excess:+.1f} s over {n_stops} stops = {excess / max(n_stops, 1):+.2f} s/stop, "
                f"takeoff to {ALT_M:g} m {t_top:.1f} s (model {t_col:.1f})"
            )
        summary.append("; ".join(line))
    print()
    for row in summary:
        print(row)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speed", type=float, default=15.0, help="cruise = top speed, m/s")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--sitl", type=Path, default=None)
    ap.add_argument("--verbose", action="store_true", help="print SITL's texts and acks")
    ap.add_argument(
        "--wpnav-speed",
        action="store_true",
        help="also set WPNAV_SPEED to the cruise (SITL was seen to ignore the DO_CHANGE_SPEED)",
    )
    ap.add_argument("--save", type=Path, default=None, help="write both tracks here (.npz)")
    ap.add_argument("--stops", action="store_true", help="measure the time per stop instead")
    ap.add_argument("--speeds", type=float, nargs="+", default=[4.0, 7.0, 10.0])
    ap.add_argument("--no-sitl", action="store_true", help="fly vehicles_sim only")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests" / "integration"))
    from sitl_rig import find_sitl

    if a.stops:
        binary, why = (a.sitl, "") if a.sitl else find_sitl()
        if a.no_sitl:
            binary, why = None, "--no-sitl"
        if binary is None:
            print(f"SITL not run: {why}")
        stop_timing(a.speeds, a.speedup, binary)
        return

    from gcs_planner.planning.flight import (
        corner_cut_m,
        holds,
        turn_angles_rad,
        waypoint_times_s,
    )
    from vehicles_sim.geo import GeoOrigin

    origin = GeoOrigin(47.397742, 8.545594, 488.0)
    w = corner_path()
    items = mission_items(w, a.speed, origin)
    full = np.vstack([[0.0, 0.0, 0.0], w])
    held = holds(full, a.speed)[1:]
    th = turn_angles_rad(w)
    bound = np.where(held, 0.0, corner_cut_m(th, a.speed))
    model_t = waypoint_times_s(w, a.speed, 5.0, 3.0, stop_speed_mps=a.speed)
    sim = fly_vehicles_sim(items, origin, a.speed)
    binary, why = (a.sitl, "") if a.sitl else find_sitl()
    sitl = None
    if binary is None:
        print(f"SITL not run: {why}")
    else:
        t0 = time.perf_counter()
        params = {"WPNAV_SPEED": 100.0 * a.speed} if a.wpnav_speed else None
        sitl = fly_sitl(binary, items, origin, a.speedup, verbose=a.verbose, params=params)
        v = np.linalg.norm(np.diff(sitl[:, 1:3], axis=0), axis=1) / np.diff(sitl[:, 0])
        print(
            f"SITL flight: {len(sitl)} positions, {time.perf_counter() - t0:.0f} s wall, "
            f"top horizontal speed {v.max():.1f} m/s"
        )
    if a.save is not None:
        np.savez(a.save, waypoints=w, sim=sim, sitl=sitl if sitl is not None else np.zeros((0, 4)))
    cs = corners(sim, w)
    cq = corners(sitl, w) if sitl is not None else [(math.nan,) * 3] * len(cs)
    print(
        f"\ncruise {a.speed:g} m/s, WPNAV_ACCEL 2.5 m/s^2; cut = closest approach to the vertex, "
        "off = largest distance from the polyline within 60 m of it"
    )
    print(
        f"{'wp':>3} {'turn deg':>8} {'hold':>5} {'bound m':>8} {'sim cut':>8} {'SITL cut':>9} "
        f"{'sim off':>8} {'SITL off':>9} {'model leg s':>11} {'sim leg s':>10} {'SITL leg s':>10}"
    )
    for k in range(1, len(w) - 1):
        j = k - 1
        leg = model_t[k + 1] - model_t[k] if k + 1 < len(w) - 1 else math.nan
        nxt = j + 1 < len(cs)
        sim_leg = cs[j + 1][2] - cs[j][2] if nxt else math.nan
        sitl_leg = cq[j + 1][2] - cq[j][2] if nxt else math.nan
        print(
            f"{k:3d} {math.degrees(th[k]):8.1f} {'yes' if held[k] else 'no':>5} {bound[k]:8.2f} "
            f"{cs[j][0]:8.2f} {cq[j][0]:9.2f} {cs[j][1]:8.2f} {cq[j][1]:9.2f} {leg:11.1f} "
            f"{sim_leg:10.1f} {sitl_leg:10.1f}"
        )
    print(
        f"first to last corner: model {model_t[-2] - model_t[1]:.1f} s, "
        f"vehicles_sim {cs[-1][2] - cs[0][2]:.1f} s, SITL {cq[-1][2] - cq[0][2]:.1f} s"
    )


if __name__ == "__main__":
    main()
