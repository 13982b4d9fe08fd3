"""Hard cases: each stays stable (finite, bounded energy, shallow contact) or is reported as diverged."""


import numpy as np
import pytest

from engine import DOF_ALL, STANDARD_GRAVITY, Actuation, BoundaryCondition, Material, Scene, Simulation
from engine.layout import LF_LARGE

S = 0.01  # m, voxel size of every case
G = STANDARD_GRAVITY
FLOOR_DEPTH = 0.2  # voxels, the deepest floor penetration a stable case may show
OVERLAP_DEPTH = 0.5  # voxels, the deepest self-contact overlap (contact begins at 1.25 voxels apart)
ENERGY_SLACK = 1.05  # the integrator's energy error allowed on top of what the physics can supply


# --- scene builders ---------------------------------------------------------------------------------
def _scene(grid, materials, **kw):
    kw.setdefault("gravity", G)
    return Scene(np.asarray(grid, int), materials, voxel_size=S, **kw)


def stiffness_ratio_beam():
    """An 8x2x2 cantilever of alternating 100 kPa / 1 GPa slabs (ratio 10^4), clamped, sagging."""
    grid = np.ones((8, 2, 2), int)
    grid[1::2] = 2
    mats = [Material("stiff", youngs_modulus=1e9), Material("soft", youngs_modulus=1e5)]
    root = BoundaryCondition(where=[(0, j, k) for j in range(2) for k in range(2)], fixed=DOF_ALL)
    return _scene(grid, mats, boundary_conditions=[root])


def soft_block():
    """A 5x5x5 block of 10 kPa released on the floor: it sags about 5% under its own weight."""
    mat = Material("gel", youngs_modulus=1e4, mu_static=1.0, mu_kinetic=0.5, zeta_collision=0.5)
    return _scene(np.ones((5, 5, 5)), [mat], floor=True)


def actuated_bar(cte=0.05, amplitude=10.0):
    """A 6x2x2 bar on the floor, halves with CTE +-0.05 driven by +-10 degC: CTE*dT = 0.5."""
    grid = np.ones((6, 2, 2), int)
    grid[3:] = 2
    mats = [Material("plus", cte=cte, mu_static=1.0, mu_kinetic=0.5, zeta_collision=0.5),
            Material("minus", cte=-cte, mu_static=1.0, mu_kinetic=0.5, zeta_collision=0.5)]
    return _scene(grid, mats, floor=True, actuation=Actuation(amplitude=amplitude, period=0.05))


def dropped_cube(height=20):
    """A 3x3x3 cube of 1 MPa whose bottom starts `height` voxels above the floor (2 m/s at impact)."""
    grid = np.zeros((3, 3, height + 3), int)
    grid[:, :, height:] = 1
    mat = Material("cube", mu_static=1.0, mu_kinetic=0.5, zeta_collision=0.5)
    return _scene(grid, [mat], floor=True)


def sphere_mask(shape, centre, radius):
    idx = np.indices(shape).transpose(1, 2, 3, 0)
    return np.linalg.norm(idx - np.asarray(centre), axis=-1) <= radius


def sheet_over_sphere(n=30, radius=5, gap=1, sheet_e=1e5):
    """An n x n x 1 sheet released `gap` empty layers above a fixed voxel sphere (collisions on)."""
    top = 2 * radius
    shape = (n, n, top + gap + 2)
    ball = sphere_mask(shape, ((n - 1) / 2, (n - 1) / 2, radius), radius)
    grid = np.where(ball, 2, 0)
    grid[:, :, top + gap + 1] = 1
    mats = [Material("sheet", youngs_modulus=sheet_e, density=1e3, color=(0.9, 0.3, 0.2, 1)),
            Material("sphere", youngs_modulus=sheet_e, color=(0.3, 0.3, 0.8, 1))]
    fix = BoundaryCondition(where=ball, fixed=DOF_ALL)
    return _scene(grid, mats, collisions=True, boundary_conditions=[fix])


def loose_pile(shape=(10, 10, 20)):
    """1,000 unlinked voxels on a 3-D checkerboard (no two share a face) that collapse onto the floor."""
    idx = np.indices(shape).sum(axis=0)
    grid = (idx % 2 == 0).astype(int)
    mat = Material("grain", mu_static=0.5, mu_kinetic=0.3, zeta_collision=0.5)
    return _scene(grid, [mat], floor=True, collisions=True)


def checkerboard_cube(n=4, **kw):
    """An n^3 checkerboard of 1 MPa and 1 GPa voxels resting on the floor."""
    grid = 1 + (np.indices((n, n, n)).sum(axis=0) % 2)
    mats = [Material("soft", youngs_modulus=1e6, zeta_collision=0.5, mu_static=1.0, mu_kinetic=0.5),
            Material("hard", youngs_modulus=1e9, zeta_collision=0.5, mu_static=1.0, mu_kinetic=0.5)]
    return _scene(grid, mats, floor=True, **kw)


