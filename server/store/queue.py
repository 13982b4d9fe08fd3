"""Provides the queue part of the store: jobs, batch claims with leases, heartbeats, reports, expiries (queue.sql)."""

from __future__ import annotations

import json
import secrets
import sqlite3
import time
from collections.abc import Sequence
from dataclasses import dataclass

from evolution.result import EvalResult
from server.db import transaction
from server.store.base import LeaseLost, NotFound, RunCancelled, StoreBase
from server.store.status import JobKind, JobStatus

# What a worker reported for one job: evaluation's own result type (one shape from evaluator to store).
Outcome = EvalResult

# A job fails on expiries alone only when its lease ran out on this many different workers, none of
# which was heard from again (a worker that claims again was alive, and its expiries stop counting):
# evidence that the genome kills the process that evaluates it. Three deaths are still taken for bad
# luck (an OOM killer, a node lost, an operator's kill), as are any number of server outages.
SILENT_WORKERS_TO_FAIL = 5


@dataclass(frozen=True)
class Job:
    """A job row."""

    id: int
    run_id: int
    individual_id: int
    kind: str
    dt_scale: float
    priority: int
    status: str
    attempts: int
    max_attempts: int
    worker_id: str | None
    lease_token: str | None
    lease_until: float | None
    error: str | None
    created_at: float
    updated_at: float
    failures: int = 0  # attempts the evaluation reported as failed (these count to max_attempts)
    expiries: int = 0  # leases that ran out (infrastructure faults, unless many workers died of it)
    cost: float | None = None  # estimated work in voxel-steps (orders the queue); None: not known

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Job:
        """Map a `job` row (extra joined columns are ignored)."""
        return cls(**{k: row[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class ClaimedJob:
    """A leased job with what a worker needs to evaluate it (or, for a render job, to render it)."""

    job: Job
    local_id: int
    genome: dict
    config_json: str
    render: dict | None = None  # render jobs: video_id, width, height, fps, duration, stored_fitness

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ClaimedJob:
        """Map a `claimed_payloads` row."""
        render = None
        if row["kind"] == JobKind.RENDER and row["video_id"] is not None:
            render = {
                "video_id": row["video_id"],
                "width": row["video_width"],
                "height": row["video_height"],
                "fps": row["video_fps"],
                "duration": row["video_duration"],
                "stored_fitness": row["stored_fitness"],
            }
        elif row["kind"] == JobKind.RENDER and row["trajectory_id"] is not None:
            render = {
                "format": "trajectory",
                "trajectory_id": row["trajectory_id"],
                "fps": row["trajectory_fps"],
                "duration": row["trajectory_duration"],
                "stored_fitness": row["stored_fitness"],
            }
        return cls(
            Job.from_row(row), row["local_id"], json.loads(row["genome_json"]), row["config_json"], render
        )


@dataclass(frozen=True)
class LeaseRef:
    """A (job, lease token) pair a worker holds."""

    job_id: int
    lease_token: str


class QueueStore(StoreBase):
    """The queue part: each public method is one transaction.

    A report ends in another part's tables too: what an evaluation found is written by the runs part,
    and what fails with a job that fails for good (its individual, its render artefact) by the runs and
    renders parts, through the two hooks `_record_result` and `_record_failure` that they fill in.
    """

    def _record_result(self, job: Job, worker_id: str, outcome: Outcome, now: float) -> None:
        """Write what an evaluation or re-evaluation job reported (the runs part does)."""
        raise NotImplementedError(f"no part records the result of a {job.kind} job")

    def _record_failure(self, job: Job, reason: str, now: float) -> None:
        """Fail what fails with a job that failed for good (each part above adds its own)."""

    def _queue(
        self,
        run_id: int,
        local_id: int,
        kind: JobKind,
        dt_scale: float,
        priority: int,
        max_attempts: int,
        now: float,
        cost: float | None = None,
    ) -> None:
        """Queue a job for a run's individual (inside the caller's write transaction); `cost`, the
        estimated work in voxel-steps, orders jobs of one priority (the costliest first)."""
        self._exec(
            "insert_job",
            run_id=run_id,
            local_id=local_id,
            kind=kind,
            dt_scale=dt_scale,
            priority=priority,
            cost=cost,
            max_attempts=max_attempts,
            now=now,
        )

    def _cancel_queued(self, run_id: int, now: float) -> None:
        """Close a cancelled run's queued evaluations (inside the caller's write transaction)."""
        self._exec("cancel_queued_jobs", run_id=run_id, now=now)

    def _finish_job(self, job_id: int, status: JobStatus, error: str | None, now: float) -> None:
        self._exec("finish_job", job_id=job_id, status=status, error=error, now=now)

    # -- leases ---------------------------------------------------------------------------------------

    def claim(
        self, worker_id: str, limit: int, lease_s: float, only_run: int | None = None, workers: int = 1
    ) -> tuple[str, list[ClaimedJob]]:
        """Lease up to `limit` queued jobs of one run, kind and dt scale (the costliest first, then
        the oldest); of run `only_run` alone when given (an in-process `voxevo evolve` serves its own run only).

        With `workers` > 1 (workers heard from lately, this one included) a claim takes no more than
        its share of the group's queued work: the jobs, costliest first, while their estimated cost
        stays within the work over `workers` (or, where a cost is unknown, the count over `workers`),
        one job at least. Early claims stay large and a generation's last ones shrink to single
        jobs, so no worker sits on a batch while another idles.

        Returns:
            The lease token and the claimed jobs with their payload data (empty when the queue is).
        """
        now = time.time()
        token = secrets.token_hex(8)
        with transaction(self.conn, concurrent=True):  # PostgreSQL: beside other claims (SKIP LOCKED)
            self._exec("worker_alive", worker_id=worker_id)
            head = self._one("next_claimable", only_run=only_run)
            if head is None:
                return token, []
            group = {"run_id": head["run_id"], "kind": head["kind"], "dt_scale": head["dt_scale"],
                     "suspect": head["suspect"]}
            if head["suspect"]:
                limit = 1
            elif workers > 1 and limit > 1:
                limit = self._share(group, limit, workers)
            self._all(
                "claim_jobs", worker_id=worker_id, lease_token=token, lease_until=now + lease_s, now=now,
                limit=limit, **group,
            )
            rows = self._all("claimed_payloads", lease_token=token)
        return token, [ClaimedJob.from_row(r) for r in rows]

    def _share(self, group: dict, limit: int, workers: int) -> int:
        """How many of a group's queued jobs one of `workers` workers takes (claim)."""
        rows = self._all("claim_share", limit=limit, **group)
        if not rows:
            return 1
        queued, work, known = rows[0]["queued"], rows[0]["work"], rows[0]["known"]
        if known < queued or not work:  # a cost unknown: share the count
            return max(1, min(limit, -(-queued // workers)))
        share, taken, k = work / workers, 0.0, 0
        for row in rows:
            if k and taken + row["cost"] > share:
                break
            taken += row["cost"]
            k += 1
        return k

    def heartbeat(self, worker_id: str, leases: Sequence[LeaseRef], lease_s: float) -> list[int]:
        """Extend the leases this worker still holds.

        Returns:
            The ids of the jobs whose lease was extended, or that this worker already finished under
            this lease (a heartbeat that crossed the report); the others are lost.
        """
        now = time.time()
        held = []
        with transaction(self.conn):
            for ref in leases:
                row = self._one(
                    "extend_lease",
                    job_id=ref.job_id,
                    worker_id=worker_id,
                    lease_token=ref.lease_token,
                    lease_until=now + lease_s,
                    now=now,
                )
                if row is not None or self._finished(ref.job_id, worker_id, ref.lease_token):
                    held.append(ref.job_id)
        return held

    def grant_grace(self, lease_s: float) -> int:
        """After a restart: let every lease run for at least one more lease period from now.

        While the server was down no heartbeat could arrive, so leases that ran out meanwhile say
        nothing about their workers; those still working heartbeat or report within the grace.

        Returns:
            How many leases were extended.
        """
        now = time.time()
        with transaction(self.conn):
            return len(self._all("grace_leases", until=now + lease_s, now=now))

    def release(self, worker_id: str, leases: Sequence[LeaseRef]) -> list[int]:
        """Give held jobs back to the queue without counting the attempt; returns the released ids."""
        now = time.time()
        released = []
        with transaction(self.conn):
            for ref in leases:
                row = self._one(
                    "release_job",
                    job_id=ref.job_id,
                    worker_id=worker_id,
                    lease_token=ref.lease_token,
                    now=now,
                )
                if row is not None:
                    released.append(ref.job_id)
        return released

    def get_job(self, job_id: int) -> Job:
        """Return one job; raise NotFound when there is none."""
        row = self._one("get_job", job_id=job_id)
        if row is None:
            raise NotFound(f"job {job_id} not found")
        return Job.from_row(row)

    def _finished(self, job_id: int, worker_id: str, token: str) -> Job | None:
        """The job, when this worker already finished it under this lease (its report is stored)."""
        row = self._one("finished_lease", job_id=job_id, worker_id=worker_id, lease_token=token)
        return None if row is None else Job.from_row(row)

    def _cancelled(self, job_id: int, worker_id: str, token: str, now: float) -> str | None:
        """Why a report on this job is refused because its run was cancelled, or None.

        The job is closed ('failed', "run cancelled") when this worker still held it. A job this
        worker finished before the cancel is not refused: its result was stored (a repeated report).
        """
        row = self._one("cancelled_run_job", job_id=job_id)
        if row is None:
            return None
        job = Job.from_row(row)
        mine = job.worker_id == worker_id and job.lease_token == token
        if job.status == JobStatus.DONE or not mine and job.status == JobStatus.LEASED:
            return None  # stored already, or another worker's lease: the usual answers apply
        if job.status == JobStatus.LEASED:
            self._finish_job(job.id, JobStatus.FAILED, "run cancelled", now)
        return f"job {job_id}: run {job.run_id} was cancelled; its result is not stored"

    def _held(self, job_id: int, worker_id: str, token: str) -> Job:
        row = self._one("held_job", job_id=job_id, worker_id=worker_id, lease_token=token)
        if row is None:
            if self._one("get_job", job_id=job_id) is None:
                raise NotFound(f"job {job_id} not found")
            raise LeaseLost(f"job {job_id}: worker {worker_id!r} no longer holds this lease")
        return Job.from_row(row)

    # -- reports --------------------------------------------------------------------------------------

    def complete(self, job_id: int, worker_id: str, token: str, outcome: Outcome) -> Job:
        """Record a job's result, if the worker still holds its lease.

        A robustness result is stored unjudged: the orchestrator judges it after the commit
        (Store.unjudged, Store.set_fragile).

        Raises:
            LeaseLost: the lease moved on; nothing was written.
            NotFound: no such job.
            RunCancelled: the job's run was cancelled; the result is not stored (the job is closed).
        """
        with transaction(self.conn):
            refusal = self._cancelled(job_id, worker_id, token, time.time())
            if refusal is None:
                return self._finished(job_id, worker_id, token) or self._complete(
                    job_id, worker_id, token, outcome
                )
        raise RunCancelled(refusal)

    def report_many(
        self, worker_id: str, items: Sequence[tuple[LeaseRef, Outcome | str]]
    ) -> list[tuple[int, str | None, Job | None]]:
        """Record several results (an Outcome) or failed attempts (an error text) in one transaction.

        Each item whose lease is lost, or whose run was cancelled (its job is closed), is refused on
        its own; the others are written. An item this
        worker already reported under the same lease (a report retried after a lost answer) is
        accepted again and written once.

        Returns:
            `(job_id, refusal or None, job or None)` per item, in order.
        """
        answers: list[tuple[int, str | None, Job | None]] = []
        now = time.time()
        with transaction(self.conn):
            for ref, report in items:
                try:
                    refusal = self._cancelled(ref.job_id, worker_id, ref.lease_token, now)
                    if refusal is not None:
                        answers.append((ref.job_id, refusal, None))
                        continue
                    done = self._finished(ref.job_id, worker_id, ref.lease_token)
                    if done is not None:
                        answers.append((ref.job_id, None, done))
                        continue
                    if isinstance(report, Outcome):
                        job = self._complete(ref.job_id, worker_id, ref.lease_token, report)
                    else:
                        job = self._held(ref.job_id, worker_id, ref.lease_token)
                        self._fail_attempt(job, report, now)
                    answers.append((ref.job_id, None, job))
                except (LeaseLost, NotFound) as exc:
                    answers.append((ref.job_id, str(exc), None))
        return answers

    def _complete(self, job_id: int, worker_id: str, token: str, outcome: Outcome) -> Job:
        now = time.time()
        job = self._held(job_id, worker_id, token)
        if job.kind == JobKind.RENDER:  # only an upload completes a render job
            self._fail_attempt(job, "a render job is completed by uploading its video", now)
            return job
        self._record_result(job, worker_id, outcome, now)
        self._finish_job(job_id, JobStatus.DONE, None, now)
        return job

    def fail(self, job_id: int, worker_id: str, token: str, error: str) -> Job:
        """Record a failed attempt: requeue the job, or fail it (and its individual) at max_attempts
        failures that the evaluation reported (expired leases do not count).

        Returns:
            The job as it was before the failure was recorded.

        Raises:
            LeaseLost: the lease moved on; nothing was written.
            NotFound: no such job.
            RunCancelled: the job's run was cancelled; nothing is stored (the job is closed).
        """
        now = time.time()
        with transaction(self.conn):
            refusal = self._cancelled(job_id, worker_id, token, now)
            if refusal is None:
                done = self._finished(job_id, worker_id, token)
                if done is not None:
                    return done
                job = self._held(job_id, worker_id, token)
                self._fail_attempt(job, error, now)
                return job
        raise RunCancelled(refusal)

    def _fail_attempt(self, job: Job, error: str, now: float) -> bool:
        """Count a failure the evaluation reported: requeue the job, or fail it at max_attempts
        failures; returns whether it ended."""
        failures = job.failures + 1
        if failures < job.max_attempts:
            self._exec("requeue_job", job_id=job.id, error=error, now=now)
            return False
        self._exec("count_failure", job_id=job.id)
        self._end_failed(job, f"failed after {failures} failed attempts: {error}", now)
        return True

    def _end_failed(self, job: Job, reason: str, now: float) -> None:
        """Close a job as failed for good; an evaluation's individual (and its waiters) fail with it,
        a render job's artefact too."""
        self._finish_job(job.id, JobStatus.FAILED, reason, now)
        self._record_failure(job, reason, now)

    def requeue_expired(self) -> list[int]:
        """Return expired leases to the queue.

        An expiry is an infrastructure fault (a worker died, the network or the server was away) and
        never counts as a failed attempt. Only when a job's lease ran out on SILENT_WORKERS_TO_FAIL
        different workers, none of which claimed again afterwards, is the genome taken to kill its
        evaluator, and the job fails for good with that reason.

        Returns:
            The ids of runs in which a job ended, so the orchestrator can look at them.
        """
        now = time.time()
        ended = set()
        with transaction(self.conn):
            for row in self._all("expired_jobs", now=now):
                job = Job.from_row(row)
                if self._one("cancelled_run_job", job_id=job.id) is not None:
                    self._finish_job(job.id, JobStatus.FAILED, "run cancelled", now)  # not to be queued again
                    continue
                error = f"lease expired (worker {job.worker_id})"
                self._exec("requeue_expired_job", job_id=job.id, error=error, now=now)
                if job.worker_id is None:
                    continue
                self._exec("record_expiry", job_id=job.id, worker_id=job.worker_id, now=now)
                silent = [r["worker_id"] for r in self._all("silent_workers", job_id=job.id)]
                if len(silent) >= SILENT_WORKERS_TO_FAIL:
                    reason = (
                        f"failed: its lease ran out on {len(silent)} different workers that were never "
                        f"heard from again ({', '.join(silent)}), so the genome is taken to kill the "
                        "process that evaluates it"
                    )
                    self._end_failed(job, reason, now)
                    ended.add(job.run_id)
        return sorted(ended)
