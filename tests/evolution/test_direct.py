"""Tests the direct encoding: the genome's JSON form and its checks, decoding, random draws, cell
mutation and its rate, neutral-mutation rejection, local runs, and a real-engine evaluation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from evo_helpers import components, fake_evaluate, small_config
from hypothesis import given, settings
from hypothesis import strategies as st

from evolution.config import ConfigError
from evolution.decode import decode, load_genome
from evolution.direct import DirectGenome, mutate_cells, random_cells, redraw_values
from evolution.evaluate import _safe_decode, evaluate_batch
from evolution.loop import initial_population, run_local
from evolution.operators import mutate, mutate_direct_once, random_genome

DIRECT = small_config(encoding="direct")  # 4x4x4, empty_probability 0.2, rate 1 / 64


def _genome(seed: int = 0, cfg=DIRECT) -> DirectGenome:
    genome, _ = random_genome(cfg, np.random.default_rng(seed))
    assert isinstance(genome, DirectGenome)
    return genome


# --- the genome as data ---------------------------------------------------------------------------


def test_json_round_trip_is_lossless():
    g = _genome(1)
    text = g.to_json()
    back = DirectGenome.from_json(text)
    assert back == g and hash(back) == hash(g) and back.to_dict() == g.to_dict()
    assert back.grid.dtype == np.int8 and back.shape == (4, 4, 4)
    data = json.loads(text)
    assert data["format"] == "direct" and data["shape"] == [4, 4, 4]
    assert data["cells"] == g.grid.ravel(order="C").tolist()  # C order: x slowest, z fastest
    assert load_genome(data) == g


def test_the_grid_is_frozen_and_a_copy():
    source = np.ones((2, 2, 2), dtype=np.int64)
    g = DirectGenome(source)
    source[0, 0, 0] = 4
    assert g.grid[0, 0, 0] == 1
    with pytest.raises(ValueError, match="read-only"):
        g.grid[0, 0, 0] = 2


def _valid_dict() -> dict:
    return {"format": "direct", "shape": [1, 2, 2], "cells": [0, 1, 3, 4]}


@pytest.mark.parametrize(("change", "message"), [
    ({"format": 1}, "format is 1"),
    ({"colour": "red"}, "unknown keys \\['colour'\\]"),
    ({"shape": [2, 2]}, "shape must be three positive integers"),
    ({"shape": [1, 0, 4]}, "shape must be three positive integers"),
    ({"shape": [1, True, 4]}, "shape must be three positive integers"),
    ({"shape": "1x2x2"}, "shape must be three positive integers"),
    ({"cells": "0134"}, "cells must be a list"),
    ({"cells": [0, 1, 3]}, "3 cells for shape \\[1, 2, 2\\] \\(4 cells\\)"),
    ({"cells": [0, 1, 5, 4]}, "cells\\[2\\] is 5"),
    ({"cells": [0, -1, 3, 4]}, "cells\\[1\\] is -1"),
    ({"cells": [0, 1, 3.0, 4]}, "cells\\[2\\] is 3.0"),
    ({"cells": [True, 1, 3, 4]}, "cells\\[0\\] is True"),
])
def test_malformed_genomes_are_refused_naming_the_problem(change, message):
    with pytest.raises(ValueError, match=message):
        DirectGenome.from_dict(_valid_dict() | change)
    assert DirectGenome.from_dict(_valid_dict()).n_cells == 4  # the unchanged dict is fine


def test_a_missing_field_and_a_non_mapping_are_refused():
    data = _valid_dict()
    del data["cells"]
    with pytest.raises(ValueError, match="cells must be a list"):
        DirectGenome.from_dict(data)
    with pytest.raises(ValueError, match="expected a mapping, got list"):
        DirectGenome.from_dict([0, 1, 2])


def test_a_malformed_genome_evaluates_as_an_invalid_individual():
    bad = {"format": "direct", "shape": [4, 4, 4], "cells": [9] * 64}
    pheno = _safe_decode(DIRECT, bad)
    assert not pheno.valid and pheno.reason.startswith("malformed genome: direct genome: cells[0] is 9")
    (result,) = evaluate_batch(DIRECT, [bad])
    assert result.status == "invalid" and "cells[0] is 9" in result.reason


# --- decoding -------------------------------------------------------------------------------------


def test_decoding_keeps_the_largest_component_and_checks_validity():
    grid = np.zeros((4, 4, 4), dtype=np.int8)
    grid[:2] = 3  # a 2x4x4 slab of muscle: 32 cells
    grid[3, 0, 0] = 1  # an island, cut off by the empty x = 2 layer
    pheno = decode(DIRECT, DirectGenome(grid).to_dict())
    kept = grid.copy()
    kept[3, 0, 0] = 0
    assert np.array_equal(pheno.grid, kept) and pheno.valid and pheno.phase is None
    assert len(components(pheno.grid > 0)) == 1
    thin = np.zeros((4, 4, 4), dtype=np.int8)
    thin[0, 0, :] = 3
    assert decode(DIRECT, DirectGenome(thin)).reason == "fill 0.062 < min_fill 0.3"


def test_a_direct_body_decodes_as_the_cppn_body_with_the_same_grid():
    # the largest-component rule, validity and phenotype key are the CPPN's: a direct genome holding a
    # CPPN body's grid is the same robot
    cppn = small_config()
    for seed in range(5):
        genome, body = random_genome(cppn, np.random.default_rng(seed))
        again = decode(DIRECT, DirectGenome(body.grid))
        assert np.array_equal(again.grid, body.grid) and again.key() == body.key() and again.valid


def test_a_genome_of_the_other_encoding_or_shape_is_refused():
    cppn = small_config()
    cppn_genome, _ = random_genome(cppn, np.random.default_rng(0))
    with pytest.raises(ValueError, match="a direct genome, but the run's encoding is cppn"):
        decode(cppn, _genome().to_dict())
    with pytest.raises(ValueError, match="a cppn genome, but the run's encoding is direct"):
        decode(DIRECT, cppn_genome.to_dict())
    with pytest.raises(ValueError, match="direct genome of shape \\[3, 3, 3\\], but the grid is \\[4, 4, 4\\]"):
        decode(DIRECT, DirectGenome(np.full((3, 3, 3), 3)))


def test_a_phase_output_with_the_direct_encoding_is_refused():
    with pytest.raises(ConfigError, match="decoder.phase_offset: a phase output needs encoding: cppn"):
        small_config(encoding="direct", decoder={"phase_offset": True})
    assert small_config(encoding="cppn", decoder={"phase_offset": True}).decoder.phase_offset


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(1, 5)), st.floats(0.0, 0.95),
       st.floats(1e-3, 1.0), st.integers(0, 2**32 - 1))
def test_any_drawn_or_mutated_genome_round_trips_and_decodes_to_one_body_or_a_reason(shape, empty, rate, seed):
    cfg = small_config(encoding="direct", grid=dict(zip("xyz", shape, strict=True)))
    rng = np.random.default_rng(seed)
    parent = random_cells(shape, rng, empty)
    child, _ = mutate_cells(parent, rng, rate, empty)
    assert np.count_nonzero(child.grid != parent.grid) >= 1
    for g in (parent, child):
        assert DirectGenome.from_json(g.to_json()) == g
        body = decode(cfg, g.to_dict())
        filled = body.grid > 0
        assert np.all(body.grid[filled] == g.grid[filled])  # cells kept as given, others emptied
        assert body.valid == (body.reason is None)
        assert len(components(filled)) <= 1 and (body.valid or body.reason)


# --- random genomes -------------------------------------------------------------------------------


def _binomial_ok(count: int, n: int, p: float, z: float = 5.0) -> bool:
    """Whether `count` successes of `n` trials lie within z standard deviations of n p."""
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p))


def test_random_genomes_are_valid_and_deterministic_from_the_seed():
    a, pa = random_genome(DIRECT, np.random.default_rng(11))
    b, pb = random_genome(DIRECT, np.random.default_rng(11))
    c, _ = random_genome(DIRECT, np.random.default_rng(12))
    assert a == b and pa.key() == pb.key() and a != c
    assert pa.valid and np.array_equal(pa.grid, decode(DIRECT, a).grid)
    assert [i.genome for i in initial_population(DIRECT)] == [i.genome for i in initial_population(DIRECT)]
    for ind in initial_population(DIRECT):
        body = decode(DIRECT, ind.genome)
        assert body.valid and ind.phenotype_key == body.key() and ind.cost > 0


@pytest.mark.parametrize("empty", [0.0, 0.2, 0.7])
def test_random_cells_follow_the_empty_probability_and_equal_materials(empty):
    g = random_cells((40, 40, 40), np.random.default_rng(3), empty)
    counts = np.bincount(g.grid.ravel(), minlength=5)
    n = g.n_cells
    assert _binomial_ok(int(counts[0]), n, empty)
    for material in range(1, 5):
        assert _binomial_ok(int(counts[material]), n, (1 - empty) / 4)


def test_an_unreachable_validity_rule_raises_after_the_attempts():
    cfg = small_config(encoding="direct", direct={"empty_probability": 0.95}, mutation={"max_init_attempts": 4})
    with pytest.raises(RuntimeError, match="no valid random body in 4 draws \\(last: fill"):
        random_genome(cfg, np.random.default_rng(0))


# --- mutation -------------------------------------------------------------------------------------


def _changed(parent: DirectGenome, child: DirectGenome) -> np.ndarray:
    return np.flatnonzero(parent.grid.ravel() != child.grid.ravel())


@pytest.mark.parametrize(("shape", "rate"), [((4, 4, 4), None), ((6, 6, 6), 0.05), ((3, 3, 3), 0.5)])
def test_the_number_of_changed_cells_follows_the_rate(shape, rate):
    # each cell is picked with probability r, and one cell when none was: the count is max(B, 1) for
    # B ~ Binomial(n, r), mean n r + (1 - r)^n, and every picked cell changes
    cfg = small_config(encoding="direct", grid=dict(zip("xyz", shape, strict=True)), direct={"mutation_rate": rate})
    n = math.prod(shape)
    r = 1 / n if rate is None else rate
    parent = random_cells(shape, np.random.default_rng(1), 0.2)
    rng = np.random.default_rng(2)
    draws = 3000
    counts = np.array([_changed(parent, mutate_direct_once(cfg, parent, rng)[0]).size for _ in range(draws)])
    p0 = (1 - r) ** n
    mean = n * r + p0
    second = n * r * (1 - r) + (n * r) ** 2 + p0  # E[max(B, 1)^2] = E[B^2] + P(B = 0)
    sd = math.sqrt(second - mean**2)
    assert counts.min() >= 1
    assert abs(counts.mean() - mean) <= 5 * sd / math.sqrt(draws), (counts.mean(), mean)


def test_a_redrawn_cell_always_changes_and_follows_the_random_draw_given_that():
    p = 0.2
    rng = np.random.default_rng(4)
    old = np.repeat(np.arange(5, dtype=np.int8), 20_000)
    new = redraw_values(old, rng, p)
    assert not np.any(new == old) and new.min() >= 0 and new.max() <= 4
    from_empty = new[old == 0]
    for material in range(1, 5):  # from empty: one of the four materials, equally likely
        assert _binomial_ok(int(np.sum(from_empty == material)), from_empty.size, 0.25)
    to_empty = p / (p + 0.75 * (1 - p))  # from a material: a random cell's odds without the old value
    for material in range(1, 5):
        after = new[old == material]
        assert _binomial_ok(int(np.sum(after == 0)), after.size, to_empty)
        for other in set(range(1, 5)) - {material}:
            assert _binomial_ok(int(np.sum(after == other)), after.size, (1 - to_empty) / 3)


def test_the_variation_names_the_changes():
    parent = random_cells((5, 5, 5), np.random.default_rng(0), 0.2)
    child, detail = mutate_cells(parent, np.random.default_rng(1), 0.04, 0.2)
    changed = _changed(parent, child)
    head = f"mutate_cells({changed.size}: "
    assert detail.startswith(head) and detail.endswith(", ...)" if changed.size > 3 else ")")
    listed = detail[len(head):].removesuffix(")").removesuffix(", ...").split(", (")
    assert len(listed) == min(3, changed.size)
    for text, cell in zip(listed, changed, strict=False):
        i, j, k = np.unravel_index(cell, parent.shape)
        assert text.lstrip("(") == f"{i},{j},{k}) {parent.grid[i, j, k]}->{child.grid[i, j, k]}"
    one, detail = mutate_cells(parent, np.random.default_rng(1), 1e-9, 0.2)  # nothing picked: one cell
    assert _changed(parent, one).size == 1 and detail.startswith("mutate_cells(1: (") and "..." not in detail


def test_neutral_and_invalid_mutations_are_rejected_as_for_the_cppn():
    # a slab of muscle at x < 2 and empty x >= 2: a cell filled at x = 3 is cut off and dropped
    # (neutral), one emptied may break validity; the child is the first attempt that changes the body
    grid = np.zeros((4, 4, 4), dtype=np.int8)
    grid[:2] = 3
    parent = DirectGenome(grid)
    parent_body = decode(DIRECT, parent)
    assert parent_body.valid
    rejected = 0
    for seed in range(40):
        child, variation, body = mutate(DIRECT, parent, np.random.default_rng(seed))
        assert body.valid and body.key() != parent_body.key() and variation.startswith("mutate_cells(")
        assert body.key() == decode(DIRECT, child).key()
        replay = np.random.default_rng(seed)  # the same draws, one attempt at a time
        while True:
            attempt, detail = mutate_direct_once(DIRECT, parent, replay)
            tried = decode(DIRECT, attempt)
            if tried.valid and tried.key() != parent_body.key():
                break
            rejected += 1
        assert (attempt, detail) == (child, variation)
    assert rejected > 0  # some first attempts were neutral or invalid and skipped


def test_rejection_gives_up_after_the_bound():
    # min_fill 1.0 from a half-empty parent: no single-cell change fills the lattice
    cfg = small_config(encoding="direct", decoder={"min_fill": 1.0}, mutation={"max_attempts": 5})
    grid = np.zeros((4, 4, 4), dtype=np.int8)
    grid[:2] = 3
    parent = DirectGenome(grid)
    child, variation, body = mutate(cfg, parent, np.random.default_rng(0))
    assert child == parent and variation == "unchanged(5 neutral or invalid attempts)"
    assert body.key() == decode(cfg, parent).key()


# --- runs -----------------------------------------------------------------------------------------


def _lineage(run) -> list[dict]:
    return [e.to_dict() for e in sorted(run.individuals.values(), key=lambda e: e.id)]


@pytest.mark.parametrize("algorithm", ["afpo", "random"])
def test_a_local_run_is_reproducible_from_its_seed(algorithm):
    cfg = small_config(encoding="direct", algorithm=algorithm)
    run = run_local(cfg, evaluate=fake_evaluate)
    assert _lineage(run) == _lineage(run_local(cfg, evaluate=fake_evaluate))
    other = small_config(encoding="direct", algorithm=algorithm, seed=cfg.seed + 1)
    assert _lineage(run) != _lineage(run_local(other, evaluate=fake_evaluate))
    so_far = [g.best_so_far for g in run.generations]
    assert len(so_far) == cfg.generations + 1 and so_far == sorted(so_far)
    mutated = 0
    for e in run.individuals.values():
        ind = e.individual
        assert DirectGenome.from_dict(ind.genome).shape == (4, 4, 4)
        assert e.status == "ok"  # random draws and accepted mutations are valid bodies
        assert all(p in run.individuals and p < ind.id for p in ind.parent_ids)
        if ind.parent_ids:
            assert ind.variation.startswith(("mutate_cells(", "unchanged("))
            parent = run.individuals[ind.parent_ids[0]].individual
            differ = decode(cfg, ind.genome).key() != decode(cfg, parent.genome).key()
            assert differ == ind.variation.startswith("mutate_cells(")
            mutated += differ
        else:
            assert ind.variation == "random"
    assert (mutated > 0) == (algorithm == "afpo")


def test_a_direct_body_evaluates_on_the_real_engine():
    pytest.importorskip("engine.batch", reason="the engine's batch simulator is not available")
    cfg = small_config(encoding="direct", grid={"x": 3, "y": 3, "z": 3},
                       task={"sim_time": 0.2, "settle_time": 0.05, "record_every": 0.05})
    genome, body = random_genome(cfg, np.random.default_rng(0))
    (result,) = evaluate_batch(cfg, [genome.to_dict()])
    assert result.status == "ok" and math.isfinite(result.fitness)
    assert result.metrics["n_voxels"] == body.n_voxels and result.metrics["phenotype"] == body.key()
    assert result.metrics["sim_time"] >= 0.2 - 1e-9
