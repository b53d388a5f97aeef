"""Kernels behind the public array functions of tubes.py / control.py (tests and the oracles compare through them)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import INF, P_FLOOR, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_NU, P_RMAX, P_RMIN, P_TC, _JIT
from .scalar import (agent_dprime, agent_gap, agent_term, goal_factor, goal_gain, near_agent, near_obstacle,
                     obstacle_gap, obstacle_term, pair_share, radius_from_exponents, slide_sign, speed_scale,
                     tangential)
from .control import box_scale, funnel, stage1, stage2_coord, stage2_norm_limit, transformed
from .advance import sif_weights


# ==========================================================================
# kernels behind the public array functions of tubes.py / control.py
# ==========================================================================
@njit(**_JIT)
def shares_kernel(social, t_c, t, b, literal):
    n = social.shape[0]
    lw = np.empty(n)
    ld = np.empty(n)
    w = np.empty(n)
    sif_weights(social, np.log(social), t_c, b, t, lw, ld, w)
    phi = np.zeros((n, n))
    for k in range(n):
        for l in range(n):
            if l != k:
                phi[k, l] = pair_share(literal, social[k], social[l], w[k], w[l], lw[k], lw[l],
                                       ld[k])
    return phi


@njit(**_JIT)
def log_weights_kernel(social, t_c, t, b):
    n = social.shape[0]
    lw, ld, w = np.empty(n), np.empty(n), np.empty(n)
    sif_weights(social, np.log(social), t_c, b, t, lw, ld, w)
    return lw


@njit(**_JIT)
def neighbourhoods_kernel(agent_dist, obs_dist, obs_radius, obs_mask, r_max):
    n, slots = obs_dist.shape
    near_obs = np.zeros((n, slots), dtype=np.bool_)
    near_agents = np.zeros((n, n), dtype=np.bool_)
    for k in range(n):
        for j in range(slots):
            near_obs[k, j] = obs_mask[k, j] and near_obstacle(obs_dist[k, j], obs_radius[k, j],
                                                              r_max[k])
        for l in range(n):
            near_agents[k, l] = l != k and near_agent(agent_dist[k, l], r_max[k], r_max[l])
    return near_obs, near_agents


@njit(**_JIT)
def safety_gaps_kernel(agent_dist, obs_dist, obs_radius, obs_mask, r_min):
    n, slots = obs_dist.shape
    obs_gap = np.full((n, slots), INF)
    agent_gaps = np.full((n, n), INF)
    for k in range(n):
        for j in range(slots):
            if obs_mask[k, j]:
                obs_gap[k, j] = obstacle_gap(obs_dist[k, j], obs_radius[k, j], r_min[k])
        for l in range(n):
            if l != k:
                agent_gaps[k, l] = agent_gap(agent_dist[k, l], r_min[k], r_min[l])
    return obs_gap, agent_gaps


@njit(**_JIT)
def dprime_kernel(agent_dist, r_min, r_max, phi):
    n = r_min.shape[0]
    out = np.empty((n, n))
    for k in range(n):
        for l in range(n):
            out[k, l] = agent_dprime(agent_dist[k, l], r_min[k], r_min[l], r_max[k], r_max[l],
                                     phi[k, l])
    return out


@njit(**_JIT)
def radii_geometry_kernel(agent_dist, obs_dist, obs_radius, near_obs, near_agents, phi, P):
    n, slots = obs_dist.shape
    exps = np.empty(1 + slots + n)
    radii = np.empty(n)
    for k in range(n):
        nu = P[k, P_NU]
        exps[0] = -nu * P[k, P_RMAX]
        m = 1
        for j in range(slots):
            if near_obs[k, j]:
                exps[m] = -nu * (obs_dist[k, j] - obs_radius[k, j])
                m += 1
        for l in range(n):
            if near_agents[k, l]:
                exps[m] = -nu * agent_dprime(agent_dist[k, l], P[k, P_RMIN], P[l, P_RMIN],
                                             P[k, P_RMAX], P[l, P_RMAX], phi[k, l])
                m += 1
        radii[k] = radius_from_exponents(exps, m, nu, P[k, P_FLOOR])
    return radii


@njit(**_JIT)
def repulsion_geometry_kernel(agent_dist, agent_unit, obs_dist, obs_unit, obs_radius, near_obs,
                              near_agents, phi, to_goal, P, dim):
    """Obstacle + agent terms of eq. cen_dynamic from a precomputed Geometry (units (.., 3))."""
    n, slots = obs_dist.shape
    out = np.zeros((n, 3))
    for k in range(n):
        gx, gy, gz = to_goal[k, 0], to_goal[k, 1], to_goal[k, 2]
        g_norm = math.sqrt(gx * gx + gy * gy + gz * gz)
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for j in range(slots):
            if near_obs[k, j]:
                ax, ay, az = obstacle_term(obs_unit[k, j, 0], obs_unit[k, j, 1], obs_unit[k, j, 2],
                                           obs_dist[k, j], obs_radius[k, j], P[k, P_RMIN],
                                           P[k, P_RMAX], P[k, P_FLOOR], P[k, P_H2], P[k, P_H3],
                                           gx, gy, gz, g_norm, dim)
                fx += ax
                fy += ay
                fz += az
        for l in range(n):
            if near_agents[k, l]:
                ax, ay, az = agent_term(agent_unit[k, l, 0], agent_unit[k, l, 1], agent_unit[k, l, 2],
                                        agent_dist[k, l], P[k, P_RMIN], P[l, P_RMIN], P[k, P_RMAX],
                                        P[l, P_RMAX], P[k, P_FLOOR], P[k, P_HH2], P[k, P_HH3],
                                        phi[k, l], dim)
                fx += ax
                fy += ay
                fz += az
        out[k, 0] = fx
        out[k, 1] = fy
        out[k, 2] = fz
    return out


@njit(**_JIT)
def tangential_kernel(m, dim):
    out = np.empty_like(m)
    for k in range(m.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = tangential(m[k, 0], m[k, 1], m[k, 2], dim)
    return out


@njit(**_JIT)
def slide_sign_kernel(v, to_goal):
    """v (n, M, 3), to_goal (n, 3) -> (n, M)."""
    n, slots = v.shape[0], v.shape[1]
    out = np.empty((n, slots))
    for k in range(n):
        gx, gy, gz = to_goal[k, 0], to_goal[k, 1], to_goal[k, 2]
        g_norm = math.sqrt(gx * gx + gy * gy + gz * gz)
        for j in range(slots):
            out[k, j] = slide_sign(v[k, j, 0], v[k, j, 1], v[k, j, 2], gx, gy, gz, g_norm)
    return out


@njit(**_JIT)
def goal_step_kernel(c, t, dt, P, target):
    n = c.shape[0]
    out = np.empty_like(c)
    for k in range(n):
        f = goal_factor(P[k, P_TC], P[k, P_H1], t, dt)
        for i in range(c.shape[1]):
            out[k, i] = c[k, i] if f == 1.0 else target[k, i] + (c[k, i] - target[k, i]) * f
    return out


@njit(**_JIT)
def funnel_kernel(t, p, q, mu):
    out = np.empty_like(p)
    for i in range(p.shape[0]):
        out[i] = funnel(t, p[i], q[i], mu[i])
    return out


@njit(**_JIT)
def stage1_kernel(dim, y, c, radius, rho, kappa1, dt, delta):
    n = y.shape[0]
    r2 = np.empty((n, dim))
    e_raw = np.empty(n)
    over = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        _, e_raw[k], over[k] = stage1(k, dim, y, c, radius[k], rho[k], kappa1[k], dt, delta, r2)
    return r2, e_raw, over


@njit(**_JIT)
def stage2_kernel(x2, r2, gamma, kappa2, dt, delta):
    n, dim = x2.shape
    u = np.empty((n, dim))
    e_raw = np.empty((n, dim))
    over = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        for i in range(dim):
            u[k, i], e_raw[k, i] = stage2_coord(x2[k, i], r2[k, i], gamma[k, i], kappa2[k],
                                                delta)
        over[k] = stage2_norm_limit(u, x2, r2, k, dim, dt)
    return u, e_raw, over


@njit(**_JIT)
def box_kernel(u, low, high):
    n, dim = u.shape
    out = np.empty_like(u)
    sat = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        s = box_scale(u, k, dim, low, high)
        sat[k] = s < 1.0
        for i in range(dim):
            out[k, i] = u[k, i] * s
    return out, sat
