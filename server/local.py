"""Runs everything on this machine for `voxevo up`: a loopback server, worker processes, progress, results."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

FINISHED = ("done", "failed", "cancelled")
QUICKSTART = "quickstart.yaml"
BAR_WIDTH = 24


def default_config() -> Path:
    """Find the embedded quickstart config: the package's data, the repo's configs/, or ./configs/.

    Raises:
        FileNotFoundError: none of them has it.
    """
    here = Path(__file__).resolve().parent
    for candidate in (
        here.parent / "voxevo" / "data" / QUICKSTART,
        here.parent / "configs" / QUICKSTART,
        Path.cwd() / "configs" / QUICKSTART,
    ):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no {QUICKSTART} found (looked in voxevo/data/ and configs/)")


def free_port() -> int:
    """A free loopback TCP port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class LocalServer:
    """The service on a free loopback port, in a thread of this process."""

    def __init__(self, db: Path, **settings: Any) -> None:
        import uvicorn

        from server.app import create_app
        from server.settings import ServerSettings

        self.port = free_port()
        self.settings = ServerSettings(db=db, host="127.0.0.1", port=self.port, **settings)
        config = uvicorn.Config(
            create_app(self.settings), host="127.0.0.1", port=self.port, log_level="warning"
        )
        self._server = uvicorn.Server(config)
        self._server.install_signal_handlers = lambda: None  # the command handles Ctrl-C itself
        self._thread = threading.Thread(target=self._server.run, name="voxevo-server", daemon=True)

    @property
    def url(self) -> str:
        """The base URL."""
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 30.0) -> None:
        """Start serving and wait until it accepts requests."""
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("the local server did not start")
            time.sleep(0.05)

    def stop(self) -> None:
        """Stop serving and wait for the thread."""
        self._server.should_exit = True
        self._thread.join(timeout=10.0)


def start_workers(url: str, processes: int, batch: int, fake_eval_s: float | None) -> list:
    """Start worker processes against `url`."""
    from worker.main import WorkerOptions, worker_process

    ctx = mp.get_context("spawn")
    options = WorkerOptions(server=url, batch=batch, fake_eval_s=fake_eval_s, parent_pid=os.getpid())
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
    p = run["progress"]
    total = max(p["evaluations_total"], 1)
    filled = int(BAR_WIDTH * min(p["evaluations_done"] / total, 1.0))
    best = "-" if p["best_fitness"] is None else f"{p['best_fitness']:.4g}"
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


def best_table(client: Any, run_id: int, k: int) -> str:
    """The k best individuals: rank, id, fitness, voxels, generation born, fitness at half dt."""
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


def run_up(config: Path | None, db: Path, workers: int, batch: int, k: int, fake_eval_s: float | None) -> int:
    """`voxevo up`: evolve one run locally from start to end and print the best designs.

    Returns:
        The exit code: 0 when the run is done, 1 when it failed, 130 on Ctrl-C.
    """
    from voxevo.cli import CliError
    from worker.client import ServiceClient, ServiceError

    path = config or default_config()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None
    server = LocalServer(db)
    server.start()
    children: list = []
    stop = threading.Event()
    client = ServiceClient(server.url)
    terminated, previous = _stop_on_sigterm()
    try:
        try:
            run = client.submit(text)
        except ServiceError as exc:
            raise CliError(f"{path}: {exc}") from None
        print(f"run {run['id']} ({path}) on {server.url} with {workers} workers; db {db}")
        children = start_workers(server.url, workers, batch, fake_eval_s)
        try:
            run = _watch(client, run["id"], stop)
        except KeyboardInterrupt:
            print(f"\ninterrupted; the run is saved in {db}: `voxevo serve --db {db}` resumes it")
            return 128 + signal.SIGTERM if terminated.is_set() else 130
        _summary(client, run, db, k)
        return 0 if run["status"] == "done" else 1
    finally:
        terminated.set()  # from here on SIGTERM only waits for the clean-up
        stop_workers(children)
        client.close()
        server.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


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
    run_id = run["id"]
    url = "http://127.0.0.1:8765"
    print(f"run {run_id}: {run['status']}" + (f" ({run['error']})" if run["error"] else ""))
    if run.get("warning"):
        print(f"warning: {run['warning']}")
    print(best_table(client, run_id, k))
    print(f"\nstored in {db.resolve()}; serve it with `voxevo serve --db {db}`, then open:")
    for path in (
        f"/runs/{run_id}",
        f"/runs/{run_id}/best?k={k}",
        f"/runs/{run_id}/generations",
        "/individuals/ID",
        "/individuals/ID/lineage",
        "/individuals/ID/scene.vxa",
        "/individuals/ID/video",
        f"/runs/{run_id}/fitness.png",
    ):
        print(f"  {url}{path}")
    champion = run["progress"]["best_individual_id"]
    if champion is not None:
        print(
            f"the champion's video: POST {url}/individuals/{champion}/video asks a worker to render it "
            "(with the token, if the server has one); then GET the same URL"
        )