def free_block(n=4, **kw):
    """An n^3 block of 1 MPa floating free (no gravity, no floor)."""
    return _scene(np.ones((n, n, n)), [Material("block")], gravity=0.0, **kw)


def spinning_bar():
    """An 8x2x1 bar of 1 MPa: no gravity, no floor."""
    return _scene(np.ones((8, 2, 1)), [Material("bar")], gravity=0.0)


# --- measurements -----------------------------------------------------------------------------------
def run(sim, time, samples=50):
    """Runs `sim` and returns its result with full state samples."""
    return sim.run(time=time, record_every=time / samples, record_state=True)


def potential_drop(sim, res):
    """Gravity's work on the body since t = 0 at each sample, J."""
    mass = sim.masses.sum()
    return mass * sim.scene.gravity * (res.trace.com[0, 2] - res.trace.com[:, 2])


def energy_bound(sim, res, extra=0.0):
    """KE may not exceed the initial KE plus gravity's work plus `extra` (a source), with slack."""
    tr = res.trace
    bound = ENERGY_SLACK * (tr.kinetic_energy[0] + potential_drop(sim, res) + extra) + 1e-12
    return tr.kinetic_energy, bound


def floor_penetration(sim, res, scale=None):
    """Deepest floor penetration over the samples, in voxels; `scale` (T, n) is the base-size factor."""
    z = res.trace.positions[:, :, 2]
    grow = 0.0 if scale is None else (scale - 1.0) * S / 2
    return float(np.max(grow - z) / S)


def max_overlap(pos, a, b):
    """Deepest overlap between voxel sets a and b (index arrays) in one sample, in voxels."""
    d = np.linalg.norm(pos[a][:, None, :] - pos[b][None, :, :], axis=-1)
    if a is b:
        d[np.diag_indices_from(d)] = np.inf
    return float(1.25 - d.min() / S)


def assert_stable(sim, res, extra=0.0):
    ke, bound = energy_bound(sim, res, extra)
    assert res.status == "ok", res.reason
    assert np.isfinite(res.trace.positions).all() and np.isfinite(ke).all()
    assert (ke <= bound).all(), f"KE {ke.max():.3g} J beyond the bound {bound[np.argmax(ke - bound)]:.3g} J"


def assert_diverged(res):
    assert res.status == "diverged" and res.reason, (res.status, res.reason)


def settled(sim, res, quarter=0.25):
    """True if the KE of the last quarter stays below 1e-6 of the work of lifting the body one voxel."""
    ke = res.trace.kinetic_energy
    tail = ke[int(len(ke) * (1 - quarter)):]
    return bool(tail.max() < 1e-6 * sim.masses.sum() * G * S)


def stroke_energy(sim, strain):
    """Elastic energy of the body held at `strain` everywhere: what one actuation stroke can store."""
    e = np.array([m.youngs_modulus for m in sim.scene.materials])[sim.voxel_material - 1]
    return float((0.5 * e * strain**2 * S**3).sum())


def base_scale(sim, res):
    """(T, n) temperature factor 1 + CTE * T(t) of each voxel at each sample (no phase offsets)."""
    act = sim.scene.actuation
    temp = act.base + act.amplitude * np.sin(2 * np.pi * (res.trace.t - act.start_time) / act.period)
    cte = np.array([m.cte for m in sim.scene.materials])[sim.voxel_material - 1]
    return 1.0 + temp[:, None] * cte[None, :]


def worst_overlap(res, a, b):
    return max(max_overlap(p, a, b) for p in res.trace.positions)


# --- stable at the default rule (dt_rule "safe", dt_frac 1) ------------------------------------------
def test_stiffness_ratio_10e4_cantilever_is_stable():
    sim = Simulation(stiffness_ratio_beam())
    res = run(sim, 0.1)
    assert_stable(sim, res)


def test_10kpa_block_settles_on_the_floor():
    sim = Simulation(soft_block())
    res = run(sim, 0.5)
    assert_stable(sim, res)
    assert floor_penetration(sim, res) < FLOOR_DEPTH
    ke = res.trace.kinetic_energy
    assert ke[-1] < 0.01 * ke.max()


def test_actuation_with_cte_times_dt_of_half_is_stable():
    sim = Simulation(actuated_bar())
    res = run(sim, 0.2, samples=100)
    assert_stable(sim, res, extra=stroke_energy(sim, 0.5))
    assert floor_penetration(sim, res, base_scale(sim, res)) < FLOOR_DEPTH


def test_drop_from_20_voxel_heights_onto_the_floor():
    sim = Simulation(dropped_cube(20))
    res = run(sim, 0.35, samples=350)
    assert_stable(sim, res)
    assert floor_penetration(sim, res) < FLOOR_DEPTH
    assert res.trace.com[:, 2].min() < 1.5 * S  # it reached the floor (and bounces: zeta_c = 0.5)


