"""Bad input over the REST API: each request gets a 4xx whose message names the field, and the database
is unchanged (every table dumped before and after). Covers file names sent as configs, GETs that
would write, bodies without Content-Length, integers past 64 bits, deep nesting, non-UTF-8, NaN and
Infinity, empty configs and the resource limits."""

from __future__ import annotations

import asyncio
import json
import sqlite3
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server.app import BodyLimit, create_app

TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
YAML = {"content-type": "application/yaml"}
JSON = {"content-type": "application/json"}
BIG = 2**63
MP4 = b"\x00\x00\x00\x18ftypisom" + bytes(16)


def dump(db: Path) -> dict[str, list[tuple]]:
    """Every row of every table (whatever the migrations made)."""
    conn = sqlite3.connect(db)
    try:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        return {t: conn.execute(f'SELECT * FROM "{t}" ORDER BY rowid').fetchall() for t in tables}
    finally:
        conn.close()


@pytest.fixture
def noop(tmp_path):
    """A server with the physics-free evolution, a token and one finished-generation run (ids 1..)."""
    with TestClient(create_app(settings_for(tmp_path, token=TOKEN))) as c:
        assert (
            c.post("/runs", json={"config": {"population": 2, "generations": 1}}, headers=AUTH).status_code
            == 201
        )
        yield c, tmp_path / "voxevo.sqlite"


@pytest.fixture
def real(tmp_path):
    """A server with the real evolution (its config model and loader), no token."""
    with TestClient(create_app(settings_for(tmp_path, evolution="evolution"))) as c:
        yield c, tmp_path / "voxevo.sqlite"


def refused(client: TestClient, db: Path, status: int, needle: str, method: str, url: str, **kwargs) -> dict:
    """Send one request; it must answer `status` naming `needle` and write nothing."""
    before = dump(db)
    answer = client.request(method, url, **kwargs)
    assert answer.status_code == status, answer.text
    detail = answer.json()["detail"]
    assert needle in detail, detail
    assert dump(db) == before
    return answer.json()


