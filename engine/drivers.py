"""Provides the step loops: one scene parallel over its elements, or a batch parallel over robots.

Both run `_run_robot`, the one definition of a step's order (Voxelyze's doTimeStep, physics.md
section 3): temperatures for this time, in a fluid the voxels' corners on the drag mesh, all link
forces from the previous state, the collision candidates where surface voxels drifted, contact
forces from the start-of-step state, all voxels, then the transverse strains of the volume effects
for the next link pass; every `check_every` steps a divergence check. The drivers differ only in
the passes they hand it: parallel over elements (`_*_pass`, one scene) or serial over one robot's
ranges (`_*_serial`, inlined into the batch's loop over robots, which runs each robot on one thread).

Kernels take the arrays grouped: `model` (builder.Model, what the scenes are; kernels only read it)
and `state` (builder.State, what the steps change), named tuples of arrays; row r of
model.robot_param and model.robot_range describes robot r (a lone scene is robot 0).
"""

import math

import numpy as np
from numba import literally, njit, prange, types
from numba.extending import intrinsic

from engine.collision import _needs_rebuild, _rebuild_candidates
from engine.jit import NJ as _NJ  # registers the kernel sources' cache stamp (engine.jit)
from engine.jit import NJ_PLAIN as _NJ_PLAIN  # diagnostics: no contraction, the same sums as NumPy's
from engine.kernels import (
    _contact_force,
    _fix_voxel,
    _link_forces,
    _link_transverse,
    _set_temperatures,
    _voxel_corners,
    _voxel_poisson,
    _voxel_step,
)
from engine.layout import (
    F_COLLIDE,
    F_DRAG,
    F_FIXED,
    F_POISSON,
    F_THERMAL,
    LF_FAILED,
    LS_STRAIN,
    MV_INV_INERTIA,
    MV_INV_MASS,
    MV_MASS,
    RB_CHECK,
    RB_KE0,
    RB_Z0,
    RP_ACTUATED,
    RP_COLLISIONS,
    RP_DRAG,
    RP_DT,
    RP_E_FLOOR,
    RP_REBUILD_DRIFT,
    RP_VOXEL_SIZE,
    RP_WEIGHT,
    RR_L0,
    RR_L1,
    RR_S0,
    RR_S1,
    RR_V0,
    RR_V1,
)
from engine.model import (  # state arrays by index (engine.model)
    S_COL_COUNT,
    S_COL_NBR,
    S_LINK_FLAGS,
    S_LINK_OUT,
    S_LINK_STATE,
    S_ROBOT_BUDGET,
    S_SURF_WATCH,
    S_VOXEL_ANG,
    S_VOXEL_COL,
    S_VOXEL_CORNER,
    S_VOXEL_LEN,
    S_VOXEL_MOM,
    S_VOXEL_POS,
    S_VOXEL_PSTRAIN,
    S_VOXEL_Q,
    S_VOXEL_STATIC,
)

# Divergence codes returned by the drivers.
OK, NON_FINITE, STRAIN_LIMIT, RUNAWAY, ENERGY_GROWTH = 0, 1, 2, 3, 4
ENERGY_SLACK = 1.5  # KE may exceed its budget by this factor (symplectic Euler's energy wobble)


