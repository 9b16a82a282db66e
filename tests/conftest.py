"""Fixtures every test directory shares, and the markers each directory implies.

Tests under ``tests/integration`` are marked ``integration`` (real UDP on loopback, real processes)
and tests under ``tests/interop`` are marked ``interop`` (third-party MAVLink peers), so
``pytest -m "not integration and not interop"`` runs the pure unit tests alone.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

# MAVLink 2 for the whole test process, as in the daemon (gcs_planner.daemon.link sets it when it
# is imported): pymavlink picks its dialect when mavutil is first imported but asks MAVLINK20 again
# later (mavwp builds MISSION_ITEM with mission_type when it is set), so a test run in which
# mavutil came before the daemon mixed a MAVLink 1 dialect with MAVLink 2 behaviour.
os.environ.setdefault("MAVLINK20", "1")

TESTS = Path(__file__).resolve().parent
MARKER_BY_DIRECTORY = {"integration": pytest.mark.integration, "interop": pytest.mark.interop}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        try:
            top = item.path.resolve().relative_to(TESTS).parts[0]
        except ValueError:  # a test outside tests/ (given on the command line)
            continue
        marker = MARKER_BY_DIRECTORY.get(top)
        if marker is not None:
            item.add_marker(marker)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def free_udp_port() -> Callable[[], int]:
    """A function returning a UDP port on 127.0.0.1 that was free a moment ago (the OS picked it)."""
    return _free_udp_port


@pytest.fixture(scope="session")
def small_plan() -> tuple[Any, Any]:
    """(mission, plan) of the example ``small`` mission at its own seed, planned once for the
    session: the tests that read it (plots, validation) must not change it."""
    import numpy as np

    from gcs_planner.mission import load
    from gcs_planner.planning.planner import plan

    m = load("small")
    return m, plan(m, np.random.default_rng(m.planner.seed))
