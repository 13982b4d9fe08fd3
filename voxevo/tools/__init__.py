"""Measuring tools and reports: `voxevo bench`, `voxevo bench-queue`, `voxevo report speed-error|scenes`.

They may import every package (engine, evolution, server, worker); no library imports them. A tool
that is a subcommand has `add_commands(subparsers)` and is listed in voxevo/cli.py's COMMAND_MODULES;
a mode of `voxevo bench` (`voxevo bench NAME`) has `add_bench_command(bench_subparsers)` and is listed
in voxevo/tools/bench.py's BENCH_MODULES.
"""
