"""Provides the `voxevo` console command, which dispatches to each package's subcommands.

Each package that offers commands has a `<package>/cli.py` with `add_commands(subparsers)`. Those
modules import nothing heavy at import time (no Numba), so `voxevo --help` and the server start fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Packages whose `cli` module registers subcommands, in help order.
_COMMAND_MODULES = ("engine.cli", "evolution.cli", "server.cli", "worker.cli", "voxevo.replay_cli")


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="voxevo", description="Evolve voxel soft robots.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"voxevo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
