"""A small blocking client of the control API, for the CLI commands (status, nofly, hold).

The daemon writes where it listens to ``STATE_DIR/api.json`` and its token to
``STATE_DIR/api-token``; the client reads both unless ``--api`` / ``--token-file`` say otherwise.
"""

from __future__ import annotations

import argparse
import json
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from gcs_planner.daemon.api import API_HOST, DEFAULT_API_PORT
from gcs_planner.daemon.journal import API_FILE, TOKEN_FILE, default_state_dir
from gcs_planner.errors import ApiError


def add_client_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--api",
        metavar="URL",
        help="control API of the daemon (default: from the state dir, "
        f"else http://{API_HOST}:{DEFAULT_API_PORT})",
    )
    p.add_argument(
        "--token-file", metavar="F", help="bearer token file (default: STATE_DIR/api-token)"
    )
    p.add_argument(
        "--state-dir", metavar="D", help=f"daemon state directory (default {default_state_dir()})"
    )


class ApiClient:
    def __init__(self, url: str, token: str, timeout_s: float = 30.0) -> None:
        self.url = url.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ApiClient:
        state_dir = (
            Path(args.state_dir) if getattr(args, "state_dir", None) else default_state_dir()
        )
        url = args.api
        if not url:
            try:
                url = json.loads((state_dir / API_FILE).read_text())["url"]
            except (OSError, ValueError, KeyError):
                url = f"http://{API_HOST}:{DEFAULT_API_PORT}"
        token_path = Path(args.token_file) if args.token_file else state_dir / TOKEN_FILE
        try:
            token = token_path.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ApiError(
                f"cannot read the API token from {token_path}: {exc.strerror or exc} "
                "(is the daemon running? give --token-file)"
            ) from exc
        return cls(url, token)

    def request(self, method: str, path: str, body: Any = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        req.add_header("Authorization", f"Bearer {self.token}")
        if data is not None:
            req.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                return json.loads(resp.read() or b"null")
        except urllib.error.HTTPError as exc:
            try:
                detail = json.loads(exc.read()).get("error", exc.reason)
            except ValueError:
                detail = exc.reason
            raise ApiError(f"{method} {path}: HTTP {exc.code}: {detail}") from exc
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise ApiError(f"cannot reach the daemon at {self.url}: {reason}") from exc
