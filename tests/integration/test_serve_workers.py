"""`voxevo serve --workers N` with a token: its own workers claim with the server's token (a worker
without it would be refused for good), and SIGTERM stops them before the server exits. The replay
those workers record for the dashboard is tested in Chromium (tests/server/test_dashboard_workers.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import httpx
from service_helpers import ROOT, _env, wait_until

from server.local import free_port


def test_serve_runs_its_workers_with_its_token_and_stops_them(tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = tmp_path / "serve.log"
    cmd = [sys.executable, "-m", "voxevo", "serve", "--db", str(tmp_path / "t.sqlite"), "--port", str(port),
           "--token", "s3cret", "--workers", "2"]
    with log.open("w") as out:
        serve = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=out, stderr=out)
    try:
        def connected() -> list[dict]:
            assert serve.poll() is None, log.read_text()
            try:
                workers = httpx.get(f"{url}/workers", timeout=2.0).json()
            except httpx.HTTPError:
                return []
            return workers["data"] if workers["count"] == 2 else []

        workers = wait_until(connected, 60, "serve's two workers to claim")
        assert "refuses this worker" not in log.read_text()
    finally:
        serve.send_signal(signal.SIGTERM)
        code = serve.wait(60)
    assert code == 128 + signal.SIGTERM, log.read_text()
    assert "2 workers beside it" in log.read_text()
    for worker in workers:
        pid = int(worker["worker_id"].rsplit("-", 1)[1])  # worker ids are host-pid
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        raise AssertionError(f"worker {worker['worker_id']} outlived serve")
