"""Ray, the optional distributed engine (``pip install -e '.[scale]'``): connecting, fleet planning.

``connect("local")`` starts a Ray instance on this machine (``num_cpus`` of it; its workers at
this process's priority, not Ray's default nice 15), ``connect(ADDRESS)`` joins a running cluster
(``ray start --head`` prints the address; the nodes need gcs-planner installed, the same version).
``RayMap`` is a ``map_fn`` for ``planner.plan``: each vehicle's initial plan (and, with
``separation_batch``, each replan of a separation round) runs as a Ray task, and the world
geometry the tasks share goes into the object store once (``ray.put``) instead of being pickled
into every task; each worker process deserialises it once and keeps it for the next tasks of the
same plan. The random streams are spawned by the planner before the tasks exist, so the plan is
the same as in one process.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from collections.abc import Callable, Iterable
from typing import Any

from gcs_planner.errors import GcsPlannerError

INSTALL_HINT = "Ray is not installed: pip install -e '.[scale]' (or pip install ray)"


class ClusterError(GcsPlannerError):
    """Ray is missing or the cluster cannot be reached."""


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _probe(address: str, timeout_s: float = 3.0) -> None:
    """Fail fast on a ``host:port`` nobody listens on (Ray itself retries for minutes)."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ClusterError(f"--ray {address}: give 'local', 'auto', ray://HOST:PORT or HOST:PORT")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ClusterError(
            f"cannot reach the Ray cluster at {address}: {exc.strerror or exc} "
            "(is `ray start --head` running there?)"
        ) from None


def connect(address: str = "local", *, num_cpus: int | None = None) -> Any:
    """The ``ray`` module, initialised: a local instance for ``"local"``, else the cluster at
    ``address`` (``"auto"``: the one this machine belongs to). Idempotent."""
    try:
        import ray
    except ImportError:
        raise ClusterError(INSTALL_HINT) from None
    if ray.is_initialized():
        return ray
    try:
        if address == "local":
            ray.init(
                num_cpus=num_cpus,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
                # Ray starts its workers at nice 15: on a machine shared with other jobs they then
                # get a fraction of the CPU the same cells get in this process. Same priority.
                _system_config={"worker_niceness": os.nice(0)},
            )
        else:
            _probe(address)
            ray.init(address=address, log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    return ray


def cluster_cpus(ray: Any) -> int:
    return max(int(ray.cluster_resources().get("CPU", 1)), 1)


_SHARED: dict[str, Any] = {}  # per worker process: object-store hex id -> the deserialised value


def _shared_value(ray: Any, ref: Any) -> Any:
    key = ref.hex()
    if key not in _SHARED:
        while len(_SHARED) >= 2:  # one plan at a time, maybe the next one arriving
            del _SHARED[next(iter(_SHARED))]
        _SHARED[key] = ray.get(ref)
    return _SHARED[key]


def _call(
    fn: Callable[[Any], Any], task: Any, shared: dict[str, list[Any]]
) -> tuple[Any, float, float]:
    """Run ``fn(task)`` in a worker with the shared fields put back (refs are nested in lists,
    so Ray hands them over unresolved and the worker resolves each once); with the seconds the
    shared values took to arrive and the seconds ``fn`` took."""
    import ray

    t0 = time.perf_counter()
    if shared:
        task = dataclasses.replace(task, **{k: _shared_value(ray, v[0]) for k, v in shared.items()})
    t1 = time.perf_counter()
    out = fn(task)
    return out, t1 - t0, time.perf_counter() - t1


class RayMap:
    """``map_fn`` running each task as a Ray task (see the module docstring). Fields of the
    (dataclass) tasks named in ``shared`` hold the same object in every task: it is put into the
    object store once per call."""

    def __init__(self, address: str = "local", *, shared: tuple[str, ...] = ("geometry",)) -> None:
        self.ray = connect(address)
        self.shared = shared
        self._remote = self.ray.remote(num_cpus=1)(_call)
        self.puts = 0  # objects put into the store (one per distinct shared value)
        # value id -> (the value, kept alive so the id stays its own; its object ref): the
        # separation rounds call again with the same geometry, which is then not put again
        self._kept: dict[int, tuple[Any, Any]] = {}
        self.task_s: list[float] = []  # the last call's seconds inside fn, per task
        self.fetch_s: list[float] = []  # ... and to get the shared values (0 once cached)
        self.call_s = 0.0  # the last call's wall seconds, puts included
        self.calls: list[int] = []  # tasks per call, in call order
        self.calls_s: list[float] = []  # ... and each call's wall seconds

    def __call__(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
        t0 = time.perf_counter()
        items = list(tasks)
        self.calls.append(len(items))
        futures = []
        for t in items:
            shared: dict[str, list[Any]] = {}
            if dataclasses.is_dataclass(t) and not isinstance(t, type):
                names = {f.name for f in dataclasses.fields(t)}
                for name in self.shared:
                    if name not in names:
                        continue
                    value = getattr(t, name)
                    if id(value) not in self._kept:
                        while len(self._kept) >= 2:  # one plan at a time, maybe the next one
                            del self._kept[next(iter(self._kept))]
                        self._kept[id(value)] = (value, self.ray.put(value))
                        self.puts += 1
                    shared[name] = [self._kept[id(value)][1]]
                if shared:
                    t = dataclasses.replace(t, **dict.fromkeys(shared))
            futures.append(self._remote.remote(fn, t, shared))
        got = self.ray.get(futures)
        self.task_s = [g[2] for g in got]
        self.fetch_s = [g[1] for g in got]
        self.call_s = time.perf_counter() - t0
        self.calls_s.append(self.call_s)
        return [g[0] for g in got]
