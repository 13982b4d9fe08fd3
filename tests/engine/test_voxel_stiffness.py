"""Tests per-voxel stiffness (Scene.voxel_stiffness, evosoro's Stiffness layer): step, statics, files, errors."""

import math

import numpy as np
import pytest

from engine import DOF_ALL, BoundaryCondition, Box, Material, Scene, SceneError, Simulation
from engine.scenefile import parse_scene_text, scene_to_dict
from engine.vxa import parse_vxa, scene_to_vxa

S = 0.01  # m, voxel size
N_SOFT, N_STIFF = 3, 3  # voxels of each half of the bar
E_SOFT, E_STIFF = 1e6, 1e7  # Pa
FORCE = 0.05  # N, axial pull on the tip


def _bar(stiffness_layer: bool) -> Scene:
    """A bar along x clamped at x = 0 and pulled at its tip: a soft half, then a stiff half, either as
    one material with a per-voxel modulus or as a two-material palette."""
    n = N_SOFT + N_STIFF
    rubber = Material(youngs_modulus=E_SOFT, density=1e3, zeta_internal=1.0, zeta_global=0.5)
    grid = np.ones((n, 1, 1), dtype=int)
    if stiffness_layer:
        materials = [rubber]
        stiffness = np.full(grid.shape, E_SOFT)
        stiffness[N_SOFT:] = E_STIFF
    else:
        materials = [rubber, Material(youngs_modulus=E_STIFF, density=1e3, zeta_internal=1.0, zeta_global=0.5)]
        grid[N_SOFT:] = 2
        stiffness = None
    bcs = [BoundaryCondition(Box((0, 0, 0), (1, 1, 1)), fixed=DOF_ALL),
           BoundaryCondition(Box((n - 1, 0, 0), (n, 1, 1)), force=(FORCE, 0.0, 0.0))]
    return Scene(grid, materials, voxel_size=S, boundary_conditions=bcs, voxel_stiffness=stiffness,
                 dt_rule="reference", dt_frac=0.9)


def test_the_step_follows_the_stiffest_voxel():
    """Voxelyze's recommended step 1 / (2 pi sqrt(max a1 / m)), a1 = E s of the stiff-stiff links."""
    sim = Simulation(_bar(stiffness_layer=True))
    mass = 1e3 * S**3
    expected = 1.0 / (2 * math.pi * math.sqrt(E_STIFF * S / mass))
    assert sim.model.dt_reference == pytest.approx(expected, rel=1e-6)
    assert sim.dt == pytest.approx(0.9 * expected, rel=1e-6)


def test_static_extension_is_the_series_springs_of_the_two_halves():
    """Each voxel is two half-links of stiffness 2 E s in series (a link's modulus is the harmonic
    mean of its voxels'), so the tip moves F / s x the sum over links of (1/E_a + 1/E_b) / 2; and the
    per-voxel modulus gives bit for bit the two-material palette's run."""
    layered, palette = Simulation(_bar(stiffness_layer=True)), Simulation(_bar(stiffness_layer=False))
    steps = int(0.08 / layered.dt)
    layered.step(steps)
    palette.step(steps)
    e = np.array([E_SOFT] * N_SOFT + [E_STIFF] * N_STIFF)
    compliance = (0.5 / e[:-1] + 0.5 / e[1:]).sum() / S
    tip = layered.positions[-1, 0] - (N_SOFT + N_STIFF - 1) * S
    assert tip == pytest.approx(FORCE * compliance, rel=2e-3)
    assert np.array_equal(layered.positions, palette.positions)
    assert np.array_equal(layered.voxel_material, np.ones(N_SOFT + N_STIFF))  # the scene's palette index


def test_the_layer_round_trips_through_vxa_and_scene_files():
    scene = _bar(stiffness_layer=True)
    back = parse_vxa(scene_to_vxa(scene))
    assert np.array_equal(back.voxel_stiffness, scene.voxel_stiffness)
    data = scene_to_dict(scene)
    assert np.array_equal(np.array(data["voxel_stiffness"]).transpose(2, 1, 0), scene.voxel_stiffness)
    text = "materials: {a: {youngs_modulus: 1e6}}\ngrid: {layers: [['11']]}\nvoxel_stiffness: [[[2e6, 3e6]]]\n"
    assert parse_scene_text(text).voxel_stiffness[:, 0, 0].tolist() == [2e6, 3e6]


def _layer_file(values: str) -> str:
    vxa = scene_to_vxa(_bar(stiffness_layer=True))
    start, end = vxa.index("<Stiffness>"), vxa.index("</Stiffness>") + len("</Stiffness>")
    return vxa[:start] + f"<Stiffness><Layer><![CDATA[{values}]]></Layer></Stiffness>" + vxa[end:]


def test_bad_stiffness_layers_name_the_element():
    with pytest.raises(SceneError, match=r"Structure/Stiffness: 4 values, expected 6 \(one per cell\)"):
        parse_vxa(_layer_file("1e6, 1e6, 1e6, 1e6"))
    with pytest.raises(SceneError, match=r"Structure/Stiffness/Layer\[1\]: entry 3 \(voxel x=2, y=0, z=0\) "
                                         r"is -5.0; a Young's modulus must be > 0 Pa"):
        parse_vxa(_layer_file("1e6, 1e6, -5, 1e6, 1e6, 1e6"))
    with pytest.raises(SceneError, match=r"voxel_stiffness at voxel \(1, 0, 0\) is nan Pa"):
        bad = np.full((2, 1, 1), 1e6)
        bad[1] = np.nan
        Scene(np.ones((2, 1, 1), dtype=int), [Material()], voxel_stiffness=bad).validate()
    with pytest.raises(SceneError, match=r"voxel_stiffness has shape \(3, 1, 1\), grid is \(2, 1, 1\)"):
        Scene(np.ones((2, 1, 1), dtype=int), [Material()], voxel_stiffness=np.ones((3, 1, 1))).validate()
