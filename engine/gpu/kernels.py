"""Provides the CUDA kernel of the batch: a thread block per robot, a thread per link and per voxel.

One launch advances every robot of the batch by a chunk of steps. Block r runs robot r, its threads
stride over the robot's links, surface voxels and voxels, and the passes of a step are separated by
barriers (cuda.syncthreads) in Voxelyze's doTimeStep order (physics.md section 3), as the CPU batch
runs them (engine.drivers._batch_robots / _step_robot): temperatures, link forces, the drift test and
candidate rebuild, contact forces, voxels, the transverse pass, then the divergence check and the
COM / KE sample. Every element is written by one thread only and each voxel gathers its own link
forces, so no atomics are needed and a result does not depend on the order threads run in.

Each robot keeps its own step count, time step and switches; a robot that has diverged or reached
its step count leaves the loop. The feature bits are constants of the kernel (one kernel per set of
bits, as the CPU drivers' literal dispatch), so code for a feature no robot uses is not compiled.
"""

from functools import cache

import numpy as np
from numba import cuda

from engine.collision import MAX_CANDIDATES, _needs_rebuild
from engine.drivers import OK, _check, _com_ke
from engine.gpu.collision import _rebuild_one
from engine.gpu.device import on_device
from engine.kernels import _contact_force, _link_forces, _link_transverse, _set_temperatures, _voxel_step
from engine.layout import (
    F_COLLIDE,
    F_THERMAL,
    RP_ACTUATED,
    RP_AMPLITUDE,
    RP_BASE,
    RP_CLOCK0,
    RP_COLLISIONS,
    RP_CONTRACT_ONLY,
    RP_DT,
    RP_FLOOR,
    RP_GRAVITY,
    RP_KE0,
    RP_MAX_LEN,
    RP_PERIOD,
    RP_REBUILD_DRIFT,
    RP_START,
    RP_VOXEL_SIZE,
    RP_Z0,
    RR_L0,
    RR_L1,
    RR_S0,
    RR_S1,
    RR_V0,
    RR_V1,
)

set_temperatures = on_device(_set_temperatures)
link_forces = on_device(_link_forces)
link_transverse = on_device(_link_transverse)
needs_rebuild = on_device(_needs_rebuild)
rebuild_one = on_device(_rebuild_one)
contact_force = on_device(_contact_force)
voxel_step = on_device(_voxel_step)
check = on_device(_check)
com_ke = on_device(_com_ke)


MAX_BLOCK = 1024  # threads per block that CUDA allows; the drift flags' shared array has one per thread


