"""The flown tracks the daemon keeps in its state directory (daemon/flown_tracks.py)."""

from __future__ import annotations

from pathlib import Path

from gcs_planner.daemon.flown_tracks import TRACKS_FILE, FlownTracks


def test_tracks_survive_a_restart_and_a_torn_line_and_a_fresh_flight_forgets_them(
    tmp_path: Path,
) -> None:
    now = [0.0]
    ft = FlownTracks(tmp_path, flush_every_s=1.0, clock=lambda: now[0])
    ft.append(1, (0.0, 0.0, 0.0, 0.0))  # the first point is written at once
    ft.append(2, (0.2, 5.0, 0.0, 1.0))  # buffered: less than a second since
    assert len((tmp_path / TRACKS_FILE).read_text().splitlines()) == 1
    now[0] = 1.5
    ft.append(1, (1.5, 10.0, 0.0, 20.0))
    ft.append(9, (1.5, 1.0, 1.0, 1.0))  # not a vehicle of this mission
    with open(tmp_path / TRACKS_FILE, "a") as fh:  # what a kill mid-write leaves
        fh.write("[1,2.0,11")
    # a second daemon on the same directory (the first was killed: never closed)
    got = FlownTracks(tmp_path).load({1, 2})
    assert got == {1: [(0.0, 0.0, 0.0, 0.0), (1.5, 10.0, 0.0, 20.0)], 2: [(0.2, 5.0, 0.0, 1.0)]}
    ft.close()
    fresh = FlownTracks(tmp_path)
    fresh.reset()
    assert fresh.load({1, 2}) == {1: [], 2: []}


def test_an_unwritable_state_dir_costs_the_report_not_the_flight(tmp_path: Path) -> None:
    ft = FlownTracks(tmp_path / "gone" / "deeper")
    ft.append(1, (0.0, 0.0, 0.0, 0.0))  # logged once, not raised
    ft.append(1, (5.0, 1.0, 0.0, 0.0))
    ft.close()
    assert ft.load({1}) == {1: []}
