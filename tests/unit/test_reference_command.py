"""``gcs-planner reference``: the table and the JSON it writes."""

from __future__ import annotations

import json

from gcs_planner.cli import main


def test_reference_command_prints_a_row_per_vehicle_and_writes_json(tmp_path, capsys):
    out = tmp_path / "ref.json"
    assert main(["reference", "downtown", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    data = json.loads(out.read_text())
    names = [v["name"] for v in data["vehicles"]]
    assert names == ["alpha", "bravo"]
    for v in data["vehicles"]:
        assert f"| {v['name']} |" in text
        assert v["straight_m"] <= v["lower_m"] <= v["upper_m"]
        path = v["upper_path_m"]
        assert len(path) >= 2 and len(path[0]) == 3


def test_reference_command_unknown_vehicle_is_one_line_error(capsys):
    assert main(["reference", "downtown", "--vehicle", "nobody"]) == 2
    err = capsys.readouterr().err
    assert "nobody" in err and len(err.strip().splitlines()) == 1
