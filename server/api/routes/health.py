"""Route for the health check."""

from __future__ import annotations

from fastapi import APIRouter

from server import package_version
from server.api.deps import SettingsDep, StoreDep
from server.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/health")
def health(store: StoreDep, settings: SettingsDep) -> Health:
    """The service is up and its database answers."""
    _, count = store.list_runs(limit=1)
    return Health(version=package_version(), runs=count, token_required=bool(settings.token))
