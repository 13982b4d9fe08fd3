"""Provides the step loops: one scene parallel over its elements, or a batch parallel over robots.

Order of one step (Voxelyze's doTimeStep, physics.md section 3): temperatures for this time, all
link forces from the previous state, contact forces from the start-of-step state, all voxels.
"""

import math

import numpy as np
from numba import literally, njit, prange, types

from engine.jit import NJ as _NJ  # first: registers the cache stamp of the kernel sources
from engine.jit import NJ_PLAIN as _NJ_PLAIN  # diagnostics: no contraction, the same sums as NumPy's
from engine.collision import _needs_rebuild, _rebuild_candidates
from engine.kernels import _contact_force, _link_forces, _link_transverse, _set_temperatures, _voxel_step
from engine.layout import LF_FAILED
from engine.layout import (
    F_COLLIDE, F_THERMAL, LS_STRAIN, MV_INV_INERTIA, MV_INV_MASS, MV_MASS, RP_ACTUATED, RP_AMPLITUDE, RP_BASE, RP_COLLISIONS,
    RP_CLOCK0, RP_CONTRACT_ONLY, RP_DT, RP_E_FLOOR, RP_ENERGY_CHECK, RP_FLOOR, RP_GRAVITY, RP_KE0, RP_PERIOD, RP_START,
    RP_MAX_LEN, RP_REBUILD_DRIFT, RP_VOXEL_SIZE, RP_WEIGHT, RP_Z0, RR_L0,
    RR_L1, RR_S0, RR_S1, RR_V0, RR_V1,
)


# Divergence codes returned by the drivers.
OK, NON_FINITE, STRAIN_LIMIT, RUNAWAY, ENERGY_GROWTH = 0, 1, 2, 3, 4
ENERGY_SLACK = 1.5  # KE may exceed its budget by this factor (symplectic Euler's energy wobble)


@njit(**_NJ_PLAIN)
def _check(v0, v1, l0, l1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel, link_state, link_ends,
           link_flags, param, strain_limit):
    """Cheap divergence test: non-finite state, a link strained past the limit, a voxel moving more
    than a quarter voxel in one step (no stable explicit step does that), or kinetic energy above
    what the scene's sources can supply. Returns (code, voxel). Failed links (section 12) carry no
    force and may stretch without bound: their strain is not a sign of divergence."""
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
    if param[RP_ENERGY_CHECK] != 0.0:
        _, _, cz, ke = _com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
        # with no source but gravity: KE <= KE0 + work of gravity (elastic energy starts at zero)
        budget = param[RP_KE0] + max(0.0, param[RP_WEIGHT] * (param[RP_Z0] - cz))
        if ke > ENERGY_SLACK * budget + param[RP_E_FLOOR]:
            return ENERGY_GROWTH, _fastest(v0, v1, voxel_mom, voxel_mat, mat_voxel)
    return OK, -1


@njit(**_NJ_PLAIN)
def _has_pairs(s0, s1, col_count):
    """True if any surface voxel of [s0, s1) has a collision candidate."""
    for si in range(s0, s1):
        if col_count[si] > 0:
            return True
    return False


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


@njit(parallel=True, **_NJ)
def _links_pass(features, s, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends,
                link_mat, mat_link,
                # outputs
                link_state, link_flags, link_out):
    """Forces of every link, in parallel (each link writes only its own rows)."""
    for k in prange(link_ends.shape[0]):
        _link_forces(k, features, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                     mat_link, s, link_state, link_flags, link_out)


@njit(parallel=True, **_NJ)
def _transverse_pass(features, s, voxel_links, link_ends, link_mat, mat_link, voxel_mat, mat_voxel, voxel_dof,
                     voxel_ext,
                     # outputs
                     link_state):
    """Transverse areas and strain sums of every link for the next force pass (volume effects), in
    parallel: each link writes only its own LS_AREA and LS_TSUM and reads LS_STRAIN, not written here."""
    for k in prange(link_ends.shape[0]):
        _link_transverse(k, features, s, voxel_links, link_ends, link_mat, mat_link, voxel_mat, mat_voxel,
                         voxel_dof, voxel_ext, link_state)


