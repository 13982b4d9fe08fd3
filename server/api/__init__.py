"""Provides api_router, which gathers the resource routers."""

from fastapi import APIRouter

from server.api.routes import health, individuals, jobs, runs, trajectories

api_router = APIRouter()
api_router.include_router(health.router)
api_router.include_router(runs.router)
api_router.include_router(individuals.router)
api_router.include_router(jobs.router)
api_router.include_router(trajectories.individuals)
api_router.include_router(trajectories.jobs)

__all__ = ["api_router"]
