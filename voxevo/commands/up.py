"""Provides `voxevo up`: a loopback server, worker processes, progress and results, all on this machine."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from server import DEFAULT_PORT
from voxevo.commands.common import DEFAULT_SERVER, CliError

FINISHED = ("done", "failed", "cancelled")
QUICKSTART = "quickstart.yaml"
BAR_WIDTH = 24


def default_config() -> Path:
    """Find the embedded quickstart config: the package's data, the repo's configs/, or ./configs/.

    Raises:
        FileNotFoundError: none of them has it.
    """
    package = Path(__file__).resolve().parents[1]  # voxevo/
    for candidate in (
        package / "data" / QUICKSTART,
        package.parent / "configs" / QUICKSTART,
        Path.cwd() / "configs" / QUICKSTART,
    ):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no {QUICKSTART} found (looked in voxevo/data/ and configs/)")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add `up` to the `voxevo` parser."""
    _add_up(subparsers)


def _add_up(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="the main job: evolve locally (server, workers, progress, best designs)",
                       description="Evolve one run on this machine: a local server on a SQLite file, one "
                       "worker per core, a progress line, then the best designs and their URLs.")
    p.add_argument("config", nargs="?", type=Path, help="run config (default: the quickstart config)")
    p.add_argument(
        "--db", type=Path, default=Path("runs/voxevo.sqlite"), help="SQLite file (default %(default)s)"
    )
    p.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: cores; 1 with --backend cuda)"
    )
    p.add_argument("--batch", type=int, default=None, help="jobs per claim (default 4; 1024 with --backend cuda)")
    p.add_argument(
        "--backend", choices=("cpu", "cuda"), default="cpu",
        help="where the workers' batches run: Numba's CPU threads (default) or an NVIDIA GPU (docs/gpu.md)",
    )
    p.add_argument("-k", type=int, default=5, help="best designs to print (default %(default)s)")
    p.add_argument(
        "--serve", action="store_true",
        help="after the run, keep the server, the dashboard and the workers up until Ctrl-C",
    )
    p.add_argument("--fake-eval", type=float, default=None, metavar="S", help=argparse.SUPPRESS)
    p.set_defaults(func=_up)


def _up(args: argparse.Namespace) -> int:
    from voxevo.commands.worker import backend_sizes

    workers, batch = backend_sizes(args.backend, args.workers, args.batch)
    return run_up(args.config, args.db, workers, batch, args.k, args.fake_eval, serve=args.serve,
                  backend=args.backend)



def start_workers(url: str, processes: int, batch: int, fake_eval_s: float | None, backend: str = "cpu",
                  token: str | None = None) -> list:
    """Start worker processes against `url` (with the server's `token`, if it has one), their batches
    run on `backend` ("cpu" or "cuda")."""
    from worker.main import WorkerOptions, worker_process

    ctx = mp.get_context("spawn")
    options = WorkerOptions(server=url, token=token, batch=batch, fake_eval_s=fake_eval_s,
                            parent_pid=os.getpid(), backend=backend)
    children = [ctx.Process(target=worker_process, args=(options, processes > 1)) for _ in range(processes)]
    for child in children:
        child.start()
    return children


def stop_workers(children: list, timeout_s: float = 60.0) -> None:
    """SIGTERM each worker (it finishes its batch) and wait; kill stragglers."""
    for child in children:
        if child.is_alive() and child.pid is not None:
            os.kill(child.pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for child in children:
        child.join(max(deadline - time.monotonic(), 0.1))
        if child.is_alive():
            child.kill()
            child.join()


def progress_line(run: dict[str, Any]) -> str:
    """One line: a bar over evaluations, the generation, evaluations done/total and the best fitness."""
    from evolution.units import fitness_text, run_unit

    p = run["progress"]
    total = max(p["evaluations_total"], 1)
    filled = int(BAR_WIDTH * min(p["evaluations_done"] / total, 1.0))
    best = fitness_text(p["best_fitness"], run_unit(run.get("config")))
    failed = f"  failed {p['failed']}" if p.get("failed") else ""
    return (
        f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] generation {p['generation']}/{p['generations']}  "
        f"evaluations {p['evaluations_done']}/{p['evaluations_total']}  best {best}  fragile {p['fragile']}"
        f"{failed}"
    )


