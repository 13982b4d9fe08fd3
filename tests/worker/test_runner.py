"""Runner tests: payload in, report out, no server."""

from __future__ import annotations

import json
import math

import numpy as np

from evolution.result import EvalResult
from evolution.status import EvalStatus
from worker.runner import Task, choose_evaluator, fake_evaluator, fake_fitness, run_batch


def _tasks(n: int, dt_scale: float = 1.0) -> list[Task]:
    return [Task(i, f"tok{i}", {"seed": 1}, {"w": [i]}, dt_scale) for i in range(n)]


def test_fake_evaluator_is_deterministic_and_batched():
    calls = []
    fake = fake_evaluator()

    def counting(config, genomes, dt_scale):
        calls.append(len(genomes))
        return fake(config, genomes, dt_scale)

    reports = run_batch(_tasks(3) + _tasks(2, dt_scale=0.5), counting)
    assert calls == [3, 2]  # one evaluator call per (config, dt scale) group
    assert [r.job_id for r in reports] == [0, 1, 2, 0, 1]
    assert reports[1].result.fitness == fake_fitness({"w": [1]}) and reports[1].result.status == "ok"
    assert 0.0 <= reports[0].result.fitness < 1.0


def test_a_bad_genome_fails_alone():
    def evaluator(config, genomes, dt_scale):
        if any(g["w"] == [1] for g in genomes):
            raise ValueError("cannot decode genome 1")
        return [EvalResult(EvalStatus.OK, 1.0) for _ in genomes]

    reports = run_batch(_tasks(3), evaluator)
    assert [r.result.status for r in reports] == ["ok", "failed", "ok"]
    assert [r.failed for r in reports] == [False, True, False]
    assert "cannot decode genome 1" in reports[1].result.reason


def test_results_are_made_json_safe():
    def evaluator(config, genomes, dt_scale):
        return [
            EvalResult(EvalStatus.OK, np.float64(2.5), metrics={"com": np.array([1.0, np.nan]), "n": np.int64(3)}),
            EvalResult(EvalStatus.OK, math.inf),
            EvalResult(EvalStatus.INVALID, None, reason="fill 0.1 < min_fill 0.3"),
            EvalResult("weird", None),  # type: ignore[arg-type]  # a status outside EvalStatus
            EvalResult(EvalStatus.FAILED, None, reason="scene refused: dt_frac"),
        ]

    ok, inf, invalid, weird, refused = (r.result for r in run_batch(_tasks(5), evaluator))
    assert ok.fitness == 2.5 and ok.metrics == {"com": [1.0, None], "n": 3}
    assert inf.status == "diverged" and inf.fitness is None
    assert invalid.status == "invalid" and invalid.reason.startswith("fill")
    assert weird.status == "failed" and "weird" in weird.reason
    assert refused.status == "failed" and refused.reason == "scene refused: dt_frac"


def test_task_from_claim_json_and_env_selects_fake(monkeypatch):
    job = {
        "id": 7,
        "lease_token": "t",
        "payload": {"config": {"a": 1}, "genome": {"g": 1}, "dt_scale": 0.5, "kind": "robustness"},
    }
    task = Task.from_json(job)
    assert (task.job_id, task.dt_scale, task.kind, task.genome) == (7, 0.5, "robustness", {"g": 1})
    monkeypatch.setenv("VOXEVO_FAKE_EVAL", "0")
    assert choose_evaluator()({}, [{"g": 1}], 1.0)[0].fitness == fake_fitness({"g": 1})


def test_a_report_reaches_the_store_as_the_result_it_was():
    """One shape: the worker's EvalResult, sent as JSON, is the EvalResult the server's schema rebuilds
    (and the store records); a failed attempt stays a failed attempt."""
    from server.schemas import JobReport
    from server.store import Outcome

    def evaluator(config, genomes, dt_scale):
        return [EvalResult(EvalStatus.OK, 1.5, {"fitness": 1.5}, {"n_voxels": 8}),
                EvalResult(EvalStatus.INVALID, None, {}, {"n_voxels": 0}, "empty body"),
                EvalResult(EvalStatus.FAILED, None, reason="scene refused")]

    reports = run_batch(_tasks(4)[1:], evaluator)  # job ids from 1, as the server's
    back = [JobReport.model_validate_json(json.dumps(r.to_json())).result() for r in reports]
    assert Outcome is EvalResult
    assert back[:2] == [r.result for r in reports[:2]] and back[0].wall_s is not None
    assert back[2].status == EvalStatus.FAILED and back[2].reason == "scene refused" and reports[2].failed
