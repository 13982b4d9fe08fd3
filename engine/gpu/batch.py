"""Provides run_batch_cuda: the CPU batch driver's arguments in, the same outputs filled, on a GPU.

The tables and states go to the device once, the kernel (engine.gpu.kernels) runs the batch in
chunks of steps, and the states, samples and statuses come back into the caller's arrays. Between
chunks the host reads the statuses only to stop early once every robot has finished or diverged.
"""

from __future__ import annotations

import time

import numpy as np
from numba import cuda

from engine.drivers import OK
from engine.gpu.device import SIMULATOR
from engine.gpu.kernels import MAX_BLOCK, robots_kernel

CHUNK_STEPS = 2000  # steps per launch: a few ms to a few s of device time, and the early-stop test
MAX_THREADS = 128  # threads per robot (block size); a robot with more elements loops over them
LAST_RUN: dict = {}  # timings of the last run_batch_cuda, s (for benchmarks): to_device, kernel, to_host

# _run_batch's arguments after (features, poisson): inputs (never changed by the kernel), then
# the arrays it writes, which are copied back.
_INPUTS = ("robot_steps", "robot_sample_every", "robot_param", "robot_range", "check_every", "strain_limit",
           "voxel_mat", "mat_voxel", "voxel_links", "voxel_rest_pos", "voxel_dof", "voxel_ext", "voxel_phase",
           "link_ends", "link_mat", "mat_link", "surf_ids", "excl_ptr", "excl_ids")
_STATE = ("voxel_pos", "voxel_mom", "voxel_q", "voxel_ang", "voxel_static", "voxel_temp", "voxel_len", "voxel_col",
          "link_state", "link_flags", "link_out", "surf_watch", "col_nbr", "col_count",
          "sample_t", "sample_com", "sample_ke", "sample_count", "robot_status")


def cuda_available() -> bool:
    """True if a CUDA device (or Numba's CUDA simulator) can run the batch here."""
    try:
        return bool(cuda.is_available())
    except Exception:  # a driver that fails to load: no device  # noqa: BLE001
        return False


def threads_per_robot(robot_range: np.ndarray, limit: int = MAX_THREADS) -> int:
    """Block size: enough warps for the largest robot's voxels, at most `limit` (32 under the simulator's
    threads, which are Python threads)."""
    most = int(max((robot_range[:, 1] - robot_range[:, 0]).max(), 1))
    warp = 1 if SIMULATOR else 32
    return int(min(limit, -(-most // warp) * warp))


def run_batch_cuda(features, poisson, *args, threads: int | None = None, chunk: int | None = None) -> None:
    """Runs the batch on the GPU: the same arguments, in the same order, as engine.drivers._run_batch
    (features, poisson, robot_steps, ..., robot_status), and the same arrays filled in place.

    Args:
        features: union of the robots' feature bits (layout.F_*); the kernel is compiled for it.
        poisson: None without volume effects, else 1 (the transverse pass is compiled in).
        *args: _run_batch's remaining arguments.
        threads: threads per robot (default: threads_per_robot).
        chunk: steps per kernel launch (default CHUNK_STEPS).

    Raises:
        RuntimeError: no CUDA device is available.
    """
    names = _INPUTS + _STATE
    if len(args) != len(names):
        raise TypeError(f"run_batch_cuda takes {len(names) + 2} arguments as _run_batch, got {len(args) + 2}")
    if not cuda_available():
        raise RuntimeError("backend 'cuda': no CUDA device here (install the [cuda] extra on a machine with an "
                           "NVIDIA GPU, or set NUMBA_ENABLE_CUDASIM=1 for Numba's simulator)")
    host = dict(zip(names, args, strict=True))
    n_robots = host["robot_steps"].shape[0]
    if n_robots == 0:
        return
    block = threads or threads_per_robot(host["robot_range"])
    if not 1 <= block <= MAX_BLOCK:
        raise ValueError(f"threads per robot = {block}: CUDA blocks hold 1..{MAX_BLOCK} threads")
    kernel = robots_kernel(int(features), poisson is not None)
    chunk = int(chunk or CHUNK_STEPS)
    t0 = time.perf_counter()
    dev = {k: (_to_device(v) if isinstance(v, np.ndarray) else v) for k, v in host.items()}
    t1 = time.perf_counter()
    n_max = int(host["robot_steps"].max())
    call = [dev[k] for k in names]
    step0 = 0
    while step0 < n_max:
        kernel[n_robots, block](step0, chunk, *call)
        step0 += chunk
        if step0 < n_max and _all_finished(dev["robot_status"].copy_to_host(), host["robot_steps"], step0):
            break
    cuda.synchronize()
    t2 = time.perf_counter()
    for k in ("robot_param", *_STATE):
        if isinstance(host[k], np.ndarray) and host[k].size:
            host[k][...] = dev[k].copy_to_host()
    LAST_RUN.clear()
    LAST_RUN.update(to_device_s=t1 - t0, kernel_s=t2 - t1, to_host_s=time.perf_counter() - t2, threads=block,
                    launches=-(-step0 // chunk))


def _to_device(a: np.ndarray):
    """A device copy of `a`; a table a feature leaves empty (0 rows, never read) gets one zero row, so
    that no kernel argument is a null allocation."""
    if a.size == 0:
        a = np.zeros((1, *a.shape[1:]), a.dtype)
    return cuda.to_device(np.ascontiguousarray(a))


def _all_finished(status: np.ndarray, robot_steps: np.ndarray, step: int) -> bool:
    """True if every robot has diverged or taken its steps by `step`."""
    return bool(np.all((status[:, 1] != OK) | (robot_steps <= step)))
