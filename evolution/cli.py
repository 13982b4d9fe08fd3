"""Provides the `voxevo evolve` command: run an evolution locally, without the server."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_commands(subparsers: Any) -> None:
    """Registers `evolve` on the `voxevo` dispatcher (nothing heavy is imported here)."""
    p = subparsers.add_parser("evolve", help="evolve robots from a YAML run config",
                              description="Evolve robots from a YAML run config, in this process.")
    p.add_argument("config", help="path to a run config (YAML)")
    p.add_argument("--local", action="store_true", help="run in-process, without a server")
    p.add_argument("--out", metavar="DIR", help="write individuals, lineage and the best genome here")
    p.add_argument("--generations", type=int, metavar="N", help="override the config's generations")
    p.add_argument("--seed", type=int, metavar="S", help="override the config's seed")
    p.add_argument("--no-limits", action="store_true",
                   help="skip the service's resource limits (population, grid, run cost; see RunLimits)")
    p.set_defaults(func=_evolve)


def _bar(done: int, total: int, width: int = 20) -> str:
    filled = width if total <= 0 else min(width, round(width * done / total))
    return "[" + "#" * filled + "." * (width - filled) + "]"


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _progress_printer(total: int):
    def show(g) -> None:
        print(f"{_bar(g.generation, total)} gen {g.generation}/{total}  evals {g.evaluations}  "
              f"best {_fmt(g.best_fitness)}  best-so-far {_fmt(g.best_so_far)}  invalid {g.n_invalid}  "
              f"fragile {g.n_fragile}  {g.wall_s:.1f}s", flush=True)

    return show


def _evolve(args: argparse.Namespace) -> int:
    from evolution.config import ConfigError, check_limits, load_run_config
    from evolution.loop import run_local, write_run
    from voxevo.cli import CliError

    if not args.local:
        raise CliError("only --local runs are started by `evolve`; use `voxevo submit` for the server")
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
    run = run_local(cfg, progress=_progress_printer(cfg.generations))
    best = run.best
    print(f"done: {run.evaluations} evaluations, {run.simulations} simulated, best "
          f"{_fmt(None if best is None else best.fitness)} (id {None if best is None else best.id}), "
          f"{run.n_fragile}/{len(run.robustness)} new bests fragile at half dt")
    if args.out:
        try:
            write_run(run, args.out)
        except OSError as exc:
            raise CliError(f"{args.out}: cannot write the run ({exc.strerror or exc})") from None
        print(f"wrote {args.out}")
    return 0


def _read_config(path: Path) -> dict:
    """The config file's mapping, read as UTF-8 with bounded size and nesting (evolution.yamlsafe)."""
    from evolution.yamlsafe import YamlInputError, load_yaml_file
    from voxevo.cli import CliError

    try:
        data = load_yaml_file(path)
    except YamlInputError as exc:
        raise CliError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CliError(f"{path}: a run config must be a mapping, got {type(data).__name__}")
    return data
