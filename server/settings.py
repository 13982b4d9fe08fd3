"""Provides ServerSettings, read from VOXEVO_* environment variables and the `serve` command line."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Annotated

from pydantic import Field, PositiveInt, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from server import DEFAULT_PORT, pg

LOOPBACK_NAMES = ("localhost",)
# Durations: finite, > 0, and at most a day (a lease that long already parks a dead worker's jobs).
Seconds = Annotated[float, Field(gt=0, le=86_400, allow_inf_nan=False)]


class ServerSettings(BaseSettings):
    """How the service runs: database, bind address, token, leases and request limits."""

    model_config = SettingsConfigDict(env_prefix="VOXEVO_", extra="ignore")

    db: Path = Path("runs/voxevo.sqlite")  # the SQLite file (and, with a PostgreSQL store, where videos go)
    # A PostgreSQL store instead of the SQLite file: a postgresql:// URL, given as `db` (--db,
    # VOXEVO_DB) or here (VOXEVO_DATABASE_URL); see docs/scale.md.
    database_url: str | None = None
    host: str = "127.0.0.1"
    port: int = Field(DEFAULT_PORT, ge=0, le=65535)
    token: str | None = None
    insecure_public: bool = False  # allow a non-loopback bind without a token
    lease_s: Seconds = 60.0  # how long a claimed job stays leased without a heartbeat
    max_attempts: PositiveInt = 3  # attempts before a job (and its individual) fails for good
    sweep_s: Seconds = 1.0  # how often expired leases are requeued
    max_claim: PositiveInt = 256  # jobs per claim at most
    max_claim_wait_s: float = Field(10.0, ge=0, le=60)  # longest a claim waits for a job (JobClaim.wait_s)
    header_timeout_s: Seconds = 10.0  # a request head not complete by then is answered 408 (server.serving)
    # A full disk (or a database at max_db_mb) answers writes 503 with this Retry-After (whole seconds).
    full_retry_after_s: Annotated[int, Field(ge=1, le=3600)] = 5
    max_db_mb: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None  # the database's size limit
    # Request limits: a refused request writes nothing.
    max_body_bytes: PositiveInt = 256 * 1024
    max_population: PositiveInt = 10_000
    max_generations: PositiveInt = 100_000
    max_grid_axis: PositiveInt = 64  # lattice cells along any axis
    max_grid_cells: PositiveInt = 32 * 32 * 32  # cells of the bounding lattice (the largest body)
    evolution: str = "evolution"  # the evolution module; tests and the benchmark use tiny stand-ins
    # Videos: rendered by workers on request, cached in `video_dir` (default: beside the database).
    video_dir: Path | None = None
    max_video_bytes: PositiveInt = 64 * 1024 * 1024  # largest upload of a rendered video
    max_video_pixels: PositiveInt = 1920 * 1080
    max_video_s: Seconds = 60.0  # simulated seconds of one video
    video_retry_after_s: Seconds = 2.0  # what a 202 tells the client to wait

    @model_validator(mode="before")
    @classmethod
    def _url_as_db(cls, data: object) -> object:
        """A `db` that is a postgresql:// URL names the PostgreSQL store (a Path would mangle it)."""
        if isinstance(data, dict) and pg.is_url(data.get("db")):
            data = {k: v for k, v in data.items() if k != "db"} | {"database_url": data["db"]}
        return data

    @field_validator("database_url")
    @classmethod
    def _postgresql_url(cls, url: str | None) -> str | None:
        if url is not None and not pg.is_url(url):
            raise ValueError("must be a postgresql:// (or postgres://) URL, e.g. postgresql://user@host/dbname")
        return url

    @property
    def database(self) -> Path | str:
        """What the store opens: the PostgreSQL URL when one is set, else the SQLite file."""
        return self.database_url or self.db

    def database_name(self) -> str:
        """The database as messages name it (a URL without its password)."""
        return pg.redact(self.database_url) if self.database_url else str(self.db)

    def videos_path(self) -> Path:
        """The folder of cached videos: `video_dir`, or `<db stem>-videos` beside the database."""
        return self.video_dir or self.db.parent / f"{self.db.stem}-videos"

    def check_bind(self) -> None:
        """Refuse a non-loopback bind without a token unless `insecure_public` is set.

        Raises:
            ValueError: the bind would expose an unauthenticated service.
        """
        if self.token or self.insecure_public or is_loopback(self.host):
            return
        raise ValueError(
            f"host {self.host!r} is not a loopback address: set a token (--token / VOXEVO_TOKEN) "
            "or pass --insecure-public"
        )


def is_loopback(host: str) -> bool:
    """Whether `host` names only this machine."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
