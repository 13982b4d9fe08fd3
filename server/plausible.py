"""Provides the plausible range of a run's fitness, and the check that stores a result beyond it as diverged.

Every task measures a distance in voxel lengths (evolution.tasks): locomotion the horizontal travel of
the centre of mass from `settle_time` to `sim_time`, directed the travel along a heading (may be < 0),
jumping the peak height gained. A body moves itself by pushing its parts against one another and the
floor, and no push crosses a body faster than the fastest elastic wave in it, c = sqrt(E / rho) of its
palette's stiffest-for-its-density material. So no task's fitness can exceed what the centre of mass
travels in the actuated time at c:

    |fitness| <= c * (sim_time - settle_time) / voxel_size        (and, jumping with gravity g > 0,
                                                                   <= c^2 / (2 g) / voxel_size too)

For evosoro's palette (5e8 Pa, 1e6 kg/m^3: c = 22.4 m/s), 4 s of actuation and 1 cm voxels that is
8,944 voxel lengths; the best walkers measured travel about 15 (docs/evolution-quality.md), so the
bound refuses no real robot, only a simulator or worker fault (1e308, say). A result beyond it is
stored as `diverged`, without a fitness, with the reported value in its metrics
(`implausible_fitness`) and the bound in its reason (its objectives, which repeat the fitness, are
dropped), so the run's best and breeding never see it; the worker's answer says so (`detail`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from evolution.result import EvalResult
from evolution.status import EvalStatus

UNIT = "voxel lengths"  # every task's fitness unit (evolution.tasks.FITNESS_UNIT)


@dataclass(frozen=True)
class FitnessBound:
    """The largest plausible |fitness| of a run, and how it was found (for the reason text)."""

    limit: float  # voxel lengths
    why: str

    def check(self, result: EvalResult) -> tuple[EvalResult, str | None]:
        """The result as stored: itself, or (beyond the bound) a diverged result keeping the value.

        Returns:
            (result to store, None) or (diverged result, the reason).
        """
        fitness = result.fitness
        if result.status != EvalStatus.OK or fitness is None or abs(fitness) <= self.limit:
            return result, None
        reason = f"implausible fitness {fitness:.6g} {UNIT}: beyond {self.limit:,.6g} ({self.why})"
        metrics = dict(result.metrics or {}) | {"implausible_fitness": fitness}
        stored = replace(
            result, status=EvalStatus.DIVERGED, fitness=None, objectives={}, metrics=metrics, reason=reason
        )  # objectives hold the fitness too: breeding must not see it
        return stored, reason


def fitness_bound(config: dict[str, Any]) -> FitnessBound | None:
    """The plausible bound of a run's fitness from its stored (JSON) config; None when the config has no
    task or palette (a stand-in evolution's), which has no physical bound."""
    task, palette = config.get("task"), config.get("palette")
    if not isinstance(task, dict) or not isinstance(palette, dict):
        return None
    speeds = [
        math.sqrt(float(m["youngs_modulus"]) / float(m["density"]))
        for m in palette.values()
        if isinstance(m, dict) and "youngs_modulus" in m and "density" in m
    ]
    if not speeds:
        return None
    speed = max(speeds)
    actuated_s = float(task["sim_time"]) - float(task.get("settle_time", 0.0))
    voxel = float(task["voxel_size"])
    limit = speed * actuated_s / voxel
    why = f"what the body travels in {actuated_s:g} s at {speed:.3g} m/s, its palette's fastest elastic wave"
    gravity = float(task.get("gravity", 0.0))
    if task.get("kind") == "jumping" and gravity > 0 and speed**2 / (2 * gravity) / voxel < limit:
        limit = speed**2 / (2 * gravity) / voxel
        why = (
            f"the height a launch at {speed:.3g} m/s, its palette's fastest elastic wave, reaches "
            f"against {gravity:g} m/s^2"
        )
    return FitnessBound(limit, why)
