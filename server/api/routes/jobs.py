"""Routes for workers: claim a batch with a lease, heartbeat, release, report results and failures."""

from __future__ import annotations

import asyncio
import json
import time

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool

from evolution.result import EvalResult
from evolution.status import EvalStatus
from server import trajectories
from server.api.deps import (
    JobId,
    OrchestratorDep,
    SettingsDep,
    StoreDep,
    StrictJsonRoute,
    TokenDep,
    bounded_path_ids,
)
from server.api.renders import UploadBody, UploadDep, upload_doc
from server.api.routes.individuals import VIDEO
from server.api.routes.trajectories import TRAJECTORY
from server.api.views import job_public
from server.errors import responses
from server.schemas import (
    HeartbeatIn,
    HeartbeatOut,
    JobAck,
    JobAnswer,
    JobAnswers,
    JobClaim,
    JobFailureIn,
    JobReport,
    JobReportsIn,
    JobResultIn,
    JobsClaimed,
    ReleaseIn,
    ReleaseOut,
    TrajectoryAck,
    VideoAck,
)
from server.store import LeaseRef
from server.videos import placer

router = APIRouter(
    prefix="/jobs",
    tags=["jobs"],
    route_class=StrictJsonRoute,
    dependencies=[TokenDep, Depends(bounded_path_ids)],
    responses=responses(401, 403, 413, 422, 503),
)

CLAIM_POLL_S = 0.005  # how often a waiting claim looks at the queue signal (memory only)
CLAIM_RECHECK_S = 0.5  # how often it looks at the queue itself (jobs another process queued)

_LOST = responses(404) | {
    409: responses(409)[409] | {"description": "the worker no longer holds this lease; nothing was written"}
}


@router.post("/claim")
async def claim_jobs(
    body: JobClaim, request: Request, store: StoreDep, settings: SettingsDep, orchestrator: OrchestratorDep
) -> JobsClaimed:
    """Lease up to `limit` queued jobs (of one run and kind) to a worker; an empty list when none.

    With `wait_s`, an empty queue holds the request open for up to that long (at most the server's
    max_claim_wait_s) and answers as soon as jobs are queued: a worker hears of a new generation
    at once instead of at its next poll. The wait holds no thread and no database lock.
    """
    request.app.state.storage.refuse_if_full()  # results it leased could not be stored
    limit = min(body.limit, settings.max_claim)
    deadline = time.monotonic() + min(body.wait_s, settings.max_claim_wait_s)
    while True:
        seen = orchestrator.queued.version
        # a waiting worker claims every CLAIM_RECHECK_S at least, a busy one between its jobs
        workers = orchestrator.workers.active(body.worker_id, settings.lease_s)
        token, claimed = await run_in_threadpool(
            store.claim, body.worker_id, limit, settings.lease_s, None, workers
        )
        if claimed or time.monotonic() >= deadline:
            break
        recheck = min(deadline, time.monotonic() + CLAIM_RECHECK_S)
        while orchestrator.queued.version == seen and time.monotonic() < recheck:
            await asyncio.sleep(CLAIM_POLL_S)
        if await request.is_disconnected():  # a worker gone while it waited takes no lease with it
            break
    orchestrator.workers.holds(body.worker_id, [c.job.id for c in claimed])
    configs: dict[str, dict] = {}
    data = [
        job_public(c, token, configs.setdefault(c.config_json, json.loads(c.config_json))) for c in claimed
    ]
    return JobsClaimed(data=data, count=len(data), lease_s=settings.lease_s)


@router.post("/heartbeat")
def heartbeat(
    body: HeartbeatIn, store: StoreDep, settings: SettingsDep, orchestrator: OrchestratorDep
) -> HeartbeatOut:
    """Extend the worker's leases; lists the ones it has lost."""
    refs = [LeaseRef(ref.job_id, ref.lease_token) for ref in body.leases]
    orchestrator.workers.active(body.worker_id, settings.lease_s)  # a busy worker still shares the queue
    held = store.heartbeat(body.worker_id, refs, settings.lease_s)
    orchestrator.workers.holds(body.worker_id, held)
    lost = [ref.job_id for ref in refs if ref.job_id not in set(held)]
    return HeartbeatOut(held=held, lost=lost, lease_s=settings.lease_s)


