"""Uniform-grid neighbour search (a cell list) compiled with numba.

Points are binned into cubic cells of side ``cell >= radius``; every pair
closer than ``radius`` lies in the same or adjacent cells, so a query visits
3^d cells instead of all points and a step costs O(n x neighbours) instead of
O(n^2). Results are exact: the grid only prunes pairs that are too far.

Kernels are compiled on first use and cached on disk (``cache=True``), so
importing this module compiles nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MAX_CELLS_PER_POINT = 4  # coarsen the grid if a sparse cloud would need more cells


@njit(cache=True)
def build_grid(points, cell):
    """Cell list of ``points (n, d)``: returns (origin (d,), cell side, shape (d,),
    start (cells + 1,), order (n,)) so that the points of cell ``c`` are
    ``order[start[c]:start[c + 1]]``."""
    n, d = points.shape
    origin = np.empty(d)
    shape = np.ones(d, dtype=np.int64)
    if n == 0:
        return origin, cell, shape, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    for a in range(d):
        origin[a] = points[:, a].min()
    # Coarsen until the grid has at most MAX_CELLS_PER_POINT * n cells (exactness
    # needs only cell >= radius, so a larger cell is always allowed).
    while True:
        total = 1
        for a in range(d):
            shape[a] = int((points[:, a].max() - origin[a]) / cell) + 1
            total *= shape[a]
        if total <= MAX_CELLS_PER_POINT * n + 8:
            break
        cell *= 2.0
    key = np.empty(n, dtype=np.int64)
    counts = np.zeros(total + 1, dtype=np.int64)
    for i in range(n):
        k = 0
        for a in range(d):
            k = k * shape[a] + min(int((points[i, a] - origin[a]) / cell), shape[a] - 1)
        key[i] = k
        counts[k + 1] += 1
    for c in range(total):
        counts[c + 1] += counts[c]
    start = counts.copy()
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[key[i]]] = i
        fill[key[i]] += 1
    return origin, cell, shape, start, order


@njit(cache=True)
def _cell_of(p, origin, cell, shape, out):
    for a in range(p.shape[0]):
        c = int(np.floor((p[a] - origin[a]) / cell))
        out[a] = c


@njit(cache=True)
def neighbours_within(queries, points, radius, cell):
    """All pairs (i, j) with ``||queries[i] - points[j]|| <= radius`` as CSR arrays
    (offsets (nq + 1,), index (nnz,), dist (nnz,)), each row sorted by (distance, j)."""
    nq, d = queries.shape
    origin, cell, shape, start, order = build_grid(points, max(cell, radius))
    offsets = np.zeros(nq + 1, dtype=np.int64)
    cap = max(16, 8 * nq)
    index = np.empty(cap, dtype=np.int64)
    dist = np.empty(cap)
    nnz = 0
    here = np.empty(d, dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    hi = np.empty(d, dtype=np.int64)
    cur = np.empty(d, dtype=np.int64)
    r2 = radius * radius
    for i in range(nq):
        row_start = nnz
        if points.shape[0] > 0:
            _cell_of(queries[i], origin, cell, shape, here)
            empty = False
            for a in range(d):
                lo[a] = max(here[a] - 1, 0)
                hi[a] = min(here[a] + 1, shape[a] - 1)
                if lo[a] > hi[a]:
                    empty = True
            if not empty:
                for a in range(d):
                    cur[a] = lo[a]
                while True:
                    k = 0
                    for a in range(d):
                        k = k * shape[a] + cur[a]
                    for s in range(start[k], start[k + 1]):
                        j = order[s]
                        acc = 0.0
                        for a in range(d):
                            diff = points[j, a] - queries[i, a]
                            acc += diff * diff
                        if acc <= r2:
                            if nnz == cap:
                                cap *= 2
                                index = _grow_int(index, cap)
                                dist = _grow_float(dist, cap)
                            index[nnz] = j
                            dist[nnz] = np.sqrt(acc)
                            nnz += 1
                    # odometer over the 3^d block of cells
                    a = d - 1
                    while a >= 0:
                        cur[a] += 1
                        if cur[a] <= hi[a]:
                            break
                        cur[a] = lo[a]
                        a -= 1
                    if a < 0:
                        break
        sort_row(dist, index, row_start, nnz)
        offsets[i + 1] = nnz
    return offsets, index[:nnz].copy(), dist[:nnz].copy()


@njit(cache=True)
def sort_row(key, index, lo, hi):
    """Insertion sort of ``key[lo:hi]`` (ties by ``index``), moving ``index`` along:
    neighbour rows are short, and the order must not depend on the grid."""
    for u in range(lo + 1, hi):
        kv, iv = key[u], index[u]
        w = u - 1
        while w >= lo and (key[w] > kv or (key[w] == kv and index[w] > iv)):
            key[w + 1] = key[w]
            index[w + 1] = index[w]
            w -= 1
        key[w + 1] = kv
        index[w + 1] = iv


@njit(cache=True)
def _grow_int(a, cap):
    out = np.empty(cap, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def _grow_float(a, cap):
    out = np.empty(cap, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out
