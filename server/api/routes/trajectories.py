"""Routes for replay trajectories (the dashboard's 3D viewer): POST requests one, GET reads it (a worker
uploads it: routes/jobs.py). They work like the video routes (api/renders.py): a render job records it,
the file is cached beside the database, and reading writes nothing. They are routes of the individuals
router, added when this module is imported (server/api/__init__.py does)."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import Depends, HTTPException, Response
from fastapi.responses import FileResponse

from server.api.deps import (
    IndividualId,
    OrchestratorDep,
    SettingsDep,
    StoreDep,
    TokenDep,
)
from server.api.renders import Duration, Fps, RenderRoutes, render_duration
from server.api.routes.individuals import router
from server.evo import RunSettings
from server.schemas import TrajectoryPublic
from server.settings import ServerSettings
from server.store import StoredIndividual
from server.trajectories import estimated_bytes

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

    def checked(self, cfg: RunSettings, ind: StoredIndividual, settings: ServerSettings) -> tuple[float, float]:
        """(fps, duration) within the server's limits, or a 409/422."""
        TRAJECTORY.check_body(ind)
        duration = render_duration(cfg, self.duration, settings)
        cells = cfg.n_cells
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


@router.get("/{individual_id}/trajectory", response_class=FileResponse, responses=TRAJECTORY.get_doc)
def get_trajectory(
    individual_id: IndividualId,
    query: TrajectoryQueryDep,
    store: StoreDep,
    settings: SettingsDep,
    orchestrator: OrchestratorDep,
) -> Response:
    """The individual's replay trajectory (every voxel's position and orientation per frame) once a worker
    has recorded it; reading writes nothing.

    202 with Retry-After while its job is open; 404 (saying how) when it was never requested, or its
    cached file is gone: `POST` the same URL to request it.
    """
    ind = store.get_individual(individual_id)
    fps, duration = query.checked(orchestrator.config_of(store, ind.run_id), ind, settings)
    key = {"fps": fps, "duration": duration}
    return TRAJECTORY.read(store, settings, individual_id, key, _url(individual_id, fps, duration))


@router.post("/{individual_id}/trajectory", dependencies=[TokenDep], responses=TRAJECTORY.post_doc)
def request_trajectory(
    individual_id: IndividualId,
    query: TrajectoryQueryDep,
    store: StoreDep,
    settings: SettingsDep,
    orchestrator: OrchestratorDep,
) -> TrajectoryPublic:
    """Ask for the individual's replay trajectory, for the dashboard's 3D viewer: queues a render job
    unless one is open or the trajectory is recorded (a failed one or a lost file is recorded again).
    202 with Retry-After while it is pending, 200 when it is ready: then GET the same URL."""
    ind = store.get_individual(individual_id)
    fps, duration = query.checked(orchestrator.config_of(store, ind.run_id), ind, settings)
    return TRAJECTORY.request(store, settings, individual_id, {"fps": fps, "duration": duration})
