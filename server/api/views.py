"""Turns store rows into API schemas: run progress, individuals, lineage and generation statistics."""

from __future__ import annotations

import statistics
import time
from collections import defaultdict
from collections.abc import Sequence

from evolution.status import EvalStatus
from evolution.units import run_unit
from server.schemas import (
    ArchiveCellPublic,
    ArchivePublic,
    GenerationStats,
    IndividualPublic,
    JobPayload,
    JobPublic,
    LineageNode,
    RunProgress,
    RunPublic,
)
from server.store import PENDING, ArchiveElite, ClaimedJob, JobStatus, Run, Store, StoredIndividual

NEWCOMER_ALGORITHMS = ("afpo", "map_elites")  # those that add config.newcomers random individuals a generation
MATERIAL_COUNTS = ("n_soft", "n_stiff", "n_muscle_pos", "n_muscle_neg")


def run_public(store: Store, run: Run, with_config: bool = False) -> RunPublic:
    """A run with its progress counts."""
    counts = store.progress(run.id)
    made = sum(counts.individuals.values())
    pending = counts.individuals.get(PENDING, 0)
    per_generation = _children_per_generation(run.config) or counts.last_born
    left = 0 if run.bred_final else max(run.generations - run.generation, 0) * per_generation
    progress = RunProgress(
        generation=run.generation,
        generations=run.generations,
        evaluations_done=made - pending,
        evaluations_total=made + left,
        jobs_queued=counts.jobs.get(JobStatus.QUEUED, 0),
        jobs_leased=counts.jobs.get(JobStatus.LEASED, 0),
        jobs_failed=counts.jobs.get(JobStatus.FAILED, 0),
        best_fitness=run.best_fitness,
        best_individual_id=run.best_individual_id,
        fragile=counts.fragile,
        failed=counts.individuals.get(EvalStatus.FAILED, 0),
    )
    return RunPublic(
        id=run.id,
        name=run.name,
        status=run.status,
        seed=run.seed,
        error=run.error,
        created_at=run.created_at,
        updated_at=run.updated_at,
        finished_at=run.finished_at,
        progress=progress,
        warning=_failed_warning(progress.failed),
        fitness_unit=run_unit(run.config),
        config=run.config if with_config else None,
    )


def _children_per_generation(config: dict) -> int:
    """How many individuals each breeding step adds (0 when the config does not say): the population,
    plus the newcomers with AFPO and MAP-Elites (evolution.loop.next_generation). Generation 0 has no
    newcomers, so estimating the rest from its size (as this did) made the total grow: 170 -> 186 for
    quickstart."""
    population = config.get("population")
    if not isinstance(population, int):
        return 0
    newcomers = config.get("newcomers", 0) if config.get("algorithm") in NEWCOMER_ALGORITHMS else 0
    return population + (newcomers if isinstance(newcomers, int) else 0)


def _failed_warning(failed: int) -> str | None:
    """A run's warning when individuals failed for good (their `error` says why)."""
    if not failed:
        return None
    return (
        f"{failed} individual{'s' if failed != 1 else ''} failed for good and competed without a fitness; "
        "GET /individuals/{id} gives each one's error"
    )


def individual_public(
    ind: StoredIndividual, parent_ids: list[int], genome: bool = False, grid: list | None = None
) -> IndividualPublic:
    """One individual; the genome and decoded grid only when asked for."""
    return IndividualPublic(
        id=ind.id,
        run_id=ind.run_id,
        local_id=ind.local_id,
        born=ind.born,
        age=ind.age,
        parent_ids=parent_ids,
        variation=ind.variation,
        status=ind.status,
        fitness=ind.fitness,
        fitness_half=ind.fitness_half,
        fragile=ind.fragile,
        objectives=ind.objectives,
        metrics=ind.metrics,
        error=ind.error,
        reused_from=ind.reused_from,
        worker_id=ind.worker_id,
        eval_wall_s=ind.eval_wall_s,
        genome=ind.genome if genome else None,
        grid=grid,
    )


