"""Nonlinear materials, yield and failure (physics.md section 12): bilinear and data-curve stress-strain
laws, plastic unloading along E from the plastic offset, links that fail past their failure strain."""

import numpy as np
import pytest

from engine import DOF_ALL, BoundaryCondition, Box, Material, Scene, Simulation
from engine.batch import simulate_batch
from engine.builder import link_material_row
from engine.errors import SceneError
from engine.layout import (
    F_NONLINEAR,
    LF_FAILED,
    LS_MAX_STRAIN,
    LS_OFFSET,
    LS_STRAIN,
    ML_E,
    ML_FAIL_STRAIN,
    RB_CHECK,
    VE_DISP,
)
from engine.materials import composite_curve
from engine.vxa import parse_vxa, scene_to_vxa

S = 1e-3
E = 1e6
A = S * S
N = 4  # voxels in the chain: 3 links in series, each carrying the tip load
BILINEAR = Material(name="bilinear", model="bilinear", yield_stress=1e4, plastic_modulus=1e5, zeta_global=1.0)
EPS_Y = 1e4 / E  # 0.01


def _chain(mat, **tip):
    return Scene(np.ones((N, 1, 1), int), [mat], voxel_size=S, boundary_conditions=[
        BoundaryCondition(Box((0, 0, 0), (1, 1, 1)), fixed=DOF_ALL),
        BoundaryCondition(Box((N - 1, 0, 0), (N, 1, 1)), **tip)])


def _ramp_force(sim, f0, f1, time=0.03, settle=0.3):
    """Moves the tip load from f0 to f1 along a smooth (cosine) ramp, then holds it until the chain
    is at rest: quasi-static, so no link overshoots the strain it settles at (global damping near
    critical helps too; it also makes the creep along a soft plastic slope slow)."""
    every = 20
    n = int(time / sim.dt / every)
    for i in range(1, n + 1):
        f = f0 + (f1 - f0) * 0.5 * (1 - np.cos(np.pi * i / n))
        sim.set_force(N - 1, (f, 0.0, 0.0))
        sim.step(every)
    end = sim.time + settle
    while sim.kinetic_energy() >= 1e-16 and sim.time < end:
        sim.step(int(0.01 / sim.dt))
    assert sim.status == "ok", sim.reason
    assert sim.kinetic_energy() < 1e-16
    return sim


def _strains(sim):
    return sim.state.link_state[:, LS_STRAIN]


def _extension(sim):
    return sim.positions[N - 1, 0] - (N - 1) * S


def test_chain_past_yield_extends_by_the_bilinear_law_and_unloads_along_e():
    """Bilinear E = 1 MPa, yield 10 kPa, plastic modulus 0.1 MPa. Pulled to 20 kPa, every link
    strains eps_y + (sigma - sigma_y) / E_p = 0.11; unloaded to 10 kPa it follows the elastic slope
    from the plastic offset eps_max - sigma_max / E = 0.09, so strain 0.10 (not the loading curve's
    0.01); at zero load 0.09 stays (the permanent set); reloading to 20 kPa comes back to 0.11."""
    sim = Simulation(_chain(BILINEAR, force=(0.0, 0, 0)))
    assert sim.features & F_NONLINEAR
    _ramp_force(sim, 0.0, 2e4 * A)
    np.testing.assert_allclose(_strains(sim), 0.11, rtol=2e-3)
    assert _extension(sim) == pytest.approx(3 * S * 0.11, rel=2e-3)
    np.testing.assert_allclose(sim.state.link_state[:, LS_MAX_STRAIN], 0.11, rtol=2e-3)
    np.testing.assert_allclose(sim.state.link_state[:, LS_OFFSET], 0.09, rtol=3e-3)
    _ramp_force(sim, 2e4 * A, 1e4 * A)
    np.testing.assert_allclose(_strains(sim), 0.10, rtol=3e-3)
    _ramp_force(sim, 1e4 * A, 0.0)
    np.testing.assert_allclose(_strains(sim), 0.09, rtol=3e-3)
    assert _extension(sim) == pytest.approx(3 * S * 0.09, rel=3e-3)
    _ramp_force(sim, 0.0, 2e4 * A)
    np.testing.assert_allclose(_strains(sim), 0.11, rtol=2e-3)


def test_below_yield_a_bilinear_chain_is_linear_and_elastic():
    sim = Simulation(_chain(BILINEAR, force=(0.0, 0, 0)))
    _ramp_force(sim, 0.0, 0.8e4 * A)
    np.testing.assert_allclose(_strains(sim), 0.008, rtol=2e-3)
    _ramp_force(sim, 0.8e4 * A, 0.0)
    np.testing.assert_allclose(_strains(sim), 0.0, atol=1e-6)  # no permanent set


