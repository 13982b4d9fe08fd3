"""A run config of tens of thousands of values is refused before it is validated, in milliseconds and a
few hundred bytes, and a config with many bad values lists the first few and counts the rest (issue 25,
item 5: a 120 KB YAML list of 60,000 values cost 5.7 s of server CPU and a 5.4 MB answer)."""

from __future__ import annotations

import re
import time

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for, snapshot

from evolution.config import MAX_ERRORS, ConfigError, load_run_config
from server.app import create_app

BOMB = "objectives: [" + ",".join(["1"] * 60_000) + "]\n"  # 120 KB


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(settings_for(tmp_path, evolution="evolution"))) as c:
        yield c


def _timed_post(client, **kwargs):
    start = time.process_time()
    answer = client.post("/runs", **kwargs)
    return answer, time.process_time() - start


@pytest.mark.parametrize(
    ("body", "detail"),
    [
        ({"json": {"config_yaml": BOMB}}, "config:1: more than 10,000 values (aliases expanded)"),
        ({"content": BOMB, "headers": {"content-type": "application/yaml"}}, "more than 10,000 values"),
        ({"json": {"config": {"objectives": [1] * 60_000}}},
         "config: objectives: a list of 60,000 values; a whole run config may hold 10,000"),
    ],
    ids=["config_yaml", "yaml body", "json config"],
)
def test_a_list_of_60000_values_is_refused_before_validation(client, tmp_path, body, detail):
    before = snapshot(tmp_path / "voxevo.sqlite")
    answer, cpu_s = _timed_post(client, **body)
    assert answer.status_code == 422 and detail in answer.json()["detail"], answer.text[:300]
    assert len(answer.content) < 500
    assert cpu_s < 1.0  # was 5.7 s; about 0.05 s here
    assert snapshot(tmp_path / "voxevo.sqlite") == before  # nothing written


def test_many_bad_values_list_the_first_few_and_count_the_rest(client):
    answer = client.post("/runs", json={"config": {"objectives": ["fitness"] + [1] * 5_000}})
    detail = answer.json()["detail"]
    assert answer.status_code == 422 and len(answer.content) < 2_000
    assert re.findall(r"objectives\.(\d+):", detail) == [str(i) for i in range(1, MAX_ERRORS + 1)]
    assert detail.endswith(f"and {5_000 - MAX_ERRORS:,} more errors (5,000 in all)")


def test_a_config_file_with_the_list_names_its_line_and_errors_stay_capped(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text("population: 4\n" + BOMB)
    start = time.process_time()
    with pytest.raises(ConfigError, match=r"bomb.yaml:2: more than 10,000 values"):
        load_run_config(path)
    assert time.process_time() - start < 1.0
    many = tmp_path / "many.yaml"
    many.write_text("objectives: [" + ", ".join(["x"] * 300) + "]\n")
    with pytest.raises(ConfigError) as refused:
        load_run_config(many)
    assert len(refused.value.errors) == MAX_ERRORS + 1
    assert refused.value.errors[-1] == "and 290 more errors (300 in all)"
