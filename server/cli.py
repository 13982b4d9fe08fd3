"""Registers the service commands: serve, submit, status, best, up and bench-queue."""

from __future__ import annotations

import argparse
import os
import sqlite3
import sys
from pathlib import Path

DEFAULT_SERVER = "http://127.0.0.1:8765"


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add the service's subcommands to the `voxevo` parser."""
    _add_serve(subparsers)
    _add_submit(subparsers)
    _add_status(subparsers)
    _add_best(subparsers)
    _add_up(subparsers)
    _add_bench(subparsers)


def _server_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--server",
        default=os.environ.get("VOXEVO_SERVER", DEFAULT_SERVER),
        help=f"server URL (default $VOXEVO_SERVER or {DEFAULT_SERVER})",
    )
    p.add_argument(
        "--token", default=os.environ.get("VOXEVO_TOKEN"), help="bearer token (default $VOXEVO_TOKEN)"
    )


def _add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the service (REST API, job queue, orchestration)")
    p.add_argument("--db", type=Path, help="SQLite file (default $VOXEVO_DB or runs/voxevo.sqlite)")
    p.add_argument("--host", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8765)")
    p.add_argument("--token", help="require this bearer token from workers and for every write")
    p.add_argument("--lease-s", type=float, help="job lease length in seconds (default 60)")
    p.add_argument(
        "--insecure-public", action="store_true", help="allow binding a non-loopback address without a token"
    )
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app
    from server.db import check_database_file
    from server.settings import ServerSettings
    from voxevo.cli import CliError

    overrides = {
        k: v
        for k, v in {
            "db": args.db,
            "host": args.host,
            "port": args.port,
            "token": args.token,
            "lease_s": args.lease_s,
        }.items()
        if v is not None
    }
    if args.insecure_public:
        overrides["insecure_public"] = True
    settings = _settings(ServerSettings, overrides)
    try:
        settings.check_bind()
        check_database_file(settings.db)  # DatabaseFileError is a ValueError
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        app = create_app(settings)
    except (sqlite3.Error, OSError) as exc:
        raise CliError(f"{settings.db}: cannot open the database ({exc})") from None
    print(
        f"voxevo serve: http://{settings.host}:{settings.port}  (db {settings.db}, docs at /docs)",
        file=sys.stderr,
    )
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning")
    return 0


# Where each setting comes from, for messages: the serve option, else its environment variable.
_SERVE_OPTIONS = {"db": "--db", "host": "--host", "port": "--port", "token": "--token",
                  "lease_s": "--lease-s"}


def _settings(settings_cls, overrides: dict):
    """ServerSettings from the options and VOXEVO_* variables; a bad value is one CliError line
    naming the option (or variable), the value and what is wrong."""
    from pydantic import ValidationError

    from voxevo.cli import CliError

    try:
        return settings_cls(**overrides)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            field = str(err["loc"][0]) if err["loc"] else ""
            name = _SERVE_OPTIONS[field] if field in overrides and field in _SERVE_OPTIONS else \
                f"VOXEVO_{field.upper()}"
            lines.append(f"{name} {err.get('input')!r}: {err['msg']}")
        raise CliError("; ".join(lines)) from None


def _add_submit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("submit", help="start a run on a server from a YAML config")
    p.add_argument("config", type=Path, help="run config (YAML)")
    p.add_argument("--name", help="run name (default: the config's name)")
    _server_args(p)
    p.set_defaults(func=_submit)


def _client(args: argparse.Namespace):
    from worker.client import ServiceClient

    return ServiceClient(args.server, args.token)


def _submit(args: argparse.Namespace) -> int:
    from evolution.yamlsafe import YamlInputError, parse_yaml, read_yaml_text
    from voxevo.cli import CliError
    from worker.client import ServiceError

    try:  # read and parsed here, so a file the server could not take fails with its name and line
        text = read_yaml_text(args.config)
        data = parse_yaml(text, str(args.config))
    except YamlInputError as exc:
        raise CliError(str(exc)) from None
    if data is not None and not isinstance(data, dict):
        raise CliError(f"{args.config}: a run config must be a mapping, got {type(data).__name__}")
    try:
        run = _client(args).submit(text, args.name)
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    print(f"run {run['id']} submitted: {args.server}/runs/{run['id']}")
    return 0


def _add_status(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status", help="show a run's status and progress")
    p.add_argument("run", type=int, help="run id")
    _server_args(p)
    p.set_defaults(func=_status)


def _status(args: argparse.Namespace) -> int:
    from server.local import progress_line
    from voxevo.cli import CliError
    from worker.client import ServiceError

    try:
        run = _client(args).run(args.run)
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    from evolution.tasks import fitness_text, run_unit

    print(
        f"run {run['id']} {run['name']!r}: {run['status']}" + (f" ({run['error']})" if run["error"] else "")
    )
    print(progress_line(run))
    p = run["progress"]
    if p["best_fitness"] is not None:
        print(f"best fitness {fitness_text(p['best_fitness'], run_unit(run.get('config')), 6)}, "
              f"individual {p['best_individual_id']}")
    if run.get("warning"):
        print(f"warning: {run['warning']}")
    return 0


def _add_best(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("best", help="list a run's best individuals")
    p.add_argument("run", type=int, help="run id")
    p.add_argument("-k", type=int, default=5, help="how many (default 5)")
    _server_args(p)
    p.set_defaults(func=_best)


def _best(args: argparse.Namespace) -> int:
    from server.local import best_table
    from voxevo.cli import CliError
    from worker.client import ServiceError

    from evolution.tasks import run_unit

    client = _client(args)
    try:
        unit = run_unit(client.run(args.run).get("config"))
        print(f"fitness in {unit}")
        print(best_table(client, args.run, args.k))
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    return 0


def _add_up(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="the main job: evolve locally (server, workers, progress, best designs)",
                       description="Evolve one run on this machine: a local server on a SQLite file, one "
                       "worker per core, a progress line, then the best designs and their URLs.")
    p.add_argument("config", nargs="?", type=Path, help="run config (default: the quickstart config)")
    p.add_argument(
        "--db", type=Path, default=Path("runs/voxevo.sqlite"), help="SQLite file (default %(default)s)"
    )
    p.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)"
    )
    p.add_argument("--batch", type=int, default=4, help="jobs per claim (default %(default)s)")
    p.add_argument("-k", type=int, default=5, help="best designs to print (default %(default)s)")
    p.add_argument(
        "--serve", action="store_true",
        help="after the run, keep the server, the dashboard and the workers up until Ctrl-C",
    )
    p.add_argument("--fake-eval", type=float, default=None, metavar="S", help=argparse.SUPPRESS)
    p.set_defaults(func=_up)


def _up(args: argparse.Namespace) -> int:
    from server.local import run_up

    return run_up(args.config, args.db, args.workers, args.batch, args.k, args.fake_eval, serve=args.serve)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench-queue", help="measure job-queue throughput with no-op evaluations")
    p.add_argument("--jobs", type=int, default=4000, help="jobs per phase (default %(default)s)")
    p.add_argument("--clients", type=int, default=8, help="concurrent clients (default %(default)s)")
    p.add_argument(
        "--batch", type=int, default=16, help="jobs per claim and per report (default %(default)s)"
    )
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from server.bench import main as bench_main

    return bench_main(["--jobs", str(args.jobs), "--clients", str(args.clients), "--batch", str(args.batch)])
