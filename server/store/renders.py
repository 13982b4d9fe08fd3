"""Provides the renders part of the store: videos and replay trajectories, and their render jobs (renders.sql)."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

from server.db import transaction
from server.store.base import LeaseLost, NotFound
from server.store.queue import Job
from server.store.runs import RunStore
from server.store.status import JobKind, JobStatus, RenderStatus

RENDER_PRIORITY = 2  # above evaluations (0) and robustness checks (1): a user waits for a video


@dataclass(frozen=True)
class RenderArtefact:
    """What every render artefact row holds: an individual's rendering, pending until a worker uploads
    it (a `video` or `trajectory` row; see RenderKind)."""

    id: int
    individual_id: int
    job_id: int | None
    status: str  # a RenderStatus
    path: str | None
    bytes: int | None
    fitness: float | None  # the fitness the worker's replay gave
    error: str | None
    created_at: float
    updated_at: float

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Self:
        """Map a row of the artefact's table."""
        return cls(**{k: row[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Video(RenderArtefact):
    """A video row: one rendering of an individual as MP4."""

    width: int
    height: int
    fps: float
    duration: float


@dataclass(frozen=True)
class Trajectory(RenderArtefact):
    """A trajectory row: one recorded replay of an individual for the 3D viewer."""

    fps: float
    duration: float
    frames: int | None


@dataclass(frozen=True)
class RenderKind:
    """What tells one render artefact kind from the other. Its named queries are `find_<kind>`,
    `insert_<kind>`, `requeue_<kind>`, `get_<kind>`, `<kind>_of_job`, `<kind>_ready` and `<kind>_failed`,
    over a table of the kind's name whose rows are told apart by the individual and `key`."""

    row: type[RenderArtefact]
    key: tuple[str, ...]  # the columns besides individual_id that tell one rendering from another
    id: str  # the name of an artefact's id in its queries
    not_this: str  # ends "job N is a <kind> job..." when a job renders no artefact of this kind

    def params(self, individual_id: int, key: dict[str, Any]) -> dict[str, Any]:
        """Find/insert parameters: the individual and the key columns (KeyError if one is missing)."""
        return {"individual_id": individual_id, **{name: key[name] for name in self.key}}


RENDER_KINDS = {
    "video": RenderKind(Video, ("width", "height", "fps", "duration"), "video_id", ", not a render job"),
    "trajectory": RenderKind(Trajectory, ("fps", "duration"), "trajectory_id", " that records no trajectory"),
}


class RenderStore(RunStore):
    """The renders part, on the runs part (an artefact is an individual's): each public method is one
    transaction (or one read)."""

    def request_render(
        self,
        kind: str,
        individual_id: int,
        key: dict[str, Any],
        max_attempts: int,
        retry: bool = False,
    ) -> RenderArtefact:
        """Return an individual's artefact of this kind and key, queueing its render job if new.

        The job is a render job (priority, claimable in finished runs, never holding a run open); what
        it renders is the artefact row that points at it.

        Args:
            kind: "video" or "trajectory" (RENDER_KINDS).
            individual_id: the individual.
            key: the kind's key columns (a video's width, height, fps, duration; a trajectory's fps,
                duration).
            max_attempts: attempts of the render job before it fails for good.
            retry: queue a new render job unless one is pending (after a failure, or a lost file).

        Raises:
            NotFound: no such individual.
        """
        spec = RENDER_KINDS[kind]
        self.get_individual(individual_id)
        now = time.time()
        params = spec.params(individual_id, key)
        with transaction(self.conn):
            row = self._one(f"find_{kind}", **params)
            if row is None:
                artefact_id = self._scalar(f"insert_{kind}", **params, now=now)
            elif retry and row["status"] != RenderStatus.PENDING:
                artefact_id = row["id"]
            else:
                return spec.row.from_row(row)
            job_id = self._scalar(
                "insert_render_job",
                individual_id=individual_id,
                priority=RENDER_PRIORITY,
                max_attempts=max_attempts,
                now=now,
            )
            self._exec(f"requeue_{kind}", **{spec.id: artefact_id}, job_id=job_id, now=now)
            return spec.row.from_row(self._row(f"get_{kind}", **{spec.id: artefact_id}))

    def find_render(self, kind: str, individual_id: int, key: dict[str, Any]) -> RenderArtefact | None:
        """Return an individual's artefact of this kind and key if it was requested; writes nothing."""
        spec = RENDER_KINDS[kind]
        row = self._one(f"find_{kind}", **spec.params(individual_id, key))
        return None if row is None else spec.row.from_row(row)

    def get_render(self, kind: str, artefact_id: int) -> RenderArtefact:
        """Return one artefact of this kind; raise NotFound when there is none."""
        spec = RENDER_KINDS[kind]
        row = self._one(f"get_{kind}", **{spec.id: artefact_id})
        if row is None:
            raise NotFound(f"{kind} {artefact_id} not found")
        return spec.row.from_row(row)

    def finish_render(
        self,
        kind: str,
        job_id: int,
        worker_id: str,
        token: str,
        place: Callable[[RenderArtefact], tuple[Path, dict[str, Any]]],
        fitness: float | None,
    ) -> RenderArtefact:
        """Record an uploaded artefact, if the worker still holds the render job's lease.

        Args:
            kind: "video" or "trajectory" (RENDER_KINDS).
            job_id: the render job.
            worker_id: the uploading worker.
            token: its lease token.
            place: checks the upload, writes it into the cache for this artefact and returns its path
                and the kind's extra columns (a trajectory's frames); called inside the transaction,
                after the lease check, so whatever it raises (a bad upload) writes nothing. It is the
                cache's (server.cache.placer), never the orchestrator's.
            fitness: the fitness the worker's replay gave, or None.

        Raises:
            LeaseLost: the lease moved on (or the job renders no artefact of this kind); nothing was
                written.
            NotFound: no such job.
        """
        spec = RENDER_KINDS[kind]
        now = time.time()
        with transaction(self.conn):
            job = self._held(job_id, worker_id, token)
            row = self._one(f"{kind}_of_job", job_id=job_id)
            if job.kind != JobKind.RENDER or row is None:
                raise LeaseLost(f"job {job_id} is a {job.kind} job{spec.not_this}")
            path, extra = place(spec.row.from_row(row))
            self._exec(
                f"{kind}_ready",
                **{spec.id: row["id"]},
                path=str(path),
                bytes=path.stat().st_size,
                **extra,
                fitness=fitness,
                now=now,
            )
            self._finish_job(job_id, JobStatus.DONE, None, now)
        return self.get_render(kind, row["id"])

    def _record_failure(self, job: Job, reason: str, now: float) -> None:
        if job.kind == JobKind.RENDER:  # the artefact it renders failed with it
            for kind in RENDER_KINDS:
                self._exec(f"{kind}_failed", job_id=job.id, error=reason, now=now)
        super()._record_failure(job, reason, now)