@njit(**_NJ_PLAIN)
def _check(r, strain_limit, model, state):
    """Cheap divergence test of robot r: non-finite state, a link strained past the limit, a voxel
    moving more than a quarter voxel in one step (no stable explicit step does that), or kinetic
    energy above what the scene's sources can supply (state.robot_budget). Returns (code, voxel).
    Failed links (section 12) carry no force and may stretch without bound: their strain is not a
    sign of divergence."""
    rr = model.robot_range[r]
    v0, v1, l0, l1 = rr[RR_V0], rr[RR_V1], rr[RR_L0], rr[RR_L1]
    param = model.robot_param[r]
    budget = state[S_ROBOT_BUDGET][r]
    voxel_pos = state[S_VOXEL_POS]
    voxel_mom = state[S_VOXEL_MOM]
    voxel_ang = state[S_VOXEL_ANG]
    voxel_mat, mat_voxel, link_ends = model.voxel_mat, model.mat_voxel, model.link_ends
    link_state = state[S_LINK_STATE]
    link_flags = state[S_LINK_FLAGS]
    dt = param[RP_DT]
    voxel_size = param[RP_VOXEL_SIZE]
    step_limit = 0.25 * voxel_size
    for i in range(v0, v1):
        s = voxel_pos[i, 0] + voxel_pos[i, 1] + voxel_pos[i, 2] + voxel_mom[i, 0] + voxel_mom[i, 1] + voxel_mom[i, 2]
        if not math.isfinite(s):
            return NON_FINITE, i
        im = mat_voxel[voxel_mat[i], MV_INV_MASS] * dt
        sp2 = (voxel_mom[i, 0] ** 2 + voxel_mom[i, 1] ** 2 + voxel_mom[i, 2] ** 2) * im * im
        if sp2 > step_limit * step_limit:
            return RUNAWAY, i
    for k in range(l0, l1):
        if abs(link_state[k, LS_STRAIN]) > strain_limit and (link_flags[k] & LF_FAILED) == 0:
            return STRAIN_LIMIT, link_ends[k, 0]
    if budget[RB_CHECK] != 0.0:
        _, _, cz, ke = _com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
        # with no source but gravity: KE <= KE0 + work of gravity (elastic energy starts at zero)
        allowed = budget[RB_KE0] + max(0.0, param[RP_WEIGHT] * (budget[RB_Z0] - cz))
        if ke > ENERGY_SLACK * allowed + param[RP_E_FLOOR]:
            return ENERGY_GROWTH, _fastest(v0, v1, voxel_mom, voxel_mat, mat_voxel)
    return OK, -1


@njit(**_NJ_PLAIN)
def _start_budget(r, model, state):
    """Robot r's energy budget starts from the state its run begins in: KE0 and the COM height z0."""
    rr = model.robot_range[r]
    _, _, cz, ke = _com_ke(rr[RR_V0], rr[RR_V1], state[S_VOXEL_POS], state[S_VOXEL_MOM], state[S_VOXEL_ANG],
                           model.voxel_mat, model.mat_voxel)
    state[S_ROBOT_BUDGET][r, RB_KE0] = ke
    state[S_ROBOT_BUDGET][r, RB_Z0] = cz


@njit(**_NJ_PLAIN)
def _record(r, k, t, model, state, out):
    """Sample k of robot r at time t (s): its COM (m) and kinetic energy (J), into the batch's output."""
    rr = model.robot_range[r]
    cx, cy, cz, ke = _com_ke(rr[RR_V0], rr[RR_V1], state[S_VOXEL_POS], state[S_VOXEL_MOM], state[S_VOXEL_ANG],
                             model.voxel_mat, model.mat_voxel)
    out.sample_t[r, k] = t
    out.sample_com[r, k, 0], out.sample_com[r, k, 1], out.sample_com[r, k, 2] = cx, cy, cz
    out.sample_ke[r, k] = ke


@intrinsic
def _fetch_add(typingctx, counter, inc):
    """Atomically adds inc to counter[0] and returns its value before: the batch's queue of robots."""
    sig = types.int64(counter, types.int64)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.atomic_rmw("add", ary.data, args[1], "seq_cst")

    return sig, codegen


@njit(**_NJ_PLAIN)
def _robot_queue(robot_steps, robot_range):
    """The batch's robots in falling order of estimated cost, steps x (links + voxels / 2)."""
    n = robot_steps.shape[0]
    cost = np.empty(n)
    for r in range(n):
        cost[r] = -robot_steps[r] * ((robot_range[r, RR_L1] - robot_range[r, RR_L0])
                                     + 0.5 * (robot_range[r, RR_V1] - robot_range[r, RR_V0]))
    return np.argsort(cost, kind="mergesort")


@njit(**_NJ_PLAIN)
def _has_pairs(s0, s1, col_count):
    """True if any surface voxel of [s0, s1) has a collision candidate."""
    for si in range(s0, s1):
        if col_count[si] > 0:
            return True
    return False


