"""The env step as compiled passes over arrays (numba, cached on disk).

One env step of :class:`stt_env.env.NavEnv` is, in arrays ``(n, dim)``:

* :func:`move_2d` / :func:`move_3d`: one physics sub-step of the 2D world
  (circles; what pymunk computes for velocity-commanded bodies with no cached
  arbiters: ``p + (v + 0) h``, the contacts its collision handlers report, then
  the position projection of :func:`_separate_sweeps`) or the 3D
  point masses (``p + h v``, contacts detected, not resolved);
* :func:`advance`: the action clip and the nominal dynamics over the sub-steps
  (``f = 0``, ``g = I``, no disturbance: the common RL setting);
* :func:`post_step`: sensing (:func:`stt_env.sensing._sense`), the TRAS monitor
  (:class:`stt_env.monitor.TRASMonitor`), the reward terms and costs
  (:mod:`stt_env.rewards`), written into one ``(n, len(INFO_KEYS) - 1)`` matrix
  in the order of the info keys.

Every operation is the one the numpy reference performs, in the same order
(numpy's pairwise summation included, :func:`pairwise_sum`), so the fused step
is bit-identical to it; ``tests/test_fused.py`` checks that against the numpy
functions on random states, and the golden runs check whole episodes.

Contacts are appended to an ``(cap, 3)`` int64 buffer of ``(kind, i, j)`` rows
(``kind`` 0: agent pair ``i < j``, 1: agent ``i`` on obstacle ``j``, 2: agent ``i``
on a wall), grown by doubling when full (3D bodies may all overlap at once).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .sensing import _sense
from .spatial import neighbours_within

AGENT_PAIR, AGENT_OBSTACLE, AGENT_WALL = 0, 1, 2

# Columns of the per-step matrix written by post_step: the info keys but "t"
# (stt_env.env.INFO_KEYS), then the distance to the target.
C_COLLIDED, C_IN_TARGET, C_CLEAR_AA, C_CLEAR_AO, C_CLIPPED = 0, 1, 2, 3, 4
C_REWARD = 5  # reward terms: progress, reach, collision, late, proximity, obstacle_proximity, detour, urgency, team
C_COST = 14   # cost, cost_contact, cost_clearance, cost_late
N_INFO = 18
C_DIST, C_DISCOMFORT, C_OBSTACLE_DISCOMFORT, C_REWARD_SUM = 18, 19, 20, 21
N_COLUMNS = 22

# Scalars of post_step, in one float64 array.
P_T, P_DT, P_SENSING, P_CONTACT_RANGE, P_COMFORT, P_MARGIN = 0, 1, 2, 3, 4, 5
P_W_REWARD = 6   # 9 reward weights in stt_env.rewards.DEFAULT_REWARD_WEIGHTS order
P_W_COST = 15    # 3 cost weights: contact, clearance, late
N_PARAMS = 18


@njit(cache=True)
def _separate_sweeps(pos, obstacle_pos, pi, pj, contact, agent_pair, lo, hi, clip, sweeps, tol):
    """Gauss-Seidel position projection of :meth:`Pymunk2DWorld._separate`, in
    place: per sweep every pair ``(pi[k], pj[k])`` (an agent pair if
    ``agent_pair[k]``, else agent ``pi[k]`` and obstacle ``pj[k]``) is pushed
    apart to ``contact[k]``, then positions are clipped to ``[lo, hi]`` if
    ``clip``; stops when no correction exceeds ``tol``."""
    for _ in range(sweeps):
        worst = 0.0
        for k in range(pi.shape[0]):
            i, j = pi[k], pj[k]
            if agent_pair[k]:
                dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
            else:
                dx, dy = pos[i, 0] - obstacle_pos[j, 0], pos[i, 1] - obstacle_pos[j, 1]
            dist = math.hypot(dx, dy)
            overlap = contact[k] - dist
            if overlap <= tol:
                continue
            if dist > 1e-12:
                nx, ny = dx / dist, dy / dist
            else:
                nx, ny = 1.0, 0.0
            if agent_pair[k]:
                pos[i, 0] += 0.5 * overlap * nx
                pos[i, 1] += 0.5 * overlap * ny
                pos[j, 0] -= 0.5 * overlap * nx
                pos[j, 1] -= 0.5 * overlap * ny
            else:
                pos[i, 0] += overlap * nx
                pos[i, 1] += overlap * ny
            worst = max(worst, overlap)
        if clip:
            for i in range(pos.shape[0]):
                for a in range(2):
                    v = min(max(pos[i, a], lo[i, a]), hi[i, a])
                    worst = max(worst, abs(v - pos[i, a]))
                    pos[i, a] = v
        if worst <= tol:
            return


@njit(cache=True)
def _block_sum(a, lo, n):
    """numpy's pairwise_sum of at most 128 contiguous float64: sequential below 8,
    else 8 accumulators combined as a tree, then the rest."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` exactly as numpy sums a contiguous float64 array:
    halves (rounded down to a multiple of 8) summed recursively down to blocks of
    128 (:func:`_block_sum`). Evaluated with an explicit stack: numba's cache
    does not load a self-recursive function safely."""
    if n <= 128:
        return 0.0 + _block_sum(a, lo, n)   # numpy adds the reduction to its identity, 0.0
    node_lo = np.empty(64, np.int64)
    node_n = np.empty(64, np.int64)
    state = np.zeros(64, np.int64)
    vals = np.empty(64)
    top, vtop = 1, 0
    node_lo[0], node_n[0] = lo, n
    while top:
        k = top - 1
        m = node_n[k]
        if m <= 128:
            vals[vtop] = _block_sum(a, node_lo[k], m)
            vtop += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if state[k] == 0:       # left half first
            state[k] = 1
            node_lo[top], node_n[top], state[top] = node_lo[k], half, 0
            top += 1
        elif state[k] == 1:     # then the right half
            state[k] = 2
            node_lo[top], node_n[top], state[top] = node_lo[k] + half, m - half, 0
            top += 1
        else:                   # both done: left + right
            vals[vtop - 2] = vals[vtop - 2] + vals[vtop - 1]
            vtop -= 1
            top -= 1
    return 0.0 + vals[0]


@njit(cache=True)
def _push(buf, count, kind, i, j):
    """Append a contact row, doubling the buffer when it is full."""
    if count == buf.shape[0]:
        grown = np.empty((2 * buf.shape[0] + 16, 3), dtype=np.int64)
        grown[:count] = buf[:count]
        buf = grown
    buf[count, 0] = kind
    buf[count, 1] = i
    buf[count, 2] = j
    return buf, count + 1


@njit(cache=True, inline="always")
def _bb_overlap(ax, ay, ar, bl, bb, br, bt):
    """chipmunk's cpBBIntersects of a circle's box with the box (l, b, r, t)."""
    return bl <= ax + ar and ax - ar <= br and bb <= ay + ar and ay - ar <= bt


@njit(cache=True)
def move_2d(pos, vel, obstacle_pos, obstacle_vel, h, rho, obstacle_radius, walls, wall_radius,
            lo, hi, collided, buf, count):
    """One sub-step of the 2D world (:class:`stt_env.worlds.Compiled2DWorld`):
    returns ``(new positions, velocities made, buffer, count)`` and sets
    ``collided`` for every agent in contact. ``walls``: ``(k, 4)`` segments
    ``(ax, ay, bx, by)`` of radius ``wall_radius``; ``lo``/``hi`` ``(n, 2)``: where
    agent centres may be inside them (used only with walls)."""
    n = pos.shape[0]
    m = obstacle_pos.shape[0]
    new = np.empty_like(pos)
    out_vel = np.empty_like(pos)
    for i in range(n):
        for a in range(2):
            v = vel[i, a] + 0.0   # chipmunk: p += (v + v_bias) h; then v = v damping + 0 h
            out_vel[i, a] = v
            new[i, a] = pos[i, a] + v * h
    onew = np.empty_like(obstacle_pos)
    for j in range(m):
        for a in range(2):
            onew[j, a] = obstacle_pos[j, a] + (obstacle_vel[j, a] + 0.0) * h
    touched = False
    rho_max = rho.max() if n else 0.0
    # chipmunk's circle-circle test on pairs whose boxes overlap: dist^2 < (r1 + r2)^2
    if n > 1:
        offsets, index, _ = neighbours_within(new, new, 2.0 * rho_max, 2.0 * rho_max)
        for i in range(n):
            for s in range(offsets[i], offsets[i + 1]):
                j = index[s]
                if j <= i:
                    continue
                if not _bb_overlap(new[i, 0], new[i, 1], rho[i], new[j, 0] - rho[j], new[j, 1] - rho[j],
                                   new[j, 0] + rho[j], new[j, 1] + rho[j]):
                    continue
                mind = rho[i] + rho[j]
                dx = new[j, 0] - new[i, 0]
                dy = new[j, 1] - new[i, 1]
                if dx * dx + dy * dy < mind * mind:
                    buf, count = _push(buf, count, AGENT_PAIR, i, j)
                    collided[i] = True
                    collided[j] = True
                    touched = True
    if m:
        r_obs = obstacle_radius.max()
        offsets, index, _ = neighbours_within(new, onew, rho_max + r_obs, rho_max + r_obs)
        for i in range(n):
            for s in range(offsets[i], offsets[i + 1]):
                j = index[s]
                ro = obstacle_radius[j]
                if not _bb_overlap(new[i, 0], new[i, 1], rho[i], onew[j, 0] - ro, onew[j, 1] - ro,
                                   onew[j, 0] + ro, onew[j, 1] + ro):
                    continue
                mind = rho[i] + ro
                dx = onew[j, 0] - new[i, 0]
                dy = onew[j, 1] - new[i, 1]
                if dx * dx + dy * dy < mind * mind:
                    buf, count = _push(buf, count, AGENT_OBSTACLE, i, j)
                    collided[i] = True
                    touched = True
    for i in range(n):
        cx, cy = new[i, 0], new[i, 1]
        for k in range(walls.shape[0]):
            ax, ay, bx, by = walls[k, 0], walls[k, 1], walls[k, 2], walls[k, 3]
            if not _bb_overlap(cx, cy, rho[i], min(ax, bx) - wall_radius, min(ay, by) - wall_radius,
                               max(ax, bx) + wall_radius, max(ay, by) + wall_radius):
                continue
            # chipmunk's CircleToSegment: the closest point of the segment
            sx, sy = bx - ax, by - ay
            t = (sx * (cx - ax) + sy * (cy - ay)) / (sx * sx + sy * sy)
            t = min(max(t, 0.0), 1.0)
            qx, qy = ax + sx * t, ay + sy * t
            mind = rho[i] + wall_radius
            dx, dy = qx - cx, qy - cy
            if dx * dx + dy * dy < mind * mind:
                buf, count = _push(buf, count, AGENT_WALL, i, -1)
                collided[i] = True
                touched = True
    if touched:
        _separate(new, onew, rho, obstacle_radius, lo, hi, walls.shape[0] > 0)
        for i in range(n):
            for a in range(2):
                out_vel[i, a] = (new[i, a] - pos[i, a]) / h
    return new, out_vel, buf, count


@njit(cache=True)
def _separate(pos, obstacle_pos, rho, obstacle_radius, lo, hi, clip, sweeps=32, tol=1e-9, margin=0.25):
    """The pairs and sweeps of :meth:`stt_env.worlds.Pymunk2DWorld._separate`, in
    the same order (agent pairs by row, nearest first; then obstacles)."""
    n = pos.shape[0]
    m = obstacle_pos.shape[0]
    rho_max = rho.max() if n else 0.0
    total = 0
    if n > 1:
        a_off, a_idx, _ = neighbours_within(pos, pos, 2.0 * rho_max + margin, 2.0 * rho_max + margin)
        for i in range(n):
            for s in range(a_off[i], a_off[i + 1]):
                if a_idx[s] > i:
                    total += 1
    else:
        a_off, a_idx = np.zeros(1, np.int64), np.zeros(0, np.int64)
    if m:
        r_obs = obstacle_radius.max()
        o_off, o_idx, _ = neighbours_within(pos, obstacle_pos, rho_max + r_obs + margin, rho_max + r_obs + margin)
        total += o_off[n]
    else:
        o_off, o_idx = np.zeros(1, np.int64), np.zeros(0, np.int64)
    pi = np.empty(total, np.int64)
    pj = np.empty(total, np.int64)
    contact = np.empty(total)
    agent_pair = np.empty(total, np.bool_)
    k = 0
    if n > 1:
        for i in range(n):
            for s in range(a_off[i], a_off[i + 1]):
                j = a_idx[s]
                if j > i:
                    pi[k], pj[k], contact[k], agent_pair[k] = i, j, rho[i] + rho[j], True
                    k += 1
    if m:
        for i in range(n):
            for s in range(o_off[i], o_off[i + 1]):
                j = o_idx[s]
                pi[k], pj[k], contact[k], agent_pair[k] = i, j, rho[i] + obstacle_radius[j], False
                k += 1
    _separate_sweeps(pos, obstacle_pos, pi, pj, contact, agent_pair, lo, hi, clip, sweeps, tol)


@njit(cache=True)
def move_3d(pos, vel, obstacle_pos, obstacle_vel, h, rho, obstacle_radius, walls, lo, hi,
            collided, buf, count):
    """One sub-step of the point-mass world (:class:`stt_env.worlds.PointMass3DWorld`,
    any dim <= 3): ``p + h v``, clipped into the arena with ``walls``; contacts
    (``dist < rho_i + rho_j``) detected, not resolved."""
    n, d = pos.shape
    m = obstacle_pos.shape[0]
    new = np.empty_like(pos)
    for i in range(n):
        for a in range(d):
            new[i, a] = pos[i, a] + h * vel[i, a]
    if walls:
        for i in range(n):
            out = False
            for a in range(d):
                if new[i, a] < lo[i, a] or new[i, a] > hi[i, a]:
                    out = True
            if out:
                buf, count = _push(buf, count, AGENT_WALL, i, -1)
                collided[i] = True
                for a in range(d):
                    new[i, a] = min(max(new[i, a], lo[i, a]), hi[i, a])
    rho_max = rho.max() if n else 0.0
    if n > 1:
        offsets, index, dist = neighbours_within(new, new, 2.0 * rho_max, 2.0 * rho_max)
        for i in range(n):
            for s in range(offsets[i], offsets[i + 1]):
                j = index[s]
                if j > i and dist[s] < rho[i] + rho[j]:
                    buf, count = _push(buf, count, AGENT_PAIR, i, j)
                    collided[i] = True
                    collided[j] = True
    if m:
        r_obs = obstacle_radius.max()
        onew = np.empty_like(obstacle_pos)
        for j in range(m):
            for a in range(d):
                onew[j, a] = obstacle_pos[j, a] + h * obstacle_vel[j, a]
        offsets, index, dist = neighbours_within(new, onew, rho_max + r_obs, rho_max + r_obs)
        for i in range(n):
            for s in range(offsets[i], offsets[i + 1]):
                j = index[s]
                if dist[s] < rho[i] + obstacle_radius[j]:
                    buf, count = _push(buf, count, AGENT_OBSTACLE, i, j)
                    collided[i] = True
    out_vel = np.empty_like(pos)
    for i in range(n):
        for a in range(d):
            out_vel[i, a] = (new[i, a] - pos[i, a]) / h
    return new, out_vel, buf, count


@njit(cache=True)
def move(world, pos, vel, obstacle_pos, obstacle_vel, h, rho, obstacle_radius, walls, wall_radius,
         lo, hi, collided, buf, count):
    """One sub-step of the world of kind ``world`` (2: :func:`move_2d`, 3: :func:`move_3d`)."""
    if world == 2:
        return move_2d(pos, vel, obstacle_pos, obstacle_vel, h, rho, obstacle_radius, walls, wall_radius,
                       lo, hi, collided, buf, count)
    return move_3d(pos, vel, obstacle_pos, obstacle_vel, h, rho, obstacle_radius, walls.shape[0] > 0,
                   lo, hi, collided, buf, count)


@njit(cache=True)
def clip_actions(u, bound, out, clipped):
    """``np.clip(u, -bound, bound)`` per row into ``out``; ``clipped``: a coordinate
    was outside. Returns the first row that is not finite, or -1."""
    n, d = u.shape
    for i in range(n):
        c = False
        for a in range(d):
            v = u[i, a]
            if not math.isfinite(v):
                return i
            lo, hi = -bound[i], bound[i]
            if v < lo or v > hi:
                c = True
            # numpy's clip: min(max(v, lo), hi) with max(a, b) = a > b ? a : b
            v = v if v > lo else lo
            out[i, a] = v if v < hi else hi
        clipped[i] = c
    return -1


@njit(cache=True)
def advance(world, u, order, substeps, h, pos, x2, alive, obstacle_pos, obstacle_vel, rho,
            obstacle_radius, walls, wall_radius, lo, hi, collided, buf, count):
    """The sub-steps of a step under nominal dynamics without disturbance (the
    env's loop: order 1 moves at ``u``; order 2 integrates ``x2 += h u`` first;
    stopped agents do not move; contacts change the velocity state). The
    obstacles are at ``obstacle_pos[s]`` in sub-step ``s``. Returns
    ``(pos, x2, buf, count)``."""
    n, d = pos.shape
    all_alive = True
    for i in range(n):
        if not alive[i]:
            all_alive = False
    for s in range(substeps):
        if order == 1:
            vel = u.copy()
        else:
            x2 = x2 + h * u
            vel = x2
        if not all_alive:
            for i in range(n):
                if not alive[i]:
                    for a in range(d):
                        vel[i, a] = 0.0
        pos, moved, buf, count = move(world, pos, vel, obstacle_pos[s], obstacle_vel[s], h, rho,
                                      obstacle_radius, walls, wall_radius, lo, hi, collided, buf, count)
        if order == 1:
            x2 = moved
        else:
            x2 = x2 + (moved - vel)
    if not all_alive:
        for i in range(n):
            if not alive[i]:
                for a in range(d):
                    x2[i, a] = 0.0
    return pos, x2, buf, count


@njit(cache=True)
def post_step(params, K, M, token, pos, x2, prev_pos, prev_dist, entered, target, t_c, social, rho,
              target_radius, obstacle_pos, obstacle_vel, obstacle_radius, collided, clipped, obs, out,
              last_outside, ever_outside, min_aa, min_ao, contact_steps):
    """Sensing, monitor, rewards and costs of the state after a step, in place:
    ``obs (n, size)`` float32, ``out (n, N_COLUMNS)`` (the info columns, the
    distance to the target, the two discomforts and the reward), the monitor's
    arrays and ``entered``. Returns whether any agent is in contact."""
    n, d = pos.shape
    t, dt = params[P_T], params[P_DT]
    ttg = np.empty(n)
    for i in range(n):
        ttg[i] = t_c[i] - t
    clear_aa = np.empty(n)
    clear_ao = np.empty(n)
    disc = np.empty(n)
    odisc = np.empty(n)
    _sense(pos, x2, target, ttg, social, rho, obstacle_pos, obstacle_vel, obstacle_radius,
           params[P_SENSING], params[P_CONTACT_RANGE], params[P_COMFORT], K, M, token, obs,
           clear_aa, clear_ao, disc, odisc)
    gained = np.empty(n)
    any_contact = False
    for i in range(n):
        acc = 0.0
        for a in range(d):   # np.linalg.norm: sqrt of the squares summed left to right
            e = pos[i, a] - target[i, a]
            acc = e * e if a == 0 else acc + e * e
        dist = math.sqrt(acc)
        out[i, C_DIST] = dist
        gained[i] = prev_dist[i] - dist
        any_contact |= collided[i]
    total_gain = pairwise_sum(gained, 0, n)
    w = params[P_W_REWARD:P_W_REWARD + 9]
    wc = params[P_W_COST:P_W_COST + 3]
    others = n - 1
    for i in range(n):
        dist = out[i, C_DIST]
        inside = dist <= target_radius[i]
        first = inside and not entered[i]
        if inside:
            entered[i] = True
        hit = 1.0 if collided[i] else 0.0
        # monitor (TRASMonitor.record)
        if collided[i]:
            contact_steps[i] += 1
        if not inside:
            last_outside[i] = t
            if t >= t_c[i] - 1e-9:
                ever_outside[i] = True
        min_aa[i] = min_aa[i] if min_aa[i] < clear_aa[i] else clear_aa[i]
        min_ao[i] = min_ao[i] if min_ao[i] < clear_ao[i] else clear_ao[i]
        # rewards (rewards.reward_terms), summed in its order
        acc = 0.0
        for a in range(d):
            e = pos[i, a] - prev_pos[i, a]
            acc = e * e if a == 0 else acc + e * e
        travelled = math.sqrt(acc)
        g = gained[i]
        late = (not inside) and t >= t_c[i]
        progress = w[0] * g
        reach = w[1] * (1.0 if first else 0.0)
        collision = -w[2] * hit
        r_late = -w[3] * dt * (1.0 if late else 0.0)
        proximity = -w[4] * dt * disc[i]
        obstacle_prox = -w[5] * dt * odisc[i]
        urgency = -w[7] * dt * (1.0 - social[i]) * (0.0 if inside else 1.0)
        excess = travelled - g
        detour = -w[6] * (excess if excess > 0.0 else 0.0)
        team = w[8] * (total_gain - g) / others if others else 0.0
        out[i, C_REWARD_SUM] = ((((((((0.0 + progress) + reach) + collision) + r_late) + proximity)
                                  + obstacle_prox) + urgency) + detour) + team
        out[i, C_COLLIDED] = hit
        out[i, C_IN_TARGET] = 1.0 if inside else 0.0
        out[i, C_CLEAR_AA] = clear_aa[i]
        out[i, C_CLEAR_AO] = clear_ao[i]
        out[i, C_CLIPPED] = 1.0 if clipped[i] else 0.0
        out[i, C_REWARD + 0] = progress
        out[i, C_REWARD + 1] = reach
        out[i, C_REWARD + 2] = collision
        out[i, C_REWARD + 3] = r_late
        out[i, C_REWARD + 4] = proximity
        out[i, C_REWARD + 5] = obstacle_prox
        out[i, C_REWARD + 6] = detour
        out[i, C_REWARD + 7] = urgency
        out[i, C_REWARD + 8] = team
        # costs (rewards.cost_terms)
        clearance = clear_aa[i] if clear_aa[i] < clear_ao[i] else clear_ao[i]
        x = 1.0 - clearance / params[P_MARGIN]
        x = x if x > 0.0 else 0.0
        x = x if x < 1.0 else 1.0
        c_contact = wc[0] * hit
        c_clear = wc[1] * x
        c_late = wc[2] * (1.0 if (not inside) and t >= t_c[i] - 1e-9 else 0.0)
        out[i, C_COST] = ((0.0 + c_contact) + c_clear) + c_late
        out[i, C_COST + 1] = c_contact
        out[i, C_COST + 2] = c_clear
        out[i, C_COST + 3] = c_late
        out[i, C_DISCOMFORT] = disc[i]
        out[i, C_OBSTACLE_DISCOMFORT] = odisc[i]
    return any_contact


@njit(cache=True)
def batch_step(world, u, bound, order, substeps, h, steps, params, K, M, token, pos, x2, prev_pos, prev_dist,
               entered, alive, target, t_c, social, rho, target_radius, obstacle_sub, obstacle_vel_sub,
               obstacle_pos, obstacle_vel, obstacle_radius, walls, wall_radius, lo, hi, clipped_steps, obs,
               out, last_outside, ever_outside, min_aa, min_ao, contact_steps, buf, active):
    """One step of the E envs with ``active[e]`` of one scenario family
    (``(E, n, ...)`` arrays, static obstacles): every stepped env's actions are
    checked first (returns ``e * n + i`` of the first non-finite action, state
    untouched, or -1), then each runs :func:`advance` and :func:`post_step` as the
    single env does (the others keep their state; their rows of ``obs`` and
    ``out`` are not written)."""
    E, n, d = u.shape
    uc = np.empty_like(u)
    clipped = np.zeros((E, n), dtype=np.bool_)
    for e in range(E):
        if not active[e]:
            continue
        bad = clip_actions(u[e], bound[e], uc[e], clipped[e])
        if bad >= 0:
            return e * n + bad
    collided = np.zeros(n, dtype=np.bool_)
    for e in range(E):
        if not active[e]:
            continue
        for i in range(n):
            if not alive[e, i]:
                for a in range(d):
                    uc[e, i, a] = 0.0
                clipped[e, i] = False
            clipped_steps[e, i] += clipped[e, i]
            collided[i] = False
        new_pos, new_x2, buf, _ = advance(world, uc[e], order, substeps, h, pos[e], x2[e], alive[e],
                                          obstacle_sub[e], obstacle_vel_sub[e], rho[e], obstacle_radius[e],
                                          walls, wall_radius, lo[e], hi[e], collided, buf, 0)
        for i in range(n):
            for a in range(d):
                prev_pos[e, i, a] = pos[e, i, a]
                pos[e, i, a] = new_pos[i, a]
                x2[e, i, a] = new_x2[i, a]
        steps[e] += 1
        params[e, P_T] = steps[e] * params[e, P_DT]
        post_step(params[e], K, M, token, pos[e], x2[e], prev_pos[e], prev_dist[e], entered[e], target[e],
                  t_c[e], social[e], rho[e], target_radius[e], obstacle_pos[e], obstacle_vel[e],
                  obstacle_radius[e], collided, clipped[e], obs[e], out[e], last_outside[e], ever_outside[e],
                  min_aa[e], min_ao[e], contact_steps[e])
        for i in range(n):
            prev_dist[e, i] = out[e, i, C_DIST]
    return -1
