"""``gcs-planner sweep`` without Ray: the sweep file's errors, cell keys, the table, resume."""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from sweep_files import TEAM_SWEEP, VEHICLE_SWEEP, write  # noqa: E402

from gcs_planner.cli import main  # noqa: E402
from gcs_planner.errors import MissionFileError  # noqa: E402
from gcs_planner.sweep.spec import load_sweep, load_sweep_text  # noqa: E402


def test_cells_cross_scenarios_variants_seeds_methods_vehicles(tmp_path: Path) -> None:
    s = load_sweep(write(tmp_path, VEHICLE_SWEEP))
    assert len(s.cells) == 1 * 2 * 3 * 2 * 2  # scenario x variants x seeds x methods x vehicles
    assert len({c.key for c in s.cells}) == len(s.cells)
    assert [lbl for lbl, _ in s.variants] == [
        "polish_evaluations=20,waypoints=4",
        "polish_evaluations=20,waypoints=5",
    ]
    # waypoints does not change a reference bound: one reference cell per vehicle
    assert len(s.references) == 2
    again = load_sweep(write(tmp_path, VEHICLE_SWEEP))
    assert [c.key for c in again.cells] == [c.key for c in s.cells]


def test_a_key_changes_with_what_determines_the_result(tmp_path: Path) -> None:
    base = load_sweep(write(tmp_path, VEHICLE_SWEEP))
    more = load_sweep(write(tmp_path, VEHICLE_SWEEP.replace("count: 3", "count: 4")))
    assert {c.key for c in base.cells} < {c.key for c in more.cells}  # a grown sweep resumes
    (tmp_path / "tiny.yaml").write_text((tmp_path / "tiny.yaml").read_text() + "\n# edited\n")
    edited = load_sweep(tmp_path / "sweep.yaml")
    assert not {c.key for c in base.cells} & {c.key for c in edited.cells}


@pytest.mark.parametrize(
    ("change", "line", "message"),
    [
        (
            ("seeds: {first: 1, count: 3}", "sedes: [1]"),
            4,
            "sedes: unknown key (did you mean 'seeds'?)",
        ),
        (
            ("waypoints: [4, 5]", "waypionts: [4, 5]"),
            8,
            "not a planner setting (did you mean 'waypoints'?)",
        ),
        (("waypoints: [4, 5]", "waypoints: [4, x]"), 8, "'x': must be a number"),
        (("methods: [ecm-pio, pio]", "methods: [ecm-pio, pso]"), 5, "unknown method 'pso'"),
        (("{mission: tiny.yaml}", "{mission: nope.yaml}"), 3, "no such file"),
        (("{mission: tiny.yaml}", "{mission: tiny.yaml, vehicles: [0, 5]}"), 3, "vehicle index 5"),
        (("{mission: tiny.yaml}", "{city: {variant: tall}}"), 3, "variant must be one of base"),
        (("methods: [ecm-pio, pio]", "methods: [ecm-pio+shortest]"), 5, "only a team sweep"),
        (("reference: {levels: 1}", "reference: {levels: 0}"), 9, "greater than or equal to 1"),
    ],
)
def test_bad_sweep_files_name_the_line(
    tmp_path: Path, change: tuple[str, str], line: int, message: str
) -> None:
    write(tmp_path, VEHICLE_SWEEP)
    text = VEHICLE_SWEEP.replace(*change)
    assert text != VEHICLE_SWEEP
    with pytest.raises(MissionFileError) as err:
        load_sweep_text(text, file="s.yaml", base=tmp_path)
    assert err.value.line == line, str(err.value)
    assert message in str(err.value)
    assert str(err.value).startswith(f"s.yaml:{line}: ")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_in_process_sweep_table_summary_and_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = write(tmp_path, VEHICLE_SWEEP)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    spec = load_sweep(sweep)
    assert [r["cell"] for r in rows] == [c.key for c in spec.cells]
    assert {r["feasible"] for r in rows} == {"True"}
    refs = {r["vehicle"]: r for r in _rows(out / "reference.csv")}
    for r in rows:  # a feasible flown path is never shorter than its certified lower bound
        assert float(r["length_m"]) >= float(refs[r["vehicle"]]["lower_m"]) - 1e-6
    md = (out / "summary.md").read_text()
    assert "Wilcoxon signed-rank test, ecm-pio against each method" in md
    assert "| tiny | polish_evaluations=20,waypoints=4 | pio | 6 |" in md
    full = (out / "results.csv").read_bytes()

    # interrupted: the last rows lost, the last line cut mid-way; the rerun runs only those
    lines = full.decode().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:-3]) + lines[-3][:20])
    capsys.readouterr()
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "23 already in" in capsys.readouterr().err  # 24 + 2 references: 2 lost, 1 cut
    assert (out / "results.csv").read_bytes() == full
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--dry-run"]) == 0
    assert ", 0 to run" in capsys.readouterr().err


