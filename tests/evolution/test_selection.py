"""Tests AFPO's Pareto levels and selection on hand-made populations, NSGA-II and (mu + lambda)."""

from __future__ import annotations

import numpy as np
from evo_helpers import small_config

from evolution.population import Evaluated, Individual
from evolution.selection import (
    afpo_rank,
    afpo_select,
    choose_parents,
    dominated_by,
    log_rank_probabilities,
    mu_plus_lambda_select,
    nsga2_select,
    pareto_levels,
)

OBJ = ("fitness", "age")


def ev(ind_id: int, fitness: float | None, age: int, **objectives: float) -> Evaluated:
    ind = Individual(ind_id, {}, (), "random", 0, age)
    status = "ok" if fitness is not None else "invalid"
    return Evaluated(ind, status, fitness, {"fitness": fitness, **objectives} if fitness is not None else {})


def hand_population() -> list[Evaluated]:
    return [
        ev(0, 5.0, 3),  # identical to 3, older: dominated by the newer twin only
        ev(1, 4.0, 0),  # non-dominated (youngest among the fit)
        ev(2, 3.0, 5),  # worse and older than 0, 1 and 3
        ev(3, 5.0, 3),  # non-dominated: beats its older twin on the tie rule
        ev(4, None, 0),  # invalid: dominated by 1 (same age, better fitness), plus 2N extra
    ]


def test_dominance_and_levels_follow_the_rules():
    pop = hand_population()
    assert dominated_by(pop, OBJ) == [[3], [], [0, 1, 3], [], [1]]
    assert pareto_levels(pop, OBJ, n_target=3) == [1, 0, 3, 0, 1 + 6]


def test_rank_orders_by_level_then_fitness_then_age_then_newest():
    ranked = afpo_rank(hand_population(), OBJ, 3)
    assert [e.id for _, e in ranked] == [3, 1, 0, 2, 4]


def test_afpo_selection_fills_whole_levels():
    chosen = afpo_select(hand_population(), OBJ, 3, np.random.default_rng(0))
    assert [e.id for e in chosen] == [0, 1, 3]
    chosen = afpo_select(hand_population(), OBJ, 2, np.random.default_rng(0))
    assert [e.id for e in chosen] == [1, 3]


def test_afpo_overfull_level_keeps_its_first_and_samples_the_rest_by_log_rank():
    front = [ev(k, 4.0 - k, 4 - k) for k in range(4)]  # a trade-off front: all at level 0
    assert pareto_levels(front, OBJ, 2) == [0, 0, 0, 0]
    counts = np.zeros(4)
    for seed in range(3000):
        chosen = afpo_select(front, OBJ, 2, np.random.default_rng(seed))
        assert 0 in {e.id for e in chosen}  # the fittest member of the level always survives
        for e in chosen:
            counts[e.id] += 1
    p = log_rank_probabilities(3)  # ranks 1..3 of the rest: ids 1, 2, 3
    assert np.allclose(p, np.log([2, 1.5, 4 / 3]) / np.log(4))
    assert np.allclose(counts[1:] / 3000, p, atol=0.03)


def test_afpo_with_four_objectives_prefers_smaller_bodies():
    a = ev(0, 2.0, 1, num_voxels=40.0, energy=10.0)
    b = ev(1, 2.0, 1, num_voxels=30.0, energy=10.0)  # same but smaller: dominates a
    assert pareto_levels([a, b], ("fitness", "age", "num_voxels", "energy"), 1) == [1, 0]


def test_nsga2_keeps_the_first_front_and_drops_the_invalid():
    obj = ("fitness", "num_voxels")
    pop = [ev(0, 1.0, 0, num_voxels=10.0), ev(1, 3.0, 0, num_voxels=30.0), ev(2, 2.0, 0, num_voxels=20.0),
           ev(3, 1.5, 0, num_voxels=25.0), ev(4, None, 0), ev(5, 0.5, 0, num_voxels=40.0)]
    chosen = nsga2_select(pop, obj, 3)
    assert [e.id for e in chosen] == [0, 1, 2]
    assert {e.id for e in nsga2_select(pop, obj, 6)} == {0, 1, 2, 3, 4, 5}


def test_mu_plus_lambda_truncates_on_fitness():
    pop = [ev(0, 1.0, 0), ev(1, 3.0, 0), ev(2, 2.0, 0), ev(3, None, 0), ev(4, 3.0, 0)]
    assert [e.id for e in mu_plus_lambda_select(pop, 3)] == [1, 2, 4]


def test_parent_choice_per_algorithm():
    pop = [ev(k, float(k), 0, num_voxels=float(10 - k)) for k in range(5)]
    rng = np.random.default_rng(1)
    afpo = choose_parents(small_config(population=5), pop, rng)
    assert sorted(e.id for e in afpo) == [0, 1, 2, 3, 4]  # each survivor has exactly one child
    nsga = small_config(population=5, algorithm="nsga2", objectives=["fitness", "num_voxels"])
    assert len(choose_parents(nsga, pop, rng)) == 5
    mpl = small_config(population=5, algorithm="mu_plus_lambda", objectives=["fitness"])
    assert all(e in pop for e in choose_parents(mpl, pop, rng))
