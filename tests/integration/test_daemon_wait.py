"""``--wait`` bounds the wait for the vehicles with or without ``--launch``: after it the daemon
fails naming the vehicles it never heard (here: none of them exist)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from daemon_rig import tiny_mission_file

from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.errors import LinkError
from gcs_planner.mission import load

pytestmark = pytest.mark.integration


@pytest.mark.timeout(60)
@pytest.mark.parametrize("launch", [False, True])
def test_wait_is_honoured_with_and_without_launch(tmp_path: Path, launch: bool) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    cfg = DaemonConfig(
        links=["udpin:127.0.0.1:0"],
        launch=launch,
        api_port=None,
        state_dir=tmp_path / "state",
        planner="thread",
        fresh=True,
        wait_vehicles_s=0.5,
    )
    with pytest.raises(LinkError, match="no heartbeat from uav1, uav2, uav3 within 0.5 s"):
        asyncio.run(Orchestrator(mission, cfg).run())
