"""Routes for individuals: one with genome, grid and metrics; its lineage; its scene as VXA; its video."""

from __future__ import annotations

import importlib
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Response
from fastapi.responses import FileResponse

from server.api.deps import (
    IndividualId,
    OrchestratorDep,
    SettingsDep,
    StoreDep,
    StrictJsonRoute,
    TokenDep,
    bounded_path_ids,
)
from server.api.renders import RenderRoutes
from server.api.views import individual_public, lineage_node
from server.errors import responses
from server.schemas import ErrorOut, IndividualPublic, IndividualsPublic, LineagePublic, VideoPublic
from server.settings import ServerSettings
from server.store import Individual, Store

router = APIRouter(
    prefix="/individuals",
    tags=["individuals"],
    route_class=StrictJsonRoute,
    dependencies=[Depends(bounded_path_ids)],
    responses=responses(404, 422),
)


@router.get("/{individual_id}")
def get_individual(
    individual_id: IndividualId, store: StoreDep, orchestrator: OrchestratorDep
) -> IndividualPublic:
    """One individual with its genome, decoded material grid, metrics and fitness."""
    ind = store.get_individual(individual_id)
    grid = None
    evo = orchestrator.evo
    if evo.decode_genome is not None:
        cfg = evo.load_run_config(store.get_run(ind.run_id).config)
        grid = evo.decode_genome(cfg, ind.genome).tolist()
    return individual_public(ind, store.stored_parent_ids(ind.id), genome=True, grid=grid)


@router.get("/{individual_id}/lineage")
def get_lineage(individual_id: IndividualId, store: StoreDep) -> LineagePublic:
    """The individual and every ancestor back to generation 0, nearest first."""
    nodes = [lineage_node(ind, depth) for ind, depth in store.lineage(individual_id)]
    return LineagePublic(data=nodes, count=len(nodes))


