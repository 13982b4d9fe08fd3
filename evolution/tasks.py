"""Provides the tasks that score robots: each builds its scene (environment, palette, actuation) and
turns a simulation trace into a fitness. Pure Python; only engine.scene/materials are imported."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from engine.materials import Material
from engine.scene import Actuation, Scene
from evolution.config import MaterialConfig, RunConfig

# Every task here is deterministic (no noise in the scene or the simulator), so identical phenotypes
# may share one evaluation.
DETERMINISTIC = True


def _material(m: MaterialConfig) -> Material:
    """The engine material of a palette entry: MaterialConfig's fields are Material's, name for name."""
    return Material(**m.model_dump())


def palette_materials(cfg: RunConfig) -> list[Material]:
    """Returns the engine materials for grid values 1..4 (soft, stiff, muscle+, muscle-)."""
    return [_material(m) for m in cfg.palette.materials()]


def build_scene(cfg: RunConfig, grid: np.ndarray, phase: np.ndarray | None = None,
                dt_scale: float = 1.0) -> Scene:
    """Builds the task's scene around a decoded body.

    Every task uses a floor, gravity and the temperature actuation of evolution-reference.md 5.4:
    `amplitude` degC at `frequency` Hz, held off until `settle_time`. The actuation runs on the
    from-start clock (the sine starts at phase 0 at settle_time: the convention every stored result
    was evaluated with); an exported VXA file says the same on VoxCAD's absolute clock
    (engine.vxa folds the offset into the phases). The scene stops at `sim_time` (what evaluation
    runs), so a file written from it runs as long as the task.

    Args:
        cfg: the run config (task, palette, simulation settings).
        grid: (X, Y, Z) int material grid, values 0..4.
        phase: (X, Y, Z) per-voxel phase offsets (fraction of a period), or None.
        dt_scale: multiplies the configured dt_frac (0.5 for the half-step robustness check).

    Returns:
        An engine.Scene (not yet validated).
    """
    t = cfg.task
    return Scene(
        grid=np.asarray(grid, dtype=np.int64),
        materials=palette_materials(cfg),
        voxel_size=t.voxel_size,
        gravity=t.gravity,
        floor=t.floor,
        collisions=t.collisions,
        actuation=Actuation(amplitude=t.amplitude, period=1.0 / t.frequency, start_time=t.settle_time,
                            clock="from_start"),
        phase_offset=None if phase is None else np.asarray(phase, dtype=float),
        dt_frac=cfg.sim.dt_frac * dt_scale,
        dt_rule=cfg.sim.dt_rule,
        stop_time=t.sim_time,
        name=f"{cfg.name}:{t.kind}",
    )


def _com_at(trace: Any, time: float) -> np.ndarray:
    """Interpolates the trace's centre of mass (m) at a time (s)."""
    t = np.asarray(trace.t, dtype=float)
    com = np.asarray(trace.com, dtype=float)
    return np.array([np.interp(time, t, com[:, k]) for k in range(3)])


def locomotion_fitness(cfg: RunConfig, trace: Any) -> float:
    """Evosoro's NormFinalDist: horizontal COM displacement from settle_time to the end, in voxels."""
    start = _com_at(trace, cfg.task.settle_time)
    end = np.asarray(trace.com, dtype=float)[-1]
    return float(math.hypot(end[0] - start[0], end[1] - start[1]) / cfg.task.voxel_size)


def jumping_fitness(cfg: RunConfig, trace: Any) -> float:
    """Peak COM height after settling, above its height at settle_time, in voxel lengths."""
    start = _com_at(trace, cfg.task.settle_time)
    t = np.asarray(trace.t, dtype=float)
    z = np.asarray(trace.com, dtype=float)[:, 2]
    after = z[t >= cfg.task.settle_time]
    peak = float(after.max()) if after.size else float(z[-1])
    return (peak - float(start[2])) / cfg.task.voxel_size


def directed_fitness(cfg: RunConfig, trace: Any) -> float:
    """COM displacement along the heading direction_deg (x-y plane) after settling, in voxels; may be < 0."""
    start = _com_at(trace, cfg.task.settle_time)
    end = np.asarray(trace.com, dtype=float)[-1]
    a = math.radians(cfg.task.direction_deg)
    along = (end[0] - start[0]) * math.cos(a) + (end[1] - start[1]) * math.sin(a)
    return float(along / cfg.task.voxel_size)


FITNESS = {"locomotion": locomotion_fitness, "jumping": jumping_fitness, "directed": directed_fitness}
def task_fitness(cfg: RunConfig, trace: Any) -> float:
    """Scores a simulation trace (anything with t (T,) s and com (T, 3) m) with the configured task."""
    return FITNESS[cfg.task.kind](cfg, trace)


def sim_settings(cfg: RunConfig) -> dict[str, float]:
    """Returns the keyword arguments for engine.simulate_batch: simulated time and trace interval."""
    return {"time": cfg.task.sim_time, "record_every": min(cfg.task.record_every, cfg.task.sim_time)}
