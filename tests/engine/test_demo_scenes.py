"""The paper's three demo scenes in scenes/: they load, run from the CLI and show their outcome."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine import Simulation, load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"
S = 0.01  # m, the demos' voxel size


def _sim(name):
    return Simulation(load_scene(SCENES / f"{name}.yaml"))


def _mean(sim, material, axis):
    return float(sim.positions[sim.voxel_material == material, axis].mean())


@pytest.mark.parametrize("name", ["resonant_kick", "sheet_over_sphere", "quadruped"])
def test_demo_runs_from_the_cli(name, tmp_path):
    out = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "voxevo", "simulate", str(SCENES / f"{name}.yaml"), "--time", "0.005",
           "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["status"] == "ok"


def test_resonant_beam_kicks_the_ball_into_the_pin():
    sim = _sim("resonant_kick")
    ball0, pin0 = _mean(sim, 3, 1), _mean(sim, 4, 1)
    res = sim.run(time=0.3)
    assert res.ok, res.reason
    assert _mean(sim, 3, 1) - ball0 > 8 * S  # measured 13.1 voxels toward the pin in 0.3 s
    assert _mean(sim, 4, 1) - pin0 > 4 * S  # measured 8.8: the pin was hit


def test_sheet_drapes_over_the_sphere():
    sim = _sim("sheet_over_sphere")
    res = sim.run(time=0.25)
    assert res.ok, res.reason
    z = sim.positions[sim.voxel_material == 1, 2]
    idx = sim.voxel_index[sim.voxel_material == 1]
    centre = z[(idx[:, 0] == 14) & (idx[:, 1] == 14)][0]
    edge = z[(idx[:, 0] == 0) | (idx[:, 0] == 29) | (idx[:, 1] == 0) | (idx[:, 1] == 29)]
    assert edge.max() < centre - 5 * S  # measured: every edge voxel 10.3 voxels below it at 0.25 s


def test_quadruped_walks():
    sim = _sim("quadruped")
    x0 = sim.com()[0]
    res = sim.run(time=1.0)
    assert res.ok, res.reason
    assert sim.com()[0] - x0 > 3 * S  # measured 4.3 voxels in 1 s (8.5 in the full 2 s demo)
