"""The worker loop (claim, evaluate, report, heartbeat), its SIGTERM handling, and the process pool."""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from worker.client import ServiceClient, ServiceError
from worker.evaluator import (
    EVAL_BASE_S,
    EVAL_FLOOR,
    EvaluatorFactory,
    EvaluatorProcess,
    WallLimit,
    stop_child,
)
from worker.health import HealthBeat
from worker.render import render_job, trajectory_job
from worker.runner import Evaluator, Report, Task, choose_evaluator, failed_report, run_batch

log = logging.getLogger("voxevo.worker")

IDLE_MAX_S = 1.0  # longest pause between claims while the queue is empty
CLAIM_WAIT_S = 2.0  # how long a claim asks the server to wait for a job (a server that cannot wait answers at once)


@dataclass(frozen=True)
class WorkerOptions:
    """How one worker process runs."""

    server: str
    token: str | None = None
    batch: int = 4
    fake_eval_s: float | None = None
    worker_id: str | None = None
    max_batches: int | None = None  # stop after this many batches (tests)
    exit_when_idle_s: float | None = None  # stop after the queue stayed empty this long
    parent_pid: int | None = None  # stop when this process (a pool or `voxevo up`) is gone
    progress_every_s: float | None = None  # log a progress line this often (`voxevo worker`); None: never
    backend: str = "cpu"  # where batches run: "cpu" or "cuda" (engine.batch.simulate_batch's backend)
    eval_base_s: float = EVAL_BASE_S  # a batch's wall-time limit: this plus its cost at eval_floor
    eval_floor: float = EVAL_FLOOR  # voxel-steps/s (worker.evaluator.WallLimit)
    health_file: str | None = None  # each process keeps HEALTH_FILE.<pid> fresh while it runs (worker.health)


class WorkerFatal(Exception):
    """The server refuses this worker for good (wrong token, refused batch size, not a voxevo server)."""


# Answers to a claim that retrying cannot change: 401/403 (token), 404 (no such endpoint: not a
# voxevo server), 413/415/422 (the request itself is refused, e.g. the batch size).
FATAL_CLAIM_STATUSES = (401, 403, 404, 413, 415, 422)
CANCELLED_RUN = "was cancelled"  # the server's words refusing a result of a cancelled run
PARENT_POLL_S = 0.1  # how soon the heartbeat process notices that its worker died


class Heartbeat:
    """A helper process that extends the leases of the batch in hand, every third of the lease.

    A process, not a thread: the engine's Numba kernels hold the GIL for a whole batch, and a thread
    could not send a heartbeat until the batch was done. The helper imports no engine. It ignores
    SIGINT and SIGTERM (the worker stops it after finishing its batch) and exits by itself as soon
    as the worker process is gone (killed -9 say), so a dead worker's leases still run out.
    """

    def __init__(self, server: str, token: str | None, worker_id: str) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_heartbeat_main,
            args=(child, server, token, worker_id, os.getpid()),
            name="voxevo-heartbeat",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._seq = 0
        # wait until it can send (its imports take a while on a busy machine): the first lease
        # held must not run out while the helper is still starting
        if not self._conn.poll(60.0) or self._conn.recv()[0] != "ready":
            raise RuntimeError("the heartbeat process did not start")

    @contextmanager
    def holding(self, tasks: list[Task], lease_s: float) -> Iterator[set[int]]:
        """Heartbeat these tasks' leases for the length of the block.

        Yields:
            A set that, after the block, holds the ids of the jobs whose lease the server said was lost.
        """
        self._seq += 1
        leases = [{"job_id": t.job_id, "lease_token": t.lease_token} for t in tasks]
        lost: set[int] = set()
        self._conn.send(("hold", self._seq, leases, float(lease_s)))
        try:
            yield lost
        finally:
            lost.update(self._drop(lease_s))

    def _drop(self, lease_s: float) -> list[int]:
        """Stop heartbeating; returns the lost job ids the helper saw for the current batch."""
        try:
            self._conn.send(("drop", self._seq))
            deadline = time.monotonic() + max(lease_s, 1.0) + 5.0
            while (left := deadline - time.monotonic()) > 0 and self._conn.poll(left):
                kind, seq, lost = self._conn.recv()
                if kind == "dropped" and seq == self._seq:
                    return lost
        except (OSError, EOFError):
            log.warning("the heartbeat process is gone")
        return []

    def close(self) -> None:
        """Stop the helper process and wait for it."""
        stop_child(self._proc, self._conn, ("stop", self._seq))


