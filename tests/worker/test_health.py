"""The worker's health files (worker/health.py) and `voxevo worker --health-file/--check-health`, the
liveness probe of deploy/kubernetes/workers.yaml (issue 24)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.local import free_port
from worker.health import HealthBeat, check_health, clear_health

ROOT = Path(__file__).resolve().parents[2]


def _files(base: Path) -> list[Path]:
    return sorted(base.parent.glob(base.name + ".*"))


def test_no_file_is_unhealthy(tmp_path):
    (problem,) = check_health(tmp_path / "health")
    assert "no worker process has written" in problem


def test_a_fresh_file_is_healthy_and_a_stale_one_names_its_process(tmp_path):
    base = tmp_path / "health"
    beat = HealthBeat(base, every_s=60).start()
    try:
        assert beat.path == Path(f"{base}.{os.getpid()}")
        assert check_health(base, max_age_s=10) == []
        (problem,) = check_health(base, max_age_s=10, now=time.time() + 11)
        assert str(os.getpid()) in problem and "died or froze" in problem
    finally:
        beat.stop()


def test_the_thread_rewrites_the_file_and_stop_removes_it(tmp_path):
    base = tmp_path / "health"
    beat = HealthBeat(base, every_s=0.05).start()
    first = json.loads(beat.path.read_text())["written"]
    deadline = time.monotonic() + 10
    while json.loads(beat.path.read_text())["written"] == first and time.monotonic() < deadline:
        time.sleep(0.02)
    assert json.loads(beat.path.read_text())["written"] > first
    beat.stop()
    assert _files(base) == []


def test_without_a_path_it_writes_nothing(tmp_path):
    beat = HealthBeat(None).start()
    beat.stop()
    assert list(tmp_path.iterdir()) == []


def test_a_damaged_file_is_judged_by_its_time_and_clear_removes_leftovers(tmp_path):
    base = tmp_path / "health"
    Path(f"{base}.123").write_text("not json")
    assert check_health(base, max_age_s=10) == []
    assert len(check_health(base, max_age_s=10, now=time.time() + 11)) == 1
    Path(f"{base}.other").write_text("{}")  # not a process's file: neither judged nor cleared
    clear_health(base)
    assert _files(base) == [Path(f"{base}.other")]
    assert "no worker process" in check_health(base)[0]


def _check(base: Path, max_age_s: float) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "voxevo", "worker", "--health-file", str(base), "--check-health",
           "--health-max-age", str(max_age_s)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)


def _wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def test_the_probe_passes_while_workers_wait_for_a_server_and_fails_for_a_killed_process(tmp_path):
    base = tmp_path / "health"
    Path(f"{base}.999999").write_text("{}")  # left by a worker killed earlier: cleared at start
    unreachable = f"http://127.0.0.1:{free_port()}"  # no server: the workers back off and stay alive
    env = dict(os.environ, PYTHONPATH=str(ROOT), VOXEVO_HEALTH_EVERY_S="0.2")
    cmd = [sys.executable, "-m", "voxevo", "worker", "--server", unreachable, "--processes", "2",
           "--fake-eval", "0", "--health-file", str(base)]
    with (tmp_path / "worker.log").open("w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=log)
    try:
        files = _wait(lambda: len(_files(base)) == 2 and _files(base), 60, "both processes' health files")
        assert Path(f"{base}.999999") not in files
        healthy = _check(base, 3.0)
        assert healthy.returncode == 0, healthy.stdout
        assert healthy.stdout.startswith("healthy")
        victim = int(files[0].name.rsplit(".", 1)[1])
        os.kill(victim, signal.SIGKILL)  # the OOM killer's way: no clean stop, the file stays
        stale = _wait(lambda: (c := _check(base, 1.5)).returncode == 1 and c, 30, "the probe to fail")
        assert f"worker process {victim} died or froze" in stale.stdout
        assert str(files[1]) not in stale.stdout  # the living one is still healthy
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert _files(base) == [files[0]], "the process that stopped cleanly removed its file"


def test_check_health_needs_the_path():
    done = subprocess.run([sys.executable, "-m", "voxevo", "worker", "--check-health"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "--check-health needs --health-file" in done.stderr


@pytest.mark.parametrize("flag", ["--health-file", "--health-max-age"])
def test_the_flags_are_in_the_workers_help(flag):
    from voxevo.cli import build_parser

    assert flag in build_parser()._subparsers._group_actions[0].choices["worker"].format_help()
