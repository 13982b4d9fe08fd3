"""Poisson ("volume") effects, physics.md section 11.3: the stress with the transverse strain sum, the
Poisson-corrected transverse area and the time step with E / ((1 - 2 nu)(1 + nu))."""

import math

import numpy as np
import pytest

from engine import DOF_ALL, BoundaryCondition, Box, Material, Scene, Simulation
from engine.layout import F_POISSON, LS_AREA, LS_STRAIN, LS_TSUM

S = 1e-3
E = 1e6


def _settle(sim, max_time, tol, step_fn=None):
    """Runs until the kinetic energy stays below tol (statics)."""
    chunk = max(1, int(0.002 / sim.dt))
    while sim.time < max_time:
        if step_fn is None:
            sim.step(chunk)
        else:
            for _ in range(chunk):
                step_fn()
        if sim.kinetic_energy() < tol:
            break
    assert sim.status == "ok", sim.reason
    assert sim.kinetic_energy() < tol, "did not settle"
    return sim


def _cantilever(shape, nu, force, volume=True):
    nx, ny, nz = shape
    return Scene(np.ones(shape, int), [Material(zeta_global=0.05, poissons_ratio=nu)], voxel_size=S,
                 volume_effects=volume, boundary_conditions=[
                     BoundaryCondition(Box((0, 0, 0), (1, ny, nz)), fixed=DOF_ALL),
                     BoundaryCondition(Box((nx - 1, 0, 0), (nx, ny, nz)), force=(0, 0, -force), split=True)])


def _tip(sim):
    face = sim.model.voxel_index[:, 0] == sim.model.voxel_index[:, 0].max()
    return (sim.model.voxel_rest_pos[face, 2] - sim.positions[face, 2]).mean()


def test_thick_cantilever_with_poisson_matches_the_reference():
    """10x5x5, nu = 0.3, 0.1 N over the free face: the C++ reference gives 0.5082 mm (physics.md
    section 18's set-up; 0.5438 mm with nu = 0). Volume effects stiffen the beam by the lateral
    confinement of its links (E-hat = E / ((1 - 2 nu)(1 + nu)) where both sides pull)."""
    sim = _settle(Simulation(_cantilever((10, 5, 5), 0.3, 0.1)), 0.5, 1e-12)
    assert sim.features & F_POISSON
    tip = _tip(sim)
    assert abs(tip - 0.5082e-3) / 0.5082e-3 < 0.01, tip


def test_poisson_off_without_the_scene_flag():
    """nu without volume effects (a VXA file without VolumeEffectsEnabled, or a scene that does not
    ask) leaves the stress law alone: no F_POISSON, the reference step of nu = 0."""
    off = Simulation(_cantilever((4, 2, 2), 0.3, 0.01, volume=False))
    zero = Simulation(_cantilever((4, 2, 2), 0.0, 0.01, volume=True))
    assert not off.features & F_POISSON and not zero.features & F_POISSON
    assert off.model.dt_reference == zero.model.dt_reference


def test_reference_time_step_uses_e_hat():
    """recommendedTimeStep with nu != 0 (section 10): k = E-hat A / L0 = E s / ((1 - 2 nu)(1 + nu))
    at reset, so dt = 1 / (2 pi sqrt(k / m)) (float32 in the reference; 1e-6 here)."""
    nu = 0.3
    sim = Simulation(Scene(np.ones((2, 1, 1), int), [Material(poissons_ratio=nu)], voxel_size=S,
                           volume_effects=True))
    k = E * S / ((1 - 2 * nu) * (1 + nu))
    expect = 1.0 / (2 * math.pi * math.sqrt(k / (1e3 * S**3)))
    assert sim.model.dt_reference == pytest.approx(expect, rel=1e-6)
    assert sim.model.dt_reference == pytest.approx(5.03292131e-6 * math.sqrt((1 - 2 * nu) * (1 + nu)), rel=1e-6)


def _free_bar(nu, force, shape=(12, 3, 3)):
    nx, ny, nz = shape
    return Scene(np.ones(shape, int), [Material(zeta_global=0.05, poissons_ratio=nu)], voxel_size=S,
                 volume_effects=True, boundary_conditions=[
                     BoundaryCondition(Box((0, 0, 0), (1, ny, nz)), force=(-force, 0, 0), split=True),
                     BoundaryCondition(Box((nx - 1, 0, 0), (nx, ny, nz)), force=(force, 0, 0), split=True)])


