"""Provides build_model: turns a Scene into the flat arrays of a Model (engine.model), and its initial State."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from engine.errors import SceneError
from engine.layout import (
    F_COLLIDE,
    F_CVXS_BOND_MODE,
    F_CVXS_CONTACT,
    F_CVXS_FRICTION,
    F_CVXS_STRAIN,
    F_DRAG,
    F_FIXED,
    F_FLOOR,
    F_GRAVITY,
    F_LOADS,
    F_MULTI,
    F_NONLINEAR,
    F_POISSON,
    F_THERMAL,
    F_WIDE_LINKS,
    LS_AREA,
    LS_COLS,
    LS_COLS_FULL,
    MAX_CURVE_POINTS,
    ML_A1,
    ML_A2,
    ML_AREA,
    ML_B1,
    ML_B2,
    ML_B3,
    ML_COLS,
    ML_CURVE,
    ML_E,
    ML_EHAT,
    ML_FAIL_STRAIN,
    ML_NPTS,
    ML_NU,
    ML_SA1,
    ML_SA2,
    ML_SB1,
    ML_SB2,
    ML_SB3,
    MV_C_BOND,
    MV_C_COLL,
    MV_C_GLOBAL_LIN,
    MV_C_GLOBAL_ROT,
    MV_COLS,
    MV_CTE,
    MV_CVXS_BOND_MODE,
    MV_CVXS_CONTACT,
    MV_CVXS_STRAIN,
    MV_E,
    MV_INERTIA,
    MV_INV_INERTIA,
    MV_INV_MASS,
    MV_K_PEN,
    MV_MASS,
    MV_MU_K,
    MV_MU_S,
    MV_NU,
    MV_SQRT_MASS,
    MV_WEIGHT,
    MV_ZETA_INT,
    RB_CHECK,
    RB_COLS,
    RP_ACTUATED,
    RP_AMPLITUDE,
    RP_BASE,
    RP_CLOCK0,
    RP_COLLISIONS,
    RP_COLS,
    RP_CONTRACT_ONLY,
    RP_CVXS_FRICTION,
    RP_DRAG,
    RP_DT,
    RP_E_FLOOR,
    RP_ENERGY_CHECK,
    RP_FLOOR,
    RP_GRAVITY,
    RP_MAX_LEN,
    RP_PERIOD,
    RP_REBUILD_DRIFT,
    RP_START,
    RP_VOXEL_SIZE,
    RP_WEIGHT,
    RR_COLS,
    VE_COLS,
    VE_DISP,
    VE_FORCE,
    VE_MOMENT,
    VE_ROT,
)
from engine.materials import Material, composite_curve, curve_strain
from engine.model import Model, State
from engine.scene import Scene
from engine.timestep import reference_time_step, safe_time_step

F32 = np.float32


def voxel_material_table(materials: list[Material], s: float, gravity: float, volume: bool = False,
                         rotation_damping: float = 1.0, cvxs_contact: bool = False,
                         cvxs_strain: bool = False, cvxs_bond_mode: bool = False) -> np.ndarray:
    """Derived per-material constants in float32 as Voxelyze keeps them (section 2.1); with `volume`
    (the scene's volume effects) each material's Poisson ratio enters MV_NU; `rotation_damping`
    (Scene.rotation_damping) scales the global damping of rotation, MV_C_GLOBAL_ROT (1: unchanged);
    `cvxs_contact`, `cvxs_strain` and `cvxs_bond_mode` (Scene.collision_model, bond_strain, bond_mode
    "cvxs") set MV_CVXS_CONTACT, MV_CVXS_STRAIN and MV_CVXS_BOND_MODE, switches per robot of a batch
    (each robot has its own rows)."""
    t = np.zeros((len(materials), MV_COLS), np.float64)
    s32 = F32(s)
    for r, m in enumerate(materials):
        e = F32(m.youngs_modulus)
        mass = F32(float(F32(m.density)) * s**3)
        inertia = F32(float(mass) * s * s / 6.0)
        c_m = F32(2.0 * math.sqrt(float(mass) * float(e) * s))
        c_i = F32(2.0 * math.sqrt(float(inertia) * float(e) * s**3))
        t[r, MV_MASS] = mass
        t[r, MV_INV_MASS] = F32(1.0) / mass
        t[r, MV_INERTIA] = inertia
        t[r, MV_INV_INERTIA] = F32(1.0) / inertia
        t[r, MV_SQRT_MASS] = F32(math.sqrt(mass))
        t[r, MV_ZETA_INT] = F32(m.zeta_internal)
        t[r, MV_C_GLOBAL_LIN] = F32(F32(m.zeta_global) * c_m)
        t[r, MV_C_GLOBAL_ROT] = F32(F32(F32(m.zeta_global) * F32(rotation_damping)) * c_i)
        t[r, MV_K_PEN] = F32(F32(2.0) * e * s32)
        t[r, MV_C_COLL] = F32(F32(m.zeta_collision) * c_m)
        t[r, MV_MU_S] = F32(m.mu_static)
        t[r, MV_MU_K] = F32(m.mu_kinetic)
        t[r, MV_CTE] = F32(m.cte)
        t[r, MV_WEIGHT] = F32(mass * F32(gravity))
        t[r, MV_E] = e
        t[r, MV_NU] = F32(m.poissons_ratio) if volume else 0.0
        t[r, MV_CVXS_CONTACT] = float(cvxs_contact)
        t[r, MV_CVXS_STRAIN] = float(cvxs_strain)
        t[r, MV_CVXS_BOND_MODE] = float(cvxs_bond_mode)
    return t


def set_bond_damping(mat_voxel: np.ndarray, dt: float) -> None:
    """Fills MV_C_BOND for time step dt: 2 sqrt(m) zeta / dt in float32 (section 4.5), so that each
    link reads it instead of dividing by dt at both of its ends every step."""
    for r in range(mat_voxel.shape[0]):
        mat_voxel[r, MV_C_BOND] = F32(2.0 * mat_voxel[r, MV_SQRT_MASS] * mat_voxel[r, MV_ZETA_INT] / dt)


@functools.lru_cache(maxsize=4096)
def _link_row(a: Material, b: Material, s: float, volume: bool = False) -> tuple:
    """link_material_row, remembered: a batch's robots share one palette."""
    return tuple(link_material_row(a, b, s, volume).tolist())


def link_material_row(a: Material, b: Material, s: float, volume: bool = False) -> np.ndarray:
    """Composite beam constants of a link between materials a and b (section 2.2), in float32.

    With `volume` (the scene's volume effects) the composite Poisson ratio and E-hat enter the
    stress law (ML_NU, ML_EHAT; section 11.3); without, nu acts only in the torsion constant a2. A
    link with a nonlinear material gets the composite stress-strain curve (ML_NPTS, ML_CURVE) and
    its failure strain is looked up on that curve (section 12).
    """
    e1, e2 = F32(a.youngs_modulus), F32(b.youngs_modulus)
    e = F32(F32(2.0) * e1 * e2 / (e1 + e2))
    if a.poissons_ratio == 0 and b.poissons_ratio == 0:
        nu = F32(0.0)
    else:
        def ehat(m):
            return F32(m.youngs_modulus) / F32((1 - 2 * m.poissons_ratio) * (1 + m.poissons_ratio))
        ec = F32(2.0) * ehat(a) * ehat(b) / (ehat(a) + ehat(b))
        nu = F32(math.sqrt((ec - e) / (2 * ec) + 1.0 / 16.0) - 0.25)
    L = F32(s)
    r = np.zeros(ML_COLS, np.float64)
    r[ML_E] = e
    r[ML_A1] = F32(e * L)
    r[ML_A2] = F32(e * L * L * L / (F32(12.0) * (F32(1.0) + nu)))
    r[ML_B1] = F32(e * L)
    r[ML_B2] = F32(e * L * L / F32(2.0))
    r[ML_B3] = F32(e * L * L * L / F32(6.0))
    r[ML_SA1] = F32(math.sqrt(r[ML_A1]))
    r[ML_SA2] = F32(math.sqrt(F32(r[ML_A2]) * L * L / F32(6.0)))
    r[ML_SB1] = F32(math.sqrt(r[ML_B1]))
    r[ML_SB2] = F32(math.sqrt(F32(r[ML_B2]) * L / F32(2.0)))
    r[ML_SB3] = F32(math.sqrt(F32(r[ML_B3]) * L * L / F32(6.0)))
    fails = [m.fail_stress for m in (a, b) if m.fail_stress is not None and m.fail_stress > 0]
    r[ML_FAIL_STRAIN] = F32(min(fails) / e) if fails else -1.0
    r[ML_AREA] = F32(L * L)
    r[ML_EHAT] = e
    if volume and nu != 0:
        r[ML_NU] = nu
        r[ML_EHAT] = F32(e / F32(F32(F32(1.0) - F32(2.0) * nu) * F32(F32(1.0) + nu)))
    if not (a.is_linear and b.is_linear):
        strains, stresses = composite_curve(a, b)
        if len(strains) > MAX_CURVE_POINTS:
            raise SceneError(f"materials '{a.name}' and '{b.name}': their link's stress-strain curve has "
                             f"{len(strains)} points; voxevo supports at most {MAX_CURVE_POINTS}")
        if len(strains) > 2:  # one segment is linear: no plasticity
            r[ML_NPTS] = len(strains)
            r[ML_CURVE:ML_CURVE + len(strains)] = strains
            r[ML_CURVE + MAX_CURVE_POINTS:ML_CURVE + MAX_CURVE_POINTS + len(strains)] = stresses
            if fails:
                r[ML_FAIL_STRAIN] = F32(curve_strain(strains, stresses, float(F32(min(fails)))))
    return r


def _voxels_and_links(grid: np.ndarray):
    """Voxel order is x fastest, then y, then z (VXA's order); links by axis, neg end first."""
    occ = grid > 0
    zyx = np.argwhere(occ.transpose(2, 1, 0))
    index = zyx[:, ::-1].astype(np.int64)
    ids = np.full(grid.shape, -1, np.int64)
    ids[index[:, 0], index[:, 1], index[:, 2]] = np.arange(len(index))
    n = len(index)
    voxel_links = np.full((n, 6), -1, np.int64)
    ends = []
    for axis in range(3):
        nb = index.copy()
        nb[:, axis] += 1
        inside = nb[:, axis] < grid.shape[axis]
        neg = np.nonzero(inside)[0]
        pos = ids[nb[neg, 0], nb[neg, 1], nb[neg, 2]]
        keep = pos >= 0
        neg, pos = neg[keep], pos[keep]
        first = sum(len(e) for e in ends)
        k = first + np.arange(len(neg))
        voxel_links[neg, 2 * axis] = k
        voxel_links[pos, 2 * axis + 1] = k
        ends.append(np.stack([neg, pos, np.full(len(neg), axis)], axis=1))
    link_ends = np.concatenate(ends).astype(np.int64) if ends else np.zeros((0, 3), np.int64)
    return index, ids, voxel_links, link_ends


def lattice_neighbours(index: np.ndarray) -> np.ndarray:
    """Each voxel's 3 x 3 x 3 block of lattice neighbours, for the drag mesh (Model.voxel_nbr).

    Args:
        index: (n_voxels, 3) lattice indices.

    Returns:
        (n_voxels, 27) int32: column 13 + dx + 3 dy + 9 dz holds the voxel at offset (dx, dy, dz), or -1.
    """
    n = len(index)
    out = np.full((n, 27), -1, np.int32)
    if n == 0:
        return out
    ids = np.full(tuple(index.max(axis=0) + 3), -1, np.int64)  # one empty cell of margin on each side
    ids[index[:, 0] + 1, index[:, 1] + 1, index[:, 2] + 1] = np.arange(n)
    for col in range(27):
        dx, dy, dz = col % 3 - 1, (col // 3) % 3 - 1, col // 9 - 1
        out[:, col] = ids[index[:, 0] + 1 + dx, index[:, 1] + 1 + dy, index[:, 2] + 1 + dz]
    return out


def stiffness_materials(scene: Scene, index: np.ndarray, voxel_mat: np.ndarray) -> tuple[list[Material], np.ndarray]:
    """The palette and voxel materials the builder uses: the scene's, or with `voxel_stiffness` one
    material per distinct (material, modulus) pair, its Young's modulus replaced by the voxel's.

    Everything Voxelyze derives from a voxel's modulus follows it (evosoro's CVX_Voxel::SetEMod:
    bond constants, global, bond and contact damping, floor stiffness, and so the time step), and the
    kernels see only more materials: a scene without the layer builds exactly as before.

    Args:
        scene: the (validated) scene.
        index: (n_voxels, 3) lattice indices.
        voxel_mat: (n_voxels,) 0-based palette rows.

    Returns:
        (materials, voxel_mat) with voxel_mat indexing the returned list.
    """
    if scene.voxel_stiffness is None:
        return list(scene.materials), voxel_mat
    e = np.asarray(scene.voxel_stiffness, np.float64)[index[:, 0], index[:, 1], index[:, 2]]
    pairs = np.stack([voxel_mat.astype(np.float64), e], axis=1)
    uniq, inverse = np.unique(pairs, axis=0, return_inverse=True)
    materials = [dataclasses.replace(scene.materials[int(m)], youngs_modulus=float(v)) for m, v in uniq.tolist()]
    return materials, np.asarray(inverse, np.int64).reshape(-1)


def _link_materials(scene: Scene, materials: list[Material], voxel_mat, link_ends):
    """One composite row per unordered material pair used by a link."""
    a, b = voxel_mat[link_ends[:, 0]], voxel_mat[link_ends[:, 1]]
    nm = len(materials)
    code = np.minimum(a, b) * nm + np.maximum(a, b)  # the sorted pair, ordered as (low, high)
    uniq, inverse = np.unique(code, return_inverse=True)
    rows = [_link_row(materials[c // nm], materials[c % nm], float(scene.voxel_size),
                      bool(scene.volume_effects)) for c in uniq.tolist()]
    table = np.array(rows, np.float64).reshape(len(rows), ML_COLS)
    return np.asarray(inverse, np.int64).reshape(-1), table


def _boundary_arrays(scene: Scene, ids: np.ndarray, n: int):
    dof = np.zeros(n, np.int64)
    ext = np.zeros((n, VE_COLS), np.float64)
    for bc in scene.boundary_conditions:
        sel = ids[bc.mask(ids.shape) & (ids >= 0)]
        if len(sel) == 0:
            continue
        share = 1.0 / len(sel) if bc.split else 1.0
        dof[sel] |= int(bc.fixed)
        if bc.fixed:
            ext[sel, VE_DISP:VE_DISP + 3] = bc.displacement
            ext[sel, VE_ROT:VE_ROT + 3] = bc.rotation
        ext[sel, VE_FORCE:VE_FORCE + 3] += np.asarray(bc.force, float) * share
        ext[sel, VE_MOMENT:VE_MOMENT + 3] += np.asarray(bc.torque, float) * share
    return dof, ext


def phase_table(scene: Scene, index) -> np.ndarray:
    """(cos, sin) of each voxel's actuation phase angle, the table the temperature kernel expands with.

    The material phase is looked up in the scene's palette through the grid (not the model's
    voxel_mat, which indexes the builder's palette: see stiffness_materials)."""
    voxel_mat = np.asarray(scene.grid)[index[:, 0], index[:, 1], index[:, 2]].astype(np.int64) - 1
    phase = np.array([m.temp_phase for m in scene.materials], np.float64)[voxel_mat]
    if scene.phase_offset is not None:
        phase = phase + np.asarray(scene.phase_offset, np.float64)[index[:, 0], index[:, 1], index[:, 2]]
    angle = 2.0 * np.pi * np.mod(phase, 1.0)
    return np.ascontiguousarray(np.stack([np.cos(angle), np.sin(angle)], axis=1))


def _robot_params(scene: Scene, dt: float, ext, mat_voxel, voxel_mat) -> np.ndarray:
    p = np.zeros((1, RP_COLS), np.float64)
    act = scene.actuation
    actuated = act is not None and (act.amplitude != 0.0 or act.base != 0.0)
    # the energy budget applies when nothing but gravity can add energy: no actuation, no loads,
    # no prescribed motion
    # (not with CVXS contact either: its 1.5-voxel spheres overlap diagonal neighbours more than 3 link hops
    # apart at rest, a store of energy the budget does not count; collision_model "cvxs")
    cvxs_contact = scene.collisions and scene.collision_model == "cvxs"
    p[0, RP_ENERGY_CHECK] = float(not actuated and not np.abs(ext).any() and not cvxs_contact)
    p[0, RP_WEIGHT] = mat_voxel[voxel_mat, MV_WEIGHT].sum() if scene.gravity != 0.0 else 0.0
    p[0, RP_E_FLOOR] = 1e-9 * (mat_voxel[voxel_mat, MV_E] * scene.voxel_size**3).sum()
    p[0, RP_DT] = dt
    p[0, RP_GRAVITY] = float(scene.gravity != 0.0)
    p[0, RP_FLOOR] = float(scene.floor)
    p[0, RP_COLLISIONS] = float(scene.collisions)
    p[0, RP_VOXEL_SIZE] = scene.voxel_size
    p[0, RP_REBUILD_DRIFT] = scene.collision_rebuild_drift * scene.voxel_size
    p[0, RP_PERIOD] = 1.0  # an inert actuation (amplitude 0) stays finite if its code is compiled in
    p[0, RP_DRAG] = scene.drag
    p[0, RP_CVXS_FRICTION] = float(scene.friction == "cvxs")
    if actuated:
        p[0, RP_ACTUATED] = 1.0
        p[0, RP_AMPLITUDE] = act.amplitude
        p[0, RP_PERIOD] = act.period
        p[0, RP_BASE] = act.base
        p[0, RP_START] = act.start_time
        p[0, RP_CLOCK0] = act.clock_origin
        p[0, RP_CONTRACT_ONLY] = float(act.contraction_only)
        p[0, RP_MAX_LEN] = 0.0 if act.max_length_factor is None else act.max_length_factor
    return p


def scene_features(robot_param: np.ndarray, voxel_mat, dof, ext, n_surface: int, mat_link=None,
                   mat_voxel=None) -> int:
    """The feature bits (layout.F_*) of a built scene: only what it uses is compiled into its step.

    mat_link (the link-material table, rows only for the material pairs links use) gives F_POISSON
    (volume effects with nu != 0) and F_NONLINEAR (a link with a stress-strain curve); mat_voxel
    gives F_CVXS_CONTACT, F_CVXS_STRAIN and F_CVXS_BOND_MODE (their switches; the first two with
    self-collision or actuation on).
    """
    p = robot_param[0]
    bits = 0
    bits |= F_GRAVITY if p[RP_GRAVITY] != 0.0 else 0
    bits |= F_FLOOR if p[RP_FLOOR] != 0.0 else 0
    bits |= F_COLLIDE if p[RP_COLLISIONS] != 0.0 and n_surface > 0 else 0
    bits |= F_THERMAL if p[RP_ACTUATED] != 0.0 else 0
    bits |= F_FIXED if (dof != 0).any() else 0
    bits |= F_LOADS if np.abs(ext[:, VE_FORCE:VE_MOMENT + 3]).any() else 0
    bits |= F_MULTI if len(voxel_mat) and (voxel_mat != voxel_mat[0]).any() else 0
    bits |= F_DRAG if p[RP_DRAG] != 0.0 else 0
    bits |= F_CVXS_FRICTION if p[RP_CVXS_FRICTION] != 0.0 and p[RP_FLOOR] != 0.0 else 0
    if mat_voxel is not None and len(voxel_mat):
        bits |= F_CVXS_CONTACT if bits & F_COLLIDE and mat_voxel[voxel_mat[0], MV_CVXS_CONTACT] != 0.0 else 0
        bits |= F_CVXS_STRAIN if bits & F_THERMAL and mat_voxel[voxel_mat[0], MV_CVXS_STRAIN] != 0.0 else 0
        bits |= F_CVXS_BOND_MODE if mat_voxel[voxel_mat[0], MV_CVXS_BOND_MODE] != 0.0 else 0
    if mat_link is not None and len(mat_link):
        bits |= F_POISSON if (mat_link[:, ML_NU] != 0.0).any() else 0
        bits |= F_NONLINEAR if (mat_link[:, ML_NPTS] > 0.0).any() else 0
    return bits


def build_model(scene: Scene, dt: float | None = None) -> Model:
    """Builds the flat arrays of a scene.

    Args:
        scene: the scene; validated here.
        dt: an explicit time step (s); by default the scene's rule times its dt_frac.

    Returns:
        The Model.

    Raises:
        SceneError: if the scene is not valid.
    """
    scene.validate()
    grid = np.asarray(scene.grid)
    index, ids, voxel_links, link_ends = _voxels_and_links(grid)
    voxel_mat = grid[index[:, 0], index[:, 1], index[:, 2]].astype(np.int64) - 1
    materials, voxel_mat = stiffness_materials(scene, index, voxel_mat)
    link_mat, mat_link = _link_materials(scene, materials, voxel_mat, link_ends)
    mat_voxel = voxel_material_table(materials, scene.voxel_size, scene.gravity, bool(scene.volume_effects),
                                     scene.rotation_damping, scene.collision_model == "cvxs",
                                     scene.bond_strain == "cvxs", scene.bond_mode == "cvxs")
    dof, ext = _boundary_arrays(scene, ids, len(index))
    dt_ref = reference_time_step(mat_voxel, mat_link, voxel_mat, link_ends, link_mat)
    if dt is None:
        rule = safe_time_step(mat_voxel, mat_link, voxel_mat, voxel_links, link_ends, link_mat, scene)
        dt = (dt_ref if scene.dt_rule == "reference" else rule) * scene.dt_frac
    if scene.collisions and scene.collision_voxels == "all":
        surf = np.arange(len(index), dtype=np.int64)
    elif scene.collisions:
        surf = np.nonzero((voxel_links >= 0).sum(axis=1) < 6)[0].astype(np.int64)
    else:
        surf = np.zeros(0, np.int64)
    voxel_surf = np.full(len(index), -1, np.int64)
    voxel_surf[surf] = np.arange(len(surf))
    from engine.collision import CVXS_EXCLUDE_HOPS, EXCLUDE_HOPS, _hop_exclusions  # Numba: only to build

    hops = CVXS_EXCLUDE_HOPS if scene.collision_model == "cvxs" else EXCLUDE_HOPS
    excl_ptr, excl_ids = _hop_exclusions(voxel_links, link_ends, surf, voxel_surf, hops)
    set_bond_damping(mat_voxel, float(dt))
    robot_param = _robot_params(scene, float(dt), ext, mat_voxel, voxel_mat)
    features = scene_features(robot_param, voxel_mat, dof, ext, len(surf), mat_link, mat_voxel)
    if not features & (F_FIXED | F_LOADS):
        ext = np.zeros((0, VE_COLS), np.float64)  # never read: kept empty (Simulation.set_force fills it)
    i32 = np.int32  # indices in 32 bits: less memory per voxel and link, and less to stream each step
    robot_range = np.array([[0, len(index), 0, len(link_ends), 0, len(surf)]], np.int64)
    return Model(
        voxel_index=index, voxel_rest_pos=index * float(scene.voxel_size), voxel_mat=voxel_mat.astype(i32),
        voxel_links=voxel_links.astype(i32),
        voxel_nbr=lattice_neighbours(index) if features & F_DRAG else np.zeros((0, 27), i32),
        voxel_dof=dof.astype(i32), voxel_ext=ext,
        voxel_phase=phase_table(scene, index) if features & F_THERMAL else np.zeros((0, 2)),
        mat_voxel=mat_voxel, link_ends=link_ends.astype(i32),
        link_mat=link_mat.astype(i32), mat_link=mat_link, surf_ids=surf.astype(i32), excl_ptr=excl_ptr,
        excl_ids=excl_ids.astype(i32), robot_param=robot_param, robot_range=robot_range, dt=float(dt),
        dt_reference=float(dt_ref),
        features=features,
    )


def wide_link_state(model: Model, link_state: np.ndarray) -> np.ndarray:
    """link_state with the columns of the volume effects and plasticity (LS_COLS_FULL wide), the
    added ones at their reset values: transverse area s^2 (float32), strain sum and offset 0."""
    if link_state.shape[1] >= LS_COLS_FULL:
        return link_state
    out = np.zeros((link_state.shape[0], LS_COLS_FULL))
    out[:, :link_state.shape[1]] = link_state
    s = F32(model.robot_param[0, RP_VOXEL_SIZE])
    out[:, LS_AREA] = F32(s * s)
    return out


def initial_state(model: Model) -> State:
    """The reset state: nominal positions, identity orientations, at rest, static friction set."""
    from engine.collision import MAX_CANDIDATES

    n, nl, ns = model.n_voxels, model.n_links, model.surf_ids.shape[0]
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    return State(
        voxel_pos=model.voxel_rest_pos.copy(), voxel_mom=np.zeros((n, 3)), voxel_q=q,
        voxel_ang=np.zeros((n, 3)), voxel_static=np.ones(n, np.bool_), voxel_temp=np.zeros(n),
        voxel_len=np.ones(n if model.features & F_THERMAL else 0, np.float32),
        voxel_col=np.zeros((n if model.features & F_COLLIDE else 0, 3)),
        voxel_corner=np.zeros((n if model.features & F_DRAG else 0, 8, 3)),  # written before each step's use
        voxel_pstrain=np.zeros((n if model.features & F_POISSON else 0, 3)),
        link_state=wide_link_state(model, np.zeros((nl, LS_COLS))) if model.features & F_WIDE_LINKS
        else np.zeros((nl, LS_COLS)),
        link_flags=np.zeros(nl, np.int32), link_out=np.zeros((nl, 4, 3)), surf_watch=np.full((ns, 3), np.inf),
        col_nbr=np.zeros((ns, MAX_CANDIDATES), np.int32), col_count=np.zeros(ns, np.int32),
        robot_budget=initial_budget(model.robot_param),
    )


def initial_budget(robot_param: np.ndarray) -> np.ndarray:
    """State.robot_budget before a run: the energy check on for robots with no source but gravity;
    KE0 and z0 are set when the run starts (the drivers at step 0)."""
    budget = np.zeros((robot_param.shape[0], RB_COLS))
    budget[:, RB_CHECK] = robot_param[:, RP_ENERGY_CHECK]
    return budget


__all__ = ["RR_COLS", "Model", "State", "build_model", "initial_state", "lattice_neighbours"]
