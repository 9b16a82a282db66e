"""Every ``--help`` shows the defaults: each option that has a value to default to says it."""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import pytest

from gcs_planner.cli import _parser
from vehicles_sim.cli import build_parser


def _parsers(
    p: argparse.ArgumentParser, name: str
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    yield name, p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sub, sp in a.choices.items():
                yield from _parsers(sp, f"{name} {sub}")


def _has_value_default(a: argparse.Action) -> bool:
    if not a.option_strings or a.default is None or a.default is False:
        return False
    return a.default != argparse.SUPPRESS and not (
        isinstance(a, argparse._CountAction) and a.default == 0
    )


ALL = list(_parsers(_parser(), "gcs-planner")) + list(_parsers(build_parser(), "vehicles-sim"))


@pytest.mark.parametrize("name,parser", ALL, ids=[n for n, _ in ALL])
def test_help_shows_every_default(name: str, parser: argparse.ArgumentParser) -> None:
    fmt = parser._get_formatter()
    missing = [
        a.option_strings[0]
        for a in parser._actions
        if _has_value_default(a) and "default" not in fmt._format_action(a)
    ]
    assert not missing, f"{name}: {missing} do not show their default"
    parser.format_help()  # renders without a formatting error


def test_every_command_is_covered() -> None:
    names = {n for n, _ in ALL}
    for cmd in ("plan", "reference", "run", "demo", "check", "status", "hold", "nofly add"):
        assert f"gcs-planner {cmd}" in names
