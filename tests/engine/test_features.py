"""The step is compiled for what a scene uses: feature bits from the scene, and code compiled in for
a feature the scene leaves inert changes nothing but speed."""

import numpy as np
import pytest

from engine import Material, Scene, Simulation
from engine.batch import simulate_batch
from engine.layout import (
    F_ALL,
    F_COLLIDE,
    F_FIXED,
    F_FLOOR,
    F_GRAVITY,
    F_LOADS,
    F_MULTI,
    F_THERMAL,
)
from engine.scene import DOF_ALL, STANDARD_GRAVITY, Actuation, BoundaryCondition, Box

MAT = Material(youngs_modulus=1e6, density=1e3, mu_static=1.0, mu_kinetic=0.5)


def _scene(shape=(3, 3, 3), **kw):
    kw.setdefault("grid", np.ones(shape, np.int64))
    kw.setdefault("materials", [MAT])
    return Scene(voxel_size=0.01, **kw)


def _u_shape():
    g = np.zeros((5, 1, 3), np.int64)
    g[:, 0, 0] = 1
    g[0, 0, :] = 1
    g[4, 0, :] = 1
    return g


@pytest.mark.parametrize("kw, bits", [
    ({}, 0),
    ({"gravity": STANDARD_GRAVITY}, F_GRAVITY),
    ({"gravity": STANDARD_GRAVITY, "floor": True}, F_GRAVITY | F_FLOOR),
    ({"actuation": Actuation(amplitude=5.0, period=0.1)}, F_THERMAL),
    ({"boundary_conditions": [BoundaryCondition(where=Box((0, 0, 0), (1, 3, 3)), fixed=DOF_ALL)]}, F_FIXED),
    ({"boundary_conditions": [BoundaryCondition(where=Box((2, 0, 0), (3, 3, 3)), force=(0, 0, -1e-3))]}, F_LOADS),
    ({"grid": np.array([[[1, 2]]]), "materials": [MAT, Material(youngs_modulus=2e6)]}, F_MULTI),
    # only the second material is used: one material, no per-element lookups
    ({"grid": np.full((2, 1, 1), 2), "materials": [MAT, Material(youngs_modulus=2e6)]}, 0),
    ({"grid": _u_shape(), "collisions": True}, F_COLLIDE),
])
def test_feature_bits_follow_the_scene(kw, bits):
    assert Simulation(_scene(**kw)).features == bits


def test_unused_tables_are_left_empty_and_filled_on_demand():
    sim = Simulation(_scene())
    assert sim.model.voxel_ext.shape == (0, 12) and sim.state.voxel_col.shape == (0, 3)
    assert sim.model.voxel_nbr.shape == (0, 27) and sim.state.voxel_corner.shape == (0, 8, 3)
    sim.set_force(0, (0.0, 0.0, -1e-3))
    assert sim.features & F_LOADS and sim.model.voxel_ext.shape == (27, 12)
    sim.step(5)
    assert sim.velocities[0, 2] < 0.0  # the load acts
    with pytest.raises(Exception, match="unknown feature bits"):
        sim.features = F_ALL + 1


def _trajectory(scene, extra=0, steps=300, spin=True):
    sim = Simulation(scene)
    sim.features |= extra
    if spin:
        sim.set_motion(angular_velocity=(0.0, 2.0, 30.0))
    sim.step(steps)
    return sim


@pytest.mark.parametrize("kw", [
    {"gravity": STANDARD_GRAVITY, "floor": True},
    {"actuation": Actuation(amplitude=20.0, period=0.02), "materials": [Material(youngs_modulus=1e6, cte=0.01)]},
])
def test_inert_features_compiled_in_change_nothing(kw):
    """The scene's own kernels and the all-features kernels (extra features inert) agree bit for bit."""
    scene = _scene(**kw)
    own = _trajectory(scene)
    # zero weight, zero loads, no fixed DOF, amplitude 0, one material read through the lookup
    # tables, no collision pairs (the floor is tested apart: an inert floor needs a lifted body)
    extra = F_ALL & ~own.features & ~F_FLOOR
    full = _trajectory(scene, extra)
    assert full.features == own.features | extra
    np.testing.assert_array_equal(own.positions, full.positions)
    np.testing.assert_array_equal(own.orientations, full.orientations)
    np.testing.assert_array_equal(own.state.voxel_mom, full.state.voxel_mom)


def test_floor_compiled_in_far_above_the_floor_is_free_flight():
    scene = _scene(gravity=STANDARD_GRAVITY)
    own = _trajectory(scene, spin=False, steps=100)
    full = Simulation(scene)
    full.features |= F_FLOOR
    full.state.voxel_pos[:, 2] += 1.0
    full.step(100)
    np.testing.assert_array_equal(own.positions[:, :2], full.positions[:, :2])
    np.testing.assert_allclose(own.positions[:, 2] + 1.0, full.positions[:, 2], rtol=0, atol=1e-12)


def test_batch_with_mixed_features_equals_lone_runs():
    """Robots with different features share one batch (compiled for the union) and each matches its
    lone run, whose kernels hold only its own features."""
    scenes = [
        _scene(gravity=STANDARD_GRAVITY, floor=True, stop_steps=150),
        _scene(boundary_conditions=[BoundaryCondition(where=Box((0, 0, 0), (1, 3, 3)), fixed=DOF_ALL),
                                    BoundaryCondition(where=Box((2, 0, 0), (3, 3, 3)), force=(0, 0, -1e-2))],
               stop_steps=150),
        _scene(grid=_u_shape(), collisions=True, gravity=STANDARD_GRAVITY, floor=True, stop_steps=150),
        _scene(gravity=STANDARD_GRAVITY, drag=1000.0, stop_steps=150),  # a fluid: the corner pass, drag
    ]
    batch = simulate_batch(scenes)
    for scene, res in zip(scenes, batch, strict=True):
        alone = Simulation(scene).run()
        np.testing.assert_array_equal(res.final_positions, alone.final_positions)

