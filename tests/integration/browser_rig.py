"""Headless Chromium for the live-page tests (imported by them; not a test module).

Debian's ``chromium`` driven by Playwright through ``executable_path`` (Playwright's own browser
downloads are never used). ``chromium_or_skip()`` says why a test cannot run where either is absent.
"""

from __future__ import annotations

import shutil
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium_or_skip() -> None:
    if not Path(CHROMIUM).exists():
        pytest.skip(
            "Debian's chromium is not installed (.ci/run installs it: apt-get install chromium)"
        )
    pytest.importorskip("playwright", reason="playwright (the test extra) is not installed")


@asynccontextmanager
async def browser_page(
    profile_dir: Path, width: int = 1500, height: int = 950
) -> AsyncIterator[Any]:
    """A page in a fresh Chromium profile; the browser is closed whatever the test does."""
    from playwright.async_api import async_playwright

    async with async_playwright() as pw:
        ctx = await pw.chromium.launch_persistent_context(
            str(profile_dir),
            executable_path=CHROMIUM,
            args=FLAGS,
            headless=True,
            viewport={"width": width, "height": height},
        )
        try:
            page = ctx.pages[0] if ctx.pages else await ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.errors = errors  # type: ignore[attr-defined]
            yield page
        finally:
            await ctx.close()
