"""Bad input to `voxevo simulate`, `evolve`, `submit` and `serve`: one error line, exit 2, no traceback."""

from __future__ import annotations

import base64
import os
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from server.local import LocalServer
from server.store import Store
from voxevo.cli import main

NOWHERE = "http://127.0.0.1:9"  # submit must refuse these files before it sends anything


def _vxa(structure=None, simulator="", environment="", density="1000") -> str:
    palette = (f"<Material><Name>soft</Name><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>{density}"
               "</Density></Mechanical></Material>")
    if structure is None:
        structure = _structure(2, 2, 1, "<Layer><![CDATA[1101]]></Layer>")
    return (f'<?xml version="1.0"?>\n<VXA Version="1.0">\n<Simulator>{simulator}</Simulator>\n'
            f"<Environment>{environment}</Environment>\n<VXC Version=\"0.94\"><Palette>{palette}</Palette>\n"
            f"{structure}\n</VXC>\n</VXA>\n")


def _structure(x, y, z, layers, compression="ASCII_READABLE") -> str:
    return (f'<Structure Compression="{compression}"><X_Voxels>{x}</X_Voxels><Y_Voxels>{y}</Y_Voxels>'
            f"<Z_Voxels>{z}</Z_Voxels><Data>{layers}</Data></Structure>")


def _deep_formula(depth: int) -> str:
    f = "<mtVAR>t</mtVAR>"
    for _ in range(depth):
        f = f"<mtABS>{f}</mtABS>"
    return f"<StopCondition><StopConditionFormula>{f}</StopConditionFormula></StopCondition>"


def _zlib_layer(mib: int) -> str:
    c, chunk = zlib.compressobj(6), b"\x01" * (1 << 20)
    return base64.b64encode(b"".join([c.compress(chunk) for _ in range(mib)] + [c.flush()])).decode()


def _one_error_line(capsys, command: str, path) -> str:
    out, err = capsys.readouterr()
    assert "Traceback" not in err and out == ""
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"voxevo {command}: error: {path}"), err
    return err


@pytest.fixture(autouse=True)
def _no_server_start(monkeypatch):
    """A `serve` that got past its checks would block: fail instead."""
    import uvicorn

    def refuse(*args, **kwargs):
        raise AssertionError("serve started although its input was bad")

    monkeypatch.setattr(uvicorn, "run", refuse)
    for name in [n for n in os.environ if n.startswith("VOXEVO_")]:
        monkeypatch.delenv(name)


# ---------------------------------------------------------------------------------------------------
# voxevo simulate


SIMULATE_CASES = {
    "density": (_vxa(density="1e-300"), "material 1 'soft': density = 1e-300 is outside the range"),
    "grid": (_vxa(_structure(100000, 100000, 1, "<Layer>1</Layer>")),
             "VXA/VXC/Structure: 100000 x 100000 x 1 = 10,000,000,000 cells is over the limit of 10,000,000"),
    "x_voxels": (_vxa(_structure("1e300", 1, 1, "<Layer>1</Layer>")),
                 "VXA/VXC/Structure/X_Voxels: 1e+300 voxels is over the limit"),
    "formula": (_vxa(simulator=_deep_formula(3000)), ("<mtABS> is nested 257 elements deep under "
                "VXA/Simulator/StopCondition/StopConditionFormula/..., deeper than the limit of 256")),
    "nested": (_vxa(environment="<a>" * 100_000 + "</a>" * 100_000),
               "<a> is nested 257 elements deep under VXA/Environment/a/a/..."),
    "zlib": (_vxa(_structure(2, 2, 1, f"<Layer>{_zlib_layer(32)}</Layer>", "ZLIB")),
             "VXA/VXC/Structure/Data/Layer[1]: the ZLIB layer inflates to more than the 4 bytes"),
    "latin1": (_vxa().replace("<Name>soft", "<Name>m\xe9").encode("latin-1"),
               ":5: malformed XML: the file is not UTF-8 (byte 0xe9 at offset"),
    "malformed": (_vxa()[:150], ":5: malformed XML: no element found"),
}


