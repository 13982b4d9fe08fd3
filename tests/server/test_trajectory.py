"""Replay trajectories over the API (TestClient): POST requests one, a worker uploads it, GET reads it.

Like videos: 404 until asked for, 202 with Retry-After while its render job is open, one job however
often it is asked for, a stranger's upload refused for its lease before its bytes are looked at, a body
that is not a trajectory refused with the field named, a lost cache file recorded again. The bytes are
the worker's own encoding (worker.render.pack_trajectory) of a made-up motion, no engine needed.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server.app import create_app
from server.trajectories import BadTrajectory, read_header
from worker.render import pack_trajectory

SCENE = SimpleNamespace(
    voxel_size=0.01,
    floor=True,
    gravity=9.81,
    materials=[
        SimpleNamespace(name="soft", color=(0.0, 1.0, 1.0, 1.0)),
        SimpleNamespace(name="hard", color=(0.0, 0.0, 1.0, 1.0)),
    ],
)


def motion(frames: int = 4, voxels: int = 3) -> dict:
    """A row of voxels sliding along +x, each turning about z."""
    t = np.arange(frames) / 10.0
    index = np.stack([np.arange(voxels), np.zeros(voxels, int), np.zeros(voxels, int)], axis=1)
    positions = index[None, :, :] * 0.01 + np.stack([t, 0 * t, 0 * t], axis=1)[:, None, :]
    half = 0.5 * t
    quat = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=1)
    return {
        "times": t,
        "positions": positions,
        "orientations": np.broadcast_to(quat[:, None, :], (frames, voxels, 4)),
        "voxel_index": index,
        "voxel_material": [1 + v % 2 for v in range(voxels)],
        "status": "ok",
    }


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(settings_for(tmp_path, video_retry_after_s=3.0))) as c:
        run = c.post("/runs", json={"config": {"population": 4, "generations": 1}}).json()["id"]
        while jobs := c.post("/jobs/claim", json={"worker_id": "w", "limit": 16}).json()["data"]:
            reports = [
                {"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": 1.0 * j["id"]}
                for j in jobs
            ]
            c.post("/jobs/report", json={"worker_id": "w", "reports": reports})
        assert c.get(f"/runs/{run}").json()["status"] == "done"
        c.best_id = c.get(f"/runs/{run}/best", params={"k": 1}).json()["data"][0]["id"]
        yield c


def test_the_wire_format_round_trips_through_the_servers_check():
    data = pack_trajectory(SCENE, motion(5, 3), fps=10.0, duration=0.4, fitness=0.5)
    assert data[:4] == b"VXTR" and (8 + struct.unpack_from("<I", data, 4)[0]) % 4 == 0
    header = read_header(data)
    assert (header["frames"], header["voxels"], header["floor"], header["fitness"]) == (5, 3, True, 0.5)
    assert header["voxel_material"] == [1, 2, 1] and header["voxel_index"][2] == [2, 0, 0]
    floats = np.frombuffer(data, "<f4", offset=len(data) - 4 * 5 * (1 + 7 * 3))
    assert np.allclose(floats[5:][: 5 * 3 * 3].reshape(5, 3, 3), motion(5, 3)["positions"], atol=1e-7)


@pytest.mark.parametrize(
    "damage, field",
    [
        (lambda d: b"RIFF" + d[4:], "VXTR"),
        (lambda d: d[:-4], "frames of 3 voxels take"),
        (lambda d: d + bytes(4), "frames of 3 voxels take"),
        (lambda d: d[:-4] + struct.pack("<f", float("nan")), "non-finite"),
        (lambda d: d.replace(b'"voxel_material":[1,2,1]', b'"voxel_material":[1,2,7]'), "voxel_material"),
        (lambda d: d.replace(b'"frames":4', b'"frames":0'), "body.header.frames"),
    ],
)
def test_bad_uploads_are_refused_naming_the_problem(damage, field):
    with pytest.raises(BadTrajectory, match=field):
        read_header(damage(pack_trajectory(SCENE, motion(), fps=10.0, duration=0.3)))


def test_trajectory_is_pending_until_a_worker_uploads_it_then_served_from_the_cache(client, tmp_path):
    url = f"/individuals/{client.best_id}/trajectory"
    unasked = client.get(url)
    assert unasked.status_code == 404 and "request it with POST" in unasked.json()["detail"]
    first = client.post(url, params={"fps": 10})
    assert first.status_code == 202 and first.headers["retry-after"] == "3"
    assert client.post(url, params={"fps": 10}).json()["job_id"] == first.json()["job_id"]  # one job
    assert client.get(url, params={"fps": 10}).status_code == 202
    assert client.get(url).status_code == 404  # another fps is another trajectory

    (job,) = client.post("/jobs/claim", json={"worker_id": "r", "limit": 4}).json()["data"]
    spec = job["payload"]["render"]
    assert job["payload"]["kind"] == "render" and job["individual_id"] == client.best_id
    assert spec == {"format": "trajectory", "trajectory_id": first.json()["id"], "fps": 10.0,
                    "duration": 5.0, "stored_fitness": spec["stored_fitness"]}
    data = pack_trajectory(SCENE, motion(), fps=10.0, duration=0.3)
    upload = f"/jobs/{job['id']}/trajectory"
    lease = {"worker_id": "r", "lease_token": job["lease_token"], "fitness": 0.25}
    assert client.post(upload, params=lease | {"worker_id": "x"}, content=b"junk").status_code == 409
    bad = client.post(upload, params=lease, content=data[:-4])
    assert bad.status_code == 422 and "frames of 3 voxels" in bad.json()["detail"]
    assert client.get(url, params={"fps": 10}).status_code == 202  # nothing was written
    ack = client.post(upload, params=lease, content=data)
    assert ack.status_code == 200, ack.text
    assert ack.json() | {"trajectory_id": 0} == {"trajectory_id": 0, "job_id": job["id"], "bytes": len(data),
                                                 "frames": 4, "status": "ready"}

    served = client.get(url, params={"fps": 10})
    assert served.status_code == 200 and served.content == data
    assert served.headers["content-type"] == "application/vnd.voxevo.trajectory"
    state = client.post(url, params={"fps": 10})
    assert state.status_code == 200 and state.json()["fitness"] == 0.25 and state.json()["frames"] == 4
    cached = [p for p in (tmp_path / "voxevo-videos").iterdir() if p.suffix == ".vxtr"]
    assert [p.read_bytes() for p in cached] == [data]

    cached[0].unlink()  # a lost cache file: GET says so, POST records it again
    assert client.get(url, params={"fps": 10}).status_code == 404
    again = client.post(url, params={"fps": 10})
    assert again.status_code == 202 and again.json()["job_id"] != job["id"]


def test_a_trajectory_over_the_size_limit_is_refused_before_a_job_is_queued(tmp_path):
    with TestClient(create_app(settings_for(tmp_path, max_video_bytes=100_000))) as c:
        c.post("/runs", json={"config": {"population": 2, "generations": 0}})
        ind = c.get("/runs/1/best", params={"k": 1}).json()["data"] or [{"id": 1}]
        answer = c.post(f"/individuals/{ind[0]['id']}/trajectory", params={"fps": 120, "duration": 10})
        assert answer.status_code == 422 and answer.json()["detail"].startswith("fps, duration:")
        jobs = c.post("/jobs/claim", json={"worker_id": "w", "limit": 4}).json()["data"]
        assert [j["payload"]["kind"] for j in jobs if j["payload"]["kind"] == "render"] == []
