"""Tests fluid drag on the exposed surface (Scene.drag, evosoro _voxcad_land_water's FluidEnvironment)."""

import math
from pathlib import Path

import numpy as np
import pytest

from engine import Material, Scene, SceneError, Simulation
from engine.kernels import _surface_drag, _voxel_corners
from engine.layout import F_DRAG, LS_STRAIN
from engine.scenefile import parse_scene_text, scene_to_dict
from engine.vxa import parse_vxa, scene_to_vxa

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "vxa"
S, RHO, G, DRAG = 0.01, 1000.0, 9.81, 1000.0  # m, kg/m^3, m/s^2, kg/m^3


def test_a_falling_cube_reaches_its_drag_terminal_velocity():
    """A 2x2x2 cube falling through the fluid: only its four bottom faces move into it, so
    m g = c (4 s^2) v^2 at v_t, and v(t) = v_t tanh(g t / v_t) on the way."""
    scene = Scene(np.ones((2, 2, 2), dtype=int), [Material(youngs_modulus=1e6, density=RHO)], voxel_size=S,
                  gravity=G, drag=DRAG, dt_rule="reference")
    sim = Simulation(scene)
    assert sim.features & F_DRAG
    v_t = math.sqrt(8 * RHO * S**3 * G / (DRAG * 4 * S**2))
    tau = v_t / G
    sim.step(round(tau / sim.dt))
    assert -sim.velocities[:, 2].mean() == pytest.approx(v_t * math.tanh(sim.time / tau), rel=2e-3)
    sim.step(round(6 * tau / sim.dt))
    assert -sim.velocities[:, 2].mean() == pytest.approx(v_t, rel=1e-3)
    assert np.abs(sim.velocities[:, :2]).max() < 1e-9 * v_t  # no sideways drift from the side faces


def test_without_drag_nothing_is_compiled_in():
    scene = Scene(np.ones((2, 1, 1), dtype=int), [Material()], gravity=G)
    assert not Simulation(scene).features & F_DRAG


def test_a_land_water_fluid_file_has_drag_and_no_gravity_or_floor():
    text = (FIXTURES / "evosoro_land_water.vxa").read_text()
    scene = parse_vxa(text.replace("<FluidEnvironment>0</FluidEnvironment>", "<FluidEnvironment>1</FluidEnvironment>"))
    assert (scene.drag, scene.gravity, scene.floor) == (750.0, 0.0, False)
    assert not [w for w in scene.warnings if "Fluid" in w or "Drag" in w]
    on_land = parse_vxa(text)
    assert (on_land.drag, on_land.gravity, on_land.floor) == (0.0, 9.81, True)
    back = parse_vxa(scene_to_vxa(scene))
    assert (back.drag, back.gravity, back.floor) == (750.0, 0.0, False)
    assert scene_to_dict(scene)["environment"]["drag"] == 750.0


def test_bad_drag_is_refused_naming_where():
    text = (FIXTURES / "evosoro_land_water.vxa").read_text().replace(
        "<FluidEnvironment>0</FluidEnvironment>", "<FluidEnvironment>1</FluidEnvironment>")
    with pytest.raises(SceneError, match=r"Environment/AggregateDragCoefficient: -3.0 must be >= 0"):
        parse_vxa(text.replace("<AggregateDragCoefficient>750.0", "<AggregateDragCoefficient>-3"))
    with pytest.raises(SceneError, match=r"drag = -1.0 kg/m\^3 must be >= 0"):
        Scene(np.ones((1, 1, 1), dtype=int), [Material()], drag=-1.0).validate()
    with pytest.raises(SceneError, match=r"environment.drag"):
        parse_scene_text("materials: {a: {}}\ngrid: {layers: [['1']]}\nenvironment: {drag: fast}\n")


# The drag mesh (kernels._voxel_corners, _surface_drag): a voxel's drag on hand-set poses and strains.
C, V = 750.0, 0.2  # kg/m^3, m/s


def _mesh_sim(grid, materials=None):
    scene = Scene(np.asarray(grid, dtype=int), materials or [Material(youngs_modulus=1e6, density=RHO)],
                  voxel_size=S, drag=C)
    return Simulation(scene)


