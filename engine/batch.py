"""Provides simulate_batch: many robots advanced at once, parallel over robots.

Each robot keeps its own time step, step count and collision lists, and runs serially on one thread
with the same element kernels as a single scene, so its result does not depend on which robots share
the batch (the service's results are the same whatever the number of workers).
"""

from __future__ import annotations

import dataclasses
import time as _time

import numba
import numpy as np

from engine.builder import Model, build_model, initial_state, wide_link_state
from engine.drivers import OK, _run_batch, literal_entry
from engine.errors import SceneError
from engine.layout import F_MULTI, F_POISSON, F_WIDE_LINKS
from engine.scene import Scene
from engine.simulation import (
    CHECK_EVERY, REASONS, STRAIN_LIMIT_DEFAULT, SimResult, Trace, _note_step, failure_report, scene_steps,
    time_steps,
)


def _concat(models: list[Model]):
    """Concatenates models into one set of tables; indices are shifted by each robot's offsets."""
    nv = np.cumsum([0] + [m.n_voxels for m in models])
    nl = np.cumsum([0] + [m.n_links for m in models])
    ns = np.cumsum([0] + [m.surf_ids.shape[0] for m in models])
    nmv = np.cumsum([0] + [m.mat_voxel.shape[0] for m in models])
    nml = np.cumsum([0] + [m.mat_link.shape[0] for m in models])
    ne = np.cumsum([0] + [m.excl_ids.shape[0] for m in models])

    def cat(name, shift=None):
        parts = []
        for r, m in enumerate(models):
            a = getattr(m, name)
            parts.append(a if shift is None else np.where(a >= 0, a + shift[r], a).astype(np.int32))
        return np.concatenate(parts)

    ends = np.concatenate([np.column_stack([m.link_ends[:, :2] + nv[r], m.link_ends[:, 2]])
                           for r, m in enumerate(models)]).astype(np.int32)
    ptr = np.concatenate([models[0].excl_ptr[:1] * 0] + [m.excl_ptr[1:] + ne[r] for r, m in enumerate(models)])
    ranges = np.stack([nv[:-1], nv[1:], nl[:-1], nl[1:], ns[:-1], ns[1:]], axis=1).astype(np.int64)
    return dict(
        voxel_mat=cat("voxel_mat", nmv), mat_voxel=cat("mat_voxel"), voxel_links=cat("voxel_links", nl),
        voxel_rest_pos=cat("voxel_rest_pos"), voxel_dof=cat("voxel_dof"),
        voxel_ext=_per_voxel([m.voxel_ext for m in models], models, 0.0),
        voxel_phase=_per_voxel([m.voxel_phase for m in models], models, 0.0), link_ends=ends,
        link_mat=cat("link_mat", nml), mat_link=cat("mat_link"),
        surf_ids=cat("surf_ids", nv), excl_ptr=ptr.astype(np.int64), excl_ids=cat("excl_ids", nv),
    ), ranges


def _per_voxel(parts: list[np.ndarray], models: list[Model], fill: float) -> np.ndarray:
    """Concatenates a per-voxel table that a robot leaves empty when it lacks the feature (loads,
    actuation, contacts): empty if every robot left it empty, else one row per voxel of the batch,
    a robot's empty part filled with `fill` (what the table holds when the feature is inert)."""
    if all(a.shape[0] == 0 for a in parts):
        return parts[0]
    return np.concatenate([a if a.shape[0] else np.full((m.n_voxels, *a.shape[1:]), fill, a.dtype)
                           for a, m in zip(parts, models, strict=True)])