def _heartbeat_main(conn: Any, server: str, token: str | None, worker_id: str, parent: int) -> None:
    """The heartbeat process: holds the lease list it is sent and extends it on schedule."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s heartbeat %(process)d %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    client = ServiceClient(server, token)
    conn.send(("ready", 0, []))
    leases: list[dict] = []
    lost: set[int] = set()
    seq, every_s, due = 0, 1.0, float("inf")
    failing = False  # heartbeats fail (logged once per spell)
    try:
        while os.getppid() == parent:
            if conn.poll(min(PARENT_POLL_S, max(due - time.monotonic(), 0.0))):
                msg = conn.recv()
                if msg[0] == "hold":
                    _, seq, leases, lease_s = msg
                    every_s = max(lease_s / 3.0, 0.05)
                    due, lost = time.monotonic() + every_s, set()
                elif msg[0] == "drop":
                    conn.send(("dropped", msg[1], sorted(lost)))
                    leases, due = [], float("inf")
                else:
                    return
            if leases and time.monotonic() >= due:
                due = time.monotonic() + every_s
                try:
                    answer = client.heartbeat(worker_id, leases, timeout_s=max(every_s, 0.5))
                except ServiceError as exc:  # the server is away or full: its grace covers it
                    if not failing:
                        log.warning("heartbeat failed: %s (quiet until one goes through)", exc)
                    failing = True
                    continue
                failing = False
                lost.update(answer["lost"])
                leases = [lease for lease in leases if lease["job_id"] not in lost]
    except (EOFError, OSError):  # the worker closed its end
        return
    finally:
        client.close()


class WorkerLoop:
    """Claims batches until stopped; on stop it finishes the batch in hand and releases unstarted jobs.

    Batches run in an evaluator process (worker.evaluator) under a wall-time limit from their cost, and
    the process is restarted after a batch overruns it; the evaluator is built there by `factory`
    (default: the options' fake or physics evaluator). An `evaluator` given instead runs in this
    process, without a limit (tests' stand-ins, which need not pickle).
    """

    def __init__(
        self,
        options: WorkerOptions,
        evaluator: Evaluator | None = None,
        stop: threading.Event | None = None,
        factory: EvaluatorFactory | None = None,
    ) -> None:
        self.options = options
        self.worker_id = options.worker_id or f"{socket.gethostname()}-{os.getpid()}"
        self.stop = stop or threading.Event()
        self.client = ServiceClient(options.server, options.token, stop=self.stop)
        self.evaluator = evaluator
        self.evaluations = EvaluatorProcess(
            factory or partial(choose_evaluator, options.fake_eval_s, options.backend),
            WallLimit(options.eval_base_s, options.eval_floor),
        )
        self.batches = 0
        self.evaluated = 0  # evaluation results reported
        self.rendered = 0  # render jobs done
        self._progress_at = time.monotonic()
        self._progress_count = 0
        self._progress_done = (0, 0)  # (evaluations, renders) at the last progress line
        self._idle_said = False
        self._heartbeat: Heartbeat | None = None
        self._claim_wait_s = CLAIM_WAIT_S  # 0 once a server refuses waiting claims (an older one)

    @property
    def heartbeat(self) -> Heartbeat:
        """The heartbeat process, started on first use."""
        if self._heartbeat is None:
            self._heartbeat = Heartbeat(self.options.server, self.options.token, self.worker_id)
        return self._heartbeat

    def run(self) -> int:
        """Work until stopped (or a test limit is reached).

        Returns:
            How many batches were evaluated.

        Raises:
            WorkerFatal: the server refuses this worker for good (wrong token, batch size refused).
        """
        idle_s = 0.05
        idle_total = 0.0
        health = HealthBeat(self.options.health_file).start()
        try:
            self.heartbeat  # noqa: B018 - started before the first claim, not while a lease runs
            if self.evaluator is None:
                self.evaluations.start()  # likewise
            while not self.stop.is_set() and not self._limit_reached(idle_total) and self._parent_alive():
                asked = time.monotonic()
                wait_s = self._wait_s(idle_total)
                tasks, lease_s = self._claim(wait_s)
                if not tasks:
                    waited = time.monotonic() - asked
                    if waited < 0.5 * wait_s or wait_s == 0:
                        # the server answered at once (it cannot wait, or it refused): back off here
                        self.stop.wait(idle_s)
                        waited += idle_s
                        idle_s = min(idle_s * 2, IDLE_MAX_S)
                    idle_total += waited
                    self._progress()
                    continue
                idle_s, idle_total = 0.05, 0.0
                self._work(tasks, lease_s)
                self._progress()
        finally:
            health.stop()
            if self._heartbeat is not None:
                self._heartbeat.close()
            self.evaluations.close()
            self.client.close()
        return self.batches

    def _progress(self) -> None:
        """Every progress_every_s, one line: evaluations done, the rate since the last line, renders.
        A worker that did nothing since its last line says once that it is idle, then keeps quiet
        until work arrives."""
        every = self.options.progress_every_s
        now = time.monotonic()
        if every is None or now - self._progress_at < every:
            return
        done = (self.evaluated, self.rendered)
        if done == self._progress_done:
            if not self._idle_said:
                log.info("idle: no jobs for %.0f s (%d evaluations done, %d renders); quiet until work arrives",
                         now - self._progress_at, self.evaluated, self.rendered)
                self._idle_said = True
            self._progress_at = now
            return
        rate = (self.evaluated - self._progress_count) / (now - self._progress_at)
        log.info("%d evaluations done (%.2f/s over the last %.0f s), %d renders",
                 self.evaluated, rate, now - self._progress_at, self.rendered)
        self._progress_at, self._progress_count = now, self.evaluated
        self._progress_done, self._idle_said = done, False

    def _parent_alive(self) -> bool:
        parent = self.options.parent_pid
        if parent is None or os.getppid() == parent:
            return True
        log.warning("the parent process %d is gone; stopping", parent)
        return False

    def _limit_reached(self, idle_total: float) -> bool:
        opts = self.options
        if opts.max_batches is not None and self.batches >= opts.max_batches:
            return True
        return opts.exit_when_idle_s is not None and idle_total >= opts.exit_when_idle_s

    def _wait_s(self, idle_total: float) -> float:
        """How long the next claim asks the server to wait: CLAIM_WAIT_S, less near exit_when_idle_s."""
        limit = self.options.exit_when_idle_s
        return self._claim_wait_s if limit is None else min(self._claim_wait_s, max(limit - idle_total, 0.0))

    def _claim(self, wait_s: float = 0.0) -> tuple[list[Task], float]:
        try:
            answer = self.client.claim(self.worker_id, self.options.batch, wait_s=wait_s)
        except ServiceError as exc:
            if exc.status == 422 and self._claim_wait_s > 0 and "wait_s" in str(exc):
                log.info("the server does not take waiting claims; polling instead")
                self._claim_wait_s = 0.0
                return [], 0.0
            if exc.status in FATAL_CLAIM_STATUSES:
                raise WorkerFatal(f"the server at {self.options.server} refuses this worker: {exc}") from None
            if not self.stop.is_set():
                log.error("claim refused: %s", exc)
                self.stop.wait(IDLE_MAX_S)
            return [], 0.0
        return [Task.from_json(job) for job in answer["data"]], float(answer["lease_s"])

    def _work(self, tasks: list[Task], lease_s: float) -> None:
        if self.stop.is_set():
            self._release(tasks)
            return
        if tasks[0].kind == "render":  # a claim holds jobs of one kind
            self._render(tasks, lease_s)
            return
        with self.heartbeat.holding(tasks, lease_s) as lost:
            reports = self._evaluate(tasks)
            try:
                # While the server is unreachable, keep trying: after a restart it gives every
                # lease a grace period, so the results are still taken.
                answers = self.client.report(
                    self.worker_id, [r.to_json() for r in reports], retry_for_s=float("inf")
                )
            except ServiceError as exc:
                log.error("could not report batch: %s", exc)
                return
        self.batches += 1
        self.evaluated += len(reports)
        refused = [a for a in answers["data"] if not a["accepted"]]
        noted = [a for a in answers["data"] if a["accepted"] and a.get("detail")]
        if noted:  # taken, but not as sent (an implausible fitness is stored as diverged)
            log.warning("%d results taken with a note: %s", len(noted), noted[0]["detail"])
        cancelled = [a for a in refused if CANCELLED_RUN in (a["detail"] or "")]
        if cancelled:  # the run was cancelled while this batch ran: nothing to keep
            log.info("%d results dropped: %s", len(cancelled), cancelled[0]["detail"])
            refused = [a for a in refused if a not in cancelled]
        if refused:  # a heartbeat's "lost" for a job whose result was taken is no loss
            log.warning(
                "%d results refused (lease lost%s): %s",
                len(refused),
                ", as the heartbeat had said" if lost & {a["job_id"] for a in refused} else "",
                refused[0]["detail"],
            )

    def _evaluate(self, tasks: list[Task]) -> list[Report]:
        """One report per task: from the evaluator process, or this process's given evaluator.

        Raises:
            RuntimeError: the evaluator process could not start (the jobs are released first).
        """
        if self.evaluator is not None:
            return run_batch(tasks, self.evaluator)
        try:
            return self.evaluations.run(tasks)
        except RuntimeError:
            self._release(tasks)
            raise

    def _render(self, tasks: list[Task], lease_s: float) -> None:
        """Renders each video and uploads it; a render that raises is reported as a failed attempt."""
        with self.heartbeat.holding(tasks, lease_s):
            failures = [r for r in (self._render_one(t) for t in tasks) if r is not None]
            if failures:
                try:
                    self.client.report(self.worker_id, [r.to_json() for r in failures], retry_for_s=lease_s)
                except ServiceError as exc:
                    log.error("could not report failed renders: %s", exc)
        self.batches += 1
        self.rendered += len(tasks)

    def _render_one(self, task: Task) -> Report | None:
        """Renders (a video) or records (a replay trajectory) one render job's artefact and uploads it;
        returns the failure report when it could not."""
        try:
            kind, data, info = _render_artefact(task)
            if not info["matches"]:
                log.warning(
                    "job %s: replayed fitness %r differs from the stored one", task.job_id, info["fitness"]
                )
            lease = (task.job_id, self.worker_id, task.lease_token)
            self.client.upload_render(kind, *lease, data, info["fitness"])
        except ServiceError as exc:
            log.error("job %s: upload refused: %s", task.job_id, exc)
        except Exception:  # noqa: BLE001 - whatever broke the render, the server must hear of it
            return failed_report(task, traceback.format_exc())
        return None

    def _release(self, tasks: list[Task]) -> None:
        leases = [{"job_id": t.job_id, "lease_token": t.lease_token} for t in tasks]
        try:
            self.client.release(self.worker_id, leases)
        except ServiceError as exc:
            log.warning("could not release jobs (their leases will expire): %s", exc)


def _render_artefact(task: Task) -> tuple[str, bytes, dict[str, Any]]:
    """(kind, bytes, info) of a render job: a replay trajectory when its payload says so, else an MP4;
    info holds the replayed fitness and whether it matches the stored one."""
    spec = task.render or {}
    if spec.get("format") == "trajectory":
        info = trajectory_job(task.config, task.genome, spec)
        return "trajectory", info["data"], info
    with tempfile.TemporaryDirectory(prefix="voxevo-render-") as tmp:
        out = Path(tmp) / "video.mp4"
        info = render_job(task.config, task.genome, spec, out)
        return "video", out.read_bytes(), info


def _install_stop_handlers(stop: threading.Event) -> None:
    """SIGTERM and SIGINT ask the loop to stop after the batch in hand."""

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def worker_process(options: WorkerOptions, single_thread: bool, fatal: Any = None) -> None:
    """Entry point of one worker process.

    Args:
        options: how to work.
        single_thread: run Numba on one thread (several processes share the cores).
        fatal: a queue for the reason the server refused this worker for good; the process then
            exits with FATAL_EXIT. Without one, WorkerFatal propagates.
    """
    if single_thread:
        # several processes share the cores: each runs the engine's batch path on one thread
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(process)d %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # not one line per request
    stop = threading.Event()
    _install_stop_handlers(stop)
    try:
        WorkerLoop(options, stop=stop).run()
    except WorkerFatal as exc:
        if fatal is None:
            raise
        fatal.put(str(exc))
        sys.exit(FATAL_EXIT)


FATAL_EXIT = 2  # a worker process the server refused for good


def run_workers(options: WorkerOptions, processes: int) -> int:
    """Run `processes` worker processes (in this process when 1) until SIGTERM/SIGINT.

    The worker processes stop by themselves when this process dies.

    Returns:
        The exit code: 0, or 1 when a worker process died abnormally.

    Raises:
        WorkerFatal: the server refuses the workers for good (the first reason; the others are stopped).
    """
    if processes <= 1:
        worker_process(options, single_thread=False)
        return 0
    ctx = mp.get_context("spawn")
    fatal = ctx.SimpleQueue()
    options = replace(options, parent_pid=os.getpid())
    children = [
        ctx.Process(target=worker_process, args=(options, True, fatal), daemon=False)
        for _ in range(processes)
    ]
    for child in children:
        child.start()
    stop = threading.Event()
    _install_stop_handlers(stop)
    refused = None
    while not stop.is_set() and any(c.is_alive() for c in children):
        if any(c.exitcode == FATAL_EXIT for c in children):
            refused = fatal.get()
            break
        stop.wait(0.2)
    for child in children:
        if child.is_alive() and child.pid is not None:
            os.kill(child.pid, signal.SIGTERM)
    for child in children:
        child.join()
    if refused is None and any(c.exitcode == FATAL_EXIT for c in children):
        refused = fatal.get()
    if refused is not None:
        raise WorkerFatal(refused)
    return 0 if all(c.exitcode in (0, -signal.SIGTERM) for c in children) else 1
