"""`voxevo up` from start to end: the champion's files beside the database, the closing commands,
`--serve`, and what Ctrl-C says."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from service_helpers import ROOT, _env, done_jobs, rows, stop_process, wait_until

TINY_YAML = ("population: 4\ngenerations: 1\nseed: 2\ngrid: {x: 4, y: 4, z: 4}\n"
             "task: {sim_time: 0.3, settle_time: 0.1}\n")


def _up(*args: str) -> list[str]:
    return [sys.executable, "-m", "voxevo", "up", *args]


def _ctrl_c_default() -> None:
    """In the child before exec: Ctrl-C's default disposition, so its Python raises KeyboardInterrupt
    on SIGINT even when the tests run as a background job (which inherits SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_up_writes_the_champions_video_and_vxa_beside_the_database(tmp_path):
    from engine.vxa import read_vxa

    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_YAML)
    db = tmp_path / "runs" / "up.sqlite"
    out = subprocess.run(_up(str(config), "--db", str(db), "--workers", "1"), cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    text = out.stdout
    ((champion,),) = rows(db, "SELECT best_individual_id FROM run WHERE id = 1")
    mp4 = db.parent / "up-run1-champion.mp4"
    vxa = db.parent / "up-run1-champion.vxa"
    assert f"as MP4: {mp4}" in text and f"as VXA: {vxa}" in text and f"individual {champion}" in text
    head = mp4.read_bytes()[:12]
    assert head[4:8] == b"ftyp"  # an MP4 file, rendered by the run's own worker before it stopped
    ((video_path,),) = rows(db, "SELECT path FROM video WHERE individual_id = ? AND status = 'ready'", champion)
    assert mp4.read_bytes() == Path(video_path).read_bytes()  # the server's cached copy
    scene = read_vxa(vxa)
    ((voxels,),) = rows(db, "SELECT json_extract(metrics_json, '$.n_voxels') FROM individual WHERE id = ?",
                        champion)
    assert int((scene.grid > 0).sum()) == voxels
    # the total of the progress bar never moves: 4 + 1 x (4 children + 1 newcomer)
    bars = [line for line in text.splitlines() if line.startswith("[")]
    assert bars and all("/9  " in line for line in bars), bars
    # the closing lines name the commands that serve the results: the server and the worker
    assert f"voxevo serve --db {db}" in text and "voxevo worker --server http://127.0.0.1:8765" in text


def test_up_serve_keeps_the_server_up_after_the_run(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_YAML)
    db = tmp_path / "serve.sqlite"
    proc = subprocess.Popen(_up(str(config), "--db", str(db), "--workers", "1", "--fake-eval", "0.01", "--serve"),
                            cwd=ROOT, env=_env(), preexec_fn=_ctrl_c_default, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        lines: list[str] = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("serving run 1"):
                break
        assert lines and lines[-1].startswith("serving run 1"), "".join(lines)
        url = lines[-1].split("the dashboard is at ")[1].split("/ ")[0]
        assert httpx.get(f"{url}/runs/1", timeout=10).json()["status"] == "done"  # after the run, still up
        assert "(--fake-eval: no video of the champion)" in "".join(lines)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        stop_process(proc)


def test_ctrl_c_says_which_commands_carry_the_run_on(tmp_path):
    config = tmp_path / "long.yaml"
    config.write_text("population: 4\ngenerations: 50\nseed: 2\ngrid: {x: 4, y: 4, z: 4}\n")
    db = tmp_path / "stop.sqlite"
    proc = subprocess.Popen(_up(str(config), "--db", str(db), "--workers", "1", "--fake-eval", "0.2"),
                            cwd=ROOT, env=_env(), preexec_fn=_ctrl_c_default, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        wait_until(lambda: done_jobs(db) > 0, 60, "a first result")
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        stop_process(proc)
    assert proc.returncode == 130, out
    assert f"`voxevo serve --db {db}`" in out and "`voxevo worker --server http://127.0.0.1:8765`" in out
    assert rows(db, "SELECT status FROM run") == [("running",)]  # saved, to be carried on
