"""Scalar helpers in the paper's notation, shared by every kernel."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import INF, SLIDE_BAND, SLIDE_TOL, _JIT, _JIT_INLINE


# ==========================================================================
# scalar helpers in the paper's notation (shared by every kernel)
# ==========================================================================
@njit(**_JIT)
def log_decay(t_c, t, b):
    """ln of the SIF decay exp(-(t - t_c)^2 / b^2) after t_c, 0 before; b = 0: -inf."""
    late = t - t_c
    if not late > 0.0:
        return 0.0
    if b == 0.0:
        return -INF
    return -(late / b) ** 2


@njit(**_JIT)
def sif_weight(s, ld):
    """w = s decay(t) (eq. SIF), with ld = ln decay; exactly s before t_c."""
    return s if ld == 0.0 else s * math.exp(ld)


@njit(**_JIT)
def pair_share(literal, s_k, s_l, w_k, w_l, lw_k, lw_l, ld_k):
    """phi^(k,l) (eq. SIF; docs/decisions.md #1).  w = s decay (sif_weight), lw = ln w,
    ld_k = ln decay_k.

    Default: w_k / (w_k + w_l) (sums to one); when both weights are below the
    normal range (decays underflowed) the same ratio from the logs,
    (1 + tanh((lw_k - lw_l)/2)) / 2, and with both zero (b = 0 after both t_c)
    s_k/(s_k+s_l).  literal: the paper's s_k/(s_k + s_l) decay_k(t).
    """
    if literal:
        return s_k / (s_k + s_l) * math.exp(ld_k)
    total = w_k + w_l
    if total > 1e-300:                    # one division instead of a tanh per pair
        return w_k / total
    diff = lw_k - lw_l
    if diff != diff:
        return s_k / (s_k + s_l)
    return 0.5 * (1.0 + math.tanh(0.5 * diff))


@njit(**_JIT)
def near_obstacle(dist, r_o, r_max):
    """eq. neighborhood: ||c_k - o_j|| - r_o,j <= r_max,k."""
    return dist - r_o <= r_max


@njit(**_JIT)
def near_agent(dist, r_max_k, r_max_l):
    """eq. neighborhood: ||c_k - c_l|| <= r_max,k + r_max,l."""
    return dist <= r_max_k + r_max_l


@njit(**_JIT)
def obstacle_gap(dist, r_o, r_min):
    """Barrier margin of eq. m_obs: ||c - o_j|| - (r_o,j + r_min)."""
    return dist - (r_o + r_min)


@njit(**_JIT)
def agent_gap(dist, r_min_k, r_min_l):
    """Barrier margin of eq. m_agent: ||c_k - c_l|| - (r_min,k + r_min,l)."""
    return dist - (r_min_k + r_min_l)


@njit(**_JIT)
def agent_dprime(dist, r_min_k, r_min_l, r_max_k, r_max_l, phi):
    """d'^(k,l) of eq. rad_agent.

    lambda = (D - r_min,kl)/(r_max,kl - r_min,kl),
    W = (1 - lambda)(1 - phi_kl) + lambda (r_max,k - r_min,k)/(r_max,kl - r_min,kl),
    d' = r_min,k + (D - r_min,kl) W.
    """
    r_min_kl = r_min_k + r_min_l
    span = (r_max_k + r_max_l) - r_min_kl
    excess = dist - r_min_kl
    lam = excess / span
    weight = (1.0 - lam) * (1.0 - phi) + lam * (r_max_k - r_min_k) / span
    return r_min_k + excess * weight


@njit(**_JIT_INLINE)
def radius_from_exponents(exps, count, nu, floor):
    """r = -(1/nu) ln sum_i e^{exps_i} (eq. rad_sol), floored at gap_floor > 0."""
    top = exps[0]
    if count == 1:                    # nothing near: r = r_max, no exp/log needed
        r = -top / nu
        return r if r > floor else floor
    for i in range(1, count):
        if exps[i] > top:
            top = exps[i]
    total = 0.0
    for i in range(count):
        total += math.exp(exps[i] - top)
    r = -(top + math.log(total)) / nu
    return r if r > floor else floor


@njit(**_JIT)
def tangential(mx, my, mz, dim):
    """v with m.v = 0 and |v| = |m| (docs/decisions.md #4).

    2D: m rotated by +90 degrees.  3D: m x e_z, or m x e_x when m is parallel to
    e_z, rescaled to |m|.
    """
    if dim == 2:
        return -my, mx, 0.0
    m_norm = math.sqrt(mx * mx + my * my + mz * mz)
    vx, vy, vz = my, -mx, 0.0                      # m x e_z
    v_norm = math.sqrt(vx * vx + vy * vy)
    if v_norm <= 1e-9 * m_norm:
        vx, vy, vz = 0.0, mz, -my                  # m x e_x
        v_norm = math.sqrt(vy * vy + vz * vz)
    scale = m_norm / v_norm if v_norm > 0.0 else 0.0
    return vx * scale, vy * scale, vz * scale


@njit(**_JIT)
def slide_sign(vx, vy, vz, gx, gy, gz, g_norm):
    """Sense in [-1, 1] of an obstacle's tangential term (tubes.obstacle_slide_sign):
    +1 unless the goal direction g is clearly behind v (cosine below -SLIDE_TOL), then
    -1, turning over a cosine band of SLIDE_BAND (narrow: a tube must not settle where
    the sense is 0, carried along by the obstacle it should slide past)."""
    along = vx * gx + vy * gy + vz * gz
    scale = math.sqrt(vx * vx + vy * vy + vz * vz) * g_norm
    cos = along / scale if scale > 0.0 else 0.0
    s = 1.0 + 2.0 * (cos + SLIDE_TOL) / SLIDE_BAND
    if s < -1.0:
        return -1.0
    if s > 1.0:
        return 1.0
    return s


@njit(**_JIT)
def unit_or_axis(dx, dy, dz, dist):
    """(c - o)/||c - o||, e_x when the two points coincide."""
    if dist > 0.0:
        return dx / dist, dy / dist, dz / dist
    return 1.0, 0.0, 0.0


@njit(**_JIT)
def obstacle_term(ux, uy, uz, dist, r_o, r_min, r_max, floor, h2, h3, gx, gy, gz, g_norm, dim):
    """(h2 m_j + h3 v_j) alpha_j of eq. cen_dynamic for a near obstacle.

    alpha_j = 1/(||c - o_j|| - r_o,j) - 1/r_max (eq. cen_dynamic's switch),
    m_j = u (||c - o_j||)/gap^3 with gap = ||c - o_j|| - (r_o,j + r_min) (eq. m_obs),
    v_j = tangential(m_j) with the goal-seeking sense of slide_sign.
    Distances are floored at gap_floor and m is built from the unit direction,
    so a crossed margin still pushes outward (docs/decisions.md #3).
    """
    surface = dist - r_o
    if surface < floor:
        surface = floor
    alpha = 1.0 / surface - 1.0 / r_max
    gap = obstacle_gap(dist, r_o, r_min)
    if gap < floor:
        gap = floor
    reach = dist if dist > floor else floor
    mag = reach / gap ** 3
    mx, my, mz = ux * mag, uy * mag, uz * mag
    vx, vy, vz = tangential(mx, my, mz, dim)
    sense = slide_sign(vx, vy, vz, gx, gy, gz, g_norm)
    vx, vy, vz = vx * sense, vy * sense, vz * sense
    return ((h2 * mx) * alpha + (h3 * vx) * alpha,
            (h2 * my) * alpha + (h3 * vy) * alpha,
            (h2 * mz) * alpha + (h3 * vz) * alpha)


@njit(**_JIT)
def agent_term(ux, uy, uz, dist_raw, r_min_k, r_min_l, r_max_k, r_max_l, floor, hh2, hh3,
               share, dim):
    """(hhat2 m_kl + hhat3 v_kl) beta_kl phi_kl of eq. cen_dynamic for a neighbour.

    beta_kl = 1/||c_k - c_l|| - 1/(r_max,k + r_max,l) (eq. switch_agent),
    m_kl = u_kl ||c_k - c_l|| / gap^3, gap = ||c_k - c_l|| - r_min,kl (eq. m_agent),
    v_kl = tangential(m_kl) (docs/decisions.md #4); floors as in obstacle_term.
    """
    dist = dist_raw if dist_raw > floor else floor
    beta = 1.0 / dist - 1.0 / (r_max_k + r_max_l)
    gap = agent_gap(dist_raw, r_min_k, r_min_l)
    if gap < floor:
        gap = floor
    mag = dist / gap ** 3
    mx, my, mz = ux * mag, uy * mag, uz * mag
    vx, vy, vz = tangential(mx, my, mz, dim)
    weight = beta * share
    return ((hh2 * mx) * weight + (hh3 * vx) * weight,
            (hh2 * my) * weight + (hh3 * vy) * weight,
            (hh2 * mz) * weight + (hh3 * vz) * weight)


@njit(**_JIT)
def goal_factor(t_c, h1, t, h):
    """Exact flow of eq. goal over [t, t + h] (docs/decisions.md #2):
    (eta - c(t + h)) = (eta - c(t)) ((t_c - t - h)/(t_c - t))^{h1 t_c}; 1 after t_c."""
    if not t < t_c:
        return 1.0
    ratio = (t_c - t - h) / (t_c - t)
    if ratio < 0.0:
        ratio = 0.0
    elif ratio > 1.0:
        ratio = 1.0
    return ratio ** (h1 * t_c)


@njit(**_JIT)
def goal_gain(t_c, h1, t):
    """h1 t_c/(t_c - t) before t_c, 0 after (gamma_k of eq. goal)."""
    if t < t_c:
        return h1 * t_c / (t_c - t)
    return 0.0


@njit(**_JIT)
def speed_scale(norm, cap):
    """Factor bringing a velocity of this norm down to <= cap (max_avoid_speed)."""
    return cap / norm if norm > cap else 1.0


@njit(**_JIT)
def goal_braking(dx, dy, dz, gx, gy, gz, h, a_cap):
    """Cap the component of Delta toward the target eta at h sqrt(2 a_cap d), d =
    ||eta - c||: the speed from which a tube with acceleration a_cap still stops on
    eta instead of overshooting it (then oscillating about it).  The goal flow of eq.
    goal lands on eta at t_c; this only binds for a tube the caps held back.
    Returns (dx, dy, dz, changed)."""
    if not a_cap < INF:
        return dx, dy, dz, False
    d = math.sqrt(gx * gx + gy * gy + gz * gz)
    if d <= 0.0:
        return dx, dy, dz, False
    along = (dx * gx + dy * gy + dz * gz) / d
    allow = h * math.sqrt(2.0 * a_cap * d)
    if along <= allow:
        return dx, dy, dz, False
    cut = (along - allow) / d
    return dx - cut * gx, dy - cut * gy, dz - cut * gz, True