@pytest.mark.parametrize("stress, strain", [
    (2.2e4, 0.05 + 2e3 / ((2.5e4 - 2e4) / 0.15)),  # on the third segment
    (2.8e4, 0.2 + 3e3 / ((2.5e4 - 2e4) / 0.15)),  # beyond the last point: the last segment extended
])
def test_data_curve_chain_follows_the_curve(stress, strain):
    """Curve (0, 0), (0.01, 10 kPa), (0.05, 20 kPa), (0.2, 25 kPa): E is the first slope, 1 MPa."""
    curve = Material(name="curve", model="data", youngs_modulus=1e6, strain_data=(0.0, 0.01, 0.05, 0.2),
                     stress_data=(0.0, 1e4, 2e4, 2.5e4), zeta_global=1.0)
    sim = _ramp_force(Simulation(_chain(curve, force=(0.0, 0, 0))), 0.0, stress * A)
    np.testing.assert_allclose(_strains(sim), strain, rtol=2e-3)


def test_composite_curve_of_two_materials_is_springs_in_series_per_segment():
    """Link of a linear (E = 1 MPa) and a bilinear (E = 1 MPa, yield 10 kPa, E_p = 0.1 MPa, no failure)
    material, section 2.2: breakpoints 0.01 (the yield) and 0.21 (the bilinear curve's end, where
    3 sigma_y = 30 kPa is reached); the second segment's slope is the harmonic mean 2 E E_p / (E + E_p)."""
    strains, stresses = composite_curve(Material(), BILINEAR)
    assert strains == pytest.approx([0.0, 0.01, 0.21], rel=1e-6)
    e2 = 2 * 1e6 * 1e5 / 1.1e6
    assert stresses == pytest.approx([0.0, 1e4, 1e4 + e2 * 0.2], rel=1e-6)
    same, same_s = composite_curve(BILINEAR, BILINEAR)
    assert same == pytest.approx([0.0, 0.01, 0.21], rel=1e-6) and same_s == pytest.approx([0, 1e4, 3e4], rel=1e-6)


def test_failure_strain_is_looked_up_on_the_composite_curve():
    failing = BILINEAR.with_(fail_stress=1.5e4)
    row = link_material_row(failing, failing, S)
    assert row[ML_FAIL_STRAIN] == pytest.approx(0.01 + 0.5e4 / 1e5, rel=1e-6)  # 0.06
    linear = link_material_row(Material(model="linear_failure", fail_stress=1.5e4), Material(), S)
    assert linear[ML_FAIL_STRAIN] == pytest.approx(1.5e4 / linear[ML_E], rel=1e-6)


@pytest.mark.parametrize("mat, eps_fail", [
    (Material(model="linear_failure", fail_stress=1.5e4, zeta_global=1.0), 0.015),
    (BILINEAR.with_(fail_stress=1.5e4), 0.06),
])
def test_link_past_its_failure_strain_breaks_and_the_run_reports_it(mat, eps_fail):
    """The tip is pulled away slowly (prescribed displacement, ramped): all links strain alike until
    one passes eps_fail; it breaks (zero force from then on), the other two relax, and the result
    says so. A broken link's growing strain is not a divergence."""
    sim = Simulation(_chain(mat, fixed=DOF_ALL))
    sim.state.robot_budget[0, RB_CHECK] = 0.0  # the moving fixture is a source of energy
    target = 3 * S * 2 * eps_fail
    every = 1  # look at every step: the broken link's strain jumps once the others let go
    n = int(0.03 / sim.dt / every)
    broke_at = None
    for i in range(1, n + 1):
        sim.model.voxel_ext[N - 1, VE_DISP] = target * i / n
        sim.step(every)
        if (sim.state.link_flags & LF_FAILED).any():
            broke_at = float(sim.model.voxel_ext[N - 1, VE_DISP])
            max_strain = sim.state.link_state[:, LS_MAX_STRAIN].copy()
            sim.model.voxel_ext[N - 1, VE_DISP] = 2 * target  # then pull the pieces far apart
            break
    res = sim.run(time=0.03)
    assert res.ok, res.reason
    assert res.failed_links == 1
    assert "1 of 3 links failed" in res.failure and "no force" in res.failure
    broken = np.nonzero(sim.state.link_flags & LF_FAILED)[0][0]
    # it broke on the step its strain passed eps_fail, the others still below it
    assert eps_fail < max_strain[broken] < 1.01 * eps_fail
    assert (np.delete(max_strain, broken) <= eps_fail).all()
    assert 0.8 * 3 * S * eps_fail < broke_at <= 3 * S * eps_fail  # the tip end leads a little
    assert not sim.state.link_out[broken].any()
    assert sim.state.link_state[broken, LS_STRAIN] > 5 * eps_fail  # the gap has opened
    elastic = _strains(sim)
    if sim.features & F_NONLINEAR:  # a yielded link rests at its plastic offset
        elastic = elastic - sim.state.link_state[:, LS_OFFSET]
    np.testing.assert_allclose(np.delete(elastic, broken), 0.0, atol=1e-4 * eps_fail)  # the pieces rest unloaded
    assert res.to_json()["failed_links"] == 1