@njit(**_NJ_PLAIN)
def _clear_contacts(s0, s1, surf_ids, voxel_col):
    """Zero contact force on surface voxels [s0, s1) (after a rebuild: while no pair is in range the
    contact pass does not run, and no force of an ended contact may remain)."""
    for si in range(s0, s1):
        i = surf_ids[si]
        voxel_col[i, 0] = 0.0
        voxel_col[i, 1] = 0.0
        voxel_col[i, 2] = 0.0


@njit(**_NJ_PLAIN)
def _fastest(v0, v1, voxel_mom, voxel_mat, mat_voxel):
    """The voxel with the highest speed (the one to name when energy runs away)."""
    best = v0
    top = -1.0
    for i in range(v0, v1):
        im = mat_voxel[voxel_mat[i], MV_INV_MASS]
        sp = (voxel_mom[i, 0] ** 2 + voxel_mom[i, 1] ** 2 + voxel_mom[i, 2] ** 2) * im * im
        if sp > top:
            top = sp
            best = i
    return best


@njit(**_NJ_PLAIN)
def _com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel):
    """Mass-weighted centre of mass (m) and kinetic energy (J, translation + rotation)."""
    mt = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    ke = 0.0
    for i in range(v0, v1):
        mv = mat_voxel[voxel_mat[i]]
        m = mv[MV_MASS]
        mt += m
        cx += m * voxel_pos[i, 0]
        cy += m * voxel_pos[i, 1]
        cz += m * voxel_pos[i, 2]
        ke += 0.5 * mv[MV_INV_MASS] * (voxel_mom[i, 0] ** 2 + voxel_mom[i, 1] ** 2 + voxel_mom[i, 2] ** 2)
        ke += 0.5 * mv[MV_INV_INERTIA] * (voxel_ang[i, 0] ** 2 + voxel_ang[i, 1] ** 2 + voxel_ang[i, 2] ** 2)
    return cx / mt, cy / mt, cz / mt, ke


@njit(**_NJ_PLAIN)
def _finish(r, samples, steps, code, voxel, out):
    """Robot r's sample count and status (written here, not in the parallel loop: see engine.model)."""
    out.sample_count[r] = samples
    out.robot_status[r, 0], out.robot_status[r, 1], out.robot_status[r, 2] = steps, code, voxel


# The passes. Each binds the arrays it needs before its element loop (one reference-count update
# per array, not per element) with one assignment each (see engine.model). Lone scene: parallel over
# the elements of [lo, hi), each writing only its own rows.
@njit(parallel=True, **_NJ)
def _links_pass(features, s, l0, l1, model, state):
    """Forces of links [l0, l1), in parallel."""
    voxel_pos = state[S_VOXEL_POS]
    voxel_q = state[S_VOXEL_Q]
    voxel_len = state[S_VOXEL_LEN]
    link_state = state[S_LINK_STATE]
    link_flags = state[S_LINK_FLAGS]
    link_out = state[S_LINK_OUT]
    voxel_mat, mat_voxel, link_ends, link_mat, mat_link = (model.voxel_mat, model.mat_voxel, model.link_ends,
                                                           model.link_mat, model.mat_link)
    for k in prange(l0, l1):
        _link_forces(k, features, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                     mat_link, s, link_state, link_flags, link_out)


@njit(parallel=True, **_NJ)
def _transverse_pass(features, s, l0, l1, model, state):
    """Transverse areas and strain sums of links [l0, l1) for the next force pass (volume effects), in
    parallel: each link writes only its own LS_AREA and LS_TSUM and reads its voxels' strains of this step
    (State.voxel_pstrain, from the voxel pass), not written here."""
    link_state = state[S_LINK_STATE]
    voxel_pstrain = state[S_VOXEL_PSTRAIN]
    link_ends, link_mat, mat_link, voxel_mat, mat_voxel = (model.link_ends, model.link_mat, model.mat_link,
                                                           model.voxel_mat, model.mat_voxel)
    for k in prange(l0, l1):
        _link_transverse(k, features, s, link_ends, link_mat, mat_link, voxel_mat, mat_voxel, voxel_pstrain,
                         link_state)


