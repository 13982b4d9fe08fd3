"""Provides the evaluator process: a child of the worker that runs its batches under a wall-time limit
from the bodies' estimated cost, killed and restarted when a batch overruns the limit or it dies.

A hung evaluation (a kernel that never returns) would otherwise hold its leases for ever: the
heartbeat process goes on extending them. The evaluations run in a child, not a thread, because the
engine's Numba kernels hold the GIL and nothing in the process could interrupt them. A batch that
overruns is split in halves, each tried under its own limit in a fresh child, down to the one job
that overruns alone: that job is reported as a failed attempt naming its limit (the server queues
it again, up to max_attempts), and the others keep their results.
"""

from __future__ import annotations

import ctypes
import logging
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from worker.runner import Evaluator, Report, Task, failed_report, run_batch

log = logging.getLogger("voxevo.worker")

# Every batch's allowance before its work counts: the child's imports and the engine's first compile
# (a minute or two, README) on a busy machine.
EVAL_BASE_S = 300.0
# The slowest simulation still counted as working, in voxel-steps per second: 50-90x below the
# 5-9 M per thread measured (docs/performance.md), for the safe step rule (up to 1.4x the estimate's
# steps), collisions and a machine shared by several workers.
EVAL_FLOOR = 1e5
START_TIMEOUT_S = 120.0  # how long a fresh child may take to import and build its evaluator
PARENT_POLL_S = 1.0  # how often an idle child looks whether its worker is still there
WAIT_SLICE_S = 0.2  # how often the worker looks whether its evaluating child is still alive

EvaluatorFactory = Callable[[], Evaluator]  # picklable: it is sent to the child, which builds its evaluator


@dataclass(frozen=True)
class WallLimit:
    """A batch's wall-time limit: `base_s` plus its estimated voxel-steps at `floor` voxel-steps/s."""

    base_s: float = EVAL_BASE_S
    floor: float = EVAL_FLOOR  # voxel-steps/s

    def of(self, tasks: Sequence[Task]) -> tuple[float, float]:
        """The limit (s) of a batch and its estimated cost (voxel-steps; 0 where no cost is known)."""
        cost = sum(c for c in (task_cost(t) for t in tasks) if c is not None)
        return self.base_s + cost / self.floor, cost

    def describe(self, limit_s: float, cost: float) -> str:
        """The limit in words, for a failure's reason."""
        return (f"{limit_s:.4g} s ({self.base_s:g} s plus {cost:.3g} estimated voxel-steps "
                f"at {self.floor:.3g} voxel-steps/s)")


def task_cost(task: Task) -> float | None:
    """A job's estimated work in voxel-steps: the server's cost of the individual (the payload's),
    else its body's evolution.decode.evaluation_cost; over dt_scale (a half step takes twice the steps).
    None when neither is known (a stand-in evolution's genome)."""
    cost = task.cost
    if cost is None:
        cost = _estimated_cost(task)
    if cost is None or not math.isfinite(cost) or cost < 0:
        return None
    return cost / task.dt_scale if task.dt_scale > 0 else cost


def _estimated_cost(task: Task) -> float | None:
    from evolution.config import ConfigError, stored_run_config
    from evolution.decode import decode, evaluation_cost

    try:
        cfg = stored_run_config(task.config)
        return evaluation_cost(cfg, decode(cfg, task.genome))
    except (ConfigError, ValueError, TypeError, KeyError):  # not a run config or genome of evolution's
        return None


