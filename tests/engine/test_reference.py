"""Checks the engine against the reference values of physics.md section 18 (numbers from Voxelyze)."""

import math

import numpy as np
import pytest

from engine import (
    DOF_ALL,
    DOF_RX,
    DOF_RY,
    DOF_RZ,
    DOF_X,
    DOF_Y,
    DOF_Z,
    STANDARD_GRAVITY,
    Material,
    Scene,
    Simulation,
)
from tests.engine.conftest import bar, clamp, load

REL = 1e-6


def rel(a, b):
    return abs(a - b) / abs(b)


def test_anchor_a_fixed_pair_under_force():
    mat = Material(youngs_modulus=1e6, density=1e3, zeta_internal=1.0, zeta_global=0.2)
    sc = bar(2, material=mat, dt_rule="reference",
             boundary_conditions=[clamp((0, 0, 0)), load((1, 0, 0), force=(-0.2, 0, 0.2))])
    sim = Simulation(sc)
    assert rel(sim.dt, 5.03292131e-6) < 1e-8
    sim.step(1)
    x, _, z = sim.positions[1]
    assert rel(x, 9.9493394053956738e-4) < REL and rel(z, 5.0660594604326716e-6) < REL
    sim.step(99)
    x, _, z = sim.positions[1]
    assert rel(x, 5.0364075559440017e-4) < REL and rel(z, 9.6095216028717074e-4) < REL
    np.testing.assert_allclose(sim.orientations[1], [0.68458156238309553, 0, -0.72893626912448195, 0], atol=1e-6)


def test_anchor_i_friction_on_floor():
    mat = Material(mu_static=1, mu_kinetic=0.5, zeta_collision=0.8, zeta_global=0.001)
    sc = bar(3, material=mat, floor=True, gravity=STANDARD_GRAVITY, dt_rule="reference",
             boundary_conditions=[load((2, 0, 0), force=(4e-5, 1e-5, 0))])
    sim = Simulation(sc)
    sim.step(1)
    assert rel(sim.positions[2, 0], 2.0000010132118513e-3) < REL
    assert rel(sim.positions[2, 1], 2.5330296284815397e-10) < 1e-5
    sim.step(999)
    x, y, z = sim.positions[2]
    assert rel(x, 2.0995489327971881e-3) < REL
    assert rel(y, 5.6706013741651584e-5) < REL
    assert rel(z, -4.9033253495335864e-9) < 1e-5  # tiny value: float32 floor terms dominate
    np.testing.assert_allclose(sim.orientations[2], [0.99987832258162135, 0, 0, 0.015599359966423487], atol=1e-6)


def test_anchor_e_collision_rest_height():
    grid = np.zeros((1, 1, 3), int)
    grid[0, 0, 0] = grid[0, 0, 2] = 1
    sc = Scene(grid, [Material(density=1e6, zeta_collision=0.5)], voxel_size=1e-3, gravity=STANDARD_GRAVITY,
               collisions=True, boundary_conditions=[clamp((0, 0, 0))], dt_rule="reference")
    sim = Simulation(sc)
    assert rel(sim.dt, 1.59154966e-4) < 1e-7
    sim.step(4000)
    assert rel(sim.positions[1, 2], 1.24509662e-3) < REL


def _static(sim, steps=20000):
    sim.step(steps)
    assert sim.status == "ok"
    return sim


def _pair(dofs_free, force=(0, 0, 0), torque=(0, 0, 0), axis=0):
    """Voxel 0 clamped, voxel 1 loaded with every DOF but `dofs_free` fixed."""
    mat = Material(zeta_global=0.1)
    free = (1, 0, 0) if axis == 0 else (0, 1, 0)
    sc = bar(2, axis=axis, material=mat, boundary_conditions=[
        clamp((0, 0, 0)), clamp(free, dofs=DOF_ALL & ~dofs_free), load(free, force, torque)])
    return _static(Simulation(sc))


@pytest.mark.parametrize(("free", "force", "axis", "expect"), [
    (DOF_X, (1e-3, 0, 0), 0, 1e-6),  # axial: k = a1 = E s = 1000 N/m
    (DOF_Y, (0, 1e-3, 0), 0, 1e-6),  # guided transverse: b1 = 12 E I / L^3 = 1000 N/m
    (DOF_Z, (0, 0, 1e-3), 0, 1e-6),
    (DOF_Y, (0, 1e-3, 0), 1, 1e-6),  # a Y link (axis permutation) along its own axis
])
def test_unit_statics_translation(free, force, axis, expect):
    sim = _pair(free, force=force, axis=axis)
    d = sim.positions[1] - sim.model.voxel_rest_pos[1]
    assert rel(np.abs(d).max(), expect) < 1e-3


