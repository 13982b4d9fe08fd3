"""Provides the morphology descriptors a MAP-Elites archive is laid over, each a pure function of a body.

Every descriptor takes a decoded body grid, (X, Y, Z) int8 with evolution.decode's values (0 empty,
1 soft, 2 stiff, 3 and 4 muscles), and returns a float in its declared range; `DESCRIPTORS` is the one
table of names, functions and ranges (evolution.config.DescriptorName lists the same names, and a test
checks the two agree). Pure NumPy: the server measures bodies with it and never imports Numba.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from evolution.decode import EMPTY, MUSCLE_NEG, MUSCLE_POS, SOFT, STIFF

__all__ = ["DESCRIPTORS", "Descriptor", "describe", "descriptor_range", "material_counts"]


def _voxels(grid: np.ndarray) -> int:
    return int(np.count_nonzero(grid != EMPTY))


def fill(grid: np.ndarray) -> float:
    """Filled cells over the lattice's cells, in [0, 1]."""
    return _voxels(grid) / grid.size


def muscle_fraction(grid: np.ndarray) -> float:
    """Muscle voxels (both phases) over the body's voxels, in [0, 1]; 0 for an empty body."""
    n = _voxels(grid)
    return int(np.count_nonzero((grid == MUSCLE_POS) | (grid == MUSCLE_NEG))) / n if n else 0.0


def stiff_fraction(grid: np.ndarray) -> float:
    """Stiff voxels over the body's voxels, in [0, 1]; 0 for an empty body."""
    n = _voxels(grid)
    return int(np.count_nonzero(grid == STIFF)) / n if n else 0.0


def _extents(grid: np.ndarray) -> np.ndarray | None:
    """The body's bounding-box extent along x, y and z in cells, or None for an empty body."""
    cells = np.argwhere(grid != EMPTY)
    if len(cells) == 0:
        return None
    return cells.max(axis=0) - cells.min(axis=0) + 1


def elongation(grid: np.ndarray) -> float:
    """1 - the shortest over the longest extent of the body's bounding box, in [0, 1): 0 for a cube's
    box (or a single voxel), near 1 for a rod or a thin slab; 0 for an empty body."""
    extent = _extents(grid)
    return 0.0 if extent is None else 1.0 - float(extent.min()) / float(extent.max())


def height(grid: np.ndarray) -> float:
    """The body's vertical (z) extent over the lattice's, in [0, 1]; 0 for an empty body."""
    extent = _extents(grid)
    return 0.0 if extent is None else float(extent[2]) / grid.shape[2]


@dataclass(frozen=True)
class Descriptor:
    """One descriptor: its function of the body grid and the range its values lie in."""

    function: Callable[[np.ndarray], float]
    low: float
    high: float
    meaning: str


DESCRIPTORS: dict[str, Descriptor] = {
    "fill": Descriptor(fill, 0.0, 1.0, "filled cells / lattice cells"),
    "muscle_fraction": Descriptor(muscle_fraction, 0.0, 1.0, "muscle voxels / body voxels"),
    "stiff_fraction": Descriptor(stiff_fraction, 0.0, 1.0, "stiff voxels / body voxels"),
    "elongation": Descriptor(elongation, 0.0, 1.0, "1 - shortest / longest extent of the bounding box"),
    "height": Descriptor(height, 0.0, 1.0, "vertical extent / lattice height"),
}


def descriptor_range(name: str) -> tuple[float, float]:
    """The (low, high) range of a descriptor's values.

    Raises:
        KeyError: no such descriptor.
    """
    d = DESCRIPTORS[name]
    return (d.low, d.high)


def describe(grid: np.ndarray) -> dict[str, float]:
    """Every descriptor of a body, by name in the table's order.

    Args:
        grid: (X, Y, Z) int8 material indices, 0 empty.
    """
    return {name: float(d.function(grid)) for name, d in DESCRIPTORS.items()}


def material_counts(grid: np.ndarray) -> dict[str, int]:
    """The body's voxels in all and per material: n_voxels, n_soft, n_stiff, n_muscle_pos, n_muscle_neg
    (the names of evolution.evaluate's metrics)."""
    counts = np.bincount(grid.ravel().astype(np.int64), minlength=MUSCLE_NEG + 1)
    return {"n_voxels": _voxels(grid), "n_soft": int(counts[SOFT]), "n_stiff": int(counts[STIFF]),
            "n_muscle_pos": int(counts[MUSCLE_POS]), "n_muscle_neg": int(counts[MUSCLE_NEG])}
