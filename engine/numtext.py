"""Provides parse_number, the locale-free number parser of the scene file readers (VXA, YAML/JSON)."""

from __future__ import annotations

import re

from engine.errors import SceneError

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INF = float("inf")


def parse_number(text: str | None, path: str) -> float:
    """Parses a number like C `atof` does for well-formed input, never consulting the locale.

    Args:
        text: the element text, e.g. "1e+007", " 0.9 ", "500e+006".
        path: the element path, for the error message.

    Raises:
        SceneError: the text is not a decimal number with a '.' point.
    """
    s = (text or "").strip()
    if not _NUMBER.fullmatch(s):
        raise SceneError(f"{path}: {_clip(s)!r} is not a number")
    value = float(s)
    if value in (_INF, -_INF):
        raise SceneError(f"{path}: {_clip(s)} is out of the range of a double")
    return value


def _clip(s: str, n: int = 40) -> str:
    """A long text cut for a message."""
    return s if len(s) <= n else f"{s[:n]}... ({len(s):,} characters)"
