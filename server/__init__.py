"""voxevo service: FastAPI app, SQLite store, job queue and run orchestration (never imports engine)."""

DEFAULT_PORT = 8765  # `voxevo serve`'s port (ServerSettings.port) and the commands' default --server


def package_version() -> str:
    """The installed distribution's version (its metadata), or "unknown" in a tree that is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("voxevo")
    except PackageNotFoundError:
        return "unknown"
