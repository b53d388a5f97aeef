"""Whole-system kernels: the tube advance (eq. cen_dynamic, goal flow, caps, limiter), radii, control rows."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import (INF, NAN, P_ACAP, P_B, P_FLOOR, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_LOGS, P_MAXSTEP, P_NU,
                     P_RMAX, P_RMIN, P_S, P_TC, P_VCAP, P_VTUBE, _JIT, _JIT_INLINE)
from .scalar import (accel_within_limiter, agent_dprime, agent_gap, agent_term, closing_allowance, goal_braking,
                     goal_factor, log_decay, near_agent, near_obstacle, obstacle_gap, obstacle_term, pair_share,
                     project_closing, radius_from_exponents, rate_limit, sif_weight, speed_scale, unit_or_axis)
from .control import control_rows
from .grid import _dist, build_neighbour_list, list_still_valid, min_pair_gap


# ==========================================================================
# whole-system kernels
# ==========================================================================
@njit(**_JIT_INLINE)
def sif_weights(social, log_social, t_c, b, t, lw, ld, w):
    """Per agent (eq. SIF): ld = ln decay(t), lw = ln s + ld, w = s decay(t)."""
    for k in range(social.shape[0]):
        ld[k] = log_decay(t_c[k], t, b[k])
        lw[k] = log_social[k] + ld[k]
        w[k] = sif_weight(social[k], ld[k])


@njit(**_JIT)
def _log_weights(P, t, lw, ld, w):
    sif_weights(P[:, P_S], P[:, P_LOGS], P[:, P_TC], P[:, P_B], t, lw, ld, w)


@njit(**_JIT)
def scratch_size(n, slots):
    """Floats of scratch radii_from_list and advance_tubes carve (one after the other)."""
    return 11 * n + 4 * slots + 5 * (n + slots) + (n + slots + 1)


@njit(**_JIT)
def radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii,
                    scratch):
    """Closed-form radii of all tubes at time t (eq. rad_sol), neighbours from the list.
    ``scratch``: >= scratch_size(n, slots) floats (no allocation per call)."""
    n = c.shape[0]
    slots = obs_rad.shape[1]
    lw = scratch[0:n]
    ld = scratch[n:2 * n]
    w = scratch[2 * n:3 * n]
    _log_weights(P, t, lw, ld, w)
    exps = scratch[3 * n:4 * n + slots + 1]        # 1 + at most n - 1 agents + slots
    for k in range(n):
        nu = P[k, P_NU]
        r_max_k = P[k, P_RMAX]
        exps[0] = -nu * r_max_k
        m = 1
        for j in range(slots):                                   # N_o^(k)
            if not obs_mask[k, j]:
                continue
            dx = c[k, 0] - obs_pos[k, j, 0]
            dy = c[k, 1] - obs_pos[k, j, 1]
            dz = c[k, 2] - obs_pos[k, j, 2]
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            if near_obstacle(dist, obs_rad[k, j], r_max_k):
                exps[m] = -nu * (dist - obs_rad[k, j])              # d'_j (eq. rho)
                m += 1
        for s in range(ptr[k], ptr[k + 1]):                      # N_a^(k)
            l = idx[s]
            dist = _dist(c, k, l)
            if near_agent(dist, r_max_k, P[l, P_RMAX]):
                phi = pair_share(literal, P[k, P_S], P[l, P_S], w[k], w[l], lw[k], lw[l], ld[k])
                exps[m] = -nu * agent_dprime(dist, P[k, P_RMIN], P[l, P_RMIN], r_max_k,
                                             P[l, P_RMAX], phi)
                m += 1
        radii[k] = radius_from_exponents(exps, m, nu, P[k, P_FLOOR])


@njit(**_JIT)
def advance_tubes(c, tv, t, dt, substeps, P, target, dim, literal, hold, theta,
                  obs_pos, obs_rad, obs_mask, ptr, idx, ref, built, skin, use_grid,
                  want_gaps, capped, scratch):
    """Advance all centres c (n, 3) in place from t to t + dt (obstacles frozen).

    Each sub-step of length h (Lie splitting, docs/decisions.md #2-#3, #9):
    repulsion of eq. cen_dynamic at the sub-step start (shares with arrived rows
    zeroed when ``hold``), capped to max_avoid_speed, then the exact goal flow;
    the displacement then meets the tube's acceleration cap (against ``tv``, the
    tube velocities of the previous sub-step, updated in place), its speed cap
    and max_step (rate_limit), and finally the gap limiter removes only the
    excess closing component toward each margin (project_closing: no barrier gap
    closes by more than theta, agents theta/2 each, nor faster than the tube can
    brake).  After t_c a tube that nothing pushes is moved back onto its target
    (eq. goal, Thm 1 (i); decision 11).  Sub-steps starting with a crossed margin
    are counted.  ``capped`` (n,) is OR-ed.  ``scratch``: >= scratch_size(n, slots)
    floats.

    Returns (violations, min obstacle gap, min agent gap, ptr, idx, ref, rebuilds,
    max speed / speed cap, max acceleration / acceleration cap); the two gap minima
    are exact over all pairs when want_gaps, else NaN.
    """
    n = c.shape[0]
    slots = obs_rad.shape[1]
    h = dt / substeps
    lw = scratch[0:n]
    ld = scratch[n:2 * n]
    w = scratch[2 * n:3 * n]
    new = scratch[3 * n:6 * n].reshape((n, 3))
    violations = 0
    min_obs = INF
    min_agents = INF
    rebuilds = 0
    # pairs missing from a valid list are farther apart than r_max,k + r_max,l,
    # so their r_min-gap exceeds (r_max,k - r_min,k) + span_min
    span_min = INF
    span_top = 0.0
    for k in range(n):
        span = P[k, P_RMAX] - P[k, P_RMIN]
        if span < span_min:
            span_min = span
        if span > span_top:
            span_top = span
    r_max = scratch[6 * n:7 * n]
    for k in range(n):
        r_max[k] = P[k, P_RMAX]
    # geometry (distance, unit vector) of agent k's listed neighbours and obstacle
    # slots, computed once in the repulsion loop and reused by the gap limiter
    geo_a = scratch[7 * n:11 * n].reshape((n, 4))
    geo_o = scratch[11 * n:11 * n + 4 * slots].reshape((slots, 4))
    rows = scratch[11 * n + 4 * slots:11 * n + 4 * slots + 5 * (n + slots)].reshape((n + slots, 5))
    speed_ratio = 0.0
    accel_ratio = 0.0
    for i in range(substeps):
        t_i = t + i * h
        if not list_still_valid(c, ref, skin, built):
            ptr, idx = build_neighbour_list(c, dim, r_max, skin, use_grid)
            ref = c.copy()
            built = True
            rebuilds += 1
        _log_weights(P, t_i, lw, ld, w)
        listed_min = INF
        # the exact goal-flow factor (eq. goal, docs/decisions.md #2) depends on (t_c, h1)
        # only: agents that share them (a common prescribed time) reuse it -- one
        # pow per group, the same value
        last_tc = NAN
        last_h1 = NAN
        factor = 1.0
        for k in range(n):
            ckx, cky, ckz = c[k, 0], c[k, 1], c[k, 2]
            r_min_k = P[k, P_RMIN]
            r_max_k = P[k, P_RMAX]
            floor = P[k, P_FLOOR]
            gx = target[k, 0] - ckx
            gy = target[k, 1] - cky
            gz = target[k, 2] - ckz
            g_norm = math.sqrt(gx * gx + gy * gy + gz * gz)
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for j in range(slots):                                   # obstacles
                if not obs_mask[k, j]:
                    continue
                dx = ckx - obs_pos[k, j, 0]
                dy = cky - obs_pos[k, j, 1]
                dz = ckz - obs_pos[k, j, 2]
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                ux, uy, uz = unit_or_axis(dx, dy, dz, dist)
                geo_o[j, 0] = dist
                geo_o[j, 1] = ux
                geo_o[j, 2] = uy
                geo_o[j, 3] = uz
                gap = obstacle_gap(dist, obs_rad[k, j], r_min_k)
                if gap <= 0.0:
                    violations += 1
                if gap < min_obs:
                    min_obs = gap
                if near_obstacle(dist, obs_rad[k, j], r_max_k):
                    ax, ay, az = obstacle_term(ux, uy, uz, dist, obs_rad[k, j], r_min_k, r_max_k,
                                               floor, P[k, P_H2], P[k, P_H3], gx, gy, gz,
                                               g_norm, dim)
                    fx += ax
                    fy += ay
                    fz += az
            arrived = hold and not t_i < P[k, P_TC]
            for s in range(ptr[k], ptr[k + 1]):                      # neighbours
                l = idx[s]
                dist = _dist(c, k, l)
                ux, uy, uz = unit_or_axis(ckx - c[l, 0], cky - c[l, 1], ckz - c[l, 2], dist)
                m = s - ptr[k]
                geo_a[m, 0] = dist
                geo_a[m, 1] = ux
                geo_a[m, 2] = uy
                geo_a[m, 3] = uz
                if l > k:
                    gap = agent_gap(dist, r_min_k, P[l, P_RMIN])
                    if gap <= 0.0:
                        violations += 1
                    if gap < listed_min:
                        listed_min = gap
                if near_agent(dist, r_max_k, P[l, P_RMAX]):
                    share = 0.0
                    if not arrived:
                        share = pair_share(literal, P[k, P_S], P[l, P_S], w[k], w[l], lw[k], lw[l],
                                           ld[k])
                    ax, ay, az = agent_term(ux, uy, uz, dist, r_min_k, P[l, P_RMIN], r_max_k,
                                            P[l, P_RMAX], floor, P[k, P_HH2], P[k, P_HH3],
                                            share, dim)
                    fx += ax
                    fy += ay
                    fz += az
            # avoidance speed cap, explicit repulsion step, then the exact goal flow
            sc = speed_scale(math.sqrt(fx * fx + fy * fy + fz * fz), P[k, P_VCAP])
            if P[k, P_TC] != last_tc or P[k, P_H1] != last_h1:
                last_tc = P[k, P_TC]
                last_h1 = P[k, P_H1]
                factor = goal_factor(last_tc, last_h1, t_i, h)
            px = ckx + h * (fx * sc)
            py = cky + h * (fy * sc)
            pz = ckz + h * (fz * sc)
            if not t_i < P[k, P_TC]:
                # after t_c the goal term of eq. goal is 0 and an on-time tube sits on eta
                # (Thm 1 (i)); a tube the caps or the limiter kept from it (or that a push
                # moved since) heads back onto eta, within the same caps and limiter, and
                # still yields to what pushes it (decision 11)
                dx = target[k, 0] - ckx + (px - ckx)
                dy = target[k, 1] - cky + (py - cky)
                dz = target[k, 2] - ckz + (pz - ckz)
            else:
                dx = target[k, 0] + (px - target[k, 0]) * factor - ckx
                dy = target[k, 1] + (py - target[k, 1]) * factor - cky
                dz = target[k, 2] + (pz - target[k, 2]) * factor - ckz
            # what the robot can follow (decision 9), then the gap limiter (decision 3)
            dx, dy, dz, braked = goal_braking(dx, dy, dz, target[k, 0] - ckx, target[k, 1] - cky,
                                              target[k, 2] - ckz, h, P[k, P_ACAP])
            dx, dy, dz, limited = rate_limit(dx, dy, dz, tv[k, 0], tv[k, 1], tv[k, 2], h,
                                             P[k, P_ACAP], P[k, P_VTUBE])
            limited = limited or braked
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            if length > P[k, P_MAXSTEP]:
                f = P[k, P_MAXSTEP] / length
                dx *= f
                dy *= f
                dz *= f
                length = P[k, P_MAXSTEP]
                limited = True
            brake = P[k, P_ACAP]
            m = 0
            for j in range(slots):
                if not obs_mask[k, j]:
                    continue
                for col in range(4):
                    rows[m, col] = geo_o[j, col]
                rows[m, 4] = closing_allowance(obstacle_gap(geo_o[j, 0], obs_rad[k, j], r_min_k),
                                               theta, h, brake)
                m += 1
            # an unlisted agent's gap exceeds (r_max,k - r_min,k) + span_min; it cannot
            # bind while Delta is shorter than its allowance there
            need = 2.0 * length / theta
            if brake < INF:
                need = max(need, length * length / (h * h * brake * theta))
            if need * (1.0 + 1e-9) < (r_max_k - r_min_k) + span_min:
                for s in range(ptr[k], ptr[k + 1]):
                    a = s - ptr[k]
                    for col in range(4):
                        rows[m, col] = geo_a[a, col]
                    rows[m, 4] = closing_allowance(
                        agent_gap(geo_a[a, 0], r_min_k, P[idx[s], P_RMIN]), 0.5 * theta, h, brake)
                    m += 1
            else:                                # a long step: every agent may bind
                for l in range(n):
                    if l == k:
                        continue
                    dist = _dist(c, k, l)
                    ux, uy, uz = unit_or_axis(ckx - c[l, 0], cky - c[l, 1], ckz - c[l, 2], dist)
                    rows[m, 0] = dist
                    rows[m, 1] = ux
                    rows[m, 2] = uy
                    rows[m, 3] = uz
                    rows[m, 4] = closing_allowance(agent_gap(dist, r_min_k, P[l, P_RMIN]),
                                                   0.5 * theta, h, brake)
                    m += 1
            dx, dy, dz, projected = project_closing(rows, m, dx, dy, dz)
            if projected:
                dx, dy, dz = accel_within_limiter(rows, m, dx, dy, dz, tv[k, 0], tv[k, 1],
                                                  tv[k, 2], h, brake)
            if limited or projected:
                capped[k] = True
            vx, vy, vz = dx / h, dy / h, dz / h
            if P[k, P_VTUBE] < INF:
                ratio = math.sqrt(vx * vx + vy * vy + vz * vz) / P[k, P_VTUBE]
                if ratio > speed_ratio:
                    speed_ratio = ratio
            if brake < INF:
                ax, ay, az = vx - tv[k, 0], vy - tv[k, 1], vz - tv[k, 2]
                ratio = math.sqrt(ax * ax + ay * ay + az * az) / (h * brake)
                if ratio > accel_ratio:
                    accel_ratio = ratio
            tv[k, 0] = vx
            tv[k, 1] = vy
            tv[k, 2] = vz
            new[k, 0] = ckx + dx
            new[k, 1] = cky + dy
            new[k, 2] = ckz + dz
        if want_gaps:
            if listed_min <= 2.0 * span_min:      # no unlisted pair can be closer
                exact = listed_min
            else:
                rmins = P[:, P_RMIN].copy()
                exact = min_pair_gap(c, dim, rmins, use_grid)
            if exact < min_agents:
                min_agents = exact
        c[:, :] = new
    if not want_gaps:
        min_obs = np.nan
        min_agents = np.nan
    return (violations, min_obs, min_agents, ptr, idx, ref, rebuilds, speed_ratio,
            accel_ratio)


@njit(**_JIT)
def step_tubes_kernel(c, tv, t, dt, substeps, P, target, dim, literal, hold, theta,
                      obs_pos, obs_rad, obs_mask, skin, use_grid):
    """Stateless tube step (tubes.step_tubes): c (n, 3) and the tube velocities tv
    (n, 3) advanced in place.  Returns (capped (n,), violations, min obstacle gap,
    min agent gap)."""
    n = c.shape[0]
    capped = np.zeros(n, dtype=np.bool_)
    ptr = np.zeros(n + 1, dtype=np.int64)
    idx = np.zeros(1, dtype=np.int64)
    viol, min_obs, min_agents, ptr, idx, ref, _, _, _ = advance_tubes(
        c, tv, t, dt, substeps, P, target, dim, literal, hold, theta, obs_pos, obs_rad, obs_mask,
        ptr, idx, c, False, skin, use_grid, True, capped,
        np.empty(scratch_size(n, obs_rad.shape[1])))
    return capped, viol, min_obs, min_agents


@njit(**_JIT)
def radii_kernel(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, use_grid):
    """Radii of all tubes at t (eq. rad_sol) for centres c (n, 3)."""
    n = c.shape[0]
    ptr, idx = build_neighbour_list(c, dim, P[:, P_RMAX].copy(), 0.0, use_grid)
    radii = np.empty(n)
    radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii,
                    np.empty(scratch_size(n, obs_rad.shape[1])))
    return radii


@njit(**_JIT)
def control_kernel(dim, C, y, x2, c, radius, ff, p, q, mu, t, dt, low, high, delta,
                   action, r2, scratch, ratio, body, flags):
    """control.stt_control for all agents (rows of the (n, >= dim) arrays)."""
    control_rows(dim, C, y, x2, c, radius, ff, p, q, mu, t, dt, low, high, delta,
                 action, r2, scratch, ratio, body, flags)
