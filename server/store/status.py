"""Provides the server-side statuses and kinds: runs, jobs, renders, and an individual's before its evaluation.

Each is a StrEnum, so a member equals its string (JobStatus.DONE == "done") and is stored and sent as it.
The migrations' CHECK constraints list the same values (tests/server/test_store.py compares them); an
evaluated individual's status is evolution's EvalStatus.
"""

from __future__ import annotations

from enum import StrEnum


class RunStatus(StrEnum):
    """Where a run is in its life."""

    RUNNING = "running"
    PAUSED = "paused"
    CANCELLED = "cancelled"
    DONE = "done"
    FAILED = "failed"


class JobStatus(StrEnum):
    """Where a job is in its life."""

    QUEUED = "queued"
    LEASED = "leased"
    DONE = "done"
    FAILED = "failed"


class JobKind(StrEnum):
    """What a job asks of a worker."""

    EVALUATE = "evaluate"  # the individual's evaluation at the run's time step
    ROBUSTNESS = "robustness"  # a new best's re-evaluation at half the time step
    RENDER = "render"  # a video or replay trajectory of an individual (a RenderArtefact row)


class RenderStatus(StrEnum):
    """Where a render artefact (video, trajectory) is in its life."""

    PENDING = "pending"  # its render job is queued or leased
    READY = "ready"  # a worker uploaded it; it is cached on disk
    FAILED = "failed"  # its render job failed for good


PENDING = "pending"  # an individual's status until its evaluation ends; then an EvalStatus
