"""Provides the `voxevo` console command, which dispatches to every subcommand.

The subcommands live in voxevo/commands/ (running, serving, inspecting) and voxevo/tools/ (benchmarks
and reports). Each module there has `add_commands(subparsers)`, and COMMAND_MODULES below lists them:
to add a command, write such a module and add it to that tuple (and its name to HELP_ORDER). They
import nothing heavy at import time (no Numba, no server app), so `voxevo --help` starts fast.
"""

from __future__ import annotations

import argparse
import os
import sys

from voxevo.commands import docs, evolve, replay, runs, service, simulate, up, worker
from voxevo.commands.common import CliError
from voxevo.tools import bench, bench_queue

__all__ = ["COMMAND_MODULES", "HELP_ORDER", "CliError", "build_parser", "main"]

# The modules whose `add_commands(subparsers)` registers subcommands.
COMMAND_MODULES = (simulate, evolve, service, up, worker, runs, replay, docs, bench, bench_queue)
# The order of `voxevo --help`: the main job first, then the service, results, engine and tools.
HELP_ORDER = ("up", "evolve", "serve", "worker", "submit", "runs", "status", "best", "pause", "resume",
              "cancel", "replay", "report", "export", "simulate", "docs", "bench", "bench-queue")


def package_version() -> str:
    """The installed package's version (its metadata), or the source tree's when not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("voxevo")
    except PackageNotFoundError:
        from voxevo import __version__

        return f"{__version__} (not installed)"


class _CommandListFormatter(argparse.HelpFormatter):
    """Keeps each command's one-line description beside its name, the longest name included.

    argparse sizes the name column without the extra indent of the command list, so the longest
    name (bench-queue) would push its description onto a line of its own.
    """

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if action.help is not argparse.SUPPRESS and action.nargs == argparse.PARSER:
            longest = max((len(sub.dest) for sub in action._get_subactions()), default=0)
            self._action_max_length = max(self._action_max_length, longest + self._current_indent + 4)


def _formatter(prog: str) -> argparse.HelpFormatter:
    """Help with room for each command's one-line description beside its name."""
    return _CommandListFormatter(prog, max_help_position=20, width=max(100, _columns()))


def _columns() -> int:
    try:
        return int(os.environ.get("COLUMNS", "")) or os.get_terminal_size().columns
    except (ValueError, OSError):
        return 100


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="voxevo", description="Evolve voxel soft robots.",
                                     formatter_class=_formatter)
    parser.add_argument("--version", action="version", version=f"voxevo {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_commands(sub)
    rank = {name: k for k, name in enumerate(HELP_ORDER)}
    sub._choices_actions.sort(key=lambda action: rank.get(action.dest, len(rank)))  # stable: others last
    return parser


def _no_repeated_path(message: str) -> str:
    """Drops a leading "PATH: " that the rest of the message repeats ("a.vxa: a.vxa:2: x" -> "a.vxa:2: x")."""
    head, sep, rest = message.partition(": ")
    if sep and head and rest.startswith(head) and rest[len(head):len(head) + 1] in (":", " ", ""):
        return rest
    return message


def _quiet_stdout() -> None:
    """After a closed pipe (`voxevo runs | head -1`): send the rest of the output nowhere, quietly."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except CliError as exc:
        print(f"voxevo {args.command}: error: {_no_repeated_path(str(exc))}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _quiet_stdout()
        return 141  # what a shell reports for a process ended by SIGPIPE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
