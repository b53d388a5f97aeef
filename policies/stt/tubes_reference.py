"""Slow, readable per-agent reference of the tube synthesis (test oracle).

Plain loops in the paper's notation (agent k, obstacle j, neighbour l), no
numpy broadcasting tricks, written from the paper and docs/decisions.md rather
than from the kernels: the shares (eq. SIF), the radii (eq. rad_sol), the
repulsion terms of eq. cen_dynamic and the step of a tube with nothing in reach
(goal flow, caps and the velocity filter's ball).  ``tubes.py`` and the kernels
must agree with it to 1e-9.  The step among neighbours and obstacles (the
velocity filter's rows) has no oracle: tests/test_stt_tubes.py checks what it
guarantees instead.  Never use it on a hot path.
"""
from __future__ import annotations

import math

import numpy as np

from .kernels.layout import SLIDE_BAND
from .tubes import SLIDE_TOL, Obstacles, TubeParams

__all__ = ["shares_reference", "radii_reference", "repulsion_reference",
           "lone_tube_step_reference", "tangential_reference"]


def _decay(t_c_k, t, b):
    """eq. SIF decay factor of agent k (b = 0: a step at t_c)."""
    if t <= t_c_k:
        return 1.0
    if b == 0.0:
        return 0.0
    return math.exp(-((t - t_c_k) / b) ** 2)


def _log_weight(s_k, t_c_k, t, b):
    if t <= t_c_k:
        return math.log(s_k)
    if b == 0.0:
        return -math.inf
    return math.log(s_k) - ((t - t_c_k) / b) ** 2


def shares_reference(social, t_c, t, b, literal=False):
    """phi^(k,l)(s, t) (eq. SIF; default normalised form docs/decisions.md #1)."""
    n = len(social)
    phi = np.zeros((n, n))
    for k in range(n):
        for l in range(n):
            if k == l:
                continue
            s_k, s_l = social[k], social[l]
            if literal:
                phi[k, l] = s_k / (s_k + s_l) * _decay(t_c[k], t, b[k])
                continue
            w_k = s_k * _decay(t_c[k], t, b[k])
            w_l = s_l * _decay(t_c[l], t, b[l])
            if w_k + w_l > 1e-300:
                phi[k, l] = w_k / (w_k + w_l)
                continue
            # both weights underflowed: the same ratio from their logarithms
            lw_k = _log_weight(s_k, t_c[k], t, b[k])
            lw_l = _log_weight(s_l, t_c[l], t, b[l])
            if lw_k == -math.inf and lw_l == -math.inf:
                phi[k, l] = s_k / (s_k + s_l)
            else:
                # w_k / (w_k + w_l) = 1 / (1 + exp(lw_l - lw_k))
                phi[k, l] = 0.5 * (1.0 + math.tanh(0.5 * (lw_k - lw_l)))
    return phi


def _norm(v):
    return math.sqrt(sum(x * x for x in v))


def _unit(v):
    length = _norm(v)
    if length > 0.0:
        return [x / length for x in v]
    return [1.0] + [0.0] * (len(v) - 1)


def tangential_reference(m):
    """docs/decisions.md #4: +90 deg rotation (2D); m x e_z, else m x e_x (3D); |v| = |m|."""
    if len(m) == 2:
        return [-m[1], m[0]]
    v = [m[1], -m[0], 0.0]                       # m x e_z
    if _norm(v) <= 1e-9 * _norm(m):
        v = [0.0, m[2], -m[1]]                   # m x e_x
    length = _norm(v)
    if length == 0.0:
        return [0.0, 0.0, 0.0]
    return [x * _norm(m) / length for x in v]


