"""Routes for individuals: one with genome, grid and metrics; its lineage; its scene as VXA; its video."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response
from fastapi.responses import FileResponse, JSONResponse

from server.api.deps import OrchestratorDep, SettingsDep, StoreDep
from server.api.views import individual_public, lineage_node, video_public
from server.schemas import IndividualPublic, LineagePublic
from server.settings import ServerSettings
from server.store import Store, Video

router = APIRouter(prefix="/individuals", tags=["individuals"])


@router.get("/{individual_id}")
def get_individual(individual_id: int, store: StoreDep, orchestrator: OrchestratorDep) -> IndividualPublic:
    """One individual with its genome, decoded material grid, metrics and fitness."""
    ind = store.get_individual(individual_id)
    grid = None
    evo = orchestrator.evo
    if evo.decode_genome is not None:
        cfg = evo.load_run_config(store.get_run(ind.run_id).config)
        grid = evo.decode_genome(cfg, ind.genome).tolist()
    return individual_public(ind, store.stored_parent_ids(ind.id), genome=True, grid=grid)


@router.get("/{individual_id}/lineage")
def get_lineage(individual_id: int, store: StoreDep) -> LineagePublic:
    """The individual and every ancestor back to generation 0, nearest first."""
    nodes = [lineage_node(ind, depth) for ind, depth in store.lineage(individual_id)]
    return LineagePublic(data=nodes, count=len(nodes))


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


_VIDEO_DOC = {
    200: {"content": {"video/mp4": {}}, "description": "the rendered video"},
    202: {"model": None, "description": "queued or rendering; retry after Retry-After seconds"},
    409: {"description": "the individual has no body to render"},
    500: {"description": "rendering failed for good; `retry=true` queues it again"},
}


@router.get("/{individual_id}/video", response_class=FileResponse, responses=_VIDEO_DOC)
def get_video(
    individual_id: int,
    store: StoreDep,
    settings: SettingsDep,
    width: Annotated[int, Query(ge=16, le=3840, multiple_of=2)] = 640,
    height: Annotated[int, Query(ge=16, le=2160, multiple_of=2)] = 480,
    fps: Annotated[float, Query(gt=0, le=120)] = 30.0,
    duration: Annotated[float | None, Query(gt=0, description="simulated s; default the task's")] = None,
    retry: bool = False,
) -> Response:
    """The individual's replay as MP4, rendered by a worker on first request and cached.

    Answers 202 with Retry-After while the render job is queued or running.
    """
    ind = store.get_individual(individual_id)
    if ind.status == "invalid":
        raise HTTPException(409, f"individual {individual_id} is invalid: it has no body to render")
    if width * height > settings.max_video_pixels:
        raise HTTPException(
            422, f"width, height: {width}x{height} is over {settings.max_video_pixels} pixels"
        )
    duration = _video_duration(store, ind.run_id, duration, settings)
    video = store.request_video(individual_id, (width, height), fps, duration, settings.max_attempts, retry)
    if video.status == "ready" and not (video.path and Path(video.path).is_file()):
        video = store.request_video(
            individual_id, (width, height), fps, duration, settings.max_attempts, True
        )
    return _video_answer(video, settings)


def _video_duration(store: Store, run_id: int, duration: float | None, settings: ServerSettings) -> float:
    """The asked duration, or the run's simulated time; refused past the server's limit."""
    if duration is None:
        duration = float(store.get_run(run_id).config.get("task", {}).get("sim_time", 5.0))
    if duration > settings.max_video_s:
        raise HTTPException(422, f"duration: {duration:g} s is over the limit {settings.max_video_s:g} s")
    return duration


def _video_answer(video: Video, settings: ServerSettings) -> Response:
    """200 with the file when it is ready, 202 while pending, 500 when rendering failed."""
    if video.status == "ready" and video.path:
        name = f"individual-{video.individual_id}.mp4"
        return FileResponse(
            video.path, media_type="video/mp4", filename=name, content_disposition_type="inline"
        )
    body = video_public(video)
    if video.status == "failed":
        return JSONResponse(body.model_dump() | {"detail": f"video: rendering failed: {video.error}"}, 500)
    retry_after = settings.video_retry_after_s
    body.retry_after_s = retry_after
    return JSONResponse(body.model_dump(), 202, headers={"Retry-After": str(max(1, round(retry_after)))})