@cache
def robots_kernel(features: int, poisson: bool):
    """The batch kernel for the union of the robots' feature bits, with or without the transverse
    pass of the volume effects (compiled on first launch, for any block size up to MAX_BLOCK)."""
    feat = int(features)
    thermal = (feat & F_THERMAL) != 0
    collide_on = (feat & F_COLLIDE) != 0

    @cuda.jit
    def _advance_robots(step0, n_chunk, robot_steps, robot_sample_every, robot_param, robot_range, check_every,
                        strain_limit, voxel_mat, mat_voxel, voxel_links, voxel_rest_pos, voxel_dof, voxel_ext,
                        voxel_phase, link_ends, link_mat, mat_link, surf_ids, excl_ptr, excl_ids,
                        voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static, voxel_temp, voxel_len, voxel_col,
                        link_state, link_flags, link_out, surf_watch, col_nbr, col_count,
                        # outputs
                        sample_t, sample_com, sample_ke, sample_count, robot_status):
        """Steps [step0, step0 + n_chunk) of every robot (block r = robot r), each robot at most to
        its own step count; robot_status[r] = (steps taken, divergence code, voxel) as on the CPU."""
        r = cuda.blockIdx.x
        t = cuda.threadIdx.x
        block = cuda.blockDim.x
        need = cuda.shared.array(MAX_BLOCK, np.int32)  # per thread: a surface voxel drifted
        stop = cuda.shared.array(1, np.int32)
        dist2 = cuda.local.array(MAX_CANDIDATES, np.float64)
        v0, v1 = robot_range[r, RR_V0], robot_range[r, RR_V1]
        l0, l1 = robot_range[r, RR_L0], robot_range[r, RR_L1]
        s0, s1 = robot_range[r, RR_S0], robot_range[r, RR_S1]
        n_steps = robot_steps[r]
        every = robot_sample_every[r]
        p = robot_param[r]
        dt = p[RP_DT]
        s = p[RP_VOXEL_SIZE]
        if step0 == 0 and t == 0:  # the start: energy budget, first sample, status
            cx, cy, cz, ke = com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
            p[RP_KE0] = ke
            p[RP_Z0] = cz
            sample_t[r, 0] = 0.0
            sample_com[r, 0, 0] = cx
            sample_com[r, 0, 1] = cy
            sample_com[r, 0, 2] = cz
            sample_ke[r, 0] = ke
            sample_count[r] = 1
            robot_status[r, 0] = n_steps
            robot_status[r, 1] = OK
            robot_status[r, 2] = -1
        cuda.syncthreads()
        if robot_status[r, 1] != OK:
            return
        end = min(step0 + n_chunk, n_steps)
        gravity = p[RP_GRAVITY] != 0.0
        floor = p[RP_FLOOR] != 0.0
        actuated = thermal and p[RP_ACTUATED] != 0.0
        collide = collide_on and p[RP_COLLISIONS] != 0.0 and s1 > s0
        for step in range(step0, end):
            if actuated:
                for i in range(v0 + t, v1, block):
                    set_temperatures(i, i + 1, step * dt, p[RP_AMPLITUDE], p[RP_PERIOD], p[RP_BASE], p[RP_START],
                                     p[RP_CLOCK0], p[RP_CONTRACT_ONLY] != 0.0, p[RP_MAX_LEN], voxel_phase,
                                     voxel_mat, mat_voxel, voxel_temp, voxel_len)
                cuda.syncthreads()
            for k in range(l0 + t, l1, block):
                link_forces(k, feat, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                            mat_link, s, link_state, link_flags, link_out)
            if collide:
                drift = 0
                for si in range(s0 + t, s1, block):
                    if needs_rebuild(si, si + 1, surf_ids, surf_watch, voxel_pos, p[RP_REBUILD_DRIFT]):
                        drift = 1
                need[t] = drift
                cuda.syncthreads()
                rebuild = False
                for u in range(block):  # every thread reads all flags: the same answer for all
                    if need[u] != 0:
                        rebuild = True
                for si in range(s0 + t, s1, block):
                    if rebuild:
                        rebuild_one(si, s0, s1, surf_ids, voxel_pos, excl_ptr, excl_ids, 2.5 * s,
                                    surf_watch, col_nbr, col_count, dist2)
                    i = surf_ids[si]
                    fx, fy, fz = contact_force(si, feat, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom,
                                               voxel_len, voxel_mat, mat_voxel, s)
                    voxel_col[i, 0] = fx
                    voxel_col[i, 1] = fy
                    voxel_col[i, 2] = fz
            cuda.syncthreads()  # link forces and contacts complete before any voxel gathers them
            for i in range(v0 + t, v1, block):
                voxel_step(i, feat, dt, s, gravity, floor, voxel_mat, mat_voxel, voxel_links, link_out,
                           voxel_rest_pos, voxel_dof, voxel_ext, voxel_len, voxel_col,
                           voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static)
            if poisson:  # transverse info for the next step, from this step's strains
                for k in range(l0 + t, l1, block):
                    link_transverse(k, feat, s, voxel_links, link_ends, link_mat, mat_link, voxel_mat, mat_voxel,
                                    voxel_dof, voxel_ext, link_state)
            cuda.syncthreads()
            done = step + 1
            checked = done % check_every == 0 or done == n_steps
            sampled = done % every == 0 or done == n_steps
            if checked or sampled:
                if t == 0:
                    stop[0] = 0
                    if checked:
                        code, bad = check(v0, v1, l0, l1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel,
                                          link_state, link_ends, link_flags, p, strain_limit)
                        if code != OK:
                            robot_status[r, 0] = done
                            robot_status[r, 1] = code
                            robot_status[r, 2] = bad
                            stop[0] = 1
                    if sampled and stop[0] == 0:
                        cx, cy, cz, ke = com_ke(v0, v1, voxel_pos, voxel_mom, voxel_ang, voxel_mat, mat_voxel)
                        ns = sample_count[r]
                        sample_t[r, ns] = done * dt
                        sample_com[r, ns, 0] = cx
                        sample_com[r, ns, 1] = cy
                        sample_com[r, ns, 2] = cz
                        sample_ke[r, ns] = ke
                        sample_count[r] = ns + 1
                cuda.syncthreads()
                if stop[0] != 0:
                    return

    return _advance_robots