def radii_reference(centres, t, params: TubeParams, obstacles: Obstacles):
    """r^(k)(t) by eq. rad_sol, neighbour by neighbour."""
    n = params.n
    phi = shares_reference(params.social, params.t_c, t, params.b, params.literal_sif)
    radii = np.zeros(n)
    for k in range(n):
        c_k = centres[k]
        nu = params.nu[k]
        exponents = [-nu * params.r_max[k]]
        for j in range(obstacles.slots):                       # N_o^(k), eq. neighborhood
            if not obstacles.mask[k, j]:
                continue
            d_j = _norm(c_k - obstacles.positions[k, j]) - obstacles.radii[k, j]   # d'_j
            if d_j <= params.r_max[k]:
                exponents.append(-nu * d_j)
        for l in range(n):                                     # N_a^(k)
            if l == k:
                continue
            D = _norm(c_k - centres[l])
            r_max_kl = params.r_max[k] + params.r_max[l]
            r_min_kl = params.r_min[k] + params.r_min[l]
            if D > r_max_kl:
                continue
            lam = (D - r_min_kl) / (r_max_kl - r_min_kl)
            W = ((1 - lam) * (1 - phi[k, l])
                 + lam * (params.r_max[k] - params.r_min[k]) / (r_max_kl - r_min_kl))
            exponents.append(-nu * (params.r_min[k] + (D - r_min_kl) * W))   # d'^(k,l)
        top = max(exponents)
        r = -(top + math.log(sum(math.exp(e - top) for e in exponents))) / nu
        radii[k] = max(r, params.gap_floor[k])
    return radii


def repulsion_reference(centres, t, params: TubeParams, obstacles: Obstacles):
    """Obstacle + agent terms of eq. cen_dynamic for every agent (n, d)."""
    n, dim = params.n, params.dim
    phi = shares_reference(params.social, params.t_c, t, params.b, params.literal_sif)
    out = np.zeros((n, dim))
    for k in range(n):
        c_k = centres[k]
        floor = params.gap_floor[k]
        normal = [0.0] * dim
        slide = [0.0] * dim
        for j in range(obstacles.slots):
            if not obstacles.mask[k, j]:
                continue
            o_j, r_o = obstacles.positions[k, j], obstacles.radii[k, j]
            dist = _norm(c_k - o_j)
            if dist - r_o > params.r_max[k]:
                continue
            alpha = 1.0 / max(dist - r_o, floor) - 1.0 / params.r_max[k]
            gap = max(dist - (r_o + params.r_min[k]), floor)
            u = _unit(c_k - o_j)
            m = [x * max(dist, floor) / gap**3 for x in u]                      # eq. m_obs
            v = tangential_reference(m)
            # slide towards the goal (docs/decisions.md #4): +1, turning to -1 over a
            # cosine band SLIDE_BAND once the goal lies behind (cosine below -SLIDE_TOL)
            to_goal = params.target[k] - c_k
            scale = _norm(np.array(v)) * _norm(to_goal)
            cos = sum(v[i] * to_goal[i] for i in range(dim)) / scale if scale > 0 else 0.0
            sense = min(max(1.0 + 2.0 * (cos + SLIDE_TOL) / SLIDE_BAND, -1.0), 1.0)
            v = [sense * x for x in v]
            for i in range(dim):
                normal[i] += params.h2[k] * m[i] * alpha
                slide[i] += params.h3[k] * v[i] * alpha
        for l in range(n):
            if l == k:
                continue
            D = _norm(c_k - centres[l])
            r_max_kl = params.r_max[k] + params.r_max[l]
            if D > r_max_kl:
                continue
            beta = 1.0 / max(D, floor) - 1.0 / r_max_kl                          # eq. switch_agent
            gap = max(D - (params.r_min[k] + params.r_min[l]), floor)
            u = _unit(c_k - centres[l])
            m = [x * max(D, floor) / gap**3 for x in u]                          # eq. m_agent
            v = tangential_reference(m)
            share = phi[k, l]
            if params.hold_after_arrival and t >= params.t_c[k]:
                share = 0.0                      # arrived tube holds eta (TubeParams)
            for i in range(dim):
                normal[i] += params.hhat2[k] * m[i] * beta * share
                slide[i] += params.hhat3[k] * v[i] * beta * share
        out[k] = [a + b for a, b in zip(normal, slide)]
    return out


