"""voxevo's voxel soft-body engine: Voxelyze-class physics (Hiller & Lipson 2014) in Numba.

The scene description (`Scene`, `Material`, boundary conditions) and the VXA reader/writer are pure
Python; the simulator compiles Numba kernels. Heavy modules load on first use (PEP 562), so
`import engine.scene` or `engine.vxa` never imports Numba.
"""

from __future__ import annotations

import importlib

from engine.errors import SceneError
from engine.materials import Material
from engine.scene import (
    DOF_ALL,
    DOF_RX,
    DOF_RY,
    DOF_RZ,
    DOF_X,
    DOF_Y,
    DOF_Z,
    STANDARD_GRAVITY,
    Actuation,
    BoundaryCondition,
    Box,
    FractionBox,
    Scene,
)

_LAZY = {
    "Simulation": "engine.simulation",
    "SimResult": "engine.simulation",
    "SimStatus": "engine.simulation",
    "Trace": "engine.simulation",
    "simulate": "engine.simulation",
    "simulate_batch": "engine.batch",
    "read_vxa": "engine.vxa",
    "write_vxa": "engine.vxa",
    "load_scene": "engine.vxa",
}

__all__ = [
    "DOF_ALL", "DOF_RX", "DOF_RY", "DOF_RZ", "DOF_X", "DOF_Y", "DOF_Z", "STANDARD_GRAVITY",
    "Actuation", "BoundaryCondition", "Box", "FractionBox", "Material", "Scene", "SceneError",
    *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
