"""Provides the self-collision kernels: hop exclusions, drift test and candidate-list rebuild (section 8).

Candidates are kept per surface voxel in both directions (i lists j and j lists i), so each voxel
gathers its own contact force and the force pass runs in parallel without scatter.
"""

import math

import numpy as np
from numba import njit

from engine.jit import NJ_PLAIN as _NJ  # no contraction (see engine.jit); first: registers the cache stamp

BOUNDING_RADIUS = 0.75  # voxel units
WATCH_DISTANCE = 1.0  # voxel units
WATCH_RADIUS = 2.0 * BOUNDING_RADIUS + WATCH_DISTANCE  # 2.5 voxels: candidates within this distance
REBUILD_DRIFT = 0.5 * WATCH_DISTANCE  # rebuild after any surface voxel drifts half a voxel
EXCLUDE_HOPS = 5  # floor(2 * 2.5): voxels this close along links never collide
# the VoxCAD-era CVXS rule (Scene.collision_model "cvxs"): CVX_Sim::Import's CalcNearby over
# (int)(1.5 CollisionHorizon) hops, 3 for the horizon of 2 that evosoro writes
CVXS_EXCLUDE_HOPS = 3
MAX_CANDIDATES = 32  # per surface voxel; the nearest are kept (a packed pile has about 20 in range)


@njit(**_NJ)
def _hop_exclusions(voxel_links, link_ends, surf_ids, voxel_surf, depth):
    """For each surface voxel, the sorted global ids of surface voxels within `depth` link hops.

    Returns (ptr (n_surf + 1,), ids) in CSR layout. Hops are counted along links (not lattice
    distance), so the arms of a U are not excluded from each other.
    """
    n = voxel_links.shape[0]
    ns = surf_ids.shape[0]
    stamp = np.full(n, -1, np.int64)
    hops = np.zeros(n, np.int64)
    queue = np.empty(n, np.int64)
    counts = np.zeros(ns + 1, np.int64)
    chunks = []
    for si in range(ns):
        src = surf_ids[si]
        head, tail = 0, 1
        queue[0] = src
        stamp[src] = si
        hops[src] = 0
        found = []
        while head < tail:
            v = queue[head]
            head += 1
            if hops[v] == depth:
                continue
            for d in range(6):
                k = voxel_links[v, d]
                if k < 0:
                    continue
                w = link_ends[k, 1] if link_ends[k, 0] == v else link_ends[k, 0]
                if stamp[w] != si:
                    stamp[w] = si
                    hops[w] = hops[v] + 1
                    queue[tail] = w
                    tail += 1
                    if voxel_surf[w] >= 0:
                        found.append(w)
        arr = np.array(found, dtype=np.int64) if len(found) > 0 else np.empty(0, np.int64)
        arr.sort()
        chunks.append(arr)
        counts[si + 1] = arr.shape[0]
    ptr = np.cumsum(counts)
    ids = np.empty(ptr[-1], np.int64)
    for si in range(ns):
        ids[ptr[si]:ptr[si + 1]] = chunks[si]
    return ptr, ids


@njit(**_NJ)
def _needs_rebuild(s0, s1, surf_ids, surf_watch, voxel_pos, limit):
    """True if any surface voxel of [s0, s1) moved more than `limit` (m) since the last rebuild.

    A limit of 0 rebuilds every step (the paper-era all-pairs schemes, for comparison).
    """
    if limit <= 0.0:
        return True
    lim2 = limit * limit
    for si in range(s0, s1):
        i = surf_ids[si]
        dx = voxel_pos[i, 0] - surf_watch[si, 0]
        dy = voxel_pos[i, 1] - surf_watch[si, 1]
        dz = voxel_pos[i, 2] - surf_watch[si, 2]
        if dx * dx + dy * dy + dz * dz > lim2:
            return True
    return False


