"""Provides DirectGenome, the direct encoding (one material per lattice cell), and its cell operators.

Cheney et al. 2013 compare the CPPN with this baseline: the genome is the material grid itself, drawn
cell by cell and mutated cell by cell (evosoro's DirectEncoding, evolution-reference.md section 5.2).
The operators here are pure (they take their generator); redrawing until the body is valid and
neutral-mutation rejection are evolution.operators' own loops, shared with the CPPN.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

DIRECT_FORMAT = "direct"
N_VALUES = 5  # grid values 0 (empty) .. 4, evolution.decode's numbering
MAX_LISTED_CHANGES = 3  # changed cells a variation string spells out


@dataclass(frozen=True, eq=False)
class DirectGenome:
    """A body's material grid as the genome.

    Attributes:
        grid: (X, Y, Z) int8 material indices 0..4 (0 empty), read-only.
    """

    grid: np.ndarray

    def __post_init__(self) -> None:
        grid = np.array(self.grid, dtype=np.int8)  # a private copy, so the caller's array cannot change it
        grid.flags.writeable = False
        object.__setattr__(self, "grid", grid)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DirectGenome):
            return NotImplemented
        return self.grid.shape == other.grid.shape and bool(np.array_equal(self.grid, other.grid))

    def __hash__(self) -> int:
        return hash((self.grid.shape, self.grid.tobytes()))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(X, Y, Z) cells."""
        x, y, z = self.grid.shape
        return (int(x), int(y), int(z))

    @property
    def n_cells(self) -> int:
        """Cells of the lattice, empty ones included."""
        return int(self.grid.size)

    def to_dict(self) -> dict[str, Any]:
        """Returns the JSON-ready form: the shape and the material of every cell in C order."""
        return {"format": DIRECT_FORMAT, "shape": list(self.shape), "cells": self.grid.ravel().tolist()}

    @staticmethod
    def from_dict(data: Any) -> DirectGenome:
        """Rebuilds a genome from `to_dict` output, checking every field.

        Raises:
            ValueError: naming the problem (not a mapping, another format, an unknown key, a bad shape,
                the wrong number of cells, a cell that is not a material 0..4).
        """
        if not isinstance(data, dict):
            raise ValueError(f"direct genome: expected a mapping, got {type(data).__name__}")
        if data.get("format") != DIRECT_FORMAT:
            raise ValueError(f"direct genome: format is {data.get('format')!r}, not {DIRECT_FORMAT!r}")
        extra = sorted(set(data) - {"format", "shape", "cells"})
        if extra:
            raise ValueError(f"direct genome: unknown keys {extra}")
        shape = _shape(data.get("shape"))
        cells = data.get("cells")
        if not isinstance(cells, list):
            raise ValueError(f"direct genome: cells must be a list, got {type(cells).__name__}")
        if len(cells) != math.prod(shape):
            raise ValueError(f"direct genome: {len(cells)} cells for shape {list(shape)} "
                             f"({math.prod(shape)} cells)")
        for k, v in enumerate(cells):
            if not _is_int(v) or not 0 <= v < N_VALUES:
                raise ValueError(f"direct genome: cells[{k}] is {v!r}, not a material 0..{N_VALUES - 1}")
        return DirectGenome(np.array(cells, dtype=np.int8).reshape(shape))

    def to_json(self) -> str:
        """Returns compact JSON text of `to_dict()`."""
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @staticmethod
    def from_json(text: str) -> DirectGenome:
        """Rebuilds a genome from `to_json` text."""
        return DirectGenome.from_dict(json.loads(text))


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _shape(value: Any) -> tuple[int, int, int]:
    if not isinstance(value, list) or len(value) != 3 or not all(_is_int(n) and n > 0 for n in value):
        raise ValueError(f"direct genome: shape must be three positive integers, got {value!r}")
    return (value[0], value[1], value[2])


def is_direct(genome: Any) -> bool:
    """Whether a genome (object or dict form) is a direct one, by its type or its format field."""
    return isinstance(genome, DirectGenome) or (isinstance(genome, dict) and genome.get("format") == DIRECT_FORMAT)


def random_cells(shape: tuple[int, int, int], rng: np.random.Generator,
                 empty_probability: float) -> DirectGenome:
    """Draws every cell independently: empty with `empty_probability`, else one of the four materials
    with equal chance. Validity is not checked (evolution.operators.random_genome redraws)."""
    n = math.prod(shape)
    empty = rng.random(n) < empty_probability
    material = rng.integers(1, N_VALUES, n)
    return DirectGenome(np.where(empty, 0, material).astype(np.int8).reshape(shape))


def redraw_values(old: np.ndarray, rng: np.random.Generator, empty_probability: float) -> np.ndarray:
    """Draws a new value for each cell of `old` from a random cell's distribution, given that it differs.

    From an empty cell: one of the four materials, equally likely. From a material: empty with
    probability p / (p + 3 (1 - p) / 4) for p = `empty_probability`, else one of the other three
    materials, equally likely.

    Args:
        old: (k,) current values 0..4.
        rng: the generator.
        empty_probability: a random cell's chance to be empty.

    Returns:
        (k,) int8 new values, each different from its old one.
    """
    k = old.shape[0]
    p = empty_probability
    to_empty = rng.random(k) < p / (p + 0.75 * (1.0 - p))
    other_material = 1 + (old.astype(np.int64) - 1 + rng.integers(1, N_VALUES - 1, k)) % (N_VALUES - 1)
    any_material = rng.integers(1, N_VALUES, k)
    return np.where(old == 0, any_material, np.where(to_empty, 0, other_material)).astype(np.int8)


def mutate_cells(genome: DirectGenome, rng: np.random.Generator, rate: float,
                 empty_probability: float) -> tuple[DirectGenome, str]:
    """Redraws each cell with probability `rate` to a different value (redraw_values); when the draw
    picked no cell, one random cell is redrawn, so a child always differs from its parent's genome.

    Returns:
        (child genome, variation), e.g. "mutate_cells(2: (1,2,0) 0->3, (3,0,1) 2->0)"; at most
        MAX_LISTED_CHANGES changes are spelled out, then "...".
    """
    flat = genome.grid.ravel()
    picked = np.flatnonzero(rng.random(flat.size) < rate)
    if picked.size == 0:
        picked = np.array([rng.integers(flat.size)])
    new = redraw_values(flat[picked], rng, empty_probability)
    cells = flat.copy()
    cells[picked] = new
    listed = []
    for cell, before, after in zip(picked[:MAX_LISTED_CHANGES], flat[picked], new, strict=False):
        i, j, k = np.unravel_index(int(cell), genome.shape)
        listed.append(f"({i},{j},{k}) {before}->{after}")
    more = ", ..." if picked.size > MAX_LISTED_CHANGES else ""
    detail = f"mutate_cells({picked.size}: {', '.join(listed)}{more})"
    return DirectGenome(cells.reshape(genome.shape)), detail


def cell_rate(mutation_rate: float | None, n_cells: int) -> float:
    """The per-cell mutation probability: the configured one, or 1 / n_cells when it is None."""
    return 1.0 / n_cells if mutation_rate is None else mutation_rate
