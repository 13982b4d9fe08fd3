"""Provides shared test helpers: small configs, a fast fake evaluator and a connectivity check."""

from __future__ import annotations

from collections import deque

import numpy as np

from evolution.config import RunConfig, load_run_config
from evolution.decode import decode
from evolution.evaluate import EvalResult


def small_config(**overrides) -> RunConfig:
    """A 4x4x4 AFPO config, overridable with top-level keys."""
    data = {"name": "test", "seed": 3, "grid": {"x": 4, "y": 4, "z": 4}, "population": 6, "generations": 5,
            "task": {"sim_time": 0.5, "settle_time": 0.1}}
    data.update(overrides)
    return load_run_config(data)


def fake_evaluate(cfg: RunConfig, genomes, dt_scale: float = 1.0, half_factor: float = 1.0):
    """Scores bodies without physics: mean x index of the muscles, plus a little muscle fraction.

    At dt_scale 0.5 the fitness is multiplied by `half_factor`, to fake fragility.
    """
    out = []
    for g in genomes:
        p = decode(cfg, g)
        if not p.valid:
            out.append(EvalResult("invalid", None, {}, {"n_voxels": p.n_voxels}, p.reason))
            continue
        idx = np.argwhere(p.grid >= 3)
        f = float(idx[:, 0].mean() + 0.1 * p.n_muscle / p.n_voxels)
        if dt_scale == 0.5:
            f *= half_factor
        objectives = {"fitness": f, "num_voxels": float(p.n_voxels), "energy": float(p.n_muscle)}
        out.append(EvalResult("ok", f, objectives, {"n_voxels": p.n_voxels, "n_muscle": p.n_muscle}))
    return out


def components(mask: np.ndarray) -> list[list[tuple[int, ...]]]:
    """The 6-connected components of a boolean grid by breadth-first search (an independent check),
    in the C order of their first cells."""
    seen = np.zeros_like(mask, dtype=bool)
    found = []
    for start in map(tuple, np.argwhere(mask)):
        if seen[start]:
            continue
        seen[start] = True
        cells, queue = [start], deque([start])
        while queue:
            c = queue.popleft()
            for axis in range(3):
                for step in (-1, 1):
                    n = list(c)
                    n[axis] += step
                    n = tuple(n)
                    if all(0 <= n[k] < mask.shape[k] for k in range(3)) and mask[n] and not seen[n]:
                        seen[n] = True
                        cells.append(n)
                        queue.append(n)
        found.append(cells)
    return found


def n_components(mask: np.ndarray) -> int:
    """Counts 6-connected components of a boolean grid (components)."""
    return len(components(mask))
