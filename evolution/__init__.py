"""voxevo's evolution: CPPN and direct genomes, decoding to voxel bodies, breeding (AFPO, NSGA-II, mu + lambda,
MAP-Elites over morphology descriptors), tasks.

The package's names load on first use (PEP 562): `import evolution.status` or `evolution.result` (what a
worker's reports need) loads nothing else, and importing all of it loads NumPy, pydantic and DEAP only;
the engine is imported lazily by `evolution.evaluate` and `evolution.tasks`, so the server can breed
without Numba.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from evolution.config import ConfigError, RunConfig, load_run_config
    from evolution.decode import Phenotype, decode, decode_genome, phenotype_key
    from evolution.descriptors import DESCRIPTORS, describe
    from evolution.direct import DirectGenome
    from evolution.genome import CppnGenome, Edge, Node
    from evolution.loop import Breeding, LocalRun, initial_population, next_generation, run_local
    from evolution.map_elites import Archive, build_archive
    from evolution.population import Evaluated, Individual
    from evolution.result import EvalResult
    from evolution.status import STATUSES, EvalStatus

_EXPORTS = {
    "ConfigError": "evolution.config", "RunConfig": "evolution.config", "load_run_config": "evolution.config",
    "Phenotype": "evolution.decode", "decode": "evolution.decode", "decode_genome": "evolution.decode",
    "phenotype_key": "evolution.decode", "DirectGenome": "evolution.direct",
    "DESCRIPTORS": "evolution.descriptors", "describe": "evolution.descriptors",
    "CppnGenome": "evolution.genome", "Edge": "evolution.genome", "Node": "evolution.genome",
    "Breeding": "evolution.loop", "LocalRun": "evolution.loop", "initial_population": "evolution.loop",
    "next_generation": "evolution.loop", "run_local": "evolution.loop",
    "Archive": "evolution.map_elites", "build_archive": "evolution.map_elites",
    "Evaluated": "evolution.population", "Individual": "evolution.population",
    "EvalResult": "evolution.result",
    "STATUSES": "evolution.status", "EvalStatus": "evolution.status",
}

__all__ = [
    "Archive", "Breeding", "ConfigError", "CppnGenome", "DESCRIPTORS", "DirectGenome", "Edge", "EvalResult",
    "EvalStatus", "Evaluated", "Individual", "LocalRun", "Node", "Phenotype", "RunConfig", "STATUSES",
    "build_archive", "decode", "decode_genome", "describe", "initial_population", "load_run_config",
    "next_generation", "phenotype_key", "run_local",
]
assert set(__all__) == set(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Imports a public name's module on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'evolution' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
