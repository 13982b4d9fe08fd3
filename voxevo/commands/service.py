"""Registers the service commands: serve, submit, status and best."""

from __future__ import annotations

import argparse
import sqlite3
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from server import DEFAULT_PORT
from voxevo.commands.common import CliError, client, server_args

if TYPE_CHECKING:
    import uvicorn

    from server.settings import ServerSettings


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add the service's subcommands to the `voxevo` parser."""
    _add_serve(subparsers)
    _add_submit(subparsers)
    _add_status(subparsers)
    _add_best(subparsers)


def db_arg(value: str) -> Path | str:
    """A `--db` value: a postgresql:// URL as given (a Path would fold its `//`), else an SQLite file."""
    from server import pg

    return value if pg.is_url(value) else Path(value)


def _add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the service (REST API, job queue, orchestration)")
    p.add_argument(
        "--db", type=db_arg, metavar="FILE|URL",
        help="the store: an SQLite file, or a postgresql://user@host/dbname URL (docs/scale.md) "
        "(default $VOXEVO_DB or runs/voxevo.sqlite)",
    )
    p.add_argument("--host", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help=f"port (default {DEFAULT_PORT})")
    p.add_argument("--token", help="require this bearer token from workers and for every write")
    p.add_argument("--lease-s", type=float, help="job lease length in seconds (default 60)")
    p.add_argument(
        "--insecure-public", action="store_true", help="allow binding a non-loopback address without a token"
    )
    p.add_argument(
        "--workers", type=int, default=0, metavar="N",
        help="also run N worker processes on this machine, started once the server listens and stopped "
        "with it: they evaluate runs and record the dashboard's replays and videos (default 0: connect "
        "workers with `voxevo worker`)",
    )
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app
    from server.db import DatabaseFileError, check_database_file
    from server.serving import uvicorn_config
    from server.settings import ServerSettings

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
    if not 0 <= args.workers <= MAX_LOCAL_WORKERS:
        raise CliError(f"--workers {args.workers}: must be from 0 to {MAX_LOCAL_WORKERS}")
    settings = _settings(ServerSettings, overrides)
    try:
        settings.check_bind()
        check_database_file(settings.db)  # DatabaseFileError is a ValueError
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        app = create_app(settings)
    except DatabaseFileError as exc:  # e.g. a schema newer than this voxevo's
        raise CliError(str(exc)) from None
    except (sqlite3.Error, OSError) as exc:
        raise CliError(f"{settings.database_name()}: cannot open the database ({exc})") from None
    beside = f"; {args.workers} worker{'s' if args.workers > 1 else ''} beside it" if args.workers else ""
    print(
        f"voxevo serve: http://{settings.host}:{settings.port}  (db {settings.database_name()}, docs at "
        f"/docs{beside})",
        file=sys.stderr,
        flush=True,
    )
    server = uvicorn.Server(uvicorn_config(app, settings.host, settings.port, settings.header_timeout_s))
    if args.workers:
        return _serve_with_workers(server, settings, args.workers)
    server.run()
    return 0 if server.started else STARTUP_FAILURE


STARTUP_FAILURE = 3  # uvicorn's exit code when the server did not start (as uvicorn.run exits)
MAX_LOCAL_WORKERS = 256  # `serve --workers`: a typo's thousand processes would stall the machine
LOCAL_BATCH = 4  # jobs per claim of serve's own workers (`voxevo worker`'s default)


def _serve_with_workers(server: uvicorn.Server, settings: ServerSettings, processes: int) -> int:
    """Runs `server` with `processes` worker processes of its own until it stops (Ctrl-C or SIGTERM):
    started once it listens (they reach it on its loopback address) and stopped with it, each finishing
    its batch (voxevo/commands/up.py's start_workers and stop_workers). They stop by themselves if
    this process dies.

    Returns:
        The exit code: 128 + SIGTERM after a SIGTERM (as `voxevo up`), else 0 or STARTUP_FAILURE.
        Ctrl-C raises KeyboardInterrupt once the workers have stopped.
    """
    import signal
    import threading

    from voxevo.commands.up import start_workers, stop_workers

    children: list = []
    ended = threading.Event()
    terminated = threading.Event()

    def start_when_listening() -> None:
        while not server.started:
            if ended.wait(0.05):
                return  # the server never listened (its port taken, say)
        url = _local_url(settings.host, server.servers[0].sockets[0].getsockname()[1])
        children.extend(start_workers(url, processes, LOCAL_BATCH, None, token=settings.token))

    starter = threading.Thread(target=start_when_listening, name="voxevo-serve-workers", daemon=True)
    starter.start()
    # uvicorn stops on SIGTERM, restores this handler and raises the signal again: this handler takes
    # it, so the workers are stopped here rather than orphaned (and a second SIGTERM waits for them)
    previous = signal.signal(signal.SIGTERM, lambda _signum, _frame: terminated.set())
    try:
        server.run()
    finally:
        ended.set()
        starter.join()
        stop_workers(children)
        signal.signal(signal.SIGTERM, previous)
    if terminated.is_set():
        return 128 + signal.SIGTERM
    return 0 if server.started else STARTUP_FAILURE


def _local_url(host: str, port: int) -> str:
    """The URL this machine's workers reach a server bound to `host` by: loopback for a wildcard."""
    import ipaddress

    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return f"http://{host}:{port}"  # a host name
    if address.is_unspecified:
        address = ipaddress.ip_address("::1" if address.version == 6 else "127.0.0.1")
    return f"http://[{address}]:{port}" if address.version == 6 else f"http://{address}:{port}"


# Where each setting comes from, for messages: the serve option, else its environment variable.
_SERVE_OPTIONS = {"db": "--db", "host": "--host", "port": "--port", "token": "--token",
                  "lease_s": "--lease-s"}


def _settings(settings_cls, overrides: dict):
    """ServerSettings from the options and VOXEVO_* variables; a bad value is one CliError line
    naming the option (or variable), the value and what is wrong."""
    from pydantic import ValidationError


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
    server_args(p)
    p.set_defaults(func=_submit)


def _submit(args: argparse.Namespace) -> int:
    from evolution.yamlsafe import YamlInputError, parse_yaml, read_yaml_text
    from worker.client import ServiceError

    try:  # read and parsed here, so a file the server could not take fails with its name and line
        text = read_yaml_text(args.config)
        data = parse_yaml(text, str(args.config))
    except YamlInputError as exc:
        raise CliError(str(exc)) from None
    if data is not None and not isinstance(data, dict):
        raise CliError(f"{args.config}: a run config must be a mapping, got {type(data).__name__}")
    try:
        run = client(args).submit(text, args.name)
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    print(f"run {run['id']} submitted: {args.server}/runs/{run['id']}")
    return 0


def _add_status(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status", help="show a run's status and progress")
    p.add_argument("run", type=int, help="run id")
    server_args(p)
    p.set_defaults(func=_status)


def _status(args: argparse.Namespace) -> int:
    from voxevo.commands.up import progress_line
    from worker.client import ServiceError

    try:
        run = client(args).run(args.run)
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    from evolution.units import fitness_text, run_unit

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
    server_args(p)
    p.set_defaults(func=_best)


def _best(args: argparse.Namespace) -> int:
    from evolution.units import run_unit
    from voxevo.commands.up import best_table
    from worker.client import ServiceError

    service = client(args)
    try:
        unit = run_unit(service.run(args.run).get("config"))
        print(f"fitness in {unit}")
        print(best_table(service, args.run, args.k))
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    return 0