def simulate_batch(scenes: list[Scene], time: float | None = None, steps: int | None = None,
                   record_every: float | None = None, dt_scale: float = 1.0) -> list[SimResult]:
    """Simulates many scenes at once; each result equals `simulate(scene)` run alone.

    Args:
        scenes: the robots.
        time: simulated seconds for every robot (default: each scene's stop_time / stop_steps).
        steps: step count for every robot (exclusive with time).
        record_every: trace interval (s) of the COM and kinetic energy.
        dt_scale: multiplies every robot's time step (robustness re-evaluations use 0.5).

    Returns:
        One SimResult per scene, in order. Final states are included; traces hold COM and KE only.
    """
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
    tables, ranges = _concat(models)
    states = [initial_state(m) for m in models]
    if any(m.features & F_WIDE_LINKS for m in models):  # one link-state width for the whole batch
        states = [dataclasses.replace(s, link_state=wide_link_state(m, s.link_state))
                  for s, m in zip(states, models, strict=True)]
    st = {f: np.concatenate([getattr(s, f) for s in states]) for f in states[0].__dataclass_fields__}
    st["voxel_col"] = _per_voxel([s.voxel_col for s in states], models, 0.0)  # contact forces
    st["voxel_len"] = _per_voxel([s.voxel_len for s in states], models, 1.0)  # length factors at T = 0
    params = np.concatenate([m.robot_param for m in models])
    n_samples = int((n_steps // every).max()) + 2
    nr = len(models)
    t_out = np.zeros((nr, n_samples))
    com_out = np.zeros((nr, n_samples, 3))
    ke_out = np.zeros((nr, n_samples))
    count = np.zeros(nr, np.int64)
    status = np.zeros((nr, 3), np.int64)
    features = F_MULTI  # each robot has its own material rows in the shared tables
    for m in models:
        features |= m.features
    args = (features, 1 if features & F_POISSON else None, n_steps, every, params, ranges, CHECK_EVERY, STRAIN_LIMIT_DEFAULT,
            tables["voxel_mat"], tables["mat_voxel"], tables["voxel_links"], tables["voxel_rest_pos"],
            tables["voxel_dof"], tables["voxel_ext"], tables["voxel_phase"], tables["link_ends"],
            tables["link_mat"], tables["mat_link"], tables["surf_ids"], tables["excl_ptr"], tables["excl_ids"],
            st["voxel_pos"], st["voxel_mom"], st["voxel_q"], st["voxel_ang"], st["voxel_static"],
            st["voxel_temp"], st["voxel_len"], st["voxel_col"], st["link_state"], st["link_flags"], st["link_out"],
            st["surf_watch"], st["col_nbr"], st["col_count"], t_out, com_out, ke_out, count, status)
    literal_entry(_run_batch, args, 1)(*args)
    wall = (_time.perf_counter() - start) / nr
    out = [None] * nr
    for r in range(nr):
        out[order[r]] = _result(scenes[r], models[r], ranges[r], st, status[r], t_out[r, :count[r]],
                                com_out[r, :count[r]], ke_out[r, :count[r]], wall)
    return out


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


def _result(scene, model, rng, st, status, t, com, ke, wall) -> SimResult:
    v0, v1 = rng[0], rng[1]
    steps, code, bad = (int(x) for x in status)
    reason = None
    diverged_voxel = None
    if code != OK:
        diverged_voxel = [int(x) for x in model.voxel_index[bad - v0]] if bad >= 0 else None
        reason = f"{REASONS[code]} at t = {steps * model.dt:.6g} s, voxel {diverged_voxel}"
    return SimResult(
        status="ok" if code == OK else "diverged", reason=reason, steps=steps, time=steps * model.dt,
        dt=model.dt, voxels=model.voxel_index.copy(), final_positions=st["voxel_pos"][v0:v1].copy(),
        final_orientations=st["voxel_q"][v0:v1].copy(), trace=Trace(t.copy(), com.copy(), ke.copy()),
        wall_seconds=wall, diverged_voxel=diverged_voxel, dt_reference=model.dt_reference,
        warnings=list(scene.warnings),
        **failure_report(st["link_flags"][rng[2]:rng[3]], model.link_ends, model.voxel_index, steps * model.dt),
    )
