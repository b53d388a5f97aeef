"""The tube's velocity filter problem: the point of a ball closest to a desired velocity
that satisfies a list of half-spaces, in 2D or 3D (padded to 3 components).

    minimise ||v - v_d||   s.t.   n_i . v >= b_i  (i < m, |n_i| = 1),   ||v - o|| <= R

Rows ``i < hard`` are hard; when no point satisfies every row, the hard rows and the
ball are kept and the largest violation max_i (b_i - n_i . v) of the other rows is
minimised instead. Seidel's incremental algorithm (each row, when the optimum so far
violates it, moves the optimum onto its boundary: a problem one dimension lower over
the rows before it), the method of the RVO2 and RVO2-3D libraries for ORCA
(van den Berg et al. 2011), written here for the n . v >= b form; exact up to
rounding, O(m) rows per call in the usual case, no allocation.

In 2D the rows have n_z = 0 and v_d, o have z = 0: every intermediate point keeps
z = 0 except the minimax fallback along a vertical line, whose z is dropped at the
end (the rows do not see z, and dropping it only brings the point into the ball).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import _JIT

LP_EPS = 1e-12           # |cross|^2 and denominators below this count as parallel
LP_FEASIBLE, LP_SOFT, LP_HARD = 0, 1, 2   # status of filter_velocity


@njit(**_JIT)
def _violates(rows, i, vx, vy, vz, slack):
    return rows[i, 0] * vx + rows[i, 1] * vy + rows[i, 2] * vz < rows[i, 3] - slack


@njit(**_JIT)
def _lp_line(rows, upto, px, py, pz, ux, uy, uz, R, dx, dy, dz, direction):
    """Optimum on the line p + t u (|u| = 1) inside the ball |v| <= R and the rows
    before ``upto``: closest to d, or (``direction``) furthest along d.
    Returns (ok, x, y, z)."""
    dot = px * ux + py * uy + pz * uz
    disc = dot * dot + R * R - (px * px + py * py + pz * pz)
    if disc < 0.0:
        return False, 0.0, 0.0, 0.0
    root = math.sqrt(disc)
    lo = -dot - root
    hi = -dot + root
    for i in range(upto):
        nx, ny, nz, b = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3]
        num = b - (nx * px + ny * py + nz * pz)
        den = nx * ux + ny * uy + nz * uz
        if den * den <= LP_EPS:
            if num > 1e-12:
                return False, 0.0, 0.0, 0.0
            continue
        t = num / den
        if den > 0.0:
            if t > lo:
                lo = t
        elif t < hi:
            hi = t
        if lo > hi:
            return False, 0.0, 0.0, 0.0
    if direction:
        t = hi if dx * ux + dy * uy + dz * uz > 0.0 else lo
    else:
        t = ux * (dx - px) + uy * (dy - py) + uz * (dz - pz)
        if t < lo:
            t = lo
        elif t > hi:
            t = hi
    return True, px + t * ux, py + t * uy, pz + t * uz


@njit(**_JIT)
def _lp_plane(rows, k, R, dx, dy, dz, direction, vx, vy, vz):
    """Optimum on the boundary plane of row k inside the ball and the rows before k,
    starting from (vx, vy, vz). Returns (ok, x, y, z)."""
    nx, ny, nz, b = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3]
    if b * b > R * R:
        return False, vx, vy, vz
    plane_r2 = R * R - b * b
    cx, cy, cz = b * nx, b * ny, b * nz                  # the plane's point nearest 0
    if direction:
        along = dx * nx + dy * ny + dz * nz
        qx, qy, qz = dx - along * nx, dy - along * ny, dz - along * nz
        q2 = qx * qx + qy * qy + qz * qz
        if q2 <= LP_EPS:
            vx, vy, vz = cx, cy, cz
        else:
            f = math.sqrt(plane_r2 / q2)
            vx, vy, vz = cx + f * qx, cy + f * qy, cz + f * qz
    else:
        off = b - (dx * nx + dy * ny + dz * nz)
        vx, vy, vz = dx + off * nx, dy + off * ny, dz + off * nz
        if vx * vx + vy * vy + vz * vz > R * R:
            qx, qy, qz = vx - cx, vy - cy, vz - cz
            q2 = qx * qx + qy * qy + qz * qz
            f = math.sqrt(plane_r2 / q2) if q2 > 0.0 else 0.0
            vx, vy, vz = cx + f * qx, cy + f * qy, cz + f * qz
    for i in range(k):
        if not _violates(rows, i, vx, vy, vz, 1e-12):
            continue
        mx, my, mz = rows[i, 0], rows[i, 1], rows[i, 2]
        # the line where the planes of rows i and k meet
        ux = my * nz - mz * ny
        uy = mz * nx - mx * nz
        uz = mx * ny - my * nx
        u2 = ux * ux + uy * uy + uz * uz
        if u2 <= LP_EPS:
            return False, vx, vy, vz       # parallel, and row i rules out the whole plane
        inv = 1.0 / math.sqrt(u2)
        ux, uy, uz = ux * inv, uy * inv, uz * inv
        # in-plane direction perpendicular to the line: w = u x n_k
        wx = uy * nz - uz * ny
        wy = uz * nx - ux * nz
        wz = ux * ny - uy * nx
        s = (rows[i, 3] - (mx * cx + my * cy + mz * cz)) / (mx * wx + my * wy + mz * wz)
        ok, vx, vy, vz = _lp_line(rows, i, cx + s * wx, cy + s * wy, cz + s * wz, ux, uy, uz,
                                  R, dx, dy, dz, direction)
        if not ok:
            return False, vx, vy, vz
    return True, vx, vy, vz


@njit(**_JIT)
def _lp_all(rows, m, R, dx, dy, dz, direction):
    """Seidel over rows[:m]. Returns (first row that could not be met, or m; x, y, z)
    -- on failure the point meets the rows before it."""
    if direction:
        vx, vy, vz = dx * R, dy * R, dz * R
    else:
        d2 = dx * dx + dy * dy + dz * dz
        if d2 > R * R:
            f = R / math.sqrt(d2)
            vx, vy, vz = dx * f, dy * f, dz * f
        else:
            vx, vy, vz = dx, dy, dz
    for i in range(m):
        if _violates(rows, i, vx, vy, vz, 1e-12):
            ok, wx, wy, wz = _lp_plane(rows, i, R, dx, dy, dz, direction, vx, vy, vz)
            if not ok:
                return i, vx, vy, vz
            vx, vy, vz = wx, wy, wz
    return m, vx, vy, vz


@njit(**_JIT)
def _minimax(rows, m, hard, first, R, vx, vy, vz, work):
    """Minimise the largest violation of rows[hard:m] over the ball and rows[:hard]
    (RVO2's fallback), from a point meeting the hard rows and rows[hard:first].
    ``work`` holds at least m rows. Returns (x, y, z)."""
    worst = 0.0
    for i in range(first, m):
        viol = rows[i, 3] - (rows[i, 0] * vx + rows[i, 1] * vy + rows[i, 2] * vz)
        if viol <= worst:
            continue
        nx, ny, nz, b = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3]
        p = 0
        for j in range(hard):
            for col in range(4):
                work[p, col] = rows[j, col]
            p += 1
        for j in range(hard, i):
            mx, my, mz, c = rows[j, 0], rows[j, 1], rows[j, 2], rows[j, 3]
            ex, ey, ez = mx - nx, my - ny, mz - nz
            e = math.sqrt(ex * ex + ey * ey + ez * ez)
            if e <= 1e-9:
                continue                   # same direction: violations differ by a constant
            # violation of i >= violation of j:  (n_j - n_i) . v >= b_j - b_i
            work[p, 0] = ex / e
            work[p, 1] = ey / e
            work[p, 2] = ez / e
            work[p, 3] = (c - b) / e
            p += 1
        fail, wx, wy, wz = _lp_all(work, p, R, nx, ny, nz, True)
        if fail == p:
            vx, vy, vz = wx, wy, wz
        worst = rows[i, 3] - (rows[i, 0] * vx + rows[i, 1] * vy + rows[i, 2] * vz)
    return vx, vy, vz


@njit(**_JIT)
def filter_velocity(rows, m, hard, ox, oy, oz, R, dx, dy, dz, dim, work):
    """The point of the ball |v - o| <= R closest to d meeting rows[:m] (n . v >= b,
    unit n), rows[:hard] hard, rows[hard:m] relaxed by minimax when they cannot all
    be met (see the module docstring). ``rows`` is shifted in place to the ball's
    centre and back. ``work``: >= m rows of scratch.

    Returns (status, x, y, z): LP_FEASIBLE, LP_SOFT (soft rows relaxed) or LP_HARD
    (no point of the ball meets the hard rows; the point then meets as many of them,
    in order, as it can)."""
    for i in range(m):
        rows[i, 3] -= rows[i, 0] * ox + rows[i, 1] * oy + rows[i, 2] * oz
    fail, vx, vy, vz = _lp_all(rows, m, R, dx - ox, dy - oy, dz - oz, False)
    status = LP_FEASIBLE
    if fail < hard:
        status = LP_HARD
    elif fail < m:
        status = LP_SOFT
        vx, vy, vz = _minimax(rows, m, hard, fail, R, vx, vy, vz, work)
    for i in range(m):
        rows[i, 3] += rows[i, 0] * ox + rows[i, 1] * oy + rows[i, 2] * oz
    if dim == 2:
        vz = 0.0
    return status, vx + ox, vy + oy, vz + oz


@njit(**_JIT)
def filter_fallback(rows, m, ox, oy, oz, R, dx, dy, dz, dim, work):
    """The point of the ball |v - o| <= R whose largest violation of rows[:m] is least
    (for a tube no point of whose ball meets its hard rows). Returns (x, y, z)."""
    for i in range(m):
        rows[i, 3] -= rows[i, 0] * ox + rows[i, 1] * oy + rows[i, 2] * oz
    fail, vx, vy, vz = _lp_all(rows, m, R, dx - ox, dy - oy, dz - oz, False)
    if fail < m:
        vx, vy, vz = _minimax(rows, m, 0, fail, R, vx, vy, vz, work)
    for i in range(m):
        rows[i, 3] += rows[i, 0] * ox + rows[i, 1] * oy + rows[i, 2] * oz
    if dim == 2:
        vz = 0.0
    return vx + ox, vy + oy, vz + oz


def filter_velocity_array(rows, hard, centre, radius, desired, dim):
    """Python entry for tests: ``rows (m, 4)``; returns (status, v (3,))."""
    rows = np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, 4))
    work = np.empty((max(rows.shape[0], 1), 4))
    o = np.zeros(3)
    o[:len(centre)] = centre
    d = np.zeros(3)
    d[:len(desired)] = desired
    status, x, y, z = filter_velocity(rows, rows.shape[0], int(hard), o[0], o[1], o[2],
                                      float(radius), d[0], d[1], d[2], int(dim), work)
    return int(status), np.array([x, y, z])
