"""Provides evaluate_batch: genomes -> decoded bodies -> engine batch simulation -> task fitness."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from evolution.config import FRAGILITY_THRESHOLD, RunConfig
from evolution.decode import Phenotype, decode
from evolution.result import EvalResult
from evolution.status import EvalStatus

__all__ = ["EvalResult", "evaluate_batch", "is_fragile", "relative_change", "robustness_checks"]


def relative_change(f_full: float | None, f_half: float | None) -> float:
    """Returns |f_half - f_full| / |f_full| (inf when either is missing, 0 when both are 0)."""
    if f_full is None or f_half is None:
        return float("inf")
    diff = abs(f_half - f_full)
    if diff == 0.0:
        return 0.0
    return diff / abs(f_full) if f_full != 0.0 else float("inf")


def is_fragile(f_full: float | None, f_half: float | None,
               threshold: float = FRAGILITY_THRESHOLD) -> bool:
    """True when fitness at half the time step moves by more than `threshold` of the full-step fitness
    (or one of the two runs has no fitness). Pass cfg.fragility_threshold as the threshold."""
    return relative_change(f_full, f_half) > threshold


def robustness_checks(generation: int, candidates: Sequence[Any], prior_best: float | None) -> list[int]:
    """The one rule for which individuals get a re-evaluation at half the time step.

    At the boundary of `generation`, every candidate born in that generation with status OK that
    raised the best-so-far fitness is checked, scanning the candidates in id order (so the choice does
    not depend on the order in which evaluations finished). The server's orchestrator and the local
    loop both call this, so a config and seed give the same checks either way.

    Args:
        generation: the generation just evaluated.
        candidates: Evaluated-shaped objects (`.individual.id`, `.individual.born`, `.status`,
            `.fitness`) of that generation, in any order.
        prior_best: the best fitness of any individual born before `generation` (None: none yet).

    Returns:
        The ids to re-evaluate, ascending.
    """
    best = prior_best
    found = []
    for e in sorted(candidates, key=lambda c: c.individual.id):
        if e.individual.born != generation or e.status != EvalStatus.OK or e.fitness is None:
            continue
        if best is None or e.fitness > best:
            best = e.fitness
            found.append(e.individual.id)
    return found


def _safe_decode(cfg: RunConfig, genome: dict[str, Any]) -> Phenotype:
    """Decodes; a malformed genome becomes an invalid phenotype whose reason says so."""
    try:
        return decode(cfg, genome)
    except (ValueError, KeyError, TypeError) as exc:
        return Phenotype(np.zeros(cfg.grid.shape, np.int8), None, False, f"malformed genome: {exc}")


def _body_metrics(pheno: Phenotype) -> dict[str, Any]:
    """The body's voxel counts, in all and per material, its fill of the lattice, and its key."""
    from evolution.descriptors import material_counts

    return {**material_counts(pheno.grid), "n_muscle": pheno.n_muscle,
            "fill": pheno.n_voxels / pheno.grid.size, "phenotype": pheno.key()}


def _invalid(pheno: Phenotype, status: EvalStatus, reason: str) -> EvalResult:
    metrics = {**_body_metrics(pheno), "status": status.value, "fitness": None, "reason": reason}
    return EvalResult(status, None, {}, metrics, reason)


def _from_sim(cfg: RunConfig, pheno: Phenotype, res: Any) -> EvalResult:
    """Turns one engine SimResult into an EvalResult."""
    from evolution.tasks import task_fitness

    metrics = {**_body_metrics(pheno), "sim_time": float(res.time),
               "wall_s": float(getattr(res, "wall_seconds", float("nan"))),
               "dt": float(res.dt), "steps": int(getattr(res, "steps", 0))}
    status = EvalStatus(res.status)  # the engine's "ok" or "diverged"
    if status != EvalStatus.OK:
        reason = res.reason or status.value
        return EvalResult(status, None, {}, {**metrics, "status": status.value, "fitness": None,
                                             "reason": reason}, reason)
    fitness = task_fitness(cfg, res.trace)
    objectives = {"fitness": fitness, "num_voxels": float(pheno.n_voxels), "energy": float(pheno.n_muscle)}
    return EvalResult(EvalStatus.OK, fitness, objectives,
                      {**metrics, "status": EvalStatus.OK.value, "fitness": fitness})


