"""The worker loop (claim, evaluate, report, heartbeat), its SIGTERM handling, and the process pool."""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import socket
import tempfile
import threading
import traceback
from dataclasses import dataclass
from pathlib import Path

from worker.client import ServiceClient, ServiceError
from worker.render import render_job
from worker.runner import REASON_LIMIT, Evaluator, Report, Task, choose_evaluator, run_batch

log = logging.getLogger("voxevo.worker")

IDLE_MAX_S = 1.0  # longest pause between claims while the queue is empty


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


class Heartbeat:
    """A thread that extends the leases of the batch being evaluated, every third of the lease."""

    def __init__(self, client: ServiceClient, worker_id: str, tasks: list[Task], lease_s: float) -> None:
        self._client = client
        self._worker_id = worker_id
        self._leases = [{"job_id": t.job_id, "lease_token": t.lease_token} for t in tasks]
        self._every_s = max(lease_s / 3.0, 0.05)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="voxevo-heartbeat", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=5.0)

    def _loop(self) -> None:
        while not self._done.wait(self._every_s):
            try:
                lost = self._client.heartbeat(self._worker_id, self._leases)["lost"]
            except ServiceError as exc:
                log.warning("heartbeat failed: %s", exc)
                continue
            if lost:
                log.warning("lost the leases of jobs %s; their results will be refused", lost)


class WorkerLoop:
    """Claims batches until stopped; on stop it finishes the batch in hand and releases unstarted jobs."""

    def __init__(
        self, options: WorkerOptions, evaluator: Evaluator | None = None, stop: threading.Event | None = None
    ) -> None:
        self.options = options
        self.worker_id = options.worker_id or f"{socket.gethostname()}-{os.getpid()}"
        self.stop = stop or threading.Event()
        self.client = ServiceClient(options.server, options.token, stop=self.stop)
        self.evaluator = evaluator or choose_evaluator(options.fake_eval_s)
        self.batches = 0

    def run(self) -> int:
        """Work until stopped (or a test limit is reached).

        Returns:
            How many batches were evaluated.
        """
        idle_s = 0.05
        idle_total = 0.0
        try:
            while not self.stop.is_set() and not self._limit_reached(idle_total):
                tasks, lease_s = self._claim()
                if not tasks:
                    self.stop.wait(idle_s)
                    idle_total += idle_s
                    idle_s = min(idle_s * 2, IDLE_MAX_S)
                    continue
                idle_s, idle_total = 0.05, 0.0
                self._work(tasks, lease_s)
        finally:
            self.client.close()
        return self.batches

    def _limit_reached(self, idle_total: float) -> bool:
        opts = self.options
        if opts.max_batches is not None and self.batches >= opts.max_batches:
            return True
        return opts.exit_when_idle_s is not None and idle_total >= opts.exit_when_idle_s

    def _claim(self) -> tuple[list[Task], float]:
        try:
            answer = self.client.claim(self.worker_id, self.options.batch)
        except ServiceError as exc:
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
        with Heartbeat(self.client, self.worker_id, tasks, lease_s):
            reports = run_batch(tasks, self.evaluator)
            try:
                answers = self.client.report(
                    self.worker_id, [r.to_json() for r in reports], retry_for_s=lease_s
                )
            except ServiceError as exc:
                log.error("could not report batch: %s", exc)
                return
        self.batches += 1
        refused = [a for a in answers["data"] if not a["accepted"]]
        if refused:
            log.warning("%d results refused (lease lost): %s", len(refused), refused[0]["detail"])

    def _render(self, tasks: list[Task], lease_s: float) -> None:
        """Renders each video and uploads it; a render that raises is reported as a failed attempt."""
        with Heartbeat(self.client, self.worker_id, tasks, lease_s):
            failures = [r for r in (self._render_one(t) for t in tasks) if r is not None]
            if failures:
                try:
                    self.client.report(self.worker_id, [r.to_json() for r in failures], retry_for_s=lease_s)
                except ServiceError as exc:
                    log.error("could not report failed renders: %s", exc)
        self.batches += 1

    def _render_one(self, task: Task) -> Report | None:
        """Renders and uploads one video; returns the failure report when it could not."""
        try:
            with tempfile.TemporaryDirectory(prefix="voxevo-render-") as tmp:
                out = Path(tmp) / "video.mp4"
                info = render_job(task.config, task.genome, task.render or {}, out)
                if not info["matches"]:
                    log.warning(
                        "job %s: replayed fitness %r differs from the stored one",
                        task.job_id,
                        info["fitness"],
                    )
                self.client.upload_video(
                    task.job_id, self.worker_id, task.lease_token, out.read_bytes(), info["fitness"]
                )
        except ServiceError as exc:
            log.error("job %s: upload refused: %s", task.job_id, exc)
        except Exception:  # noqa: BLE001 - whatever broke the render, the server must hear of it
            return Report(
                task.job_id, task.lease_token, "failed", reason=traceback.format_exc()[-REASON_LIMIT:]
            )
        return None

    def _release(self, tasks: list[Task]) -> None:
        leases = [{"job_id": t.job_id, "lease_token": t.lease_token} for t in tasks]
        try:
            self.client.release(self.worker_id, leases)
        except ServiceError as exc:
            log.warning("could not release jobs (their leases will expire): %s", exc)


def _install_stop_handlers(stop: threading.Event) -> None:
    """SIGTERM and SIGINT ask the loop to stop after the batch in hand."""

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def worker_process(options: WorkerOptions, single_thread: bool) -> None:
    """Entry point of one worker process."""
    if single_thread:
        # several processes share the cores: each runs the engine's batch path on one thread
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(process)d %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # not one line per request
    stop = threading.Event()
    _install_stop_handlers(stop)
    WorkerLoop(options, stop=stop).run()


def run_workers(options: WorkerOptions, processes: int) -> int:
    """Run `processes` worker processes (in this process when 1) until SIGTERM/SIGINT.

    Returns:
        The exit code: 0, or 1 when a worker process died abnormally.
    """
    if processes <= 1:
        worker_process(options, single_thread=False)
        return 0
    ctx = mp.get_context("spawn")
    children = [
        ctx.Process(target=worker_process, args=(options, True), daemon=False) for _ in range(processes)
    ]
    for child in children:
        child.start()
    stop = threading.Event()
    _install_stop_handlers(stop)
    while not stop.is_set() and any(c.is_alive() for c in children):
        stop.wait(0.5)
    for child in children:
        if child.is_alive() and child.pid is not None:
            os.kill(child.pid, signal.SIGTERM)
    for child in children:
        child.join()
    return 0 if all(c.exitcode in (0, -signal.SIGTERM) for c in children) else 1