DEEP = 1000
NOOP_CASES = [
    # integers past SQLite's 64 bits, in every place an integer goes
    ("id past 64 bits", 422, "run_id", "GET", f"/runs/{BIG}", {}),
    ("individual id past 64 bits", 422, "individual_id", "GET", f"/individuals/{BIG}/lineage", {}),
    ("scene id past 64 bits", 422, "individual_id", "GET", f"/individuals/{BIG}/scene.vxa", {}),
    ("offset past 64 bits", 422, "offset", "GET", "/runs", {"params": {"offset": BIG}}),
    (
        "job id in path",
        422,
        "job_id",
        "POST",
        f"/jobs/{BIG}/result",
        {"json": {"worker_id": "w", "lease_token": "t", "status": "ok", "fitness": 1.0}, "headers": AUTH},
    ),
    (
        "job id in body",
        422,
        "leases.0.job_id",
        "POST",
        "/jobs/heartbeat",
        {"json": {"worker_id": "w", "leases": [{"job_id": BIG, "lease_token": "t"}]}, "headers": AUTH},
    ),
    (
        "seed past 64 bits",
        422,
        "config.seed",
        "POST",
        "/runs",
        {"json": {"config": {"seed": BIG}}, "headers": AUTH},
    ),
    # nesting 1,000 deep
    (
        "deep JSON body",
        422,
        "body: nested",
        "POST",
        "/runs",
        {"content": "[" * DEEP + "]" * DEEP, "headers": JSON | AUTH},
    ),
    (
        "deep YAML config",
        422,
        "config:1: nested",
        "POST",
        "/runs",
        {"content": "a: " + "[" * DEEP + "]" * DEEP, "headers": YAML | AUTH},
    ),
    (
        "deep config in JSON",
        422,
        "body.config.a.0",
        "POST",
        "/runs",
        {"content": '{"config": {"a": ' + "[" * 40 + "]" * 40 + "}}", "headers": JSON | AUTH},
    ),
    (
        "deep metrics",
        422,
        "body.reports.0.metrics.m",
        "POST",
        "/jobs/report",
        {
            "content": '{"worker_id": "w", "reports": [{"job_id": 1, "lease_token": "t", "status": "ok", '
            '"fitness": 1, "metrics": {"m": ' + "[" * 900 + "]" * 900 + "}}]}",
            "headers": JSON | AUTH,
        },
    ),
    (
        "YAML alias bomb",
        422,
        "more than",
        "POST",
        "/runs",
        {
            "content": "a: &a [1,1,1,1,1,1,1,1,1,1]\n"
            + "".join(f"{k}: &{k} [{', '.join(['*' + p] * 10)}]\n" for p, k in zip("abcde", "bcdef", strict=True)),
            "headers": YAML | AUTH,
        },
    ),
    # not UTF-8
    (
        "non-UTF-8 JSON run",
        422,
        "body: not UTF-8",
        "POST",
        "/runs",
        {"content": b'{"config": {"name": "\xff"}}', "headers": JSON | AUTH},
    ),
    (
        "non-UTF-8 YAML run",
        422,
        "body: not UTF-8",
        "POST",
        "/runs",
        {"content": b"name: \xfe\n", "headers": YAML | AUTH},
    ),
    (
        "non-UTF-8 report",
        422,
        "body: not UTF-8",
        "POST",
        "/jobs/report",
        {"content": b'{"worker_id": "\xff"}', "headers": JSON | AUTH},
    ),
    (
        "lone surrogate",
        422,
        "body.config.name",
        "POST",
        "/runs",
        {"content": '{"config": {"name": "\\ud800"}}', "headers": JSON | AUTH},
    ),
    # NaN and Infinity
    (
        "NaN objective",
        422,
        "body.reports.0.objectives.age",
        "POST",
        "/jobs/report",
        {
            "content": '{"worker_id": "w", "reports": [{"job_id": 1, "lease_token": "t", "status": "ok", '
            '"fitness": 1, "objectives": {"age": NaN}}]}',
            "headers": JSON | AUTH,
        },
    ),
    (
        "Infinity metric",
        422,
        "body.metrics.x",
        "POST",
        "/jobs/1/result",
        {
            "content": '{"worker_id": "w", "lease_token": "t", "status": "ok", "fitness": 1, "metrics": '
            '{"x": -Infinity}}',
            "headers": JSON | AUTH,
        },
    ),
    (
        "NaN fitness",
        422,
        "body.fitness",
        "POST",
        "/jobs/1/result",
        {
            "content": '{"worker_id": "w", "lease_token": "t", "status": "ok", "fitness": NaN}',
            "headers": JSON | AUTH,
        },
    ),
    (
        "inf in YAML config",
        422,
        "config: fragility_threshold: inf is not a finite number",
        "POST",
        "/runs",
        {"content": "fragility_threshold: .inf\n", "headers": YAML | AUTH},
    ),
    (
        "nan in JSON config",
        422,
        "body.config.fragility_threshold",
        "POST",
        "/runs",
        {"content": '{"config": {"fragility_threshold": NaN}}', "headers": JSON | AUTH},
    ),
    (
        "NaN video fitness",
        422,
        "fitness",
        "POST",
        "/jobs/1/video",
        {"params": {"worker_id": "w", "lease_token": "t", "fitness": "nan"}, "content": MP4, "headers": AUTH},
    ),
    # empty configs: all defaults would be a 1,000-generation run
    (
        "empty YAML body",
        422,
        "config: a run config must be a mapping",
        "POST",
        "/runs",
        {"content": b"", "headers": YAML | AUTH},
    ),
    ("null YAML body", 422, "got nothing", "POST", "/runs", {"content": b"null", "headers": YAML | AUTH}),
    ("empty JSON body", 422, "body: empty", "POST", "/runs", {"content": b"", "headers": JSON | AUTH}),
    ("null config", 422, "exactly one", "POST", "/runs", {"json": {"config": None}, "headers": AUTH}),
    ("empty config", 422, "config: empty", "POST", "/runs", {"json": {"config": {}}, "headers": AUTH}),
    (
        "empty config_yaml",
        422,
        "got nothing",
        "POST",
        "/runs",
        {"json": {"config_yaml": ""}, "headers": AUTH},
    ),
    (
        "long name",
        422,
        "name",
        "POST",
        "/runs",
        {"content": "population: 2\n", "params": {"name": "n" * 300}, "headers": YAML | AUTH},
    ),
    # a GET writes nothing; a write needs the token
    ("video GET asks for nothing", 404, "request it with POST", "GET", "/individuals/1/video", {}),
    ("video POST without token", 401, "token", "POST", "/individuals/1/video", {}),
    (
        "video POST with a wrong token",
        403,
        "token",
        "POST",
        "/individuals/1/video",
        {"headers": {"Authorization": "Bearer nope"}},
    ),
]


@pytest.mark.parametrize(
    ("status", "needle", "method", "url", "kwargs"),
    [c[1:] for c in NOOP_CASES],
    ids=[c[0] for c in NOOP_CASES],
)
def test_bad_input_is_a_4xx_naming_the_field_and_writes_nothing(noop, status, needle, method, url, kwargs):
    client, db = noop
    refused(client, db, status, needle, method, url, **kwargs)
    assert client.get("/health").status_code == 200  # and the server answers the next request


