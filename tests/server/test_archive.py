"""GET /runs/{id}/archive with TestClient: a MAP-Elites run of the real evolution (no physics: a hash of
the genome is the fitness) serves the same archive evolution's own loop builds, whole after a restart;
unknown and non-MAP-Elites runs are refused with a clear answer."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from evolution.config import load_run_config
from evolution.descriptors import describe, material_counts
from evolution.loop import next_generation, run_local
from evolution.result import EvalResult
from server.app import create_app
from worker.runner import fake_fitness

CONFIG = {"algorithm": "map_elites", "population": 5, "newcomers": 2, "generations": 3, "seed": 8,
          "grid": {"x": 4, "y": 4, "z": 4}, "map_elites": {"descriptors": ["fill", "stiff_fraction"], "bins": [5, 4]}}


def fake_evaluate(cfg, genomes, dt_scale=1.0):
    """The fitness the test reports over the API, for evolution's own loop."""
    return [EvalResult("ok", fake_fitness(g), {"fitness": fake_fitness(g)}, {}) for g in genomes]


def _step(client: TestClient) -> int:
    """Claim and report one batch of jobs (fitness: worker.runner.fake_fitness); returns how many."""
    jobs = client.post("/jobs/claim", json={"worker_id": "w", "limit": 64}).json()["data"]
    reports = [{"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok",
                "fitness": fake_fitness(j["payload"]["genome"])} for j in jobs]
    if reports:
        assert client.post("/jobs/report", json={"worker_id": "w", "reports": reports}).status_code == 200
    return len(jobs)


def _archives(monkeypatch) -> list:
    """Each generation's archive in evolution's own loop on the same config and fitness."""
    import evolution.loop as loop

    archives = []

    def record(cfg, generation, candidates, next_id):
        b = next_generation(cfg, generation, candidates, next_id)
        archives.append(b.archive)
        return b

    monkeypatch.setattr(loop, "next_generation", record)
    run_local(load_run_config(CONFIG), evaluate=fake_evaluate)
    return archives


@pytest.fixture
def settings(tmp_path):
    return settings_for(tmp_path, evolution="evolution")


def test_the_archive_is_evolutions_and_describes_each_elites_body(settings, monkeypatch):
    expected = _archives(monkeypatch)
    with TestClient(create_app(settings)) as client:
        run_id = client.post("/runs", json={"config": CONFIG}).json()["id"]
        empty = client.get(f"/runs/{run_id}/archive").json()
        assert (empty["generation"], empty["data"], empty["coverage"], empty["qd_score"]) == (None, [], 0.0, 0.0)
        assert client.get(f"/runs/{run_id}").json()["progress"]["evaluations_total"] == 5 + 3 * (5 + 2)
        seen = []
        while _step(client):
            archive = client.get(f"/runs/{run_id}/archive").json()
            if archive["generation"] is not None and archive["generation"] not in [a["generation"] for a in seen]:
                seen.append(archive)
        assert client.get(f"/runs/{run_id}").json()["status"] == "done"
        assert [a["generation"] for a in seen] == [0, 1, 2, 3]
        for archive, mine in zip(seen, expected, strict=True):
            assert [(c["cell"], c["local_id"], c["fitness"]) for c in archive["data"]] == [
                (e.cell, e.id, e.fitness) for e in mine.elites]
            assert archive["coverage"] == pytest.approx(mine.coverage)
            assert archive["qd_score"] == pytest.approx(mine.qd_score)
        last = seen[-1]
        assert (last["descriptors"], last["bins"], last["ranges"]) == (
            ["fill", "stiff_fraction"], [5, 4], [[0.0, 1.0], [0.0, 1.0]])
        assert last["cells"] == 20 and last["filled"] == last["count"] == len(last["data"]) > 1
        assert last["coverage"] == last["filled"] / 20
        assert last["qd_score"] == pytest.approx(sum(c["fitness"] for c in last["data"]))
        assert last["fitness_unit"] == "voxel lengths"
        for cell in last["data"]:
            grid = np.array(client.get(f"/individuals/{cell['individual_id']}").json()["grid"], dtype=np.int8)
            values = describe(grid)
            assert cell["descriptors"] == pytest.approx({n: values[n] for n in last["descriptors"]})
            assert {k: cell[k] for k in material_counts(grid)} == material_counts(grid)
            assert cell["index"] == [cell["cell"] // 4, cell["cell"] % 4]
            assert min(int(values["fill"] * 5), 4) == cell["index"][0]  # the cell holds its values
        # the archive lives in the database: a restarted server serves it unchanged
    with TestClient(create_app(settings)) as client:
        assert client.get(f"/runs/{run_id}/archive").json() == last


def test_unknown_runs_and_other_algorithms_are_refused_clearly(settings):
    with TestClient(create_app(settings)) as client:
        missing = client.get("/runs/99/archive")
        assert missing.status_code == 404 and missing.json() == {"detail": "run 99 not found"}
        afpo = client.post("/runs", json={"config": CONFIG | {"algorithm": "afpo"}}).json()["id"]
        refused = client.get(f"/runs/{afpo}/archive")
        assert refused.status_code == 409
        assert refused.json()["detail"] == f"algorithm: run {afpo} uses afpo, not map_elites; it has no archive"
        assert client.get("/runs/0/archive").status_code == 422
        bad = client.post("/runs", json={"config": CONFIG | {"map_elites": {"descriptors": ["fill", "size"]}}})
        assert bad.status_code == 422 and "map_elites.descriptors.1" in bad.json()["detail"]
