"""Provides what each task's fitness is measured in, and fitness written with its unit.

No engine import: the service (which never imports the engine) labels runs, charts and reports with it.
"""

from __future__ import annotations

import math
from typing import Any

from evolution.config import TaskConfig

# What each task's fitness measures it in (every command prints fitness with its task's unit).
FITNESS_UNIT = {"locomotion": "voxel lengths", "jumping": "voxel lengths", "directed": "voxel lengths"}


def fitness_unit(kind: str) -> str:
    """The unit of a task's fitness, e.g. "voxel lengths" for locomotion."""
    return FITNESS_UNIT[kind]


def run_unit(config: dict[str, Any] | None) -> str:
    """The fitness unit of a run from its stored (JSON) config; a config without a task (a stand-in
    evolution) counts as the default task, as RunConfig does."""
    task = (config or {}).get("task")
    kind = task.get("kind") if isinstance(task, dict) else None
    return fitness_unit(kind or TaskConfig().kind)


def fitness_text(value: float | None, unit: str, digits: int = 4) -> str:
    """`value` with its unit ("3.142 voxel lengths"), or "-" when there is none yet."""
    if value is None or not math.isfinite(value):
        return "-" if value is None else f"{value} {unit}"
    return f"{value:.{digits}g} {unit}"
