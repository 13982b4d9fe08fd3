"""Evaluates claimed jobs: payload in, report out, no HTTP (so it is testable without a server)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from evolution.result import EvalResult
from evolution.status import EvalStatus

FAKE_EVAL_ENV = "VOXEVO_FAKE_EVAL"  # seconds per job; selects the physics-free evaluator
REASON_LIMIT = 3900  # the server accepts 4000 characters


@dataclass(frozen=True)
class Task:
    """One leased job as the runner sees it."""

    job_id: int
    lease_token: str
    config: dict[str, Any]
    genome: dict[str, Any]
    dt_scale: float = 1.0
    kind: str = "evaluate"
    render: dict[str, Any] | None = None  # render jobs: the video to make (server's RenderSpec)
    cost: float | None = None  # the server's estimate of the work, voxel-steps (None: not sent)

    @classmethod
    def from_json(cls, job: dict[str, Any]) -> Task:
        """Build from one entry of the server's claim answer."""
        payload = job["payload"]
        return cls(
            job["id"],
            job["lease_token"],
            payload["config"],
            payload["genome"],
            float(payload["dt_scale"]),
            payload["kind"],
            payload.get("render"),
            _number(payload.get("cost")),
        )


@dataclass(frozen=True)
class Report:
    """What to tell the server about one job: its result; status FAILED is a failed attempt (`reason`)."""

    job_id: int
    lease_token: str
    result: EvalResult

    @property
    def failed(self) -> bool:
        """True when the job could not be evaluated (the server counts it as a failed attempt)."""
        return self.result.status == EvalStatus.FAILED

    def to_json(self) -> dict[str, Any]:
        """The report as the server's JobReport (the result's fields beside the job and lease)."""
        r = self.result
        return {"job_id": self.job_id, "lease_token": self.lease_token, "status": r.status.value,
                "fitness": r.fitness, "objectives": r.objectives, "metrics": r.metrics, "reason": r.reason,
                "wall_s": r.wall_s}


# (config, genomes, dt_scale) -> one EvalResult per genome.
Evaluator = Callable[[dict[str, Any], list[dict[str, Any]], float], Sequence[EvalResult]]


def run_batch(tasks: Sequence[Task], evaluator: Evaluator) -> list[Report]:
    """Evaluate tasks, one evaluator call per (config, dt scale) group, in task order.

    When a group's call raises, its tasks are retried one by one so a single bad genome fails alone.

    Returns:
        One report per task, in the order given.
    """
    reports: dict[int, Report] = {}
    for group in _groups(tasks):
        reports.update(_run_group(group, evaluator))
    return [reports[t.job_id] for t in tasks]


def _groups(tasks: Sequence[Task]) -> list[list[Task]]:
    by_key: dict[tuple[str, float], list[Task]] = {}
    for task in tasks:
        key = (json.dumps(task.config, sort_keys=True), task.dt_scale)
        by_key.setdefault(key, []).append(task)
    return list(by_key.values())


def _run_group(group: list[Task], evaluator: Evaluator) -> dict[int, Report]:
    start = time.perf_counter()
    try:
        results = evaluator(group[0].config, [t.genome for t in group], group[0].dt_scale)
        if len(results) != len(group):
            raise RuntimeError(f"evaluator returned {len(results)} results for {len(group)} genomes")
    except Exception:  # noqa: BLE001 - whatever one genome breaks, the others are still evaluated
        if len(group) == 1:
            return {group[0].job_id: failed_report(group[0], traceback.format_exc())}
        return {k: v for t in group for k, v in _run_group([t], evaluator).items()}
    wall = (time.perf_counter() - start) / len(group)
    return {t.job_id: _report(t, r, wall) for t, r in zip(group, results, strict=True)}


def failed_report(task: Task, reason: str) -> Report:
    """A failed attempt at `task`, with the end of `reason` (a traceback's last lines)."""
    return Report(task.job_id, task.lease_token, EvalResult(EvalStatus.FAILED, None, reason=reason[-REASON_LIMIT:]))


def _report(task: Task, result: EvalResult, wall_s: float) -> Report:
    """Make a result JSON-safe; a non-finite fitness counts as diverged, a status the server does not
    take as a result (FAILED, or none of EvalStatus) as a failed attempt."""
    fitness = _number(result.fitness)
    reason = result.reason
    try:
        status = EvalStatus(result.status)
    except ValueError:
        return failed_report(task, reason or f"evaluation status {result.status!r}")
    if status == EvalStatus.OK and fitness is None:
        status, reason = EvalStatus.DIVERGED, reason or "fitness is not a finite number"
    if status == EvalStatus.FAILED:
        return failed_report(task, reason or "evaluation failed")
    objectives = {str(k): v for k, v in _clean(result.objectives or {}).items() if v is not None}
    clean = EvalResult(status, fitness if status == EvalStatus.OK else None, objectives,
                       _clean(result.metrics or {}), None if reason is None else str(reason)[:REASON_LIMIT],
                       wall_s)
    return Report(task.job_id, task.lease_token, clean)


def _number(value: Any) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _clean(value: Any) -> Any:
    """Make a value JSON-safe: NumPy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


# -- evaluators ---------------------------------------------------------------------------------------


def physics_evaluator(backend: str = "cpu") -> Evaluator:
    """The real evaluator: evolution's batch evaluation through the engine (imported here, lazily).
    Each distinct run config is validated once per process (evolution.config.stored_run_config)."""
    from evolution.config import stored_run_config
    from evolution.evaluate import evaluate_batch

    simulate = None  # evolution's default: engine.batch.simulate_batch on the CPU
    if backend != "cpu":
        from functools import partial

        from engine.batch import simulate_batch

        simulate = partial(simulate_batch, backend=backend)

    extra = {} if simulate is None else {"simulate_batch": simulate}  # CPU: evaluate_batch as it was

    def evaluate(config: dict, genomes: list[dict], dt_scale: float) -> list[EvalResult]:
        return evaluate_batch(stored_run_config(config), genomes, dt_scale=dt_scale, **extra)

    return evaluate


def fake_evaluator(seconds_per_job: float = 0.0) -> Evaluator:
    """A physics-free evaluator for queue tests: fitness is a hash of the genome (deterministic)."""

    def evaluate(config: dict, genomes: list[dict], dt_scale: float) -> list[EvalResult]:
        if seconds_per_job > 0:
            time.sleep(seconds_per_job * len(genomes))
        return [EvalResult(EvalStatus.OK, fake_fitness(g), {}, {"fake": True}) for g in genomes]

    return evaluate


def fake_fitness(genome: dict) -> float:
    """A deterministic fitness in [0, 1) from the genome's canonical JSON."""
    digest = hashlib.sha256(json.dumps(genome, sort_keys=True).encode()).digest()
    return int.from_bytes(digest[:6], "big") / 2**48


def choose_evaluator(fake_eval_s: float | None = None, backend: str = "cpu") -> Evaluator:
    """The fake evaluator when asked for (argument or VOXEVO_FAKE_EVAL), the physics one on `backend`
    ("cpu" or "cuda") otherwise."""
    if fake_eval_s is None and os.environ.get(FAKE_EVAL_ENV, "") != "":
        fake_eval_s = float(os.environ[FAKE_EVAL_ENV])
    return physics_evaluator(backend) if fake_eval_s is None else fake_evaluator(fake_eval_s)
