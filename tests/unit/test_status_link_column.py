"""``gcs-planner status`` shows each vehicle's link estimate (round trip, loss down/up)."""

from __future__ import annotations

from gcs_planner.commands.status import render


def test_status_prints_round_trip_and_loss() -> None:
    vehicles = [
        {"name": "uav1", "sysid": 1, "connected": True, "link": {"rtt_ms": 12.5, "loss_down": 0.2, "loss_up": 0.25}},
        {"name": "uav2", "sysid": 2, "connected": False, "link": {"rtt_ms": None, "loss_down": None, "loss_up": None}},
    ]  # fmt: skip
    out = render({"vehicles": vehicles}).splitlines()
    header = next(line for line in out if "rtt ms" in line)
    assert "loss dn/up" in header
    uav1 = next(line for line in out if line.startswith("uav1"))
    uav2 = next(line for line in out if line.startswith("uav2"))
    assert "12.5" in uav1 and "20%/25%" in uav1
    assert "-/-" in uav2


def test_status_says_which_vehicle_the_operator_holds() -> None:
    vehicles = [
        {"name": "uav1", "sysid": 1, "connected": True, "state": "flying", "operator_held": True},
        {"name": "uav2", "sysid": 2, "connected": True, "state": "flying", "operator_held": False},
    ]
    out = render({"vehicles": vehicles}).splitlines()
    assert next(x for x in out if x.startswith("uav1")).endswith("flying (OPERATOR HOLD)")
    assert next(x for x in out if x.startswith("uav2")).endswith("flying")
