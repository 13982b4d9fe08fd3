"""Routes for the workers this server process hears from: GET /workers, read from the orchestrator's
WorkerRegistry (claims and heartbeats note them; nothing here writes)."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import OrchestratorDep, SettingsDep
from server.schemas import WorkerPublic, WorkersPublic

router = APIRouter(prefix="/workers", tags=["workers"])

MAX_LISTED = 100  # workers listed at most (most recently heard first); `count` says how many in all


@router.get("")
def list_workers(orchestrator: OrchestratorDep, settings: SettingsDep) -> WorkersPublic:
    """The workers connected to this server process: those heard from (a claim or a heartbeat) within
    the lease time, most recently heard first, with the jobs each held then. A worker that stops stays
    listed until the lease time has passed since its last word. Another server process on the same
    database hears from its own workers only."""
    seen, count = orchestrator.workers.snapshot(settings.lease_s, MAX_LISTED)
    data = [
        WorkerPublic(worker_id=w.worker_id, seen_s=w.seen_s, connected_s=w.connected_s, job_ids=list(w.job_ids))
        for w in seen
    ]
    return WorkersPublic(data=data, count=count, within_s=settings.lease_s)
