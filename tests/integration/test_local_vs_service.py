"""A local run and a service run of the same config and seed agree: individuals, ids, fitnesses,
robustness re-evaluations and fragile flags.

Three paths, real physics on a tiny config: the service (a `voxevo serve` subprocess and a
`voxevo worker` subprocess), `voxevo evolve` (in this process, into the same kind of SQLite store),
and evolution's own in-process loop (`evolution.loop.run_local`, no store at all). A MAP-Elites run
takes the same three paths with the worker's physics-free fitness (a hash of the genome): what it
checks is the breeding and the stored archives, not the physics.
"""

from __future__ import annotations

import json

import pytest
from service_helpers import (
    TINY,
    TINY_PHYSICS,
    Server,
    archive_table,
    lineage_table,
    rows,
    start_worker,
    stop_process,
)

from evolution.config import load_run_config
from evolution.evaluate import relative_change
from evolution.loop import run_local
from evolution.result import EvalResult
from voxevo.cli import main
from voxevo.local_run import evolve_stored
from worker.runner import fake_evaluator, fake_fitness

# AFPO with a newcomer per generation; a threshold small enough that some half-step re-evaluations
# move by more than it and others do not (0.2 % to 18 % on this config when written), so both
# judgements are made on both paths. The local loop's old rule checked 3 of these 6 new bests.
CONFIG = TINY_PHYSICS | {"generations": 3, "newcomers": 1, "fragility_threshold": 0.01}
ELITES = TINY | {"algorithm": "map_elites", "generations": 4, "newcomers": 2, "seed": 12,
                 "map_elites": {"descriptors": ["fill", "stiff_fraction"], "bins": [6, 6]}}


@pytest.fixture(scope="module")
def service_run(tmp_path_factory):
    """The run through the service; returns (database, run id, run state)."""
    tmp = tmp_path_factory.mktemp("service")
    server = Server(tmp / "service.sqlite", lease_s=30).start()
    worker = start_worker(server.url, tmp / "worker.log", processes=1, batch=2, fake_eval_s=None)
    try:
        run_id = server.submit(CONFIG)
        state = server.wait_done(run_id, 150)
    finally:
        stop_process(worker)
        server.stop()
    assert state["status"] == "done", state
    return server.db, run_id, state


def _robustness(db, run_id) -> dict[int, tuple]:
    """local id -> (fitness, fitness_half, fragile) of every re-evaluated individual."""
    checked = rows(
        db,
        "SELECT i.local_id, i.fitness, i.fitness_half, i.fragile FROM job j JOIN individual i "
        "ON i.id = j.individual_id WHERE j.run_id = ? AND j.kind = 'robustness' AND j.status = 'done'",
        run_id,
    )
    return {local: (fit, half, None if fragile is None else bool(fragile)) for local, fit, half, fragile in checked}


def test_voxevo_evolve_stores_what_the_service_stores(service_run, tmp_path, capsys):
    service_db, service_id, state = service_run
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps(CONFIG))  # JSON is YAML
    local_db = tmp_path / "local.sqlite"
    assert main(["evolve", str(config), "--out", str(local_db)]) == 0
    out = capsys.readouterr().out
    assert "run 1: done" in out and f"voxevo serve --db {local_db}" in out

    service_table, local_table = lineage_table(service_db, service_id), lineage_table(local_db, 1)
    assert len(service_table) == 6 + 3 * (6 + 1)  # population + generations x (children + newcomer)
    assert any(row[5] == "ok" and row[6] for row in service_table)  # real fitnesses
    assert local_table == service_table  # ids, births, parents, genomes, statuses, fitnesses, flags
    checks = _robustness(service_db, service_id)
    assert len(checks) >= 2 and any(c[2] for c in checks.values())
    assert _robustness(local_db, 1) == checks
    # the service's fragile count is the number of flags, and the run ids agree
    assert state["progress"]["fragile"] == sum(1 for c in checks.values() if c[2])
    ((best_local,),) = rows(local_db, "SELECT local_id FROM individual WHERE id = "
                                      "(SELECT best_individual_id FROM run WHERE id = 1)")
    ((best_service,),) = rows(service_db, "SELECT local_id FROM individual WHERE id = ?",
                              state["progress"]["best_individual_id"])
    assert best_local == best_service


def test_the_in_process_loop_makes_the_same_checks_as_the_service(service_run):
    service_db, service_id, _ = service_run
    cfg = load_run_config(CONFIG)
    run = run_local(cfg)
    table = lineage_table(service_db, service_id)
    assert sorted(run.individuals) == [row[0] for row in table]
    for local_id, born, parents, variation, genome, status, fitness, *_ in table:
        mine = run.individuals[local_id]
        assert (mine.individual.born, list(mine.individual.parent_ids), mine.individual.variation) == (
            born, json.loads(parents), variation)
        assert mine.individual.genome == json.loads(genome)
        assert (mine.status, mine.fitness) == (status, fitness)
    checks = _robustness(service_db, service_id)
    assert {i: (r["fitness"], r["fitness_half"], r["fragile"]) for i, r in run.robustness.items()} == checks
    for full, half, fragile in checks.values():  # the flag is the configured rule, not a stored guess
        assert fragile == (relative_change(full, half) > cfg.fragility_threshold)


def test_a_map_elites_run_is_the_same_through_the_service_voxevo_evolve_and_the_local_loop(tmp_path):
    server = Server(tmp_path / "service.sqlite", lease_s=30).start()
    worker = start_worker(server.url, tmp_path / "worker.log", processes=1, batch=3, fake_eval_s=0.0)
    try:
        run_id = server.submit(ELITES)
        assert server.wait_done(run_id, 120)["status"] == "done"
    finally:
        stop_process(worker)
        server.stop()
    service_table, service_archives = lineage_table(server.db, run_id), archive_table(server.db, run_id)
    assert len(service_table) == 6 + 4 * (6 + 2)
    assert {g for g, *_ in service_archives} == set(range(5))

    # voxevo evolve's own path (voxevo.local_run.evolve_stored) with the worker's fake evaluator
    local_db = tmp_path / "local.sqlite"
    cfg = load_run_config(ELITES)
    evolve_stored(cfg.model_dump(mode="json"), local_db, evaluator=fake_evaluator())
    assert lineage_table(local_db, 1) == service_table
    assert archive_table(local_db, 1) == service_archives

    def evaluate(cfg, genomes, dt_scale=1.0):
        return [EvalResult("ok", fake_fitness(g), {"fitness": fake_fitness(g)}, {"fake": True}) for g in genomes]

    run = run_local(cfg, evaluate=evaluate)
    assert sorted(run.individuals) == [row[0] for row in service_table]
    for local_id, born, parents, variation, genome, status, fitness, *_ in service_table:
        mine = run.individuals[local_id].individual
        assert (mine.born, list(mine.parent_ids), mine.variation, mine.genome) == (
            born, json.loads(parents), variation, json.loads(genome))
        assert (run.individuals[local_id].status, run.individuals[local_id].fitness) == (status, fitness)
    final = [(local, fitness) for g, _, local, fitness, _ in service_archives if g == 4]
    assert sorted(final) == [(e.id, e.fitness) for e in run.population]
