"""Provides the boundary-condition reader: FRegions (box, cylinder, sphere) to BoundaryConditions."""

from __future__ import annotations

import numpy as np

from engine.errors import SceneError
from engine.scene import DOF_ALL, BoundaryCondition, FractionBox
from engine.vxa.document import Node, ReadContext


def read_bcs(ctx: ReadContext, env: Node | None, grid) -> list[BoundaryCondition]:
    """Reads Boundary_Conditions (newer) and Fixed_Regions/Forced_Regions (legacy) FRegions.

    `grid` is the structure (material indices), or just its shape (every cell then counts as a voxel
    when checking that a region selects something).
    """
    if env is None:
        return []
    if isinstance(grid, np.ndarray):
        shape, occupied = grid.shape, grid > 0
    else:
        shape = tuple(int(n) for n in grid)
        occupied = np.ones(shape, dtype=bool)
    out = []
    for group, count_tag in (("Boundary_Conditions", "NumBCs"), ("Fixed_Regions", "NumFixed"),
                             ("Forced_Regions", "NumForced")):
        node = env.child(group)
        if node is None:
            continue
        regions = node.children("FRegion")
        declared = node.int(count_tag, len(regions))
        if declared != len(regions):
            ctx.warn(f"{node.path}/{count_tag}: says {declared} but {len(regions)} FRegion elements follow; "
                     f"reading {min(declared, len(regions))}")
        for region in regions[:declared]:
            bc = _read_fregion(ctx, region, shape)
            if bc is not None:
                _check_region_hits(ctx, region.path, bc, occupied)
                out.append(bc)
    return out


def _check_region_hits(ctx: ReadContext, path: str, bc: BoundaryCondition, occupied: np.ndarray) -> None:
    """Warns about a region that selects no voxel.

    VoxCAD, evosoro and voxcraft-sim run such a file and apply the region to nothing (its force is
    shared by no voxel), so this is a warning, not an error; the region is kept, and has no effect.
    """
    cells = bc.mask(occupied.shape)
    if (cells & occupied).any():
        return
    what = "touches only empty cells" if cells.any() else "touches no voxel of the workspace"
    ctx.warn(f"{path}: the region {what}, so it fixes and loads nothing (as in VoxCAD, which "
             "applies it to no voxel)")


def _read_fregion(ctx: ReadContext, r: Node, shape: tuple[int, int, int]) -> BoundaryCondition | None:
    if not r.has("PrimType"):
        raise SceneError(f"{r.path}: missing PrimType")
    prim = r.int("PrimType", 0)
    pos = tuple(r.num(t, 0.0) for t in ("X", "Y", "Z"))
    size = tuple(r.num(t, 0.0) for t in ("dX", "dY", "dZ"))
    where: FractionBox | np.ndarray
    if prim == 0:
        where = FractionBox(*pos, *size)
    elif prim in (1, 2):
        where = _round_region_mask(prim, pos, size, r.num("Radius", 0.0), shape)
    elif prim == 3:
        ctx.warn(f"{r.path}/PrimType: 3 (mesh region) is not supported; region skipped")
        return None
    else:
        raise SceneError(f"{r.path}/PrimType: {prim} is not one of 0 box, 1 cylinder, 2 sphere, 3 mesh")
    if r.has("DofFixed"):
        fixed = r.int("DofFixed", 0)
        if not 0 <= fixed <= DOF_ALL:
            raise SceneError(f"{r.path}/DofFixed: {fixed} is not a bitmask in 0-63")
    else:
        fixed = DOF_ALL if r.flag("Fixed", False) else 0

    def vec(prefix: str) -> tuple[float, float, float]:
        return r.num(f"{prefix}X", 0.0), r.num(f"{prefix}Y", 0.0), r.num(f"{prefix}Z", 0.0)

    return BoundaryCondition(where=where, fixed=fixed, displacement=vec("Displace"),
                             rotation=vec("AngDisplace"), force=vec("Force"), torque=vec("Torque"),
                             split=True)


def _round_region_mask(prim: int, pos, size, radius: float, shape) -> np.ndarray:
    """The cells a sphere (2) or cylinder (1) FRegion selects, by the reference tools' rules.

    Worked in lattice pitches (the workspace is n pitches along each axis); `Radius` is a fraction
    of the largest workspace dimension, as `CP_Sphere`/`CP_Cylinder` scale it.
    - sphere (`CP_Sphere::IsTouching`): the voxel centre is nearer than Radius + sqrt(3)/2 to the
      centre (X, Y, Z), i.e. the sphere grown by half the voxel's diagonal;
    - cylinder (`CP_Cylinder::IsTouching`, which is its `IsIn`): axis-aligned only, along the first
      of dX, dY, dZ that is not 0; the voxel centre lies strictly between X and X + dX along it and
      nearer than Radius to the axis line. None of dX, dY, dZ set: no voxel.
    All comparisons strict, to within 1e-9 of a pitch.
    """
    n = np.asarray(shape, dtype=float)
    centres = np.stack(np.meshgrid(*[np.arange(k) + 0.5 for k in shape], indexing="ij"), axis=-1)
    rel = centres - np.asarray(pos, dtype=float) * n
    rad = radius * float(n.max())
    tol = 1e-9
    if prim == 2:
        return np.linalg.norm(rel, axis=-1) < rad + np.sqrt(3.0) / 2.0 - tol
    along = next((a for a in range(3) if size[a] != 0), None)
    if along is None:
        return np.zeros(shape, dtype=bool)
    others = [a for a in range(3) if a != along]
    s = rel[..., along]
    end = size[along] * n[along]
    radial = np.linalg.norm(rel[..., others], axis=-1)
    return (s > tol) & (s < end - tol) & (radial < rad - tol)