class EvaluatorProcess:
    """Runs batches in a child process under their WallLimit; restarts the child after an overrun."""

    def __init__(self, factory: EvaluatorFactory, limit: WallLimit | None = None) -> None:
        self._factory = factory
        self.limit = limit or WallLimit()
        self._proc: Any = None
        self._conn: Any = None
        self._exitcode: int | None = None  # the last child's, once it is gone
        self.restarts = 0  # children killed for overrunning (or found dead) and replaced

    @property
    def pid(self) -> int | None:
        """The running child's process id (None before the first batch and after an overrun)."""
        return None if self._proc is None else self._proc.pid

    def start(self) -> None:
        """Start the child now if none runs (otherwise the next batch starts it).

        Raises:
            RuntimeError: it did not start (its imports or its evaluator's construction failed).
        """
        if self._proc is None:
            self._start()

    def run(self, tasks: Sequence[Task]) -> list[Report]:
        """Evaluate tasks, one report per task in order; a job that overruns its limit alone fails.

        Raises:
            RuntimeError: a fresh child could not start (its imports failed).
        """
        limit_s, cost = self.limit.of(tasks)
        reports, why = self._call(list(tasks), limit_s)
        if reports is not None:
            return reports
        if len(tasks) == 1:
            reason = f"{why}; the evaluator process was restarted"
            log.warning("job %s: %s", tasks[0].job_id, reason)
            return [failed_report(tasks[0], reason)]
        log.warning("a batch of %d jobs: %s; the evaluator process was restarted, trying halves",
                    len(tasks), why)
        half = len(tasks) // 2
        return self.run(tasks[:half]) + self.run(tasks[half:])

    def _call(self, tasks: list[Task], limit_s: float) -> tuple[list[Report] | None, str]:
        """The child's reports, or None and why not (overran or died; the child is then gone)."""
        self.start()
        deadline = time.monotonic() + limit_s
        died = False
        try:
            self._conn.send(("evaluate", tasks))
            while not died and (left := deadline - time.monotonic()) > 0:
                if self._conn.poll(min(left, WAIT_SLICE_S)):
                    _, reports = self._conn.recv()
                    return reports, ""
                died = not self._proc.is_alive()
        except (EOFError, OSError):  # the child closed its end: it died
            died = True
        self._kill()
        if not died:
            _, cost = self.limit.of(tasks)
            return None, f"the evaluation overran its wall-time limit of {self.limit.describe(limit_s, cost)}"
        return None, f"the evaluator process died (exit code {self._exitcode})"

    def _start(self) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_evaluator_main, args=(child, self._factory, os.getpid()),
                                 name="voxevo-evaluator", daemon=True)
        self._proc.start()
        child.close()
        why = f"no word from it in {START_TIMEOUT_S:g} s"
        try:
            if self._conn.poll(START_TIMEOUT_S):
                kind, why = self._conn.recv()
                if kind == "ready":
                    return
        except (EOFError, OSError):
            why = "it exited"
        self._kill()
        self.restarts -= 1  # not started, so not restarted
        raise RuntimeError(f"the evaluator process did not start: {why}")

    def _kill(self) -> None:
        """End the child (it may be stuck in a kernel: SIGKILL) and count the restart to come."""
        self._proc.kill()
        self._proc.join(timeout=10.0)
        self._exitcode = self._proc.exitcode
        self._conn.close()
        self._proc, self._conn = None, None
        self.restarts += 1

    def close(self) -> None:
        """Stop the child and wait for it."""
        if self._proc is None:
            return
        stop_child(self._proc, self._conn, ("stop", None))
        self._proc, self._conn = None, None


def stop_child(proc: Any, conn: Any, stop_message: Any) -> None:
    """Ask a helper process to stop over its pipe, wait 5 s for it, kill it if it is still alive, and
    close the pipe (the worker's evaluator and heartbeat processes)."""
    try:
        conn.send(stop_message)
    except OSError:
        pass
    proc.join(timeout=5.0)
    if proc.is_alive():
        proc.kill()
        proc.join()
    conn.close()


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when the worker dies, even while a kernel holds it (PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # then only the idle check below ends an orphan


def _evaluator_main(conn: Any, factory: EvaluatorFactory, parent: int) -> None:
    """The evaluator process: builds its evaluator, then runs each batch it is sent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the worker stops after the batch in hand
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s evaluator %(process)d %(levelname)s %(message)s")
    try:
        try:
            evaluator = factory()
        except Exception:  # noqa: BLE001 - the worker reports why its evaluator cannot be built
            conn.send(("failed", traceback.format_exc(limit=-3).strip()))
            return
        conn.send(("ready", None))
        while os.getppid() == parent:
            if not conn.poll(PARENT_POLL_S):
                continue
            kind, tasks = conn.recv()
            if kind != "evaluate":
                return
            conn.send(("done", run_batch(tasks, evaluator)))
    except (EOFError, OSError):  # the worker closed its end
        return