def _drag(sim, i, v):
    """Voxel i's drag at velocity v, the corners placed from the simulation's current state."""
    m, st = sim.model, sim.state
    for j in range(m.n_voxels):
        _voxel_corners(j, sim.features, S, m.voxel_links, m.link_ends, st.link_state, m.voxel_mat, m.mat_voxel,
                       st.voxel_pos, st.voxel_q, st.voxel_corner)
    return np.array(_surface_drag(sim.features, i, C, *v, m.voxel_nbr, st.voxel_corner))


def test_a_turned_voxel_drags_on_its_two_leading_faces():
    """A lone voxel turned 30 degrees about z, moving along +x: its +x face (normal (cos, sin, 0))
    meets the fluid at v cos, its -y face (normal (sin, -cos, 0)) at v sin; each is s^2."""
    sim = _mesh_sim(np.ones((1, 1, 1)))
    th = math.radians(30.0)
    sim.state.voxel_q[0] = [math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)]
    cos, sin = math.cos(th), math.sin(th)
    expected = -C * S**2 * V**2 * (cos**2 * np.array([cos, sin, 0.0]) + sin**2 * np.array([sin, -cos, 0.0]))
    np.testing.assert_allclose(_drag(sim, 0, (V, 0.0, 0.0)), expected, rtol=1e-12, atol=1e-18)


def test_a_stretched_link_widens_the_faces_beside_it():
    """Two voxels a stretched link apart (strain e, centres s (1 + e) apart): the shared vertices lie at
    the middle, (1 + e) s / 2 from voxel 0, so its +y face is s wide and s (1 + e / 2) long."""
    sim = _mesh_sim(np.ones((2, 1, 1)))
    e = 0.1
    sim.state.voxel_pos[1, 0] = S * (1 + e)
    sim.state.link_state[0, LS_STRAIN] = e
    np.testing.assert_allclose(_drag(sim, 0, (0.0, V, 0.0)), [0.0, -C * S**2 * (1 + e / 2) * V**2, 0.0],
                               rtol=1e-12, atol=1e-18)


def test_a_stiffer_neighbour_strains_less():
    """Moduli E and 3E across a link of strain e: the soft voxel takes 2 (3E) / 4E e = 1.5 e of it, the
    stiff one 0.5 e (CVXS_BondInternal's split), so the soft voxel's +x corners sit (1 + 1.5 e) s / 2 out."""
    soft, stiff = Material(youngs_modulus=1e6, density=RHO), Material(youngs_modulus=3e6, density=RHO)
    sim = _mesh_sim([[[1]], [[2]]], [soft, stiff])
    e = 0.04
    sim.state.voxel_pos[1, 0] = S * (1 + e)
    sim.state.link_state[0, LS_STRAIN] = e
    _drag(sim, 0, (0.0, 0.0, 0.0))
    assert sim.state.voxel_corner[0, 1, 0] == pytest.approx((1 + 1.5 * e) * S / 2, rel=1e-12)
    assert sim.state.voxel_corner[1, 0, 0] == pytest.approx(S * (1 + e) - (1 + 0.5 * e) * S / 2, rel=1e-12)


def test_a_sheared_neighbour_tilts_the_shared_face():
    """Voxel 1 displaced by d along z: the top face of voxel 0 runs from z = s/2 at its -x edge to the
    shared vertices at s/2 + d/2, normal (-d/2, 0, s) / sqrt(s^2 + d^2/4) and area s sqrt(s^2 + d^2/4).
    Rising at v it takes -c A (v . n)^2 n = c v^2 s^3 (d/2, 0, -s) / (s^2 + d^2/4): a push along +x."""
    sim = _mesh_sim(np.ones((2, 1, 1)))
    d = 0.3 * S
    sim.state.voxel_pos[1, 2] = d
    expected = C * V**2 * S**3 * np.array([d / 2, 0.0, -S]) / (S**2 + d**2 / 4)
    np.testing.assert_allclose(_drag(sim, 0, (0.0, 0.0, V)), expected, rtol=1e-12, atol=1e-18)
