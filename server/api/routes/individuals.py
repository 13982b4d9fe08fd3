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
from server.api.renders import Duration, Fps, RenderRoutes, render_duration
from server.api.views import individual_public, lineage_node
from server.errors import responses
from server.evo import RunSettings
from server.schemas import IndividualPublic, IndividualsPublic, LineagePublic, VideoPublic
from server.settings import ServerSettings
from server.store import StoredIndividual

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
    cfg = orchestrator.config_of(store, ind.run_id)
    body = orchestrator.evo.decode(cfg, ind.genome)
    grid = None if body is None else body.grid.tolist()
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
    cfg = orchestrator.config_of(store, ind.run_id)
    body = orchestrator.evo.decode(cfg, ind.genome)
    scene = None if body is None else orchestrator.evo.build_scene(cfg, body)
    to_vxa = None if scene is None else _scene_to_vxa()
    if scene is None or to_vxa is None:
        raise HTTPException(501, "scene.vxa: VXA export is not available in this installation")
    headers = {"Content-Disposition": f'inline; filename="individual-{ind.id}.vxa"'}
    return Response(to_vxa(scene), media_type="application/xml", headers=headers)


def _scene_to_vxa():
    """engine.vxa.scene_to_vxa, imported only here (pure Python), or None when absent."""
    try:
        module = importlib.import_module("engine.vxa")
    except ImportError:
        return None
    return getattr(module, "scene_to_vxa", None)


VIDEO = RenderRoutes(
    "video",
    "rendered",
    "rendering",
    "render",
    VideoPublic,
    "video/mp4",
    "the rendered video",
    lambda video: {"filename": f"individual-{video.individual_id}.mp4", "content_disposition_type": "inline"},
)


class VideoQuery:
    """The video asked for: size, frame rate and simulated duration."""

    def __init__(
        self,
        width: Annotated[int, Query(ge=16, le=3840, multiple_of=2)] = 640,
        height: Annotated[int, Query(ge=16, le=2160, multiple_of=2)] = 480,
        fps: Fps = 30.0,
        duration: Duration = None,
    ) -> None:
        self.width, self.height, self.fps, self.duration = width, height, fps, duration

    def checked(self, cfg: RunSettings, ind: StoredIndividual, settings: ServerSettings) -> tuple[tuple, float, float]:
        """((width, height), fps, duration): the request within the server's limits, or a 409/422."""
        VIDEO.check_body(ind)
        if self.width * self.height > settings.max_video_pixels:
            raise HTTPException(
                422, f"width, height: {self.width}x{self.height} is over {settings.max_video_pixels} pixels"
            )
        duration = render_duration(cfg, self.duration, settings)
        return (self.width, self.height), self.fps, duration


VideoQueryDep = Annotated[VideoQuery, Depends()]


def _video_key(size: tuple[int, int], fps: float, duration: float) -> dict:
    return {"width": size[0], "height": size[1], "fps": fps, "duration": duration}


@router.get("/{individual_id}/video", response_class=FileResponse, responses=VIDEO.get_doc)
def get_video(
    individual_id: IndividualId,
    query: VideoQueryDep,
    store: StoreDep,
    settings: SettingsDep,
    orchestrator: OrchestratorDep,
) -> Response:
    """The individual's replay as MP4 once a worker has rendered it; reading writes nothing.

    202 with Retry-After while its render job is open; 404 (saying how) when it was never requested,
    or its cached file is gone: `POST` the same URL to request it.
    """
    ind = store.get_individual(individual_id)
    size, fps, duration = query.checked(orchestrator.config_of(store, ind.run_id), ind, settings)
    url = (
        f"/individuals/{individual_id}/video?width={size[0]}&height={size[1]}&fps={fps:g}"
        f"&duration={duration:g}"
    )
    return VIDEO.read(store, settings, individual_id, _video_key(size, fps, duration), url)


@router.post("/{individual_id}/video", dependencies=[TokenDep], responses=VIDEO.post_doc)
def request_video(
    individual_id: IndividualId,
    query: VideoQueryDep,
    store: StoreDep,
    settings: SettingsDep,
    orchestrator: OrchestratorDep,
) -> VideoPublic:
    """Ask for the individual's replay as MP4: queues a render job unless one is open or the video is
    rendered (a failed render or a lost cached file is rendered again). 202 with Retry-After while it
    is pending, 200 when it is ready: then GET the same URL."""
    ind = store.get_individual(individual_id)
    size, fps, duration = query.checked(orchestrator.config_of(store, ind.run_id), ind, settings)
    return VIDEO.request(store, settings, individual_id, _video_key(size, fps, duration))
