"""End-to-end replays on loopback: a real server and a real-physics worker, then replay, video, report, export."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from service_helpers import ROOT, TINY_PHYSICS, Server, start_worker, stop_process, wait_until

SMALL = ["--width", "160", "--height", "120", "--fps", "10", "--duration", "1"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """A finished one-generation run with real physics; its server and worker keep running."""
    tmp = tmp_path_factory.mktemp("replay")
    server = Server(tmp / "r.sqlite", lease_s=30).start()
    worker = start_worker(server.url, tmp / "w.log", batch=4, fake_eval_s=None)
    try:
        run_id = server.submit(TINY_PHYSICS | {"generations": 1})
        assert server.wait_done(run_id, 180)["status"] == "done"
        yield server, run_id, tmp
    finally:
        stop_process(worker)
        server.stop()


def voxevo(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    """Runs the `voxevo` command in a subprocess."""
    cmd = [sys.executable, "-m", "voxevo", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)


def read_video(path: Path) -> tuple[list[np.ndarray], tuple[int, int]]:
    """Decodes an MP4 with the ffmpeg that imageio-ffmpeg ships: frames and (width, height)."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    width, height = next(reader)["size"]
    return [np.frombuffer(raw, np.uint8).reshape(height, width, 3) for raw in reader], (width, height)


def test_replayed_fitness_equals_the_stored_one_and_the_video_decodes(service, tmp_path):
    server, run_id, _ = service
    out = tmp_path / "champ.mp4"
    done = voxevo(
        "replay",
        "--server",
        server.url,
        "--run",
        str(run_id),
        "--rank",
        "1",
        "--out",
        str(out),
        "--gif",
        *SMALL,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "equal to 1e-09 relative" in done.stdout and "WARNING" not in done.stderr
    frames, size = read_video(out)
    assert size == (160, 120) and len(frames) == 11  # 1 s at 10 fps, both ends included
    assert not np.array_equal(frames[0], frames[-1])
    assert out.with_suffix(".gif").read_bytes()[:6] == b"GIF89a"


def test_a_changed_stored_fitness_is_reported_loudly(service, tmp_path):
    server, run_id, tmp = service
    best = httpx.get(f"{server.url}/runs/{run_id}/best", params={"k": 2}).json()["data"][1]
    conn = sqlite3.connect(tmp / "r.sqlite")
    conn.execute("UPDATE individual SET fitness = fitness * (1 + 1e-6) WHERE id = ?", (best["id"],))
    conn.commit()
    conn.close()
    args = [
        "replay",
        "--server",
        server.url,
        "--id",
        str(best["id"]),
        "--out",
        str(tmp_path / "x.mp4"),
        *SMALL,
    ]
    refused = voxevo(*args)
    assert refused.returncode == 3 and "DOES NOT REPRODUCE THE STORED FITNESS" in refused.stderr
    assert voxevo(*args, "--allow-mismatch").returncode == 0


def test_video_endpoint_renders_on_a_worker_then_serves_the_mp4(service, tmp_path):
    server, run_id, _ = service
    champion = server.run(run_id)["progress"]["best_individual_id"]
    url = f"{server.url}/individuals/{champion}/video"
    params = {"width": 160, "height": 120, "fps": 10, "duration": 1.0}
    assert httpx.get(url, params=params).status_code == 404  # reading asks for no render
    first = httpx.post(url, params=params)
    assert first.status_code == 202 and int(first.headers["retry-after"]) >= 1
    start = time.monotonic()
    answer = wait_until(
        lambda: (r := httpx.get(url, params=params)).status_code == 200 and r, 120, "the video"
    )
    assert answer.headers["content-type"] == "video/mp4" and time.monotonic() - start < 120
    path = tmp_path / "served.mp4"
    path.write_bytes(answer.content)
    frames, size = read_video(path)
    assert size == (160, 120) and len(frames) == 11
    assert not np.array_equal(frames[0], frames[-1])  # the robot moves


def test_fitness_png_and_report_files(service, tmp_path):
    server, run_id, _ = service
    png = httpx.get(f"{server.url}/runs/{run_id}/fitness.png")
    assert png.status_code == 200 and png.content.startswith(PNG_MAGIC)
    done = voxevo("report", str(run_id), "--server", server.url, "--out", str(tmp_path / "rep"))
    assert done.returncode == 0, done.stderr
    for name in ("fitness.png", "ancestry.png"):
        assert (tmp_path / "rep" / name).read_bytes().startswith(PNG_MAGIC)
    page = (tmp_path / "rep" / "report.md").read_text()
    assert "(fitness.png)" in page and "(ancestry.png)" in page and "/video" in page


def test_export_vxa_rereads_to_the_same_grid_and_replays(service, tmp_path):
    from engine.vxa import read_vxa

    server, run_id, _ = service
    champion = server.run(run_id)["progress"]["best_individual_id"]
    vxa, js = tmp_path / "champ.vxa", tmp_path / "champ.json"
    for out in (vxa, js):
        done = voxevo("export", "--server", server.url, "--id", str(champion), "--out", str(out))
        assert done.returncode == 0, done.stderr
    exported = json.loads(js.read_text())
    assert exported["genome"] and [m["index"] for m in exported["palette"]] == [1, 2, 3, 4]
    scene = read_vxa(vxa)
    assert np.array_equal(np.asarray(scene.grid), np.asarray(exported["grid"]))
    again = voxevo(
        "replay",
        str(vxa),
        "--out",
        str(tmp_path / "scene.mp4"),
        "--width",
        "64",
        "--height",
        "48",
        "--fps",
        "10",
        "--duration",
        "0.2",
    )
    assert again.returncode == 0, again.stderr
    assert len(read_video(tmp_path / "scene.mp4")[0]) == 3
