"""Whole-system kernels: the tube advance (eq. cen_dynamic, goal flow, caps, velocity filter), radii, control rows."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import (ESCAPE_TIME, FILTER_SWEEPS, INF, STALL_TIME, TIE_SHARE, NAN, P_ACAP, P_B, P_FLOOR, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_LOGS,
                     P_MAXSTEP, P_NU, P_RMAX, P_RMIN, P_S, P_TC, P_VCAP, P_VTUBE, REACH_LEAD, _JIT,
                     _JIT_INLINE)
from .scalar import (agent_dprime, agent_gap, agent_term, goal_braking, goal_factor, log_decay, near_agent,
                     near_obstacle, obstacle_gap, obstacle_term, pair_share, radius_from_exponents, sif_weight,
                     speed_scale, unit_or_axis)
from .control import control_rows
from .grid import _dist, build_neighbour_list, list_still_valid, min_pair_gap
from ..budget import EMERGENCY_GROWTH
from .lp import LP_FEASIBLE, LP_HARD, filter_fallback, filter_velocity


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


@njit(**_JIT_INLINE)
def pair_phi(literal, P, k, l, w, lw, ld, yield_to):
    """phi^(k,l) of eq. SIF (pair_share) with the deadlock tie-break
    (docs/decisions.md #14): while tube k yields to l (``yield_to[k] == l``, set by
    ``break_deadlocks``) its share is at least 1 - TIE_SHARE, while l yields to k at
    most TIE_SHARE; the shares still add up to one (Theorem 1 (iii) needs no more)."""
    phi = pair_share(literal, P[k, P_S], P[l, P_S], w[k], w[l], lw[k], lw[l], ld[k])
    if yield_to[k] == l:
        return max(phi, 1.0 - TIE_SHARE)
    if yield_to[l] == k:
        return min(phi, TIE_SHARE)
    return phi


@njit(**_JIT)
def scratch_size(n, slots):
    """Floats of scratch radii_from_list and advance_tubes carve (one after the other):
    three weight vectors, five (n, 3) blocks, five flag/size vectors, the obstacle
    geometry and two row tables of the velocity filter (filter_capacity rows each)."""
    rows = filter_capacity(n, slots)
    return 3 * n + 15 * n + 5 * n + 4 * slots + 8 * rows + (n + slots + 1)


@njit(**_JIT)
def filter_capacity(n, slots):
    """Rows of one tube's velocity filter at most: its obstacles, their pairwise hulls,
    the speed-cut slot and its neighbours (filter_rows)."""
    return slots + slots * (slots - 1) // 2 + 1 + n


@njit(**_JIT)
def radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii,
                    scratch, yield_to):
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
                phi = pair_phi(literal, P, k, l, w, lw, ld, yield_to)
                exps[m] = -nu * agent_dprime(dist, P[k, P_RMIN], P[l, P_RMIN], r_max_k,
                                             P[l, P_RMAX], phi)
                m += 1
        radii[k] = radius_from_exponents(exps, m, nu, P[k, P_FLOOR])


# --------------------------------------------------------------------------
# the tube advance in stages: paper flow, reach of the neighbour list, velocity filter
# --------------------------------------------------------------------------
@njit(**_JIT_INLINE)
def sub_step_bound(P, k, speed, h):
    """Largest displacement tube k can make in one sub-step of length h when its speed
    is at most ``speed`` (order 2; its acceleration cap a bounds the change) or its
    speed cap (order 1): min(max_step, (speed + a h) h) or min(max_step, v_cap h)."""
    a = P[k, P_ACAP]
    if a < INF:
        return min(P[k, P_MAXSTEP], (speed + a * h) * h)
    return min(P[k, P_MAXSTEP], P[k, P_VTUBE] * h)


@njit(**_JIT_INLINE)
def pair_allowance(gap, theta, h, brake):
    """Largest closing of a barrier gap in one sub-step (docs/decisions.md #3): theta of
    the gap, and no faster than the speed sqrt(2 theta brake gap) from which
    deceleration ``brake`` stops within theta of the gap (theta brake: the braking
    planned with a margin of 1/theta on the cap); a crossed margin (gap < 0) must open
    again by theta of its depth."""
    if gap <= 0.0:
        return theta * gap
    allow = theta * gap
    if brake < INF:
        reach = h * math.sqrt(2.0 * theta * brake * gap)
        if reach < allow:
            allow = reach
    return allow


@njit(**_JIT_INLINE)
def obstacle_allowance(gap, theta, h, a):
    """pair_allowance for an obstacle row (eq. m_obs margin; docs/decisions.md #3,
    a departure for discrete time with bounded inputs). Its gap is taken to
    the obstacle's path over the sweep time, a prediction: a crossed one (gap < 0)
    reopens by theta of its depth, but for order 2 no faster than the speed
    sqrt(2 theta a depth) the acceleration cap a builds over that depth (the braking
    curve of pair_allowance, mirrored). Asking theta of the depth per sub-step (100/s)
    of an order-2 tube forced emergency steps that threw it at the next obstacle."""
    if gap <= 0.0 and a < INF:
        return max(theta * gap, -h * math.sqrt(2.0 * theta * a * -gap))
    return pair_allowance(gap, theta, h, a)


@njit(**_JIT_INLINE)
def braking_share(phi):
    """Tube k's part of a pair's braking distance: 1 - phi_kl (eq. SIF: the more
    altruistic tube brakes sooner), kept within [BRAKE_SHARE_MIN, 1 - BRAKE_SHARE_MIN]
    so the neighbour lists stay short (tube_reach); the two parts still add up to one."""
    return min(max(1.0 - phi, BRAKE_SHARE_MIN), 1.0 - BRAKE_SHARE_MIN)


@njit(**_JIT_INLINE)
def own_allowance(gap, theta, h, a_k, a_l, phi):
    """Tube k's part of a pair's allowance (pair_allowance) while its neighbour is not
    placed yet: 1 - phi_kl of the theta part (eq. SIF: the more altruistic tube closes
    less), and a closing speed from which its own cap stops it within its share of the
    braked distance, h sqrt(2 theta a_k b g) with b = braking_share(phi): the two
    tubes' stopping distances add up to theta g, so both at their parts can stop
    together for any gap (docs/decisions.md #3). The two parts add up to at most the
    pair's allowance."""
    if gap <= 0.0:
        return (1.0 - phi) * theta * gap
    allow = (1.0 - phi) * theta * gap
    if a_k < INF:
        reach = h * math.sqrt(2.0 * theta * a_k * braking_share(phi) * gap)
        if reach < allow:
            allow = reach
    return allow


@njit(**_JIT_INLINE)
def tube_reach(P, k, speed, theta, h, a_max):
    """How far beyond r_min tube k's neighbour list must look (docs/decisions.md #3, #16):
    no pair farther apart than the two reaches can bind the filter within one sub-step
    while the tubes are no faster than ``speed`` -- theta times the gap covers the
    sub-step bounds, and tube k's own braking part of any pair, h a_k sqrt(2 theta gap
    / (a_k + a_l)) (own_allowance), binds only below the gap v^2 (a_k + a_l) / (2 theta
    a_k^2), with a_l at most ``a_max``, the largest acceleration cap of the tubes.
    At least r_max - r_min, the reach of eq. neighborhood."""
    u = sub_step_bound(P, k, speed, h)
    e = max(P[k, P_RMAX] - P[k, P_RMIN], u / theta)
    a = P[k, P_ACAP]
    if a < INF:
        v = speed + a * h
        e = max(e, v * v / (2.0 * theta * a * BRAKE_SHARE_MIN))
    return P[k, P_RMIN] + e


@njit(**_JIT_INLINE)
def list_reach(P, tv, theta, h, sref, reach):
    """Per tube, the speed its neighbour list allows for (its speed now plus
    REACH_LEAD s of its acceleration cap; order 1: its speed cap) into ``sref``, and
    the reach (tube_reach) into ``reach``: a list built with these reaches holds every
    pair the velocity filter can need until some tube outgrows its speed
    (outgrew_list) or moves more than skin / 2."""
    a_max = 0.0
    for k in range(P.shape[0]):
        if P[k, P_ACAP] < INF and P[k, P_ACAP] > a_max:
            a_max = P[k, P_ACAP]
    for k in range(P.shape[0]):
        v = math.sqrt(tv[k, 0] ** 2 + tv[k, 1] ** 2 + tv[k, 2] ** 2)
        sref[k] = v + P[k, P_ACAP] * REACH_LEAD if P[k, P_ACAP] < INF else 0.0
        reach[k] = tube_reach(P, k, sref[k], theta, h, a_max)


@njit(**_JIT_INLINE)
def outgrew_list(P, tv, sref, h):
    """True when some order-2 tube may become faster within the next sub-step than
    the speed its neighbour list was built for (list_reach)."""
    for k in range(P.shape[0]):
        if P[k, P_ACAP] < INF:
            v = math.sqrt(tv[k, 0] ** 2 + tv[k, 1] ** 2 + tv[k, 2] ** 2)
            if v + P[k, P_ACAP] * h > sref[k]:
                return True
    return False


@njit(**_JIT_INLINE)
def sweep_time(P, k, r_o):
    """How long tube k needs to get clear of an obstacle of radius r_o it is beside: to
    move r_o + r_min sideways at its speed cap, and for order 2 also from rest at its
    acceleration cap (docs/decisions.md #3: the look-ahead of the obstacle rows)."""
    d = r_o + P[k, P_RMIN]
    span = d / P[k, P_VTUBE] if P[k, P_VTUBE] < INF else 0.0
    a = P[k, P_ACAP]
    if a < INF:
        span = max(span, math.sqrt(2.0 * d / a))
    return span


@njit(**_JIT_INLINE)
def obstacle_at(k, j, obs_pos, obs_vel, age):
    """Where obstacle slot j of agent k is ``age`` seconds after it was observed, for
    its observed velocity (docs/decisions.md #3)."""
    return (obs_pos[k, j, 0] + age * obs_vel[k, j, 0], obs_pos[k, j, 1] + age * obs_vel[k, j, 1],
            obs_pos[k, j, 2] + age * obs_vel[k, j, 2])


@njit(**_JIT_INLINE)
def passing_direction(gx, gy, gz, g_norm, speed, obs_vel, k, j):
    """The velocity relative to obstacle j with which tube k would head for its goal
    at its speed cap: v_cap (eta - c)/|eta - c| - v_j (the unit goal direction when
    the speed cap is unbounded). The sense of the obstacle's tangential term turns
    towards it (slide_sign): a tube passes a moving obstacle behind it."""
    if g_norm <= 0.0:
        return 0.0, 0.0, 0.0
    if not speed < INF:
        return gx / g_norm, gy / g_norm, gz / g_norm
    f = speed / g_norm
    return (f * gx - obs_vel[k, j, 0], f * gy - obs_vel[k, j, 1], f * gz - obs_vel[k, j, 2])


@njit(**_JIT_INLINE)
def paper_flow(k, c, t_i, age, h, P, target, dim, literal, hold, obs_pos, obs_vel, obs_rad,
               obs_mask, ptr, idx, lw, ld, w, factor, yield_to, escape):
    """Desired displacement of tube k over one sub-step: the repulsion of eq.
    cen_dynamic at the sub-step start (avoidance capped at max_avoid_speed), then the
    exact goal flow of eq. goal (decision 2), or after t_c the way back onto eta
    still yielding to the pushes (decision 11); order 2 then brakes onto eta
    (goal_braking, decision 9). Returns (dx, dy, dz, braked)."""
    slots = obs_rad.shape[1]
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
    # the near obstacles' common normal, weighted by their switches alpha_j: sliding
    # along it keeps clear of all of them together (a tube in the dip between two
    # touching wall balls slides along the wall, not into it)
    nx = 0.0
    ny = 0.0
    nz = 0.0
    closest = INF          # the smallest barrier gap of eq. m_obs among the near obstacles
    WELL_POSED = 0.04      # (0.2)^2: the tangent part of the way at least a fifth of it
    for j in range(slots):
        if not obs_mask[k, j]:
            continue
        ox, oy, oz = obstacle_at(k, j, obs_pos, obs_vel, age)
        dist = math.sqrt((ckx - ox) ** 2 + (cky - oy) ** 2 + (ckz - oz) ** 2)
        if near_obstacle(dist, obs_rad[k, j], r_max_k):
            closest = min(closest, obstacle_gap(dist, obs_rad[k, j], r_min_k))
            ux, uy, uz = unit_or_axis(ckx - ox, cky - oy, ckz - oz, dist)
            surface = max(dist - obs_rad[k, j], floor)
            weight = 1.0 / surface - 1.0 / r_max_k
            nx += weight * ux
            ny += weight * uy
            nz += weight * uz
    n_len = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n_len > 0.0:
        nx, ny, nz = nx / n_len, ny / n_len, nz / n_len
    for j in range(slots):                                   # obstacles
        if not obs_mask[k, j]:
            continue
        ox, oy, oz = obstacle_at(k, j, obs_pos, obs_vel, age)
        dx = ckx - ox
        dy = cky - oy
        dz = ckz - oz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if near_obstacle(dist, obs_rad[k, j], r_max_k):
            ux, uy, uz = unit_or_axis(dx, dy, dz, dist)
            # pass the obstacle on the side the tube's way to the goal, relative to the
            # obstacle, takes (goal direction at the speed cap less the obstacle's
            # velocity: behind a moving one), in the common normal's tangent plane
            # (round a group of obstacles as one; for one obstacle the same sense),
            # unless that way lies nearly along the common normal for moving ones: then
            # the plain way, as the slight tangent would flip from step to step
            # (decision 4)
            px, py, pz = passing_direction(gx, gy, gz, g_norm, P[k, P_VTUBE], obs_vel, k, j)
            along = px * nx + py * ny + pz * nz
            qx, qy, qz = px - along * nx, py - along * ny, pz - along * nz
            moving = obs_vel[k, j, 0] != 0.0 or obs_vel[k, j, 1] != 0.0 or obs_vel[k, j, 2] != 0.0
            if not moving or (qx * qx + qy * qy + qz * qz) >= WELL_POSED * (px * px + py * py + pz * pz):
                px, py, pz = qx, qy, qz
            ax, ay, az = obstacle_term(ux, uy, uz, dist, obs_rad[k, j], r_min_k, r_max_k,
                                       floor, P[k, P_H2], P[k, P_H3], px, py, pz,
                                       math.sqrt(px * px + py * py + pz * pz), dim)
            fx += ax
            fy += ay
            fz += az
    arrived = hold and not t_i < P[k, P_TC]
    for s in range(ptr[k], ptr[k + 1]):                      # neighbours
        l = idx[s]
        dist = _dist(c, k, l)
        if near_agent(dist, r_max_k, P[l, P_RMAX]):
            share = 0.0
            if not arrived:
                share = pair_phi(literal, P, k, l, w, lw, ld, yield_to)
            ux, uy, uz = unit_or_axis(ckx - c[l, 0], cky - c[l, 1], ckz - c[l, 2], dist)
            ax, ay, az = agent_term(ux, uy, uz, dist, r_min_k, P[l, P_RMIN], r_max_k,
                                    P[l, P_RMAX], floor, P[k, P_HH2], P[k, P_HH3], share, dim)
            fx += ax
            fy += ay
            fz += az
    sc = speed_scale(math.sqrt(fx * fx + fy * fy + fz * fz), P[k, P_VCAP])
    px = ckx + h * (fx * sc)
    py = cky + h * (fy * sc)
    pz = ckz + h * (fz * sc)
    if escape[k] > t_i and n_len > 0.0:
        # a tube caught among moving obstacles (break_deadlocks) leaves them for a
        # while: instead of its goal it heads along their common normal, out of the
        # group, at its speed cap (the filter keeps it clear of them on the way)
        speed = P[k, P_VTUBE] if P[k, P_VTUBE] < INF else P[k, P_VCAP]
        dx = px - ckx + h * speed * nx
        dy = py - cky + h * speed * ny
        dz = pz - ckz + h * speed * nz
    elif yield_to[k] >= 0.0:
        # a tube that yields (break_deadlocks) gives way: instead of its goal it backs
        # off (the filter slides it along whatever it meets on the way)
        l = int(yield_to[k])
        away = _dist(c, k, l)
        ux, uy, uz = unit_or_axis(-gx, -gy, -gz, g_norm)
        # back the way it came (away from its goal), at its speed cap while the two are
        # close, down to 0 where they stop being neighbours (eq. neighborhood): out of
        # the way, then it waits
        r_min_kl = r_min_k + P[l, P_RMIN]
        closeness = 1.0 - (away - r_min_kl) / (r_max_k + P[l, P_RMAX] - r_min_kl)
        closeness = min(max(closeness, 0.0), 1.0)
        speed = P[k, P_VTUBE] if P[k, P_VTUBE] < INF else P[k, P_VCAP]
        back = h * speed * closeness
        dx = px - ckx + back * ux
        dy = py - cky + back * uy
        dz = pz - ckz + back * uz
    else:
        # Lie splitting: the pushes, then the exact goal flow (decision 2) carries the
        # pushed point, Delta = (eta - c)(1 - factor) + (p - c) factor; after t_c the
        # way back onto eta (decision 11). The goal's part is capped at the tube's
        # speed, like the pushes, so that near t_c or late it cannot drown them (a
        # tube in the dip between two wall balls would stall there)
        if not t_i < P[k, P_TC]:
            pull, keep = 1.0, 1.0
        else:
            pull, keep = 1.0 - factor, factor
        cap = h * (P[k, P_VTUBE] if P[k, P_VTUBE] < INF else P[k, P_VCAP])
        # ... and fades as an obstacle's margin comes near (to a tenth at the margin):
        # there the barrier terms of eq. cen_dynamic must dominate (they grow as
        # 1/gap^3 in the paper; capped, they would tie with the goal and a tube
        # carried by an obstacle between it and its goal would never slide off it)
        room = r_max_k - r_min_k
        if closest < room:
            cap *= 0.1 + 0.9 * max(closest, 0.0) / room
        goal = pull * g_norm
        if goal > cap:
            pull *= cap / goal
        dx = pull * gx + keep * (px - ckx)
        dy = pull * gy + keep * (py - cky)
        dz = pull * gz + keep * (pz - ckz)
    return goal_braking(dx, dy, dz, gx, gy, gz, h, P[k, P_ACAP])


@njit(**_JIT_INLINE)
def push_row(rows, m, ux, uy, uz, b, bound):
    """Append the filter row n . Delta >= b at ``m`` unless no displacement of length
    <= ``bound`` can violate it (b <= -bound); returns the new row count."""
    if b > -bound:
        rows[m, 0] = ux
        rows[m, 1] = uy
        rows[m, 2] = uz
        rows[m, 3] = b
        m += 1
    return m


@njit(**_JIT_INLINE)
def filter_rows(k, c, age, h, theta, P, obs_pos, obs_vel, obs_rad, obs_mask, ptr, idx, delta,
                forced, relative, lw, ld, w, literal, bound, rows, yield_to):
    """The half-spaces n . Delta >= b of tube k's velocity filter (decision 3), in the
    order hard (obstacles), the speed-cut slot (a row that always holds), soft
    (neighbours). Rows that no displacement of length <= ``bound`` can violate are
    left out.

    Obstacle j (eq. m_obs margin), at its position predicted from its observed
    velocity v_j (``age`` s after it was observed), takes no part: the tube alone keeps
    the gap's allowance, n . (Delta - v_j h) >= -allowance, and it keeps it to the
    obstacle's whole path over the next ``sweep_time`` (a capsule, convex: the row
    still bounds the true gap), so that it leaves a gap two obstacles are closing
    while it still can. Neighbour l (eq. m_agent margin):
    tube k may close by its own part of the pair's allowance (own_allowance; the two
    parts add up to the pair's); in a repair (``relative``) a neighbour that broke
    its part (``forced``: pushed by an obstacle) leaves k the rest of the pair's
    allowance, n . Delta >= n . Delta_l - allowance, which may mean giving way.
    Returns (rows used, hard rows)."""
    slots = obs_rad.shape[1]
    ckx, cky, ckz = c[k, 0], c[k, 1], c[k, 2]
    a_k = P[k, P_ACAP]
    r_min_k = P[k, P_RMIN]
    m = 0
    for j in range(slots):
        if not obs_mask[k, j]:
            continue
        ox, oy, oz = obstacle_at(k, j, obs_pos, obs_vel, age)
        vx, vy, vz = obs_vel[k, j, 0], obs_vel[k, j, 1], obs_vel[k, j, 2]
        # the obstacle's path over the time the tube needs to get past it: a capsule
        # from o to o + v T; its point nearest the tube
        span = sweep_time(P, k, obs_rad[k, j])
        v2 = vx * vx + vy * vy + vz * vz
        f = 0.0
        if v2 > 0.0:
            f = ((ckx - ox) * vx + (cky - oy) * vy + (ckz - oz) * vz) / (v2 * span)
            f = min(max(f, 0.0), 1.0)
        dx = ckx - (ox + f * span * vx)
        dy = cky - (oy + f * span * vy)
        dz = ckz - (oz + f * span * vz)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        ux, uy, uz = unit_or_axis(dx, dy, dz, dist)
        gap = obstacle_gap(dist, obs_rad[k, j], r_min_k)
        b = h * (ux * vx + uy * vy + uz * vz) - obstacle_allowance(gap, theta, h, a_k)
        m = push_row(rows, m, ux, uy, uz, b, bound)
    # two obstacles that leave (or will leave, within the sweep time) no room for the
    # tube between them are one obstacle to it: their hull, the segment between their
    # centres grown by the larger radius. A tube between two closing obstacles then
    # leaves sideways while it still can, and a wall of touching balls is flat
    for j in range(slots):
        if not obs_mask[k, j]:
            continue
        oxj, oyj, ozj = obstacle_at(k, j, obs_pos, obs_vel, age)
        for i in range(j + 1, slots):
            if not obs_mask[k, i]:
                continue
            oxi, oyi, ozi = obstacle_at(k, i, obs_pos, obs_vel, age)
            ex, ey, ez = oxi - oxj, oyi - oyj, ozi - ozj
            wx = obs_vel[k, i, 0] - obs_vel[k, j, 0]
            wy = obs_vel[k, i, 1] - obs_vel[k, j, 1]
            wz = obs_vel[k, i, 2] - obs_vel[k, j, 2]
            span = sweep_time(P, k, max(obs_rad[k, j], obs_rad[k, i]))
            w2 = wx * wx + wy * wy + wz * wz
            soon = 0.0
            if w2 > 0.0:
                soon = min(max(-(ex * wx + ey * wy + ez * wz) / w2, 0.0), span)
            closest = math.sqrt((ex + soon * wx) ** 2 + (ey + soon * wy) ** 2
                                + (ez + soon * wz) ** 2)
            if closest - obs_rad[k, j] - obs_rad[k, i] >= 2.0 * r_min_k:
                continue                 # the tube fits between them
            e2 = ex * ex + ey * ey + ez * ez
            f = 0.0
            if e2 > 0.0:
                f = ((ckx - oxj) * ex + (cky - oyj) * ey + (ckz - ozj) * ez) / e2
                f = min(max(f, 0.0), 1.0)
            if f == 0.0 or f == 1.0:
                continue                 # nearest to an end: that ball's own row serves
            dx = ckx - (oxj + f * ex)
            dy = cky - (oyj + f * ey)
            dz = ckz - (ozj + f * ez)
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            ux, uy, uz = unit_or_axis(dx, dy, dz, dist)
            gap = obstacle_gap(dist, max(obs_rad[k, j], obs_rad[k, i]), r_min_k)
            vqx = obs_vel[k, j, 0] + f * wx
            vqy = obs_vel[k, j, 1] + f * wy
            vqz = obs_vel[k, j, 2] + f * wz
            b = h * (ux * vqx + uy * vqy + uz * vqz) - obstacle_allowance(gap, theta, h, a_k)
            m = push_row(rows, m, ux, uy, uz, b, bound)
    hard = m + 1
    rows[m, 0] = 1.0                     # the speed-cut slot (order 2), off for now
    rows[m, 1] = 0.0
    rows[m, 2] = 0.0
    rows[m, 3] = -INF
    m += 1
    for s in range(ptr[k], ptr[k + 1]):
        l = idx[s]
        dist = _dist(c, k, l)
        gap = agent_gap(dist, r_min_k, P[l, P_RMIN])
        allow = pair_allowance(gap, theta, h, a_k + P[l, P_ACAP])
        ux, uy, uz = unit_or_axis(ckx - c[l, 0], cky - c[l, 1], ckz - c[l, 2], dist)
        if relative and forced[l] > 0.5:
            b = ux * delta[l, 0] + uy * delta[l, 1] + uz * delta[l, 2] - allow
        else:
            phi = pair_phi(literal, P, k, l, w, lw, ld, yield_to)
            b = -own_allowance(gap, theta, h, a_k, P[l, P_ACAP], phi)
        m = push_row(rows, m, ux, uy, uz, b, bound)
    return m, hard


@njit(**_JIT_INLINE)
def solve_tube(k, c, tv, age, h, theta, P, obs_pos, obs_vel, obs_rad, obs_mask, ptr, idx, dd,
               delta, forced, relative, lw, ld, w, literal, dim, rows, work, yield_to):
    """Tube k's displacement over one sub-step: the one closest to the paper's flow
    ``dd[k]`` that meets the filter rows (filter_rows) inside the tube's own ball --
    its speed cap (order 1) or its acceleration cap about its last velocity (order 2,
    whose speed cap then enters as a cut through the hard rows). A hard row the ball
    cannot meet (an obstacle that needs more than the caps allow) wins over the caps:
    the ball grows to the robot's whole authority (EMERGENCY_GROWTH x the caps), and if that is not
    enough either, the obstacle rows are met as nearly as the ball allows (safety first;
    decision 9 reports the excess).
    Writes delta[k]; returns (the filter status lp.LP_*, whether the ball had to grow)."""
    a_k = P[k, P_ACAP]
    if a_k < INF:
        ox, oy, oz = tv[k, 0] * h, tv[k, 1] * h, tv[k, 2] * h
        radius = a_k * h * h
        speed = math.sqrt(tv[k, 0] ** 2 + tv[k, 1] ** 2 + tv[k, 2] ** 2)
        cap = min(P[k, P_MAXSTEP], P[k, P_VTUBE] * h)
    else:
        ox, oy, oz = 0.0, 0.0, 0.0
        radius = min(P[k, P_MAXSTEP], P[k, P_VTUBE] * h)
        speed = 0.0
        cap = radius
    dx, dy, dz = dd[k, 0], dd[k, 1], dd[k, 2]
    status = LP_HARD
    emergency = False
    x, y, z = dx, dy, dz
    for grow in range(2):                # the ball x 1, then the robot's whole authority
        bound = math.sqrt(ox * ox + oy * oy + oz * oz) + radius
        m, hard = filter_rows(k, c, age, h, theta, P, obs_pos, obs_vel, obs_rad, obs_mask, ptr,
                              idx, delta, forced, relative, lw, ld, w, literal, bound, rows,
                              yield_to)
        status, x, y, z = filter_velocity(rows, m, hard, ox, oy, oz, radius, dx, dy, dz, dim,
                                          work)
        if a_k < INF and status != LP_HARD:
            for cut in range(2):         # the speed cap of order 2, as a cut at the result
                length = math.sqrt(x * x + y * y + z * z)
                if length <= cap * (1.0 + 1e-9):
                    break
                slot = hard - 1
                rows[slot, 0] = -x / length
                rows[slot, 1] = -y / length
                rows[slot, 2] = -z / length
                rows[slot, 3] = -cap
                s2, x2, y2, z2 = filter_velocity(rows, m, hard, ox, oy, oz, radius, dx, dy,
                                                 dz, dim, work)
                if s2 == LP_HARD:        # the obstacles need more speed: they win
                    break
                status, x, y, z = s2, x2, y2, z2
        if status != LP_HARD:
            break
        emergency = True
        if grow == 0:
            radius *= GROW_ORDER2 if a_k < INF else GROW_ORDER1
            continue
        # no displacement within the robot's authority meets every obstacle row: the
        # one whose largest violation of any row, obstacle or neighbour, is least (a
        # crossed margin still leaves the radius of eq. rad_sol its room, r_min)
        x, y, z = filter_fallback(rows, m, ox, oy, oz, radius, dx, dy, dz, dim, work)
    delta[k, 0] = x
    delta[k, 1] = y
    delta[k, 2] = z
    return status, emergency


BRAKE_SHARE_MIN = 0.25   # the smallest part of a pair's braked distance a tube takes
# numba freezes scalar globals, not a dict: the emergency growth of each order
GROW_ORDER1, GROW_ORDER2 = EMERGENCY_GROWTH[1], EMERGENCY_GROWTH[2]


# a margin counts as crossed below -CROSS_TOL x its size: the filter puts tubes on its
# boundary, where rounding leaves gaps of -1e-16 m that are touching, not crossing
CROSS_TOL = 1e-9


@njit(**_JIT)
def advance_tubes(c, tv, t, dt, substeps, P, target, dim, literal, hold, theta,
                  obs_pos, obs_vel, obs_rad, obs_mask, ptr, idx, ref, sref, built, skin, use_grid,
                  want_gaps, capped, scratch, yield_to, escape):
    """Advance all centres c (n, 3) in place from t to t + dt; obstacles observed at t
    (positions, velocities: ``obstacle_at``).

    Each sub-step of length h (docs/decisions.md #2, #3, #9, #11):
    1. the paper's flow of every tube (``paper_flow``: eq. cen_dynamic's repulsion at
       the sub-step start, the exact goal flow, goal braking), the desired
       displacement;
    2. the velocity filter of every tube (``solve_tube``, ``filter_rows``): the
       displacement nearest the desired one that keeps every barrier margin, each
       tube within its own part of each pair's allowance (independent of the order
       of the tubes); then up to FILTER_SWEEPS - 1 repair sweeps re-place every tube
       whose neighbour had to break its part (a tube pushed by an obstacle into a
       neighbour: the neighbour gives way);
    3. all tubes move; ``tv`` becomes their velocities.
    The neighbour list (``ptr``, ``idx``; reference centres ``ref``, per-tube speeds
    ``sref`` it was built for) is rebuilt when a centre moved more than skin / 2 or a
    tube became faster than its list allows (``tube_reach``). ``capped`` (n,) is
    OR-ed with the tubes the filter or a cap changed. ``scratch``: >= scratch_size(n,
    slots) floats.

    Returns (margin crossings, min obstacle gap, min agent gap, ptr, idx, ref, rebuilds,
    max speed / speed cap, max acceleration / acceleration cap, tube-steps with a pair
    part broken, tube-steps whose obstacle rows outgrew the caps); the two gap minima
    are exact over all pairs when want_gaps, else NaN.
    """
    n = c.shape[0]
    slots = obs_rad.shape[1]
    h = dt / substeps
    lw = scratch[0:n]
    ld = scratch[n:2 * n]
    w = scratch[2 * n:3 * n]
    o = 3 * n
    new = scratch[o:o + 3 * n].reshape((n, 3))
    dd = scratch[o + 3 * n:o + 6 * n].reshape((n, 3))
    delta = scratch[o + 6 * n:o + 9 * n].reshape((n, 3))
    o += 15 * n
    broke = scratch[o:o + n]
    forced = scratch[o + n:o + 2 * n]
    dirty = scratch[o + 2 * n:o + 3 * n]
    reach = scratch[o + 3 * n:o + 4 * n]
    o += 5 * n + 4 * slots
    nrows = filter_capacity(n, slots)
    rows = scratch[o:o + 4 * nrows].reshape((nrows, 4))
    work = scratch[o + 4 * nrows:o + 8 * nrows].reshape((nrows, 4))
    violations = 0
    min_obs = INF
    min_agents = INF
    rebuilds = 0
    soft = 0
    hard_fail = 0
    span_min = INF
    for k in range(n):
        span = P[k, P_RMAX] - P[k, P_RMIN]
        if span < span_min:
            span_min = span
    speed_ratio = 0.0
    accel_ratio = 0.0
    for i in range(substeps):
        t_i = t + i * h
        age = i * h
        stale = not list_still_valid(c, ref, skin, built) or outgrew_list(P, tv, sref, h)
        if stale:
            list_reach(P, tv, theta, h, sref, reach)
            ptr, idx = build_neighbour_list(c, dim, reach, skin, use_grid)
            ref = c.copy()
            built = True
            rebuilds += 1
        _log_weights(P, t_i, lw, ld, w)
        # 1. the paper's flow (and the crossings and gaps at the sub-step start)
        listed_min = INF
        last_tc = NAN
        last_h1 = NAN
        factor = 1.0
        for k in range(n):
            if P[k, P_TC] != last_tc or P[k, P_H1] != last_h1:
                last_tc = P[k, P_TC]     # one pow per group sharing (t_c, h1)
                last_h1 = P[k, P_H1]
                factor = goal_factor(last_tc, last_h1, t_i, h)
            dd[k, 0], dd[k, 1], dd[k, 2], braked = paper_flow(
                k, c, t_i, age, h, P, target, dim, literal, hold, obs_pos, obs_vel, obs_rad,
                obs_mask, ptr, idx, lw, ld, w, factor, yield_to, escape)
            if braked:
                capped[k] = True
            for j in range(slots):
                if obs_mask[k, j]:
                    ox, oy, oz = obstacle_at(k, j, obs_pos, obs_vel, age)
                    dx = c[k, 0] - ox
                    dy = c[k, 1] - oy
                    dz = c[k, 2] - oz
                    gap = obstacle_gap(math.sqrt(dx * dx + dy * dy + dz * dz), obs_rad[k, j],
                                       P[k, P_RMIN])
                    if gap < -CROSS_TOL * P[k, P_RMIN]:   # touching is not crossing
                        violations += 1
                    if gap < min_obs:
                        min_obs = gap
            for s in range(ptr[k], ptr[k + 1]):
                l = idx[s]
                if l > k:
                    gap = agent_gap(_dist(c, k, l), P[k, P_RMIN], P[l, P_RMIN])
                    if gap < -CROSS_TOL * (P[k, P_RMIN] + P[l, P_RMIN]):
                        violations += 1
                    if gap < listed_min:
                        listed_min = gap
        # 2. the velocity filter, Gauss-Seidel, then repair sweeps
        for k in range(n):
            forced[k] = 0.0
        for k in range(n):
            status, emergency = solve_tube(k, c, tv, age, h, theta, P, obs_pos, obs_vel, obs_rad,
                                           obs_mask, ptr, idx, dd, delta, forced, False, lw, ld,
                                           w, literal, dim, rows, work, yield_to)
            broke[k] = 1.0 if status != LP_FEASIBLE else 0.0
            if emergency:
                hard_fail += 1
        for k in range(n):
            forced[k] = broke[k]
        for sweep in range(FILTER_SWEEPS - 1):
            any_dirty = False
            for k in range(n):
                dirty[k] = 0.0
            for k in range(n):
                if forced[k] < 0.5:
                    continue
                for s in range(ptr[k], ptr[k + 1]):
                    l = idx[s]
                    if forced[l] > 0.5:
                        continue
                    dist = _dist(c, k, l)
                    gap = agent_gap(dist, P[k, P_RMIN], P[l, P_RMIN])
                    allow = pair_allowance(gap, theta, h, P[k, P_ACAP] + P[l, P_ACAP])
                    ux, uy, uz = unit_or_axis(c[k, 0] - c[l, 0], c[k, 1] - c[l, 1],
                                              c[k, 2] - c[l, 2], dist)
                    closing = (ux * (delta[l, 0] - delta[k, 0]) + uy * (delta[l, 1] - delta[k, 1])
                               + uz * (delta[l, 2] - delta[k, 2]))
                    if closing > allow + 1e-12:
                        dirty[l] = 1.0
                        any_dirty = True
            if not any_dirty:
                break
            for k in range(n):
                if dirty[k] > 0.5:
                    status, emergency = solve_tube(k, c, tv, age, h, theta, P, obs_pos, obs_vel,
                                                   obs_rad, obs_mask, ptr, idx, dd, delta, forced,
                                                   True, lw, ld, w, literal, dim, rows, work,
                                                   yield_to)
                    forced[k] = 1.0 if status != LP_FEASIBLE else 0.0
                    if emergency:
                        hard_fail += 1
        # 3. move
        for k in range(n):
            dx, dy, dz = delta[k, 0], delta[k, 1], delta[k, 2]
            if forced[k] > 0.5:
                soft += 1
            if (abs(dx - dd[k, 0]) + abs(dy - dd[k, 1]) + abs(dz - dd[k, 2])
                    > 1e-12 * (1.0 + abs(dd[k, 0]) + abs(dd[k, 1]) + abs(dd[k, 2]))):
                capped[k] = True
            vx, vy, vz = dx / h, dy / h, dz / h
            if P[k, P_VTUBE] < INF:
                ratio = math.sqrt(vx * vx + vy * vy + vz * vz) / P[k, P_VTUBE]
                if ratio > speed_ratio:
                    speed_ratio = ratio
            if P[k, P_ACAP] < INF:
                ax, ay, az = vx - tv[k, 0], vy - tv[k, 1], vz - tv[k, 2]
                ratio = math.sqrt(ax * ax + ay * ay + az * az) / (h * P[k, P_ACAP])
                if ratio > accel_ratio:
                    accel_ratio = ratio
            tv[k, 0] = vx
            tv[k, 1] = vy
            tv[k, 2] = vz
            new[k, 0] = c[k, 0] + dx
            new[k, 1] = c[k, 1] + dy
            new[k, 2] = c[k, 2] + dz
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
            accel_ratio, soft, hard_fail)


@njit(**_JIT_INLINE)
def ahead_of(c, target, k, l):
    """(c_l - c_k) . (eta_k - c_k): positive when tube l lies on tube k's way to its goal."""
    return ((c[l, 0] - c[k, 0]) * (target[k, 0] - c[k, 0])
            + (c[l, 1] - c[k, 1]) * (target[k, 1] - c[k, 1])
            + (c[l, 2] - c[k, 2]) * (target[k, 2] - c[k, 2]))


@njit(**_JIT)
def break_deadlocks(c, t, P, target, ptr, idx, stuck, yield_to, escape, obs_pos, obs_vel,
                    obs_rad, obs_mask):
    """The deadlock tie-break (docs/decisions.md #14). Two tubes whose barrier margins
    touch (eq. m_agent gap within a tenth of their radius room), each in the other's
    way, that have both made no progress (``stuck``: less than a quarter of the way
    that lands them on time) for STALL_TIME before their t_c are in a deadlock that
    equal shares cannot break
    (two robots at a gap that fits one): the more altruistic one by eq. SIF
    (phi_kl > 1/2), then the one with more time to go, then the one with the larger
    index, yields (``yield_to[k] = l``): its share of the pair becomes at least
    1 - TIE_SHARE (pair_phi) and instead of its goal it backs off the way it came
    (paper_flow), until l is out of its way (behind it, seen from k's goal), the two
    are apart again (beyond r_max,k + r_max,l + the larger r_max) or k's t_c has
    passed. ``stuck`` (n,) is the time each tube has made no progress (policy_step)."""
    n = c.shape[0]
    # a tube stuck beside moving obstacles (caught in a group of them, carried along)
    # leaves them along their common normal for ESCAPE_TIME (paper_flow); static ones
    # (walls) are left to the slides and to the tie-break below
    for k in range(n):
        if stuck[k] < STALL_TIME or yield_to[k] >= 0.0 or escape[k] > t or not t < P[k, P_TC]:
            continue
        for j in range(obs_rad.shape[1]):
            if not obs_mask[k, j]:
                continue
            if obs_vel[k, j, 0] == 0.0 and obs_vel[k, j, 1] == 0.0 and obs_vel[k, j, 2] == 0.0:
                continue
            dx = c[k, 0] - obs_pos[k, j, 0]
            dy = c[k, 1] - obs_pos[k, j, 1]
            dz = c[k, 2] - obs_pos[k, j, 2]
            if near_obstacle(math.sqrt(dx * dx + dy * dy + dz * dz), obs_rad[k, j], P[k, P_RMAX]):
                escape[k] = t + ESCAPE_TIME
                stuck[k] = 0.0
                break
    for k in range(n):
        l = int(yield_to[k])
        if l >= 0:
            reach = P[k, P_RMAX] + P[l, P_RMAX] + max(P[k, P_RMAX], P[l, P_RMAX])
            # l is out of k's way once it lies behind k as seen from k's goal
            if _dist(c, k, l) > reach or ahead_of(c, target, k, l) <= 0.0 \
                    or not t < P[k, P_TC]:
                yield_to[k] = -1.0
    for k in range(n):
        if stuck[k] < STALL_TIME or yield_to[k] >= 0.0 or not t < P[k, P_TC]:
            continue
        for s in range(ptr[k], ptr[k + 1]):
            l = idx[s]
            if l < k or stuck[l] < STALL_TIME or yield_to[l] >= 0.0 or not t < P[l, P_TC]:
                continue
            dist = _dist(c, k, l)
            # a deadlock: touching margins (within a tenth of their room), and each
            # in the other's way (ahead of it, seen from its goal)
            room = 0.1 * min(P[k, P_RMAX] - P[k, P_RMIN], P[l, P_RMAX] - P[l, P_RMIN])
            if agent_gap(dist, P[k, P_RMIN], P[l, P_RMIN]) > room:
                continue
            if not (ahead_of(c, target, k, l) > 0.0 and ahead_of(c, target, l, k) > 0.0):
                continue
            # who yields: the larger social index, then more time to go, then index
            if P[k, P_S] != P[l, P_S]:
                k_yields = P[k, P_S] > P[l, P_S]
            elif P[k, P_TC] != P[l, P_TC]:
                k_yields = P[k, P_TC] > P[l, P_TC]
            else:
                k_yields = k > l
            if k_yields:
                yield_to[k] = float(l)
            else:
                yield_to[l] = float(k)
            break


@njit(**_JIT)
def step_tubes_kernel(c, tv, t, dt, substeps, P, target, dim, literal, hold, theta,
                      obs_pos, obs_vel, obs_rad, obs_mask, skin, use_grid):
    """Stateless tube step (tubes.step_tubes): c (n, 3) and the tube velocities tv
    (n, 3) advanced in place.  Returns (capped (n,), violations, min obstacle gap,
    min agent gap)."""
    n = c.shape[0]
    capped = np.zeros(n, dtype=np.bool_)
    ptr = np.zeros(n + 1, dtype=np.int64)
    idx = np.zeros(1, dtype=np.int64)
    viol, min_obs, min_agents, ptr, idx, ref, _, _, _, _, _ = advance_tubes(
        c, tv, t, dt, substeps, P, target, dim, literal, hold, theta, obs_pos, obs_vel, obs_rad,
        obs_mask, ptr, idx, c, np.zeros(n), False, skin, use_grid, True, capped,
        np.empty(scratch_size(n, obs_rad.shape[1])), np.full(n, -1.0), np.zeros(n))
    return capped, viol, min_obs, min_agents


@njit(**_JIT)
def radii_kernel(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, use_grid):
    """Radii of all tubes at t (eq. rad_sol) for centres c (n, 3)."""
    n = c.shape[0]
    ptr, idx = build_neighbour_list(c, dim, P[:, P_RMAX].copy(), 0.0, use_grid)
    radii = np.empty(n)
    radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii,
                    np.empty(scratch_size(n, obs_rad.shape[1])), np.full(n, -1.0))
    return radii


@njit(**_JIT)
def control_kernel(dim, C, y, x2, c, radius, ff, p, q, mu, t, dt, low, high, delta,
                   action, r2, scratch, ratio, body, flags):
    """control.stt_control for all agents (rows of the (n, >= dim) arrays)."""
    control_rows(dim, C, y, x2, c, radius, ff, p, q, mu, t, dt, low, high, delta,
                 action, r2, scratch, ratio, body, flags)
