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

MAX_CELLS_PER_POINT = 16  # coarsen the grid if a sparse cloud would need more cells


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
    # The count is taken in floating point: a tiny cell (a body radius of 1e-100)
    # would overflow int64 and wrap to a negative grid size.
    while True:
        cells = 1.0
        for a in range(d):
            cells *= np.floor((points[:, a].max() - origin[a]) / cell) + 1.0
        if cells <= MAX_CELLS_PER_POINT * n + 8:
            break
        cell *= 2.0
    total = 1
    for a in range(d):
        shape[a] = int((points[:, a].max() - origin[a]) / cell) + 1
        total *= shape[a]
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


@njit(cache=True, inline="always")
def _axis(a, i, axis, fallback):
    """a[i, axis], or ``fallback`` for the axes a lower-dimensional array lacks."""
    return a[i, axis] if axis < a.shape[1] else fallback


@njit(cache=True)
def _scan(queries, points, r2, origin, cell, shape, start, order, offsets, index, dist, fill):
    """One pass over the 3^d cell blocks: counts the pairs (``fill=False``; fills
    ``offsets``) or writes the sorted rows (``fill=True``).  Coordinates are
    scalars padded to three axes, so the loops are the same for d = 1, 2, 3."""
    nq = queries.shape[0]
    d = queries.shape[1]
    s0 = shape[0]
    s1 = shape[1] if d > 1 else 1
    s2 = shape[2] if d > 2 else 1
    o0 = origin[0]
    o1 = origin[1] if d > 1 else 0.0
    o2 = origin[2] if d > 2 else 0.0
    nnz = 0
    for i in range(nq):
        row_start = nnz
        q0 = queries[i, 0]
        q1 = _axis(queries, i, 1, 0.0)
        q2 = _axis(queries, i, 2, 0.0)
        c0 = int(np.floor((q0 - o0) / cell))
        c1 = int(np.floor((q1 - o1) / cell))
        c2 = int(np.floor((q2 - o2) / cell))
        for a in range(max(c0 - 1, 0), min(c0 + 1, s0 - 1) + 1):
            for b in range(max(c1 - 1, 0), min(c1 + 1, s1 - 1) + 1):
                for e in range(max(c2 - 1, 0), min(c2 + 1, s2 - 1) + 1):
                    k = (a * s1 + b) * s2 + e
                    for s in range(start[k], start[k + 1]):
                        j = order[s]
                        dx = points[j, 0] - q0
                        dy = _axis(points, j, 1, 0.0) - q1
                        dz = _axis(points, j, 2, 0.0) - q2
                        acc = dx * dx + dy * dy + dz * dz
                        if acc <= r2:
                            if fill:
                                index[nnz] = j
                                dist[nnz] = np.sqrt(acc)
                            nnz += 1
        if fill:
            if nnz - row_start > 1:
                sort_row(dist, index, row_start, nnz)
        else:
            offsets[i + 1] = nnz


@njit(cache=True)
def neighbours_within(queries, points, radius, cell):
    """All pairs (i, j) with ``||queries[i] - points[j]|| <= radius`` as CSR arrays
    (offsets (nq + 1,), index (nnz,), dist (nnz,)), each row sorted by (distance, j).
    d <= 3.  Two passes (count, then fill): no array grows inside the loop."""
    nq, d = queries.shape
    if d > 3:
        raise ValueError("neighbours_within: at most 3 dimensions")
    origin, cell, shape, start, order = build_grid(points, max(cell, radius))
    offsets = np.zeros(nq + 1, dtype=np.int64)
    if points.shape[0] == 0:
        return offsets, np.zeros(0, dtype=np.int64), np.zeros(0)
    r2 = radius * radius
    index = np.empty(0, dtype=np.int64)
    dist = np.empty(0)
    _scan(queries, points, r2, origin, cell, shape, start, order, offsets, index, dist, False)
    index = np.empty(offsets[nq], dtype=np.int64)
    dist = np.empty(offsets[nq])
    _scan(queries, points, r2, origin, cell, shape, start, order, offsets, index, dist, True)
    return offsets, index, dist


def pairs_within(queries, points, radius, unique=False):
    """The pairs of :func:`neighbours_within` as flat arrays ``(rows, index, dist)``;
    ``unique=True`` (``points`` are the ``queries``) keeps each unordered pair once
    (``index > row``)."""
    offsets, index, dist = neighbours_within(queries, points, radius, radius)
    rows = np.repeat(np.arange(queries.shape[0]), np.diff(offsets))
    if unique:
        keep = index > rows
        rows, index, dist = rows[keep], index[keep], dist[keep]
    return rows, index, dist


@njit(cache=True, inline="always")  # called once per row: a call would cost more than a short sort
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


def ball_overlaps(centres, radii, other=None, other_radii=None):
    """Index pairs ``(k, l)`` whose balls ``B(centres[k], radii[k])`` and
    ``B(other[l], other_radii[l])`` intersect (``dist <= r_k + r_l``), in
    lexicographic order, found through the grid: O(n x neighbours) time and
    memory. Without ``other`` the pairs of ``centres`` with itself, ``k < l``."""
    same = other is None
    other, other_radii = (centres, radii) if same else (other, other_radii)
    if centres.shape[0] == 0 or other.shape[0] == 0 or (same and centres.shape[0] < 2):
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    reach = float(radii.max()) + float(other_radii.max())
    # a hair wider than the largest contact distance: the test below is the exact one
    rows, index, dist = pairs_within(np.ascontiguousarray(centres, dtype=np.float64),
                                     np.ascontiguousarray(other, dtype=np.float64),
                                     reach * (1.0 + 1e-9) + 1e-300, unique=same)
    hit = dist <= radii[rows] + other_radii[index]
    rows, index = rows[hit], index[hit]
    order = np.lexsort((index, rows))
    return rows[order], index[order]


