"""Provides the `voxevo evolve` command: run an evolution in this process, without a server.

The run is stored in the service's SQLite store (voxevo/local_run.py holds that glue, which needs the
server's Store and the worker's runner), so `voxevo serve --db`, the dashboard, `replay`, `export`
and `report` work on it."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from voxevo.commands.common import CliError


def add_commands(subparsers: Any) -> None:
    """Registers `evolve` on the `voxevo` dispatcher (nothing heavy is imported here)."""
    p = subparsers.add_parser("evolve", help="evolve robots from a YAML run config",
                              description="Evolve robots from a YAML run config, in this process, and "
                                          "store the run in an SQLite file that `voxevo serve --db` serves.")
    p.add_argument("config", help="path to a run config (YAML)")
    p.add_argument("--local", action="store_true", help=argparse.SUPPRESS)  # the only mode; kept for scripts
    p.add_argument("--out", metavar="FILE.sqlite", type=Path,
                   help="SQLite file to store the run in, beside any runs it holds "
                        "(default runs/voxevo.sqlite, as `voxevo up` and `voxevo serve`)")
    p.add_argument("-k", type=int, default=5, help="best designs to print (default %(default)s)")
    p.add_argument("--generations", type=int, metavar="N", help="override the config's generations")
    p.add_argument("--seed", type=int, metavar="S", help="override the config's seed")
    p.add_argument("--no-limits", action="store_true",
                   help="skip the service's resource limits (population, grid, run cost; see RunLimits)")
    p.set_defaults(func=_evolve)


def _evolve(args: argparse.Namespace) -> int:
    from evolution.config import ConfigError, check_limits, load_run_config
    from voxevo.local_run import run_evolve  # glue: the server's Store and the worker's runner

    data = _read_config(Path(args.config))
    try:
        cfg = load_run_config(data)
        pairs = (("generations", args.generations), ("seed", args.seed))
        overrides = {k: v for k, v in pairs if v is not None}
        if overrides:
            cfg = load_run_config({**cfg.model_dump(mode="json"), **overrides})
    except ConfigError as exc:
        raise CliError(f"{args.config}: {exc}") from None
    if not args.no_limits:
        try:
            check_limits(cfg)
        except ConfigError as exc:
            raise CliError(f"{args.config}: {exc} (--no-limits lifts the resource limits)") from None
    if args.k < 1:
        raise CliError(f"-k {args.k}: give at least 1")
    return run_evolve(cfg.model_dump(mode="json"), args.out, args.k)


def _read_config(path: Path) -> dict:
    """The config file's mapping, read as UTF-8 with bounded size and nesting (evolution.yamlsafe)."""
    from evolution.yamlsafe import YamlInputError, load_yaml_file

    try:
        data = load_yaml_file(path)
    except YamlInputError as exc:
        raise CliError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CliError(f"{path}: a run config must be a mapping, got {type(data).__name__}")
    return data
