"""Provides Model and State, the one list of the engine's arrays, which the kernels take whole.

Both are named tuples of arrays: Numba passes one to a kernel as its member arrays, so adding an
array is a field here, its value in engine.builder (build_model, initial_state) and the kernel that
uses it; engine.batch concatenates every field of a batch's robots without being told.

Kernels read the model by name (`model.voxel_mat`) and never write it. They reach the state's arrays
by index, one assignment each: `voxel_pos = state[S_VOXEL_POS]`. Inside a parallel loop Numba (0.68)
drops as dead code every store into an array whose link to the loop's arguments its alias analysis
does not see, and it sees neither through attribute access on a named tuple (the parallel loop
rebuilds the tuple by a call) nor through a tuple unpacking (`a, b, c, d = (state[0], ...)` goes
through a new tuple): only a constant index, bound by its own assignment, is followed. The S_*
constants are the field positions, made from State's fields below. The drivers' passes bind the
arrays they need before their element loops and hand them to the element kernels: an array taken out
of a tuple inside a hot loop costs a reference-count update per element (measured: the step at half
speed).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Model(NamedTuple):
    """What a scene is, as flat arrays. The kernels read it and never write it; Python changes it only
    between steps, through Simulation (set_force writes a load into voxel_ext; the features setter
    adds the tables a feature needs, as a new Model). A batch is one Model of its robots' models
    concatenated (engine.batch), robot r's rows of robot_param and robot_range describing it.
    """

    voxel_index: np.ndarray  # (n_voxels, 3) int64, lattice (i, j, k)
    voxel_rest_pos: np.ndarray  # (n_voxels, 3) float64, m, index * voxel size
    # (n_voxels,) int32, row of mat_voxel (0-based; the scene's palette index unless it has voxel_stiffness)
    voxel_mat: np.ndarray
    voxel_links: np.ndarray  # (n_voxels, 6) int32, link per face (+x, -x, +y, -y, +z, -z) or -1
    # (n_voxels, 27) int32, the voxel at lattice offset (dx, dy, dz) in {-1, 0, 1}^3, column
    # 13 + dx + 3 dy + 9 dz, or -1 (the drag mesh's neighbours); (0, 27) without F_DRAG
    voxel_nbr: np.ndarray
    voxel_dof: np.ndarray  # (n_voxels,) int32, fixed-DOF bitmask
    # (n_voxels, VE_COLS) float64, force, moment, displacement, rotation; (0, VE_COLS) when the
    # scene has no fixed voxel and no load (features without F_FIXED and F_LOADS)
    voxel_ext: np.ndarray
    # (n_voxels, 2) float64: cos and sin of 2 pi (actuation phase, fraction of a period); (0, 2) without F_THERMAL
    voxel_phase: np.ndarray
    mat_voxel: np.ndarray  # (n_materials, MV_COLS) float64
    link_ends: np.ndarray  # (n_links, 3) int32, (neg voxel, pos voxel, axis)
    link_mat: np.ndarray  # (n_links,) int32, row of mat_link
    mat_link: np.ndarray  # (n_link_materials, ML_COLS) float64
    surf_ids: np.ndarray  # (n_surface,) int32, voxels with fewer than 6 links (collisions only)
    excl_ptr: np.ndarray  # (n_surface + 1,) int64, CSR of hop-excluded surface voxels
    excl_ids: np.ndarray  # (n_excluded,) int32
    robot_param: np.ndarray  # (n_robots, RP_COLS) float64: dt, switches, actuation (1 robot for a scene)
    robot_range: np.ndarray  # (n_robots, RR_COLS) int64: [start, end) of its voxels, links, surface voxels
    dt: float  # s (a batch: nan, each robot's step is in robot_param)
    dt_reference: float  # s, Voxelyze's recommendedTimeStep for this scene (a batch: nan)
    features: int  # layout.F_* bits: what the scene uses, hence what its kernels compute

    @property
    def n_voxels(self) -> int:
        return self.voxel_index.shape[0]

    @property
    def n_links(self) -> int:
        return self.link_ends.shape[0]


class State(NamedTuple):
    """Everything that changes during a rollout; kernels mutate the arrays in place."""

    voxel_pos: np.ndarray  # (n_voxels, 3) m
    voxel_mom: np.ndarray  # (n_voxels, 3) kg m/s
    voxel_q: np.ndarray  # (n_voxels, 4) orientation (w, x, y, z), local -> global
    voxel_ang: np.ndarray  # (n_voxels, 3) kg m^2/s, angular momentum
    voxel_static: np.ndarray  # (n_voxels,) bool, static friction on the floor
    voxel_temp: np.ndarray  # (n_voxels,) degC, relative temperature
    # (n_voxels,) float32, length factor 1 + cte T (what the step kernels read); (0,) without F_THERMAL
    voxel_len: np.ndarray
    voxel_col: np.ndarray  # (n_voxels, 3) N, contact force of this step; (0, 3) without F_COLLIDE
    # (n_voxels, 8, 3) m, the voxel's corners c = cx + 2 cy + 4 cz on the drag mesh (global), written at
    # the start of each step; (0, 8, 3) without F_DRAG
    voxel_corner: np.ndarray
    # (n_voxels, 3) float64, the voxel's strain per axis for the volume effects, from this step's link
    # strains (kernels._voxel_poisson; read by the transverse pass); (0, 3) without F_POISSON
    voxel_pstrain: np.ndarray
    link_state: np.ndarray  # (n_links, LS_COLS)
    link_flags: np.ndarray  # (n_links,) int32
    link_out: np.ndarray  # (n_links, 4, 3): F on neg, F on pos, M on neg, M on pos (local frames)
    surf_watch: np.ndarray  # (n_surface, 3) m, positions at the last candidate rebuild
    col_nbr: np.ndarray  # (n_surface, MAX_CANDIDATES) int32, candidate voxels
    col_count: np.ndarray  # (n_surface,) int32
    robot_budget: np.ndarray  # (n_robots, RB_COLS) float64: energy check on, KE0 J, COM height z0 m


# S_VOXEL_POS = 0, S_VOXEL_MOM = 1, ...: the position of each State field, for the kernels (see above).
for _i, _name in enumerate(State._fields):
    globals()["S_" + _name.upper()] = _i
del _i, _name

__all__ = ["Model", "State", *("S_" + name.upper() for name in State._fields)]
