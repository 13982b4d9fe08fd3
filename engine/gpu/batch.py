"""Provides run_batch_cuda: the CPU batch driver's arguments in, the same outputs filled, on a GPU.

The model, state and output arrays go to the device once, the kernel (engine.gpu.kernels) runs the
batch in chunks of steps, and the state and outputs come back into the caller's arrays. Between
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


def cuda_available() -> bool:
    """True if a CUDA device (or Numba's CUDA simulator) can run the batch here."""
    try:
        return bool(cuda.is_available())
    except Exception:  # a driver that fails to load: no device  # noqa: BLE001
        return False


def threads_per_robot(robot_range: np.ndarray, limit: int | None = None) -> int:
    """Block size: enough warps for the largest robot's voxels, at most `limit` (default MAX_THREADS;
    under the simulator, whose threads are Python threads, not rounded up to a warp)."""
    most = int(max((robot_range[:, 1] - robot_range[:, 0]).max(), 1))
    warp = 1 if SIMULATOR else 32
    return int(min(limit or MAX_THREADS, -(-most // warp) * warp))


def run_batch_cuda(features, poisson, robot_steps, robot_sample_every, check_every, strain_limit, model, state, out,
                   *, threads: int | None = None, chunk: int | None = None) -> None:
    """Runs the batch on the GPU: engine.drivers._run_batch's arguments, the same arrays filled.

    Args:
        features: union of the robots' feature bits (layout.F_*); the kernel is compiled for it.
        poisson: None without volume effects, else 1 (the transverse pass is compiled in).
        robot_steps, robot_sample_every: (n_robots,) int64, each robot's steps and sample interval.
        check_every, strain_limit: the divergence checks' interval (steps) and strain limit.
        model, state, out: engine.model.Model, State and engine.batch.BatchOutput of the batch;
            state and out are written in place, model only read.
        threads: threads per robot (default: threads_per_robot).
        chunk: steps per kernel launch (default CHUNK_STEPS).

    Raises:
        RuntimeError: no CUDA device is available.
        ValueError: threads outside 1..MAX_BLOCK.
    """
    if not cuda_available():
        raise RuntimeError("backend 'cuda': no CUDA device here (install the [cuda] extra on a machine with an "
                           "NVIDIA GPU, or set NUMBA_ENABLE_CUDASIM=1 for Numba's simulator)")
    n_robots = robot_steps.shape[0]
    if n_robots == 0:
        return
    block = threads or threads_per_robot(model.robot_range)
    if not 1 <= block <= MAX_BLOCK:
        raise ValueError(f"threads per robot = {block}: CUDA blocks hold 1..{MAX_BLOCK} threads")
    kernel = robots_kernel(int(features), poisson is not None)
    chunk = int(chunk or CHUNK_STEPS)
    t0 = time.perf_counter()
    d_model, d_state, d_out = _to_device(model), _to_device(state), _to_device(out)
    d_steps, d_every = cuda.to_device(robot_steps), cuda.to_device(robot_sample_every)
    t1 = time.perf_counter()
    n_max = int(robot_steps.max())
    step0 = 0
    while step0 < n_max:
        kernel[n_robots, block](step0, chunk, d_steps, d_every, check_every, strain_limit, d_model, d_state, d_out)
        step0 += chunk
        if step0 < n_max and _all_finished(d_out.robot_status.copy_to_host(), robot_steps, step0):
            break
    cuda.synchronize()
    t2 = time.perf_counter()
    for host, dev in ((state, d_state), (out, d_out)):
        for a, d in zip(host, dev, strict=True):
            if isinstance(a, np.ndarray) and a.size:
                a[...] = d.copy_to_host()
    LAST_RUN.clear()
    LAST_RUN.update(to_device_s=t1 - t0, kernel_s=t2 - t1, to_host_s=time.perf_counter() - t2, threads=block,
                    launches=step0 // chunk)


def _to_device(group):
    """A named tuple of device copies of `group`'s arrays (other fields as they are). A table that a
    feature leaves empty (0 rows, never read) gets one zero row: no kernel argument is a null allocation."""
    parts = []
    for a in group:
        if isinstance(a, np.ndarray):
            if a.size == 0:
                a = np.zeros((1, *a.shape[1:]), a.dtype)
            a = cuda.to_device(np.ascontiguousarray(a))
        parts.append(a)
    return type(group)(*parts)


def _all_finished(status: np.ndarray, robot_steps: np.ndarray, step: int) -> bool:
    """True if every robot has diverged or taken its steps by `step`."""
    return bool(np.all((status[:, 1] != OK) | (robot_steps <= step)))