@pytest.mark.parametrize("case", sorted(SIMULATE_CASES))
def test_simulate_bad_vxa(tmp_path, capsys, case):
    text, needle = SIMULATE_CASES[case]
    path = tmp_path / f"{case}.vxa"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    assert main(["simulate", str(path), "--steps", "1"]) == 2
    err = _one_error_line(capsys, "simulate", path)
    assert needle in err
    assert f"{path}: {path}" not in err  # the file is named once


@pytest.mark.parametrize(("args", "needle"), [
    (["--time", "nan"], "--time nan: must be a finite number >= 0"),
    (["--steps", "-3"], "--steps -3: must be >= 0"),
    (["--dt-frac", "0"], "--dt-frac 0.0: must be a finite number > 0"),
])
def test_simulate_bad_options(tmp_path, capsys, args, needle):
    path = tmp_path / "ok.vxa"
    path.write_text(_vxa())
    assert main(["simulate", str(path), *args]) == 2
    assert needle in _one_error_line(capsys, "simulate", "")


@pytest.mark.parametrize(("name", "data", "needle"), [
    ("deep.yaml", ("a: " + "[" * 1000 + "]" * 1000).encode(), "nested too deeply to read"),
    ("deep.json", b"[" * 100_000 + b"]" * 100_000, "nested too deeply to read"),
    ("latin1.yaml", "name: r\xe9\n".encode("latin-1"), "not UTF-8 text (byte 0xe9 at offset 7)"),
])
def test_simulate_bad_scene_files(tmp_path, capsys, name, data, needle):
    path = tmp_path / name
    path.write_bytes(data)
    assert main(["simulate", str(path)]) == 2
    assert needle in _one_error_line(capsys, "simulate", path)


def test_simulate_a_directory(tmp_path, capsys):
    assert main(["simulate", str(tmp_path)]) == 2
    assert "is a directory, not a scene file" in _one_error_line(capsys, "simulate", tmp_path)


# ---------------------------------------------------------------------------------------------------
# voxevo evolve and voxevo submit: the same config files


CONFIG_CASES = {
    "latin1": ("name: r\xe9\n".encode("latin-1"), ":1: not UTF-8 text (byte 0xe9 at offset 7)"),
    "deep": (("a: " + "[" * 1000 + "]" * 1000).encode(), ":1: nested deeper than the limit of 64 levels"),
    "deep_block": ("".join("  " * i + "k:\n" for i in range(200)).encode() + b"  " * 200 + b"1\n",
                   ":65: nested deeper than the limit of 64 levels"),
    "inf": (b"task:\n  sim_time: .inf\n", ": task.sim_time: inf is not a finite number"),
    "list": (b"- population: 3\n", ": a run config must be a mapping, got list"),
    "aliases": (b"a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
                + b"".join(f"{b}: &{b} [{', '.join([f'*{a}'] * 10)}]\n".encode()
                           for a, b in zip("abcd", "bcde", strict=True)),
                ":4: more than 10,000 values (aliases expanded)"),
    "malformed": (b"population: [3\n", ": invalid YAML: while parsing a flow sequence"),
}


@pytest.mark.parametrize("command", ["evolve", "submit"])
@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_config_files_that_cannot_be_read(tmp_path, capsys, command, case):
    data, needle = CONFIG_CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_bytes(data)
    args = [command, str(path), *(["--local"] if command == "evolve" else ["--server", NOWHERE])]
    assert main(args) == 2
    assert needle in _one_error_line(capsys, command, path)


def test_evolve_refuses_a_huge_grid_and_a_directory(tmp_path, capsys):
    path = tmp_path / "grid.yaml"
    path.write_text("grid: {x: 10000, y: 10000, z: 10000}\n")
    assert main(["evolve", str(path), "--local"]) == 2
    assert "grid.x:" in _one_error_line(capsys, "evolve", path)
    assert main(["evolve", str(tmp_path), "--local"]) == 2
    assert "is a directory, not a YAML file" in _one_error_line(capsys, "evolve", tmp_path)


def test_submit_of_a_huge_grid_is_refused_by_the_server(tmp_path, capsys):
    path = tmp_path / "grid.yaml"
    path.write_text("grid: {x: 10000, y: 10000, z: 10000}\n")
    server = LocalServer(tmp_path / "s.sqlite")
    server.start()
    try:
        assert main(["submit", str(path), "--server", server.url]) == 2
    finally:
        server.stop()
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1
    assert err.startswith("voxevo submit: error: HTTP 422: config: grid.x:")


