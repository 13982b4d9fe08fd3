"""Conservation laws and contact behaviour that any correct implementation must show."""

import numpy as np
import pytest

from engine import (
    DOF_ALL,
    DOF_Y,
    DOF_Z,
    STANDARD_GRAVITY,
    Actuation,
    BoundaryCondition,
    FractionBox,
    Material,
    Scene,
    Simulation,
    simulate,
    simulate_batch,
)
from engine.layout import LF_LARGE
from tests.engine.conftest import bar, clamp, load


def _block(shape, material=None, **kw):
    return Scene(np.ones(shape, int), [material or Material()], voxel_size=1e-3, **kw)


def test_free_fall_matches_half_g_t_squared():
    sim = Simulation(_block((2, 2, 2), gravity=STANDARD_GRAVITY))
    z0 = sim.com()[2]
    sim.step(20000)
    t = sim.time
    drop = z0 - sim.com()[2]
    assert abs(drop - 0.5 * STANDARD_GRAVITY * t * t) / drop < 1e-3


def _spin_block():
    """A 3x3x3 block spinning and translating with a slight deformation, no environment."""
    sim = Simulation(_block((3, 3, 3), Material(zeta_internal=1.0)))
    c = sim.com()
    w = np.array([30.0, -20.0, 50.0])
    rng = np.random.default_rng(3)
    sim.set_motion(velocity=np.cross(w, sim.positions - c) + [0.01, 0.02, -0.03] + rng.normal(0, 1e-3, (27, 3)),
                   angular_velocity=w)
    return sim


def test_free_body_conserves_linear_and_angular_momentum_with_bond_damping():
    sim = _spin_block()
    p0, l0 = sim.momentum()
    ke0 = sim.kinetic_energy()
    sim.step(20000)
    p1, l1 = sim.momentum()
    np.testing.assert_allclose(p1, p0, rtol=1e-9, atol=1e-15)
    # the linear beam model balances moments about the undeformed link, so L drifts at second order
    assert np.linalg.norm(l1 - l0) < 1e-5 * np.linalg.norm(l0)
    # bond damping removed the vibration, but the rigid spin it leaves alone keeps most of the energy
    assert 0.5 * ke0 < sim.kinetic_energy() < ke0


def test_undamped_free_body_keeps_its_energy():
    """No damping: the vibration's kinetic-energy peaks neither grow nor decay over many periods."""
    sim = Simulation(_block((3, 2, 2), Material(zeta_internal=0.0)))
    sim.set_motion(velocity=np.random.default_rng(5).normal(0, 1e-3, (12, 3)))
    ke = []
    for _ in range(4000):
        sim.step(5)
        ke.append(sim.kinetic_energy())
    first, last = max(ke[:2000]), max(ke[2000:])
    assert sim.status == "ok" and 0.9 < last / first < 1.1


def test_heated_free_bar_grows_by_cte_dt_l():
    cte, dtemp = 0.01, 5.0
    sc = bar(10, material=Material(cte=cte, zeta_global=0.05), actuation=Actuation(amplitude=0.0, base=dtemp))
    sim = Simulation(sc)
    sim.step(40000)
    length = sim.positions[-1, 0] - sim.positions[0, 0]
    grow = length - 9e-3
    assert abs(grow - cte * dtemp * 9e-3) / (cte * dtemp * 9e-3) < 0.01


def _sled(force):
    mat = Material(mu_static=0.8, mu_kinetic=0.5, zeta_collision=0.8, zeta_global=0.01)
    sc = _block((3, 3, 1), mat, floor=True, gravity=STANDARD_GRAVITY)
    sim = Simulation(sc)
    sim.step(20000)  # settle
    x0 = sim.com()[0]
    weight = 9 * 1e-6 * STANDARD_GRAVITY
    for i in range(9):
        sim.set_force(i, (force * weight / 9, 0, 0))
    sim.step(20000)
    return sim.com()[0] - x0


