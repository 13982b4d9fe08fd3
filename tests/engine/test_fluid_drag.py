"""Tests fluid drag on the exposed surface (Scene.drag, evosoro _voxcad_land_water's FluidEnvironment)."""

import math
from pathlib import Path

import numpy as np
import pytest

from engine import Material, Scene, SceneError, Simulation
from engine.layout import F_DRAG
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