# ---------------------------------------------------------------------------------------------------
# voxevo serve


@pytest.mark.parametrize(("args", "needle"), [
    (["--lease-s", "0"], "--lease-s 0.0: Input should be greater than 0"),
    (["--lease-s", "-1"], "--lease-s -1.0: Input should be greater than 0"),
    (["--lease-s", "nan"], "--lease-s nan: Input should be a finite number"),
    (["--lease-s", "inf"], "--lease-s inf: Input should be a finite number"),
    (["--port", "70000"], "--port 70000: Input should be less than or equal to 65535"),
])
def test_serve_bad_settings(tmp_path, capsys, args, needle):
    assert main(["serve", "--db", str(tmp_path / "x.sqlite"), *args]) == 2
    assert needle in _one_error_line(capsys, "serve", "")
    assert not (tmp_path / "x.sqlite").exists()


def test_serve_bad_setting_from_the_environment(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VOXEVO_SWEEP_S", "-2")
    assert main(["serve", "--db", str(tmp_path / "x.sqlite")]) == 2
    assert "VOXEVO_SWEEP_S '-2': Input should be greater than 0" in _one_error_line(capsys, "serve", "")


def _truncated_db(tmp_path: Path) -> Path:
    path = tmp_path / "cut.sqlite"
    Store.open(path).close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


@pytest.mark.parametrize(("kind", "needle"), [
    ("garbage", "not an SQLite database (no SQLite header)"),
    ("truncated", "truncated SQLite database ("),
    ("directory", "is a directory, not an SQLite database file"),
])
def test_serve_bad_database(tmp_path, capsys, kind, needle):
    if kind == "garbage":
        db = tmp_path / "garbage.sqlite"
        db.write_bytes(bytes(range(256)) * 40)
    elif kind == "truncated":
        db = _truncated_db(tmp_path)
    else:
        db = tmp_path
    before = db.read_bytes() if db.is_file() else None
    assert main(["serve", "--db", str(db)]) == 2
    assert needle in _one_error_line(capsys, "serve", db)
    assert before is None or db.read_bytes() == before  # nothing written to it


def test_a_truncated_database_really_is_unusable(tmp_path):
    """What the header check spares the service: SQLite reports the damage only on use."""
    import sqlite3

    with pytest.raises(sqlite3.DatabaseError, match="malformed"):
        Store.open(_truncated_db(tmp_path))


# ---------------------------------------------------------------------------------------------------
# The whole process: one line on stderr, exit status 2


def test_as_a_process(tmp_path):
    vxa = tmp_path / "deep.vxa"
    vxa.write_text(_vxa(simulator=_deep_formula(3000)))
    yaml = tmp_path / "deep.yaml"
    yaml.write_text("a: " + "[" * 1000 + "]" * 1000)
    for args in (["simulate", str(vxa)], ["evolve", str(yaml), "--local"], ["serve", "--lease-s", "nan"]):
        env = {k: v for k, v in os.environ.items() if not k.startswith("VOXEVO_")}
        proc = subprocess.run([sys.executable, "-m", "voxevo", *args], capture_output=True, text=True,
                              timeout=120, cwd=tmp_path, env=env, check=False)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert proc.stderr.startswith(f"voxevo {args[0]}: error: ")


@pytest.mark.parametrize("url", ["127.0.0.1:8765", "localhost", "ftp://127.0.0.1:8765", "http://"])
@pytest.mark.parametrize("command", [["runs"], ["worker"], ["status", "1"]])
def test_a_server_url_without_scheme_or_host_is_one_error_line(url, command, capsys, monkeypatch):
    monkeypatch.delenv("VOXEVO_SERVER", raising=False)
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--server", url])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --server: {url!r} is not a server URL: it needs http:// or https:// and a host" in err
    assert "Traceback" not in err


def test_up_refuses_a_bad_config_before_it_makes_a_database(tmp_path, capsys):
    bad = tmp_path / "typo.yaml"
    bad.write_text("populaton: 3\n")
    db = tmp_path / "runs" / "up.sqlite"
    assert main(["up", str(bad), "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"voxevo up: error: {bad}: populaton: unknown field, did you mean 'population'?"]
    assert not db.exists() and not db.parent.exists()
