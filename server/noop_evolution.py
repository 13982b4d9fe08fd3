"""A physics-free stand-in for the evolution package, for the queue benchmark and service tests.

It offers the functions server.evo resolves (config, initial population, breeding, phenotype key) with
the evolution contract's shapes, on genomes that are just a few numbers. Select it with
`VOXEVO_EVOLUTION=server.noop_evolution`.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass, field, replace
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, NonNegativeInt, PositiveInt, ValidationError


class ConfigError(ValueError):
    """An unusable config; the message names each bad field."""


class _Grid(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    x: PositiveInt = 4
    y: PositiveInt = 4
    z: PositiveInt = 4


class NoopConfig(BaseModel):
    """The stand-in run config."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = "noop"
    seed: int = 1
    grid: _Grid = _Grid()
    population: PositiveInt = 8
    generations: NonNegativeInt = 2  # breeding steps after generation 0
    clone_rate: float = 0.0  # chance a child copies its parent's genome exactly (same phenotype)
    reevaluate_best: bool = True
    fragility_threshold: float = 0.2
    max_evaluations: PositiveInt | None = None


@dataclass(frozen=True)
class Individual:
    """Contract-shaped individual."""

    id: int
    genome: dict[str, Any]
    parent_ids: tuple[int, ...]
    variation: str
    born: int
    age: int


@dataclass(frozen=True)
class Evaluated:
    """Contract-shaped evaluation."""

    individual: Individual
    status: str
    fitness: float | None
    objectives: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Breeding:
    """Contract-shaped breeding answer."""

    population: list[Evaluated]
    carried: list[Individual]
    children: list[Individual]


def load_run_config(source: dict | str) -> NoopConfig:
    """Validate a dict or YAML text."""
    if isinstance(source, NoopConfig):
        return source
    if isinstance(source, str):
        try:
            source = yaml.safe_load(source)
        except yaml.YAMLError as exc:
            raise ConfigError(f"invalid YAML: {exc}") from None
    if not isinstance(source, dict):
        raise ConfigError("a run config must be a mapping")
    try:
        return NoopConfig.model_validate(source)
    except ValidationError as exc:
        raise ConfigError(
            "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        ) from None


def _rng(cfg: NoopConfig, generation: int) -> random.Random:
    return random.Random(f"{cfg.seed}:{generation}")


def _genome(rng: random.Random) -> dict[str, Any]:
    return {"w": [round(rng.uniform(-1, 1), 6) for _ in range(3)]}


def initial_population(cfg: NoopConfig) -> list[Individual]:
    """Random individuals 0..population-1."""
    rng = _rng(cfg, -1)
    return [Individual(i, _genome(rng), (), "random", 0, 0) for i in range(cfg.population)]


def _rank(e: Evaluated) -> tuple[float, int]:
    return (e.fitness if e.status == "ok" and e.fitness is not None else float("-inf"), -e.individual.id)


def next_generation(cfg: NoopConfig, generation: int, candidates: list[Evaluated], next_id: int) -> Breeding:
    """Truncation selection to `population`, then one mutated child per survivor."""
    rng = _rng(cfg, generation)
    population = sorted(
        sorted(candidates, key=_rank, reverse=True)[: cfg.population], key=lambda e: e.individual.id
    )
    carried = [replace(e.individual, age=e.individual.age + 1) for e in population]
    children = []
    for offset, parent in enumerate(population):
        genome = dict(parent.individual.genome)
        if rng.random() >= cfg.clone_rate:
            genome = {"w": [round(w + rng.gauss(0, 0.1), 6) for w in genome["w"]]}
        children.append(
            Individual(
                next_id + offset,
                genome,
                (parent.individual.id,),
                "mutate",
                generation + 1,
                parent.individual.age,
            )
        )
    return Breeding(population, carried, children)


def phenotype_key(cfg: NoopConfig, genome: dict) -> str:
    """Identical genomes are identical robots here."""
    return json.dumps(genome, sort_keys=True)