@njit(parallel=True, **_NJ)
def _contacts_pass(features, s, s0, s1, model, state):
    """Self-contact force of surface voxels [s0, s1) from their candidate lists, in parallel (gathered)."""
    col_nbr = state[S_COL_NBR]
    col_count = state[S_COL_COUNT]
    voxel_pos = state[S_VOXEL_POS]
    voxel_mom = state[S_VOXEL_MOM]
    voxel_len = state[S_VOXEL_LEN]
    voxel_col = state[S_VOXEL_COL]
    surf_ids, voxel_mat, mat_voxel = model.surf_ids, model.voxel_mat, model.mat_voxel
    for si in prange(s0, s1):
        i = surf_ids[si]
        voxel_col[i, 0], voxel_col[i, 1], voxel_col[i, 2] = _contact_force(
            si, features, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat, mat_voxel, s)


@njit(parallel=True, **_NJ)
def _corners_pass(features, p, v0, v1, model, state):
    """Surface-mesh corners of voxels [v0, v1) for the fluid drag, in parallel: each voxel writes only
    its own rows of voxel_corner, from its own pose and links (read, not written, here)."""
    voxel_pos = state[S_VOXEL_POS]
    voxel_q = state[S_VOXEL_Q]
    link_state = state[S_LINK_STATE]
    voxel_corner = state[S_VOXEL_CORNER]
    voxel_mat, mat_voxel, voxel_links, link_ends = model.voxel_mat, model.mat_voxel, model.voxel_links, model.link_ends
    s = p[RP_VOXEL_SIZE]
    for i in prange(v0, v1):
        _voxel_corners(i, features, s, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_pos, voxel_q,
                       voxel_corner)


@njit(parallel=True, **_NJ)
def _voxels_pass(features, p, v0, v1, model, state):
    """Integrates voxels [v0, v1) of the robot whose parameter row is p, in parallel (each gathers its
    own links' outputs); fixed degrees of freedom after the free step (all fixed: instead of it)."""
    voxel_len = state[S_VOXEL_LEN]
    voxel_col = state[S_VOXEL_COL]
    link_out = state[S_LINK_OUT]
    voxel_pos = state[S_VOXEL_POS]
    voxel_mom = state[S_VOXEL_MOM]
    voxel_q = state[S_VOXEL_Q]
    voxel_ang = state[S_VOXEL_ANG]
    voxel_static = state[S_VOXEL_STATIC]
    voxel_corner = state[S_VOXEL_CORNER]
    link_state = state[S_LINK_STATE]
    voxel_pstrain = state[S_VOXEL_PSTRAIN]
    voxel_mat, mat_voxel, voxel_links, voxel_ext = model.voxel_mat, model.mat_voxel, model.voxel_links, model.voxel_ext
    voxel_dof, voxel_rest_pos, voxel_nbr, link_ends = (model.voxel_dof, model.voxel_rest_pos, model.voxel_nbr,
                                                       model.link_ends)
    for i in prange(v0, v1):
        dof = voxel_dof[i] if features & F_FIXED else 0
        if dof != 63:
            _voxel_step(i, features, p, voxel_mat, mat_voxel, voxel_links, link_out, voxel_ext, voxel_len, voxel_col,
                        voxel_nbr, voxel_corner, voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static)
        if dof != 0:
            _fix_voxel(i, dof, voxel_ext, voxel_rest_pos, voxel_pos, voxel_mom, voxel_q, voxel_ang)
        if features & F_POISSON:  # the voxel's strains of this step, for the transverse pass
            _voxel_poisson(i, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_dof, voxel_ext,
                           voxel_pstrain)


# A robot of a batch: the same loops, serial, inlined into the batch's parallel loop over robots.
@njit(inline="always", **_NJ)
def _links_serial(features, s, l0, l1, model, state):
    voxel_pos = state[S_VOXEL_POS]
    voxel_q = state[S_VOXEL_Q]
    voxel_len = state[S_VOXEL_LEN]
    link_state = state[S_LINK_STATE]
    link_flags = state[S_LINK_FLAGS]
    link_out = state[S_LINK_OUT]
    voxel_mat, mat_voxel, link_ends, link_mat, mat_link = (model.voxel_mat, model.mat_voxel, model.link_ends,
                                                           model.link_mat, model.mat_link)
    for k in range(l0, l1):
        _link_forces(k, features, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                     mat_link, s, link_state, link_flags, link_out)


