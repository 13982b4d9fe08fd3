"""Tests `voxevo simulate`: the JSON it writes, real files run to their stop condition, bad input."""

import json
from pathlib import Path

import pytest

from tests.engine.conftest import SHARED
from voxevo.cli import main

KEYS = {"status", "reason", "steps", "time", "dt", "voxels", "final_positions", "final_orientations", "trace",
        "wall_seconds"}


def _run(tmp_path, *args):
    out = tmp_path / "out.json"
    rc = main(["simulate", *map(str, args), "--out", str(out)])
    return rc, (json.loads(out.read_text()) if out.exists() else None)


def test_simulate_writes_the_documented_json(tmp_path):
    rc, doc = _run(tmp_path, Path(__file__).parents[2] / "scenes" / "quadruped.yaml", "--time", "0.02",
                   "--record-every", "0.005")
    assert rc == 0 and KEYS <= doc.keys() and doc["status"] == "ok" and doc["reason"] is None
    assert len(doc["voxels"]) == len(doc["final_positions"]) == len(doc["final_orientations"])
    assert doc["trace"]["t"][0] == 0.0 and doc["trace"]["t"][-1] == pytest.approx(doc["time"])
    assert len(doc["trace"]["t"]) == len(doc["trace"]["com"]) == len(doc["trace"]["kinetic_energy"]) >= 5
    assert doc["steps"] * doc["dt"] == pytest.approx(doc["time"])


FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "vxa"


@pytest.mark.parametrize(("name", "vxd", "expected"), [
    ("voxcad_cantilever.vxa", None, 0.5), ("voxcad_tension.vxa", None, None), ("evosoro_walker.vxa", None, 1.2),
    ("voxcraft/base.vxa", "voxcraft/robot.vxd", None)])
def test_every_fixture_runs_to_its_stop_condition(tmp_path, name, vxd, expected):
    rc, doc = _run(tmp_path, FIXTURES / name, *(["--vxd", FIXTURES / vxd] if vxd else []))
    assert rc == 0 and doc["status"] == "ok"
    if expected is not None:
        assert doc["time"] == pytest.approx(expected, abs=doc["dt"])
    elif name == "voxcad_tension.vxa":
        assert doc["steps"] == 20000  # StopConditionType 1
    else:
        assert doc["trace"]["com"][-1][2] < 0.02  # the formula: absolute COM z below 2 cm


@pytest.mark.shared
@pytest.mark.parametrize("name", ["evosoro/Example_1.vxa", "evosoro/Example_2.vxa", "evosoro/Example_no_actuation.vxa",
                                  "evosoro/Example_withPhaseOffset.vxa", "evosoro/SampleSimulation.vxa",
                                  "voxcraft-sim/base.vxa"])
def test_every_shared_file_runs_to_its_stop_condition(tmp_path, name):
    args = [SHARED / name]
    if name.startswith("voxcraft"):
        args += ["--vxd", SHARED / "voxcraft-sim" / "robot.vxd"]
    rc, doc = _run(tmp_path, *args)
    assert rc == 0 and doc["status"] == "ok"
    expected = {"evosoro/Example_2.vxa": 0.25, "evosoro/Example_withPhaseOffset.vxa": 3.24009463502,
                "voxcraft-sim/base.vxa": 1.0, "evosoro/SampleSimulation.vxa": 1.0}.get(name, 1.0)
    assert doc["time"] == pytest.approx(expected, abs=doc["dt"])


@pytest.mark.parametrize(("text", "needle"), [
    ("<VXA><VXC><Structure", "line"),  # malformed XML: where it broke
    ("""<VXA Version="1.0"><VXC><Palette><Material><Mechanical><Elastic_Mod>-5</Elastic_Mod><Density>1000</Density>
     </Mechanical></Material></Palette><Structure Compression="ASCII_READABLE"><X_Voxels>1</X_Voxels>
     <Y_Voxels>1</Y_Voxels><Z_Voxels>1</Z_Voxels><Data><Layer>1</Layer></Data></Structure></VXC></VXA>""",
     "Elastic_Mod"),
    ("""<VXA Version="1.0"><VXC><Palette><Material><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>1000</Density>
     </Mechanical></Material></Palette><Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels>
     <Y_Voxels>1</Y_Voxels><Z_Voxels>1</Z_Voxels><Data><Layer>121</Layer></Data></Structure></VXC></VXA>""",
     "Layer"),
])
def test_bad_files_exit_2_with_one_line(tmp_path, capsys, text, needle):
    bad = tmp_path / "bad.vxa"
    bad.write_text(text)
    rc, doc = _run(tmp_path, bad)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and doc is None
    assert len(err) == 1 and "bad.vxa" in err[0] and needle in err[0], err


def test_missing_file_and_diverged_run_exit_codes(tmp_path, capsys):
    rc, _ = _run(tmp_path, tmp_path / "nope.vxa")
    assert rc == 2 and "no such file" in capsys.readouterr().err
    scene = tmp_path / "fast.yaml"
    scene.write_text((Path(__file__).parents[2] / "scenes" / "quadruped.yaml").read_text())
    rc, doc = _run(tmp_path, scene, "--steps", "2000", "--dt-rule", "reference", "--dt-frac", "3.0")
    assert rc == 3 and doc["status"] == "diverged" and doc["reason"]