@njit(parallel=True, **_NJ)
def _contacts_pass(features, s, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat,
                   mat_voxel,
                   # outputs
                   voxel_col):
    """Self-contact force of every surface voxel from its candidate list, in parallel (gathered)."""
    for si in prange(surf_ids.shape[0]):
        i = surf_ids[si]
        voxel_col[i, 0], voxel_col[i, 1], voxel_col[i, 2] = _contact_force(
            si, features, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat, mat_voxel, s)


@njit(parallel=True, **_NJ)
def _voxels_pass(features, dt, s, gravity, floor, voxel_mat, mat_voxel, voxel_links, link_out, voxel_rest_pos,
                 voxel_dof, voxel_ext, voxel_len, voxel_col,
                 # outputs
                 voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static):
    """Integrates every voxel, in parallel (each gathers its own links' outputs)."""
    for i in prange(voxel_pos.shape[0]):
        _voxel_step(i, features, dt, s, gravity, floor, voxel_mat, mat_voxel, voxel_links, link_out,
                    voxel_rest_pos, voxel_dof, voxel_ext, voxel_len, voxel_col,
                    voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static)


@njit(**_NJ)
def _advance(f_links, f_contacts, f_voxels, poisson, n_steps, step0, robot_param, check_every, strain_limit,
             voxel_mat, mat_voxel, voxel_links, voxel_rest_pos, voxel_dof, voxel_ext,
             voxel_phase, link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids,
             # outputs (state)
             voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_temp, voxel_len, voxel_col,
             link_state, link_flags, link_out, surf_watch, col_nbr, col_count):
    """Advances one scene (robot 0 of the tables) by up to n_steps; each pass runs in parallel.

    f_links, f_contacts, f_voxels: the scene's feature bits that each pass reads (layout.F_*),
    passed as literals so that each pass is compiled for them. poisson: None for a scene without
    volume effects, so that Numba prunes the transverse pass at typing time (it prunes `is None` tests
    of arguments, not bit tests of literals: compiling that parallel pass into every variant made each
    new feature set take about 5x as long to compile), else 1. Returns (steps taken, code, voxel).
    """
    literally(f_links)
    literally(f_contacts)
    literally(f_voxels)
    p = robot_param[0]
    dt = p[RP_DT]
    s = p[RP_VOXEL_SIZE]
    nv = voxel_pos.shape[0]
    nl = link_ends.shape[0]
    ns = surf_ids.shape[0]
    gravity = p[RP_GRAVITY] != 0.0
    floor = p[RP_FLOOR] != 0.0
    pairs = _has_pairs(0, ns, col_count)
    for n in range(n_steps):
        step = step0 + n
        if f_voxels & F_THERMAL:
            _set_temperatures(0, nv, step * dt, p[RP_AMPLITUDE], p[RP_PERIOD], p[RP_BASE], p[RP_START],
                              p[RP_CLOCK0], p[RP_CONTRACT_ONLY] != 0.0, p[RP_MAX_LEN], voxel_phase, voxel_mat,
                              mat_voxel, voxel_temp, voxel_len)
        _links_pass(f_links, s, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends,
                    link_mat, mat_link, link_state, link_flags, link_out)
        if poisson is not None:  # transverse info for the next link pass, from this pass's strains
            _transverse_pass(f_voxels, s, voxel_links, link_ends, link_mat, mat_link, voxel_mat, mat_voxel,
                             voxel_dof, voxel_ext, link_state)
        if f_voxels & F_COLLIDE:
            if _needs_rebuild(0, ns, surf_ids, surf_watch, voxel_pos, p[RP_REBUILD_DRIFT]):
                _rebuild_candidates(0, ns, surf_ids, voxel_pos, excl_ptr, excl_ids, 2.5 * s,
                                    surf_watch, col_nbr, col_count)
                had = pairs
                pairs = _has_pairs(0, ns, col_count)
                if had and not pairs:  # the last contacts ended: no stale forces
                    for si in range(ns):
                        voxel_col[surf_ids[si], :] = 0.0
        if (f_voxels & F_COLLIDE) and pairs:  # no pair in range, no collision work
            _contacts_pass(f_contacts, s, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len,
                           voxel_mat, mat_voxel, voxel_col)
        _voxels_pass(f_voxels, dt, s, gravity, floor, voxel_mat, mat_voxel, voxel_links, link_out, voxel_rest_pos,
                     voxel_dof, voxel_ext, voxel_len, voxel_col, voxel_pos, voxel_mom, voxel_q, voxel_ang,
                     voxel_static)
        if (n + 1) % check_every == 0 or n + 1 == n_steps:
            code, bad = _check(0, nv, 0, nl, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel,
                               link_state, link_ends, link_flags, robot_param[0], strain_limit)
            if code != OK:
                return n + 1, code, bad
    return n_steps, OK, -1


