"""A direct-encoding run (encoding: direct) through the service's code path, with real physics on a
tiny lattice: the same lineage as the in-process loop; then its individuals through the REST API, the
dashboard's page, `voxevo export` (JSON and VXA) and `voxevo replay` (re-scored, rendered)."""

from __future__ import annotations

import json

import httpx
import pytest
from service_helpers import lineage_table

from engine.vxa import parse_vxa
from evolution.config import load_run_config
from evolution.decode import decode
from evolution.direct import DirectGenome
from evolution.loop import run_local
from server.local import LocalServer
from voxevo.cli import main
from voxevo.local_run import evolve_stored

CONFIG = {"name": "direct", "seed": 5, "encoding": "direct", "grid": {"x": 3, "y": 3, "z": 3},
          "population": 4, "generations": 2, "direct": {"mutation_rate": 0.1},
          "task": {"sim_time": 0.2, "settle_time": 0.05, "record_every": 0.05}}


@pytest.fixture(scope="module")
def stored_run(tmp_path_factory):
    """The run stored by the service's orchestrator, store and worker batch code; (db, run id, state)."""
    db = tmp_path_factory.mktemp("direct") / "direct.sqlite"
    outcome = evolve_stored(CONFIG, db)
    assert outcome.run["status"] == "done", outcome.run
    return db, outcome.run_id, outcome.run


@pytest.fixture(scope="module")
def server(stored_run):
    """The service over the stored run, in a thread of this process."""
    local = LocalServer(stored_run[0])
    local.start()
    yield local
    local.stop()


def test_the_service_path_breeds_the_lineage_of_the_local_loop(stored_run):
    db, run_id, _ = stored_run
    cfg = load_run_config(CONFIG)
    run = run_local(cfg)
    table = lineage_table(db, run_id)
    assert [row[0] for row in table] == sorted(run.individuals) and len(table) == 4 + 2 * (4 + 1)
    for local_id, born, parents, variation, genome, status, fitness, *_ in table:
        mine = run.individuals[local_id]
        assert mine.individual.genome == json.loads(genome)
        assert (mine.individual.born, list(mine.individual.parent_ids), mine.individual.variation) == (
            born, json.loads(parents), variation)
        assert (mine.status, mine.fitness) == (status, fitness)
        assert DirectGenome.from_dict(json.loads(genome)).shape == (3, 3, 3)
    assert any(row[3].startswith("mutate_cells(") for row in table)
    assert any(row[5] == "ok" and row[6] for row in table)  # real fitnesses, some of them moving


def test_an_individual_shows_exports_and_replays(stored_run, server, tmp_path, capsys):
    _, run_id, state = stored_run
    cfg = load_run_config(CONFIG)
    best_id = state["progress"]["best_individual_id"]
    ind = httpx.get(f"{server.url}/individuals/{best_id}", timeout=10.0).json()
    assert ind["genome"]["format"] == "direct"
    assert ind["grid"] == decode(cfg, ind["genome"]).grid.tolist()
    page = httpx.get(f"{server.url}/ui/individuals/{best_id}", timeout=10.0)
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    vxa = httpx.get(f"{server.url}/individuals/{best_id}/scene.vxa", timeout=10.0)
    assert vxa.status_code == 200 and parse_vxa(vxa.text).grid.shape == (3, 3, 3)

    out_json, out_vxa = tmp_path / "best.json", tmp_path / "best.vxa"
    for out in (out_json, out_vxa):
        assert main(["export", "--server", server.url, "--id", str(best_id), "--out", str(out)]) == 0
    exported = json.loads(out_json.read_text())
    assert exported["grid"] == ind["grid"] and exported["genome"] == ind["genome"]
    assert exported["phase"] is None and exported["run_id"] == run_id
    assert out_vxa.read_text() == vxa.text

    video = tmp_path / "best.mp4"
    code = main(["replay", "--server", server.url, "--run", str(run_id), "--out", str(video),
                 "--width", "80", "--height", "60", "--fps", "5", "--duration", "0.2"])
    assert code == 0, capsys.readouterr().err  # the replayed fitness matches the stored one
    assert video.stat().st_size > 0
