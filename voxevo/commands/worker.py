"""Registers the `voxevo worker` command."""

from __future__ import annotations

import argparse
import os
import sys

from voxevo.commands.common import CliError, server_args
from worker.health import HEALTH_MAX_AGE_S, check_health, clear_health

PROGRESS_EVERY_S = 10.0
CUDA_BATCH = 1024  # jobs per claim with --backend cuda: the most a server hands out, to fill the device


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add `worker` to the `voxevo` parser."""
    p = subparsers.add_parser("worker", help="pull evaluation jobs from a server and simulate them")
    server_args(p)
    p.add_argument(
        "--processes", type=int, default=None, help="worker processes (default: cores; 1 with --backend cuda)"
    )
    p.add_argument(
        "--batch", type=int, default=None,
        help=f"jobs per claim, evaluated in one batch (default 4; {CUDA_BATCH} with --backend cuda)",
    )
    p.add_argument(
        "--backend", choices=("cpu", "cuda"), default="cpu",
        help="where batches run: Numba's CPU threads (default) or an NVIDIA GPU (docs/gpu.md)",
    )
    p.add_argument(
        "--fake-eval",
        type=float,
        default=None,
        metavar="S",
        help="queue testing: no physics, a hash fitness after S seconds per job ($VOXEVO_FAKE_EVAL)",
    )
    p.add_argument(
        "--exit-when-idle",
        type=float,
        default=None,
        metavar="S",
        help="stop once the queue has been empty for S seconds",
    )
    p.add_argument(
        "--progress-every",
        type=float,
        default=PROGRESS_EVERY_S,
        metavar="S",
        help="each process logs its evaluations done and their rate every S seconds, on stderr "
        "(default %(default)g; 0: never)",
    )
    p.add_argument(
        "--health-file", metavar="PATH",
        help="each worker process keeps PATH.<pid> rewritten every few seconds while it runs, for a "
        "liveness probe (deploy/kubernetes/; worker.health)",
    )
    p.add_argument(
        "--check-health", action="store_true",
        help="instead of working: exit 0 when every process of the worker writing --health-file rewrote "
        "its file within --health-max-age, else say which did not and exit 1 (a liveness probe)",
    )
    p.add_argument(
        "--health-max-age", type=float, default=HEALTH_MAX_AGE_S, metavar="S",
        help="with --check-health: the oldest a process's file may be (default %(default)g)",
    )
    p.set_defaults(func=_worker)


def backend_sizes(backend: str, processes: int | None, batch: int | None) -> tuple[int, int]:
    """Worker processes and jobs per claim, the defaults filled in: one process and full claims for
    a GPU (one batch fills it), a process per core and claims of 4 for the CPU."""
    cuda = backend == "cuda"
    default_processes = 1 if cuda else os.cpu_count() or 1
    return (default_processes if processes is None else processes,
            (CUDA_BATCH if cuda else 4) if batch is None else batch)


def _check_health(args: argparse.Namespace) -> int:
    """`--check-health`: one line on stdout, exit 0 (healthy) or 1."""
    if not args.health_file:
        raise CliError("--check-health needs --health-file PATH (the path the worker was given)")
    problems = check_health(args.health_file, args.health_max_age)
    print("; ".join(problems) if problems else f"healthy: every worker process rewrote {args.health_file}.<pid>"
          f" within {args.health_max_age:g} s")
    return 1 if problems else 0


def _worker(args: argparse.Namespace) -> int:
    if args.check_health:  # before the worker's imports: a probe runs often and must answer fast
        return _check_health(args)
    from worker.main import WorkerFatal, WorkerOptions, run_workers

    if args.health_file:
        clear_health(args.health_file)  # a killed worker's stale files would fail the probe for ever

    args.processes, args.batch = backend_sizes(args.backend, args.processes, args.batch)
    if args.processes < 1 or args.batch < 1:
        raise CliError("--processes and --batch must be at least 1")
    if not args.progress_every >= 0:
        raise CliError(f"--progress-every {args.progress_every!r}: must be a number >= 0")
    options = WorkerOptions(
        server=args.server,
        token=args.token,
        batch=args.batch,
        fake_eval_s=args.fake_eval,
        exit_when_idle_s=args.exit_when_idle,
        progress_every_s=args.progress_every or None,
        backend=args.backend,
        health_file=args.health_file,
    )
    print(
        f"voxevo worker: {args.processes} process{'es' if args.processes > 1 else ''} pulling batches of "
        f"{args.batch} from {args.server}"
        + (f"; progress every {args.progress_every:g} s" if args.progress_every else ""),
        file=sys.stderr,
        flush=True,
    )
    try:
        return run_workers(options, args.processes)
    except WorkerFatal as exc:  # wrong token, refused batch size: retrying cannot help
        raise CliError(str(exc)) from None
