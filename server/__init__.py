"""voxevo service: FastAPI app, SQLite store, job queue and run orchestration (never imports engine)."""
