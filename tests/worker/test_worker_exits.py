"""How workers end: refused for good (exit 2, one line), with their parent, with SIGTERM to `voxevo up`;
and a heartbeat that goes on while the evaluation holds the GIL."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.local import free_port
from worker.main import WorkerLoop, WorkerOptions
from worker.runner import fake_evaluator

ROOT = Path(__file__).resolve().parents[2]


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), VOXEVO_EVOLUTION="server.noop_evolution", **extra)
    env.pop("VOXEVO_TOKEN", None)
    return env


def _wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def serve(tmp_path):
    """Start `voxevo serve` in a subprocess (its own GIL) on a fresh database; returns the URL."""
    procs = []

    def start(lease_s: float = 0.6, token: str | None = None) -> str:
        port = free_port()
        cmd = [sys.executable, "-m", "voxevo", "serve", "--db", str(tmp_path / "w.sqlite")]
        cmd += ["--port", str(port), "--lease-s", str(lease_s)] + (["--token", token] if token else [])
        log = (tmp_path / "server.log").open("a")
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=_env(VOXEVO_SWEEP_S="0.1"), stdout=log, stderr=log))
        url = f"http://127.0.0.1:{port}"

        def healthy() -> bool:
            try:
                return httpx.get(url + "/health", timeout=1.0).status_code == 200
            except httpx.HTTPError:
                return False

        _wait(healthy, 30, "the server")
        return url

    yield start
    for p in procs:
        p.terminate()
        p.wait(10)


def _submit(url: str, population: int, token: str | None = None) -> None:
    body = {"config": {"population": population, "generations": 0, "reevaluate_best": False}}
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    assert httpx.post(url + "/runs", json=body, headers=headers, timeout=30).status_code == 201


def _worker(url: str, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "voxevo", "worker", "--server", url, "--fake-eval", "0.01", *args]
    return subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=60)


def _children(pid: int) -> list[int]:
    """The processes `pid` spawned (multiprocessing's resource tracker left out)."""
    try:
        kids = [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []
    return [k for k in kids if b"resource_tracker" not in _cmdline(k)]


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except FileNotFoundError:
        return b""


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited


def test_a_wrong_token_or_a_refused_batch_ends_the_worker_with_one_line(serve):
    url = serve(token="secret")
    for args, reason in (
        (("--token", "wrong", "--processes", "1"), "HTTP 403"),
        (("--processes", "2"), "HTTP 401"),
        (("--token", "secret", "--batch", "5000", "--processes", "2"), "HTTP 422"),
    ):
        out = _worker(url, *args)
        assert out.returncode == 2, (args, out.stderr)
        # the start line ("N processes pulling batches ..."), then the reason in one line, no traceback
        lines = out.stderr.strip().splitlines()
        errors = [line for line in lines if "error" in line.lower() or "Traceback" in line]
        assert len(errors) == 1 and errors[0] == lines[-1], out.stderr
        assert lines[-1].startswith("voxevo worker: error:"), out.stderr
        assert reason in lines[-1] and "refuses this worker" in lines[-1]
        assert len(lines) <= 2 and all(line.startswith("voxevo worker:") for line in lines), out.stderr


def test_heartbeats_go_on_while_the_evaluation_holds_the_gil(serve):
    url = serve(lease_s=0.6)
    _submit(url, 2)
    libc = ctypes.PyDLL(None)  # a PyDLL call keeps the GIL, as the engine's Numba kernels do

    def gil_holding(config, genomes, dt_scale):
        libc.usleep(ctypes.c_uint(2_000_000))  # 2 s, more than three leases, without a bytecode
        return fake_evaluator()(config, genomes, dt_scale)

    loop = WorkerLoop(WorkerOptions(url, batch=2, max_batches=1), evaluator=gil_holding)
    assert loop.run() == 1
    run = httpx.get(url + "/runs/1").json()
    assert run["status"] == "done" and run["progress"]["evaluations_done"] == 2
    jobs = httpx.post(url + "/jobs/claim", json={"worker_id": "probe"}).json()["data"]
    assert jobs == []  # nothing was requeued: the leases never ran out


def test_a_killed_worker_takes_its_heartbeat_and_evaluator_processes_with_it(serve, tmp_path):
    url = serve(lease_s=1.0)
    _submit(url, 1)
    cmd = [sys.executable, "-m", "voxevo", "worker", "--server", url, "--processes", "1"]
    log = (tmp_path / "doomed.log").open("w")
    doomed = subprocess.Popen(cmd + ["--fake-eval", "60"], cwd=ROOT, env=_env(), stdout=log, stderr=log)
    try:
        _wait(lambda: httpx.get(url + "/runs/1").json()["progress"]["jobs_leased"] == 1, 30, "the claim")
        helpers = _children(doomed.pid)
        assert len(helpers) == 2  # the heartbeat and the evaluator (sleeping in its batch)
        time.sleep(1.5)
        assert httpx.get(url + "/runs/1").json()["progress"]["jobs_leased"] == 1  # heartbeats keep it
        os.kill(doomed.pid, signal.SIGKILL)
        doomed.wait(10)
        _wait(lambda: not any(_alive(h) for h in helpers), 5, "the helper processes to notice")
        _wait(lambda: httpx.get(url + "/runs/1").json()["progress"]["jobs_queued"] == 1, 10, "the expiry")
    finally:
        if doomed.poll() is None:
            doomed.kill()


def test_sigterm_to_voxevo_up_stops_its_workers(tmp_path):
    config = tmp_path / "long.yaml"
    config.write_text("population: 8\ngenerations: 50\nseed: 2\ngrid: {x: 4, y: 4, z: 4}\n")
    cmd = [sys.executable, "-m", "voxevo", "up", str(config), "--db", str(tmp_path / "up.sqlite")]
    cmd += ["--workers", "2", "--fake-eval", "0.2"]
    up = subprocess.Popen(
        cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        workers = _wait(lambda: len(_children(up.pid)) >= 2 and _children(up.pid), 60, "the workers")
        _wait(lambda: all(_children(w) for w in workers), 60, "the workers' heartbeat processes")
        helpers = [h for w in workers for h in _children(w)]
        time.sleep(1.0)
        up.send_signal(signal.SIGTERM)
        out, _ = up.communicate(timeout=60)
        assert up.returncode == 128 + signal.SIGTERM, out
        assert "interrupted; the run is saved" in out
        assert not [p for p in workers + helpers if _alive(p)]  # no orphan goes on retrying
    finally:
        if up.poll() is None:
            up.kill()