def _voxels(individual: dict[str, Any]) -> str:
    metrics = individual.get("metrics") or {}
    for key in ("n_voxels", "voxels", "num_voxels"):
        if key in metrics:
            return str(metrics[key])
    grid = individual.get("grid")
    if grid is None:
        return "-"
    return str(sum(1 for plane in grid for row in plane for cell in row if cell))


def best_table(client: Any, run_id: int, k: int, unit: str | None = None) -> str:
    """The k best individuals: rank, id, fitness, voxels, generation born, fitness at half dt; the
    fitness columns in `unit` (the run's task unit, named under the table)."""
    rows = ["rank  id      fitness      voxels  born  fitness_half  fragile"]
    for rank, ind in enumerate(client.best(run_id, k), start=1):
        detail = client.individual(ind["id"])
        half = "-" if ind["fitness_half"] is None else f"{ind['fitness_half']:.6g}"
        fragile = "-" if ind["fragile"] is None else ("yes" if ind["fragile"] else "no")
        rows.append(
            f"{rank:<5} {ind['id']:<7} {ind['fitness']:<12.6g} {_voxels(detail):<7} {ind['born']:<5} "
            f"{half:<13} {fragile}"
        )
    if len(rows) == 1:
        rows.append("(no evaluated individual)")
    elif unit:
        rows.append(f"(fitness in {unit})")
    return "\n".join(rows)


def _watch(client: Any, run_id: int, stop: threading.Event) -> dict[str, Any]:
    """Print progress until the run ends (or Ctrl-C); returns the last run state."""
    tty = sys.stdout.isatty()
    last = ""
    while True:
        run = client.run(run_id)
        line = progress_line(run)
        if tty:
            print("\r" + line, end="", flush=True)
        elif line != last:
            print(line, flush=True)
        last = line
        if run["status"] in FINISHED or stop.wait(0.5):
            if tty:
                print()
            return run


def check_config(path: Path) -> None:
    """Refuses a config that the server would refuse (a bad field, a cost over the default limits),
    in the server's words, before anything is written.

    Raises:
        CliError: naming the file and each bad field.
    """
    from evolution.config import ConfigError, check_limits, load_run_config

    try:
        check_limits(load_run_config(path))
    except ConfigError as exc:
        message = str(exc)
        raise CliError(message if message.startswith(str(path)) else f"{path}: {message}") from None


def run_up(config: Path | None, db: Path, workers: int, batch: int, k: int, fake_eval_s: float | None,
           serve: bool = False, backend: str = "cpu") -> int:
    """`voxevo up`: evolve one run locally from start to end and print the best designs.

    On a first run it compiles the engine once, in one process, before the workers start. At the end
    its workers render the champion's video, written beside the database with its VXA; with `serve`
    the server (and dashboard) and the workers stay up until Ctrl-C.

    Returns:
        The exit code: 0 when the run is done, 1 when it failed, 130 on Ctrl-C.
    """
    from server.local import LocalServer, port_free
    from worker.client import ServiceClient, ServiceError

    path = config or default_config()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None
    check_config(path)  # before the server makes a database for a run that cannot start
    port = DEFAULT_PORT if serve and port_free(DEFAULT_PORT) else None
    server = LocalServer(db, port=port)
    server.start()
    children: list = []
    warm: WarmUp | None = None
    stop = threading.Event()
    client = ServiceClient(server.url)
    terminated, previous = _stop_on_sigterm()
    run_id = None
    try:
        try:
            run = client.submit(text)
        except ServiceError as exc:
            raise CliError(f"{path}: {exc}") from None
        run_id = run["id"]
        print(f"run {run_id} ({path}) on {server.url} with {workers} workers; db {db}", flush=True)
        try:
            if fake_eval_s is None:
                warm = WarmUp(run.get("config") or client.request("GET", f"/runs/{run_id}", 10.0).json()["config"])
                warm.wait_batch()
            children = start_workers(server.url, workers, batch, fake_eval_s, backend)
            run = _watch(client, run_id, stop)
            _summary(client, run, db, k)
            files = champion_files(client, run, db, warm, video=fake_eval_s is None)
            if serve:
                _serve_until_interrupted(server.url, run_id, files)
                return 0 if run["status"] == "done" else 1
            for line in closing_lines(run_id, db, run["progress"]["best_individual_id"]):
                print(line)
        except KeyboardInterrupt:
            if serve and run.get("status") in FINISHED:
                print("\nstopped")
                return 0 if run["status"] == "done" else 1
            print(f"\ninterrupted; the run is saved in {db} (run {run_id}). To carry it on: `voxevo serve --db {db}` "
                  f"and, beside it, `voxevo worker --server {DEFAULT_SERVER}`")
            return 128 + signal.SIGTERM if terminated.is_set() else 130
        return 0 if run["status"] == "done" else 1
    finally:
        terminated.set()  # from here on SIGTERM only waits for the clean-up
        if warm is not None:
            warm.stop()
        stop_workers(children)
        client.close()
        server.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


