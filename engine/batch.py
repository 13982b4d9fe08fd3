"""Provides simulate_batch: many robots advanced at once, parallel over robots.

Each robot keeps its own time step, step count and collision lists, and runs serially on one thread
with the same element kernels as a single scene, so its result does not depend on which robots share
the batch (the service's results are the same whatever the number of workers).
"""

from __future__ import annotations

import time as _time
from typing import NamedTuple

import numba
import numpy as np

from engine.builder import Model, State, build_model, initial_state, lattice_neighbours, wide_link_state
from engine.drivers import OK, _run_batch, literal_entry
from engine.errors import SceneError
from engine.layout import F_MULTI, F_POISSON, F_WIDE_LINKS
from engine.scene import Scene
from engine.simulation import (
    CHECK_EVERY,
    STRAIN_LIMIT_DEFAULT,
    SimResult,
    SimStatus,
    Trace,
    _note_step,
    divergence,
    failure_report,
    scene_steps,
    time_steps,
)


class BatchOutput(NamedTuple):
    """What the batch driver writes per robot r (n_samples: the most samples any robot takes)."""

    sample_t: np.ndarray  # (n_robots, n_samples) s
    sample_com: np.ndarray  # (n_robots, n_samples, 3) m
    sample_ke: np.ndarray  # (n_robots, n_samples) J
    sample_count: np.ndarray  # (n_robots,) int64, samples taken
    robot_status: np.ndarray  # (n_robots, 3) int64: steps taken, divergence code, voxel (global index)


BACKENDS = ("cpu", "cuda")


def concat_models(models: list[Model]) -> Model:
    """The models as one Model: every field concatenated, indices shifted by each robot's offsets,
    row r of robot_param and robot_range describing robot r."""
    def offsets(counts):
        return np.cumsum([0] + counts)

    nv = offsets([m.n_voxels for m in models])
    nl = offsets([m.n_links for m in models])
    ns = offsets([m.surf_ids.shape[0] for m in models])
    ne = offsets([m.excl_ids.shape[0] for m in models])
    shifts = {"voxel_mat": offsets([m.mat_voxel.shape[0] for m in models]), "voxel_links": nl,
              "link_mat": offsets([m.mat_link.shape[0] for m in models]), "surf_ids": nv, "excl_ids": nv}

    def shifted(name):
        return np.concatenate([np.where(a >= 0, a + shifts[name][r], a).astype(a.dtype)
                               for r, a in enumerate(getattr(m, name) for m in models)])

    features = F_MULTI  # each robot has its own material rows in the shared tables
    for m in models:
        features |= m.features
    special = {name: shifted(name) for name in shifts}
    special.update(
        voxel_ext=_per_voxel([m.voxel_ext for m in models], models, 0.0),  # loads and fixed voxels
        voxel_phase=_per_voxel([m.voxel_phase for m in models], models, 0.0),  # actuation
        voxel_nbr=_neighbours(models, nv),  # the drag mesh
        link_ends=np.concatenate([np.column_stack([m.link_ends[:, :2] + nv[r], m.link_ends[:, 2]])
                                  for r, m in enumerate(models)]).astype(models[0].link_ends.dtype),
        excl_ptr=np.concatenate([models[0].excl_ptr[:1] * 0] + [m.excl_ptr[1:] + ne[r] for r, m in enumerate(models)]),
        robot_range=np.stack([nv[:-1], nv[1:], nl[:-1], nl[1:], ns[:-1], ns[1:]], axis=1).astype(np.int64),
        dt=float("nan"), dt_reference=float("nan"), features=features,
    )
    return Model(**{f: special[f] if f in special else np.concatenate([getattr(m, f) for m in models])
                    for f in Model._fields})


def concat_states(models: list[Model], states: list[State]) -> State:
    """The robots' states as one State (one link-state width for the whole batch)."""
    if any(m.features & F_WIDE_LINKS for m in models):
        states = [s._replace(link_state=wide_link_state(m, s.link_state)) for s, m in zip(states, models, strict=True)]
    special = {"voxel_col": _per_voxel([s.voxel_col for s in states], models, 0.0),  # contact forces
               "voxel_corner": _per_voxel([s.voxel_corner for s in states], models, 0.0),  # drag mesh corners
               "voxel_len": _per_voxel([s.voxel_len for s in states], models, 1.0),  # length factors at T = 0
               "voxel_pstrain": _per_voxel([s.voxel_pstrain for s in states], models, 0.0)}  # volume effects' strains
    return State(**{f: special[f] if f in special else np.concatenate([getattr(s, f) for s in states])
                    for f in State._fields})


def _neighbours(models: list[Model], nv: np.ndarray) -> np.ndarray:
    """The batch's Model.voxel_nbr: empty if no robot has drag, else every robot's table (built for
    those that lack it) with its voxel ids shifted by the robot's offset nv[r]."""
    if all(m.voxel_nbr.shape[0] == 0 for m in models):
        return models[0].voxel_nbr
    parts = [m.voxel_nbr if m.voxel_nbr.shape[0] else lattice_neighbours(m.voxel_index) for m in models]
    return np.concatenate([np.where(a >= 0, a + nv[r], a).astype(a.dtype) for r, a in enumerate(parts)])


def _per_voxel(parts: list[np.ndarray], models: list[Model], fill: float) -> np.ndarray:
    """Concatenates a per-voxel table that a robot leaves empty when it lacks the feature (loads,
    actuation, contacts): empty if every robot left it empty, else one row per voxel of the batch,
    a robot's empty part filled with `fill` (what the table holds when the feature is inert)."""
    if all(a.shape[0] == 0 for a in parts):
        return parts[0]
    return np.concatenate([a if a.shape[0] else np.full((m.n_voxels, *a.shape[1:]), fill, a.dtype)
                           for a, m in zip(parts, models, strict=True)])