def test_batch_reports_failures_per_robot_and_matches_lone_runs():
    """A load past the failure stress breaks the chain; a linear chain beside it in the same batch
    is untouched, and both equal their lone runs."""
    failing = _chain(BILINEAR.with_(fail_stress=1.5e4), force=(2e4 * A, 0, 0))
    plain = _chain(Material(zeta_global=1.0), force=(0.5e4 * A, 0, 0))
    out = simulate_batch([failing, plain], time=0.01)
    lone = [Simulation(sc).run(time=0.01) for sc in (failing, plain)]
    assert out[0].failed_links >= 1 and out[0].failure and out[1].failed_links == 0 and out[1].failure is None
    for b, s in zip(out, lone, strict=True):
        assert b.ok and s.ok
        assert b.failed_links == s.failed_links
        np.testing.assert_array_equal(b.final_positions, s.final_positions)


def test_bad_models_are_named():
    for bad, field in [(Material(model="bilinear", yield_stress=1e4), "plastic_modulus"),
                       (Material(model="bilinear", yield_stress=1e4, plastic_modulus=2e6), "plastic_modulus"),
                       (Material(model="linear_failure"), "fail_stress"),
                       (Material(model="data", strain_data=(0.0, 0.01, 0.005), stress_data=(0.0, 1e4, 2e4)),
                        "strain_data"),
                       (Material(model="data", strain_data=(0.01,), stress_data=(2e4,)), "youngs_modulus")]:
        with pytest.raises(SceneError, match=field):
            bad.validate()


# ---------------------------------------------------------------------------------------------------
# VXA MatModel 1-3


def _vxa_with(mechanical: str) -> str:
    mech = f"<Elastic_Mod>1e6</Elastic_Mod><Density>1000</Density>{mechanical}"
    return ('<?xml version="1.0"?>\n<VXA Version="1.0"><Simulator></Simulator><Environment></Environment>'
            f'<VXC Version="0.94"><Palette><Material><Name>m</Name><Mechanical>{mech}</Mechanical>'
            '</Material></Palette><Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels>'
            '<Y_Voxels>1</Y_Voxels><Z_Voxels>1</Z_Voxels><Data><Layer><![CDATA[11]]></Layer></Data>'
            '</Structure></VXC></VXA>\n')


def test_vxa_bilinear_is_simulated_not_warned_and_written_back():
    text = _vxa_with("<MatModel>2</MatModel><Plastic_Mod>1e5</Plastic_Mod><Yield_Stress>1e4</Yield_Stress>"
                     "<FailModel>0</FailModel><Fail_Stress>1.5e4</Fail_Stress>")
    scene = parse_vxa(text)
    m = scene.materials[0]
    assert (m.model, m.plastic_modulus, m.yield_stress, m.fail_stress) == ("bilinear", 1e5, 1e4, 1.5e4)
    assert not any("MatModel" in w for w in scene.warnings), scene.warnings
    assert Simulation(scene).features & F_NONLINEAR
    assert parse_vxa(scene_to_vxa(scene)).materials == scene.materials


def test_vxa_data_curve_takes_e_from_the_curve_and_fails_at_its_end():
    """VoxCAD (ValidateSSData) and Voxelyze (setModel): E is the first slope, failure at the last point."""
    ss = ("<SSData><NumDataPts>3</NumDataPts><StrainData><Strain>0</Strain><Strain>0.01</Strain>"
          "<Strain>0.1</Strain></StrainData><StressData><Stress>0</Stress><Stress>2e4</Stress>"
          "<Stress>5e4</Stress></StressData></SSData>")
    scene = parse_vxa(_vxa_with(f"<MatModel>3</MatModel>{ss}"))
    m = scene.materials[0]
    assert (m.model, m.youngs_modulus, m.fail_stress) == ("data", pytest.approx(2e6), 5e4)
    assert any("Elastic_Mod" in w and "first slope" in w for w in scene.warnings)
    assert not any("nonlinear" in w for w in scene.warnings)
    assert parse_vxa(scene_to_vxa(scene)).materials == scene.materials


def test_vxa_linear_failure_model():
    scene = parse_vxa(_vxa_with("<MatModel>1</MatModel><Fail_Stress>1e4</Fail_Stress>"))
    assert (scene.materials[0].model, scene.materials[0].fail_stress) == ("linear_failure", 1e4)
    bare = parse_vxa(_vxa_with("<MatModel>1</MatModel>"))
    assert bare.materials[0].model == "linear" and any("without a positive" in w for w in bare.warnings)
