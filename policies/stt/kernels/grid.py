"""Neighbour lists of the tube centres: brute force or a uniform grid (identical sorted results)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import INF, _JIT, _JIT_INLINE


# ==========================================================================
# neighbour lists: brute force or uniform grid (identical sorted results)
# ==========================================================================
@njit(**_JIT_INLINE)
def _dist(c, k, l):
    dx = c[k, 0] - c[l, 0]
    dy = c[k, 1] - c[l, 1]
    dz = c[k, 2] - c[l, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(**_JIT)
def build_grid(c, dim, cell, max_cells):
    """Uniform grid over the bounding box of c with cells >= ``cell`` (enlarged so that
    there are at most max_cells).  Returns (geom (7,): lo xyz, cell, nx, ny, nz),
    start (ncells + 1,), members (n,), cell coordinates (n, 3))."""
    n = c.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = INF
        hi[a] = -INF
    for k in range(n):
        for a in range(3):
            if c[k, a] < lo[a]:
                lo[a] = c[k, a]
            if c[k, a] > hi[a]:
                hi[a] = c[k, a]
    if n == 0:
        for a in range(3):
            lo[a] = 0.0
            hi[a] = 0.0
    cell = cell * (1.0 + 1e-9) + 1e-12
    while True:
        nx = int((hi[0] - lo[0]) / cell) + 1
        ny = int((hi[1] - lo[1]) / cell) + 1
        nz = int((hi[2] - lo[2]) / cell) + 1 if dim == 3 else 1
        total = nx * ny * nz
        if total <= max_cells:
            break
        cell *= max(1.05, (total / max_cells) ** (1.0 / dim))
    coords = np.empty((n, 3), dtype=np.int64)
    counts = np.zeros(total + 1, dtype=np.int64)
    lin = np.empty(n, dtype=np.int64)
    dims = (nx, ny, nz)
    for k in range(n):
        for a in range(3):
            ia = int((c[k, a] - lo[a]) / cell) if a < dim else 0
            if ia >= dims[a]:
                ia = dims[a] - 1
            if ia < 0:
                ia = 0
            coords[k, a] = ia
        lin[k] = (coords[k, 0] * ny + coords[k, 1]) * nz + coords[k, 2]
        counts[lin[k] + 1] += 1
    for i in range(total):
        counts[i + 1] += counts[i]
    members = np.empty(n, dtype=np.int64)
    fill = counts[:-1].copy()
    for k in range(n):
        members[fill[lin[k]]] = k
        fill[lin[k]] += 1
    geom = np.array([lo[0], lo[1], lo[2], cell, float(nx), float(ny), float(nz)])
    return geom, counts, members, coords


@njit(**_JIT_INLINE)
def _sort_small(a, lo, hi):
    """Insertion sort of a[lo:hi] (most neighbour lists are short)."""
    for i in range(lo + 1, hi):
        v = a[i]
        j = i - 1
        while j >= lo and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@njit(**_JIT_INLINE)
def _larger_reach(r_max, k, l):
    """True when the pair (k, l) is found from k: k has the larger reach (ties: the
    lower index)."""
    return r_max[l] < r_max[k] or (r_max[l] == r_max[k] and l > k)


@njit(**_JIT_INLINE)
def _grid_pairs(c, r_max, skin, geom, start, members, coords, ptr, idx, fill):
    """Every listed pair (||c_k - c_l|| <= r_max,k + r_max,l + skin) once, found from
    the tube with the larger reach within its own search radius 2 r_max,k + skin, so
    one fast tube widens only its own search, not everybody's. Counts each pair for
    both tubes into ptr[k + 1] (``fill`` False) or writes it into both lists at their
    cursors ptr (``fill`` True)."""
    cell = geom[3]
    nx, ny, nz = int(geom[4]), int(geom[5]), int(geom[6])
    for k in range(c.shape[0]):
        ix, iy, iz = coords[k, 0], coords[k, 1], coords[k, 2]
        R = int(math.ceil((2.0 * r_max[k] + skin) / cell))
        for gx in range(max(ix - R, 0), min(ix + R + 1, nx)):
            for gy in range(max(iy - R, 0), min(iy + R + 1, ny)):
                for gz in range(max(iz - R, 0), min(iz + R + 1, nz)):
                    cid = (gx * ny + gy) * nz + gz
                    for s in range(start[cid], start[cid + 1]):
                        l = members[s]
                        if l == k or not _larger_reach(r_max, k, l):
                            continue
                        if _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                            if fill:
                                idx[ptr[k]] = l
                                ptr[k] += 1
                                idx[ptr[l]] = k
                                ptr[l] += 1
                            else:
                                ptr[k + 1] += 1
                                ptr[l + 1] += 1


@njit(**_JIT)
def build_neighbour_list(c, dim, r_max, skin, use_grid):
    """Verlet list: for every k, the sorted l != k with ||c_k - c_l|| <= r_max,k +
    r_max,l + skin.  Returns (ptr (n + 1,), idx (ptr[n],)).  Two passes (count,
    fill), so no array is reallocated inside a loop."""
    n = c.shape[0]
    ptr = np.zeros(n + 1, dtype=np.int64)
    if not use_grid:
        for k in range(n):
            m = 0
            for l in range(n):
                if l != k and _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                    m += 1
            ptr[k + 1] = ptr[k] + m
        idx = np.empty(max(ptr[n], 1), dtype=np.int64)
        for k in range(n):
            m = ptr[k]
            for l in range(n):
                if l != k and _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                    idx[m] = l
                    m += 1
        return ptr, idx
    # cells sized by the longest reach while reaches are alike (every tube searches its
    # 3^d cells); else by most tubes' reach (90th percentile), and a faster tube
    # searches farther, alone, instead of coarsening everybody's cells
    r_cell = np.sort(r_max)[(9 * (n - 1)) // 10] if n > 0 else 0.0
    r_top = r_max.max() if n > 0 else 0.0
    if r_top <= 2.0 * r_cell:
        r_cell = r_top
    geom, start, members, coords = build_grid(c, dim, 2.0 * r_cell + skin, max(2 * n, 27))
    idx = np.empty(1, dtype=np.int64)
    _grid_pairs(c, r_max, skin, geom, start, members, coords, ptr, idx, False)
    for k in range(n):
        ptr[k + 1] += ptr[k]
    idx = np.empty(max(ptr[n], 1), dtype=np.int64)
    cursor = ptr[:n].copy()
    _grid_pairs(c, r_max, skin, geom, start, members, coords, cursor, idx, True)
    for k in range(n):                   # sorted, as the brute-force builder gives
        if ptr[k + 1] - ptr[k] <= 32:
            _sort_small(idx, ptr[k], ptr[k + 1])
        else:
            idx[ptr[k]:ptr[k + 1]].sort()
    return ptr, idx


@njit(**_JIT)
def list_still_valid(c, ref, skin, built):
    """True while no centre has moved more than skin / 2 since the list was built."""
    if not built:
        return False
    half2 = (0.5 * skin) ** 2
    for k in range(c.shape[0]):
        dx = c[k, 0] - ref[k, 0]
        dy = c[k, 1] - ref[k, 1]
        dz = c[k, 2] - ref[k, 2]
        if dx * dx + dy * dy + dz * dz > half2:
            return False
    return True


@njit(**_JIT)
def min_pair_gap(c, dim, a, use_grid):
    """Exact min over k < l of ||c_k - c_l|| - a_k - a_l (inf for n < 2).

    Brute force, or an exact ring search on a uniform grid: cells at Chebyshev
    distance R >= 2 are at least (R - 1) cell away, so the search around k stops
    once (R - 1) cell - a_k - max(a) >= the best gap found so far."""
    n = c.shape[0]
    best = INF
    if not use_grid:
        for k in range(n):
            for l in range(k + 1, n):
                g = _dist(c, k, l) - a[k] - a[l]
                if g < best:
                    best = g
        return best
    a_top = -INF
    for k in range(n):
        if a[k] > a_top:
            a_top = a[k]
    geom, start, members, coords = build_grid(c, dim, max(2.0 * a_top, 1e-6), max(2 * n, 27))
    cell = geom[3]
    nx, ny, nz = int(geom[4]), int(geom[5]), int(geom[6])
    r_lim = max(nx, max(ny, nz))
    for k in range(n):
        ix, iy, iz = coords[k, 0], coords[k, 1], coords[k, 2]
        for R in range(r_lim + 1):
            if R >= 2 and (R - 1) * cell * (1.0 - 1e-12) - a[k] - a_top >= best:
                break
            for gx in range(max(ix - R, 0), min(ix + R + 1, nx)):
                for gy in range(max(iy - R, 0), min(iy + R + 1, ny)):
                    for gz in range(max(iz - R, 0), min(iz + R + 1, nz)):
                        if max(abs(gx - ix), max(abs(gy - iy), abs(gz - iz))) != R:
                            continue
                        cid = (gx * ny + gy) * nz + gz
                        for s in range(start[cid], start[cid + 1]):
                            l = members[s]
                            if l > k:
                                g = _dist(c, k, l) - a[k] - a[l]
                                if g < best:
                                    best = g
    return best
