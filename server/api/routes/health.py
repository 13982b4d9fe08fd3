"""Route for the health check."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import SettingsDep, StoreDep
from server.schemas import Health
from voxevo import __version__

router = APIRouter(tags=["health"])


@router.get("/health")
def health(store: StoreDep, settings: SettingsDep) -> Health:
    """The service is up and its database answers."""
    _, count = store.list_runs(limit=1)
    return Health(version=__version__, runs=count, token_required=bool(settings.token))