def test_team_sweep_in_local_processes_matches_one_process(tmp_path: Path) -> None:
    sweep = write(tmp_path, TEAM_SWEEP)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["sweep", str(sweep), "--out", str(a), "--workers", "1", "--quiet"]) == 0
    assert (
        main(["sweep", str(sweep), "--out", str(b), "--ray", "off", "--workers", "2", "--quiet"])
        == 0
    )
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    rows = _rows(a / "results.csv")
    assert len(rows) == 9 and all(len(r["lengths_m"].split(";")) == 2 for r in rows)
    assert "Wilcoxon" in (a / "summary.md").read_text()


BROKEN_METHODS = """
METHODS = ("ecm-pio", "boom")


def config_for(method, config):
    return config


def plan_with(method, vehicle, geometry, config, rng):
    if method == "boom":
        raise RuntimeError("this method always fails")
    from gcs_planner.planning.planner import plan_vehicle

    return plan_vehicle(vehicle, vehicle.start_m, geometry, config, rng)
"""


def boom_sweep(tmp_path: Path, methods_src: str, waypoints: str = "waypoints: [4, 5]") -> Path:
    """VEHICLE_SWEEP with ``boom`` from ``methods_src`` (written as methods.py) in place of pio,
    no reference, and ``waypoints`` for its waypoints setting."""
    (tmp_path / "methods.py").write_text(methods_src)
    text = VEHICLE_SWEEP.replace(
        "methods: [ecm-pio, pio]", "methods: [ecm-pio, boom]\nmethods_from: methods.py"
    ).replace("reference: {levels: 1}\n", "")
    return write(tmp_path, text.replace("waypoints: [4, 5]", waypoints))


def test_a_failing_cell_is_recorded_and_retried_not_fatal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = boom_sweep(tmp_path, BROKEN_METHODS)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "RuntimeError: this method always fails" in err
    assert len(_rows(out / "results.csv")) == 12  # the ecm-pio half
    assert len(_rows(out / "errors.csv")) == 12
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--dry-run"]) == 0
    assert "12 to run" in capsys.readouterr().err  # failed cells are retried


REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "sweeps").glob("*.yaml")))
def test_shipped_sweep_files_load(name: str) -> None:
    s = load_sweep(REPO / "sweeps" / name)
    assert s.cells and len({c.key for c in s.cells}) == len(s.cells)


def test_bench_paper_runs_the_paper_sweep_files_cells(tmp_path: Path) -> None:
    """bench/paper.py is a wrapper: its narrowed sweeps hold cells of sweeps/paper.yaml and
    sweeps/paper-team.yaml (same keys, so the same rows), nothing of its own."""
    sys.path.insert(0, str(REPO / "bench"))
    import paper

    full = {c.key for c in load_sweep(REPO / "sweeps" / "paper.yaml").cells}
    path = paper.narrowed_sweep(
        REPO / "sweeps" / "paper.yaml",
        tmp_path,
        seeds=2,
        scenarios=["small", "city-base"],
        methods=["ecm-pio", "pio"],
    )
    narrow = load_sweep(path)
    assert len(narrow.cells) == (3 + 1) * 2 * 2  # (small's 3 + city-base's 1 vehicle) x 2 x 2
    assert {c.key for c in narrow.cells} <= full
    team = load_sweep(paper.narrowed_sweep(REPO / "sweeps" / "paper-team.yaml", tmp_path, seeds=3))
    assert {c.key for c in team.cells} <= {
        c.key for c in load_sweep(REPO / "sweeps" / "paper-team.yaml").cells
    }
    with pytest.raises(SystemExit, match="no scenario 'nowhere'"):
        paper.narrowed_sweep(
            REPO / "sweeps" / "paper.yaml", tmp_path, seeds=1, scenarios=["nowhere"]
        )


