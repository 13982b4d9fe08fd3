"""Provides the YAML reading the command line uses for run configs: UTF-8, bounded size and nesting.

`yaml.safe_load` recurses once per nesting level (a config nested 1,000 deep ends in RecursionError),
expands aliases into as many nodes as they name (a few lines of anchors can stand for billions) and
accepts `.inf` and `.nan`. Here the event stream, which PyYAML produces without recursion, is checked
first: nesting depth and the node count with every alias expanded, stopping at the first value over
MAX_NODES (a 120 KB flow list of 60,000 values cost seconds of pure-Python parsing and validation).
Only then is the text loaded, and every float of the result must be finite. Both passes use libyaml
where PyYAML has it (20x faster) and PyYAML's own parser for the message of malformed YAML (it quotes
the line). Each refusal is a YamlInputError naming the file and the line or key path.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

MAX_BYTES = 1 << 20  # a run config is a few KB; the server takes bodies of 256 KiB
MAX_DEPTH = 64  # nested mappings/sequences; the deepest run config field is 3 levels down
MAX_NODES = 10_000  # scalars and collections, aliases expanded; a full run config holds about 250
# libyaml's loader where PyYAML was built with it; the same resolver and constructors as SafeLoader
FAST_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class YamlInputError(ValueError):
    """A YAML file that cannot be used; the message names the file and the line or key path."""


def read_yaml_text(path: Path | str) -> str:
    """Reads a YAML file as UTF-8 text of at most MAX_BYTES.

    Raises:
        YamlInputError: the file cannot be read, is too large or is not UTF-8.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = f.read(MAX_BYTES + 1)
    except IsADirectoryError:
        raise YamlInputError(f"{path}: is a directory, not a YAML file") from None
    except OSError as exc:
        raise YamlInputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > MAX_BYTES:
        raise YamlInputError(f"{path}: over the limit of {MAX_BYTES:,} bytes for a YAML config")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise YamlInputError(f"{path}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                             f"{exc.start}); save the file as UTF-8") from None


def parse_yaml(text: str, name: str | None = None) -> Any:
    """Parses YAML text after checking its nesting depth and size; every float must be finite.

    Args:
        text: the YAML text.
        name: the file name for messages (None for text from elsewhere).

    Raises:
        YamlInputError: malformed YAML, nesting deeper than MAX_DEPTH, more than MAX_NODES nodes
            (aliases expanded), or a number that is not finite.
    """
    where = f"{name}" if name else "YAML"
    try:
        try:
            _check_events(text, where, FAST_LOADER)
            data = yaml.load(text, Loader=FAST_LOADER)
        except yaml.YAMLError:  # again with PyYAML's parser, whose message quotes the line
            _check_events(text, where, yaml.SafeLoader)
            data = yaml.load(text, Loader=yaml.SafeLoader)
    except YamlInputError:
        raise
    except yaml.YAMLError as exc:
        raise YamlInputError(f"{where}: invalid YAML: {_one_line(exc)}") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise YamlInputError(f"{where}: invalid YAML value: {exc}") from None
    _check_finite(data, where)
    return data


def load_yaml_file(path: Path | str) -> Any:
    """read_yaml_text then parse_yaml, naming the file in every message."""
    return parse_yaml(read_yaml_text(path), str(path))


def _check_events(text: str, where: str, loader: type[yaml.SafeLoader]) -> None:
    """Depth and expanded node count from the event stream (no recursion, nothing built)."""
    sizes: dict[str, int] = {}  # anchor -> expanded node count
    stack: list[list] = [[0, None]]  # per open collection: [nodes so far, anchor]
    total = 0  # every value so far, aliases expanded
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, yaml.CollectionStartEvent):
            stack.append([1, event.anchor])
            if len(stack) - 1 > MAX_DEPTH:
                raise YamlInputError(f"{where}:{event.start_mark.line + 1}: nested deeper than the limit of "
                                     f"{MAX_DEPTH} levels")
            continue
        if isinstance(event, yaml.CollectionEndEvent):
            count, anchor = stack.pop()
        elif isinstance(event, yaml.ScalarEvent):
            count, anchor = 1, event.anchor
        elif isinstance(event, yaml.AliasEvent):
            if event.anchor not in sizes:
                raise YamlInputError(f"{where}:{event.start_mark.line + 1}: alias *{event.anchor} refers to "
                                     "an anchor that is not complete (a recursive or unknown alias)")
            count, anchor = sizes[event.anchor], None
        else:
            continue
        if anchor is not None:
            sizes[anchor] = count
        stack[-1][0] += count
        total += 1 if isinstance(event, yaml.CollectionEndEvent) else count
        if stack[-1][0] > MAX_NODES or count > MAX_NODES or total > MAX_NODES:
            raise YamlInputError(f"{where}:{event.start_mark.line + 1}: more than {MAX_NODES:,} values "
                                 "(aliases expanded); a run config holds a few hundred")


def _check_finite(data: Any, where: str) -> None:
    """Every float in the loaded data is finite; the message names the key path."""
    todo: list[tuple[str, Any]] = [("", data)]
    while todo:
        path, value = todo.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise YamlInputError(f"{where}: {path or '(top level)'}: {value!r} is not a finite number")
        if isinstance(value, dict):
            todo.extend((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            todo.extend((f"{path}[{i}]", v) for i, v in enumerate(value))


def _one_line(exc: yaml.YAMLError) -> str:
    return " ".join(str(exc).split())
