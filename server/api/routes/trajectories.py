"""Routes for replay trajectories (the dashboard's 3D viewer): POST requests one, GET reads it, a worker
uploads it. They work like the video routes: a render job records it, the file is cached beside the
database, and reading writes nothing."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Response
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
from server.api.renders import RenderRoutes, UploadBody
from server.errors import responses
from server.schemas import ErrorOut, TrajectoryAck, TrajectoryPublic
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
_BINARY = {"content": {MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}}}}
_PENDING = {"model": TrajectoryPublic, "description": "queued or recording; retry after Retry-After seconds"}
_GET_DOC = {
    200: _BINARY | {"description": "b'VXTR', a JSON header, float32 arrays (docs/dashboard.md)"},
    202: _PENDING,
    404: {"model": ErrorOut, "description": "no such individual, or this trajectory was not recorded: "
          "POST the same URL (with the token) to request it"},
    409: {"model": ErrorOut, "description": "nothing to replay (an invalid body), or recording failed "
          "for good: POST the same URL to try again"},
}
_POST_DOC = {
    200: {"model": TrajectoryPublic, "description": "already recorded: GET the same URL"},
    202: _PENDING,
} | responses(401, 403, 404, 409, 422)


class TrajectoryQuery:
    """The trajectory asked for: frame rate and simulated duration."""

    def __init__(
        self,
        fps: Annotated[float, Query(gt=0, le=120, allow_inf_nan=False)] = 30.0,
        duration: Annotated[
            float | None, Query(gt=0, allow_inf_nan=False, description="simulated s; default the task's")
        ] = None,
    ) -> None:
        self.fps, self.duration = fps, duration

    def checked(self, store: Store, ind: Individual, settings: ServerSettings) -> tuple[float, float]:
        """(fps, duration) within the server's limits, or a 409/422."""
        if ind.status == "invalid":
            raise HTTPException(409, f"individual {ind.id} is invalid: it has no body to replay")
        config = store.get_run(ind.run_id).config
        duration = self.duration
        if duration is None:
            duration = float(config.get("task", {}).get("sim_time", 5.0))
        if duration > settings.max_video_s:
            raise HTTPException(422, f"duration: {duration:g} s is over the limit {settings.max_video_s:g} s")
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


TRAJECTORY = RenderRoutes(
    "trajectory",
    "recorded",
    "recording",
    TrajectoryPublic,
    # The file for one (individual, fps, duration) never changes once written: browsers may keep it.
    lambda trajectory: FileResponse(
        trajectory.path, media_type=MEDIA_TYPE, headers={"Cache-Control": "private, max-age=3600"}
    ),
)


@individuals.get(
    "/{individual_id}/trajectory", response_class=FileResponse, responses=_GET_DOC
)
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


@individuals.post("/{individual_id}/trajectory", dependencies=[TokenDep], responses=_POST_DOC)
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
    store: StoreDep,
    settings: SettingsDep,
    worker_id: Annotated[str, Query(min_length=1, max_length=200)],
    lease_token: Annotated[str, Query(min_length=1, max_length=64)],
    fitness: Annotated[
        float | None, Query(allow_inf_nan=False, description="the fitness the replay gave")
    ] = None,
) -> TrajectoryAck:
    """Complete a render job with its recorded trajectory (the raw body, b'VXTR' + JSON header + float32
    arrays): 409 when the worker no longer holds the lease, then 422 when the body is no trajectory."""
    place = placer(settings.videos_path(), data)
    trajectory = TRAJECTORY.finish(store, job_id, worker_id, lease_token, place, fitness)
    return TrajectoryAck(
        trajectory_id=trajectory.id,
        job_id=job_id,
        bytes=trajectory.bytes or 0,
        frames=trajectory.frames or 0,
        status=trajectory.status,
    )
