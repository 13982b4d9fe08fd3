"""Provides the CUDA kernel of the batch: a thread block per robot, a thread per link and per voxel.

One launch advances every robot of the batch by a chunk of steps. Block r runs robot r, its threads
stride over the robot's links, surface voxels and voxels, and the passes of a step are separated by
barriers (cuda.syncthreads) in Voxelyze's doTimeStep order (physics.md section 3), as the CPU batch
runs them (engine.drivers._batch_robots / _run_robot): temperatures, the drag mesh's corners, link
forces, the drift test and candidate rebuild, contact forces, voxels, the transverse pass, then the
divergence check and the COM / KE sample at the CPU batch's steps. Every element is written by one
thread only and each voxel gathers its own link forces, so no atomics are needed and a result does
not depend on the order threads run in.

Each robot keeps its own step count, time step and switches; a robot that has diverged or reached
its step count leaves the loop. The feature bits are constants of the kernel (one kernel per set of
bits, as the CPU drivers' literal dispatch), so code for a feature no robot uses is not compiled.
"""

from functools import cache

import numpy as np
from numba import cuda

from engine.collision import MAX_CANDIDATES, _needs_rebuild
from engine.drivers import (
    OK,
    _check,
    _contacts_serial,
    _corners_serial,
    _finish,
    _links_serial,
    _record,
    _start_budget,
    _transverse_serial,
    _voxels_serial,
)
from engine.gpu.collision import _rebuild_one
from engine.gpu.device import on_device
from engine.kernels import _set_temperatures
from engine.layout import (
    F_COLLIDE,
    F_DRAG,
    F_THERMAL,
    RP_ACTUATED,
    RP_COLLISIONS,
    RP_DRAG,
    RP_DT,
    RP_REBUILD_DRIFT,
    RP_VOXEL_SIZE,
    RR_L0,
    RR_L1,
    RR_S0,
    RR_S1,
    RR_V0,
    RR_V1,
)

# The CPU batch's serial passes over [lo, hi), called here for one element each (hi = lo + 1).
corners = on_device(_corners_serial)
links = on_device(_links_serial)
contacts = on_device(_contacts_serial)
voxels = on_device(_voxels_serial)
transverse = on_device(_transverse_serial)
set_temperatures = on_device(_set_temperatures)
needs_rebuild = on_device(_needs_rebuild)
rebuild_one = on_device(_rebuild_one)
check = on_device(_check)
record = on_device(_record)
start_budget = on_device(_start_budget)
finish = on_device(_finish)

MAX_BLOCK = 1024  # threads per block that CUDA allows; the drift flags' shared array has one per thread


@cache
def robots_kernel(features: int, poisson: bool):
    """The batch kernel for the union of the robots' feature bits, with or without the transverse
    pass of the volume effects (compiled on first launch, for any block size up to MAX_BLOCK)."""
    feat = int(features)
    thermal = (feat & F_THERMAL) != 0
    collide_on = (feat & F_COLLIDE) != 0
    drag_on = (feat & F_DRAG) != 0

    @cuda.jit
    def _advance_robots(step0, n_chunk, robot_steps, robot_sample_every, check_every, strain_limit, model, state,
                        out):
        """Steps [step0, step0 + n_chunk) of every robot (block r = robot r), each robot at most to
        its own step count. Writes `state` and `out` (engine.batch.BatchOutput) as the CPU batch."""
        r = cuda.blockIdx.x
        t = cuda.threadIdx.x
        block = cuda.blockDim.x
        drift = cuda.shared.array(MAX_BLOCK, np.int32)  # per thread: one of its surface voxels drifted
        stop = cuda.shared.array(1, np.int32)
        dist2 = cuda.local.array(MAX_CANDIDATES, np.float64)
        v0, v1 = model.robot_range[r, RR_V0], model.robot_range[r, RR_V1]
        l0, l1 = model.robot_range[r, RR_L0], model.robot_range[r, RR_L1]
        s0, s1 = model.robot_range[r, RR_S0], model.robot_range[r, RR_S1]
        p = model.robot_param[r]
        n_steps = robot_steps[r]
        every = robot_sample_every[r]
        dt = p[RP_DT]
        s = p[RP_VOXEL_SIZE]
        if step0 == 0 and t == 0:  # the start: first sample, energy budget, status
            record(r, 0, 0.0, model, state, out)
            start_budget(r, model, state)
            finish(r, 1, 0, OK, -1, out)
        cuda.syncthreads()
        if out.robot_status[r, 1] != OK:
            return
        end = min(step0 + n_chunk, n_steps)
        actuated = thermal and p[RP_ACTUATED] != 0.0
        collide = collide_on and p[RP_COLLISIONS] != 0.0 and s1 > s0
        drag = drag_on and p[RP_DRAG] != 0.0
        for step in range(step0, end):
            if actuated:
                if t == 0:  # the robot's temperatures: one sine and cosine serve all its voxels
                    set_temperatures(r, step * dt, model, state)
                cuda.syncthreads()
            if drag:  # the drag mesh's corners, from the last step's strains: complete before links rewrite them
                for i in range(v0 + t, v1, block):
                    corners(feat, p, i, i + 1, model, state)
                cuda.syncthreads()
            for k in range(l0 + t, l1, block):
                links(feat, s, k, k + 1, model, state)
            if collide:
                moved = 0
                for si in range(s0 + t, s1, block):
                    if needs_rebuild(si, si + 1, model.surf_ids, state.surf_watch, state.voxel_pos,
                                     p[RP_REBUILD_DRIFT]):
                        moved = 1
                drift[t] = moved
                cuda.syncthreads()
                rebuild = False
                for u in range(block):  # every thread reads all flags: the same answer for all
                    if drift[u] != 0:
                        rebuild = True
                for si in range(s0 + t, s1, block):
                    if rebuild:
                        rebuild_one(si, s0, s1, model.surf_ids, state.voxel_pos, model.excl_ptr, model.excl_ids,
                                    2.5 * s, state.surf_watch, state.col_nbr, state.col_count, dist2)
                    # with no candidate the force is 0, what the CPU's cleared, skipped contact pass leaves
                    contacts(feat, s, si, si + 1, model, state)
            cuda.syncthreads()  # link forces and contacts complete before any voxel gathers them
            for i in range(v0 + t, v1, block):
                voxels(feat, p, i, i + 1, model, state)
            if poisson:  # transverse info for the next step, from this step's strains
                cuda.syncthreads()  # every voxel's strains (voxel loop) before the links read them
                for k in range(l0 + t, l1, block):
                    transverse(feat, s, k, k + 1, model, state)
            cuda.syncthreads()
            # the CPU batch steps each robot in chunks that end at its sample times and checks every
            # check_every steps of a chunk and at its end; it samples at a divergence too
            done = step + 1
            m = step % every + 1
            sampled = m == every or done == n_steps
            if sampled or m % check_every == 0:
                if t == 0:
                    code, bad = check(r, strain_limit, model, state)
                    stop[0] = 0
                    if sampled or code != OK:
                        k = out.sample_count[r]
                        record(r, k, done * dt, model, state, out)
                        finish(r, k + 1, done, code, bad, out)
                        if code != OK:
                            stop[0] = 1
                cuda.syncthreads()
                if stop[0] != 0:
                    return

    return _advance_robots
