"""Provides EvalResult, the one shape of an evaluation's outcome from the evaluator to the store."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from evolution.status import EvalStatus


@dataclass(frozen=True)
class EvalResult:
    """The outcome of evaluating one genome.

    evolution.evaluate makes it, the worker sends it (with its job id and lease), the server's
    schema rebuilds it from JSON (JobReport.result) and the store records it.

    Attributes:
        status: OK, DIVERGED, INVALID (never simulated) or FAILED (the scene was refused).
        fitness: task fitness, None unless ok (worst).
        objectives: objective values from evaluation: fitness, num_voxels, energy (muscle voxels), and
            fragility when selected against.
        metrics: fitness, n_voxels, n_muscle, sim_time (s), wall_s, dt (s), steps, status, phenotype.
        reason: why it is not ok, or None.
        wall_s: the worker's wall time for this evaluation (s), set when it reports; None before.
    """

    status: EvalStatus
    fitness: float | None
    objectives: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    reason: str | None = None
    wall_s: float | None = None

    @property
    def ok(self) -> bool:
        """True when the evaluation has a fitness."""
        return self.status == EvalStatus.OK and self.fitness is not None
