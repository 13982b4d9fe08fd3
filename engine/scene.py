"""Provides Scene, the user-facing description of what to simulate, and its parts.

A scene is a 3-D grid of material indices (0 = empty, k = `materials[k-1]`), the palette, the
environment (gravity, floor, self-collision, actuation) and boundary conditions. `engine.builder`
turns it into the flat arrays the kernels use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine.errors import SceneError
from engine.materials import Material

STANDARD_GRAVITY = 9.80665  # m/s^2, Voxelyze's 1 g

# Degree-of-freedom bits, as VXA's DofFixed writes them.
DOF_X, DOF_Y, DOF_Z, DOF_RX, DOF_RY, DOF_RZ = 1, 2, 4, 8, 16, 32
DOF_ALL = 63


@dataclass(frozen=True)
class Box:
    """A box of lattice indices, `lo` inclusive and `hi` exclusive, per axis."""

    lo: tuple[int, int, int]
    hi: tuple[int, int, int]

    def mask(self, shape: tuple[int, int, int]) -> np.ndarray:
        m = np.zeros(shape, dtype=bool)
        sl = tuple(slice(max(0, a), min(n, b)) for a, b, n in zip(self.lo, self.hi, shape, strict=True))
        m[sl] = True
        return m


@dataclass(frozen=True)
class FractionBox:
    """A box in fractions [0, 1] of the workspace, as VXA `FRegion`s give them.

    A voxel belongs to the region when its cube *touches* the box, the rule of VoxCAD, evosoro and
    voxcraft-sim (`CP_Box::IsTouching` with half a lattice pitch around the voxel centre): voxel i of
    n along an axis spans [i / n, (i + 1) / n] of the workspace and is in when (i + 1) / n > x and
    i / n < x + dx on every axis. The inequalities are strict, so a box that ends on a voxel face
    does not reach the next voxel (to within 1e-9 of a pitch, which absorbs the rounding of i / n),
    and a face region a hundredth of the workspace thick selects the end layer of voxels.
    """

    x: float
    y: float
    z: float
    dx: float
    dy: float
    dz: float

    def mask(self, shape: tuple[int, int, int]) -> np.ndarray:
        axes = []
        tol = 1e-9  # lattice pitches
        for lo, size, n in zip((self.x, self.y, self.z), (self.dx, self.dy, self.dz), shape, strict=True):
            i = np.arange(n)
            hi = lo + size  # as the tools add them, before scaling to the workspace
            axes.append((i + 1 > lo * n + tol) & (i < hi * n - tol))
        return axes[0][:, None, None] & axes[1][None, :, None] & axes[2][None, None, :]


@dataclass(frozen=True)
class BoundaryCondition:
    """Fixes, displaces or loads a set of voxels.

    `where` is a Box, a FractionBox, a boolean mask of the grid's shape, or a list of (i, j, k).
    `fixed` is a DOF bitmask (DOF_X ... DOF_RZ). Displacement (m) and rotation (rotation vector, rad)
    are prescribed on the fixed DOFs. Force (N) and torque (N m) are global-frame loads; with
    `split=True` (VXA semantics) the total is divided equally among the region's voxels, otherwise
    each voxel gets the full value.
    """

    where: object
    fixed: int = 0
    displacement: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    split: bool = False

    def mask(self, shape: tuple[int, int, int]) -> np.ndarray:
        w = self.where
        if isinstance(w, (Box, FractionBox)):
            return w.mask(shape)
        if isinstance(w, np.ndarray) and w.dtype == bool:
            if w.shape != shape:
                raise SceneError(f"boundary condition mask has shape {w.shape}, grid is {shape}")
            return w
        m = np.zeros(shape, dtype=bool)
        for ijk in w:  # list of lattice indices
            i, j, k = (int(v) for v in ijk)
            if not (0 <= i < shape[0] and 0 <= j < shape[1] and 0 <= k < shape[2]):
                raise SceneError(f"boundary condition voxel {(i, j, k)} is outside the grid {shape}")
            m[i, j, k] = True
        return m


@dataclass(frozen=True)
class Actuation:
    """Global sinusoidal temperature T(t) = base + amplitude * sin(2 pi (t / period + phase)).

    Each voxel's phase is its material's `temp_phase` plus its per-voxel phase offset (fraction of a
    period). Rest sizes follow 1 + CTE * T (physics.md section 11). Actuation is held at its t = 0
    value (T = base) until `start_time`, the settling period of evosoro's InitCmTime, and the clock of
    the sine starts there. `contraction_only` clamps T <= 0 (voxcraft's default without
    EnableExpansion).
    """

    amplitude: float = 0.0  # degC
    period: float = 0.25  # s
    base: float = 0.0  # degC, relative temperature offset
    start_time: float = 0.0  # s
    contraction_only: bool = False


@dataclass
class Scene:
    """Everything the engine needs to build a simulation."""

    grid: np.ndarray  # (X, Y, Z) int, 0 = empty, k = materials[k - 1]
    materials: list[Material]
    voxel_size: float = 0.001  # m, the lattice pitch
    gravity: float = 0.0  # m/s^2, acting along -z; STANDARD_GRAVITY for 1 g
    floor: bool = False
    collisions: bool = False
    # which voxels take part in self-collision: "surface" (fewer than 6 links; Voxelyze) or "all"
    collision_voxels: str = "surface"
    # candidate lists are rebuilt once a voxel drifts this far (voxels; Voxelyze: 0.5); 0 = every step
    collision_rebuild_drift: float = 0.5
    actuation: Actuation | None = None
    phase_offset: np.ndarray | None = None  # (X, Y, Z) float, fraction of a period, per voxel
    boundary_conditions: list[BoundaryCondition] = field(default_factory=list)
    dt_frac: float = 1.0  # fraction of the time-step rule's dt
    dt_rule: str = "safe"  # "safe" (accounts for damping and contact) or "reference" (Voxelyze's)
    stop_time: float | None = None  # s, the scene's own stop condition
    stop_steps: int | None = None
    # Optional stop formula f(t, com_x, com_y, com_z) -> float: the run stops once it is > 0
    # (voxcraft's StopConditionFormula; COM in m, absolute). Checked between chunks of steps.
    stop_formula: object | None = None
    name: str = "scene"
    warnings: list[str] = field(default_factory=list)  # settings read but not modelled

    def validate(self) -> Scene:
        """Checks the scene; raises SceneError naming the problem. Returns self."""
        g = np.asarray(self.grid)
        if g.ndim != 3:
            raise SceneError(f"scene '{self.name}': grid must be 3-D (X, Y, Z), got shape {g.shape}")
        if not np.issubdtype(g.dtype, np.integer):
            raise SceneError(f"scene '{self.name}': grid must hold integer material indices, got {g.dtype}")
        if not (g > 0).any():
            raise SceneError(f"scene '{self.name}': the structure is empty (no voxel has a material)")
        if g.min() < 0:
            raise SceneError(f"scene '{self.name}': negative material index {int(g.min())} in grid")
        if int(g.max()) > len(self.materials):
            bad = np.argwhere(g > len(self.materials))[0]
            raise SceneError(
                f"scene '{self.name}': voxel {tuple(int(v) for v in bad)} uses material {int(g[tuple(bad)])} "
                f"but the palette has {len(self.materials)}"
            )
        for k, m in enumerate(self.materials, start=1):
            m.validate(where=f"scene '{self.name}': material {k}")
        if not (self.voxel_size > 0 and np.isfinite(self.voxel_size)):
            raise SceneError(f"scene '{self.name}': voxel_size = {self.voxel_size!r} must be > 0")
        if not (self.dt_frac > 0 and np.isfinite(self.dt_frac)):
            raise SceneError(f"scene '{self.name}': dt_frac = {self.dt_frac!r} must be > 0")
        if self.collision_voxels not in ("surface", "all"):
            raise SceneError(f"scene '{self.name}': collision_voxels must be 'surface' or 'all', "
                             f"not {self.collision_voxels!r}")
        if not (self.collision_rebuild_drift >= 0 and np.isfinite(self.collision_rebuild_drift)):
            raise SceneError(f"scene '{self.name}': collision_rebuild_drift = {self.collision_rebuild_drift!r} "
                             "must be >= 0")
        if self.dt_rule not in ("safe", "reference"):
            raise SceneError(f"scene '{self.name}': dt_rule must be 'safe' or 'reference', not {self.dt_rule!r}")
        if self.phase_offset is not None and np.shape(self.phase_offset) != g.shape:
            raise SceneError(
                f"scene '{self.name}': phase_offset has shape {np.shape(self.phase_offset)}, grid is {g.shape}"
            )
        if self.actuation is not None and not self.actuation.period > 0:
            raise SceneError(f"scene '{self.name}': actuation period = {self.actuation.period!r} must be > 0")
        return self

    @property
    def n_voxels(self) -> int:
        return int((np.asarray(self.grid) > 0).sum())