def test_a_config_that_is_a_file_name_is_text_not_a_file(real, tmp_path):
    client, db = real
    existing = tmp_path / "run.yaml"
    existing.write_text("population: 2\ngenerations: 0\n")
    answers = set()
    for name in (str(existing), str(tmp_path / "missing.yaml")):
        for kwargs in ({"json": {"config_yaml": name}}, {"content": name, "headers": YAML}):
            body = refused(
                client, db, 422, "config: a run config must be a mapping", "POST", "/runs", **kwargs
            )
            answers.add(body["detail"])
    assert answers == {"config: a run config must be a mapping of fields, got a str"}  # exists or not


REAL_CASES = [
    (
        "newcomers over the limit",
        "config.newcomers: 20000 is over the limit 10000",
        {"newcomers": 20000, "generations": 1},
    ),
    (
        "population at the largest grid",
        "config.population: breeder cost per generation",
        {"population": 10000, "grid": {"x": 32, "y": 32, "z": 32}},
    ),
    (
        "run cost",
        "config.generations: run cost evaluations x grid cells x time steps",
        {"population": 1000, "generations": 100000, "grid": {"x": 10, "y": 10, "z": 10}},
    ),
    ("trace samples", "config.task.record_every", {"task": {"record_every": 1e-6}}),
    ("tiny time step", "run cost", {"sim": {"dt_frac": 0.001}, "generations": 10000, "population": 100}),
    (
        "inf sim_time",
        "config.task.sim_time: inf is not a finite number",
        {"task": {"sim_time": float("inf")}},
    ),
    ("seed past 64 bits", "config.seed", {"seed": BIG}),
]


@pytest.mark.parametrize(("needle", "config"), [c[1:] for c in REAL_CASES], ids=[c[0] for c in REAL_CASES])
def test_real_configs_over_the_limits_are_refused_by_name(real, needle, config):
    client, db = real
    body = json.dumps({"config": config}, allow_nan=True)
    refused(client, db, 422, needle, "POST", "/runs", content=body, headers=JSON)


def test_a_video_is_requested_by_post_with_the_token_and_read_by_get(noop):
    client, db = noop
    before = dump(db)
    for _ in range(3):
        assert client.get("/individuals/1/video").status_code == 404
    assert dump(db) == before
    asked = client.post("/individuals/1/video", headers=AUTH)
    assert asked.status_code == 202 and asked.json()["status"] == "pending"
    assert client.get("/individuals/1/video").status_code == 202


async def _send_through(limit_app: BodyLimit, chunks: list[bytes], headers: list) -> tuple[int, int, bool]:
    """Drive BodyLimit with a chunked body; returns (status, chunks it read, whether the app ran)."""
    read = 0
    ran = False
    sent: list[dict] = []

    async def receive():
        nonlocal read
        read += 1
        return {"type": "http.request", "body": chunks[read - 1], "more_body": read < len(chunks)}

    async def send(message):
        sent.append(message)

    async def app(scope, receive_, send_):
        nonlocal ran
        ran = True
        message = await receive_()
        assert message["body"] == b"".join(chunks) and not message["more_body"]
        await send_({"type": "http.response.start", "status": 200, "headers": []})
        await send_({"type": "http.response.body", "body": b""})

    limit_app.app = app
    scope = {"type": "http", "method": "POST", "path": "/runs", "headers": headers}
    await limit_app(scope, receive, send)
    return sent[0]["status"], read, ran


def test_a_chunked_body_is_cut_at_the_limit_and_the_token_checked_before_reading():
    guard = BodyLimit(None, max_bytes=1000, token=TOKEN)
    auth = [(b"authorization", f"Bearer {TOKEN}".encode())]
    many = [b"x" * 100] * 1000  # 100 kB in 100-byte chunks, no Content-Length
    status, read, ran = asyncio.run(_send_through(guard, many, auth))
    assert (status, read, ran) == (413, 11, False)  # stopped at the first chunk past 1,000 bytes
    status, read, ran = asyncio.run(_send_through(guard, many, []))
    assert (status, read, ran) == (401, 0, False)  # no token: not a byte read
    status, read, ran = asyncio.run(_send_through(guard, many[:5], auth))
    assert (status, read, ran) == (200, 5, True)  # within the limit: the app gets the whole body
    declared = auth + [(b"content-length", b"5000")]
    status, read, ran = asyncio.run(_send_through(guard, many, declared))
    assert (status, read, ran) == (413, 0, False)
