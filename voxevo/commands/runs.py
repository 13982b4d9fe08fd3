"""Registers the run-control commands: runs (list a server's runs), pause, resume and cancel."""

from __future__ import annotations

import argparse
from typing import Any

from voxevo.commands.common import CliError, server_args

STATUS_WIDTH = 9  # "cancelled"


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add `runs`, `pause`, `resume` and `cancel` to the `voxevo` parser."""
    p = subparsers.add_parser("runs", help="list a server's runs: status, progress, best fitness",
                              description="List a server's runs, newest first: id, name, status, progress "
                              "and the best fitness with its unit.")
    p.add_argument("--limit", type=int, default=20, help="how many runs, newest first (default %(default)s)")
    _server_args(p)
    p.set_defaults(func=_runs)
    for verb, what in (("pause", "stop handing out a run's jobs (leased ones still report)"),
                       ("resume", "hand out a paused run's jobs again"),
                       ("cancel", "end a run now; its queued jobs close as failed")):
        p = subparsers.add_parser(verb, help=what, description=what[0].upper() + what[1:] + ".")
        p.add_argument("run", type=int, help="run id")
        _server_args(p)
        p.set_defaults(func=_move, verb=verb)


def _server_args(p: argparse.ArgumentParser) -> None:
    server_args(p, token_help="bearer token, where the server has one (default $VOXEVO_TOKEN)")


def _call(args: argparse.Namespace, method: str, path: str, **kwargs: Any) -> Any:
    """One request; a refusal or an unreachable server becomes a one-line CliError."""
    from worker.client import ServiceClient, ServiceError

    client = ServiceClient(args.server, args.token)
    try:
        return client.request(method, path, 5.0, **kwargs).json()
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    finally:
        client.close()


def progress_text(run: dict[str, Any]) -> str:
    """"generation 3/10, 40/110 evaluations (36%)"."""
    p = run["progress"]
    total = p["evaluations_total"]
    share = f" ({100.0 * p['evaluations_done'] / total:.0f}%)" if total else ""
    done = p["evaluations_done"]
    return f"generation {p['generation']}/{p['generations']}, {done}/{total} evaluations{share}"


def runs_table(runs: list[dict[str, Any]]) -> str:
    """One row per run (each with its config): id, name, status, progress, best fitness with its unit."""
    from evolution.units import fitness_text, run_unit

    rows = [("id", "name", "status", "progress", "best fitness")]
    for run in runs:
        best = fitness_text(run["progress"]["best_fitness"], run_unit(run.get("config")))
        rows.append((str(run["id"]), run["name"], run["status"], progress_text(run), best))
    widths = [max(len(row[k]) for row in rows) for k in range(4)]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths, strict=True)) + "  " + row[4]
                     for row in rows)


def _runs(args: argparse.Namespace) -> int:
    if not 1 <= args.limit <= 1000:
        raise CliError(f"--limit {args.limit}: give 1 to 1000")
    page = _call(args, "GET", "/runs", params={"limit": args.limit})
    if not page["data"]:
        print(f"no runs on {args.server}")
        return 0
    # the list leaves out each run's config; its task (the fitness unit) comes with the run itself
    runs = [_call(args, "GET", f"/runs/{run['id']}") for run in page["data"]]
    print(runs_table(runs))
    if page["count"] > len(runs):
        print(f"({len(runs)} of {page['count']} runs; --limit shows more)")
    return 0


def _move(args: argparse.Namespace) -> int:
    run = _call(args, "POST", f"/runs/{args.run}/{args.verb}")
    print(f"run {run['id']} {run['name']!r}: {run['status']} ({progress_text(run)})")
    return 0
