"""Provides Scene, the user-facing description of what to simulate, and its parts.

A scene is a 3-D grid of material indices (0 = empty, k = `materials[k-1]`), the palette, the
environment (gravity, floor, self-collision, actuation) and boundary conditions. `engine.builder`
turns it into the flat arrays the kernels use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from engine.errors import SceneError
from engine.materials import MATERIAL_RANGES, Material

STANDARD_GRAVITY = 9.80665  # m/s^2, Voxelyze's 1 g
FRICTION_RULES = ("voxelyze", "cvxs")  # Scene.friction
CVXS_CHOICES = ("voxelyze", "cvxs")  # Scene.collision_model, bond_strain, bond_mode

# Limits Scene.validate enforces so that building and stepping stay finite and in memory:
# - grid cells (the bounding box, empty cells included): the reader and the builder allocate a few
#   int64/float64 arrays per cell (8 bytes each, 80 MB per array at the limit) and about 1 KB per voxel;
MAX_GRID_CELLS = 10_000_000
# - voxel size (m) and dt_frac: with the material ranges of engine.materials.MATERIAL_RANGES the
#   float32 material tables stay normal numbers and the time step positive (see MATERIAL_RANGES);
VOXEL_SIZE_RANGE = (1e-6, 10.0)
DT_FRAC_RANGE = (1e-6, 100.0)
# - gravity (m/s^2, about 1e5 g): a voxel's float32 weight stays finite.
MAX_GRAVITY = 1e6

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

    where: Box | FractionBox | np.ndarray | Sequence[Sequence[int]]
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


ACTUATION_CLOCKS = ("absolute", "from_start")


@dataclass(frozen=True)
class Actuation:
    """Global sinusoidal temperature T(t) = base + amplitude * sin(2 pi (tau / period + phase)).

    Each voxel's phase is its material's `temp_phase` plus its per-voxel phase offset (fraction of a
    period). Rest sizes follow 1 + CTE * T (physics.md section 11). T is held at `base` (nominal
    size when base = 0) until `start_time`, the settling period of evosoro's InitCmTime, and switches
    on there. `clock` says what tau is:

    - "absolute": tau = t, the simulated time (VoxCAD and evosoro: a switch-on at InitCmTime lands
      wherever the sine is then, mid-cycle if InitCmTime is not a whole number of periods). Every
      scene read from a VXA file uses this clock.
    - "from_start": tau = t - start_time, so the sine starts from phase 0 at switch-on (voxevo's
      settle-then-actuate convention, used by the evolution tasks). This is the default, so scenes
      written before the clock existed run as they did; the two clocks agree when start_time is 0.

    `contraction_only` clamps T <= 0 (voxcraft's default without EnableExpansion).

    `max_length_factor` caps the length factor 1 + cte T as evosoro's simulator caps a voxel's scale
    at (1 + GrowthAmplitude) x nominal: a voxel whose factor would rise above the cap keeps its last
    value (so it stops at its last size below the cap, and one already over it stays there until it
    shrinks). None: no cap (VoxCAD, voxcraft). evosoro files get 1 + GrowthAmplitude, 1 without it,
    so their voxels only shrink.
    """

    amplitude: float = 0.0  # degC
    period: float = 0.25  # s
    base: float = 0.0  # degC, relative temperature offset
    start_time: float = 0.0  # s
    contraction_only: bool = False
    clock: str = "from_start"  # "absolute" (VoxCAD/evosoro) or "from_start"; see above
    max_length_factor: float | None = None  # cap on 1 + cte T (evosoro's 1 + GrowthAmplitude); None: none

    @property
    def clock_origin(self) -> float:
        """The time (s) at which the sine's argument is zero: 0 on the absolute clock, else start_time."""
        return float(self.start_time) if self.clock == "from_start" else 0.0


@dataclass
class Scene:
    """Everything the engine needs to build a simulation."""

    grid: np.ndarray  # (X, Y, Z) int, 0 = empty, k = materials[k - 1]
    materials: list[Material]
    voxel_size: float = 0.001  # m, the lattice pitch
    gravity: float = 0.0  # m/s^2, acting along -z; STANDARD_GRAVITY for 1 g
    floor: bool = False
    collisions: bool = False
    # kg/m^3: quadratic drag of a surrounding fluid on the body's deformed surface mesh (two triangles
    # per exposed voxel face, vertices shared with the neighbours), each triangle moving into it taking
    # F = -drag x area x (v . n)^2 n, v its voxel's velocity (evosoro _voxcad_land_water's
    # AggregateDragCoefficient); 0: none
    drag: float = 0.0
    # Two rules of the VoxCAD-era Voxelyze (CVXS_Voxel) that evosoro bundles in both its engines, where
    # Voxelyze 0.9 (the default) differs; the VXA reader sets them for evosoro files (docs/vxa-dialects.md).
    # rotation_damping: factor on the global damping of rotation (CVXS_Voxel::EulerStep's AngMomFact: 10).
    rotation_damping: float = 1.0
    # friction: the floor's friction rule, "voxelyze" (a standing flag, breakaway at mu_s N, the
    # work-energy stop test) or "cvxs" (CVXS_Voxel::CalcFloorEffect: static only at zero horizontal
    # velocity, a stop once mu_k N dt >= m |v|, decided afresh every step); compiled in only where used.
    friction: str = "voxelyze"
    # collision_model: the self-contact, "voxelyze" (spheres of 1.25 voxels, stiffness 2 E s, damped,
    # voxels within 5 link hops exempt) or "cvxs" (CVXS_BondCollision: 1.5 voxels, E s, undamped, 3 hops)
    collision_model: str = "voxelyze"
    # bond_strain: a link's axial strain with actuation, "voxelyze" ((l - L0) / L0, L0 the thermal rest
    # length) or "cvxs" (CVXS_BondInternal::CalcLinForce: (l - L0) / s, s the nominal voxel size)
    bond_strain: str = "voxelyze"
    # bond_mode: when a link leaves small-angle mode, "voxelyze" (turn over 0.06 or |1 - x / L0| over
    # 0.6) or "cvxs" (CVXS_BondInternal::CalcLinForce: also once the voxels turn 0.019 rad apart)
    bond_mode: str = "voxelyze"
    # which voxels take part in self-collision: "surface" (fewer than 6 links; Voxelyze) or "all"
    collision_voxels: str = "surface"
    # candidate lists are rebuilt once a voxel drifts this far (voxels; Voxelyze: 0.5); 0 = every step
    collision_rebuild_drift: float = 0.5
    actuation: Actuation | None = None
    phase_offset: np.ndarray | None = None  # (X, Y, Z) float, fraction of a period, per voxel
    # (X, Y, Z) float, Pa: each voxel's Young's modulus in place of its material's (evosoro's Stiffness
    # layer); None: the materials' own. Cells without a voxel are not read. See stiffness_materials.
    voxel_stiffness: np.ndarray | None = None
    boundary_conditions: list[BoundaryCondition] = field(default_factory=list)
    dt_frac: float = 1.0  # fraction of the time-step rule's dt
    dt_rule: str = "safe"  # "safe" (accounts for damping and contact) or "reference" (Voxelyze's)
    # Poisson ("volume") effects (physics.md 11.3; VXA VolumeEffectsEnabled): materials' poissons_ratio
    # enters the axial stress and the transverse areas. Off, nu acts only in the torsion stiffness.
    volume_effects: bool = False
    stop_time: float | None = None  # s, the scene's own stop condition
    stop_steps: int | None = None
    # Optional stop formula f(t, com_x, com_y, com_z) -> float: the run stops once it is > 0
    # (voxcraft's StopConditionFormula; COM in m, absolute). Checked between chunks of steps.
    stop_formula: Callable[..., float] | None = None
    name: str = "scene"
    warnings: list[str] = field(default_factory=list)  # settings read but not modelled

    def validate(self) -> Scene:
        """Checks the scene; raises SceneError naming the problem. Returns self."""
        g = np.asarray(self.grid)
        if g.ndim != 3:
            raise SceneError(f"scene '{self.name}': grid must be 3-D (X, Y, Z), got shape {g.shape}")
        if g.size > MAX_GRID_CELLS:
            raise SceneError(f"scene '{self.name}': grid {g.shape} has {g.size:,} cells, over the limit "
                             f"{MAX_GRID_CELLS:,}")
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
        self._check_numbers()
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
        if self.actuation is not None and self.actuation.clock not in ACTUATION_CLOCKS:
            raise SceneError(f"scene '{self.name}': actuation clock must be 'absolute' or 'from_start', "
                             f"not {self.actuation.clock!r}")
        self._check_actuation()
        self._check_stiffness(g)
        return self

    def _check_stiffness(self, g: np.ndarray) -> None:
        """voxel_stiffness: the grid's shape, and at every voxel a finite modulus in the materials' range."""
        if self.voxel_stiffness is None:
            return
        where = f"scene '{self.name}': voxel_stiffness"
        e = np.asarray(self.voxel_stiffness, dtype=float)
        if e.shape != g.shape:
            raise SceneError(f"{where} has shape {e.shape}, grid is {g.shape}")
        lo, hi, _ = MATERIAL_RANGES["youngs_modulus"]
        at_voxels = e[g > 0]
        bad = ~(np.isfinite(at_voxels) & (at_voxels >= lo) & (at_voxels <= hi))
        if bad.any():
            ijk = tuple(int(v) for v in np.argwhere(g > 0)[int(np.argmax(bad))])
            raise SceneError(f"{where} at voxel {ijk} is {float(e[ijk])!r} Pa; a Young's modulus must be "
                             f"a finite number in [{lo:g}, {hi:g}] Pa")
        for k, m in enumerate(self.materials, start=1):
            if (g == k).any() and m.model == "data":
                raise SceneError(f"{where}: material {k} '{m.name}' is a stress-strain curve (model 'data'), "
                                 "whose modulus is the curve's; a per-voxel modulus applies to the other models")

    def _check_numbers(self) -> None:
        """Every scalar setting is a finite number in the range the engine's arithmetic is safe in."""
        where = f"scene '{self.name}'"
        for name, value in (("voxel_size", self.voxel_size), ("dt_frac", self.dt_frac), ("gravity", self.gravity),
                            ("collision_rebuild_drift", self.collision_rebuild_drift), ("drag", self.drag),
                            ("rotation_damping", self.rotation_damping)):
            _finite(where, name, value)
        if not self.rotation_damping >= 0:
            raise SceneError(f"{where}: rotation_damping = {self.rotation_damping!r} must be >= 0 (a factor on "
                             "the global damping of rotation)")
        if self.friction not in FRICTION_RULES:
            raise SceneError(f"{where}: friction must be one of {', '.join(FRICTION_RULES)}, not {self.friction!r}")
        for name in ("collision_model", "bond_strain", "bond_mode"):
            if getattr(self, name) not in CVXS_CHOICES:
                raise SceneError(f"{where}: {name} must be one of {', '.join(CVXS_CHOICES)}, "
                                 f"not {getattr(self, name)!r}")
        if not self.drag >= 0:
            raise SceneError(f"{where}: drag = {self.drag!r} kg/m^3 must be >= 0 (a fluid's drag coefficient)")
        if not self.voxel_size > 0:
            raise SceneError(f"{where}: voxel_size = {self.voxel_size!r} must be > 0")
        if not self.dt_frac > 0:
            raise SceneError(f"{where}: dt_frac = {self.dt_frac!r} must be > 0")
        for name, (lo, hi) in (("voxel_size", VOXEL_SIZE_RANGE), ("dt_frac", DT_FRAC_RANGE)):
            if not lo <= getattr(self, name) <= hi:
                raise SceneError(f"{where}: {name} = {getattr(self, name)!r} is outside the range "
                                 f"[{lo:g}, {hi:g}] the engine accepts")
        if abs(self.gravity) > MAX_GRAVITY:
            raise SceneError(f"{where}: gravity = {self.gravity!r} m/s^2 is over the limit {MAX_GRAVITY:g}")
        if self.stop_time is not None and not (_finite(where, "stop_time", self.stop_time) >= 0):
            raise SceneError(f"{where}: stop_time = {self.stop_time!r} must be >= 0")
        if self.stop_steps is not None and not (isinstance(self.stop_steps, (int, np.integer))
                                                and 0 <= self.stop_steps < 2**62):
            raise SceneError(f"{where}: stop_steps = {self.stop_steps!r} must be a whole number >= 0")
        if self.phase_offset is not None and not np.isfinite(np.asarray(self.phase_offset, float)).all():
            raise SceneError(f"{where}: phase_offset holds a value that is not a finite number")
        for i, bc in enumerate(self.boundary_conditions):
            for name in ("displacement", "rotation", "force", "torque"):
                for value in getattr(bc, name):
                    _finite(f"{where}: boundary condition {i + 1}", name, value)

    def _check_actuation(self) -> None:
        """Finite actuation settings, and no material shrinking to a length factor 1 + cte T <= 0."""
        act = self.actuation
        if act is None:
            return
        where = f"scene '{self.name}': actuation"
        for name in ("amplitude", "period", "base", "start_time"):
            _finite(where, name, getattr(act, name))
        if act.max_length_factor is not None and not _finite(where, "max_length_factor",
                                                             act.max_length_factor) > 0:
            raise SceneError(f"{where}: max_length_factor = {act.max_length_factor!r} must be > 0 "
                             "(a cap on the length factor 1 + cte T), or None for no cap")
        lo, hi = act.base - abs(act.amplitude), act.base + abs(act.amplitude)
        if act.contraction_only:
            lo, hi = min(lo, 0.0), min(hi, 0.0)
        for k, m in enumerate(self.materials, start=1):
            temp = lo if m.cte > 0 else hi
            if 1.0 + m.cte * temp <= 0:
                raise SceneError(f"{where}: material {k} '{m.name}' (cte = {m.cte!r}) would shrink to a "
                                 f"length factor 1 + cte T = {1.0 + m.cte * temp:.4g} at T = {temp:g} degC "
                                 "(it must stay > 0)")

    @property
    def n_voxels(self) -> int:
        return int((np.asarray(self.grid) > 0).sum())


def _finite(where: str, name: str, value) -> float:
    """Returns value as a float; raises SceneError when it is not a finite real number."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if isinstance(value, bool) or not np.isfinite(x):
        raise SceneError(f"{where}: {name} = {value!r} is not a finite number")
    return x
