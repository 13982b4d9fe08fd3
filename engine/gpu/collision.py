"""Provides the candidate-list rebuild of one surface voxel, for a thread of the CUDA kernel.

The CPU rebuild (engine.collision._rebuild_candidates) sorts a robot's surface voxels into a spatial
hash, which allocates; a GPU thread instead scans its robot's surface voxels directly. Both keep, for
each surface voxel, the MAX_CANDIDATES nearest surface voxels within the watch radius that are not
hop-excluded (collision._insert_nearest), so the lists hold the same voxels; only their order, and
so the summation order of a contact force (rounding, 1e-16 relative), may differ.
"""

from numba import njit

from engine.collision import _insert_nearest

_NJ = {"cache": True, "error_model": "numpy", "fastmath": False}  # as engine.collision


@njit(inline="always", **_NJ)
def _excluded(si, j, excl_ptr, excl_ids):
    """True if voxel j is in surface voxel si's sorted hop-exclusion list (binary search, no slice)."""
    lo = excl_ptr[si]
    hi = excl_ptr[si + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if excl_ids[mid] < j:
            lo = mid + 1
        else:
            hi = mid
    return lo < excl_ptr[si + 1] and excl_ids[lo] == j


@njit(**_NJ)
def _rebuild_one(si, s0, s1, surf_ids, voxel_pos, excl_ptr, excl_ids, radius,
                 # outputs (dist2: scratch of col_nbr.shape[1] floats)
                 surf_watch, col_nbr, col_count, dist2):
    """Candidate list of surface voxel si among its robot's surface voxels [s0, s1) (section 8.2),
    and its watch position for the drift test."""
    i = surf_ids[si]
    for c in range(3):
        surf_watch[si, c] = voxel_pos[i, c]
    r2 = radius * radius
    cnt = 0
    for sj in range(s0, s1):
        if sj == si:
            continue
        j = surf_ids[sj]
        ex = voxel_pos[j, 0] - voxel_pos[i, 0]
        ey = voxel_pos[j, 1] - voxel_pos[i, 1]
        ez = voxel_pos[j, 2] - voxel_pos[i, 2]
        d2 = ex * ex + ey * ey + ez * ez
        if d2 > r2 or _excluded(si, j, excl_ptr, excl_ids):
            continue
        cnt = _insert_nearest(si, j, d2, cnt, col_nbr, dist2)
        if cnt < 0:
            cnt = col_nbr.shape[1]
    col_count[si] = cnt
