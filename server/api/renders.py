"""What the video and trajectory routes share: reading a render artefact (200 file / 202 pending /
404 not requested / 409 failed), requesting one (200 ready / 202 queued), and a worker's upload (413
over the size limit, 409 lease moved on, then 422 bytes of the wrong kind)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, Response
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel

from server.api.deps import SettingsDep
from server.cache import BadUpload
from server.settings import ServerSettings
from server.store import Store


@dataclass(frozen=True)
class RenderRoutes:
    """One artefact kind as its routes answer it."""

    kind: str  # the store's kind, and the word error messages open with
    done: str  # "rendered" / "recorded"
    doing: str  # "rendering" / "recording"
    public: type[BaseModel]  # its state as the API shows it (without its data)
    file: Callable[[Any], FileResponse]  # its cached file as the 200 answer

    def state(self, artefact: Any) -> BaseModel:
        """The artefact's public state: the model's fields taken from the row (retry_after_s unset)."""
        fields = self.public.model_fields
        return self.public(**{name: getattr(artefact, name) for name in fields if hasattr(artefact, name)})

    def read(
        self, store: Store, settings: ServerSettings, individual_id: int, key: dict, url: str
    ) -> Response:
        """GET: the file once ready, 202 while pending; 404 (saying how) when never requested or its
        cached file is gone, 409 when it failed for good. Writes nothing."""
        found = store.find_render(self.kind, individual_id, key)
        if found is None or (found.status == "ready" and not cached(found)):
            gone = "its cached file is gone" if found is not None else "it was not requested"
            raise HTTPException(
                404, f"{self.kind}: not {self.done} ({gone}); request it with POST {url} (with the token)"
            )
        if found.status == "failed":
            raise HTTPException(
                409, f"{self.kind}: {self.doing} failed for good: {found.error}; POST {url} to try again"
            )
        return self.answer(found, settings)

    def request(self, store: Store, settings: ServerSettings, individual_id: int, key: dict) -> Response:
        """POST: queue its render job unless one is open or it is ready (a failed one or a lost file is
        rendered again); 200 with its state when ready, else 202."""
        found = store.find_render(self.kind, individual_id, key)
        lost = found is not None and found.status == "ready" and not cached(found)
        retry = found is not None and (found.status == "failed" or lost)
        artefact = store.request_render(self.kind, individual_id, key, settings.max_attempts, retry)
        if artefact.status == "ready":
            return JSONResponse(self.state(artefact).model_dump(), 200)
        return self.answer(artefact, settings)

    def answer(self, artefact: Any, settings: ServerSettings) -> Response:
        """200 with the file when it is ready, else 202 with its state and Retry-After."""
        if artefact.status == "ready" and cached(artefact):
            return self.file(artefact)
        body = self.state(artefact)
        body.retry_after_s = settings.video_retry_after_s
        retry_after = str(max(1, round(settings.video_retry_after_s)))
        return JSONResponse(body.model_dump(), 202, headers={"Retry-After": retry_after})

    def finish(
        self, store: Store, job_id: int, worker_id: str, token: str, place: Callable, fitness: float | None
    ) -> Any:
        """A worker's upload: 409 when its lease moved on (the store's LeaseLost), then 422 when the
        bytes are no artefact of this kind; nothing is written in either case."""
        try:
            return store.finish_render(self.kind, job_id, worker_id, token, place, fitness)
        except BadUpload as exc:
            raise HTTPException(422, str(exc)) from None


def cached(artefact: Any) -> bool:
    """Whether the artefact's cached file is there."""
    return artefact is not None and bool(artefact.path) and Path(artefact.path).is_file()


async def read_upload(request: Request, settings: SettingsDep) -> bytes:
    """Read an uploaded artefact's bytes.

    Raises:
        HTTPException: 413 when it is too large.
    """
    data = await request.body()
    if len(data) > settings.max_video_bytes:
        raise HTTPException(413, f"body: {len(data)} bytes is over the limit {settings.max_video_bytes}")
    return data


UploadBody = Annotated[bytes, Depends(read_upload)]