def nearest_distances(points):
    """Distance from every point to its nearest other point (``inf`` for a lone
    point), through the grid: the search radius starts at the mean spacing of the
    points' box and doubles for the points still without a neighbour."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    n, d = points.shape
    out = np.full(n, np.inf)
    if n < 2:
        return out
    span = float(np.max(points.max(axis=0) - points.min(axis=0)))
    if span == 0.0:  # every point in one place
        out[:] = 0.0
        return out
    radius = span / n ** (1.0 / d)
    todo = np.arange(n)
    while todo.size:
        offsets, _, dist = neighbours_within(points[todo], points, radius, radius)
        found = np.diff(offsets) >= 2   # the row holds the point itself
        out[todo[found]] = dist[offsets[:-1][found] + 1]
        todo = todo[~found]
        radius *= 2.0
    return out


@njit(cache=True)
def throw_darts(darts, pts, count, want, min_sep, lo, cell, shape, head, nxt):
    """Rejection sampling of points at least ``min_sep`` apart, in place: each dart
    of ``darts (k, d)`` (in order) is kept, as row ``count`` of ``pts``, when no
    kept point lies within ``min_sep`` (``||p - q||^2 <= min_sep^2`` rejects),
    until ``want`` points are kept. The kept points are on a grid of cells of
    side ``cell >= min_sep`` from ``lo`` with ``shape`` cells per axis (``head``:
    the last point of each cell, ``nxt``: the point before it in its cell, -1
    ends a list). Returns the new count. The test is that of
    :func:`neighbours_within` for one query, so a layout is the same as by
    querying the kept points one dart at a time."""
    d = darts.shape[1]
    r2 = min_sep * min_sep
    s0 = shape[0]
    s1 = shape[1] if d > 1 else 1
    s2 = shape[2] if d > 2 else 1
    for t in range(darts.shape[0]):
        if count == want:
            break
        q0 = darts[t, 0]
        q1 = _axis(darts, t, 1, 0.0)
        q2 = _axis(darts, t, 2, 0.0)
        c0 = min(max(int(np.floor((q0 - lo[0]) / cell)), 0), s0 - 1)
        c1 = min(max(int(np.floor((q1 - (lo[1] if d > 1 else 0.0)) / cell)), 0), s1 - 1)
        c2 = min(max(int(np.floor((q2 - (lo[2] if d > 2 else 0.0)) / cell)), 0), s2 - 1)
        free = True
        for a in range(max(c0 - 1, 0), min(c0 + 1, s0 - 1) + 1):
            for b in range(max(c1 - 1, 0), min(c1 + 1, s1 - 1) + 1):
                for e in range(max(c2 - 1, 0), min(c2 + 1, s2 - 1) + 1):
                    j = head[(a * s1 + b) * s2 + e]
                    while j >= 0:
                        dx = pts[j, 0] - q0
                        dy = _axis(pts, j, 1, 0.0) - q1
                        dz = _axis(pts, j, 2, 0.0) - q2
                        if dx * dx + dy * dy + dz * dz <= r2:
                            free = False
                            break
                        j = nxt[j]
                    if not free:
                        break
                if not free:
                    break
            if not free:
                break
        if free:
            for a in range(d):
                pts[count, a] = darts[t, a]
            k = (c0 * s1 + c1) * s2 + c2
            nxt[count] = head[k]
            head[k] = count
            count += 1
    return count


class DartBoard:
    """The state of :func:`throw_darts` for ``want`` points ``min_sep`` apart in the
    box ``[lo, hi]`` (cells coarsened so that there are at most about
    ``MAX_CELLS_PER_POINT * want`` of them: memory O(n))."""

    def __init__(self, want: int, dim: int, lo, hi, min_sep: float):
        self.want, self.min_sep = int(want), float(min_sep)
        self.lo = np.asarray(lo, dtype=np.float64) * np.ones(dim)
        span = np.asarray(hi, dtype=np.float64) * np.ones(dim) - self.lo
        cell = max(self.min_sep, 1e-300)
        while np.prod(np.floor(span / cell) + 1.0) > MAX_CELLS_PER_POINT * self.want + 8:
            cell *= 2.0
        self.cell = cell
        self.shape = (np.floor(span / cell) + 1.0).astype(np.int64)
        self.head = np.full(int(np.prod(self.shape)), -1, dtype=np.int64)
        self.nxt = np.full(self.want, -1, dtype=np.int64)
        self.pts = np.empty((self.want, dim))
        self.count = 0

    def throw(self, darts) -> int:
        """Keep the darts (in order) that are ``min_sep`` clear of every kept point;
        returns how many points are kept."""
        self.count = throw_darts(np.ascontiguousarray(darts, dtype=np.float64), self.pts, self.count,
                                 self.want, self.min_sep, self.lo, self.cell, self.shape, self.head,
                                 self.nxt)
        return self.count


@njit(cache=True)
def pair_up(order, offsets, index, partner):
    """Greedy matching on CSR neighbour rows, in place: in ``order``, an agent
    without a partner takes the first agent of its row (nearest first) that has
    none either (``partner`` is -1 for the unmatched)."""
    for i in order:
        if partner[i] >= 0:
            continue
        for s in range(offsets[i], offsets[i + 1]):
            j = index[s]
            if j != i and partner[j] < 0:
                partner[i] = j
                partner[j] = i
                break