def test_block_on_floor_holds_below_static_friction_and_slides_above():
    assert abs(_sled(0.7)) < 1e-7  # below mu_s N: stuck
    assert _sled(0.9) > 1e-4  # above: slides


def test_dropped_bodies_do_not_pass_through_each_other():
    grid = np.zeros((3, 3, 8), int)
    grid[:, :, 0:2] = 1
    grid[:, :, 5:7] = 1
    mat = Material(zeta_collision=0.5, zeta_global=1e-4)
    sc = Scene(grid, [mat], voxel_size=1e-3, gravity=STANDARD_GRAVITY, floor=True, collisions=True)
    res = simulate(sc, time=0.1, record_every=0.001, record_state=True)
    assert res.ok
    upper, lower = np.asarray(res.voxels)[:, 2] >= 5, np.asarray(res.voxels)[:, 2] < 2
    z = res.trace.positions[:, :, 2]
    gap = z[:, upper].min(axis=1) - z[:, lower].max(axis=1)
    assert gap[-1] < 1.3e-3  # it fell 3 mm onto the lower block ...
    assert gap.min() > 0.5e-3  # ... and never passed through it (contact diameter 1.25 mm)


def test_without_collisions_bodies_interpenetrate():
    grid = np.zeros((2, 2, 6), int)
    grid[:, :, 0] = 1
    grid[:, :, 4] = 1
    sc = Scene(grid, [Material(zeta_global=1e-4, zeta_collision=0.5)], voxel_size=1e-3,
               gravity=STANDARD_GRAVITY, floor=True)
    res = simulate(sc, time=0.1)
    z = res.final_positions[:, 2]
    assert np.abs(z).max() < 1e-4  # both layers end up on the floor plane


def test_linked_neighbours_never_collide():
    """A straight bar on no floor with collisions on: its near lattice neighbours are excluded."""
    sim = Simulation(bar(12, material=Material(zeta_collision=1.0), collisions=True))
    sim.step(100)
    assert np.abs(sim.state.voxel_col).max() == 0.0
    assert sim.state.col_count.sum() == 0


def test_u_shape_arms_collide():
    grid = np.zeros((7, 1, 3), int)
    grid[:, 0, 0] = 1
    grid[0, 0, :] = 1
    grid[6, 0, :] = 1
    sc = Scene(grid, [Material(zeta_collision=1.0)], voxel_size=1e-3, collisions=True)
    sim = Simulation(sc)
    # the arms' tips are 6 voxels apart along x and 10 hops apart: move them into contact
    tips = [i for i, ijk in enumerate(sim.voxel_index) if tuple(ijk) in ((0, 0, 2), (6, 0, 2))]
    sim.state.voxel_pos[tips[1], 0] = sim.state.voxel_pos[tips[0], 0] + 1.0e-3
    sim.step(1)
    assert np.linalg.norm(sim.state.voxel_col[tips[0]]) > 0


def test_candidate_list_rebuilds_only_after_drift():
    grid = np.zeros((1, 1, 4), int)
    grid[0, 0, 0] = grid[0, 0, 3] = 1
    sim = Simulation(Scene(grid, [Material()], voxel_size=1e-3, collisions=True))
    sim.step(1)
    watch = sim.state.surf_watch.copy()
    sim.set_motion(velocity=np.array([[0, 0, 0], [0, 0, -1e-3 / (0.8 * 1e-3 * 1e3)]]) * 0 + [[0, 0, 0], [0, 0, -1.0]])
    sim.step(int(0.3e-3 / sim.dt))  # 0.3 mm: no rebuild yet
    np.testing.assert_array_equal(sim.state.surf_watch, watch)
    sim.step(int(0.3e-3 / sim.dt))  # past 0.5 mm: rebuilt
    assert not np.array_equal(sim.state.surf_watch, watch)


