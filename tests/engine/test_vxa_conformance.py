"""VXA conformance: field files run as the tools that wrote them run them (issue 12).

Every file - the fixtures in tests/fixtures/vxa (one per dialect, always present) and, when the folder
is beside this checkout, the real files in ../shared/vxa - is read with every boundary region applied
to voxels (VoxCAD's touching rule) and run to its stop condition. Each result is checked against a
number nobody here chose: Euler-Bernoulli, Hooke's law, the overdamped fall of a body under global
damping, symmetry. Travel of actuated walkers has no closed form; it is pinned with the bound that
makes it physically sensible (a stride per actuation cycle no longer than the body's stroke).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from engine import Simulation, read_vxa
from engine.simulation import scene_steps, time_steps
from tests.engine.conftest import SHARED

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "vxa"
needs_shared = pytest.mark.shared  # deselected without ../shared/vxa (tests/conftest.py)

# (id, file, VXD overlays); the shared ones only when the folder exists
FIXTURE_FILES = [
    ("voxcad_cantilever", FIXTURES / "voxcad_cantilever.vxa", []),
    ("voxcad_tension", FIXTURES / "voxcad_tension.vxa", []),
    ("evosoro_walker", FIXTURES / "evosoro_walker.vxa", []),
    ("voxcraft_cube", FIXTURES / "voxcraft" / "base.vxa", [FIXTURES / "voxcraft" / "robot.vxd"]),
]
SHARED_FILES = [
    ("evosoro/Example_1", SHARED / "evosoro" / "Example_1.vxa", []),
    ("evosoro/Example_2", SHARED / "evosoro" / "Example_2.vxa", []),
    ("evosoro/Example_no_actuation", SHARED / "evosoro" / "Example_no_actuation.vxa", []),
    ("evosoro/Example_withPhaseOffset", SHARED / "evosoro" / "Example_withPhaseOffset.vxa", []),
    ("evosoro/SampleSimulation", SHARED / "evosoro" / "SampleSimulation.vxa", []),
    ("voxcraft-sim/base", SHARED / "voxcraft-sim" / "base.vxa", [SHARED / "voxcraft-sim" / "robot.vxd"]),
]
ALL_FILES = ([pytest.param(p, v, id=i) for i, p, v in FIXTURE_FILES]
             + [pytest.param(p, v, id=i, marks=needs_shared) for i, p, v in SHARED_FILES])


def _load(path, vxd=()):
    return read_vxa(path, list(vxd) or None)


def _run(scene, max_time: float | None = None):
    """Runs to the scene's stop condition (at most max_time); returns the simulation, the COM at the
    start, at the end of settling (evosoro's InitCmTime; the start when there is none) and the end."""
    sim = Simulation(scene)
    c0 = sim.com()
    settle = scene.actuation.start_time if scene.actuation is not None else 0.0
    if scene.stop_formula is not None and scene.stop_time is None:
        res = sim.run()  # the formula decides (checked between chunks of steps)
        assert res.ok, res.reason
        return sim, c0, c0, sim.com()
    total = scene_steps(scene, sim.dt) if (scene.stop_time or scene.stop_steps) else time_steps(max_time, sim.dt)
    if max_time is not None:
        total = min(total, time_steps(max_time, sim.dt))
    n_settle = min(time_steps(settle, sim.dt), total)
    sim.step(n_settle)
    c_settled = sim.com()
    sim.step(total - n_settle)
    assert sim.status == "ok", sim.reason
    return sim, c0, c_settled, sim.com()


# ---------------------------------------------------------------------------------------------------
# The harness: every region applies to voxels, every file reaches its stop condition


@pytest.mark.parametrize(("path", "vxd"), ALL_FILES)
def test_every_region_of_every_file_selects_voxels(path, vxd):
    scene = _load(path, vxd)
    assert not [w for w in scene.warnings if "region" in w], scene.warnings
    for k, bc in enumerate(scene.boundary_conditions):
        assert (bc.mask(scene.grid.shape) & (scene.grid > 0)).any(), f"region {k} of {path.name} selects nothing"


def test_the_voxcad_face_regions_select_the_end_layers():
    """A slab a hundredth (or 2%) of the workspace thick at an end touches exactly that end's layer."""
    cantilever = _load(FIXTURES / "voxcad_cantilever.vxa")
    clamp, load = (bc.mask(cantilever.grid.shape) for bc in cantilever.boundary_conditions)
    assert np.argwhere(clamp).tolist() == [[0, 0, 0]] and np.argwhere(load).tolist() == [[19, 0, 0]]
    tension = _load(FIXTURES / "voxcad_tension.vxa")
    fixed, forced = (bc.mask(tension.grid.shape) for bc in tension.boundary_conditions)
    assert fixed[0].all() and fixed.sum() == 9 and forced[5].all() and forced.sum() == 9


# ---------------------------------------------------------------------------------------------------
# VoxCAD dialect


def test_voxcad_cantilever_tip_deflection_is_euler_bernoulli():
    """20 x 1 x 1, 1 mm, E = 1 MPa, clamped face at x = 0, 0.03 mN on the far face: the tip deflects
    P L^3 / 3 E I with L = 19 mm (centre of the clamped voxel to the loaded one), I = s^4 / 12."""
    scene = _load(FIXTURES / "voxcad_cantilever.vxa")
    sim, _, _, _ = _run(scene)
    assert sim.time == pytest.approx(0.5, abs=sim.dt)
    assert sim.kinetic_energy() < 1e-20  # settled: statics
    s, e, p = 1e-3, 1e6, 3e-5
    eb = p * (19 * s) ** 3 / (3 * e * s**4 / 12)
    tip = sim.model.voxel_index[:, 0] == 19
    deflection = sim.model.voxel_rest_pos[tip, 2] - sim.positions[tip, 2]
    assert abs(deflection[0] - eb) / eb < 0.01
    root = sim.model.voxel_index[:, 0] == 0
    assert np.array_equal(sim.positions[root], sim.model.voxel_rest_pos[root])  # the clamp holds
    # evosoro voxelyzeMain @b95ec957, built -O2 here, 2026-12-15, runs this file for the same 110385
    # steps: its COM (20 equal masses) ends 0.313542002 voxel lower and 0.006828910 voxel shorter
    drop = (sim.model.voxel_rest_pos - sim.positions).mean(axis=0) / s
    assert drop[2] == pytest.approx(0.313542002, rel=1e-5) and drop[0] == pytest.approx(0.006828910, rel=1e-4)


def test_voxcad_tension_block_obeys_hookes_law_with_the_force_split():
    """6 x 3 x 3 block, nu not used (volume effects off): 9 mN shared by the 9 far-face voxels pulls
    each of the 9 parallel chains with 1 mN through 5 links of stiffness E s = 1000 N/m, so the far face
    moves F L / (E A) = 5 um, and column i by i um (uniform strain). Had each voxel got the whole 9 mN
    (no split) it would move 45 um."""
    scene = _load(FIXTURES / "voxcad_tension.vxa")
    assert scene.materials[0].poissons_ratio == 0.0
    sim, _, _, _ = _run(scene)
    assert sim.steps == 20000
    dx = sim.positions[:, 0] - sim.model.voxel_rest_pos[:, 0]
    column = sim.model.voxel_index[:, 0]
    per_link = (9e-3 / 9) / (1e6 * 1e-3)
    for i in range(6):
        assert dx[column == i] == pytest.approx(i * per_link, rel=1e-5, abs=1e-15)
    lateral = sim.positions[:, 1:] - sim.model.voxel_rest_pos[:, 1:]
    assert np.abs(lateral).max() < 1e-12  # no Poisson contraction, no shear


# ---------------------------------------------------------------------------------------------------
# evosoro dialect


def test_evosoro_walker_reads_evosoro_fields():
    scene = _load(FIXTURES / "evosoro_walker.vxa")
    act = scene.actuation
    assert (act.amplitude, act.period, act.start_time) == (14.0, 0.2, 0.2)  # TempAmp 39 - TempBase 25
    assert scene.stop_time == 1.2 and scene.gravity == 9.81 and scene.floor
    assert scene.phase_offset[:, 1, 0] == pytest.approx([-x / 6 for x in range(6)], abs=1e-6)
    assert scene.phase_offset[0, 0, 0] == 0 and np.ptp(scene.phase_offset[3], axis=0).max() == 0  # per cell
    assert [m.cte for m in scene.materials] == [0.0, 0.01]
    assert any("GA/FitnessFileName" in w for w in scene.warnings)
    # Simulator/GA marks an evosoro file: its size cap, 1 + GrowthAmplitude (0 when absent)
    assert act.max_length_factor == 1.0 and not act.contraction_only


def test_evosoro_walker_settles_in_place_then_walks_straight():
    """Mirror-symmetric in x (shape and materials) and in y (shape, materials and phases).

    - While InitCmTime holds the actuation off, the body only settles onto the floor: by the x mirror
      symmetry its COM does not move horizontally (bound: 1% of a voxel).
    - Actuated, the phase lag along x breaks the x symmetry only: it travels along x, and by the
      y mirror symmetry its sideways drift stays a small fraction of the travel.
    - Stride: 5 cycles from InitCmTime to the stop; a cycle's stride cannot exceed the stroke of the body,
      6 voxels x CTE 0.01 x 14 degC = 0.84 voxel.
    - Under evosoro's size cap (voxels only shrink) it barely moves: evosoro's voxelyzeMain gives
      (+0.00575, +0.00002) voxel (EVOSORO_FINAL_DIST); ours, with evosoro's CVXS rules
      (docs/vxa-dialects.md), (+0.00626, +0.00001). Under Voxelyze 0.9's rules it went -0.0090 along
      x (the direction hangs on the floor friction rule, test_evosoro_crawlers_stay_put_under_its_size_cap),
      and with the CVXS rules but Voxelyze 0.9's small-angle switch it drifted -0.0006 sideways.
    """
    scene = _load(FIXTURES / "evosoro_walker.vxa")
    sim, c0, settled, end = _run(scene)
    s = scene.voxel_size
    assert sim.time == pytest.approx(1.2, abs=sim.dt)
    assert np.abs(settled[:2] - c0[:2]).max() < 0.01 * s
    travel = (end - settled) / s
    cycles = (1.2 - 0.2) / 0.2
    assert abs(travel[0]) / cycles < 6 * 0.01 * 14
    assert abs(travel[1]) < 0.05 * abs(travel[0])
    assert travel[0] == pytest.approx(0.00575, rel=0.25)  # issue 22's floor: 25 % of evosoro's
    # pinned: +0.00626 voxel in 5 cycles (0.43 without the cap, as VoxCAD would run it); +0.00607
    # before the CVXS damping at mode changes (the stale kinematics, kernels._link_forces)
    assert travel[0] == pytest.approx(0.00626, rel=0.05)


# ---------------------------------------------------------------------------------------------------
# voxcraft-sim dialect


def _damped_fall(scene, t: float, z0: float, dt: float) -> tuple[float, float]:
    """COM height after t of falling from rest under gravity and global damping alone (no contact).

    m dv/dt = m g - c v with c = zeta_g 2 sqrt(m E s) (physics.md 2.1) for every voxel alike, so the
    internal forces cancel and the COM falls like one damped mass: v_t = m g / c, tau = m / c,
    z = z0 - v_t (t - tau (1 - exp(-t / tau))). The Euler integrator (damping from the start-of-step
    velocity, position from the new one) solves it step by step as v_n = v_t (1 - r^n), r = 1 - dt / tau,
    which lags by tau - dt instead of tau: z_n = z0 - v_t (t - (tau - dt)(1 - r^n)). Returns (z_n, v_t).
    """
    mat = scene.materials[0]
    s = scene.voxel_size
    m = mat.density * s**3
    c = mat.zeta_global * 2 * math.sqrt(m * mat.youngs_modulus * s)
    v_t, tau = m * scene.gravity / c, m / c
    n = round(t / dt)
    return z0 - v_t * (t - (tau - dt) * (1 - (1 - dt / tau) ** n)), v_t


def test_voxcraft_cube_reads_the_vxd_and_voxcraft_tags():
    scene = _load(FIXTURES / "voxcraft" / "base.vxa", [FIXTURES / "voxcraft" / "robot.vxd"])
    assert scene.grid.shape == (2, 2, 4) and scene.n_voxels == 8 and not scene.grid[:, :, :2].any()
    assert scene.gravity == 9.81 and scene.floor and not scene.collisions  # no Gravity element; EnableCollision 0
    act = scene.actuation
    assert (act.amplitude, act.period, act.contraction_only) == (10.0, 0.25, True)  # no EnableExpansion
    # one PhaseOffset value per non-empty voxel, in data order (x fastest, then y)
    assert scene.phase_offset[:, :, 2].T.ravel().tolist() == [0, 0.25, 0.25, 0.5]
    assert scene.phase_offset[:, :, 3].T.ravel().tolist() == [0.25, 0.5, 0.5, 0.75]
    assert scene.stop_time is None and scene.stop_steps == 1_000_000
    assert scene.stop_formula(0.0, 0, 0, 0.019) > 0 and not scene.stop_formula(0.0, 0, 0, 0.021) > 0


def test_voxcraft_cube_falls_at_its_damped_terminal_velocity_and_only_contracts():
    """Pulsing (contraction only), the cube falls two voxels' clearance without touching the floor, so
    its COM follows the damped fall exactly (the Euler integrator's discrete solution), and the
    formula stops the run at the first check after the COM crosses 2 cm. Its size never exceeds the
    rest size by more than elastic rebound (1%) while it contracts by several percent."""
    scene = _load(FIXTURES / "voxcraft" / "base.vxa", [FIXTURES / "voxcraft" / "robot.vxd"])
    sim = Simulation(scene)
    z0 = sim.com()[2]
    s = scene.voxel_size
    extents = []
    chunk = 1000  # the engine checks the stop formula every 1000 steps at most
    while scene.stop_formula(sim.time, *sim.com()) <= 0:
        for _ in range(10):
            sim.step(chunk // 10)
            extents.append(np.ptp(sim.positions[:, 0]))
        assert sim.status == "ok" and sim.time < 5.0
    z, v_t = _damped_fall(scene, sim.time, z0, sim.dt)
    assert sim.com()[2] == pytest.approx(z, abs=0.01 * v_t * sim.dt)  # 1% of one step's travel
    crossing = (z0 - 0.02) / v_t
    assert crossing < sim.time < crossing + chunk * sim.dt + 1e-3
    assert np.allclose(sim.com()[:2], s / 2)  # the 2 x 2 footprint's centre; nothing pushes it sideways
    assert max(extents) < 1.01 * s and min(extents) < 0.95 * s


# ---------------------------------------------------------------------------------------------------
# The real files (../shared/vxa)


@needs_shared
def test_voxcad_sample_tensile_bar_is_stretched_by_both_face_regions():
    """VoxCAD's SampleSimulation: a 10 x 5 x 5 bar, the face x = 0 fixed, the face x = 9 fixed and
    displaced by 20 um (both regions are slabs a hundredth of the workspace thick, which select nothing
    by voxel centre). No gravity, no stop condition: run 1 s. The displaced face moves exactly 20 um;
    the bar is stretched monotonically between the faces; each cross-section moves as one (the
    5 x 5 section and the load are symmetric) and nothing moves sideways."""
    scene = _load(SHARED / "evosoro" / "SampleSimulation.vxa")
    sim, _, _, _ = _run(scene, max_time=1.0)
    dx = sim.positions[:, 0] - sim.model.voxel_rest_pos[:, 0]
    column = sim.model.voxel_index[:, 0]
    means = np.array([dx[column == i].mean() for i in range(10)])
    assert means[0] == 0.0 and means[9] == pytest.approx(2e-5, rel=1e-9)
    assert np.all(np.diff(means) > 0)
    assert max(np.ptp(dx[column == i]) for i in range(10)) < 1e-12
    assert np.abs(sim.positions[:, 1:] - sim.model.voxel_rest_pos[:, 1:]).max() < 1e-12


@needs_shared
def test_voxcraft_demo_voxel_falls_at_its_damped_terminal_velocity():
    """voxcraft-sim's demo: one 1 cm voxel a voxel above the floor, no Damping element (so
    SlowDampingZ = 1: heavily overdamped), gravity on. In 1 s it falls at v_t = m g / c = 4.9 mm/s,
    short of the floor, so the COM follows the damped fall exactly."""
    scene = _load(SHARED / "voxcraft-sim" / "base.vxa", [SHARED / "voxcraft-sim" / "robot.vxd"])
    sim = Simulation(scene)
    z0 = sim.com()[2]
    res = sim.run()
    assert res.ok and sim.time == pytest.approx(1.0, abs=1000 * sim.dt)
    z, v_t = _damped_fall(scene, sim.time, z0, sim.dt)
    assert v_t == pytest.approx(9.81e-3 / 2)
    assert sim.com()[2] == pytest.approx(z, abs=0.01 * v_t * sim.dt)  # 1% of one step's travel
    assert sim.com()[:2].tolist() == [0.0, 0.0]


@needs_shared
def test_evosoro_passive_body_stays_put():
    """Example_no_actuation: the walker of Example_1 with the temperature off, on the floor under
    gravity for its 1 s. With no actuation nothing drives it sideways: the COM moves horizontally by
    far less than a voxel (bound 1e-4 voxel) and comes to rest."""
    scene = _load(SHARED / "evosoro" / "Example_no_actuation.vxa")
    sim, c0, _, end = _run(scene)
    assert np.abs(end[:2] - c0[:2]).max() < 1e-4 * scene.voxel_size
    assert sim.kinetic_energy() < 1e-12
    # evosoro voxelyzeMain @b95ec957, built -O2 here, 2026-12-15: same 49366 steps, the COM sags
    # 1.142857143 - 1.141626677 = 0.001230466 voxel onto its legs (floor stiffness 2 E s, gravity, the
    # hard/soft links in series)
    assert (c0[2] - end[2]) / scene.voxel_size == pytest.approx(0.001230466, rel=1e-5)


@needs_shared
def test_evosoro_example_1_walks_a_sensible_distance():
    """Example_1: 1 s at TempPeriod 0.025 s (40 cycles) of a 10-voxel-long body with CTE 0.01 and
    14 degC: a cycle's stride cannot exceed the body's stroke, 10 x 0.14 = 1.4 voxels. Under evosoro's
    size cap (GrowthAmplitude 0: voxels only shrink) it barely moves: evosoro's voxelyzeMain 0.0796
    voxel (EVOSORO_FINAL_DIST), ours 0.0794 with evosoro's CVXS rules (0.0734 before the damping at
    their mode changes, kernels._link_forces; 0.0289 under Voxelyze 0.9's,
    0.676 without the cap), within 25 % of evosoro's (issue 22's floor)."""
    scene = _load(SHARED / "evosoro" / "Example_1.vxa")
    assert scene.actuation.max_length_factor == 1.0
    _, c0, _, end = _run(scene)
    travel = np.hypot(*(end[:2] - c0[:2])) / scene.voxel_size
    assert travel / 40 < 1.4
    assert travel == pytest.approx(0.0796, rel=0.25)  # issue 22's floor
    assert travel == pytest.approx(0.0794, rel=0.05)  # pinned (voxels)


@needs_shared
@pytest.mark.parametrize(("name", "stop"), [("Example_2", 0.25), ("Example_withPhaseOffset", 3.24009463502)])
def test_evosoro_actuated_examples_run_to_their_stop_condition(name, stop):
    """Run to StopConditionValue without diverging. Their travel is compared with voxelyzeMain's below
    (test_evosoro_walkers_travel_as_voxelyzemain_under_its_size_cap)."""
    scene = _load(SHARED / "evosoro" / f"{name}.vxa")
    sim, _, _, _ = _run(scene)
    assert sim.time == pytest.approx(stop, abs=sim.dt)


# ---------------------------------------------------------------------------------------------------
# Side by side with evosoro's simulator
#
# The reference: evosoro's voxelyzeMain @b95ec957 (skriegman/evosoro, 2018-05-30; the Voxelyze-era
# VoxCAD simulator evosoro runs), built -O2 here with g++ 12.2 (USE_ZLIB_COMPRESSION), 2026-12-15.
# FinalDist is its fitness file's figure: the horizontal distance of the COM from IniCM (the COM at the
# first step past InitCmTime) to the last step, in voxels. Its step counts are those it ran.
EVOSORO_STEPS = {"Example_1": 49366, "Example_2": 5520, "Example_withPhaseOffset": 5059,
                 "Example_no_actuation": 49366, "evosoro_walker": 1185, "voxcad_cantilever": 110385}
EVOSORO_FINAL_DIST = {"Example_1": 0.0795605, "Example_2": 23.2315, "Example_withPhaseOffset": 9.86025,
                      "evosoro_walker": 0.00575154}


def _evosoro_path(name: str) -> Path:
    return FIXTURES / f"{name}.vxa" if name in ("evosoro_walker", "voxcad_cantilever") else (
        SHARED / "evosoro" / f"{name}.vxa")


def _final_dist(scene) -> tuple[Simulation, float]:
    """voxelyzeMain's FinalDist: IniCM after the first step past InitCmTime, the run to the stop."""
    sim = Simulation(scene)
    total = scene_steps(scene, sim.dt)
    n0 = math.floor(scene.actuation.start_time / sim.dt) + 1
    sim.step(n0)
    ini = sim.com()
    sim.step(total - n0)
    assert sim.status == "ok", sim.reason
    return sim, math.hypot(*(sim.com()[:2] - ini[:2])) / scene.voxel_size


@pytest.mark.parametrize("name", [pytest.param(n, marks=[] if n in ("evosoro_walker", "voxcad_cantilever")
                                               else [needs_shared]) for n in EVOSORO_STEPS])
def test_evosoro_files_run_voxelyzemains_step_count(name):
    """DtFrac x the recommended step and the stop rule (time: stop once past StopConditionValue) give
    the number of steps voxelyzeMain ran."""
    scene = _load(_evosoro_path(name))
    assert scene_steps(scene, Simulation(scene).model.dt) == EVOSORO_STEPS[name]


@needs_shared
@pytest.mark.parametrize("name", ["Example_2", "Example_withPhaseOffset"])
def test_evosoro_walkers_travel_as_voxelyzemain_under_its_size_cap(name):
    """As read (the reader gives evosoro files evosoro's size cap: CVXS_Voxel::EulerStep holds a voxel's
    scale at its last value once it would rise past (1 + GrowthAmplitude) x nominal, GrowthAmplitude 0
    when absent), the two walkers travel what voxelyzeMain reports; without the cap they travel 76 and
    60 voxels, what voxelyzeMain gives with the cap lifted (GrowthAmplitude 1 in the file: 54.6 and 56.1).

    - Example_2 (a hopper, 2.3 voxels a cycle) is not smooth in dt: over DtFrac 0.85-0.95 voxelyzeMain
      gives 23.2-24.9 voxels, this engine 23.4-25.4; at the file's 0.9, 25.37 against 23.23: 15%.
    - Example_withPhaseOffset: evosoro's angular global damping is 10 x SlowDampingZ (EulerStep's
      AngMomFact), Voxelyze 0.9's and ours 1 x; voxelyzeMain rebuilt with 1 x travels 12.475792 voxels.
      The travel (ours 11.41) lies between the two reference figures.
    """
    scene = _load(_evosoro_path(name))
    assert scene.actuation.max_length_factor == 1.0
    _, dist = _final_dist(scene)
    if name == "Example_2":
        assert dist == pytest.approx(EVOSORO_FINAL_DIST[name], rel=0.15)
    else:
        assert EVOSORO_FINAL_DIST[name] <= dist <= 12.475792


@pytest.mark.parametrize(("name", "cycles", "stroke", "ours"), [
    pytest.param("evosoro_walker", 5, 6 * 0.14, 0.00626, id="evosoro_walker"),
    pytest.param("Example_1", 40, 10 * 0.14, 0.0794, id="Example_1", marks=needs_shared),
])
def test_evosoro_crawlers_stay_put_under_its_size_cap(name, cycles, stroke, ours):
    """Contracting only, these two barely move in voxelyzeMain: 0.14% of the stroke bound (a stride per
    cycle no longer than the body's stroke, 6 or 10 voxels x CTE 0.01 x 14 degC) over their cycles;
    without the cap ours go 0.43 and 0.676 voxel (51% and 1.2% of the bound). Ours, capped as read and
    with evosoro's CVXS rules, stay under 0.25%: walker 0.0063 (evosoro 0.0058), Example_1 0.079
    (evosoro 0.080), pinned; both within 25 % of evosoro's (issue 22's floor). Under Voxelyze 0.9's
    rules they went 0.0090 and 0.029. The direction and the exact figure
    hang on model details in which evosoro's VoxCAD-era simulator and Voxelyze 0.9 differ
    (docs/vxa-dialects.md): with its floor friction rule replaced by Voxelyze 0.9's, voxelyzeMain's
    walker turns round (+0.0059 -> -0.0035 voxel). The cap is a hold, not a clamp: a
    voxel rising to nominal keeps its last size below it, up to one step's rise of the sine (0.0044 of
    its size here) short, for the half cycle; clamped at nominal instead (contraction_only) the walker
    goes 0.0033 and Example_1 0.026."""
    ref = EVOSORO_FINAL_DIST[name]
    assert ref < 0.0015 * cycles * stroke
    _, dist = _final_dist(_load(_evosoro_path(name)))
    assert dist < 0.0025 * cycles * stroke
    assert dist == pytest.approx(ours, rel=0.05)


def test_a_10_file_without_a_damping_element_gets_evosoros_constructor_damping():
    """No Damping element: evosoro's CVX_Sim keeps its constructor's BondDampingZ 0.1, ColDampingZ 1,
    SlowDampingZ 0.001 (evosoro voxelyzeMain @b95ec957, built -O2 here, 2026-12-15: Example_withPhaseOffset
    with its Damping element removed travels 24.835193 voxels, bit for bit as with those three values
    written in; with SlowDampingZ 1 it diverges to NaN). The reader's per-entry defaults (SlowDampingZ 1)
    hold only for an entry missing inside the element."""
    import re

    from engine.vxa import parse_vxa

    text = (FIXTURES / "evosoro_walker.vxa").read_text(encoding="iso-8859-1")
    bare = parse_vxa(re.sub(r"<Damping>.*?</Damping>", "", text, flags=re.DOTALL))
    assert {(m.zeta_internal, m.zeta_collision, m.zeta_global) for m in bare.materials} == {(0.1, 1.0, 0.001)}
    partial = parse_vxa(re.sub(r"<Damping>.*?</Damping>", "<Damping><BondDampingZ>1</BondDampingZ></Damping>",
                               text, flags=re.DOTALL))
    assert {(m.zeta_internal, m.zeta_collision, m.zeta_global) for m in partial.materials} == {(1.0, 1.0, 1.0)}