def lineage_node(ind: StoredIndividual, depth: int) -> LineageNode:
    """One ancestor (parents given as run-local ids, as evolution recorded them)."""
    return LineageNode(
        id=ind.id,
        local_id=ind.local_id,
        born=ind.born,
        depth=depth,
        parent_ids=list(ind.parent_ids),
        variation=ind.variation,
        status=ind.status,
        fitness=ind.fitness,
    )


def generation_stats(rows: Sequence) -> list[GenerationStats]:
    """Statistics per generation from (status, fitness, generation, selected, born) rows."""
    by_gen: dict[int, list] = defaultdict(list)
    for row in rows:
        by_gen[row["generation"]].append(row)
    return [_one_generation(g, by_gen[g]) for g in sorted(by_gen)]


def _one_generation(generation: int, rows: list) -> GenerationStats:
    fits = [r["fitness"] for r in rows if r["status"] == EvalStatus.OK and r["fitness"] is not None]
    statuses = [r["status"] for r in rows]
    return GenerationStats(
        generation=generation,
        candidates=len(rows),
        new=sum(r["born"] == generation for r in rows),
        evaluated=sum(s != PENDING for s in statuses),
        selected=sum(bool(r["selected"]) for r in rows),
        best=max(fits) if fits else None,
        median=statistics.median(fits) if fits else None,
        mean=statistics.fmean(fits) if fits else None,
        invalid=statuses.count(EvalStatus.INVALID),
        diverged=statuses.count(EvalStatus.DIVERGED),
        failed=statuses.count(EvalStatus.FAILED),
        worst=min(fits) if fits else None,
        q1=_quartiles(fits)[0] if fits else None,
        q3=_quartiles(fits)[1] if fits else None,
    )


def _quartiles(fits: list[float]) -> tuple[float, float]:
    """The lower and upper quartiles (the value itself when there is one)."""
    if len(fits) < 2:
        return fits[0], fits[0]
    q = statistics.quantiles(fits, n=4, method="inclusive")
    return q[0], q[2]


def job_public(claimed: ClaimedJob, token: str, config: dict) -> JobPublic:
    """A leased job with its payload."""
    job = claimed.job
    return JobPublic(
        id=job.id,
        run_id=job.run_id,
        individual_id=job.individual_id,
        local_id=claimed.local_id,
        attempts=job.attempts,
        lease_token=token,
        lease_until=job.lease_until or time.time(),
        payload=JobPayload(
            config=config,
            genome=claimed.genome,
            dt_scale=job.dt_scale,
            kind=job.kind,
            render=claimed.render,
            cost=job.cost,
        ),
    )


def archive_public(run: Run, generation: int | None, elites: Sequence[ArchiveElite]) -> ArchivePublic:
    """A MAP-Elites run's stored archive, with its axes (the run's config and evolution.descriptors'
    ranges), coverage and QD score."""
    from evolution.descriptors import descriptor_range
    archive = run.config.get("map_elites") or {}
    names = [str(n) for n in archive.get("descriptors", ())]
    bins = [int(b) for b in archive.get("bins", ())]
    data = [_archive_cell(e, names, bins) for e in elites]
    n_cells = bins[0] * bins[1] if len(bins) == 2 else 0
    return ArchivePublic(
        run_id=run.id,
        generation=generation,
        descriptors=names,
        bins=bins,
        ranges=[list(descriptor_range(n)) for n in names],
        cells=n_cells,
        filled=len(data),
        coverage=len(data) / n_cells if n_cells else 0.0,
        qd_score=sum(c.fitness for c in data),
        fitness_unit=run_unit(run.config),
        data=data,
        count=len(data),
    )


def _archive_cell(elite: ArchiveElite, names: list[str], bins: list[int]) -> ArchiveCellPublic:
    ind = elite.individual
    body = elite.body or {}
    values = body.get("descriptors", {})
    counts = body.get("counts", {})
    return ArchiveCellPublic(
        cell=elite.cell,
        index=list(divmod(elite.cell, bins[1])),
        individual_id=ind.id,
        local_id=ind.local_id,
        born=ind.born,
        fitness=float(ind.fitness or 0.0),
        descriptors={n: float(values[n]) for n in names if n in values},
        n_voxels=counts.get("n_voxels"),
        **{k: counts.get(k) for k in MATERIAL_COUNTS},
    )
