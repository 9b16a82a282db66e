"""Link benchmarks of issue 14, run by hand; each prints a Markdown table.

``load``: many vehicles on one socket under load (item 5).

N scripted vehicles (default 50), each its own UDP socket, send HEARTBEAT at 1 Hz and
GLOBAL_POSITION_INT + ATTITUDE at ``--hz`` to one daemon port (``udpin``), with ``--loss`` of their
datagrams dropped, plus a flood of garbage datagrams and frames from foreign system ids. The
daemon side is the real LinkHub + Registry (with its pings and stream requests). Measured: every
vehicle connected at the end and never lost, loop responsiveness (the delay of a callback
scheduled every 10 ms), the control API's answer time (a client thread polling GET /status, the
daemon's status of all 50 vehicles with their link estimates, every 0.25 s), CPU seconds of this
process per wall second (load generator included: it is the upper bound for the daemon's share).

    python bench/links.py load [--vehicles 50] [--hz 10] [--loss 0.3] [--seconds 20]

``replan``: replan latency under loss (item 2): the daemon flying mission ``small`` (3 vehicles)
against ``vehicles_sim`` with ``--loss`` in each direction; a no-fly zone raised at mission time
30 s across the paths; latency from the event to every affected vehicle confirmed (MISSION_CURRENT)
on its new first waypoint, as ``bench/daemon.py`` measures it at 0 %; plus each vehicle's link
estimate (round trip, loss down/up) from the daemon's status at that moment.

    python bench/links.py replan [--losses 0,0.2,0.3] [--repeats 3] [--speedup 4]

``upload``: the 100-item verified upload of ``bench/daemon.py`` with any impairment (latency,
duplication, reordering) and a vehicle that re-requests when a held item is resent (PX4 1.x,
``vehicles_sim``'s default) or ignores it (PX4 1.14).

    python bench/links.py upload [--loss 0.3] [--latency-ms 20] [--duplicate 0.1] [--reorder 0.1]
        [--vehicle-ignores-duplicates] [--repeats 5]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import random
import socket
import statistics
import time
import urllib.request

from daemon import replan_once, team_mission, upload_once  # bench/daemon.py

from gcs_planner.daemon.api import ApiServer
from gcs_planner.daemon.link import LinkHub, mavlink2
from gcs_planner.daemon.registry import Registry
from gcs_planner.world.geodesy import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)


class StatusOnly:
    """The control API's controller for this benchmark: ``status`` as the daemon builds it (every
    vehicle's track and link estimate, the link counters); nothing else is asked for."""

    def __init__(self, hub: LinkHub, reg: Registry) -> None:
        self.hub, self.reg = hub, reg

    def status(self) -> dict:
        vehicles = []
        for t in self.reg.tracks.values():
            d = t.as_dict()
            d["link"] = self.hub.link_quality(t.sysid)
            vehicles.append(d)
        return {"vehicles": vehicles, "links": self.hub.stats()}

    def __getattr__(self, name: str):  # noqa: ANN204
        # an AttributeError (not NotImplementedError): the API probes optional parts with
        # getattr(controller, name, None), the live page's feed among them
        raise AttributeError(f"{type(self).__name__} serves /status only, not {name!r}")