@pytest.mark.parametrize(("free", "torque", "expect"), [
    (DOF_RX, (1e-9, 0, 0), 1.2e-5),  # torsion: a2 = G J / L
    (DOF_RY, (0, 1e-9, 0), 3e-6),  # bending, translation fixed: M = 2 b3 theta
    (DOF_RZ, (0, 0, 1e-9), 3e-6),
])
def test_unit_statics_rotation(free, torque, expect):
    sim = _pair(free, torque=torque)
    q = sim.orientations[1]
    angle = 2 * math.atan2(np.linalg.norm(q[1:]), q[0])
    assert rel(angle, expect) < 1e-3


def test_three_voxel_cantilever():
    sc = bar(3, material=Material(zeta_global=0.05),
             boundary_conditions=[clamp((0, 0, 0)), load((2, 0, 0), force=(0, 0, 5e-6))])
    sim = _static(Simulation(sc), 40000)
    assert rel(sim.positions[2, 2], 1.6e-7) < 2e-3


def test_axial_period():
    """Free vibration of the clamped pair along x: period 2 pi / sqrt(k / m) = 2 pi / sqrt(1e9) s."""
    sc = bar(2, material=Material(zeta_internal=0.0), dt_rule="reference",
             boundary_conditions=[clamp((0, 0, 0)), clamp((1, 0, 0), dofs=DOF_ALL & ~DOF_X)])
    sim = Simulation(sc)
    sim.set_motion(velocity=np.array([[0.0, 0.0, 0.0], [1e-7 * math.sqrt(1e9), 0.0, 0.0]]))
    xs = []
    for _ in range(2000):
        sim.step(1)
        xs.append(sim.positions[1, 0] - 1e-3)
    xs = np.array(xs)
    up = np.nonzero((xs[:-1] < 0) & (xs[1:] >= 0))[0]
    frac = up + (-xs[up]) / (xs[up + 1] - xs[up])
    period = np.diff(frac).mean() * sim.dt
    # symplectic Euler's discrete frequency: 2 asin(w dt / 2) / dt
    w = math.sqrt(1e9)
    expected = 2 * math.pi / (2 * math.asin(w * sim.dt / 2) / sim.dt)
    assert rel(period, expected) < 1e-4
    assert rel(period, 2 * math.pi / w) < 5e-3


def test_mass_and_inertia():
    sc = bar(1, s=0.01, material=Material(density=1234.0))
    sim = Simulation(sc)
    m = 1234.0 * 1e-6
    assert rel(sim.masses[0], m) < 1e-6
    assert rel(sim._inertia[0], m * 1e-4 / 6) < 1e-6


def test_composite_link_is_springs_in_series():
    """Two materials in series: link E is the harmonic mean (section 2.2)."""
    soft, stiff = Material(youngs_modulus=1e6, zeta_global=0.1), Material(youngs_modulus=4e6, zeta_global=0.1)
    grid = np.array([1, 2]).reshape(2, 1, 1)
    sc = Scene(grid, [soft, stiff], voxel_size=1e-3, boundary_conditions=[
        clamp((0, 0, 0)), clamp((1, 0, 0), dofs=DOF_ALL & ~DOF_X), load((1, 0, 0), force=(1e-3, 0, 0))])
    sim = _static(Simulation(sc))
    k = 2 * 1e6 * 4e6 / (1e6 + 4e6) * 1e-3
    assert rel(sim.positions[1, 0] - 1e-3, 1e-3 / k) < 1e-3


@pytest.mark.parametrize(("free", "force", "torque", "expect"), [
    (DOF_X, (1e-3, 0, 0), (0, 0, 0), 5e-7),  # axial
    (DOF_Y, (0, 1e-3, 0), (0, 0, 0), 5e-7),  # transverse
    (DOF_RX, (0, 0, 0), (1e-9, 0, 0), 6e-6),  # torsion
    (DOF_RZ, (0, 0, 0), (0, 0, 1e-9), 6e-6),  # bending: M = b3 theta when theta1 = -theta2
])
def test_free_free_pairs(free, force, torque, expect):
    """Equal and opposite loads on two voxels with the same DOF masks (section 18)."""
    neg = tuple(-v for v in force), tuple(-v for v in torque)
    sc = bar(2, material=Material(zeta_global=0.1), boundary_conditions=[
        clamp((0, 0, 0), dofs=DOF_ALL & ~free), clamp((1, 0, 0), dofs=DOF_ALL & ~free),
        load((0, 0, 0), *neg), load((1, 0, 0), force, torque)])
    sim = _static(Simulation(sc))
    if free in (DOF_X, DOF_Y):
        moved = np.abs(sim.positions - sim.model.voxel_rest_pos).max(axis=1)
    else:
        q = sim.orientations
        moved = 2 * np.arctan2(np.linalg.norm(q[:, 1:], axis=1), q[:, 0])
    np.testing.assert_allclose(moved, [expect, expect], rtol=1e-3)