@njit(inline="always", **_NJ)
def _transverse_serial(features, s, l0, l1, model, state):
    link_state = state[S_LINK_STATE]
    voxel_pstrain = state[S_VOXEL_PSTRAIN]
    link_ends, link_mat, mat_link, voxel_mat, mat_voxel = (model.link_ends, model.link_mat, model.mat_link,
                                                           model.voxel_mat, model.mat_voxel)
    for k in range(l0, l1):
        _link_transverse(k, features, s, link_ends, link_mat, mat_link, voxel_mat, mat_voxel, voxel_pstrain,
                         link_state)


@njit(inline="always", **_NJ)
def _contacts_serial(features, s, s0, s1, model, state):
    col_nbr = state[S_COL_NBR]
    col_count = state[S_COL_COUNT]
    voxel_pos = state[S_VOXEL_POS]
    voxel_mom = state[S_VOXEL_MOM]
    voxel_len = state[S_VOXEL_LEN]
    voxel_col = state[S_VOXEL_COL]
    surf_ids, voxel_mat, mat_voxel = model.surf_ids, model.voxel_mat, model.mat_voxel
    for si in range(s0, s1):
        if col_count[si] > 0:  # no candidate: its force stays the zero written at the last rebuild
            i = surf_ids[si]
            voxel_col[i, 0], voxel_col[i, 1], voxel_col[i, 2] = _contact_force(
                si, features, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat, mat_voxel,
                s)


@njit(inline="always", **_NJ)
def _corners_serial(features, p, v0, v1, model, state):
    voxel_pos = state[S_VOXEL_POS]
    voxel_q = state[S_VOXEL_Q]
    link_state = state[S_LINK_STATE]
    voxel_corner = state[S_VOXEL_CORNER]
    voxel_mat, mat_voxel, voxel_links, link_ends = model.voxel_mat, model.mat_voxel, model.voxel_links, model.link_ends
    s = p[RP_VOXEL_SIZE]
    for i in range(v0, v1):
        _voxel_corners(i, features, s, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_pos, voxel_q,
                       voxel_corner)


@njit(inline="always", **_NJ)
def _voxels_serial(features, p, v0, v1, model, state):
    voxel_len = state[S_VOXEL_LEN]
    voxel_col = state[S_VOXEL_COL]
    link_out = state[S_LINK_OUT]
    voxel_pos = state[S_VOXEL_POS]
    voxel_mom = state[S_VOXEL_MOM]
    voxel_q = state[S_VOXEL_Q]
    voxel_ang = state[S_VOXEL_ANG]
    voxel_static = state[S_VOXEL_STATIC]
    voxel_corner = state[S_VOXEL_CORNER]
    link_state = state[S_LINK_STATE]
    voxel_pstrain = state[S_VOXEL_PSTRAIN]
    voxel_mat, mat_voxel, voxel_links, voxel_ext = model.voxel_mat, model.mat_voxel, model.voxel_links, model.voxel_ext
    voxel_dof, voxel_rest_pos, voxel_nbr, link_ends = (model.voxel_dof, model.voxel_rest_pos, model.voxel_nbr,
                                                       model.link_ends)
    for i in range(v0, v1):
        dof = voxel_dof[i] if features & F_FIXED else 0
        if dof != 63:
            _voxel_step(i, features, p, voxel_mat, mat_voxel, voxel_links, link_out, voxel_ext, voxel_len, voxel_col,
                        voxel_nbr, voxel_corner, voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static)
        if dof != 0:
            _fix_voxel(i, dof, voxel_ext, voxel_rest_pos, voxel_pos, voxel_mom, voxel_q, voxel_ang)
        if features & F_POISSON:  # the voxel's strains of this step, for the transverse pass
            _voxel_poisson(i, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_dof, voxel_ext,
                           voxel_pstrain)


@njit(inline="always", **_NJ)
def _no_pass(features, s, lo, hi, model, state):
    """The transverse pass of scenes without volume effects, the corner pass of scenes without drag: nothing."""