@pytest.mark.parametrize("nu", [0.2, 0.3])
def test_free_bar_in_tension_contracts_sideways_by_nu(nu):
    """A free 12x3x3 bar pulled at both ends (strain ~1e-3): across the middle section the bar's
    width shrinks by nu times its axial strain, within 10 %.

    What the model itself predicts differs from nu by a little: a link across the section carries
    no force (free lateral faces) when (1 - nu) e_lat + nu (e_axial + e_other) = 0, where e_other is
    the mean transverse strain of its two voxels on the third axis. For an inner voxel that is a
    real link strain (-nu e_axial in uniaxial stress, giving e_lat = -nu e_axial). But a voxel with
    fewer than two links on an axis (and no load or fix there) takes (1 + sum of its pulled axes'
    strains)^-nu - 1 instead: a corner voxel -nu e_axial, while a voxel in the middle of a face,
    pulled along the axis and across the face, gets -nu (e_axial + e_lat) = -nu (1 - nu) e_axial.
    That makes the section's links contract more than nu e_axial, by a share that grows with nu:
    measured ratios 0.2031 for nu = 0.2 (1.6 % above nu) and 0.3120 for nu = 0.3 (4.0 %); at
    nu = 0.45 it is 0.5037 (12 %, outside the 10 % band; 0.4938 on a 5x5 section, where fewer links
    touch a face). Second-order terms in the strain (~1e-3 here) are smaller. The loaded end faces
    are left out (Saint-Venant)."""
    force = E * 1e-3 * (3 * S) ** 2
    sim = _settle(Simulation(_free_bar(nu, force)), 0.2, 1e-14)
    idx, pos = sim.model.voxel_index, sim.positions
    mid = (idx[:, 0] >= 4) & (idx[:, 0] <= 7)

    def mean(sel, axis):
        return pos[sel, axis].mean()

    axial = (mean(idx[:, 0] == 7, 0) - mean(idx[:, 0] == 4, 0)) / (3 * S) - 1
    width = (mean(mid & (idx[:, 1] == 2), 1) - mean(mid & (idx[:, 1] == 0), 1)) / (2 * S) - 1
    height = (mean(mid & (idx[:, 2] == 2), 2) - mean(mid & (idx[:, 2] == 0), 2)) / (2 * S) - 1
    assert 0.5e-3 < axial < 2e-3
    for lateral in (width, height):
        assert abs(-lateral / axial - nu) < 0.1 * nu, (lateral, axial)
        assert -lateral / axial > nu  # the face voxels' rule contracts a little more (docstring)


def test_statics_do_not_depend_on_the_update_order():
    """Voxelyze fills each voxel's Poisson strain lazily inside its link loop, so a link sees some
    links' new strains and others' old ones; here every link sees the previous pass's. At rest both
    are the same numbers, so the equilibrium cannot depend on the order: run once as the engine does
    and once with the transverse terms lagging a further step (restored from the step before after
    every step); the settled tip deflections agree to 1e-6."""
    scene = _cantilever((6, 3, 3), 0.3, 0.02)
    plain = _settle(Simulation(scene), 0.2, 1e-14)

    lagged = Simulation(scene)
    ls = lagged.state.link_state
    prev = ls[:, [LS_AREA, LS_TSUM]].copy()

    def lag_step():
        lagged.step(1)
        cur = ls[:, [LS_AREA, LS_TSUM]].copy()
        ls[:, [LS_AREA, LS_TSUM]] = prev
        prev[:] = cur

    _settle(lagged, 0.2, 1e-14, step_fn=lag_step)
    assert abs(_tip(lagged) - _tip(plain)) < 1e-6 * _tip(plain), (_tip(lagged), _tip(plain))
    # the transverse terms are a function of the link strains: at rest they do not move
    area, tsum = ls[:, LS_AREA].copy(), ls[:, LS_TSUM].copy()
    lagged.step(1)
    np.testing.assert_allclose(ls[:, LS_AREA], area, rtol=1e-6)
    np.testing.assert_allclose(ls[:, LS_TSUM], tsum, rtol=0, atol=1e-6 * np.abs(ls[:, LS_STRAIN]).max())


def test_transverse_area_shrinks_under_tension():
    """A 4x1x1 chain pulled along x: its middle voxels have no y or z links, so their transverse
    strains are (1 + e)^-nu - 1 and the link's area is s^2 (1 + e_t)^2 (section 11.3)."""
    nu, force = 0.3, 2e-2
    sc = Scene(np.ones((4, 1, 1), int), [Material(zeta_global=0.05, poissons_ratio=nu)], voxel_size=S,
               volume_effects=True, boundary_conditions=[
                   BoundaryCondition(Box((0, 0, 0), (1, 1, 1)), fixed=DOF_ALL),
                   BoundaryCondition(Box((3, 0, 0), (4, 1, 1)), force=(force, 0, 0))])
    sim = _settle(Simulation(sc), 0.2, 1e-16)
    ls = sim.state.link_state
    middle = 1  # the link between voxels 1 and 2: both have two x links and nothing across
    e = ls[middle, LS_STRAIN]
    et = (1 + e) ** -nu - 1
    assert ls[middle, LS_TSUM] == pytest.approx(2 * et, rel=1e-4)
    assert ls[middle, LS_AREA] == pytest.approx(S * S * (1 + et) ** 2, rel=1e-5)
    # the axial stress of a link with free sides is E e (E-hat((1 - nu) e + 2 nu e_t) to first order)
    # and it carries the load: sigma A = F
    ehat = E / ((1 - 2 * nu) * (1 + nu))
    stress = ehat * ((1 - nu) * e + nu * 2 * et)
    assert stress * ls[middle, LS_AREA] == pytest.approx(force, rel=1e-4)
    assert stress == pytest.approx(E * e, rel=0.01)