def _goal_reference(c_k, t, h, k, params):
    """c_k carried by the exact flow of eq. goal over [t, t + h] (docs/decisions.md #2)."""
    if t >= params.t_c[k]:
        return np.array(c_k, dtype=float)
    ratio = min(max((params.t_c[k] - t - h) / (params.t_c[k] - t), 0.0), 1.0)
    factor = ratio ** (params.h1[k] * params.t_c[k])
    return params.target[k] + (c_k - params.target[k]) * factor


def _ball_point(d, centre, radius):
    """The point of the ball |x - centre| <= radius nearest d."""
    off = d - centre
    dist = _norm(off)
    return np.array(d, dtype=float) if dist <= radius else centre + off * (radius / dist)


def _ball_and_cut_point(d, centre, radius, u, cap):
    """The point of the ball nearest d with u . x <= cap (|u| = 1); None if there is none."""
    lift = float(np.dot(u, centre)) - cap        # how far the ball's centre lies past the cut
    if lift > radius:
        return None
    x = _ball_point(d, centre, radius)
    if float(np.dot(u, x)) <= cap:
        return x
    # the cut binds: the nearest point of the disc where its plane meets the ball
    on_plane = d - (float(np.dot(u, d)) - cap) * u
    return _ball_point(on_plane, centre - lift * u, math.sqrt(radius * radius - lift * lift))


def lone_tube_step_reference(centre, velocity, t, dt, k, params: TubeParams, substeps=1):
    """Tube k's step when nothing is in reach (no neighbour, no obstacle row can bind),
    by the rules of docs/decisions.md #2, #9, #11, #15; per sub-step of length h:

    1. the flow: before t_c the exact goal flow of eq. goal, (eta - c)(1 - factor),
       after t_c the way back onto eta, eta - c; at most v h long (v the speed cap,
       else max_avoid_speed);
    2. order 2 (finite acceleration cap a): its component toward eta at most
       h sqrt(2 a |eta - c|) (it brakes onto eta);
    3. the velocity filter's ball: order 1 the point of |Delta| <= min(max_step, v h)
       nearest the flow; order 2 that of |Delta - u h| <= a h^2 (u the last
       velocity), then, while |Delta| exceeds min(max_step, v h) (twice at most),
       the nearest point of the ball with Delta . e <= min(max_step, v h), e the
       direction of the last result (none if the ball lies beyond that cut).

    Returns (centre, velocity, capped): capped when step 2 or 3 changed the flow."""
    c = np.array(centre, dtype=float)
    u = np.array(velocity, dtype=float)
    h = dt / substeps
    a, v_cap = params.max_accel[k], params.max_speed[k]
    step = min(params.max_step[k], v_cap * h)
    goal_cap = h * (v_cap if math.isfinite(v_cap) else params.max_avoid_speed[k])
    capped = False
    for i in range(substeps):
        t_i = t + i * h
        to_goal = params.target[k] - c
        if t_i >= params.t_c[k]:
            flow = to_goal.copy()
        else:
            flow = _goal_reference(c, t_i, h, k, params) - c
        if _norm(flow) > goal_cap:
            flow = flow * (goal_cap / _norm(flow))
        d = _norm(to_goal)
        if math.isfinite(a) and d > 0.0:
            along = float(np.dot(flow, to_goal)) / d
            allow = h * math.sqrt(2.0 * a * d)
            if along > allow:
                flow = flow - (along - allow) / d * to_goal
                capped = True
        if math.isfinite(a):
            delta = _ball_point(flow, u * h, a * h * h)
            for _ in range(2):
                if _norm(delta) <= step * (1.0 + 1e-9):
                    break
                cut = _ball_and_cut_point(flow, u * h, a * h * h, delta / _norm(delta), step)
                if cut is None:
                    break
                delta = cut
        else:
            delta = _ball_point(flow, np.zeros_like(flow), step)
        if np.abs(delta - flow).sum() > 1e-12 * (1.0 + np.abs(flow).sum()):
            capped = True
        u = delta / h
        c = c + delta
    return c, u, capped
