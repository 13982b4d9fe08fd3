"""Provides api_router, which gathers the resource routers."""

from fastapi import APIRouter

# trajectories adds its routes to individuals.router when imported (jobs imports it too).
from server.api.routes import health, individuals, jobs, runs, trajectories, workers  # noqa: F401

api_router = APIRouter()
api_router.include_router(health.router)
api_router.include_router(runs.router)
api_router.include_router(individuals.router)
api_router.include_router(jobs.router)
api_router.include_router(workers.router)

__all__ = ["api_router"]
