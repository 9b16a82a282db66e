"""YAML parsing that remembers where every value came from.

``parse_yaml(text, file)`` returns the plain data plus a map from a key path such as
``("vehicles", 1, "speed_mps", "min")`` to its 1-based line, so validation errors can name the line.
Duplicate keys (which PyYAML silently accepts, keeping the last) are reported as errors.
"""

from __future__ import annotations

from typing import Any

import yaml

from gcs_planner.errors import MissionFileError

Path = tuple[Any, ...]


def _walk(node: yaml.Node, path: Path, lines: dict[Path, int], file: str) -> None:
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        seen: set[Any] = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if key in seen:
                raise MissionFileError(
                    "duplicate key",
                    file=file,
                    line=key_node.start_mark.line + 1,
                    field=format_path((*path, key)),
                )
            seen.add(key)
            lines[(*path, key)] = key_node.start_mark.line + 1
            _walk(value_node, (*path, key), lines, file)
            # a scalar value's own line is the key's line; keep the key's for nested blocks
            lines[(*path, key)] = key_node.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _walk(item, (*path, i), lines, file)


def parse_yaml(text: str, file: str) -> tuple[Any, dict[Path, int]]:
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise MissionFileError(
            f"not valid YAML: {exc.problem or exc}", file=file, line=line
        ) from None
    except yaml.YAMLError as exc:
        raise MissionFileError(f"not valid YAML: {exc}", file=file) from None
    lines: dict[Path, int] = {}
    if node is not None:
        _walk(node, (), lines, file)
    return data, lines


def format_path(path: Path) -> str:
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def line_of(lines: dict[Path, int], path: Path) -> int | None:
    """Line of the longest prefix of ``path`` that exists in the file."""
    for end in range(len(path), -1, -1):
        if path[:end] in lines:
            return lines[path[:end]]
    return None
