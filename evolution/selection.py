"""Provides survivor selection (AFPO Pareto levels, NSGA-II via DEAP, mu + lambda) and parent choice."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from deap import base, tools

from evolution.config import OBJECTIVE_MAXIMISE, RunConfig
from evolution.population import Evaluated


def _minimised(e: Evaluated, objectives: Sequence[str]) -> tuple[float, ...]:
    """Returns the objective vector with every component turned into 'lower is better'."""
    return tuple(-e.objective(n) if OBJECTIVE_MAXIMISE[n] else e.objective(n) for n in objectives)


def dominated_by(candidates: Sequence[Evaluated], objectives: Sequence[str]) -> list[list[int]]:
    """AFPO's weak dominance: A is dominated by B when A is strictly better than B in no objective.

    Between identical vectors only the newer (higher id) wins, so the older one is dominated.

    Returns:
        For each candidate, the ids of those dominating it.
    """
    vecs = [_minimised(e, objectives) for e in candidates]
    result = []
    for a, va in zip(candidates, vecs, strict=True):
        doms = []
        for b, vb in zip(candidates, vecs, strict=True):
            if a is b:
                continue
            if not any(x < y for x, y in zip(va, vb, strict=True)) and (va != vb or b.id > a.id):
                doms.append(b.id)
        result.append(doms)
    return result


def pareto_levels(candidates: Sequence[Evaluated], objectives: Sequence[str], n_target: int) -> list[int]:
    """Returns each candidate's number of dominators, plus 2 * n_target for worst-fitness individuals."""
    doms = dominated_by(candidates, objectives)
    return [len(d) + (2 * n_target if e.is_worst else 0) for e, d in zip(candidates, doms, strict=True)]


def afpo_rank(candidates: Sequence[Evaluated], objectives: Sequence[str],
              n_target: int) -> list[tuple[int, Evaluated]]:
    """Orders candidates as evosoro does: successive stable sorts by id (newest first), age, each
    objective from least to most important (best first), then Pareto level. Returns (level, e) pairs."""
    levels = pareto_levels(candidates, objectives, n_target)
    ranked = sorted(zip(levels, candidates, strict=True), key=lambda p: -p[1].id)
    ranked.sort(key=lambda p: p[1].individual.age)
    for name in reversed(objectives):
        sign = -1.0 if OBJECTIVE_MAXIMISE[name] else 1.0
        ranked.sort(key=lambda p, n=name, s=sign: s * p[1].objective(n))
    ranked.sort(key=lambda p: p[0])
    return ranked


def log_rank_probabilities(n: int) -> np.ndarray:
    """P(rank i) proportional to log(i + 1) - log(i), i = 1..n, normalised."""
    i = np.arange(1, n + 1, dtype=float)
    p = np.log(i + 1) - np.log(i)
    return p / p.sum()


def afpo_select(candidates: Sequence[Evaluated], objectives: Sequence[str], n: int,
                rng: np.random.Generator) -> list[Evaluated]:
    """AFPO survivor selection: fill Pareto level by level; a level that does not fit gives its
    first-ranked member, then the rest by log-rank sampling without replacement.

    Returns:
        The n survivors (all candidates if there are no more than n), in id order.
    """
    ranked = afpo_rank(candidates, objectives, n)
    chosen: list[Evaluated] = []
    for level in sorted({lv for lv, _ in ranked}):
        members = [e for lv, e in ranked if lv == level]
        room = n - len(chosen)
        if room <= 0:
            break
        if len(members) <= room:
            chosen.extend(members)
            continue
        chosen.append(members[0])
        rest = members[1:]
        if room > 1:
            picks = rng.choice(len(rest), size=room - 1, replace=False, p=log_rank_probabilities(len(rest)))
            chosen.extend(rest[int(k)] for k in picks)
    return sorted(chosen, key=lambda e: e.id)


class _DeapIndividual:
    """Adapter giving an Evaluated the `.fitness` attribute DEAP's tools read."""

    __slots__ = ("evaluated", "fitness")

    def __init__(self, evaluated: Evaluated, fitness: base.Fitness):
        self.evaluated = evaluated
        self.fitness = fitness


