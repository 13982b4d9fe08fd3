"""voxevo's evolution: CPPN genomes, decoding to voxel bodies, breeding (AFPO, NSGA-II, mu + lambda), tasks.

Importing this package loads NumPy, pydantic and DEAP only; the engine is imported lazily by
`evolution.evaluate` and `evolution.tasks`, so the server can breed without Numba.
"""

from __future__ import annotations

from evolution.config import ConfigError, RunConfig, load_run_config
from evolution.decode import Phenotype, decode, decode_genome, phenotype_key
from evolution.genome import CppnGenome, Edge, Node
from evolution.loop import Breeding, LocalRun, initial_population, next_generation, run_local
from evolution.population import Evaluated, Individual
from evolution.status import STATUSES, EvalStatus

__all__ = [
    "STATUSES", "Breeding", "ConfigError", "CppnGenome", "Edge", "EvalStatus", "Evaluated", "Individual", "LocalRun", "Node",
    "Phenotype", "RunConfig", "decode", "decode_genome", "initial_population", "load_run_config",
    "next_generation", "phenotype_key", "run_local",
]
