"""Fitness as the command line prints it: always with the unit of the run's task."""

from __future__ import annotations

import math
from typing import Any


def run_unit(config: dict[str, Any] | None) -> str:
    """The fitness unit of a run from its (JSON) config: the task's unit (evolution.tasks.FITNESS_UNIT).

    A config without a task (a stand-in evolution) counts as the default task, as RunConfig does.
    """
    from evolution.config import TaskConfig
    from evolution.tasks import fitness_unit

    task = (config or {}).get("task")
    kind = task.get("kind") if isinstance(task, dict) else None
    return fitness_unit(kind or TaskConfig().kind)


def fitness_text(value: float | None, unit: str, digits: int = 4) -> str:
    """`value` with its unit ("3.142 voxel lengths"), or "-" when there is none yet."""
    if value is None or not math.isfinite(value):
        return "-" if value is None else f"{value} {unit}"
    return f"{value:.{digits}g} {unit}"