def _fitness_class(objectives: Sequence[str]) -> type[base.Fitness]:
    weights = tuple(1.0 if OBJECTIVE_MAXIMISE[n] else -1.0 for n in objectives)
    return type("RunFitness", (base.Fitness,), {"weights": weights})


def _deap_wrap(candidates: Sequence[Evaluated], objectives: Sequence[str]) -> list[_DeapIndividual]:
    fit_cls = _fitness_class(objectives)
    return [_DeapIndividual(e, fit_cls(tuple(e.objective(n) for n in objectives))) for e in candidates]


def _worst_last(candidates: Sequence[Evaluated]) -> tuple[list[Evaluated], list[Evaluated]]:
    """Splits into (with fitness, worst newest first): DEAP's crowding distance cannot take infinities."""
    good = [e for e in candidates if not e.is_worst]
    worst = sorted((e for e in candidates if e.is_worst), key=lambda e: -e.id)
    return good, worst


def nsga2_select(candidates: Sequence[Evaluated], objectives: Sequence[str], n: int) -> list[Evaluated]:
    """NSGA-II survivor selection with DEAP's selNSGA2 (deterministic: it draws no random numbers).

    Returns:
        The n survivors, in id order.
    """
    good, worst = _worst_last(candidates)
    chosen = [w.evaluated for w in tools.selNSGA2(_deap_wrap(good, objectives), min(n, len(good)))]
    chosen.extend(worst[: n - len(chosen)])
    return sorted(chosen, key=lambda e: e.id)


def mu_plus_lambda_select(candidates: Sequence[Evaluated], n: int) -> list[Evaluated]:
    """Truncation on fitness; ties go to the newer individual so neutral variants can drift."""
    ranked = sorted(candidates, key=lambda e: (-e.objective("fitness"), -e.id))
    return sorted(ranked[:n], key=lambda e: e.id)


def select_survivors(cfg: RunConfig, candidates: Sequence[Evaluated],
                     rng: np.random.Generator) -> list[Evaluated]:
    """Selects the population of size cfg.population from the candidates, with the configured algorithm."""
    n = cfg.population
    if cfg.algorithm == "afpo":
        return afpo_select(candidates, cfg.objectives, n, rng)
    if cfg.algorithm == "nsga2":
        return nsga2_select(candidates, cfg.objectives, n)
    return mu_plus_lambda_select(candidates, n)  # also random search's record of the best so far


def _nsga2_tournament_keys(population: Sequence[Evaluated],
                           objectives: Sequence[str]) -> list[tuple[int, float]]:
    """Returns (front rank, -crowding distance) per member, via DEAP's sortNondominated/assignCrowdingDist."""
    good, _ = _worst_last(population)
    wrapped = _deap_wrap(good, objectives)
    keys = {e.id: (len(population), 0.0) for e in population}
    for rank, front in enumerate(tools.sortNondominated(wrapped, len(wrapped))):
        tools.emo.assignCrowdingDist(front)
        for w in front:
            keys[w.evaluated.id] = (rank, -w.fitness.crowding_dist)
    return [keys[e.id] for e in population]


def choose_parents(cfg: RunConfig, population: Sequence[Evaluated],
                   rng: np.random.Generator) -> list[Evaluated]:
    """Picks the parent of each child: AFPO gives every member one child in shuffled order; NSGA-II
    uses crowded binary tournaments; mu + lambda draws parents uniformly."""
    n = len(population)
    if cfg.algorithm == "afpo":
        return [population[int(i)] for i in rng.permutation(n)]
    if cfg.algorithm == "mu_plus_lambda":
        return [population[int(i)] for i in rng.integers(n, size=cfg.population)]
    keys = _nsga2_tournament_keys(population, cfg.objectives)
    parents = []
    for a, b in rng.integers(n, size=(cfg.population, 2)):
        parents.append(population[int(a) if keys[int(a)] <= keys[int(b)] else int(b)])
    return parents


def best_of(evaluated: Sequence[Evaluated]) -> Evaluated | None:
    """Returns the individual with the highest fitness (oldest id on ties), or None if none has one."""
    ok = [e for e in evaluated if not e.is_worst]
    return max(ok, key=lambda e: (e.fitness, -e.id)) if ok else None

