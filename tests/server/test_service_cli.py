"""The service commands: serve's bind check, submit/status/best against a live server, up's default config."""

from __future__ import annotations

import pytest

from server.local import LocalServer
from voxevo.cli import main
from voxevo.commands.service import _local_url
from voxevo.commands.up import default_config


def test_serve_refuses_a_public_bind_without_token(tmp_path, capsys):
    assert main(["serve", "--db", str(tmp_path / "x.sqlite"), "--host", "0.0.0.0"]) == 2
    assert "--insecure-public" in capsys.readouterr().err


def test_up_finds_the_embedded_quickstart_config():
    path = default_config()
    assert path.name == "quickstart.yaml" and path.is_file()


@pytest.fixture
def server(tmp_path):
    s = LocalServer(tmp_path / "c.sqlite", evolution="server.noop_evolution")
    s.start()
    yield s
    s.stop()


def test_submit_status_best(server, tmp_path, capsys):
    config = tmp_path / "run.yaml"
    config.write_text("population: 3\ngenerations: 0\n")
    assert main(["submit", str(config), "--server", server.url]) == 0
    assert "run 1 submitted" in capsys.readouterr().out
    assert main(["status", "1", "--server", server.url]) == 0
    assert "generation 0/0" in capsys.readouterr().out
    assert main(["best", "1", "-k", "2", "--server", server.url]) == 0
    assert "(no evaluated individual)" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("population: -1\n")
    assert main(["submit", str(bad), "--server", server.url]) == 2
    assert "population" in capsys.readouterr().err
    assert main(["status", "42", "--server", server.url]) == 2
    assert "run 42 not found" in capsys.readouterr().err


@pytest.mark.parametrize("workers", ["-1", "257"])
def test_serve_refuses_a_worker_count_out_of_range(tmp_path, capsys, workers):
    db = tmp_path / "x.sqlite"
    assert main(["serve", "--db", str(db), "--workers", workers]) == 2
    assert f"--workers {workers}: must be from 0 to 256" in capsys.readouterr().err
    assert not db.exists()  # refused before anything is written


@pytest.mark.parametrize(
    ("host", "url"),
    [("127.0.0.1", "http://127.0.0.1:8765"), ("0.0.0.0", "http://127.0.0.1:8765"), ("::", "http://[::1]:8765"),
     ("::1", "http://[::1]:8765"), ("10.1.2.3", "http://10.1.2.3:8765"), ("box.local", "http://box.local:8765")],
)
def test_serves_own_workers_reach_it_on_its_bound_address_or_loopback(host, url):
    assert _local_url(host, 8765) == url
