"""Routes for replay trajectories (the dashboard's 3D viewer): POST requests one, GET reads it, a worker
uploads it. They work like the video routes: a render job records it, the file is cached beside the
database, and reading writes nothing."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Response
from fastapi.responses import FileResponse

from server.api.deps import (
    IndividualId,
    JobId,
    SettingsDep,
    StoreDep,
    StrictJsonRoute,
    TokenDep,
    bounded_path_ids,
)
from server.api.renders import Duration, Fps, RenderRoutes, UploadBody, UploadDep, render_duration
from server.errors import responses
from server.schemas import TrajectoryAck, TrajectoryPublic
from server.settings import ServerSettings
from server.store import Individual, Store
from server.trajectories import estimated_bytes, placer

individuals = APIRouter(
    prefix="/individuals",
    tags=["individuals"],
    route_class=StrictJsonRoute,
    dependencies=[Depends(bounded_path_ids)],
    responses=responses(404, 422),
)
jobs = APIRouter(
    prefix="/jobs",
    tags=["jobs"],
    route_class=StrictJsonRoute,
    dependencies=[TokenDep, Depends(bounded_path_ids)],
    responses=responses(401, 403, 413, 422),
)

MEDIA_TYPE = "application/vnd.voxevo.trajectory"
TRAJECTORY = RenderRoutes(
    "trajectory",
    "recorded",
    "recording",
    "replay",
    TrajectoryPublic,
    MEDIA_TYPE,
    "b'VXTR', a JSON header, float32 arrays (docs/dashboard.md)",
    # The file for one (individual, fps, duration) never changes once written: browsers may keep it.
    lambda _: {"headers": {"Cache-Control": "private, max-age=3600"}},
)


class TrajectoryQuery:
    """The trajectory asked for: frame rate and simulated duration."""

    def __init__(self, fps: Fps = 30.0, duration: Duration = None) -> None:
        self.fps, self.duration = fps, duration

    def checked(self, store: Store, ind: Individual, settings: ServerSettings) -> tuple[float, float]:
        """(fps, duration) within the server's limits, or a 409/422."""
        TRAJECTORY.check_body(ind)
        config = store.get_run(ind.run_id).config
        duration = render_duration(config, self.duration, settings)
        grid = config.get("grid", {})
        cells = int(grid.get("x", 1)) * int(grid.get("y", 1)) * int(grid.get("z", 1))
        frames = math.floor(duration * self.fps + 1e-6) + 1
        size = estimated_bytes(frames, cells)
        if size > settings.max_video_bytes:
            raise HTTPException(
                422,
                f"fps, duration: {frames} frames of up to {cells} voxels take up to {size:,} bytes, over "
                f"the limit {settings.max_video_bytes:,}; ask for fewer frames",
            )
        return self.fps, duration


TrajectoryQueryDep = Annotated[TrajectoryQuery, Depends()]


def _url(individual_id: int, fps: float, duration: float) -> str:
    return f"/individuals/{individual_id}/trajectory?fps={fps:g}&duration={duration:g}"


@individuals.get("/{individual_id}/trajectory", response_class=FileResponse, responses=TRAJECTORY.get_doc)
def get_trajectory(
    individual_id: IndividualId, query: TrajectoryQueryDep, store: StoreDep, settings: SettingsDep
) -> Response:
    """The individual's replay trajectory (every voxel's position and orientation per frame) once a worker
    has recorded it; reading writes nothing.

    202 with Retry-After while its job is open; 404 (saying how) when it was never requested, or its
    cached file is gone: `POST` the same URL to request it.
    """
    ind = store.get_individual(individual_id)
    fps, duration = query.checked(store, ind, settings)
    key = {"fps": fps, "duration": duration}
    return TRAJECTORY.read(store, settings, individual_id, key, _url(individual_id, fps, duration))


@individuals.post("/{individual_id}/trajectory", dependencies=[TokenDep], responses=TRAJECTORY.post_doc)
def request_trajectory(
    individual_id: IndividualId, query: TrajectoryQueryDep, store: StoreDep, settings: SettingsDep
) -> TrajectoryPublic:
    """Ask for the individual's replay trajectory, for the dashboard's 3D viewer: queues a render job
    unless one is open or the trajectory is recorded (a failed one or a lost file is recorded again).
    202 with Retry-After while it is pending, 200 when it is ready: then GET the same URL."""
    ind = store.get_individual(individual_id)
    fps, duration = query.checked(store, ind, settings)
    return TRAJECTORY.request(store, settings, individual_id, {"fps": fps, "duration": duration})


_UPLOAD_DOC = {
    "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
    "required": True,
}
_LOST = responses(404) | {
    409: responses(409)[409] | {"description": "the worker no longer holds this lease; nothing was written"}
}


@jobs.post("/{job_id}/trajectory", responses=_LOST, openapi_extra={"requestBody": _UPLOAD_DOC})
def upload_trajectory(
    job_id: JobId,
    data: UploadBody,
    upload: UploadDep,
    store: StoreDep,
    settings: SettingsDep,
) -> TrajectoryAck:
    """Complete a render job with its recorded trajectory (the raw body, b'VXTR' + JSON header + float32
    arrays): 409 when the worker no longer holds the lease, then 422 when the body is no trajectory."""
    place = placer(settings.videos_path(), data)
    trajectory = TRAJECTORY.finish(store, job_id, upload, place)
    return TrajectoryAck(
        trajectory_id=trajectory.id,
        job_id=job_id,
        bytes=trajectory.bytes or 0,
        frames=trajectory.frames or 0,
        status=trajectory.status,
    )