def simulate_batch(scenes: list[Scene], time: float | None = None, steps: int | None = None,
                   record_every: float | None = None, dt_scale: float = 1.0,
                   backend: str = "cpu") -> list[SimResult]:
    """Simulates many scenes at once; each result equals `simulate(scene)` run alone.

    Args:
        scenes: the robots.
        time: simulated seconds for every robot (default: each scene's stop_time / stop_steps).
        steps: step count for every robot (exclusive with time).
        record_every: trace interval (s) of the COM and kinetic energy.
        dt_scale: multiplies every robot's time step (robustness re-evaluations use 0.5).
        backend: "cpu" (Numba's CPU threads) or "cuda" (a GPU through engine.gpu: the same steps, a
            thread block per robot; Numba's CUDA simulator where NUMBA_ENABLE_CUDASIM=1).

    Returns:
        One SimResult per scene, in order. Final states are included; traces hold COM and KE only.
    """
    if backend not in BACKENDS:
        raise SceneError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if not scenes:
        return []
    start = _time.perf_counter()
    models = [build_model(s) for s in scenes]
    for s, m in zip(scenes, models, strict=True):
        _note_step(s, m)  # a scene's own step past the safe limit is reported in its warnings
    if dt_scale != 1.0:
        models = [build_model(s, dt=m.dt * dt_scale) for s, m in zip(scenes, models, strict=True)]
    n_steps = np.array([_steps_for(s, m, time, steps) for s, m in zip(scenes, models, strict=True)], np.int64)
    order = balanced_order(n_steps * np.array([m.n_links + 0.5 * m.n_voxels for m in models]),
                           numba.get_num_threads())
    scenes, models, n_steps = [scenes[i] for i in order], [models[i] for i in order], n_steps[order]
    every = np.array([max(1, int(round(record_every / m.dt))) if record_every else max(1, int(n))
                      for m, n in zip(models, n_steps, strict=True)], np.int64)
    model = concat_models(models)
    state = concat_states(models, [initial_state(m) for m in models])
    n_samples = int((n_steps // every).max()) + 2
    nr = len(models)
    out = BatchOutput(np.zeros((nr, n_samples)), np.zeros((nr, n_samples, 3)), np.zeros((nr, n_samples)),
                      np.zeros(nr, np.int64), np.zeros((nr, 3), np.int64))
    args = (model.features, 1 if model.features & F_POISSON else None, n_steps, every, CHECK_EVERY,
            STRAIN_LIMIT_DEFAULT, model, state, out)
    if backend == "cuda":
        from engine.gpu import run_batch_cuda  # Numba's CUDA target loads only here

        run_batch_cuda(*args)
    else:
        literal_entry(_run_batch, args, 1)(*args)
    wall = (_time.perf_counter() - start) / nr
    results = [None] * nr
    for r in range(nr):
        results[order[r]] = _result(scenes[r], models[r], model.robot_range[r], state, out, r, wall)
    return results


def balanced_order(cost: np.ndarray, threads: int) -> np.ndarray:
    """The order to run robots in: Numba hands each thread one contiguous block of equally many
    iterations, so robots are dealt to the blocks in snake order of falling cost, which evens the
    blocks' work. Results do not depend on the order (each robot runs alone on its thread)."""
    n = len(cost)
    if threads <= 1 or n <= threads:
        return np.arange(n)
    blocks: list[list[int]] = [[] for _ in range(threads)]
    for rank, i in enumerate(np.argsort(-np.asarray(cost), kind="stable")):
        lap, pos = divmod(rank, threads)
        blocks[pos if lap % 2 == 0 else threads - 1 - pos].append(int(i))
    return np.array([i for b in blocks for i in b], np.int64)


def _steps_for(scene: Scene, model: Model, time, steps) -> int:
    if time is not None and steps is not None:
        raise SceneError("give either time or steps, not both")
    if steps is not None:
        return int(steps)
    if time is not None:
        return time_steps(time, model.dt)
    return scene_steps(scene, model.dt)


def _result(scene: Scene, model: Model, rng: np.ndarray, state: State, out: BatchOutput, r: int,
            wall: float) -> SimResult:
    """Robot r's SimResult: its own rows of the batch's state and output."""
    v0, v1 = rng[0], rng[1]
    steps, code, bad = (int(x) for x in out.robot_status[r])
    reason = None
    diverged_voxel = None
    if code != OK:
        reason, diverged_voxel = divergence(code, bad - v0 if bad >= 0 else -1, model.voxel_index, steps * model.dt)
    count = out.sample_count[r]
    trace = Trace(out.sample_t[r, :count].copy(), out.sample_com[r, :count].copy(), out.sample_ke[r, :count].copy())
    return SimResult(
        status=SimStatus.OK if code == OK else SimStatus.DIVERGED, reason=reason, steps=steps, time=steps * model.dt,
        dt=model.dt, voxels=model.voxel_index.copy(), final_positions=state.voxel_pos[v0:v1].copy(),
        final_orientations=state.voxel_q[v0:v1].copy(), trace=trace,
        wall_seconds=wall, diverged_voxel=diverged_voxel, dt_reference=model.dt_reference,
        warnings=list(scene.warnings),
        **failure_report(state.link_flags[rng[2]:rng[3]], model.link_ends, model.voxel_index, steps * model.dt),
    )
