"""Provides the engine's Numba options and the cache stamp that makes a kernel's cache follow every kernel source.

Numba stamps a function's on-disk cache with the hash of the function's own file only. The engine's
compiled code also holds what it inlines or links from the other kernel modules (drivers.py calls
kernels.py and collision.py, which call quat.py) and the layout constants it freezes, so an edit of
layout.py or kernels.py used to leave drivers.py's caches loading stale code. Importing this module
(every kernel module does, before its first decorator) registers a cache locator for functions
defined under engine/: it keeps Numba's own choice of directory and stamp and adds KERNEL_STAMP, a
hash of all of KERNEL_SOURCES, so a change to any of them recompiles every engine kernel.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import warnings

from numba import types
from numba.core.caching import CacheImpl, _CacheLocator
from numba.core.errors import NumbaIRAssumptionWarning
from numba.extending import overload

# The files whose contents end up in compiled engine code (beside each function's own file);
# model.py: the field order of the named tuples the kernels index.
KERNEL_SOURCES = ("collision.py", "drivers.py", "jit.py", "kernels.py", "layout.py", "model.py", "quat.py")
ENGINE_DIR = os.path.dirname(os.path.abspath(__file__))

# Options of the step kernels: a * b + c as one FMA. Diagnostics and collision kernels use NJ_PLAIN.
NJ = {"cache": True, "error_model": "numpy", "fastmath": {"contract"}}
# fastmath explicit: called from the contracted step drivers, these would otherwise inherit it
# (Numba passes unset options to callees), so their numbers would depend on who compiled first.
NJ_PLAIN = {"cache": True, "error_model": "numpy", "fastmath": False}


def only_with(bit: int, absent=None):
    """Decorator: a kernel function whose body is compiled only into variants with feature `bit`.

    For an @njit(inline="always") function f with a parameter `features` that every caller calls
    under its own test of `bit` (layout.F_*; `if features & F_DRAG and ...: f(...)`). Numba copies
    an inlined function's code into its caller before it drops the branches that a literal feature
    set makes dead, so a variant without `bit` still typed, analysed and lowered f's body (the
    optional physics made a 3x3x3 block without features compile in 49 s instead of 24 s). Here the call is
    resolved when Numba types it: where `features` is a literal without `bit` it becomes a function
    that returns `absent` (a constant of f's return type; never run, the caller's test is false),
    otherwise f itself, inlined as before. So the numbers are the same, and a variant compiles only
    what its features use. Called from Python, it is f.
    """

    def deco(present):
        py_func = present.py_func
        sig = inspect.signature(py_func)
        at = list(sig.parameters).index("features")

        def gated(*args):
            return present(*args)

        def off(*args):  # Numba reads the parameters from __signature__, the arguments arrive as args
            return absent

        def typing(*args):
            f = args[at]
            if isinstance(f, types.IntegerLiteral) and not f.literal_value & bit:
                return off
            return py_func

        for fn in (gated, off, typing):
            fn.__signature__ = sig
        gated.__name__ = gated.__qualname__ = py_func.__name__
        gated.__doc__ = py_func.__doc__
        gated.__wrapped__ = present
        # no jit_options: the body is inlined and lowered with its caller's options (CPU or CUDA)
        overload(gated, inline="always", prefer_literal=True)(typing)
        return gated

    return deco


# Inlined at typing time into the batch's parallel robot loop, a function with loops of its own
# (_voxel_poisson) trips a pedantic check of Numba's parfor lowering, "variable '...' is not in
# scope", once per loop variable, on every compile of such a variant. The check only reports; the
# code it compiles gives the numbers of the code before only_with, bit for bit (the lone == batch
# and golden tests, and a Poisson block compared before and after).
warnings.filterwarnings("ignore", message=r"variable '.*' is not in scope", category=NumbaIRAssumptionWarning)


def sources_stamp(directory: str = ENGINE_DIR) -> str:
    """SHA-256 (hex) over the names and contents of KERNEL_SOURCES in `directory`."""
    h = hashlib.sha256()
    for name in KERNEL_SOURCES:
        with open(os.path.join(directory, name), "rb") as f:
            data = f.read()
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


KERNEL_STAMP = sources_stamp()  # the sources this process compiles from (read when they are imported)


class EngineSourcesLocator(_CacheLocator):
    """Numba's locator for a function under engine/, with KERNEL_STAMP added to its source stamp.

    A cache index whose stamp differs is treated as empty (numba.core.caching.IndexDataCacheFile),
    recompiled and overwritten, so no stale cache is ever loaded and none has to be deleted by hand.
    """

    def __init__(self, inner: _CacheLocator):
        self._inner = inner

    def ensure_cache_path(self):
        self._inner.ensure_cache_path()

    def get_cache_path(self):
        return self._inner.get_cache_path()

    def get_source_stamp(self):
        return self._inner.get_source_stamp(), KERNEL_STAMP

    def get_disambiguator(self):
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):
        path = os.path.abspath(py_file)
        if os.path.commonpath([path, ENGINE_DIR]) != ENGINE_DIR:
            return None
        for other in CacheImpl._locator_classes:
            if other is not cls:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
        return None


def _register() -> None:
    classes = CacheImpl._locator_classes
    for i in range(len(classes) - 1, -1, -1):  # a re-imported copy of this module replaces the old class
        if classes[i].__name__ == EngineSourcesLocator.__name__ and classes[i].__module__ == __name__:
            del classes[i]
    classes.insert(0, EngineSourcesLocator)


_register()
