"""Routes for individuals: one with genome, grid and metrics; its lineage; its scene as VXA."""

from __future__ import annotations

import importlib

from fastapi import APIRouter, HTTPException, Response

from server.api.deps import OrchestratorDep, StoreDep
from server.api.views import individual_public, lineage_node
from server.schemas import IndividualPublic, LineagePublic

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
