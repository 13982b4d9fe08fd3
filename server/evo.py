"""The evolution interface the server uses: the `Evolution` protocol, the real package behind it
(`REAL`), and `load_evolution`, which picks it or a test double by module name.

The server breeds with evolution's own types (`Individual`, `Evaluated`, `Breeding`, `ConfigError`,
`Phenotype`); only the run config's type differs between the package (`RunConfig`) and a double, and
what the server reads of it is `RunSettings`. Nothing here imports engine: `build_scene` imports its
pure scene model when called. tests/server/test_evolution_protocol.py checks the real implementation
and the double (server.noop_evolution) against this protocol, signature by signature.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from evolution.config import ConfigError, RunConfig, load_run_config
from evolution.decode import Phenotype, decode
from evolution.loop import Breeding, initial_population, next_generation
from evolution.population import Evaluated, Individual

if TYPE_CHECKING:
    from engine.scene import Scene

__all__ = [
    "REAL", "ConfigError", "Evolution", "EvolutionUnavailable", "RealEvolution", "RunSettings", "load_evolution",
]


class EvolutionUnavailable(RuntimeError):
    """The evolution named in the settings cannot be imported or does not provide the protocol."""


class RunSettings(Protocol):
    """What the server reads of a validated run config (evolution.config.RunConfig has it all)."""

    name: str
    seed: int
    generations: int
    reevaluate_best: bool
    fragility_threshold: float
    max_evaluations: int | None

    @property
    def sim_time(self) -> float:
        """Simulated seconds per evaluation (a replay's default length)."""
        ...

    @property
    def n_cells(self) -> int:
        """Cells of the design lattice (the most voxels a body has)."""
        ...

    def model_dump(self, *, mode: str = "python") -> dict[str, Any]:
        """The config as plain data (mode="json": JSON-ready, what the store keeps)."""
        ...


@runtime_checkable
class Evolution(Protocol):
    """What the server needs of evolution: config, the first generation, breeding, bodies, scenes.

    Individuals carry their `phenotype_key` from breeding (the body breeding decoded), so the server
    never decodes to find identical robots.
    """

    def load_run_config(self, source: dict[str, Any]) -> RunSettings:
        """Validate a run config (its plain data).

        Raises:
            ConfigError: a field is invalid; the message names each bad field's dotted path.
        """
        ...

    def initial_population(self, cfg: Any) -> list[Individual]:
        """Generation 0, ids 0..population-1, deterministic from the config's seed."""
        ...

    def next_generation(self, cfg: Any, generation: int, candidates: Sequence[Evaluated],
                        next_id: int) -> Breeding:
        """Select the population of `generation` and breed the candidates of the next one."""
        ...

    def decode(self, cfg: Any, genome: dict[str, Any]) -> Phenotype | None:
        """The genome's body; None when this evolution has no voxel bodies (a double)."""
        ...

    def build_scene(self, cfg: Any, body: Phenotype) -> Scene | None:
        """The task's scene around a decoded body (imports engine's pure scene model); None without one."""
        ...


class RealEvolution:
    """The evolution package behind the protocol (its functions, called directly)."""

    def load_run_config(self, source: dict[str, Any]) -> RunConfig:
        """Validate a run config (its plain data) into a RunConfig.

        Raises:
            ConfigError: a field is invalid; the message names each bad field's dotted path.
        """
        return load_run_config(source)

    def initial_population(self, cfg: RunConfig) -> list[Individual]:
        """Generation 0 (evolution.loop.initial_population)."""
        return initial_population(cfg)

    def next_generation(self, cfg: RunConfig, generation: int, candidates: Sequence[Evaluated],
                        next_id: int) -> Breeding:
        """One breeding step (evolution.loop.next_generation)."""
        return next_generation(cfg, generation, candidates, next_id)

    def decode(self, cfg: RunConfig, genome: dict[str, Any]) -> Phenotype | None:
        """The decoded body, valid or not (evolution.decode.decode)."""
        return decode(cfg, genome)

    def build_scene(self, cfg: RunConfig, body: Phenotype) -> Scene | None:
        """The task's scene around the body (evolution.tasks.build_scene, which imports engine.scene)."""
        from evolution.tasks import build_scene

        return build_scene(cfg, body.grid, body.phase)


REAL = RealEvolution()


def load_evolution(name: str = "evolution") -> Evolution:
    """The evolution the settings name.

    Args:
        name: "evolution" for the real package; any other module path names a module whose
            `EVOLUTION` object provides the protocol (tests and the queue benchmark use
            server.noop_evolution).

    Raises:
        EvolutionUnavailable: the module cannot be imported, or its EVOLUTION lacks a method.
    """
    if name == "evolution":
        return REAL
    try:
        module = importlib.import_module(name)
    except ImportError as exc:
        raise EvolutionUnavailable(f"cannot import {name}: {exc}") from exc
    found = getattr(module, "EVOLUTION", None)
    if not isinstance(found, Evolution):
        raise EvolutionUnavailable(f"{name}.EVOLUTION does not provide server.evo.Evolution")
    return found
