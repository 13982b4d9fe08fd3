"""A damped body put down on the floor comes to rest (issue 12).

Voxelyze's stop test for kinetic friction (physics.md section 7, kin + work <= 0 after the momentum
update) only catches a voxel that friction slows without turning round. A slow voxel whose friction
impulse mu_k N dt exceeds its momentum reverses instead; its friction then points along the new
displacement and the test misses it, so it rattles at the Nyquist frequency (velocity flipping sign
every step) with |v| -> mu_k N dt / 2m, a cycle that neither friction nor bond damping removes. The
floor voxels must stick: Coulomb friction holds a voxel whose velocity passes through zero.

Scenes: 1 cm voxels, density 1000, bond damping 1, contact damping 0.8, mu_s 1, mu_k 0.5, 1 g.
"""

import numpy as np

from engine import STANDARD_GRAVITY, Material, Scene, Simulation
from engine.layout import MV_K_PEN, MV_MU_K

S = 0.01  # m


def _scene(grid, youngs):
    mats = [Material(youngs_modulus=e, density=1e3, zeta_internal=1.0, zeta_collision=0.8, mu_static=1.0,
                     mu_kinetic=0.5) for e in youngs]
    return Scene(grid, mats, voxel_size=S, gravity=STANDARD_GRAVITY, floor=True)


def _settle(scene, time, sample=0.01):
    """Runs `time` s; returns the simulation, the KE peak (sampled every 50 steps while the body
    settles, the first 0.1 s) and (t, KE) samples every `sample` s."""
    sim = Simulation(scene)
    every = int(round(sample / sim.dt))
    peak, t, ke = 0.0, [], []
    while sim.time < time:
        if sim.time < 0.1:
            for _ in range(max(1, every // 50)):
                sim.step(50)
                peak = max(peak, sim.kinetic_energy())
        else:
            sim.step(every)
        assert sim.status == "ok", sim.reason
        t.append(sim.time)
        ke.append(sim.kinetic_energy())
    return sim, peak, np.array(t), np.array(ke)


def _floor_voxels(sim):
    return sim.voxel_index[:, 2] == 0


def test_one_material_block_settles():
    # before the fix: KE held at 4 % of its peak, 27 of the 36 floor voxels rattling
    sim, peak, t, ke = _settle(_scene(np.ones((6, 6, 6), int), [1e6]), 2.0)
    assert peak > 0
    last = t > t[-1] - 1.0
    assert ke[last].max() < 1e-6 * peak, (ke[last].max(), peak)
    assert sim.state.voxel_static[_floor_voxels(sim)].all()


def test_checkerboard_floor_voxels_stick():
    # the rattle sets in by 0.05 s and holds (2 % growth over 2 s before the fix): 1 s shows it
    i, j, k = np.indices((6, 6, 6))
    sim, peak, t, ke = _settle(_scene((i + j + k) % 2 + 1, [1e6, 1e9]), 1.0)
    floor = _floor_voxels(sim)
    assert sim.state.voxel_static[floor].all()
    # the energy the Nyquist rattle would hold: each sliding floor voxel at |v| = mu_k N dt / 2m
    mv = sim.model.mat_voxel[sim.model.voxel_mat[floor]]
    normal = mv[:, MV_K_PEN] * np.maximum(0.0, -sim.positions[floor, 2])
    m = sim.masses[floor]
    rattle = (0.5 * m * (mv[:, MV_MU_K] * normal * sim.dt / (2 * m)) ** 2).sum()
    v = sim.velocities[floor]
    floor_ke = 0.5 * (m * (v[:, 0] ** 2 + v[:, 1] ** 2)).sum()
    assert floor_ke < 1e-3 * rattle, (floor_ke, rattle)  # before the fix: 0.8 x rattle
    assert ke[-1] < 0.1 * rattle, (ke[-1], rattle, peak)


def test_checkerboard_comes_to_rest():
    """The issue's case in full: KE after 2 s is a tiny fraction of the settling peak and does not grow
    over the last second. Besides the friction rattle, this needs the rotation vector of a tiny link
    rotation (w rounded to 1) to be 2 (x, y, z), not 0: Voxelyze's dead zone below about 2e-8 rad made
    the coupled shear-bending stiffness non-symmetric, and with friction off KE grew from 6e-13 to
    1.5e-11 J over 2 s."""
    i, j, k = np.indices((6, 6, 6))
    sim, peak, t, ke = _settle(_scene((i + j + k) % 2 + 1, [1e6, 1e9]), 2.0)
    last = t > t[-1] - 1.0
    assert ke[last].max() < 1e-9 * peak, (ke[last].max(), peak)
    # not growing: the last quarter second holds no more than the quarter before it
    q4, q3 = ke[t > t[-1] - 0.25], ke[(t > t[-1] - 0.5) & (t <= t[-1] - 0.25)]
    assert q4.max() <= max(q3.max(), 1e-20), (q4.max(), q3.max())
