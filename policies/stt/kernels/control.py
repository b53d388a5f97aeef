"""The closed-form control (eq. Control_ras) per agent: the funnel transformation, stage 1 with feed-forward, stage 2, the safeguards of docs/decisions.md #5, #6, #10, #12."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import (C_BRAKE, C_FF, C_SLACK, C_K1, C_K2, C_ORDER, C_RHO, C_ULIM, C_VLIM, F_LEFT_FUNNEL, F_LEFT_TUBE,
                     F_OVERSHOOT, F_SATURATED, INF, _JIT, _JIT_INLINE)


@njit(**_JIT)
def transformed(e, delta):
    """eps = ln((1 + e)/(1 - e)) with e clipped to |e| <= 1 - delta (docs/decisions.md #6).
    Returns (eps, clipped e)."""
    bound = 1.0 - delta
    if e > bound:
        e = bound
    elif e < -bound:
        e = -bound
    # ln((1 + e)/(1 - e)) = log1p(2e/(1 - e)): one logarithm instead of two
    return math.log1p(2.0 * e / (1.0 - e)), e


@njit(**_JIT)
def funnel(t, p, q, mu):
    """gamma_z(t) = (p - q) e^{-mu t} + q (Stage z of eq. Control_ras)."""
    return funnel_decayed(p, q, math.exp(-mu * t))


@njit(**_JIT)
def funnel_decayed(p, q, decay):
    """gamma_z from decay = e^{-mu t} (shared by funnels with one rate mu)."""
    return (p - q) * decay + q


@njit(**_JIT_INLINE)
def box_scale(u, k, dim, low, high):
    """One factor in [0, 1] that scales row k of u into [low, high] (direction kept)."""
    scale = INF
    for i in range(dim):
        ui = u[k, i]
        if ui > high[k, i]:
            f = high[k, i] / ui
        elif ui < low[k, i]:
            f = low[k, i] / ui
        else:
            f = 1.0
        if f < scale:
            scale = f
    if scale > 1.0:
        scale = 1.0
    if scale < 0.0:
        scale = 0.0
    return scale


@njit(**_JIT_INLINE)
def stage1(k, dim, y, c, radius, rho, kappa1, dt, delta, r2):
    """Stage 1 of eq. Control_ras on the body-shrunk tube (docs/decisions.md #5), row k.

    e = ||y - c||/(r - rho), r2 = -kappa1 eps (y - c), gain saturated so that
    |r2| dt <= ||y - c|| (one step never passes the centre).  Writes r2[k];
    returns (||y - c||, raw e (inf if r <= rho), overshoot-limited).
    """
    dist2 = 0.0
    for i in range(dim):
        o = y[k, i] - c[k, i]
        dist2 += o * o
    distance = math.sqrt(dist2)
    room = radius - rho
    e_raw = distance / room if room > 0.0 else INF
    eps, _ = transformed(e_raw, delta)
    gain = kappa1 * eps
    limit = 1.0 / dt
    overshoot = gain > limit
    if gain > limit:
        gain = limit
    for i in range(dim):
        r2[k, i] = -gain * (y[k, i] - c[k, i])
    return distance, e_raw, overshoot


@njit(**_JIT)
def stage2_coord(x2, r2, gamma, kappa2, delta):
    """Stage 2 (= N for order 2) of eq. Control_ras, one coordinate:
    e2 = (x2 - r2)/gamma, u = -kappa2 4/(gamma (1 - e2^2)) eps2.
    Returns (u, raw e2).  The one-step limit is on the vector (stage2_norm_limit)."""
    e_raw = (x2 - r2) / gamma
    eps, e = transformed(e_raw, delta)
    xi = 4.0 / (gamma * (1.0 - e * e))
    return -kappa2 * xi * eps, e_raw


@njit(**_JIT_INLINE)
def row_sq(a, k, dim):
    """||a[k]||^2 over the first ``dim`` coordinates."""
    sq = 0.0
    for i in range(dim):
        sq += a[k, i] * a[k, i]
    return sq


@njit(**_JIT_INLINE)
def clip_row_norm(a, k, dim, limit, sq):
    """Scale row k of ``a`` (squared norm ``sq``) onto the ball of radius ``limit``,
    direction kept.  Returns True when it bound."""
    if sq > limit * limit:
        f = limit / math.sqrt(sq)
        for i in range(dim):
            a[k, i] *= f
        return True
    return False


@njit(**_JIT_INLINE)
def stage2_norm_limit(u, x2, r2, k, dim, dt):
    """Scale row k of u so that ||u|| dt <= ||x2 - r2|| (one step cannot more than
    close the velocity error): a bound on the vector, so it holds whatever
    rotation the unknown input matrix g applies (docs/decisions.md #6).
    Returns True when it bound."""
    err2 = 0.0
    for i in range(dim):
        e = x2[k, i] - r2[k, i]
        err2 += e * e
    return clip_row_norm(u, k, dim, math.sqrt(err2) / dt, row_sq(u, k, dim))


@njit(**_JIT_INLINE)
def brake_correction(r2, k, dim, distance, brake, slack):
    """Order 2: cap the stage-1 correction (the velocity relative to the tube) at
    sqrt(2 brake ||y - c||) + slack: the speed from which the guaranteed
    deceleration ``brake`` still stops the body at the tube centre, plus the bound
    ``slack`` = w_max of the disturbance on the position layer (eq. sysdyn_ind),
    which the correction must be able to cancel and which needs no braking.
    Without the cap a robot with a weak, rotating input gain overshoots the centre
    and orbits it, saturated; without the slack a disturbed body drifts out
    through the tube's edge (docs/decisions.md #12).  Returns True when it bound."""
    if not brake < INF:
        return False
    return clip_row_norm(r2, k, dim, math.sqrt(2.0 * brake * distance) + slack, row_sq(r2, k, dim))


@njit(**_JIT_INLINE)
def add_feedforward(r2, k, dim, ff, use_ff, limit):
    """Stage-1 reference with the tube velocity as feed-forward, within a norm limit.

    The feedback part (already in r2[k]) comes first: scaled to ``limit`` when it
    alone exceeds it; otherwise r2 += lam ff with the largest lam in [0, 1] that
    keeps ||r2|| <= limit, so a saturated robot spends its authority on getting
    back into the tube before following it (docs/decisions.md #12).
    Returns True when the limit bound."""
    c2 = row_sq(r2, k, dim)
    if clip_row_norm(r2, k, dim, limit, c2):
        return True
    lim2 = limit * limit
    if not use_ff:
        return False
    f2 = 0.0
    cf = 0.0
    for i in range(dim):
        f2 += ff[k, i] * ff[k, i]
        cf += r2[k, i] * ff[k, i]
    lam = 1.0
    bound = False
    if c2 + 2.0 * cf + f2 > lim2 and f2 > 0.0:
        lam = (-cf + math.sqrt(max(cf * cf + f2 * (lim2 - c2), 0.0))) / f2
        if lam < 0.0:
            lam = 0.0
        if lam > 1.0:
            lam = 1.0
        bound = True
    for i in range(dim):
        r2[k, i] += lam * ff[k, i]
    return bound


@njit(**_JIT)
def control_rows(dim, C, y, x2, c, radius, ff, p, q, mu, t, dt, low, high, delta,
                 action, r2, scratch, out_ratio, out_body, flags):
    """Closed-form control of every agent (eq. Control_ras, docs/decisions.md #5, #6, #12).

    Stage 1: r2 = -kappa1 eps (y - c) (gain limited so one step cannot pass the
    centre) plus the tube velocity ``ff`` (n, 3) as feed-forward, within a norm
    limit (add_feedforward: u_lim for order 1, the velocity cap for order 2).
    Order 1: action = r2 scaled into the box.  Order 2: stage 2 per coordinate,
    the one-step limit on the vector (stage2_norm_limit), scaled into the box.
    Writes action, r2 (the reference after its limits), ||y - c||/r, the raw body
    error and flags [left_tube, left_funnel, saturated, overshoot_limited].
    (One loop over the agents: per-agent calls with many array arguments would
    cost more than the arithmetic.)
    """
    last_mu = math.nan
    decay = 1.0
    for k in range(y.shape[0]):
        distance, e_raw, overshoot = stage1(k, dim, y, c, radius[k], C[k, C_RHO], C[k, C_K1],
                                            dt, delta, r2)
        out_ratio[k] = distance / radius[k]
        out_body[k] = e_raw
        left_funnel = False
        use_ff = C[k, C_FF] > 0.5
        at_limit = False
        if int(C[k, C_ORDER]) == 2:
            brake_correction(r2, k, dim, distance, C[k, C_BRAKE], C[k, C_SLACK])
            add_feedforward(r2, k, dim, ff, use_ff, C[k, C_VLIM])
            for i in range(dim):
                if mu[k, i] != last_mu:          # the funnels mostly share one rate
                    last_mu = mu[k, i]
                    decay = math.exp(-last_mu * t)
                gamma = funnel_decayed(p[k, i], q[k, i], decay)
                u, e2 = stage2_coord(x2[k, i], r2[k, i], gamma, C[k, C_K2], delta)
                scratch[k, i] = u
                if abs(e2) >= 1.0:
                    left_funnel = True
            if stage2_norm_limit(scratch, x2, r2, k, dim, dt):
                overshoot = True
            scale = box_scale(scratch, k, dim, low, high)
            for i in range(dim):
                action[k, i] = scratch[k, i] * scale
        else:
            at_limit = add_feedforward(r2, k, dim, ff, use_ff, C[k, C_ULIM])
            scale = box_scale(r2, k, dim, low, high)
            for i in range(dim):
                action[k, i] = r2[k, i] * scale
        flags[k, F_LEFT_TUBE] = e_raw >= 1.0
        flags[k, F_LEFT_FUNNEL] = left_funnel
        flags[k, F_SATURATED] = scale < 1.0 or at_limit
        flags[k, F_OVERSHOOT] = overshoot
