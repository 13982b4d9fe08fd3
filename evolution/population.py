"""Provides Individual and Evaluated, the records breeding and the service exchange."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from evolution.config import OBJECTIVE_MAXIMISE
from evolution.status import STATUSES, EvalStatus

__all__ = ["STATUSES", "EvalStatus", "Evaluated", "Individual"]


@dataclass(frozen=True)
class Individual:
    """One member of a run.

    Attributes:
        id: unique within the run, assigned in creation order.
        genome: the genome's JSON form (CppnGenome.to_dict() or DirectGenome.to_dict()).
        parent_ids: the parents' ids; () for a random individual.
        variation: what made it, e.g. "random" or "mutate_weight(3->7, 0.23)".
        born: the generation it was created for.
        age: AFPO age: generations its genetic material has been evolving (inherited by children).
        phenotype_key: the decoded body's key (Phenotype.key()) when breeding decoded it, else None.
            Derived data: not part of equality or of the JSON form; it spares a second decode when
            looking for identical robots.
        cost: the decoded body's estimated simulation work in voxel-steps (decode.evaluation_cost)
            when breeding decoded it, else None. Derived data like phenotype_key: the service
            queues the costliest evaluations first, so a generation ends with short ones.
    """

    id: int
    genome: dict[str, Any]
    parent_ids: tuple[int, ...]
    variation: str
    born: int
    age: int
    phenotype_key: str | None = field(default=None, compare=False, repr=False)
    cost: float | None = field(default=None, compare=False, repr=False)

    def aged(self) -> Individual:
        """Returns the same individual one generation older."""
        return replace(self, age=self.age + 1)

    def to_dict(self) -> dict[str, Any]:
        """Returns the JSON-ready form."""
        return {"id": self.id, "genome": self.genome, "parent_ids": list(self.parent_ids),
                "variation": self.variation, "born": self.born, "age": self.age}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Individual:
        """Rebuilds from `to_dict` output."""
        return Individual(int(d["id"]), d["genome"], tuple(int(p) for p in d["parent_ids"]),
                          str(d["variation"]), int(d["born"]), int(d["age"]))


@dataclass(frozen=True)
class Evaluated:
    """An individual with its evaluation.

    Attributes:
        individual: who was evaluated.
        status: an EvalStatus (or its string); only OK has a fitness.
        fitness: the task's fitness (higher is better), None when not ok (worst).
        objectives: objective values from evaluation, e.g. {"fitness", "num_voxels", "energy"};
            "age" is always taken from the individual.
        metrics: everything else measured (n_voxels, n_muscle, sim_time, wall_s, dt, reason, ...).
    """

    individual: Individual
    status: str
    fitness: float | None
    objectives: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> int:
        """The individual's id."""
        return self.individual.id

    @property
    def is_worst(self) -> bool:
        """True when there is no fitness (not ok): the worst for selection."""
        return self.status != EvalStatus.OK or self.fitness is None

    def with_individual(self, individual: Individual) -> Evaluated:
        """Returns the same evaluation attached to an updated individual (e.g. aged)."""
        return replace(self, individual=individual)

    def objective(self, name: str) -> float:
        """Returns one objective value, worst (+-inf) when missing or the individual has no fitness."""
        worst = -float("inf") if OBJECTIVE_MAXIMISE[name] else float("inf")
        if name == "age":
            return float(self.individual.age)
        if self.is_worst:
            return worst
        if name == "fitness":
            return float(self.fitness)  # type: ignore[arg-type]
        value = self.objectives.get(name)
        return worst if value is None else float(value)

    def to_dict(self) -> dict[str, Any]:
        """Returns the JSON-ready form."""
        return {"individual": self.individual.to_dict(), "status": self.status, "fitness": self.fitness,
                "objectives": dict(self.objectives), "metrics": dict(self.metrics)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Evaluated:
        """Rebuilds from `to_dict` output."""
        return Evaluated(Individual.from_dict(d["individual"]), d["status"], d["fitness"],
                         dict(d.get("objectives", {})), dict(d.get("metrics", {})))