@njit(inline="always", **_NJ)
def _step_robot(p, rng, features, step, voxel_mat, mat_voxel, voxel_links, voxel_rest_pos,
                voxel_dof, voxel_ext, link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids,
                voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_len, voxel_col,
                link_state, link_flags, link_out, surf_watch, col_nbr, col_count):
    """One step of a robot (p: its parameter row, rng: its index ranges), serially over its own
    voxel, link and surface ranges, after its temperatures for this step are set. (At most 30
    arguments: beyond that CPython 3.11 compiles the call as f(*args), which Numba cannot inline.)"""
    v0, v1 = rng[RR_V0], rng[RR_V1]
    l0, l1 = rng[RR_L0], rng[RR_L1]
    s0, s1 = rng[RR_S0], rng[RR_S1]
    dt = p[RP_DT]
    s = p[RP_VOXEL_SIZE]
    for k in range(l0, l1):
        _link_forces(k, features, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                     mat_link, s, link_state, link_flags, link_out)
    if (features & F_COLLIDE) and p[RP_COLLISIONS] != 0.0 and s1 > s0:
        if _needs_rebuild(s0, s1, surf_ids, surf_watch, voxel_pos, p[RP_REBUILD_DRIFT]):
            _rebuild_candidates(s0, s1, surf_ids, voxel_pos, excl_ptr, excl_ids, 2.5 * s,
                                surf_watch, col_nbr, col_count)
        for si in range(s0, s1):
            i = surf_ids[si]
            voxel_col[i, 0], voxel_col[i, 1], voxel_col[i, 2] = _contact_force(
                si, features, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat,
                mat_voxel, s)
    gravity = p[RP_GRAVITY] != 0.0
    floor = p[RP_FLOOR] != 0.0
    for i in range(v0, v1):
        _voxel_step(i, features, dt, s, gravity, floor, voxel_mat, mat_voxel, voxel_links, link_out,
                    voxel_rest_pos, voxel_dof, voxel_ext, voxel_len, voxel_col,
                    voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static)


@njit(**_NJ)
def _run_batch(features, poisson, robot_steps, robot_sample_every, robot_param, robot_range, check_every, strain_limit,
               voxel_mat, mat_voxel, voxel_links, voxel_rest_pos, voxel_dof, voxel_ext, voxel_phase,
               link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids,
               voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_temp, voxel_len, voxel_col,
               link_state, link_flags, link_out, surf_watch, col_nbr, col_count,
               # outputs
               sample_t, sample_com, sample_ke, sample_count, robot_status):
    """Runs every robot to its own step count, robots in parallel; samples COM and KE.

    features: the union of the robots' feature bits, made a literal here so that the robot loop is
    compiled for it; each robot's own switches still apply within it. poisson: None when no robot has
    volume effects, so that Numba prunes the transverse loop at typing time (as _advance), else 1.
    robot_status[r] = (steps taken, divergence code, voxel).
    """
    literally(features)
    _batch_robots(features, poisson, robot_steps, robot_sample_every, robot_param, robot_range, check_every,
                  strain_limit, voxel_mat, mat_voxel, voxel_links, voxel_rest_pos, voxel_dof, voxel_ext,
                  voxel_phase, link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids, voxel_pos,
                  voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_temp, voxel_len, voxel_col, link_state,
                  link_flags, link_out, surf_watch, col_nbr, col_count, sample_t, sample_com, sample_ke,
                  sample_count, robot_status)


