"""The `voxevo` subcommands, one module per group; voxevo/cli.py lists them in COMMAND_MODULES.

Each module has `add_commands(subparsers)`, which adds its parsers and sets `func` on each; nothing
heavy (Numba, the server app) is imported at module level, so `voxevo --help` stays fast. A command
reports a user error by raising `voxevo.commands.common.CliError` (one line on stderr, exit code 2).
"""
