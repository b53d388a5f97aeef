"""Slow, readable per-agent reference of the tube synthesis (test oracle).

Plain loops in the paper's notation (agent k, obstacle j, neighbour l), no
numpy broadcasting tricks.  It implements exactly the same mathematics and
the same decisions of docs/decisions.md as ``tubes.py`` (which must agree with it to
1e-9) and is meant as the oracle for later accelerated kernels.  Never use
it on a hot path.
"""
from __future__ import annotations

import math

import numpy as np

from .tubes import SLIDE_TOL, Obstacles, StepReport, TubeParams

__all__ = ["shares_reference", "radii_reference", "repulsion_reference",
           "step_reference", "tangential_reference"]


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
            # slide towards the goal (tubes.obstacle_slide_sign)
            to_goal = params.target[k] - c_k
            scale = _norm(np.array(v)) * _norm(to_goal)
            cos = sum(v[i] * to_goal[i] for i in range(dim)) / scale if scale > 0 else 0.0
            sense = min(max(1.0 + (cos + SLIDE_TOL) / SLIDE_TOL, -1.0), 1.0)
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
    if t >= params.t_c[k]:
        return np.array(c_k, dtype=float)
    ratio = min(max((params.t_c[k] - t - h) / (params.t_c[k] - t), 0.0), 1.0)
    factor = ratio ** (params.h1[k] * params.t_c[k])
    return params.target[k] + (c_k - params.target[k]) * factor


def _allowance(gap, fraction, h, brake):
    """Largest approach a sub-step may make toward a margin (docs/decisions.md #3)."""
    allow = fraction * max(gap, 0.0)
    if math.isfinite(brake):
        allow = min(allow, h * math.sqrt(2.0 * brake * fraction * max(gap, 0.0)))
    return allow


def _follow_caps(delta, velocity, to_goal, h, a_cap, v_cap):
    """Goal braking, acceleration and speed caps of one sub-step (decision 9)."""
    delta = np.array(delta, dtype=float)
    limited = False
    d = _norm(to_goal)
    if math.isfinite(a_cap) and d > 0.0:
        along = float(np.dot(delta, to_goal)) / d
        allow = h * math.sqrt(2.0 * a_cap * d)
        if along > allow:
            delta = delta - (along - allow) / d * np.asarray(to_goal, float)
            limited = True
    if math.isfinite(a_cap):
        dv = delta / h - velocity
        if _norm(dv) > a_cap * h:
            delta = (velocity + dv * (a_cap * h / _norm(dv))) * h
            limited = True
    if math.isfinite(v_cap) and _norm(delta) > v_cap * h:
        delta = delta * (v_cap * h / _norm(delta))
        limited = True
    return delta, limited


def _project(delta, rows, passes=3):
    """Remove the excess closing component toward each margin, then scale (decision 3).
    rows: (unit u, allowance) pairs."""
    delta = np.array(delta, dtype=float)
    changed = False
    for _ in range(passes):
        moved = False
        for u, allow in rows:
            approach = -float(np.dot(u, delta))
            if approach > allow:
                delta = delta + (approach - allow) * np.asarray(u)
                moved = True
        if not moved:
            break
        changed = True
    slack = 1e-9 * _norm(delta)      # rounding of a removed excess is no excess
    scale = 1.0
    for u, allow in rows:
        approach = -float(np.dot(u, delta))
        if approach > allow + slack:
            scale = min(scale, allow / approach)
    if scale < 1.0:
        delta = delta * scale
        changed = True
    return delta, changed


def _accel_within_limiter(delta, rows, velocity, h, a_cap, passes=3):
    """Acceleration cap and limiter alternated, the limiter last (decision 9)."""
    if not math.isfinite(a_cap):
        return delta
    for _ in range(passes):
        dv = delta / h - velocity
        if _norm(dv) <= a_cap * h * (1.0 + 1e-9):
            break
        delta = (velocity + dv * (a_cap * h / _norm(dv))) * h
        delta, _ = _project(delta, rows)
    return delta


def step_reference(centres, t, dt, params: TubeParams, obstacles: Obstacles, substeps=1,
                   velocities=None):
    """Same contract as ``tubes.step_tubes``, agent by agent."""
    n = params.n
    centres = np.array(centres, dtype=float)
    velocities = np.zeros_like(centres) if velocities is None else np.array(velocities, float)
    h = dt / substeps
    theta = params.gap_fraction
    capped = np.zeros(n, dtype=bool)
    violations = 0
    min_obs_gap = math.inf
    min_agent_gap = math.inf
    for i in range(substeps):
        t_i = t + i * h
        repulsion = repulsion_reference(centres, t_i, params, obstacles)
        new = centres.copy()
        for k in range(n):
            c_k = centres[k]
            push = repulsion[k]
            if _norm(push) > params.max_avoid_speed[k]:      # TubeParams.max_avoid_speed
                push = push * (params.max_avoid_speed[k] / _norm(push))
            if t_i >= params.t_c[k]:
                # after t_c: back onto eta, still yielding to pushes (docs/decisions.md #11)
                delta = params.target[k] - c_k + h * push
            else:
                # repulsion first, then the exact goal flow (lands on eta at t_c)
                delta = _goal_reference(c_k + h * push, t_i, h, k, params) - c_k
            delta, limited = _follow_caps(delta, velocities[k], params.target[k] - c_k, h,
                                          params.max_accel[k], params.max_speed[k])
            if _norm(delta) > params.max_step[k]:
                delta = delta * (params.max_step[k] / _norm(delta))
                limited = True
            brake = params.max_accel[k]
            rows = []
            for j in range(obstacles.slots):
                if not obstacles.mask[k, j]:
                    continue
                diff = c_k - obstacles.positions[k, j]
                gap = _norm(diff) - (obstacles.radii[k, j] + params.r_min[k])
                if gap <= 0.0:
                    violations += 1
                min_obs_gap = min(min_obs_gap, gap)
                rows.append((_unit(diff), _allowance(gap, theta, h, brake)))
            for l in range(n):
                if l == k:
                    continue
                diff = c_k - centres[l]
                gap = _norm(diff) - (params.r_min[k] + params.r_min[l])
                if l > k:
                    if gap <= 0.0:
                        violations += 1
                    min_agent_gap = min(min_agent_gap, gap)
                rows.append((_unit(diff), _allowance(gap, 0.5 * theta, h, brake)))
            delta, projected = _project(delta, rows)
            if projected:
                delta = _accel_within_limiter(delta, rows, velocities[k], h, brake)
            if limited or projected:
                capped[k] = True
            velocities[k] = delta / h
            new[k] = c_k + delta
        centres = new
    return centres, StepReport(capped, violations, min_obs_gap, min_agent_gap, velocities)
