"""Real ArduCopter SITL for the integration tests and the benchmark (imported; not a test module).

``find_sitl`` locates the binary (``GCS_PLANNER_SITL``, else ``../shared/ardupilot-sitl/arducopter``
from the project root or its parent) and says why when it is absent. ``SitlFleet`` starts one
instance per mission vehicle as ArduPilot's README for this build says (its own temporary working
directory, a new session running ``bash -c 'exec ...'`` with stdin /dev/null, an instance number ``-I`` whose three TCP
ports were probed free, home at the vehicle's start), and kills every process group on close.
``TcpRelay`` sits between the daemon and one instance so a test can cut that link (bytes dropped
both ways) and restore it. ``Watcher`` follows each vehicle on its second serial port, independent
of the daemon: every arming, every position (for zones and landing points).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.mission.model import Mission
from gcs_planner.world.geodesy import enu_to_lla, lla_to_enu

ROOT = Path(__file__).resolve().parents[2]
ENV = "GCS_PLANNER_SITL"


def find_sitl() -> tuple[Path | None, str]:
    """(path of arducopter, "") or (None, why it is not there)."""
    given = os.environ.get(ENV)
    candidates = (
        [Path(given)]
        if given
        else [
            p / "shared" / "ardupilot-sitl" / "arducopter"
            for p in (ROOT.parent, ROOT.parent.parent)
        ]
    )
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c, ""
    return None, f"no ArduCopter SITL binary at {', '.join(map(str, candidates))} (set {ENV})"


def _ports_free(instance: int) -> bool:
    for port in (5760 + 10 * instance, 5762 + 10 * instance, 5763 + 10 * instance):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return False
    return True


@dataclass
class SitlInstance:
    sysid: int
    instance: int
    proc: subprocess.Popen[bytes]
    workdir: tempfile.TemporaryDirectory[str]

    @property
    def port(self) -> int:
        return 5760 + 10 * self.instance

    @property
    def watch_port(self) -> int:
        return 5762 + 10 * self.instance

    @property
    def serial2_port(self) -> int:
        return 5763 + 10 * self.instance

    def output(self) -> str:
        """The firmware's stdout and stderr so far (its working directory's sitl.out)."""
        out = Path(self.workdir.name, "sitl.out")
        return out.read_text(errors="replace") if out.exists() else ""


def free_instance(first: int, used: Collection[int] = ()) -> int:
    """The first instance number from ``first`` whose three TCP ports are free (and not in
    ``used``)."""
    return next(i for i in range(first, first + 400) if i not in used and _ports_free(i))


def launch_sitl(
    binary: Path,
    sysid: int,
    home: tuple[float, float, float],
    instance: int,
    speedup: float,
) -> SitlInstance:
    """One SITL instance as the README says: its own temporary working directory, a new session
    (its process group is ours to kill), stdin /dev/null; serial0..2 on TCP 5760/5762/5763 + 10 i.
    Does not wait for it: ``wait_listening``."""
    parm = binary.parent / "copter.parm"
    lat, lon, alt = home
    wd = tempfile.TemporaryDirectory(prefix=f"sitl{sysid}-")
    cmd = (
        f"exec {binary} --model + --speedup {speedup:g} "
        + (f"--defaults {parm} " if parm.exists() else "")
        + f"-I {instance} --sysid {sysid} --home {lat:.7f},{lon:.7f},{alt:.2f},0 "
        "--serial0 tcp:0 --serial1 tcp:2 > sitl.out 2>&1"
    )
    # start_new_session is the README's setsid (without setsid(1)'s fork, so that this
    # pid is the firmware's once bash execs it, and its process group is ours to kill)
    proc = subprocess.Popen(
        ["bash", "-c", cmd], cwd=wd.name, stdin=subprocess.DEVNULL, start_new_session=True
    )
    return SitlInstance(sysid, instance, proc, wd)


def wait_listening(si: SitlInstance, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if si.proc.poll() is not None:
            raise RuntimeError(f"SITL {si.sysid} exited: {si.output()[-500:]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", si.watch_port)) == 0:
                return
        time.sleep(0.1)
    raise RuntimeError(f"SITL {si.sysid} does not listen on {si.watch_port}")


def stop_sitl(instances: list[SitlInstance]) -> None:
    """SIGTERM every instance's process group, SIGKILL what is left after 5 s; remove the
    working directories."""
    for si in instances:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(si.proc.pid, signal.SIGTERM)
    for si in instances:
        try:
            si.proc.wait(5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(si.proc.pid, signal.SIGKILL)
            si.proc.wait(5)
        si.workdir.cleanup()


class SitlFleet:
    def __init__(self, binary: Path, mission: Mission, speedup: float = 5.0) -> None:
        self.binary = binary
        self.mission = mission
        self.speedup = speedup
        self.instances: dict[int, SitlInstance] = {}

    def start(self) -> None:
        used: set[int] = set()
        first = 20 + (os.getpid() % 50) * 3  # spread concurrent test runs apart
        for v in self.mission.vehicles:
            inst = free_instance(first, used)
            used.add(inst)
            lat, lon, alt = enu_to_lla(np.asarray(v.start_m, dtype=float), self.mission.origin)
            self.instances[v.sysid] = launch_sitl(
                self.binary, v.sysid, (lat, lon, alt), inst, self.speedup
            )
        for si in self.instances.values():
            wait_listening(si)

    def close(self) -> None:
        stop_sitl(list(self.instances.values()))


class TcpRelay:
    """127.0.0.1:port -> the SITL's serial0; ``cut()`` drops every byte both ways until
    ``restore()`` (what a radio out of range does; TCP itself stays up). With ``record`` every
    byte the target sent is kept in ``from_target`` (a wire tap, independent of any parser)."""

    def __init__(self, target_port: int, *, record: bool = False) -> None:
        self.target_port = target_port
        self.cut_now = False
        self.from_target: bytearray | None = bytearray() if record else None
        self.server: asyncio.base_events.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> int:
        self.server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        return int(self.server.sockets[0].getsockname()[1])

    async def _client(self, r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        try:
            ur, uw = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            w.close()
            return

        async def pump(
            src: asyncio.StreamReader, dst: asyncio.StreamWriter, tap: bytearray | None
        ) -> None:
            with contextlib.suppress(OSError, asyncio.CancelledError):
                while data := await src.read(65536):
                    if not self.cut_now:
                        if tap is not None:
                            tap.extend(data)
                        dst.write(data)
            dst.close()

        for t in (pump(r, uw, None), pump(ur, w, self.from_target)):
            task = asyncio.create_task(t)
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def cut(self) -> None:
        self.cut_now = True

    def restore(self) -> None:
        self.cut_now = False

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for t in list(self._tasks):
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)


@dataclass
class Track:
    armings: int = 0
    armed: bool = False
    positions_m: list[np.ndarray] = field(default_factory=list)  # ENU, z above home
    times_s: list[float] = field(default_factory=list)  # monotonic time each position came
    texts: list[str] = field(default_factory=list)


class Watcher:
    """Each vehicle seen on its second serial port by pymavlink in a thread (ground truth)."""

    def __init__(self, fleet: SitlFleet) -> None:
        self.fleet = fleet
        self.tracks = {s: Track() for s in fleet.instances}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self) -> None:
        for s, si in self.fleet.instances.items():
            t = threading.Thread(target=self._run, args=(s, si.watch_port), daemon=True)
            t.start()
            self._threads.append(t)

    def _run(self, sysid: int, port: int) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        conn: Any = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=254, source_component=191
        )
        track, origin = self.tracks[sysid], self.fleet.mission.origin
        last_req = 0.0
        while not self._stop.is_set():
            if time.monotonic() - last_req > 5.0:
                last_req = time.monotonic()
                conn.mav.command_long_send(sysid, 1, 511, 0, 33, 2e5, 0, 0, 0, 0, 0)
            msg = conn.recv_match(blocking=True, timeout=0.3)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.autopilot != 8:
                armed = bool(msg.base_mode & 128)
                if armed and not track.armed:
                    track.armings += 1
                track.armed = armed
            elif kind == "GLOBAL_POSITION_INT":
                enu = lla_to_enu(np.array([msg.lat * 1e-7, msg.lon * 1e-7, origin.alt_m]), origin)
                track.positions_m.append(np.array([enu[0], enu[1], msg.relative_alt * 1e-3]))
                track.times_s.append(time.monotonic())
            elif kind == "STATUSTEXT":
                track.texts.append(str(msg.text))
        conn.close()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(3)
