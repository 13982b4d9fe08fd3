"""Routes for runs: create from YAML or JSON, list, status and progress, control, best, generations, archive."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from pydantic import ValidationError

from evolution.units import run_unit
from server.api.deps import (
    OrchestratorDep,
    RunId,
    SettingsDep,
    StoreDep,
    StrictJsonRoute,
    TokenDep,
    bounded_path_ids,
)
from server.api.views import archive_public, generation_stats, individual_public, run_public
from server.errors import format_validation, responses
from server.schemas import (
    ID_MAX,
    ArchivePublic,
    BadInput,
    GenerationsPublic,
    IndividualsPublic,
    RunCreate,
    RunPublic,
    RunsPublic,
    decode_utf8,
    parse_json,
)
from server.store import RunStatus

router = APIRouter(
    prefix="/runs",
    tags=["runs"],
    route_class=StrictJsonRoute,
    dependencies=[Depends(bounded_path_ids)],
    responses=responses(422),
)
_WRITE = responses(401, 403, 404, 409, 422)

YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml", "text/plain")

_BODY_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/RunCreate"}},
            "application/yaml": {"schema": {"type": "string", "description": "the run config as YAML"}},
        },
    }
}


async def parse_run_body(request: Request, settings: SettingsDep) -> RunCreate:
    """Read POST /runs's body: a RunCreate JSON object, or the config itself as YAML text.

    The text is the config document; a file name in it is only text (the server opens no file a
    client names: `voxevo submit FILE` reads the file and sends its contents).

    Raises:
        HTTPException: 413 when the body is too large, 415 for another content type, 422 when it is
            not a valid RunCreate.
    """
    raw = await request.body()
    if len(raw) > settings.max_body_bytes:
        raise HTTPException(413, f"body: {len(raw)} bytes is over the limit {settings.max_body_bytes}")
    kind = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    if kind not in YAML_TYPES and kind != "application/json":
        raise HTTPException(415, f"content-type: {kind!r} is not accepted; send JSON or YAML")
    try:
        if kind in YAML_TYPES:
            data = {"config_yaml": decode_utf8(raw), "name": request.query_params.get("name")}
        elif not raw.strip():
            raise BadInput("body: empty; send {\"config\": {...}} or {\"config_yaml\": \"...\"}")
        else:
            data = parse_json(raw)
    except BadInput as exc:
        raise HTTPException(422, str(exc)) from None
    try:
        return RunCreate.model_validate(data)
    except ValidationError as exc:
        raise HTTPException(422, format_validation(exc.errors(), prefix="body")) from None


RunBodyDep = Annotated[RunCreate, Depends(parse_run_body)]


@router.post(
    "",
    status_code=201,
    dependencies=[TokenDep],
    openapi_extra=_BODY_DOC,
    responses=responses(401, 403, 413, 415, 422),
)
def create_run(body: RunBodyDep, store: StoreDep, orchestrator: OrchestratorDep) -> RunPublic:
    """Start a run: validate its config, store generation 0 and queue its evaluations."""
    request = orchestrator.validate(body.config if body.config is not None else body.config_yaml, body.name)
    run_id = orchestrator.create_run(store, request)
    return run_public(store, store.get_run(run_id), with_config=True)


@router.get("")
def list_runs(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=ID_MAX)] = 0,
) -> RunsPublic:
    """List runs, newest first."""
    runs, count = store.list_runs(limit, offset)
    return RunsPublic(data=[run_public(store, run) for run in runs], count=count)


@router.get("/{run_id}", responses=responses(404))
def get_run(run_id: RunId, store: StoreDep) -> RunPublic:
    """A run's status, progress and effective config."""
    return run_public(store, store.get_run(run_id), with_config=True)


def _move(store: StoreDep, run_id: int, status: RunStatus, allowed: tuple[RunStatus, ...], verb: str) -> None:
    """Move a run between statuses, or answer 409 naming its current status."""
    run = store.get_run(run_id)
    if not store.set_run_status(run_id, status, allowed):
        raise HTTPException(409, f"status: run {run_id} is {run.status}; cannot {verb} it")


@router.post("/{run_id}/pause", dependencies=[TokenDep], responses=_WRITE)
def pause_run(run_id: RunId, store: StoreDep) -> RunPublic:
    """Stop handing out this run's jobs; leased ones may still report."""
    _move(store, run_id, RunStatus.PAUSED, (RunStatus.RUNNING,), "pause")
    return run_public(store, store.get_run(run_id))


@router.post("/{run_id}/resume", dependencies=[TokenDep], responses=_WRITE)
def resume_run(run_id: RunId, store: StoreDep, orchestrator: OrchestratorDep) -> RunPublic:
    """Hand out this run's jobs again, and breed a generation that finished while paused."""
    _move(store, run_id, RunStatus.RUNNING, (RunStatus.PAUSED,), "resume")
    orchestrator.advance(store, run_id)
    return run_public(store, store.get_run(run_id))


@router.post("/{run_id}/cancel", dependencies=[TokenDep], responses=_WRITE)
def cancel_run(run_id: RunId, store: StoreDep) -> RunPublic:
    """End the run now; its queued jobs close as failed ('run cancelled')."""
    _move(store, run_id, RunStatus.CANCELLED, (RunStatus.RUNNING, RunStatus.PAUSED), "cancel")
    return run_public(store, store.get_run(run_id))


@router.get("/{run_id}/best", responses=responses(404))
def best_individuals(
    run_id: RunId, store: StoreDep, k: Annotated[int, Query(ge=1, le=1000)] = 5
) -> IndividualsPublic:
    """The k fittest evaluated individuals of the run."""
    found = store.best(run_id, k)
    data = [individual_public(ind, store.stored_parent_ids(ind.id)) for ind in found]
    return IndividualsPublic(data=data, count=len(data))


@router.get("/{run_id}/generations", responses=responses(404))
def generations(run_id: RunId, store: StoreDep) -> GenerationsPublic:
    """Per-generation statistics: best, median, mean, evaluated, invalid, diverged, failed."""
    stats = generation_stats(store.generation_rows(run_id))
    return GenerationsPublic(data=stats, count=len(stats))


@router.get("/{run_id}/archive", responses=responses(404, 409))
def archive(run_id: RunId, store: StoreDep) -> ArchivePublic:
    """The latest MAP-Elites archive of the run: its descriptor axes (names, bins, ranges), the generation
    it was selected in, coverage, QD score, and each filled cell's elite with its fitness, descriptor
    values and voxel counts. 409 for a run of another algorithm (it has no archive)."""
    run = store.get_run(run_id)
    algorithm = run.config.get("algorithm")
    if algorithm != "map_elites":
        raise HTTPException(
            409, f"algorithm: run {run_id} uses {algorithm or 'no named algorithm'}, not map_elites; it has no archive"
        )
    generation, elites = store.archive(run_id)
    return archive_public(run, generation, elites)


@router.get(
    "/{run_id}/fitness.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}} | responses(404),
)
def fitness_plot(run_id: RunId, store: StoreDep) -> Response:
    """The run's best and median fitness per generation, as a PNG plot."""
    from server.plots import fitness_png  # matplotlib loads on the first plot only

    stats = generation_stats(store.generation_rows(run_id))
    run = store.get_run(run_id)
    title = f"run {run_id} {run.name}".strip() + ": fitness per generation"
    png = fitness_png([s.model_dump() for s in stats], title, run_unit(run.config))
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})