def test_partial_fix_and_prescribed_displacement():
    sc = bar(2, material=Material(zeta_global=0.1), boundary_conditions=[
        clamp((0, 0, 0), displacement=(0, 0, 1e-4)),
        clamp((1, 0, 0), dofs=DOF_Y | DOF_Z, displacement=(0, 0, 1e-4)), load((1, 0, 0), force=(1e-3, 1e-3, 1e-3))])
    sim = Simulation(sc)
    sim.step(20000)
    assert sim.positions[0, 2] == pytest.approx(1e-4, abs=1e-15)  # prescribed
    assert sim.positions[1, 1] == 0.0 and sim.positions[1, 2] == pytest.approx(1e-4, abs=1e-15)  # fixed DOFs hold
    assert sim.positions[1, 0] - 1e-3 == pytest.approx(1e-6, rel=1e-3)  # free DOF loaded


def test_fraction_box_regions_select_voxels():
    sc = _block((4, 2, 2), boundary_conditions=[BoundaryCondition(FractionBox(0, 0, 0, 0.25, 1, 1), fixed=DOF_ALL)])
    sim = Simulation(sc)
    fixed = sim.model.voxel_dof == DOF_ALL
    assert set(sim.voxel_index[fixed][:, 0]) == {0} and fixed.sum() == 4


def test_large_angle_switch_with_hysteresis():
    sc = bar(2, material=Material(zeta_global=0.5),
             boundary_conditions=[clamp((0, 0, 0)), clamp((1, 0, 0))])
    sim = Simulation(sc)
    ext = sim.model.voxel_ext
    for dz, expect in [(0.055e-3, False), (0.07e-3, True), (0.055e-3, True), (0.04e-3, False)]:
        ext[1, 8] = dz  # prescribed z displacement of voxel 1: turn ratio (|dy| + |dz|) / dx
        sim.step(2)
        assert bool(sim.state.link_flags[0] & LF_LARGE) == expect, dz


def test_actuation_phase_offsets_shift_the_temperature():
    phase = np.zeros((2, 1, 1))
    phase[1] = 0.25
    sc = bar(2, material=Material(cte=0.01), actuation=Actuation(amplitude=10.0, period=0.01), phase_offset=phase)
    sim = Simulation(sc)
    sim.step(1)
    t = 0.0  # temperatures are set for the start of the step
    np.testing.assert_allclose(sim.state.voxel_temp, [10 * np.sin(2 * np.pi * (t / 0.01)),
                                                      10 * np.sin(2 * np.pi * (t / 0.01 + 0.25))], atol=1e-12)


def test_dt_fraction_scales_the_step():
    a = Simulation(_block((2, 2, 2)))
    b = Simulation(_block((2, 2, 2), dt_frac=0.5))
    c = Simulation(_block((2, 2, 2), dt_rule="reference"))
    assert b.dt == pytest.approx(0.5 * a.dt)
    assert c.dt == pytest.approx(c.model.dt_reference)


def test_batch_equals_lone_runs():
    rng = np.random.default_rng(1)
    mats = [Material(cte=0.01, mu_static=1, mu_kinetic=0.5, zeta_collision=0.8, zeta_global=0.01),
            Material(youngs_modulus=5e6, mu_static=1, mu_kinetic=0.5, zeta_collision=0.8, zeta_global=0.01)]
    scenes = []
    for _ in range(3):
        g = rng.integers(0, 3, (4, 4, 3))
        g[:, :, 0] = 1
        scenes.append(Scene(g, mats, voxel_size=0.01, gravity=9.81, floor=True, collisions=True,
                            actuation=Actuation(amplitude=14, period=0.25)))
    batch = simulate_batch(scenes, time=0.02, record_every=0.005)
    for sc, b in zip(scenes, batch, strict=True):
        lone = simulate(sc, time=0.02, record_every=0.005)
        np.testing.assert_array_equal(lone.final_positions, b.final_positions)
        np.testing.assert_array_equal(lone.trace.com, b.trace.com)
