"""Provides the CUDA batch path: many robots advanced by one kernel launch, a thread block per robot.

`run_batch_cuda` takes the arguments of the CPU batch driver (engine.drivers._run_batch) and fills
the same outputs, so engine.batch.simulate_batch(..., backend="cuda") differs from the CPU batch in
where the steps run, not in what they compute: the kernel calls the engine's own element functions
(kernels.py, collision.py, the drivers' checks), which Numba's CUDA target compiles for the device.
"""

from engine.gpu.batch import cuda_available, run_batch_cuda

__all__ = ["cuda_available", "run_batch_cuda"]
