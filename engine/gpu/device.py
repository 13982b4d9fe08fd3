"""Provides `on_device`: how the CUDA kernels call the engine's @njit element functions.

On a GPU, Numba's CUDA target compiles an @njit function that a kernel calls as a device function,
so a kernel names the engine's function itself. Under Numba's CUDA simulator (NUMBA_ENABLE_CUDASIM=1)
a kernel is plain Python whose arrays are simulator wrappers; the compiled CPU function is called
with the wrapped NumPy arrays instead. Either way the numbers come from the same Python source.
"""

from numba import config

SIMULATOR = bool(config.ENABLE_CUDASIM)


def on_device(fn):
    """`fn` as the kernels call it: itself on a GPU, with unwrapped arrays under the simulator."""
    if not SIMULATOR:
        return fn

    def call(*args):
        return fn(*[_unwrap(a) for a in args])

    call.__name__ = getattr(fn, "__name__", "call")
    return call


def _unwrap(a):
    """The NumPy array inside a simulator array (a kernel argument wraps a device array), the same
    for each member of a (named) tuple, else `a`."""
    if isinstance(a, tuple):
        parts = [_unwrap(x) for x in a]
        return type(a)(*parts) if hasattr(a, "_fields") else tuple(parts)
    inner = a.__dict__.get("_item", a) if hasattr(a, "__dict__") else a  # the kernel-argument wrapper
    return getattr(inner, "_ary", inner)