@njit(inline="always", **_NJ)
def _run_robot(f_links, f_contacts, f_voxels, r, step0, n_steps, check_every, strain_limit, model, state,
               corners, links, transverse, contacts, voxels):
    """Advances robot r from step `step0` by up to n_steps: the step order of both drivers.

    f_links, f_contacts, f_voxels: the feature bits (layout.F_*) that each pass is compiled for;
    corners, links, transverse, contacts, voxels: the passes (parallel or serial). Each robot's own
    switches (gravity, floor, actuation, collisions, drag) still apply. The energy budget starts at step 0.
    Returns (steps taken, divergence code, voxel).
    """
    p = model.robot_param[r]
    rr = model.robot_range[r]
    v0, v1, l0, l1, s0, s1 = rr[RR_V0], rr[RR_V1], rr[RR_L0], rr[RR_L1], rr[RR_S0], rr[RR_S1]
    dt = p[RP_DT]
    s = p[RP_VOXEL_SIZE]
    actuated = (f_voxels & F_THERMAL) != 0 and p[RP_ACTUATED] != 0.0
    collide = (f_voxels & F_COLLIDE) != 0 and p[RP_COLLISIONS] != 0.0 and s1 > s0
    drag = (f_voxels & F_DRAG) != 0 and p[RP_DRAG] != 0.0
    if step0 == 0:
        _start_budget(r, model, state)
    pairs = collide and _has_pairs(s0, s1, state[S_COL_COUNT])  # the lists change only at a rebuild
    for n in range(n_steps):
        if actuated:
            _set_temperatures(r, (step0 + n) * dt, model, state)
        if drag:  # the drag mesh's corners from the poses now and, before the link pass, the last strains
            corners(f_voxels, p, v0, v1, model, state)
        links(f_links, s, l0, l1, model, state)
        if collide:
            if _needs_rebuild(s0, s1, model.surf_ids, state[S_SURF_WATCH], state[S_VOXEL_POS], p[RP_REBUILD_DRIFT]):
                _rebuild_candidates(s0, s1, model.surf_ids, state[S_VOXEL_POS], model.excl_ptr, model.excl_ids,
                                    2.5 * s, state[S_SURF_WATCH], state[S_COL_NBR], state[S_COL_COUNT])
                _clear_contacts(s0, s1, model.surf_ids, state[S_VOXEL_COL])
                pairs = _has_pairs(s0, s1, state[S_COL_COUNT])
            if pairs:  # no pair in range, no collision work
                contacts(f_contacts, s, s0, s1, model, state)
        voxels(f_voxels, p, v0, v1, model, state)
        # transverse info for the next link pass: reads only this step's strains, which nothing after
        # the link pass changes, and writes only what the next link pass reads
        transverse(f_voxels, s, l0, l1, model, state)
        if (n + 1) % check_every == 0 or n + 1 == n_steps:
            code, bad = _check(r, strain_limit, model, state)
            if code != OK:
                return n + 1, code, bad
    return n_steps, OK, -1


@njit(**_NJ)
def _advance(f_links, f_contacts, f_voxels, poisson, drag, n_steps, step0, check_every, strain_limit, model, state):
    """Advances one scene (robot 0 of the tables) by up to n_steps; each pass runs in parallel.

    f_links, f_contacts, f_voxels: the scene's feature bits that each pass reads (layout.F_*),
    passed as literals so that each pass is compiled for them. poisson: None for a scene without
    volume effects, so that Numba prunes the transverse pass at typing time (it prunes `is None` tests
    of arguments, not bit tests of literals: compiling that parallel pass into every variant made each
    new feature set take about 5x as long to compile), else 1; drag: the same for the corner pass of
    the fluid drag (None without F_DRAG). Returns (steps taken, code, voxel).
    """
    literally(f_links)
    literally(f_contacts)
    literally(f_voxels)
    if drag is None:
        if poisson is None:
            return _run_robot(f_links, f_contacts, f_voxels, 0, step0, n_steps, check_every, strain_limit, model,
                              state, _no_pass, _links_pass, _no_pass, _contacts_pass, _voxels_pass)
        return _run_robot(f_links, f_contacts, f_voxels, 0, step0, n_steps, check_every, strain_limit, model, state,
                          _no_pass, _links_pass, _transverse_pass, _contacts_pass, _voxels_pass)
    if poisson is None:
        return _run_robot(f_links, f_contacts, f_voxels, 0, step0, n_steps, check_every, strain_limit, model, state,
                          _corners_pass, _links_pass, _no_pass, _contacts_pass, _voxels_pass)
    return _run_robot(f_links, f_contacts, f_voxels, 0, step0, n_steps, check_every, strain_limit, model, state,
                      _corners_pass, _links_pass, _transverse_pass, _contacts_pass, _voxels_pass)


