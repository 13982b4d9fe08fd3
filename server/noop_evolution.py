"""A physics-free test double of the evolution the server uses, for the queue benchmark and service tests.

`EVOLUTION` provides server.evo.Evolution (tests/server/test_evolution_protocol.py checks it against the
protocol, as it checks the real package) with evolution's own types (Individual, Evaluated, Breeding,
ConfigError), on genomes that are just a few numbers and a config of its own (NoopConfig). Select it with
`VOXEVO_EVOLUTION=server.noop_evolution`.
"""

from __future__ import annotations

import json
import random
from collections.abc import Sequence
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, NonNegativeInt, PositiveInt, ValidationError

from evolution.config import FRAGILITY_THRESHOLD, ConfigError
from evolution.decode import Phenotype
from evolution.loop import Breeding
from evolution.population import Evaluated, Individual
from evolution.status import EvalStatus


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
    fragility_threshold: float = FRAGILITY_THRESHOLD
    max_evaluations: PositiveInt | None = None

    @property
    def sim_time(self) -> float:
        """A replay's default length: 5 s (nothing is simulated here)."""
        return 5.0

    @property
    def n_cells(self) -> int:
        """Cells of the lattice."""
        return self.grid.x * self.grid.y * self.grid.z


def _rng(cfg: NoopConfig, generation: int) -> random.Random:
    return random.Random(f"{cfg.seed}:{generation}")


def _genome(rng: random.Random) -> dict[str, Any]:
    return {"w": [round(rng.uniform(-1, 1), 6) for _ in range(3)]}


def _key(genome: dict[str, Any]) -> str:
    """Identical genomes are identical robots here."""
    return json.dumps(genome, sort_keys=True)


def _rank(e: Evaluated) -> tuple[float, int]:
    ok = e.status == EvalStatus.OK and e.fitness is not None
    return (e.fitness if ok else float("-inf"), -e.individual.id)  # type: ignore[return-value]


class NoopEvolution:
    """The double: truncation selection and Gaussian mutation of three numbers."""

    def load_run_config(self, source: dict[str, Any]) -> NoopConfig:
        """Validate a dict (or YAML text).

        Raises:
            ConfigError: a field is invalid; the message names each bad field.
        """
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
            errors = [f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]
            raise ConfigError("; ".join(errors), errors=errors) from None

    def initial_population(self, cfg: NoopConfig) -> list[Individual]:
        """Random individuals 0..population-1."""
        rng = _rng(cfg, -1)
        genomes = [_genome(rng) for _ in range(cfg.population)]
        return [Individual(i, g, (), "random", 0, 0, phenotype_key=_key(g)) for i, g in enumerate(genomes)]

    def next_generation(self, cfg: NoopConfig, generation: int, candidates: Sequence[Evaluated],
                        next_id: int) -> Breeding:
        """Truncation selection to `population`, then one mutated child per survivor."""
        rng = _rng(cfg, generation)
        population = sorted(
            sorted(candidates, key=_rank, reverse=True)[: cfg.population], key=lambda e: e.individual.id
        )
        carried = [e.individual.aged() for e in population]
        children = []
        for offset, parent in enumerate(population):
            genome = dict(parent.individual.genome)
            if rng.random() >= cfg.clone_rate:
                genome = {"w": [round(w + rng.gauss(0, 0.1), 6) for w in genome["w"]]}
            children.append(Individual(next_id + offset, genome, (parent.individual.id,), "mutate",
                                       generation + 1, parent.individual.age, phenotype_key=_key(genome)))
        return Breeding(population, carried, children)

    def decode(self, cfg: NoopConfig, genome: dict[str, Any]) -> Phenotype | None:
        """No voxel bodies here."""
        return None

    def build_scene(self, cfg: NoopConfig, body: Phenotype) -> None:
        """No scenes here."""


EVOLUTION = NoopEvolution()