@njit(parallel=True, **_NJ)
def _batch_robots(features, poisson, robot_steps, robot_sample_every, robot_param, robot_range, check_every, strain_limit,
               voxel_mat, mat_voxel, voxel_links, voxel_rest_pos, voxel_dof, voxel_ext, voxel_phase,
               link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids,
               voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_temp, voxel_len, voxel_col,
               link_state, link_flags, link_out, surf_watch, col_nbr, col_count,
               # outputs
               sample_t, sample_com, sample_ke, sample_count, robot_status):
    """The robot loop of _run_batch (features arrives as a literal)."""
    for r in prange(robot_steps.shape[0]):
        v0, v1 = robot_range[r, RR_V0], robot_range[r, RR_V1]
        l0, l1 = robot_range[r, RR_L0], robot_range[r, RR_L1]
        dt = robot_param[r, RP_DT]
        every = robot_sample_every[r]
        n_steps = robot_steps[r]
        cx, cy, cz, ke = _com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
        robot_param[r, RP_KE0] = ke
        robot_param[r, RP_Z0] = cz
        sample_t[r, 0] = 0.0
        sample_com[r, 0, 0], sample_com[r, 0, 1], sample_com[r, 0, 2] = cx, cy, cz
        sample_ke[r, 0] = ke
        ns = 1
        robot_status[r, 0], robot_status[r, 1], robot_status[r, 2] = n_steps, OK, -1
        p = robot_param[r]
        actuated = (features & F_THERMAL) != 0 and p[RP_ACTUATED] != 0.0
        for step in range(n_steps):
            if actuated:
                _set_temperatures(v0, v1, step * dt, p[RP_AMPLITUDE], p[RP_PERIOD], p[RP_BASE], p[RP_START],
                                  p[RP_CLOCK0], p[RP_CONTRACT_ONLY] != 0.0, p[RP_MAX_LEN], voxel_phase,
                                  voxel_mat, mat_voxel, voxel_temp, voxel_len)
            _step_robot(p, robot_range[r], features, step, voxel_mat, mat_voxel, voxel_links,
                        voxel_rest_pos, voxel_dof, voxel_ext, link_ends, link_mat, mat_link,
                        surf_ids, excl_ptr, excl_ids, voxel_pos, voxel_mom, voxel_q, voxel_ang,
                        voxel_static, voxel_len, voxel_col, link_state, link_flags, link_out,
                        surf_watch, col_nbr, col_count)
            if poisson is not None:  # transverse info for the next step; reads only this step's strains
                for k in range(l0, l1):
                    _link_transverse(k, features, p[RP_VOXEL_SIZE], voxel_links, link_ends, link_mat, mat_link,
                                     voxel_mat, mat_voxel, voxel_dof, voxel_ext, link_state)
            done = step + 1
            if done % check_every == 0 or done == n_steps:
                code, bad = _check(v0, v1, l0, l1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel,
                                   link_state, link_ends, link_flags, robot_param[r], strain_limit)
                if code != OK:
                    robot_status[r, 0], robot_status[r, 1], robot_status[r, 2] = done, code, bad
                    break
            if done % every == 0 or done == n_steps:
                cx, cy, cz, ke = _com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
                sample_t[r, ns] = done * dt
                sample_com[r, ns, 0], sample_com[r, ns, 1], sample_com[r, ns, 2] = cx, cy, cz
                sample_ke[r, ns] = ke
                ns += 1
        sample_count[r] = ns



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