@njit(**_NJ)
def _rebuild_candidates(s0, s1, surf_ids, voxel_pos, excl_ptr, excl_ids, radius,
                        # outputs
                        surf_watch, col_nbr, col_count):
    """Spatial-hash rebuild of the candidate lists of surface voxels [s0, s1): O(n log n).

    Keeps, per voxel, up to MAX_CANDIDATES nearest surface voxels within `radius` that are not
    hop-excluded. Returns the number of voxels whose list overflowed.

    Surface voxels are sorted by cell; a cell's run of that order is found in a dense table of the
    cells' first entries when the occupied box of cells is small (a robot: a few hundred cells), else
    by binary search. A voxel's hop exclusions are stamped into a table of the range's voxel ids
    before its cells are scanned, so each pair in range is tested in constant time. Either way the
    lists come out in the same order: cells in (dz, dy, dx) order, each cell's voxels in sorted order.
    """
    ns = s1 - s0
    if ns <= 0:
        return 0
    cells = np.empty((ns, 3), np.int64)
    jmin = surf_ids[s0]
    jmax = surf_ids[s0]
    for a in range(ns):
        i = surf_ids[s0 + a]
        jmin = min(jmin, i)
        jmax = max(jmax, i)
        for c in range(3):
            cells[a, c] = int(math.floor(voxel_pos[i, c] / radius))
            surf_watch[s0 + a, c] = voxel_pos[i, c]
    lo = np.empty(3, np.int64)
    span = np.empty(3, np.int64)
    for c in range(3):
        lo[c] = cells[:, c].min() - 1
        span[c] = cells[:, c].max() - lo[c] + 2
    keys = (cells[:, 0] - lo[0]) + span[0] * ((cells[:, 1] - lo[1]) + span[1] * (cells[:, 2] - lo[2]))
    order = np.argsort(keys)
    sorted_keys = keys[order]
    n_cells = span[0] * span[1] * span[2]
    dense = n_cells <= 8 * ns + 512
    first = np.empty(n_cells + 1 if dense else 0, np.int64)
    if dense:  # first[key]: the first position in sorted order with a key >= key
        b = 0
        for key in range(n_cells + 1):
            while b < ns and sorted_keys[b] < key:
                b += 1
            first[key] = b
    stamp = np.full(jmax - jmin + 1, -1, np.int64)  # stamp[j - jmin] == si: j is excluded for si
    r2 = radius * radius
    overflow = 0
    dist2 = np.empty(col_nbr.shape[1], np.float64)
    for a in range(ns):
        si = s0 + a
        i = surf_ids[si]
        for e in range(excl_ptr[si], excl_ptr[si + 1]):
            j = excl_ids[e]
            if jmin <= j <= jmax:
                stamp[j - jmin] = si
        cnt = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    key = (cells[a, 0] + dx - lo[0]) + span[0] * ((cells[a, 1] + dy - lo[1])
                                                                 + span[1] * (cells[a, 2] + dz - lo[2]))
                    if dense:
                        b = first[key]
                        b1 = first[key + 1]
                    else:
                        b = np.searchsorted(sorted_keys, key)
                        b1 = ns
                    while b < b1 and sorted_keys[b] == key:
                        sj = s0 + order[b]
                        b += 1
                        if sj == si:
                            continue
                        j = surf_ids[sj]
                        ex = voxel_pos[j, 0] - voxel_pos[i, 0]
                        ey = voxel_pos[j, 1] - voxel_pos[i, 1]
                        ez = voxel_pos[j, 2] - voxel_pos[i, 2]
                        d2 = ex * ex + ey * ey + ez * ez
                        if d2 > r2 or stamp[j - jmin] == si:
                            continue
                        cnt = _insert_nearest(si, j, d2, cnt, col_nbr, dist2)
                        if cnt < 0:
                            overflow += 1
                            cnt = col_nbr.shape[1]
        col_count[si] = cnt
    return overflow


@njit(inline="always", **_NJ)
def _insert_nearest(si, j, d2, cnt, col_nbr, dist2):
    """Appends j to si's list, or replaces the farthest entry when full; -1 signals an overflow."""
    cap = col_nbr.shape[1]
    if cnt < cap:
        col_nbr[si, cnt] = j
        dist2[cnt] = d2
        return cnt + 1
    far = 0
    for c in range(1, cap):
        if dist2[c] > dist2[far]:
            far = c
    if d2 < dist2[far]:
        col_nbr[si, far] = j
        dist2[far] = d2
    return -1
