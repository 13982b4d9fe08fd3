"""Provides the Store, the only code that runs SQL: runs and lineage, the job queue, render artefacts.

The Store is three parts over one connection, each on the one below and each with its named queries
beside it: `queue` (queue.sql: jobs, leases, reports, expiries), `runs` (runs.sql: runs, individuals,
lineage, candidates, breeding) and `renders` (renders.sql: videos, trajectories). Every public method
is one transaction; none calls back into the orchestrator inside one (what the orchestrator must
decide, such as a re-evaluation's fragility, it reads and writes back after the commit).
"""

from __future__ import annotations

from server.store.base import LeaseLost, NotFound, RunCancelled, StoreBase
from server.store.queue import SILENT_WORKERS_TO_FAIL, ClaimedJob, Job, LeaseRef, Outcome
from server.store.renders import (
    RENDER_KINDS,
    RENDER_PRIORITY,
    RenderArtefact,
    RenderKind,
    RenderStore,
    Trajectory,
    Video,
)
from server.store.runs import (
    ArchiveElite,
    Breeder,
    BreedInput,
    BreedPlan,
    Candidate,
    NewIndividual,
    Progress,
    RobustnessCheck,
    Run,
    StoredIndividual,
)
from server.store.status import (
    PENDING,
    JobKind,
    JobStatus,
    RenderStatus,
    RunStatus,
)


class Store(RenderStore):
    """Runs the named queries on one connection; each public method is one transaction."""


__all__ = [
    "PENDING",
    "RENDER_KINDS",
    "RENDER_PRIORITY",
    "SILENT_WORKERS_TO_FAIL",
    "ArchiveElite",
    "BreedInput",
    "BreedPlan",
    "Breeder",
    "Candidate",
    "ClaimedJob",
    "Job",
    "JobKind",
    "JobStatus",
    "LeaseLost",
    "LeaseRef",
    "NewIndividual",
    "NotFound",
    "Outcome",
    "Progress",
    "RenderArtefact",
    "RenderKind",
    "RenderStatus",
    "RobustnessCheck",
    "RunCancelled",
    "Run",
    "RunStatus",
    "Store",
    "StoreBase",
    "StoredIndividual",
    "Trajectory",
    "Video",
]
