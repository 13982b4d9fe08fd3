"""Tests the VoxCAD-era CVXS rules evosoro's bundled engines apply (Scene.rotation_damping, friction,
collision_model, bond_strain, bond_mode): each rule's physics, its feature bit, and the VXA and
scene-file round trips."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from engine import Actuation, Material, Scene, SceneError, Simulation
from engine.layout import (
    F_COLLIDE,
    F_CVXS_BOND_MODE,
    F_CVXS_CONTACT,
    F_CVXS_FRICTION,
    F_CVXS_STRAIN,
    F_FLOOR,
    F_GRAVITY,
    LF_LARGE,
    LF_VEL_VALID,
    LS_ANG2,
    LS_STRAIN,
    ML_A2,
    ML_SA2,
    MV_C_BOND,
    RB_CHECK,
)
from engine.quat import qmul, to_rotvec
from engine.scenefile import parse_scene_text, scene_from_dict, scene_to_dict
from engine.vxa import parse_vxa, read_vxa, scene_to_vxa

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "vxa"
S, E, RHO, G = 0.01, 1e6, 1e3, 9.81
# no global damping (it would slow the sliding block), critical floor damping (it settles)
BLOCK = Material(youngs_modulus=E, density=RHO, mu_static=1.0, mu_kinetic=0.5, zeta_global=0.0, zeta_collision=1.0)
SPINNER = Material(youngs_modulus=E, density=RHO, zeta_global=0.01)


def test_rotation_damping_scales_the_decay_of_spin():
    """A lone spinning voxel loses (1 - c dt / I) of its angular momentum each step, with
    c = factor x zeta_g x 2 sqrt(I E s^3) (CVXS_Voxel::EulerStep's AngMomFact: factor 10)."""
    n = 200
    for factor in (1.0, 10.0):
        sim = Simulation(Scene(np.ones((1, 1, 1), int), [SPINNER], voxel_size=S, rotation_damping=factor))
        sim.set_motion(angular_velocity=(0.0, 0.0, 50.0))
        h0 = sim.state.voxel_ang[0, 2]
        sim.step(n)
        inertia = RHO * S**5 / 6
        c = factor * 0.01 * 2 * math.sqrt(inertia * E * S**3)
        assert sim.state.voxel_ang[0, 2] / h0 == pytest.approx((1 - c * sim.dt / inertia) ** n, rel=1e-5)


def _block_on_floor(push: float) -> Simulation:
    """One voxel settled on the floor under gravity (CVXS friction), then pushed along x by `push` m g."""
    scene = Scene(np.ones((1, 1, 1), int), [BLOCK], voxel_size=S, gravity=G, floor=True, friction="cvxs")
    sim = Simulation(scene)
    assert sim.features & F_CVXS_FRICTION
    sim.step(round(0.1 / sim.dt))  # settles: the vertical bounce is damped, N -> m g
    sim.set_force(0, (push * RHO * S**3 * G, 0.0, 0.0))
    return sim


def test_cvxs_static_friction_holds_a_resting_voxel_below_mu_s_n():
    """At exactly zero horizontal velocity a push under mu_s N moves nothing, even above mu_k N."""
    sim = _block_on_floor(push=0.75)
    x0 = sim.positions[0, 0]
    sim.step(500)
    assert sim.positions[0, 0] == x0 and sim.velocities[0, 0] == 0.0


def test_cvxs_friction_slides_a_voxel_pushed_past_mu_s_n_at_mu_k_n():
    """Past mu_s N the voxel breaks away and slides against mu_k N: a = (F - mu_k N) / m."""
    sim = _block_on_floor(push=1.2)
    sim.step(1)
    v1, t1 = sim.velocities[0, 0], sim.time
    sim.step(400)
    accel = (sim.velocities[0, 0] - v1) / (sim.time - t1)
    assert accel == pytest.approx((1.2 - 0.5) * G, rel=2e-3)


def test_cvxs_friction_stops_a_sliding_voxel_where_kinetic_friction_stops_it():
    """A voxel sent sliding at v0 stops after v0^2 / (2 mu_k g), and stays stopped (zero momentum)."""
    sim = _block_on_floor(push=0.0)
    v0 = 0.05
    sim.state.voxel_mom[0, 0] = RHO * S**3 * v0
    x0 = sim.positions[0, 0]
    sim.step(round(2 * v0 / (0.5 * G) / sim.dt))
    assert sim.positions[0, 0] - x0 == pytest.approx(v0**2 / (2 * 0.5 * G), rel=1e-2)
    assert sim.velocities[0, 0] == 0.0


def _pair(model: str) -> Simulation:
    """Two unlinked voxels along x, their centres moved 1.4 voxels apart, no gravity."""
    grid = np.array([1, 0, 1]).reshape(3, 1, 1)
    sim = Simulation(Scene(grid, [BLOCK], voxel_size=S, collisions=True, collision_model=model))
    sim.state.voxel_pos[1, 0] = 1.4 * S
    return sim


def test_cvxs_contact_reaches_one_and_a_half_voxels_with_stiffness_e_s():
    """CVXS_BondCollision: spheres of 0.75 (s_i + s_j) = 1.5 voxels, force a1 x overlap with a1 = E s
    and no damping; Voxelyze 0.9's spheres of 1.25 voxels do not touch at 1.4."""
    cvxs, voxelyze = _pair("cvxs"), _pair("voxelyze")
    assert cvxs.features & F_CVXS_CONTACT and not voxelyze.features & F_CVXS_CONTACT
    cvxs.step(1)
    voxelyze.step(1)
    impulse = E * S * (0.1 * S) * cvxs.dt
    assert cvxs.state.voxel_mom[0, 0] == pytest.approx(-impulse, rel=1e-6)
    assert cvxs.state.voxel_mom[1, 0] == pytest.approx(impulse, rel=1e-6)
    assert np.array_equal(voxelyze.state.voxel_mom, np.zeros((2, 3)))


def test_cvxs_bond_mode_leaves_small_angles_once_the_voxels_turn_apart():
    """CVXS_BondInternal: a link whose voxels turn 0.03 rad apart (about the link axis, so no turn of
    the bond line and no extension) goes to large-angle mode; Voxelyze 0.9's rule keeps it small."""
    flags = {}
    for mode in ("cvxs", "voxelyze"):
        sim = Simulation(Scene(np.ones((2, 1, 1), int), [SPINNER], voxel_size=S, bond_mode=mode))
        assert bool(sim.features & F_CVXS_BOND_MODE) == (mode == "cvxs")
        sim.state.voxel_q[1] = [math.cos(0.015), math.sin(0.015), 0.0, 0.0]  # 0.03 rad about x
        sim.step(1)
        flags[mode] = int(sim.state.link_flags[0]) & LF_LARGE
    assert flags == {"cvxs": LF_LARGE, "voxelyze": 0}


def test_cvxs_mode_change_damps_the_next_step_across_both_steps():
    """CVXS_BondInternal::UpdateBond skips the damping in the step of a mode change and keeps the last
    step's bond kinematics, so the next step damps the difference across two steps: a link twisted
    0.03 rad about its axis right after a step at rest goes large with the bare torsion a2 theta, and
    the step after takes a2 theta + (c/2) sqrt(a2 L^2/6) (theta - 0) / 2, theta the twist then (the
    rotation vector of the voxels' relative turn, as the link computes it)."""
    sim = Simulation(Scene(np.ones((2, 1, 1), int), [SPINNER], voxel_size=S, bond_mode="cvxs"))
    a2, sa2 = sim.model.mat_link[0, ML_A2], sim.model.mat_link[0, ML_SA2]
    c = sim.model.mat_voxel[0, MV_C_BOND]

    def twist():
        q = sim.state.voxel_q
        return to_rotvec(*qmul(q[0, 0], -q[0, 1], -q[0, 2], -q[0, 3], *q[1]))[0]

    sim.step(1)  # at rest: zero kinematics kept, damping valid from here on
    sim.state.voxel_q[1] = [math.cos(0.015), math.sin(0.015), 0.0, 0.0]
    sim.state.robot_budget[0, RB_CHECK] = 0.0  # the hand-set twist is a source of energy: no energy guard
    theta = twist()
    assert sim.step(1)
    assert int(sim.state.link_flags[0]) & (LF_LARGE | LF_VEL_VALID) == LF_LARGE | LF_VEL_VALID
    assert np.array_equal(sim.state.link_state[0, LS_ANG2:LS_ANG2 + 3], np.zeros(3))  # the step before's
    assert sim.state.link_out[0, 2, 0] == pytest.approx(a2 * theta, rel=1e-9)  # no damping in the change
    theta = twist()
    assert sim.step(1)
    assert int(sim.state.link_flags[0]) & LF_LARGE
    assert sim.state.link_out[0, 2, 0] == pytest.approx(theta * (a2 + 0.25 * c * sa2), rel=1e-9)


def test_without_the_rules_nothing_is_compiled_in():
    scene = Scene(np.array([1, 0, 1]).reshape(3, 1, 1), [BLOCK], voxel_size=S, gravity=G, floor=True,
                  collisions=True)
    assert Simulation(scene).features == F_GRAVITY | F_FLOOR | F_COLLIDE


def test_evosoro_files_read_with_the_cvxs_rules_and_others_without():
    for name in ("evosoro_walker.vxa", "evosoro_land_water.vxa"):
        scene = read_vxa(FIXTURES / name)
        assert (scene.rotation_damping, scene.friction, scene.collision_model, scene.bond_strain,
                scene.bond_mode) == (10.0, "cvxs", "cvxs", "cvxs", "cvxs")
    scene = read_vxa(FIXTURES / "voxcad_cantilever.vxa")
    assert (scene.rotation_damping, scene.friction, scene.collision_model, scene.bond_strain,
            scene.bond_mode) == (1.0, "voxelyze", "voxelyze", "voxelyze", "voxelyze")


def test_the_rules_round_trip_through_vxa_and_scene_files():
    scene = read_vxa(FIXTURES / "evosoro_walker.vxa")  # voxevo's writer writes no Simulator/GA
    for back in (parse_vxa(scene_to_vxa(scene)), scene_from_dict(scene_to_dict(scene))):
        assert (back.rotation_damping, back.friction, back.collision_model, back.bond_strain,
                back.bond_mode) == (10.0, "cvxs", "cvxs", "cvxs", "cvxs")
    plain = scene_to_vxa(read_vxa(FIXTURES / "voxcad_cantilever.vxa"))
    assert "Voxevo" + "Friction" not in plain and "VoxevoRotationDamping" not in plain


def test_bad_rules_are_refused_naming_where():
    vxa = scene_to_vxa(read_vxa(FIXTURES / "evosoro_walker.vxa"))
    with pytest.raises(SceneError, match=r"Simulator/Features/VoxevoFriction: 'sticky' must be"):
        parse_vxa(vxa.replace("<VoxevoFriction>cvxs<", "<VoxevoFriction>sticky<"))
    with pytest.raises(SceneError, match=r"Simulator/Features/VoxevoRotationDamping: -1.0 must be >= 0"):
        parse_vxa(vxa.replace("<VoxevoRotationDamping>10.0<", "<VoxevoRotationDamping>-1<"))
    with pytest.raises(SceneError, match=r"collision_model must be one of voxelyze, cvxs, not 'soft'"):
        Scene(np.ones((1, 1, 1), int), [BLOCK], collision_model="soft").validate()
    with pytest.raises(SceneError, match=r"simulation.friction: expected 'voxelyze' or 'cvxs'"):
        parse_scene_text("materials: {a: {}}\ngrid: {layers: [['1']]}\nsimulation: {friction: ice}\n")


# evosoro _voxcad_land_water (skriegman/evosoro @b95ec957, Voxelyze/*.cpp with g++ 12.2 -O3 -march=native,
# driven like its voxelyzeMain; 2026-12-25): the fixture's COM height (m, plus half a voxel: evosoro's
# voxel centres sit s/2 higher) after each 37 steps (0.0505 s) of the 367 it runs
TABLE_NATIVE_Z = (0.130434, 0.107475, 0.081772, 0.059481, 0.054874, 0.062625, 0.065318, 0.063055, 0.062317)


def _table_trace(model: str) -> np.ndarray:
    scene = read_vxa(FIXTURES / "evosoro_table.vxa")
    sim = Simulation(dataclasses.replace(scene, collision_model=model))
    z = []
    for _ in TABLE_NATIVE_Z:
        sim.step(37)
        assert sim.status == "ok", sim.reason  # the energy budget does not count contacts overlapping at rest
        z.append(sim.com()[2] + 0.5 * scene.voxel_size)
    return np.array(z)


def test_a_folding_table_settles_as_evosoro_with_its_contact_rule():
    """The belly voxels touch the legs at rest under evosoro's 1.5-voxel spheres (4 hops apart, over the
    3-hop exemption) and push as the soft table sags onto them: with the CVXS contact the COM tracks
    evosoro's to 1.5 % at every sample; with Voxelyze 0.9's (1.25 voxels, 5 hops) it is 3 % off or more."""
    native = np.array(TABLE_NATIVE_Z)
    cvxs, voxelyze = _table_trace("cvxs"), _table_trace("voxelyze")
    assert np.abs(cvxs / native - 1).max() < 0.015
    assert np.abs(voxelyze / native - 1).max() > 0.03


def test_cvxs_bond_strain_is_over_the_nominal_size():
    """CVXS_BondInternal::CalcLinForce: an actuated link's strain is (l - L0) / s, s the nominal size;
    Voxelyze 0.9's (l - L0) / L0. Both voxels at length factor 1.1 (L0 = 1.1 s), pulled to l = 1.12 s."""
    strain = {}
    for rule in ("cvxs", "voxelyze"):
        mat = Material(youngs_modulus=E, density=RHO, cte=0.01)
        act = Actuation(amplitude=10.0, period=1.0, clock="absolute")  # T = 10 sin(2 pi (t + 0.25)) = 10 at t = 0
        scene = Scene(np.ones((2, 1, 1), int), [mat], voxel_size=S, actuation=act, bond_strain=rule,
                      phase_offset=np.full((2, 1, 1), 0.25))
        sim = Simulation(scene)
        assert bool(sim.features & F_CVXS_STRAIN) == (rule == "cvxs")
        sim.state.voxel_pos[1, 0] = 1.12 * S
        sim.step(1)
        strain[rule] = sim.state.link_state[0, LS_STRAIN]
    assert strain["cvxs"] == pytest.approx(0.02, rel=1e-5)
    assert strain["voxelyze"] == pytest.approx(0.02 / 1.1, rel=1e-5)