def _get_status(url: str, token: str) -> float:
    t = time.perf_counter()
    req = urllib.request.Request(url + "/status", headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(req, timeout=5) as r:
        json.loads(r.read())
    return time.perf_counter() - t


async def load(args: argparse.Namespace) -> None:
    rng = random.Random(1)
    hub = LinkHub()
    link = await hub.add("udpin:127.0.0.1:0")
    reg = Registry(hub, {i + 1: f"v{i + 1}" for i in range(args.vehicles)}, ORIGIN)
    hub.start()
    reg.start()
    api = ApiServer(StatusOnly(hub, reg), "bench-token", ORIGIN, port=0)  # type: ignore[arg-type]
    await api.start()
    api_times: list[float] = []
    port = link.local_port or 0
    socks, mavs = [], []
    for i in range(args.vehicles):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
        mavs.append(mavlink2.MAVLink(None, srcSystem=i + 1, srcComponent=1))
    foreign = mavlink2.MAVLink(None, srcSystem=200, srcComponent=1)
    lags: list[float] = []
    stop = asyncio.Event()

    async def probe() -> None:
        while not stop.is_set():
            t = time.perf_counter()
            await asyncio.sleep(0.01)
            lags.append(time.perf_counter() - t - 0.01)

    def send(i: int, msg) -> None:  # noqa: ANN001
        data = msg.pack(mavs[i])
        mavs[i].seq = (mavs[i].seq + 1) % 256
        if rng.random() >= args.loss:
            socks[i].sendto(data, ("127.0.0.1", port))

    async def vehicles() -> None:
        t0 = time.monotonic()
        k = 0
        while not stop.is_set():
            boot = int((time.monotonic() - t0) * 1000) + 1000
            for i in range(args.vehicles):
                if k % int(args.hz) == 0:
                    send(i, mavlink2.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3))
                send(i, mavlink2.MAVLink_global_position_int_message(
                    boot, 473977420 + i * 100, 85455940, 500000, 30000, 100, 0, 0, 9000))  # fmt: skip
                send(i, mavlink2.MAVLink_attitude_message(boot, 0, 0, 0, 0, 0, 0))
                # garbage and a foreign system id on the same port
                socks[i].sendto(os.urandom(rng.randint(5, 120)), ("127.0.0.1", port))
                f = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(foreign)
                socks[i].sendto(f, ("127.0.0.1", port))
            k += 1
            await asyncio.sleep(1.0 / args.hz)

    async def client() -> None:  # a user polling the API from another thread
        while not stop.is_set():
            api_times.append(await asyncio.to_thread(_get_status, api.url, "bench-token"))
            await asyncio.sleep(0.25)

    c0, w0 = time.process_time(), time.monotonic()
    tasks = [
        asyncio.create_task(probe()),
        asyncio.create_task(vehicles()),
        asyncio.create_task(client()),
    ]
    await asyncio.sleep(args.seconds)
    stop.set()
    await asyncio.gather(*tasks)
    cpu = (time.process_time() - c0) / (time.monotonic() - w0)
    connected = sum(t.connected for t in reg.tracks.values())
    losses = sum(t.losses for t in reg.tracks.values())
    st = hub.stats()[link.url]
    lag_ms = sorted(x * 1000 for x in lags)
    p99 = lag_ms[int(0.99 * (len(lag_ms) - 1))]
    api_ms = sorted(x * 1000 for x in api_times)
    print("| vehicles | Hz | loss | connected at end | lost events | rx frames | bad frames "
          "| loop lag median / p99 / max ms | GET /status median / max ms (n) "
          "| CPU s per s (incl. load generator) |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|---:|---|---|---:|")
    print(
        f"| {args.vehicles} | {args.hz:g} | {args.loss:.0%} | {connected}/{args.vehicles} | {losses} "
        f"| {st['rx_packets']} | {st['rx_bad']} | {statistics.median(lag_ms):.1f} / {p99:.1f} / "
        f"{lag_ms[-1]:.1f} | {statistics.median(api_ms):.1f} / {api_ms[-1]:.1f} ({len(api_ms)}) "
        f"| {cpu:.2f} |"
    )
    await api.stop()
    for s in socks:
        s.close()
    await reg.close()
    await hub.close()


async def upload(args: argparse.Namespace) -> None:
    imp = dict(
        loss=args.loss, latency_s=args.latency_ms / 1000.0, duplicate=args.duplicate,
        reorder=args.reorder,
    )  # fmt: skip
    runs = [
        await upload_once(s, rerequest_on_duplicate=not args.vehicle_ignores_duplicates, **imp)
        for s in range(args.repeats)
    ]
    times = [r[0] for r in runs]
    print("| loss | one-way latency ms | duplicate | reorder | vehicle on a resent item "
          "| median s | min s | max s | failed attempts | stored == sent | measured rtt ms |")  # fmt: skip
    print("|---:|---:|---:|---:|---|---:|---:|---:|---:|:---:|---:|")
    print(
        f"| {args.loss:.0%} | {args.latency_ms:g} | {args.duplicate:.0%} | {args.reorder:.0%} | "
        f"{'ignores it' if args.vehicle_ignores_duplicates else 're-requests'} | "
        f"{statistics.median(times):.2f} | {min(times):.2f} | {max(times):.2f} | "
        f"{sum(r[1] for r in runs)} | {'yes' if all(r[2] for r in runs) else 'NO'} | "
        f"{statistics.median(r[3] for r in runs):.1f} |"
    )


async def replan(args: argparse.Namespace) -> None:
    print("| loss each way | run | affected | latency s | planning s | latency - planning s "
          "| all uploads ok | link estimates (rtt ms, loss down, loss up) |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|:---:|---|")
    for loss in args.losses:
        for seed in range(args.repeats):
            r = await replan_once(team_mission(3), args.speedup, loss=loss, seed=seed)
            est = "; ".join(f"{q['rtt_ms']}, {q['loss_down']}, {q['loss_up']}" for q in r["links"])
            print(
                f"| {loss:.0%} | {seed} | {r['affected']} | {r['latency_s']:.2f} "
                f"| {r['planning_s']:.2f} | {r['latency_s'] - r['planning_s']:.2f} "
                f"| {'yes' if r['ok'] else 'NO'} | {est} |"
            )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    sub = p.add_subparsers(dest="what", required=True)
    a = sub.add_parser("load")
    a.add_argument("--vehicles", type=int, default=50)
    a.add_argument("--hz", type=float, default=10.0)
    a.add_argument("--loss", type=float, default=0.3)
    a.add_argument("--seconds", type=float, default=20.0)
    b = sub.add_parser("replan")
    b.add_argument(
        "--losses", type=lambda s: [float(x) for x in s.split(",")], default=[0, 0.2, 0.3]
    )
    b.add_argument("--repeats", type=int, default=3)
    b.add_argument("--speedup", type=float, default=4.0)
    c = sub.add_parser("upload")
    c.add_argument("--loss", type=float, default=0.3)
    c.add_argument("--latency-ms", type=float, default=0.0)
    c.add_argument("--duplicate", type=float, default=0.0)
    c.add_argument("--reorder", type=float, default=0.0)
    c.add_argument("--vehicle-ignores-duplicates", action="store_true")
    c.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    run = {"load": load, "replan": replan, "upload": upload}[args.what]
    asyncio.run(run(args))