CRASHING_METHODS = BROKEN_METHODS.replace(
    'raise RuntimeError("this method always fails")', "import os\n\n        os._exit(3)"
)


def test_a_dying_worker_process_loses_its_cells_not_the_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = boom_sweep(tmp_path, CRASHING_METHODS, "waypoints: [5]")
    out = tmp_path / "out"
    args = ["sweep", str(sweep), "--out", str(out), "--ray", "off", "--workers", "2", "--quiet"]
    assert main(args) == 1
    assert "worker lost" in capsys.readouterr().err
    rows = _rows(out / "results.csv")
    assert {r["method"] for r in rows} <= {"ecm-pio"}  # cells in flight beside a crash are lost
    lost = _rows(out / "errors.csv")
    assert {r["method"] for r in lost} >= {"boom"}
    assert len(rows) + len({r["cell"] for r in lost}) == 12


def test_parquet_table_holds_the_csv_rows(tmp_path: Path) -> None:
    pq = pytest.importorskip(
        "pyarrow.parquet", reason="Parquet output needs pyarrow ('scale' extra)"
    )
    sweep = write(tmp_path, TEAM_SWEEP.replace("[1, 2, 3]", "[1]"))
    out = tmp_path / "out"
    args = ["sweep", str(sweep), "--out", str(out), "--workers", "1", "--format", "parquet"]
    assert main([*args, "--quiet"]) == 0
    t = pq.read_table(out / "results.parquet").to_pylist()
    rows = _rows(out / "results.csv")
    assert [r["cell"] for r in t] == [r["cell"] for r in rows]
    assert [r["total_length_m"] for r in t] == [float(r["total_length_m"]) for r in rows]
    assert all(isinstance(r["feasible"], bool) for r in t)


def test_an_unreachable_cluster_is_one_line_not_a_hang(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("ray", reason="the address is checked on the way to Ray ('scale' extra)")
    import socket

    with socket.socket() as s:  # a port nobody listens on once closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sweep = write(tmp_path, TEAM_SWEEP)
    args = ["sweep", str(sweep), "--out", str(tmp_path / "o"), "--ray", f"127.0.0.1:{port}"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"cannot reach the Ray cluster at 127.0.0.1:{port}" in err
    assert not (tmp_path / "o" / "results.csv").exists() or not _rows(
        tmp_path / "o" / "results.csv"
    )


FLIGHTS = (
    TEAM_SWEEP.replace("kind: team", "kind: flight") + "flight: {speedup: 30, loss: [0, 0.1]}\n"
)


def test_flight_cells_cross_the_link_losses_and_key_them(tmp_path: Path) -> None:
    s = load_sweep(write(tmp_path, FLIGHTS))
    assert s.flight == (30.0, (0.0, 0.1), 900.0)
    assert len(s.cells) == 3 * 3 * 2  # seeds x methods x losses
    assert len({c.key for c in s.cells}) == len(s.cells)
    team = load_sweep(write(tmp_path, TEAM_SWEEP))  # the team cells' keys are what they were
    assert {c.key for c in team.cells}.isdisjoint(c.key for c in s.cells)
    assert [c.loss for c in s.cells[:2]] == [0.0, 0.1] and s.cells[0].speedup == 30.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (TEAM_SWEEP + "flight: {speedup: 30}\n", "'flight:' is for kind: flight"),
        (FLIGHTS.replace("loss: [0, 0.1]", "loss: [0, 1.5]"), "less than or equal to 0.9"),
        (FLIGHTS.replace("speedup: 30", "sped: 30"), "unknown key (did you mean 'speedup'?)"),
    ],
)
def test_bad_flight_sections_are_one_line_errors(tmp_path: Path, text: str, message: str) -> None:
    write(tmp_path, TEAM_SWEEP)
    with pytest.raises(MissionFileError, match=re.escape(message)):
        load_sweep_text(text, file="s.yaml", base=tmp_path)