@router.post("/release")
def release_jobs(body: ReleaseIn, store: StoreDep, orchestrator: OrchestratorDep) -> ReleaseOut:
    """Give held jobs back to the queue unevaluated (a worker shutting down)."""
    refs = [LeaseRef(ref.job_id, ref.lease_token) for ref in body.leases]
    released = store.release(body.worker_id, refs)
    orchestrator.queued.bump()
    return ReleaseOut(released=released)


@router.post("/{job_id}/result", responses=_LOST)
def post_result(job_id: JobId, body: JobResultIn, store: StoreDep, orchestrator: OrchestratorDep) -> JobAck:
    """Record a job's result; 409 when the worker's lease has moved on."""
    result, _ = orchestrator.plausible(store, job_id, body.result())
    job = store.complete(job_id, body.worker_id, body.lease_token, result)
    orchestrator.after_reports(store, [job])
    return JobAck(job_id=job_id, status=store.get_job(job_id).status)


@router.post("/{job_id}/failure", responses=_LOST)
def post_failure(job_id: JobId, body: JobFailureIn, store: StoreDep, orchestrator: OrchestratorDep) -> JobAck:
    """Record a failed attempt: the job is queued again, or fails for good at max_attempts."""
    job = store.fail(job_id, body.worker_id, body.lease_token, body.error)
    orchestrator.queued.bump()  # the job may be queued again
    orchestrator.advance(store, job.run_id)
    return JobAck(job_id=job_id, status=store.get_job(job_id).status)


@router.post("/report")
def post_reports(body: JobReportsIn, store: StoreDep, orchestrator: OrchestratorDep) -> JobAnswers:
    """Record results and failures of several held jobs in one transaction; a lost lease refuses its entry."""
    items, notes = [], {}
    for r in body.reports:
        outcome = _report(r)
        if isinstance(outcome, EvalResult):
            outcome, why = orchestrator.plausible(store, r.job_id, outcome)
            if why is not None:
                notes[r.job_id] = f"stored as diverged: {why}"
        items.append((LeaseRef(r.job_id, r.lease_token), outcome))
    answers = store.report_many(body.worker_id, items)
    if any(isinstance(outcome, str) for _, outcome in items):
        orchestrator.queued.bump()  # failed attempts may be queued again
    orchestrator.after_reports(store, [job for _, _, job in answers if job is not None])
    data = [
        JobAnswer(job_id=job_id, accepted=refusal is None, detail=refusal or notes.get(job_id))
        for job_id, refusal, _ in answers
    ]
    return JobAnswers(data=data, count=len(data))


def _report(r: JobReport) -> EvalResult | str:
    """A result as it is, a failed attempt as its reason."""
    if r.status == EvalStatus.FAILED:
        return r.reason or "evaluation failed"
    return r.result()


@router.post("/{job_id}/video", responses=_LOST, openapi_extra=upload_doc("video/mp4"))
def upload_video(
    job_id: JobId,
    data: UploadBody,
    upload: UploadDep,
    store: StoreDep,
    settings: SettingsDep,
) -> VideoAck:
    """Complete a render job with its MP4 (the raw body); 409 when the worker's lease has moved on."""
    video = VIDEO.finish(store, job_id, upload, placer(settings.videos_path(), data))
    return VideoAck(video_id=video.id, job_id=job_id, bytes=video.bytes or 0, status=video.status)


@router.post("/{job_id}/trajectory", responses=_LOST, openapi_extra=upload_doc("application/octet-stream"))
def upload_trajectory(
    job_id: JobId,
    data: UploadBody,
    upload: UploadDep,
    store: StoreDep,
    settings: SettingsDep,
) -> TrajectoryAck:
    """Complete a render job with its recorded trajectory (the raw body, b'VXTR' + JSON header + float32
    arrays): 409 when the worker no longer holds the lease, then 422 when the body is no trajectory."""
    place = trajectories.placer(settings.videos_path(), data)
    trajectory = TRAJECTORY.finish(store, job_id, upload, place)
    return TrajectoryAck(
        trajectory_id=trajectory.id,
        job_id=job_id,
        bytes=trajectory.bytes or 0,
        frames=trajectory.frames or 0,
        status=trajectory.status,
    )