def _default_simulate_batch() -> Callable[..., list[Any]]:
    from engine.batch import simulate_batch  # Numba loads only here

    return simulate_batch


def _simulate(cfg: RunConfig, phenos: Sequence[Phenotype], dt_scale: float,
              simulate_batch: Callable[..., list[Any]]) -> list[EvalResult]:
    """Validates the scenes of valid bodies, simulates them as one batch, scores them."""
    from engine.errors import SceneError
    from evolution.tasks import build_scene, sim_settings

    results: list[EvalResult | None] = [None] * len(phenos)
    scenes, where = [], []
    for k, p in enumerate(phenos):
        if not p.valid:
            results[k] = _invalid(p, EvalStatus.INVALID, p.reason or "invalid body")
            continue
        try:
            scenes.append(build_scene(cfg, p.grid, p.phase, dt_scale=dt_scale).validate())
            where.append(k)
        except SceneError as exc:
            results[k] = _invalid(p, EvalStatus.FAILED, str(exc))
    if scenes:
        t0 = time.perf_counter()
        sims = simulate_batch(scenes, **sim_settings(cfg))
        batch_wall = time.perf_counter() - t0
        for k, res in zip(where, sims, strict=True):
            r = _from_sim(cfg, phenos[k], res)
            results[k] = replace(r, metrics={**r.metrics, "batch_wall_s": batch_wall, "dt_scale": dt_scale})
    return [r for r in results if r is not None]


def _combine_robust(cfg: RunConfig, full: EvalResult, half: EvalResult) -> EvalResult:
    """Merges full- and half-step evaluations when selecting against fragility."""
    if full.status != EvalStatus.OK:
        return full
    change = relative_change(full.fitness, half.fitness)
    metrics = {**full.metrics, "fitness_half": half.fitness, "fragile": is_fragile(
        full.fitness, half.fitness, cfg.fragility_threshold), "fragility": change}
    objectives = dict(full.objectives)
    fitness = full.fitness
    if cfg.fragility_selection == "objective":
        objectives["fragility"] = min(change, 1e9)
    elif cfg.fragility_selection == "min_fitness":
        fitness = None if half.fitness is None else min(full.fitness, half.fitness)  # type: ignore[type-var]
    if fitness is None:
        return EvalResult(EvalStatus.DIVERGED, None, {}, {**metrics, "status": EvalStatus.DIVERGED.value},
                          "diverged at half dt")
    objectives["fitness"] = fitness
    return EvalResult(EvalStatus.OK, fitness, objectives, {**metrics, "fitness": fitness})


def evaluate_batch(cfg: RunConfig, genomes: Sequence[dict[str, Any]], dt_scale: float = 1.0,
                   simulate_batch: Callable[..., list[Any]] | None = None) -> list[EvalResult]:
    """Evaluates genomes on the configured task through the engine's batch path.

    Invalid bodies are never simulated. With `fragility_selection` other than "none", each valid body is
    also simulated at half the time step and the two fitnesses are combined (objective or minimum).

    Args:
        cfg: the run config.
        genomes: genome dicts (CppnGenome.to_dict() or DirectGenome.to_dict()).
        dt_scale: multiplies each scene's dt_frac (0.5 for the half-step re-evaluation).
        simulate_batch: the batch simulator (default engine.batch.simulate_batch, imported lazily);
            tests pass a fake with the same signature.

    Returns:
        One EvalResult per genome, in order.
    """
    sim = simulate_batch or _default_simulate_batch()
    phenos = [_safe_decode(cfg, g) for g in genomes]
    results = _simulate(cfg, phenos, dt_scale, sim)
    if cfg.fragility_selection == "none":
        return results
    halves = _simulate(cfg, phenos, dt_scale * 0.5, sim)
    return [_combine_robust(cfg, f, h) for f, h in zip(results, halves, strict=True)]