def test_sheet_falls_onto_a_fixed_sphere_and_drapes():
    sim = Simulation(sheet_over_sphere())
    res = run(sim, 0.25, samples=25)
    assert_stable(sim, res)
    sheet, ball = (np.flatnonzero(sim.voxel_material == k) for k in (1, 2))
    assert worst_overlap(res, sheet, ball) < OVERLAP_DEPTH
    z = res.final_positions[sheet, 2]
    assert z.min() < z.max() - 5 * S  # the edges hang below the part lying on the sphere


def _pile(shape, time):
    sim = Simulation(loose_pile(shape))
    assert sim.model.n_links == 0
    rng = np.random.default_rng(1)
    sim.set_motion(velocity=rng.normal(0, 0.05, (sim.model.n_voxels, 3)))
    res = run(sim, time, samples=20)
    assert_stable(sim, res)
    assert floor_penetration(sim, res) < FLOOR_DEPTH
    every = np.arange(sim.model.n_voxels)
    assert worst_overlap(res, every, every) < OVERLAP_DEPTH
    return sim, res


def test_pile_of_1000_loose_voxels_collapses_with_self_collision():
    sim, res = _pile((20, 10, 10), 0.2)
    assert sim.model.n_voxels == 1000
    assert res.trace.com[-1, 2] < res.trace.com[0, 2] - 2 * S


@pytest.mark.slow
def test_tall_pile_of_1000_loose_voxels_comes_to_rest():
    sim, res = _pile((10, 10, 20), 1.0)
    assert res.trace.com[-1, 2] < 3 * S


def test_1mpa_1gpa_checkerboard_settles_on_the_floor():
    sim = Simulation(checkerboard_cube())
    res = run(sim, 0.2)
    assert_stable(sim, res)
    assert floor_penetration(sim, res) < FLOOR_DEPTH
    assert settled(sim, res)


@pytest.mark.parametrize("frac, settles", [(1.0, False), (0.25, True)])
def test_checkerboard_on_the_reference_rule_settles_only_at_a_quarter(frac, settles):
    """The issue's measurement on the C++ reference: the floor's 2Es is ignored by its step."""
    sim = Simulation(checkerboard_cube(dt_rule="reference", dt_frac=frac))
    res = run(sim, 0.2)
    if settles:
        assert res.status == "ok" and settled(sim, res)
    else:  # it gains energy that only gravity could have supplied: reported, not silently "ok"
        assert res.status == "diverged" and "kinetic energy" in res.reason, (res.status, res.reason)


def test_fast_whip_takes_the_large_angle_path_and_stays_bounded():
    """Half of an 8x2x1 bar starts turning at 500 rad/s (tip 17 m/s), the other half at rest."""
    sim = Simulation(spinning_bar())
    c = sim.com()
    v = np.cross([0.0, 0.0, 500.0], sim.positions - c)
    v[sim.positions[:, 0] < c[0]] = 0.0
    sim.set_motion(velocity=v)
    ke0, large, ke = sim.kinetic_energy(), 0, []
    for _ in range(200):
        sim.step(10)
        large += int((sim.state.link_flags & LF_LARGE).any())
        ke.append(sim.kinetic_energy())
    assert sim.status == "ok", sim.reason
    assert np.isfinite(sim.positions).all() and max(ke) <= ENERGY_SLACK * ke0
    assert large > 0


# --- the reference rule's fraction -------------------------------------------------------------------
def _perturbed_block(frac):
    sim = Simulation(free_block(dt_rule="reference", dt_frac=frac))
    sim.set_motion(velocity=np.random.default_rng(0).normal(0, 0.01, (sim.model.n_voxels, 3)))
    return sim


def test_reference_step_at_fraction_1_is_stable():
    sim = _perturbed_block(1.0)
    res = run(sim, 0.1)
    assert_stable(sim, res)


@pytest.mark.parametrize("frac", [1.5, 3.0])
def test_reference_step_beyond_fraction_1_is_detected(frac):
    sim = _perturbed_block(frac)
    res = run(sim, 0.1)
    assert_diverged(res)


def test_clapper_with_60_percent_actuation_and_self_contact_is_stable():
    """The paper's clapper (CTE +-0.02, +-30 degC: rest lengths swing by 60 %) at the default step.

    Contracted links are stiffer (E s^2 / L0); the safe rule must account for it.
    """
    from voxevo.tools.speed_error import clapper_scene

    sim = Simulation(clapper_scene(frac=1.0))
    contact = 0.0
    for _ in range(150):
        sim.step(int(1e-3 / sim.dt) + 1)
        contact = max(contact, float(np.abs(sim.state.voxel_col).max()))
    assert sim.status == "ok", sim.reason
    assert contact > 0.0  # the arms met
