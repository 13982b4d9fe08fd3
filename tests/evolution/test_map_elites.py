"""Tests MAP-Elites: the archive (pyribs') against an independent per-cell brute force, the
breeding contract, reproducibility, coverage and bad configs; a fast fake evaluator throughout."""

from __future__ import annotations

import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from evo_helpers import fake_evaluate, small_config

from evolution.config import ConfigError, load_run_config
from evolution.decode import decode
from evolution.loop import initial_population, next_generation, run_local
from evolution.map_elites import build_archive
from evolution.population import Evaluated

ROOT = Path(__file__).resolve().parents[2]
ARCHIVE = {"descriptors": ["fill", "muscle_fraction"], "bins": [6, 5]}


def _config(**overrides):
    return small_config(**({"algorithm": "map_elites", "map_elites": ARCHIVE, "newcomers": 2} | overrides))


def _evaluated(cfg, individuals):
    return [Evaluated(ind, r.status, r.fitness, r.objectives, r.metrics)
            for ind, r in zip(individuals, fake_evaluate(cfg, [i.genome for i in individuals]), strict=True)]


def _exact(grid: np.ndarray, name: str) -> Fraction:
    """A descriptor by counting cells one by one, as an exact fraction (independent of the module)."""
    filled = [(x, y, z) for x in range(grid.shape[0]) for y in range(grid.shape[1])
              for z in range(grid.shape[2]) if grid[x, y, z] != 0]
    if not filled:
        return Fraction(0)
    if name == "fill":
        return Fraction(len(filled), grid.size)
    if name == "muscle_fraction":
        return Fraction(sum(grid[c] in (3, 4) for c in filled), len(filled))
    if name == "stiff_fraction":
        return Fraction(sum(grid[c] == 2 for c in filled), len(filled))
    extent = [max(c[a] for c in filled) - min(c[a] for c in filled) + 1 for a in range(3)]
    if name == "elongation":
        return 1 - Fraction(min(extent), max(extent))
    return Fraction(extent[2], grid.shape[2])  # height


def _brute_force_archive(cfg, evaluated) -> dict[int, tuple[int, float]]:
    """cell -> (id, fitness): the fittest individual of each cell, the oldest among equals."""
    names, bins = cfg.map_elites.descriptors, cfg.map_elites.bins
    best: dict[int, tuple[int, float]] = {}
    for e in evaluated:
        if e.fitness is None:
            continue
        grid = decode(cfg, e.individual.genome).grid
        axes = [min(math.floor(_exact(grid, n) * b), b - 1) for n, b in zip(names, bins, strict=True)]
        cell = axes[0] * bins[1] + axes[1]
        held = best.get(cell)
        if held is None or e.fitness > held[1] or (e.fitness == held[1] and e.id < held[0]):
            best[cell] = (e.id, e.fitness)
    return best


def _generations(cfg, n):
    """Breeds n generations by hand; yields (breeding, every individual evaluated so far)."""
    seen = {}
    candidates = _evaluated(cfg, initial_population(cfg))
    next_id = cfg.population
    for g in range(n):
        seen.update((e.id, e) for e in candidates)
        b = next_generation(cfg, g, candidates, next_id)
        yield b, list(seen.values())
        by_id = {e.id: e for e in b.population}
        candidates = [by_id[i.id].with_individual(i) for i in b.carried] + _evaluated(cfg, b.children)
        next_id += len(b.children)


def test_each_elite_is_the_fittest_of_its_cell_over_everything_evaluated():
    cfg = _config(seed=4)
    coverage = []
    for b, seen in _generations(cfg, 8):
        expected = _brute_force_archive(cfg, seen)
        assert {e.cell: (e.id, e.fitness) for e in b.archive.elites} == expected
        assert [e.id for e in b.population] == sorted(i for i, _ in expected.values())
        assert b.archive.qd_score == pytest.approx(sum(f for _, f in expected.values()))
        coverage.append(b.archive.coverage)
    assert coverage == sorted(coverage) and coverage[-1] > coverage[0]  # an elite never leaves its cell
    assert coverage[-1] == len(expected) / 30


def test_breeding_follows_the_contract():
    cfg = _config()
    cands = _evaluated(cfg, initial_population(cfg))
    b = next_generation(cfg, 0, list(reversed(cands)), next_id=cfg.population)
    elites = {e.id for e in b.population}
    assert [e.id for e in b.population] == sorted(elites) == b.archive.ids
    assert [c.id for c in b.carried] == [e.id for e in b.population]
    assert all(c.age == e.individual.age + 1 for c, e in zip(b.carried, b.population, strict=True))
    assert [c.id for c in b.children] == list(range(cfg.population, 2 * cfg.population + cfg.newcomers))
    mutants, newcomers = b.children[: cfg.population], b.children[cfg.population:]
    assert all(len(c.parent_ids) == 1 and c.parent_ids[0] in elites for c in mutants)
    assert all(c.parent_ids == () and c.variation == "random" and c.age == 0 for c in newcomers)
    assert all(c.born == 1 for c in b.children)
    assert next_generation(cfg, 0, cands, next_id=cfg.population) == b  # order of the candidates: no matter


