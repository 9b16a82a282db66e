"""vehicles-sim argument and mission-file parsing (no sockets)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vehicles_sim.cli import UsageError, build_parser, config_from_args, vehicles_from_file

SMALL = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"


def test_small_mission_file() -> None:
    origin, specs = vehicles_from_file(str(SMALL))
    assert origin.lat_deg == pytest.approx(47.397742) and origin.alt_m == 488.0
    assert [s.sysid for s in specs] == [1, 2, 3] and [s.name for s in specs] == [
        "uav1",
        "uav2",
        "uav3",
    ]
    assert specs[1].start_enu_m == (0.0, 200.0, 0.0) and specs[0].speed_max_mps == 12.0
    assert specs[0].turn_radius_m == 15.0


def test_start_lla_and_flags(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(
        "origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}\n"
        "vehicles:\n"
        "  - {name: a, sysid: 7, start_lla: [47.001, 8.0, 410], speed_mps: 9, climb_rate_mps: 2}\n"
    )
    args = build_parser().parse_args(
        [str(f), "--gcs", "10.0.0.2:14551", "--speedup", "20", "--loss", "0.1", "--latency-ms", "30",
         "--fence-action", "brake", "--legacy-requests", "--base-port", "0"]
    )  # fmt: skip
    cfg = config_from_args(args)
    (spec,) = cfg.vehicles
    assert spec.sysid == 7 and spec.speed_max_mps == 9.0 and spec.climb_rate_mps == 2.0
    assert spec.start_enu_m[1] == pytest.approx(111.2, abs=0.5) and spec.start_enu_m[
        2
    ] == pytest.approx(10.0, abs=0.1)
    assert (cfg.gcs_host, cfg.gcs_port, cfg.speedup, cfg.loss, cfg.latency_s) == (
        "10.0.0.2",
        14551,
        20.0,
        0.1,
        0.03,
    )
    assert cfg.fence_action == "brake" and cfg.legacy_requests and cfg.base_port == 0


def test_count_mode_and_errors(tmp_path: Path) -> None:
    cfg = config_from_args(build_parser().parse_args(["--vehicles", "3", "--origin", "47.1,8.2"]))
    assert [v.sysid for v in cfg.vehicles] == [1, 2, 3] and cfg.base_port == 14560
    assert cfg.vehicles[2].start_enu_m == (20.0, 0.0, 0.0) and cfg.origin_alt_m == 0.0
    with pytest.raises(UsageError):
        config_from_args(build_parser().parse_args(["--vehicles", "2"]))
    with pytest.raises(UsageError):
        config_from_args(build_parser().parse_args(["--vehicles", "2", "--origin", "x,y"]))
    with pytest.raises(UsageError):
        vehicles_from_file(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("origin: {lat_deg: 1, lon_deg: 2}\nvehicles: [{sysid: 1}]\n")
    with pytest.raises(UsageError, match="start_m"):
        vehicles_from_file(str(bad))


def test_signing_key_flag_takes_hex_passphrase_or_file(tmp_path) -> None:  # noqa: ANN001
    import hashlib

    from vehicles_sim.cli import build_parser, config_from_args

    key = hashlib.sha256(b"team secret").digest()
    base = ["--vehicles", "1", "--origin", "47.39,8.54"]
    for value in (key.hex(), "team secret"):
        cfg = config_from_args(build_parser().parse_args([*base, "--signing-key", value]))
        assert cfg.signing_key == key and cfg.signing_require
    f = tmp_path / "key"
    f.write_text("team secret\n")
    args = build_parser().parse_args([*base, "--signing-key", f"@{f}", "--signing-allow-unsigned"])
    cfg = config_from_args(args)
    assert cfg.signing_key == key and not cfg.signing_require
    assert config_from_args(build_parser().parse_args(base)).signing_key is None
