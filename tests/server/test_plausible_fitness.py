"""An implausible fitness (beyond what the body could travel at its fastest elastic wave) is stored as
diverged, keeping the reported value, and never becomes the run's best (issue 25, item 6)."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from evolution.config import RunConfig
from evolution.result import EvalResult
from evolution.status import EvalStatus
from server.app import create_app
from server.plausible import fitness_bound

WAVE = math.sqrt(5e8 / 1e6)  # evosoro's stiff material: 22.4 m/s


def _config(**task) -> dict:
    data = RunConfig().model_dump(mode="json")
    data["task"] |= task
    return data


def test_the_bound_is_the_travel_at_the_palettes_fastest_wave_over_the_actuated_time():
    bound = fitness_bound(_config())
    assert bound is not None and bound.limit == pytest.approx(WAVE * (5.0 - 1.0) / 0.01)  # 8,944
    assert fitness_bound(_config(sim_time=9.0, voxel_size=0.02)).limit == pytest.approx(WAVE * 8.0 / 0.02)
    jump = fitness_bound(_config(kind="jumping", gravity=9.81))
    assert jump.limit == pytest.approx(WAVE**2 / (2 * 9.81) / 0.01)  # the launch height is lower
    assert "9.81 m/s^2" in jump.why
    assert fitness_bound(_config(kind="jumping", gravity=0.0)).limit == pytest.approx(bound.limit)
    assert fitness_bound({"population": 4}) is None  # a stand-in evolution's config: no physics, no bound


def test_a_result_at_the_bound_is_kept_and_one_beyond_is_stored_as_diverged_with_its_value():
    bound = fitness_bound(_config(kind="directed"))
    at = EvalResult(EvalStatus.OK, -bound.limit, {"fitness": -bound.limit}, {"n_voxels": 8})
    assert bound.check(at) == (at, None)  # directed travel may be negative, within the bound
    beyond = EvalResult(EvalStatus.OK, -1e308, {"fitness": -1e308}, {"n_voxels": 8})
    stored, why = bound.check(beyond)
    assert (stored.status, stored.fitness, stored.objectives) == (EvalStatus.DIVERGED, None, {})
    assert stored.metrics == {"n_voxels": 8, "implausible_fitness": -1e308}
    assert stored.reason == why and why.startswith(
        "implausible fitness -1e+308 voxel lengths: beyond 8,944.27"
    )


def test_the_server_stores_an_implausible_fitness_as_diverged_and_keeps_the_runs_best_sane(tmp_path):
    settings = settings_for(tmp_path, evolution="evolution")  # the real config: a task and a palette
    config = {"population": 4, "generations": 0, "reevaluate_best": False, "grid": {"x": 4, "y": 4, "z": 4}}
    with TestClient(create_app(settings)) as c:
        assert c.post("/runs", json={"config": config}).status_code == 201
        jobs = c.post("/jobs/claim", json={"worker_id": "w", "limit": 8}).json()["data"]
        fitness = [1e308, 3.0, 8944.0, 2.0]  # 8944 lies just within evosoro's bound
        reports = [
            {
                "job_id": j["id"],
                "lease_token": j["lease_token"],
                "status": "ok",
                "fitness": f,
                "objectives": {"fitness": f},
            }
            for j, f in zip(jobs, fitness, strict=True)
        ]
        answers = c.post("/jobs/report", json={"worker_id": "w", "reports": reports}).json()["data"]
        assert [a["accepted"] for a in answers] == [True] * 4
        assert answers[0]["detail"].startswith("stored as diverged: implausible fitness 1e+308 voxel lengths")
        assert [a["detail"] for a in answers[1:]] == [None] * 3
        run = c.get("/runs/1").json()
        assert run["status"] == "done" and run["progress"]["best_fitness"] == 8944.0
        wild = c.get(f"/individuals/{jobs[0]['individual_id']}").json()
        assert (wild["status"], wild["fitness"]) == ("diverged", None)
        assert wild["metrics"]["implausible_fitness"] == 1e308 and "beyond 8,944.27" in wild["error"]
        single = c.post("/runs", json={"config": config | {"seed": 2}}).json()["id"]
        job = c.post("/jobs/claim", json={"worker_id": "w", "limit": 1}).json()["data"][0]
        assert job["run_id"] == single
        ack = c.post(
            f"/jobs/{job['id']}/result",
            json={"worker_id": "w", "lease_token": job["lease_token"], "status": "ok", "fitness": 1e300},
        )
        assert ack.status_code == 200
        assert c.get(f"/individuals/{job['individual_id']}").json()["status"] == "diverged"


def test_a_local_run_stores_an_implausible_fitness_as_diverged_too(tmp_path):
    from voxevo.local_run import evolve_stored

    calls = []

    def wild(config: dict, genomes: list[dict], dt_scale: float) -> list[EvalResult]:
        calls.append(len(genomes))
        values = [1e308 if len(calls) == 1 and i == 0 else float(i) for i in range(len(genomes))]
        return [EvalResult(EvalStatus.OK, v, {"fitness": v}, {}) for v in values]

    config = RunConfig(population=4, generations=0, reevaluate_best=False).model_dump(mode="json")
    config["grid"] = {"x": 4, "y": 4, "z": 4}
    outcome = evolve_stored(config, tmp_path / "local.sqlite", evaluator=wild)
    assert outcome.run["status"] == "done" and outcome.run["progress"]["best_fitness"] == 3.0
