"""Validates the beam model against Euler-Bernoulli theory and the discrete chain (paper Tables 1-2)."""

import math

import numpy as np

from engine import DOF_ALL, BoundaryCondition, Box, Material, Scene, Simulation
from tests.engine.conftest import bar, clamp, load
from voxevo.tools.speed_error import chain_frequencies, peak_frequency

S = 1e-3
E = 1e6


def _settle(sim, max_time, tol=1e-14):
    """Runs until the kinetic energy stays below tol (statics; global damping near critical)."""
    chunk = max(1, int(0.005 / sim.dt))
    while sim.time < max_time:
        sim.step(chunk)
        if sim.kinetic_energy() < tol:
            break
    assert sim.status == "ok"
    return sim


def test_thin_cantilever_matches_euler_bernoulli():
    """20x1x1, 1 mm, E = 1 MPa, 0.03 mN at the tip: PL^3 / 3EI with L = 19 mm (Table 1).

    Slender beams ring for tens of seconds with the default damping, so this static test uses
    global damping near critical for the first mode (zeta_g = 0.003).
    """
    sc = bar(20, material=Material(zeta_global=0.003),
             boundary_conditions=[clamp((0, 0, 0)), load((19, 0, 0), force=(0, 0, -3e-5))])
    sim = _settle(Simulation(sc), 2.0)
    eb = 3e-5 * (19 * S) ** 3 / (3 * E * S**4 / 12)
    tip = -sim.positions[19, 2]
    assert abs(tip - eb) / eb < 0.01
    assert abs(tip - 0.8215e-3) / 0.8215e-3 < 2e-3  # the C++ reference's figure


def test_thick_cantilever_direct_stiffness():
    """10x5x5, 0.1 N spread over the free face: within 3% of 0.546 mm (reference 0.5438, nu = 0)."""
    grid = np.ones((10, 5, 5), int)
    sc = Scene(grid, [Material(zeta_global=0.05)], voxel_size=S, boundary_conditions=[
        BoundaryCondition(Box((0, 0, 0), (1, 5, 5)), fixed=DOF_ALL),
        BoundaryCondition(Box((9, 0, 0), (10, 5, 5)), force=(0, 0, -0.1), split=True)])
    sim = _settle(Simulation(sc), 0.5, tol=1e-12)
    face = sim.model.voxel_index[:, 0] == 9
    tip = (sim.model.voxel_rest_pos[face, 2] - sim.positions[face, 2]).mean()
    assert abs(tip - 0.546e-3) / 0.546e-3 < 0.03


def test_chain_eigenfrequencies_are_the_reference_values():
    f = chain_frequencies(19)
    np.testing.assert_allclose(f, [13.43, 83.77, 232.6], rtol=5e-4)
    assert f[0] < 3.516 / (2 * math.pi) * math.sqrt(E * S**4 / 12 / (1e3 * S**2)) / (19 * S) ** 2


def test_thin_beam_modal_frequencies():
    """Struck at the tip, undamped: FFT of tip z gives the discrete chain's modes within 0.5%."""
    sc = bar(20, material=Material(zeta_internal=0.0), boundary_conditions=[clamp((0, 0, 0))])
    sim = Simulation(sc)
    sim.set_motion(velocity=np.outer(np.arange(20) ** 1.5 / 19**1.5, [0, 0, 1e-3]))  # excites all modes
    sim.state.voxel_mom[-1, 2] += 1e-9  # the strike at the tip
    every = 10
    zs = np.empty(int(1.5 / (sim.dt * every)))
    for i in range(len(zs)):
        sim.step(every)
        zs[i] = sim.positions[19, 2]
    assert sim.status == "ok"
    expected = chain_frequencies(19)
    for f_ref in expected:
        f = peak_frequency(zs, sim.dt * every, 0.7 * f_ref, 1.3 * f_ref)
        assert abs(f - f_ref) / f_ref < 0.005, (f, f_ref)
