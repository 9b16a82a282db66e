"""``gcs-planner view DIR|report.json``: the live page over a plan's ``report.json`` (no flight).

Serves the page the daemon serves, in static mode, on 127.0.0.1 with a fresh token, and prints its
address (the token in the URL fragment). The city comes from the mission file the report names
(``source``), or ``--mission``. Runs until Ctrl-C.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import secrets
from pathlib import Path

from gcs_planner.errors import GcsPlannerError

HELP = "the live page over a plan's report.json (planning without flying)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("report", type=Path, help="report.json, or the directory holding it")
    p.add_argument("--mission", type=Path, help="mission file (default: the report's source)")
    p.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--open", action="store_true", help="open the page in a browser")


def load_report(path: Path, mission_path: Path | None) -> tuple[object, dict[str, object]]:
    from gcs_planner.mission import load

    file = path / "report.json" if path.is_dir() else path
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GcsPlannerError(f"cannot read {file}: {exc.strerror or exc}") from exc
    except ValueError as exc:
        raise GcsPlannerError(f"{file} is not JSON: {exc}") from exc
    if not isinstance(doc, dict) or "vehicles" not in doc:
        raise GcsPlannerError(f"{file} is not a gcs-planner report (no 'vehicles')")
    source = mission_path or (Path(str(doc["source"])) if doc.get("source") else None)
    if source is None:
        raise GcsPlannerError(f"{file} names no mission file: give --mission")
    # as written (a path from where plan ran, or an embedded mission's name), else beside the report
    beside = file.parent / source
    if not source.exists() and not source.is_absolute() and beside.exists():
        source = beside
    return load(str(source)), doc


async def serve(path: Path, mission_path: Path | None, port: int, open_page: bool) -> None:
    from gcs_planner.daemon import live
    from gcs_planner.daemon.api import ApiServer
    from gcs_planner.daemon.report_view import ReportController

    mission, doc = load_report(path, mission_path)
    ctl = ReportController(mission, doc)  # type: ignore[arg-type]
    token = secrets.token_urlsafe(24)
    server = ApiServer(ctl, token, mission.origin, port=port)  # type: ignore[attr-defined]
    await server.start()
    try:
        live.announce(server.url, token, lambda m: print(m, flush=True), open_browser=open_page)
        print("Ctrl-C stops it", flush=True)
        await asyncio.Event().wait()
    finally:
        await server.stop()


def run(args: argparse.Namespace) -> int:
    try:
        asyncio.run(serve(args.report, args.mission, args.port, args.open))
    except KeyboardInterrupt:
        pass
    return 0
