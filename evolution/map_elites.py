"""Provides MAP-Elites' grid archive over two morphology descriptors, rebuilt from each generation's candidates.

MAP-Elites (Mouret & Clune 2015) keeps, in each cell of a grid over behaviour (here: morphology)
descriptors, the fittest individual found whose descriptors fall in that cell. The archive here is
stateless: evolution.loop.next_generation builds it afresh each generation from all the candidates (the
previous archive's elites, carried over, and the new children), so a stored generation is all the
service needs to resume a run, and its kill/resume and identical-body reuse work unchanged.

The archive is pyribs' `ribs.archives.GridArchive` (0.12), rebuilt each generation:

- a cell is GridArchive.index_of's (its default epsilon 1e-6 keeps a value such as fill 0.3 in the
  cell it names);
- candidates are added one at a time in id order with GridArchive.add_single (threshold_min -inf,
  learning_rate 1): a candidate enters an empty cell, and replaces an occupied cell's elite only
  when its fitness is strictly greater, so of equal fitnesses in one cell the oldest stays and an
  elite carried over keeps its cell against a child that only ties it. The solution each cell holds
  is the individual's id.

pyribs is imported when a MAP-Elites generation is built, not before: `import ribs` loads Numba (its
archives use numpy_groupies), and the server, which breeds with this module, must start without it
(docs/architecture.md). Its emitters do not apply: they sample and adapt continuous solution vectors
(Gaussian, CMA-ES), while our genomes are graphs (a CPPN) or material grids, so the variation is
evolution.operators' own mutation of an elite drawn uniformly from the archive.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from evolution.config import RunConfig
from evolution.decode import decode
from evolution.descriptors import describe, descriptor_range, material_counts
from evolution.population import Evaluated, Individual

__all__ = ["Archive", "BodyMeasure", "Elite", "build_archive", "measure"]

MEASURE_CACHE = 65_536  # bodies whose measures are kept, by phenotype key (an archive holds <= 10,000)


@dataclass(frozen=True)
class BodyMeasure:
    """What the archive measures of a decoded body.

    Attributes:
        descriptors: every descriptor of evolution.descriptors, by name, each in its range.
        counts: n_voxels, n_soft, n_stiff, n_muscle_pos and n_muscle_neg.
    """

    descriptors: dict[str, float]
    counts: dict[str, int]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form the service stores."""
        return {"descriptors": dict(self.descriptors), "counts": dict(self.counts)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> BodyMeasure:
        """Rebuilds from `to_dict` output."""
        return BodyMeasure({k: float(v) for k, v in d["descriptors"].items()},
                           {k: int(v) for k, v in d["counts"].items()})


@dataclass(frozen=True)
class Elite:
    """The individual that holds one archive cell."""

    id: int
    cell: int  # flat index, C order over the two axes (pyribs' int index)
    fitness: float
    body: BodyMeasure


@dataclass(frozen=True)
class Archive:
    """A generation's archive: its two descriptor axes and one elite per filled cell, by cell."""

    descriptors: tuple[str, str]
    bins: tuple[int, int]
    elites: tuple[Elite, ...]

    @property
    def ranges(self) -> tuple[tuple[float, float], ...]:
        """(low, high) of each axis (evolution.descriptors' table)."""
        return tuple(descriptor_range(name) for name in self.descriptors)

    @property
    def n_cells(self) -> int:
        """Cells of the whole grid."""
        return self.bins[0] * self.bins[1]

    @property
    def coverage(self) -> float:
        """Filled cells over all cells."""
        return len(self.elites) / self.n_cells

    @property
    def qd_score(self) -> float:
        """The sum of the elites' fitnesses (0 for an empty archive)."""
        return float(sum(e.fitness for e in self.elites))

    @property
    def ids(self) -> list[int]:
        """The elites' individual ids, ascending."""
        return sorted(e.id for e in self.elites)


_measured: dict[str, BodyMeasure] = {}
_measured_lock = threading.Lock()


def measure(cfg: RunConfig, individual: Individual) -> BodyMeasure:
    """The descriptors and voxel counts of an individual's decoded body (evolution.decode.decode).

    Measures are kept by phenotype key (a hash of the decoded grid and its shape, so equal keys have
    equal measures): a carried elite is not decoded again each generation. An individual without a
    key is decoded every time.
    """
    key = individual.phenotype_key
    if key is not None:
        with _measured_lock:
            found = _measured.get(key)
        if found is not None:
            return found
    grid = decode(cfg, individual.genome).grid
    body = BodyMeasure(describe(grid), material_counts(grid))
    if key is not None:
        with _measured_lock:
            if len(_measured) >= MEASURE_CACHE:
                _measured.pop(next(iter(_measured)))  # the oldest entry
            _measured[key] = body
    return body


def build_archive(cfg: RunConfig, candidates: Sequence[Evaluated]) -> Archive:
    """Builds the archive of a generation from its candidates.

    Each candidate with a (finite) fitness is measured (`measure`) and added in id order under
    pyribs' rule (the module docstring): an empty cell takes it, an occupied one only when its fitness
    is strictly greater. Candidates without a fitness (invalid, diverged, failed) never enter.

    Args:
        cfg: the run config (cfg.map_elites: descriptors and bins).
        candidates: the generation's evaluated candidates, in any order.

    Returns:
        The Archive, its elites ordered by cell.
    """
    from ribs.archives import GridArchive  # loads Numba: only when a MAP-Elites generation is built

    names = cfg.map_elites.descriptors
    bins = cfg.map_elites.bins
    entering = sorted((e for e in candidates if not e.is_worst and math.isfinite(e.fitness or 0.0)),
                      key=lambda e: e.id)
    bodies = {e.id: measure(cfg, e.individual) for e in entering}
    grid = GridArchive(solution_dim=1, dims=list(bins), ranges=[descriptor_range(n) for n in names])
    for e in entering:
        grid.add_single([e.id], float(e.fitness), [bodies[e.id].descriptors[n] for n in names])  # type: ignore[arg-type]
    data = grid.data()
    held = sorted(zip(data["index"].tolist(), data["solution"][:, 0].tolist(), data["objective"].tolist(),
                      strict=True))
    elites = tuple(Elite(int(ind), int(cell), float(fit), bodies[int(ind)]) for cell, ind, fit in held)
    return Archive((names[0], names[1]), (int(bins[0]), int(bins[1])), elites)
