"""Flight cells: a sweep of kind ``flight`` plans each cell's team and flies it in vehicles_sim
(the daemon and the simulator in the sweep's process, real UDP on loopback), with link loss.

The tiny two-vehicle mission, one seed, no loss and 20 % loss: every vehicle arrives, the flown
clearance and separation come from telemetry, and the table and its summary hold them. A rerun
into the same directory runs nothing (the flown cells are finished cells).
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit"))

from sweep_files import write  # noqa: E402

from gcs_planner.cli import main  # noqa: E402

FLIGHT_SWEEP = """\
name: tiny-flight
kind: flight
scenarios:
  - {mission: tiny.yaml}
seeds: [1]
methods: [ecm-pio]
settings:
  polish_evaluations: [20]
flight: {speedup: 25, loss: [0, 0.2], timeout_s: 120}
"""


@pytest.mark.timeout(240)
def test_a_flight_sweep_flies_each_plan_and_records_the_flown_safety(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = write(tmp_path, FLIGHT_SWEEP)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["loss"] for r in rows] == ["0.0", "0.2"], rows
    for r in rows:
        assert r["planned"] == "True" and r["arrived"] == r["vehicles"] == "2", r
        assert r["flown_ok"] == "True" and r["violations"] == "", r
        # the flown minima are real distances, and the vehicles kept the planned margins
        # within the tracking tolerance (the planned separation is 15 m, buildings 8 m)
        assert float(r["flown_separation_m"]) >= 15.0 - 1.0
        assert float(r["flown_clearance_m"]) >= 8.0 - 1.0
        assert math.isfinite(float(r["flown_arrival_spread_s"]))
    md = (out / "summary.md").read_text()
    assert "### Flights (vehicles_sim at 25x" in md and "| 20 % |" in md
    capsys.readouterr()
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "2 already in" in capsys.readouterr().err