@router.get("/{individual_id}/children")
def get_children(
    individual_id: IndividualId, store: StoreDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> IndividualsPublic:
    """The individuals bred from this one (it is one of their parents), oldest first."""
    data = [individual_public(c, store.stored_parent_ids(c.id)) for c in store.children(individual_id, limit)]
    return IndividualsPublic(data=data, count=len(data))


@router.get(
    "/{individual_id}/scene.vxa",
    response_class=Response,
    responses={200: {"content": {"application/xml": {}}}, 501: {"description": "VXA export unavailable"}},
)
def get_scene_vxa(individual_id: int, store: StoreDep, orchestrator: OrchestratorDep) -> Response:
    """The individual's scene (body in the task's environment) as a VXA document."""
    ind = store.get_individual(individual_id)
    evo = orchestrator.evo
    build_scene = evo.build_scene() if evo.decode is not None else None
    to_vxa = _scene_to_vxa() if build_scene is not None else None
    if to_vxa is None or build_scene is None or evo.decode is None:
        raise HTTPException(501, "scene.vxa: VXA export is not available in this installation")
    cfg = evo.load_run_config(store.get_run(ind.run_id).config)
    body = evo.decode(cfg, ind.genome)
    scene = build_scene(cfg, body.grid, body.phase)
    headers = {"Content-Disposition": f'inline; filename="individual-{ind.id}.vxa"'}
    return Response(to_vxa(scene), media_type="application/xml", headers=headers)


def _scene_to_vxa():
    """engine.vxa.scene_to_vxa, imported only here (pure Python), or None when absent."""
    try:
        module = importlib.import_module("engine.vxa")
    except ImportError:
        return None
    return getattr(module, "scene_to_vxa", None)


_MP4 = {"content": {"video/mp4": {"schema": {"type": "string", "format": "binary"}}}}
_PENDING = {"model": VideoPublic, "description": "queued or rendering; retry after Retry-After seconds"}
_GET_VIDEO_DOC = {
    200: _MP4 | {"description": "the rendered video"},
    202: _PENDING,
    404: {"model": ErrorOut, "description": "no such individual, or this video was not rendered: "
          "POST the same URL (with the token) to request it"},
    409: {"model": ErrorOut, "description": "nothing to render (an invalid body), or rendering failed "
          "for good: POST the same URL to try again"},
}
_POST_VIDEO_DOC = {
    200: {"model": VideoPublic, "description": "already rendered: GET the same URL"},
    202: _PENDING,
} | responses(401, 403, 404, 409, 422)


class VideoQuery:
    """The video asked for: size, frame rate and simulated duration."""

    def __init__(
        self,
        width: Annotated[int, Query(ge=16, le=3840, multiple_of=2)] = 640,
        height: Annotated[int, Query(ge=16, le=2160, multiple_of=2)] = 480,
        fps: Annotated[float, Query(gt=0, le=120, allow_inf_nan=False)] = 30.0,
        duration: Annotated[
            float | None, Query(gt=0, allow_inf_nan=False, description="simulated s; default the task's")
        ] = None,
    ) -> None:
        self.width, self.height, self.fps, self.duration = width, height, fps, duration

    def checked(self, store: Store, ind: Individual, settings: ServerSettings) -> tuple[tuple, float, float]:
        """((width, height), fps, duration): the request within the server's limits, or a 409/422."""
        if ind.status == "invalid":
            raise HTTPException(409, f"individual {ind.id} is invalid: it has no body to render")
        if self.width * self.height > settings.max_video_pixels:
            raise HTTPException(
                422, f"width, height: {self.width}x{self.height} is over {settings.max_video_pixels} pixels"
            )
        duration = _video_duration(store, ind.run_id, self.duration, settings)
        return (self.width, self.height), self.fps, duration


VideoQueryDep = Annotated[VideoQuery, Depends()]


VIDEO = RenderRoutes(
    "video",
    "rendered",
    "rendering",
    VideoPublic,
    lambda video: FileResponse(
        video.path,
        media_type="video/mp4",
        filename=f"individual-{video.individual_id}.mp4",
        content_disposition_type="inline",
    ),
)


def _video_key(size: tuple[int, int], fps: float, duration: float) -> dict:
    return {"width": size[0], "height": size[1], "fps": fps, "duration": duration}


@router.get("/{individual_id}/video", response_class=FileResponse, responses=_GET_VIDEO_DOC)
def get_video(
    individual_id: IndividualId, query: VideoQueryDep, store: StoreDep, settings: SettingsDep
) -> Response:
    """The individual's replay as MP4 once a worker has rendered it; reading writes nothing.

    202 with Retry-After while its render job is open; 404 (saying how) when it was never requested,
    or its cached file is gone: `POST` the same URL to request it.
    """
    ind = store.get_individual(individual_id)
    size, fps, duration = query.checked(store, ind, settings)
    url = (
        f"/individuals/{individual_id}/video?width={size[0]}&height={size[1]}&fps={fps:g}"
        f"&duration={duration:g}"
    )
    return VIDEO.read(store, settings, individual_id, _video_key(size, fps, duration), url)


@router.post("/{individual_id}/video", dependencies=[TokenDep], responses=_POST_VIDEO_DOC)
def request_video(
    individual_id: IndividualId, query: VideoQueryDep, store: StoreDep, settings: SettingsDep
) -> VideoPublic:
    """Ask for the individual's replay as MP4: queues a render job unless one is open or the video is
    rendered (a failed render or a lost cached file is rendered again). 202 with Retry-After while it
    is pending, 200 when it is ready: then GET the same URL."""
    ind = store.get_individual(individual_id)
    size, fps, duration = query.checked(store, ind, settings)
    return VIDEO.request(store, settings, individual_id, _video_key(size, fps, duration))


def _video_duration(store: Store, run_id: int, duration: float | None, settings: ServerSettings) -> float:
    """The asked duration, or the run's simulated time; refused past the server's limit."""
    if duration is None:
        duration = float(store.get_run(run_id).config.get("task", {}).get("sim_time", 5.0))
    if duration > settings.max_video_s:
        raise HTTPException(422, f"duration: {duration:g} s is over the limit {settings.max_video_s:g} s")
    return duration
