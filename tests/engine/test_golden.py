"""A small golden trajectory: any change to the engine's numbers shows up here.

Regenerate on purpose only: `python -m pytest tests/engine/test_golden.py --update-golden`.
"""

from pathlib import Path

import numpy as np

from engine import STANDARD_GRAVITY, Actuation, Material, Scene, Simulation
from tests.engine.conftest import load

GOLDEN = Path(__file__).parents[1] / "golden" / "engine_trajectory.npz"


def _scene():
    grid = np.array([[[1, 2], [3, 1]], [[2, 0], [1, 3]], [[1, 1], [0, 2]]])  # (3, 2, 2), three materials
    common = dict(mu_static=0.8, mu_kinetic=0.4, zeta_collision=0.5, zeta_global=0.01)
    mats = [Material(youngs_modulus=1e6, cte=0.02, **common),
            Material(youngs_modulus=1e7, density=2e3, cte=-0.02, **common),
            Material(youngs_modulus=3e5, temp_phase=0.25, **common)]
    return Scene(grid, mats, voxel_size=0.01, gravity=STANDARD_GRAVITY, floor=True, collisions=True,
                 actuation=Actuation(amplitude=10.0, period=0.05),
                 boundary_conditions=[load((2, 0, 0), force=(2e-3, 0, 0))])


def _trajectory():
    sim = Simulation(_scene())
    pos, quat = [], []
    for _ in range(8):
        sim.step(250)
        pos.append(sim.positions.copy())
        quat.append(sim.orientations.copy())
    assert sim.status == "ok", sim.reason
    return np.array(pos), np.array(quat), sim.dt


def test_golden_trajectory(update_golden):
    pos, quat, dt = _trajectory()
    if update_golden:
        np.savez(GOLDEN, positions=pos, orientations=quat, dt=dt)
    assert GOLDEN.exists(), f"{GOLDEN} is missing: run with --update-golden"
    gold = np.load(GOLDEN)
    assert float(gold["dt"]) == dt
    np.testing.assert_allclose(pos, gold["positions"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(quat, gold["orientations"], rtol=0, atol=1e-12)
    assert np.abs(pos[-1] - pos[0]).max() > 1e-4  # the robot actually moved over the golden window