def test_only_individuals_with_a_fitness_enter_and_an_empty_archive_breeds_random_bodies():
    cfg = _config()
    cands = _evaluated(cfg, initial_population(cfg))
    dropped = {cands[0].id, cands[3].id}
    cands = [Evaluated(e.individual, "diverged", None) if e.id in dropped else e for e in cands]
    b = next_generation(cfg, 0, cands, next_id=cfg.population)
    assert not dropped & {e.id for e in b.population}
    nobody = [Evaluated(e.individual, "invalid", None) for e in cands]
    b = next_generation(cfg, 0, nobody, next_id=cfg.population)
    assert b.population == [] and b.archive.elites == () and b.archive.coverage == 0.0
    assert len(b.children) == cfg.population + cfg.newcomers
    assert all(c.variation == "random" for c in b.children)


def test_a_run_is_reproducible_from_its_seed():
    def lineage(run):
        return [e.to_dict() for e in sorted(run.individuals.values(), key=lambda e: e.id)], \
            [e.id for e in run.population]

    cfg = _config(generations=6)
    first = run_local(cfg, evaluate=fake_evaluate)
    assert lineage(run_local(cfg, evaluate=fake_evaluate)) == lineage(first)
    other = run_local(_config(generations=6, seed=99), evaluate=fake_evaluate)
    assert lineage(other)[0] != lineage(first)[0]
    assert len(first.individuals) == cfg.population + 6 * (cfg.population + cfg.newcomers)
    assert sorted(e.id for e in first.population) == [e.id for e in first.population]


def test_the_evaluation_budget_ends_the_run():
    cfg = _config(generations=50, max_evaluations=20)
    run = run_local(cfg, evaluate=fake_evaluate)
    assert 20 <= run.distinct < 20 + cfg.population + cfg.newcomers
    assert len(run.generations) < 51


def test_bad_archive_configs_name_the_field():
    with pytest.raises(ConfigError, match=r"map_elites\.descriptors\.0"):
        _config(map_elites={"descriptors": ["volume", "fill"]})
    with pytest.raises(ConfigError, match=r"map_elites.*bins\.1: 101 cells is over the limit 100"):
        _config(map_elites={"bins": [10, 101]})
    with pytest.raises(ConfigError, match=r"map_elites.*descriptors: the two axes must differ"):
        _config(map_elites={"descriptors": ["fill", "fill"]})
    with pytest.raises(ConfigError, match=r"map_elites\.bins\.0"):
        _config(map_elites={"bins": [0, 5]})
    with pytest.raises(ConfigError, match=r"max_evaluations: 5 is below one generation \(population 6\)"):
        _config(max_evaluations=5)
    assert load_run_config({"algorithm": "map_elites"}).map_elites.bins == (10, 10)


def test_pyribs_and_with_it_numba_load_only_when_a_map_elites_generation_is_built():
    """The server breeds with this code and starts without Numba: importing evolution and breeding any
    other algorithm loads neither pyribs nor Numba; a MAP-Elites generation loads pyribs (its archive),
    never the engine."""
    code = (
        "import sys\n"
        "import evolution.map_elites\n"
        "from evolution.config import load_run_config\n"
        "from evolution.loop import initial_population, next_generation\n"
        "from evolution.population import Evaluated\n"
        "def loaded():\n"
        "    return sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'ribs', 'engine'})\n"
        "for algorithm in ('afpo', 'map_elites'):\n"
        "    cfg = load_run_config({'algorithm': algorithm, 'population': 4, 'grid': {'x': 4, 'y': 4, 'z': 4}})\n"
        "    cands = [Evaluated(i, 'ok', float(i.id)) for i in initial_population(cfg)]\n"
        "    b = next_generation(cfg, 0, cands, 4)\n"
        "    print(algorithm, loaded())\n"
        "assert b.archive.elites and len(b.children) == 5\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["afpo []", "map_elites ['numba', 'ribs']"]


def test_build_archive_measures_the_decoded_body():
    cfg = _config()
    cands = _evaluated(cfg, initial_population(cfg))
    archive = build_archive(cfg, cands)
    by_id = {e.id: e for e in cands}
    for elite in archive.elites:
        grid = decode(cfg, by_id[elite.id].individual.genome).grid
        assert elite.body.descriptors["fill"] == pytest.approx(float(_exact(grid, "fill")))
        assert elite.body.counts["n_voxels"] == int(np.count_nonzero(grid))
        assert elite.fitness == by_id[elite.id].fitness