@njit(**_NJ)
def _run_batch(features, poisson, robot_steps, robot_sample_every, check_every, strain_limit, model, state, out):
    """Runs every robot to its own step count, robots in parallel; samples COM and KE.

    features: the union of the robots' feature bits, made a literal here so that the robot loop is
    compiled for it; each robot's own switches still apply within it. poisson: None when no robot has
    volume effects, so that Numba prunes the transverse pass at typing time (as _advance), else 1.
    out (batch.BatchOutput): sample_t, sample_com, sample_ke, sample_count, and robot_status[r] =
    (steps taken, divergence code, voxel).
    """
    literally(features)
    _batch_robots(features, poisson, robot_steps, robot_sample_every, check_every, strain_limit, model, state, out)


@njit(parallel=True, **_NJ)
def _batch_robots(features, poisson, robot_steps, robot_sample_every, check_every, strain_limit, model, state, out):
    """The robot loop of _run_batch (features arrives as a literal). Each robot steps in chunks that
    end at its sample times, as Simulation.run steps a lone scene (the same divergence checks). The
    serial corner pass is inlined whatever the features; its body (kernels._voxel_corners,
    only_with(F_DRAG)) is compiled only into a batch with fluid drag."""
    # Robots are taken one at a time from a shared queue, longest first: a thread that finishes a robot
    # takes the next, so the short robots fill the gaps of the long ones (Numba's prange hands each
    # thread a fixed block; run-time costs differ from any estimate by up to 2x). Each thread's first
    # iteration works the queue until it is empty, its later ones find it empty. A robot still runs
    # alone on one thread: results do not depend on which thread, or on the order.
    n_robots = robot_steps.shape[0]
    queue = _robot_queue(robot_steps, model.robot_range)
    head = np.zeros(1, np.int64)
    for _ in prange(n_robots):
        while True:
            nxt = _fetch_add(head, 1)
            if nxt >= n_robots:
                break
            r = queue[nxt]
            n_steps = robot_steps[r]
            every = robot_sample_every[r]
            dt = model.robot_param[r, RP_DT]
            _record(r, 0, 0.0, model, state, out)
            k = 1
            done = 0
            code = OK
            bad = -1
            while done < n_steps:
                chunk = min(every - done % every, n_steps - done)
                if poisson is None:
                    taken, code, bad = _run_robot(features, features, features, r, done, chunk, check_every,
                                                  strain_limit, model, state, _corners_serial, _links_serial,
                                                  _no_pass, _contacts_serial, _voxels_serial)
                else:
                    taken, code, bad = _run_robot(features, features, features, r, done, chunk, check_every,
                                                  strain_limit, model, state, _corners_serial, _links_serial,
                                                  _transverse_serial, _contacts_serial, _voxels_serial)
                done += taken
                _record(r, k, done * dt, model, state, out)
                k += 1
                if code != OK:
                    break
            _finish(r, k, done, code, bad, out)


def literal_entry(dispatcher, args: tuple, n_literal: int):
    """The compiled entry point of `dispatcher` for `args`, its first n_literal arguments (ints) taken
    as literals; compiled (or loaded from the cache) on first use.

    Calling a literal-dispatched function through Numba's dispatcher re-types it on every call (tens
    of ms); callers that step in chunks keep this entry point and call it directly instead. The
    entry point does not check argument types: call it with arrays of the types it was made for.
    """
    key = tuple([types.literal(int(a)) for a in args[:n_literal]]
                + [dispatcher.typeof_pyval(a) for a in args[n_literal:]])
    if key not in dispatcher.overloads:
        dispatcher.compile(key)
    return dispatcher.overloads[key].entry_point
