"""What the video and trajectory routes share: reading a render artefact (200 file / 202 pending /
404 not requested / 409 failed), requesting one (200 ready / 202 queued), their documented answers,
and a worker's upload (413 over the size limit, 409 lease moved on, then 422 bytes of the wrong kind)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel

from evolution.status import EvalStatus
from server.api.deps import SettingsDep
from server.cache import BadUpload
from server.errors import responses
from server.evo import RunSettings
from server.schemas import ErrorOut
from server.settings import ServerSettings
from server.store import RenderArtefact, RenderStatus, Store, StoredIndividual

Fps = Annotated[float, Query(gt=0, le=120, allow_inf_nan=False)]
Duration = Annotated[
    float | None, Query(gt=0, allow_inf_nan=False, description="simulated s; default the task's")
]


@dataclass(frozen=True)
class RenderRoutes:
    """One artefact kind as its routes answer it."""

    kind: str  # the store's kind, and the word error messages open with
    done: str  # "rendered" / "recorded"
    doing: str  # "rendering" / "recording"
    verb: str  # what an invalid body has nothing to: "render" / "replay"
    public: type[BaseModel]  # its state as the API shows it (without its data)
    media_type: str  # of its file
    about_file: str  # the documented 200 answer of GET
    file_headers: Callable[[RenderArtefact], dict[str, Any]]  # FileResponse's other arguments

    @property
    def get_doc(self) -> dict[int, dict[str, Any]]:
        """GET's documented answers."""
        binary = {"schema": {"type": "string", "format": "binary"}}
        return {
            200: {"content": {self.media_type: binary}, "description": self.about_file},
            202: self._pending,
            404: {
                "model": ErrorOut,
                "description": f"no such individual, or this {self.kind} was not {self.done}: "
                "POST the same URL (with the token) to request it",
            },
            409: {
                "model": ErrorOut,
                "description": f"nothing to {self.verb} (an invalid body), or {self.doing} failed "
                "for good: POST the same URL to try again",
            },
        }

    @property
    def post_doc(self) -> dict[int, dict[str, Any]]:
        """POST's documented answers."""
        ready = {"model": self.public, "description": f"already {self.done}: GET the same URL"}
        return {200: ready, 202: self._pending} | responses(401, 403, 404, 409, 422)

    @property
    def _pending(self) -> dict[str, Any]:
        return {
            "model": self.public,
            "description": f"queued or {self.doing}; retry after Retry-After seconds",
        }

    def check_body(self, ind: StoredIndividual) -> None:
        """409 when the individual is invalid: it has no body to render."""
        if ind.status == EvalStatus.INVALID:
            raise HTTPException(409, f"individual {ind.id} is invalid: it has no body to {self.verb}")

    def state(self, artefact: RenderArtefact) -> BaseModel:
        """The artefact's public state: the model's fields taken from the row (retry_after_s unset)."""
        fields = self.public.model_fields
        return self.public(**{name: getattr(artefact, name) for name in fields if hasattr(artefact, name)})

    def read(
        self, store: Store, settings: ServerSettings, individual_id: int, key: dict, url: str
    ) -> Response:
        """GET: the file once ready, 202 while pending; 404 (saying how) when never requested or its
        cached file is gone, 409 when it failed for good. Writes nothing."""
        found = store.find_render(self.kind, individual_id, key)
        if found is None or (found.status == RenderStatus.READY and not cached(found)):
            gone = "its cached file is gone" if found is not None else "it was not requested"
            raise HTTPException(
                404, f"{self.kind}: not {self.done} ({gone}); request it with POST {url} (with the token)"
            )
        if found.status == RenderStatus.FAILED:
            raise HTTPException(
                409, f"{self.kind}: {self.doing} failed for good: {found.error}; POST {url} to try again"
            )
        return self.answer(found, settings)

    def request(self, store: Store, settings: ServerSettings, individual_id: int, key: dict) -> Response:
        """POST: queue its render job unless one is open or it is ready (a failed one or a lost file is
        rendered again); 200 with its state when ready, else 202."""
        found = store.find_render(self.kind, individual_id, key)
        lost = found is not None and found.status == RenderStatus.READY and not cached(found)
        retry = found is not None and (found.status == RenderStatus.FAILED or lost)
        artefact = store.request_render(self.kind, individual_id, key, settings.max_attempts, retry)
        if artefact.status == RenderStatus.READY:
            return JSONResponse(self.state(artefact).model_dump(), 200)
        return self.answer(artefact, settings)

    def answer(self, artefact: RenderArtefact, settings: ServerSettings) -> Response:
        """200 with the file when it is ready, else 202 with its state and Retry-After."""
        if artefact.status == RenderStatus.READY and cached(artefact):
            return FileResponse(artefact.path, media_type=self.media_type, **self.file_headers(artefact))
        body = self.state(artefact)
        body.retry_after_s = settings.video_retry_after_s
        retry_after = str(max(1, round(settings.video_retry_after_s)))
        return JSONResponse(body.model_dump(), 202, headers={"Retry-After": retry_after})

    def finish(self, store: Store, job_id: int, upload: Upload, place: Callable) -> RenderArtefact:
        """A worker's upload: 409 when its lease moved on (the store's LeaseLost), then 422 when the
        bytes are no artefact of this kind; nothing is written in either case."""
        try:
            return store.finish_render(
                self.kind, job_id, upload.worker_id, upload.lease_token, place, upload.fitness
            )
        except BadUpload as exc:
            raise HTTPException(422, str(exc)) from None


def cached(artefact: RenderArtefact | None) -> bool:
    """Whether the artefact's cached file is there."""
    return artefact is not None and bool(artefact.path) and Path(artefact.path).is_file()


def render_duration(cfg: RunSettings, duration: float | None, settings: ServerSettings) -> float:
    """The asked duration, or the run's simulated time; refused (422) past the server's limit."""
    if duration is None:
        duration = float(cfg.sim_time)
    if duration > settings.max_video_s:
        raise HTTPException(422, f"duration: {duration:g} s is over the limit {settings.max_video_s:g} s")
    return duration


class Upload:
    """Who uploads a render job's artefact (its lease) and the fitness its replay gave."""

    def __init__(
        self,
        worker_id: Annotated[str, Query(min_length=1, max_length=200)],
        lease_token: Annotated[str, Query(min_length=1, max_length=64)],
        fitness: Annotated[
            float | None, Query(allow_inf_nan=False, description="the fitness the replay gave")
        ] = None,
    ) -> None:
        self.worker_id, self.lease_token, self.fitness = worker_id, lease_token, fitness


async def read_upload(request: Request, settings: SettingsDep) -> bytes:
    """Read an uploaded artefact's bytes.

    Raises:
        HTTPException: 413 when it is too large.
    """
    data = await request.body()
    if len(data) > settings.max_video_bytes:
        raise HTTPException(413, f"body: {len(data)} bytes is over the limit {settings.max_video_bytes}")
    return data


def upload_doc(media_type: str) -> dict[str, Any]:
    """An upload route's openapi_extra: a required raw body of this media type."""
    binary = {"schema": {"type": "string", "format": "binary"}}
    return {"requestBody": {"content": {media_type: binary}, "required": True}}


UploadBody = Annotated[bytes, Depends(read_upload)]
UploadDep = Annotated[Upload, Depends()]