VIDEO_WAIT_S = 900.0  # the longest `up` waits for its champion's video


class WarmUp:
    """The engine's kernels compiled (or loaded from the cache) in one child process (voxevo/warmup.py).

    It compiles the evaluation (batch) kernels first: `wait_batch` blocks until then, showing the
    elapsed time when it takes more than a moment; then the replay kernels (lone Simulation) that the
    champion's video needs, in the background while the run goes on.
    """

    QUIET_S = 1.5  # a warm cache loads within this; no message then

    def __init__(self, config: dict[str, Any]) -> None:
        from voxevo.warmup import warm_engine

        ctx = mp.get_context("spawn")
        self._queue = ctx.SimpleQueue()
        self._proc = ctx.Process(target=warm_engine, args=(config, self._queue), daemon=True)
        self._proc.start()
        self.batch_s: float | None = None
        self.lone_s: float | None = None
        self.batch_compiled = self.lone_compiled = 0  # kernels each stage compiled (0: all loaded)
        self.error: str | None = None

    def _poll(self, what: str, timeout_s: float) -> bool:
        """Read the child's reports until `what` arrived (True) or `timeout_s` passed."""
        deadline = time.monotonic() + timeout_s
        while True:
            while not self._queue.empty():
                kind, value = self._queue.get()
                if kind == "batch":
                    self.batch_s, self.batch_compiled = value
                elif kind == "lone":
                    self.lone_s, self.lone_compiled = value
                else:
                    self.error = str(value).strip().splitlines()[-1]
            if self.error is not None or getattr(self, f"{what}_s") is not None:
                return True
            if not self._proc.is_alive():
                self.error = self.error or f"the compiling process exited with code {self._proc.exitcode}"
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)

    def _wait(self, what: str, message: str) -> None:
        if self._poll(what, self.QUIET_S):
            return
        tty = sys.stdout.isatty()
        print(message + ("" if tty else " ..."), end="" if tty else "\n", flush=True)
        start = time.monotonic()
        while not self._poll(what, 1.0):
            if tty:
                print(f"\r{message} ... {time.monotonic() - start:.0f} s", end="", flush=True)
        if self.error is not None:
            print(f"\r{message}: failed ({self.error}); the workers compile for themselves")
        else:  # the child's own measure of this stage, and whether it compiled or only loaded
            verb = "compiled" if getattr(self, f"{what}_compiled") else "loaded from the cache"
            print(f"\r{message}: {verb} in {getattr(self, f'{what}_s'):.0f} s" + " " * 8, flush=True)

    def wait_batch(self) -> None:
        """Block until the evaluation kernels are ready (a first run compiles them: about a minute)."""
        self._wait("batch", "loading the engine's evaluation kernels (a first run compiles them)")

    def wait_lone(self) -> None:
        """Block until the replay kernels are ready (compiled in the background meanwhile)."""
        self._wait("lone", "loading the engine's replay kernels (a first run compiles them)")

    def stop(self) -> None:
        """End the child if it still runs."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(5.0)


def champion_files(client: Any, run: dict[str, Any], db: Path, warm: WarmUp | None,
                   video: bool = True) -> dict[str, Path]:
    """Write the champion's VXA and (rendered by this run's workers) MP4 beside the database.

    Returns:
        {"vxa": path, "mp4": path} for what was written; each written path is printed.
    """
    from worker.client import ServiceError

    champion = run["progress"]["best_individual_id"]
    written: dict[str, Path] = {}
    if champion is None:
        return written
    stem = db.parent / f"{db.stem}-run{run['id']}-champion"
    try:
        vxa = client.request("GET", f"/individuals/{champion}/scene.vxa", 30.0)
        written["vxa"] = stem.with_suffix(".vxa")
        written["vxa"].write_bytes(vxa.content)
    except (ServiceError, OSError) as exc:
        print(f"the champion's VXA was not written: {exc}")
    if not video:
        print("(--fake-eval: no video of the champion)")
    else:
        if warm is not None:
            warm.wait_lone()
        mp4 = _render_video(client, champion)
        if mp4 is not None:
            written["mp4"] = stem.with_suffix(".mp4")
            try:
                written["mp4"].write_bytes(mp4)
            except OSError as exc:
                print(f"the champion's video was not written: {exc}")
                del written["mp4"]
    for kind, path in written.items():
        print(f"the champion (individual {champion}) as {kind.upper()}: {path}")
    return written


def _render_video(client: Any, champion: int) -> bytes | None:
    """Ask this run's workers for the champion's video and wait for it; None (and why) when it fails."""
    from worker.client import ServiceError

    url = f"/individuals/{champion}/video"
    tty = sys.stdout.isatty()
    t0 = time.monotonic()
    message = f"rendering the champion's video (individual {champion})"
    print(message + ("" if tty else " ..."), end="" if tty else "\n", flush=True)
    try:
        client.request("POST", url, 10.0)
        while time.monotonic() - t0 < VIDEO_WAIT_S:
            answer = client.request("GET", url, 10.0)
            if answer.status_code == 200 and answer.headers.get("content-type", "").startswith("video/"):
                print(f"\r{message}: done in {time.monotonic() - t0:.0f} s" + " " * 8)
                return answer.content
            if tty:
                print(f"\r{message} ... {time.monotonic() - t0:.0f} s", end="", flush=True)
            time.sleep(0.5)
        print(f"\r{message}: not ready after {VIDEO_WAIT_S:.0f} s")
    except ServiceError as exc:
        print(f"\r{message}: failed ({exc})")
    return None


def closing_lines(run_id: int, db: Path, champion: int | None) -> list[str]:
    """The commands that serve a stored run and what needs them (the end of `up` and `evolve`)."""
    url = DEFAULT_SERVER
    lines = [
        f"\nthe run is stored in {db}; to look at it:",
        f"  voxevo serve --db {db}      # then open {url}/ (dashboard), {url}/runs/{run_id}, {url}/docs",
        f"  voxevo report {run_id} --server {url}",
    ]
    if champion is not None:
        lines += [
            f"  voxevo export --server {url} --id {champion} --format vxa --out champion.vxa",
            f"  voxevo replay --server {url} --run {run_id} --rank 1 --out champion.mp4",
        ]
    lines.append(f"videos and 3D replays asked for through the server also need a worker beside it: "
                 f"voxevo worker --server {url}")
    return lines


def _serve_until_interrupted(url: str, run_id: int, files: dict[str, Path]) -> None:
    """`up --serve`: keep the server, the dashboard and the workers until Ctrl-C."""
    print(f"\nserving run {run_id}: the dashboard is at {url}/ (the API at {url}/docs); "
          "the workers stay for videos; Ctrl-C stops both", flush=True)
    while True:
        time.sleep(3600)


def _stop_on_sigterm() -> tuple[threading.Event, Any]:
    """Make SIGTERM stop `voxevo up` as Ctrl-C does (workers and server stopped, not orphaned).

    The handler raises KeyboardInterrupt in the main thread, so the same clean-up runs. Once the
    event is set (by a first SIGTERM, or when the clean-up begins) SIGTERM no longer interrupts.

    Returns:
        The event, and the previous handler to restore (None when not on the main thread).
    """
    terminated = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return terminated, None

    def handler(signum: int, _frame: object) -> None:
        if terminated.is_set():
            return
        terminated.set()
        raise KeyboardInterrupt

    return terminated, signal.signal(signal.SIGTERM, handler)


def _summary(client: Any, run: dict[str, Any], db: Path, k: int) -> None:
    from evolution.units import run_unit

    run_id = run["id"]
    print(f"run {run_id}: {run['status']}" + (f" ({run['error']})" if run["error"] else ""))
    if run.get("warning"):
        print(f"warning: {run['warning']}")
    print(best_table(client, run_id, k, run_unit(run.get("config"))))
    print(f"stored in {db.resolve()}", flush=True)
