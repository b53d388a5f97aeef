"""Compiled (numba) kernels of the STT policy: the one fast implementation.

Everything the policy computes per env step -- the closed-form radii (eq.
rad_sol with eq. rad_agent and the shares of eq. SIF), the closed-form control
(eq. Control_ras with the safeguards of docs/decisions.md #5-#6) and the tube advance
(eq. cen_dynamic, exact goal flow, barrier gap limiter, docs/decisions.md #1-#4) --
lives here, as scalar helpers in the paper's notation plus loops over agents,
obstacles and neighbour pairs.  ``tubes.py`` and ``control.py`` keep their
public functions as thin wrappers over these kernels; ``tubes_reference.py``
and ``control_reference.py`` are the slow oracles the tests compare against.

Conventions
-----------
* Vectors are padded to 3 components (z = 0 in 2D); ``dim`` only selects the
  tangential rule of docs/decisions.md #4 and the coordinates the controller touches.
* Per-agent tube parameters come packed in one ``(n, NP)`` float array (see
  ``pack_tube_params``; column names ``P_*``).
* Float errors follow numpy (``error_model="numpy"``): x/0 = inf, never an
  exception.  Every kernel is ``cache=True``: compiled once per machine, then
  loaded from ``__pycache__``; nothing compiles at import time.

Neighbour search
----------------
Pair terms only involve neighbours (eq. neighborhood: ``||c_k - c_l|| <=
r_max,k + r_max,l``).  Candidates come from a Verlet list: every pair with
``||c_k - c_l|| <= r_max,k + r_max,l + skin`` at build time, each agent's list
sorted by index, rebuilt as soon as some centre has moved more than skin / 2
since the build (so no true neighbour can be missing).  The list is built by
brute force (all pairs) for small n and with a uniform grid (cell list, cell
size >= max_k r_max,k + max_l r_max,l + skin) for large n.  Both builders give
the same sorted lists, so every result is bitwise independent of which is used.
The few quantities that involve *all* pairs are kept exact:

* the displacement limiter looks at every agent whose gap could bind
  (gap < 2 |Delta_k| / theta); when that reach exceeds the list's guarantee the
  agent falls back to a scan over all agents (rare: a huge step);
* global minima of pair gaps (diagnostics) use an exact ring search on the grid.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# columns of the packed per-agent tube parameters
P_TC, P_S, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_RMIN, P_RMAX, P_NU, P_B, P_FLOOR, \
    P_MAXSTEP, P_VCAP, P_LOGS, P_VTUBE, P_ACAP = range(17)
NP = 17
# columns of the packed per-agent control parameters
C_ORDER, C_RHO, C_K1, C_K2, C_VLIM, C_ULIM, C_FF, C_BRAKE = range(8)
NC = 8
# cyclic projection passes of the gap limiter before its guaranteeing scale
LIMITER_PASSES = 3
ACCEL_PASSES = 3          # alternations between the acceleration cap and the gap limiter
# out_scalars of policy_step
S_VIOL, S_MIN_TUBE_GAP, S_MIN_OBS_GAP, S_MIN_RADIUS, S_MAX_RATIO, S_ANY_SAT, S_ANY_LEFT, \
    S_ANY_CAPPED, S_REBUILDS = range(9)
# ... and the episode's counters and extremes, kept up to date in place (so the
# policy does no per-step Python bookkeeping); reset with reset_episode_scalars
S_STEPS, S_SAT_STEPS, S_LEFT_STEPS, S_VIOL_TOTAL, S_CAPPED_STEPS, S_WORST_RATIO, \
    S_WORST_TUBE_GAP, S_WORST_OBS_GAP, S_WORST_RADIUS = range(9, 18)
# tube speed / acceleration against their caps (this step, episode worst) and the
# longest time a tube stood still short of its target (s)
S_SPEED_RATIO, S_ACCEL_RATIO, S_WORST_SPEED_RATIO, S_WORST_ACCEL_RATIO, S_STILL_MAX = range(18, 23)
NS = 23
# out_flags columns of the controller
F_LEFT_TUBE, F_LEFT_FUNNEL, F_SATURATED, F_OVERSHOOT = range(4)

SLIDE_TOL = 0.1          # obstacle slide blend (tubes.SLIDE_TOL re-exports it)
GRID_MIN_AGENTS = 48     # auto: brute-force neighbour lists below, uniform grid from here
INF = math.inf
NAN = math.nan

_JIT = dict(cache=True, error_model="numpy", nogil=True)
# helpers that take arrays and run per agent / per pair: inlined at numba-IR level,
# so no call (and no reference counting of their array arguments) per invocation
_JIT_INLINE = dict(_JIT, inline="always")


# ==========================================================================
# packing
# ==========================================================================
def pack_tube_params(params) -> np.ndarray:
    """(n, NP) float64 matrix of a ``tubes.TubeParams`` (columns P_*)."""
    n = params.n
    out = np.empty((n, NP))
    out[:, P_TC] = params.t_c
    out[:, P_S] = params.social
    out[:, P_H1] = params.h1
    out[:, P_H2] = params.h2
    out[:, P_H3] = params.h3
    out[:, P_HH2] = params.hhat2
    out[:, P_HH3] = params.hhat3
    out[:, P_RMIN] = params.r_min
    out[:, P_RMAX] = params.r_max
    out[:, P_NU] = params.nu
    out[:, P_B] = params.b
    out[:, P_FLOOR] = params.gap_floor
    out[:, P_MAXSTEP] = params.max_step
    out[:, P_VCAP] = params.max_avoid_speed
    out[:, P_VTUBE] = params.max_speed
    out[:, P_ACAP] = params.max_accel
    with np.errstate(divide="ignore"):
        out[:, P_LOGS] = np.log(params.social)
    return out


def reset_episode_scalars(scalars: np.ndarray) -> None:
    """Zero counters, +inf minima (the episode state policy_step accumulates)."""
    scalars[:] = 0.0
    scalars[[S_MIN_TUBE_GAP, S_MIN_OBS_GAP, S_MIN_RADIUS, S_WORST_TUBE_GAP, S_WORST_OBS_GAP,
             S_WORST_RADIUS]] = INF


def pad3(a) -> np.ndarray:
    """(..., d) -> contiguous float64 (..., 3) with zeros in the missing axes."""
    a = np.asarray(a, dtype=np.float64)
    d = a.shape[-1]
    if d == 3:
        return np.ascontiguousarray(a)
    out = np.zeros(a.shape[:-1] + (3,))
    out[..., :d] = a
    return out


def use_grid_for(n: int) -> bool:
    """Automatic choice of the neighbour-list builder."""
    return n >= GRID_MIN_AGENTS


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
    +1 unless the goal direction g is clearly behind v, then a continuous turn."""
    along = vx * gx + vy * gy + vz * gz
    scale = math.sqrt(vx * vx + vy * vy + vz * vz) * g_norm
    cos = along / scale if scale > 0.0 else 0.0
    s = 1.0 + (cos + SLIDE_TOL) / SLIDE_TOL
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
def closing_allowance(gap, fraction, h, brake):
    """Largest approach -u.Delta one sub-step of length h may make toward a barrier
    margin (docs/decisions.md #3): ``fraction`` of the gap (a sub-step never
    crosses it) and, with a finite braking rate, h sqrt(2 brake fraction gap): the
    closing speed from which the tube can still stop at deceleration ``brake``
    before it has used that fraction (so a tube with bounded acceleration is never
    asked to brake harder than it can)."""
    g = gap if gap > 0.0 else 0.0
    allow = fraction * g
    if brake < INF:
        reach = h * math.sqrt(2.0 * brake * fraction * g)
        if reach < allow:
            allow = reach
    return allow


@njit(**_JIT)
def project_closing(rows, m, dx, dy, dz):
    """Remove only the excess closing component of Delta toward each margin.

    rows[i] = (dist, ux, uy, uz, allow): for every row with approach
    a = -u.Delta > allow, Delta += (a - allow) u -- the goal and tangential
    motion go on (decision 3). Cyclic passes (each removal shortens Delta, so a
    row satisfied once can only be broken by a later removal), then one scale
    factor that makes every row hold exactly (Delta = 0 satisfies all of them).
    Returns (dx, dy, dz, changed)."""
    changed = False
    for _ in range(LIMITER_PASSES):
        moved = False
        for i in range(m):
            ux, uy, uz, allow = rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4]
            approach = -(ux * dx + uy * dy + uz * dz)
            if approach > allow:
                excess = approach - allow
                dx += excess * ux
                dy += excess * uy
                dz += excess * uz
                moved = True
        if not moved:
            break
        changed = True
    # rounding leaves a removed excess at +-1e-16 |Delta|: only a real excess scales
    slack = 1e-9 * math.sqrt(dx * dx + dy * dy + dz * dz)
    scale = 1.0
    for i in range(m):
        approach = -(rows[i, 1] * dx + rows[i, 2] * dy + rows[i, 3] * dz)
        if approach > rows[i, 4] + slack:
            ratio = rows[i, 4] / approach
            if ratio < scale:
                scale = ratio
    if scale < 1.0:
        changed = True
        dx *= scale
        dy *= scale
        dz *= scale
    return dx, dy, dz, changed


@njit(**_JIT)
def accel_within_limiter(rows, m, dx, dy, dz, vx, vy, vz, h, a_cap):
    """After the gap limiter: bring the tube's acceleration |Delta/h - v| back within
    a_cap where the margins allow it (docs/decisions.md #9).  The limiter removes the
    closing component only, so the tangential acceleration the caps allowed is kept
    on top of the braking; alternate the acceleration ball around v and the limiter's
    half-spaces (ACCEL_PASSES times), the limiter last: the margins come first, and
    a tube that must brake harder than a_cap still does (the diagnostics report it).
    Returns (dx, dy, dz)."""
    if not a_cap < INF:
        return dx, dy, dz
    reach = a_cap * h
    for _ in range(ACCEL_PASSES):
        ex = dx / h - vx
        ey = dy / h - vy
        ez = dz / h - vz
        dv = math.sqrt(ex * ex + ey * ey + ez * ez)
        if dv <= reach * (1.0 + 1e-9):
            break
        f = reach / dv
        dx = (vx + ex * f) * h
        dy = (vy + ey * f) * h
        dz = (vz + ez * f) * h
        dx, dy, dz, _ = project_closing(rows, m, dx, dy, dz)
    return dx, dy, dz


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


@njit(**_JIT)
def rate_limit(dx, dy, dz, vx, vy, vz, h, a_cap, v_cap):
    """Delta of one sub-step after the tube's acceleration cap (|Delta/h - v| <= a_cap h,
    v the tube velocity of the previous sub-step) and speed cap (|Delta| <= v_cap h):
    what a robot with bounded inputs can follow (docs/decisions.md #9).
    Returns (dx, dy, dz, changed)."""
    changed = False
    if a_cap < INF:
        ex = dx / h - vx
        ey = dy / h - vy
        ez = dz / h - vz
        dv = math.sqrt(ex * ex + ey * ey + ez * ez)
        if dv > a_cap * h:
            f = a_cap * h / dv
            dx = (vx + ex * f) * h
            dy = (vy + ey * f) * h
            dz = (vz + ez * f) * h
            changed = True
    if v_cap < INF:
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > v_cap * h:
            f = v_cap * h / length
            dx *= f
            dy *= f
            dz *= f
            changed = True
    return dx, dy, dz, changed


@njit(**_JIT)
def step_cap(scale, length, max_step):
    """|Delta| <= max_step after the gap limiter (length = |Delta| scale)."""
    if length > max_step:
        return scale * max_step / length
    return scale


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
def stage2_norm_limit(u, x2, r2, k, dim, dt):
    """Scale row k of u so that ||u|| dt <= ||x2 - r2|| (one step cannot more than
    close the velocity error): a bound on the vector, so it holds whatever
    rotation the unknown input matrix g applies (docs/decisions.md #6).
    Returns True when it bound."""
    err2 = 0.0
    u2 = 0.0
    for i in range(dim):
        e = x2[k, i] - r2[k, i]
        err2 += e * e
        u2 += u[k, i] * u[k, i]
    bound = math.sqrt(err2) / dt
    norm = math.sqrt(u2)
    if norm > bound:
        f = bound / norm if norm > 0.0 else 0.0
        for i in range(dim):
            u[k, i] *= f
        return True
    return False


@njit(**_JIT_INLINE)
def brake_correction(r2, k, dim, distance, brake):
    """Order 2: cap the stage-1 correction (the velocity relative to the tube) at
    sqrt(2 brake ||y - c||), the speed from which the guaranteed deceleration
    ``brake`` still stops the body at the tube centre.  Without it a robot with a
    weak, rotating input gain overshoots the centre and orbits it, saturated
    (docs/decisions.md #12).  Returns True when it bound."""
    if not brake < INF:
        return False
    c2 = 0.0
    for i in range(dim):
        c2 += r2[k, i] * r2[k, i]
    cap = math.sqrt(2.0 * brake * distance)
    if c2 > cap * cap:
        f = cap / math.sqrt(c2)
        for i in range(dim):
            r2[k, i] *= f
        return True
    return False


@njit(**_JIT_INLINE)
def add_feedforward(r2, k, dim, ff, use_ff, limit):
    """Stage-1 reference with the tube velocity as feed-forward, within a norm limit.

    The feedback part (already in r2[k]) comes first: scaled to ``limit`` when it
    alone exceeds it; otherwise r2 += lam ff with the largest lam in [0, 1] that
    keeps ||r2|| <= limit, so a saturated robot spends its authority on getting
    back into the tube before following it (docs/decisions.md #12).
    Returns True when the limit bound."""
    c2 = 0.0
    for i in range(dim):
        c2 += r2[k, i] * r2[k, i]
    lim2 = limit * limit
    if c2 > lim2:
        f = limit / math.sqrt(c2)
        for i in range(dim):
            r2[k, i] *= f
        return True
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
            brake_correction(r2, k, dim, distance, C[k, C_BRAKE])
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


# ==========================================================================
# neighbour lists: brute force or uniform grid (identical sorted results)
# ==========================================================================
@njit(**_JIT_INLINE)
def _dist(c, k, l):
    dx = c[k, 0] - c[l, 0]
    dy = c[k, 1] - c[l, 1]
    dz = c[k, 2] - c[l, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(**_JIT)
def build_grid(c, dim, cell, max_cells):
    """Uniform grid over the bounding box of c with cells >= ``cell`` (enlarged so that
    there are at most max_cells).  Returns (geom (7,): lo xyz, cell, nx, ny, nz),
    start (ncells + 1,), members (n,), cell coordinates (n, 3))."""
    n = c.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = INF
        hi[a] = -INF
    for k in range(n):
        for a in range(3):
            if c[k, a] < lo[a]:
                lo[a] = c[k, a]
            if c[k, a] > hi[a]:
                hi[a] = c[k, a]
    if n == 0:
        for a in range(3):
            lo[a] = 0.0
            hi[a] = 0.0
    cell = cell * (1.0 + 1e-9) + 1e-12
    while True:
        nx = int((hi[0] - lo[0]) / cell) + 1
        ny = int((hi[1] - lo[1]) / cell) + 1
        nz = int((hi[2] - lo[2]) / cell) + 1 if dim == 3 else 1
        total = nx * ny * nz
        if total <= max_cells:
            break
        cell *= max(1.05, (total / max_cells) ** (1.0 / dim))
    coords = np.empty((n, 3), dtype=np.int64)
    counts = np.zeros(total + 1, dtype=np.int64)
    lin = np.empty(n, dtype=np.int64)
    dims = (nx, ny, nz)
    for k in range(n):
        for a in range(3):
            ia = int((c[k, a] - lo[a]) / cell) if a < dim else 0
            if ia >= dims[a]:
                ia = dims[a] - 1
            if ia < 0:
                ia = 0
            coords[k, a] = ia
        lin[k] = (coords[k, 0] * ny + coords[k, 1]) * nz + coords[k, 2]
        counts[lin[k] + 1] += 1
    for i in range(total):
        counts[i + 1] += counts[i]
    members = np.empty(n, dtype=np.int64)
    fill = counts[:-1].copy()
    for k in range(n):
        members[fill[lin[k]]] = k
        fill[lin[k]] += 1
    geom = np.array([lo[0], lo[1], lo[2], cell, float(nx), float(ny), float(nz)])
    return geom, counts, members, coords


@njit(**_JIT_INLINE)
def _sort_small(a, m):
    """Insertion sort of a[:m] (neighbour lists are short)."""
    for i in range(1, m):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@njit(**_JIT_INLINE)
def _grid_candidates(c, k, r_max, skin, geom, start, members, coords, out):
    """Agents l != k in the 3^d cells around k within r_max,k + r_max,l + skin,
    written to out (sorted); returns their number."""
    nx, ny, nz = int(geom[4]), int(geom[5]), int(geom[6])
    ix, iy, iz = coords[k, 0], coords[k, 1], coords[k, 2]
    m = 0
    for gx in range(max(ix - 1, 0), min(ix + 2, nx)):
        for gy in range(max(iy - 1, 0), min(iy + 2, ny)):
            for gz in range(max(iz - 1, 0), min(iz + 2, nz)):
                cid = (gx * ny + gy) * nz + gz
                for s in range(start[cid], start[cid + 1]):
                    l = members[s]
                    if l != k and _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                        out[m] = l
                        m += 1
    _sort_small(out, m)
    return m


@njit(**_JIT)
def build_neighbour_list(c, dim, r_max, skin, use_grid):
    """Verlet list: for every k, the sorted l != k with ||c_k - c_l|| <= r_max,k +
    r_max,l + skin.  Returns (ptr (n + 1,), idx (ptr[n],)).  Two passes (count,
    fill), so no array is reallocated inside a loop."""
    n = c.shape[0]
    ptr = np.zeros(n + 1, dtype=np.int64)
    if not use_grid:
        for k in range(n):
            m = 0
            for l in range(n):
                if l != k and _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                    m += 1
            ptr[k + 1] = ptr[k] + m
        idx = np.empty(max(ptr[n], 1), dtype=np.int64)
        for k in range(n):
            m = ptr[k]
            for l in range(n):
                if l != k and _dist(c, k, l) <= r_max[k] + r_max[l] + skin:
                    idx[m] = l
                    m += 1
        return ptr, idx
    r_top = 0.0
    for k in range(n):
        if r_max[k] > r_top:
            r_top = r_max[k]
    geom, start, members, coords = build_grid(c, dim, 2.0 * r_top + skin, max(2 * n, 27))
    tmp = np.empty(n, dtype=np.int64)
    for k in range(n):
        ptr[k + 1] = ptr[k] + _grid_candidates(c, k, r_max, skin, geom, start, members, coords,
                                               tmp)
    idx = np.empty(max(ptr[n], 1), dtype=np.int64)
    for k in range(n):
        m = _grid_candidates(c, k, r_max, skin, geom, start, members, coords, tmp)
        for i in range(m):
            idx[ptr[k] + i] = tmp[i]
    return ptr, idx


@njit(**_JIT)
def list_still_valid(c, ref, skin, built):
    """True while no centre has moved more than skin / 2 since the list was built."""
    if not built:
        return False
    half2 = (0.5 * skin) ** 2
    for k in range(c.shape[0]):
        dx = c[k, 0] - ref[k, 0]
        dy = c[k, 1] - ref[k, 1]
        dz = c[k, 2] - ref[k, 2]
        if dx * dx + dy * dy + dz * dz > half2:
            return False
    return True


@njit(**_JIT)
def min_pair_gap(c, dim, a, use_grid):
    """Exact min over k < l of ||c_k - c_l|| - a_k - a_l (inf for n < 2).

    Brute force, or an exact ring search on a uniform grid: cells at Chebyshev
    distance R >= 2 are at least (R - 1) cell away, so the search around k stops
    once (R - 1) cell - a_k - max(a) >= the best gap found so far."""
    n = c.shape[0]
    best = INF
    if not use_grid:
        for k in range(n):
            for l in range(k + 1, n):
                g = _dist(c, k, l) - a[k] - a[l]
                if g < best:
                    best = g
        return best
    a_top = -INF
    for k in range(n):
        if a[k] > a_top:
            a_top = a[k]
    geom, start, members, coords = build_grid(c, dim, max(2.0 * a_top, 1e-6), max(2 * n, 27))
    cell = geom[3]
    nx, ny, nz = int(geom[4]), int(geom[5]), int(geom[6])
    r_lim = max(nx, max(ny, nz))
    for k in range(n):
        ix, iy, iz = coords[k, 0], coords[k, 1], coords[k, 2]
        for R in range(r_lim + 1):
            if R >= 2 and (R - 1) * cell * (1.0 - 1e-12) - a[k] - a_top >= best:
                break
            for gx in range(max(ix - R, 0), min(ix + R + 1, nx)):
                for gy in range(max(iy - R, 0), min(iy + R + 1, ny)):
                    for gz in range(max(iz - R, 0), min(iz + R + 1, nz)):
                        if max(abs(gx - ix), max(abs(gy - iy), abs(gz - iz))) != R:
                            continue
                        cid = (gx * ny + gy) * nz + gz
                        for s in range(start[cid], start[cid + 1]):
                            l = members[s]
                            if l > k:
                                g = _dist(c, k, l) - a[k] - a[l]
                                if g < best:
                                    best = g
    return best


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


# policy_step inputs: fpar (float parameters)
F_T, F_TCTRL, F_DT, F_SUBSTEPS, F_DIM, F_LITERAL, F_HOLD, F_THETA, F_DELTA, F_BUILT, F_SKIN, \
    F_USE_GRID = range(12)
NF = 12
# static per-agent vectors V (NV, n, 3) and outputs ov (NO, n, 3), osc (NOS, n)
V_TARGET, V_P, V_Q, V_MU, V_LOW, V_HIGH = range(6)
NV = 6
O_CENTRES, O_ACTION, O_R2, O_SCRATCH, O_FF = range(5)
NO = 5
OS_RADII, OS_RATIO, OS_BODY = range(3)
NOS = 3

# policy_step's two workspaces.  A numba call costs ~0.25 us per array argument
# (type check + unboxing) and ~1 us per returned array, more than the whole
# computation at n = 20, so the policy's state lives in one float64 and one int64
# buffer carved into these regions (views on the Python side, same views here).
W_C, W_V, W_P, W_CTRL, W_FPAR, W_REF, W_OV, W_OSC, W_SCAL, W_Y, W_X2, W_OPOS, W_ORAD, \
    W_SCRATCH, W_TV, W_STILL = range(16)
NW = 16
I_ROWS, I_COLS, I_PTR = range(3)
NI = 3
HEADER = NW + 1 + NI + 1          # the int workspace starts with both offset tables


@njit(**_JIT)
def workspace_layout(n, slots, ncols):
    """Offsets (float regions W_*: NW + 1 entries, then int regions I_*: NI + 1
    entries) of policy_step's workspaces for n agents, `slots` obstacle slots and
    ncols observation columns.  The int offsets count from the start of the int
    workspace, past this table."""
    sizes_f = np.array([3 * n, NV * n * 3, n * NP, n * NC, NF, 3 * n, NO * n * 3, NOS * n, NS,
                        3 * n, 3 * n, n * slots * 3, n * slots, scratch_size(n, slots), 3 * n,
                        2 * n])
    sizes_i = np.array([n, ncols, n + 1])
    out = np.zeros(HEADER, dtype=np.int64)
    for w in range(NW):
        out[w + 1] = out[w] + sizes_f[w]
    out[NW + 1] = HEADER
    for i in range(NI):
        out[NW + 2 + i] = out[NW + 1 + i] + sizes_i[i]
    return out


@njit(**_JIT_INLINE)
def _fregion(fws, iws, w):
    return fws[iws[w]:iws[w + 1]]


@njit(**_JIT_INLINE)
def _iregion(iws, i):
    return iws[iws[NW + 1 + i]:iws[NW + 2 + i]]


@njit(**_JIT)
def policy_step(batch, fws, iws, idx, flags, actions):
    """One whole STT policy step for all agents (STTPolicy.act).

    Inputs: ``batch`` (B, size) raw observation vectors; ``fws`` / ``iws`` the
    float and int workspaces laid out by :func:`workspace_layout`: the tube
    centres c (n, 3) at t (advanced in place), V static vectors (V_*), P tube and
    C control parameters, fpar (F_*), the neighbour list's reference centres and
    pointers, the outputs, ``rows`` (n,) the batch row of each agent (-1: absent --
    output on its centre, nothing sensed) and ``cols`` the observation columns of
    pos (d), vel (d), obs_rel_pos (M d), obs_radius (M), obs_mask (M).  ``idx`` is
    the neighbour list (capacity: its length).

    1. radii r(t) of all tubes from the centres c(t) (eq. rad_sol);
    2. control of every agent from y(t), x2(t) and Gamma(t) (eq. Control_ras);
    3. diagnostics (S_*) -> scalars;
    4. all centres advanced to t + dt (eq. cen_dynamic).
    Outputs: ov (O_*: centres at t, action, r2, scratch), osc (OS_*: radii, ||y-c||/r,
    body error), flags (n, 5): F_* and capped, ``actions`` (n, d) float32.
    Returns 0, or the length the neighbour list needs when it outgrew ``idx``
    (the caller then enlarges idx and clears F_BUILT, so the next step rebuilds).
    """
    fpar = _fregion(fws, iws, W_FPAR)
    n = int(iws[NW + 2 + I_ROWS] - iws[NW + 1 + I_ROWS])
    c = _fregion(fws, iws, W_C).reshape((n, 3))
    V = _fregion(fws, iws, W_V).reshape((NV, n, 3))
    P = _fregion(fws, iws, W_P).reshape((n, NP))
    C = _fregion(fws, iws, W_CTRL).reshape((n, NC))
    ref = _fregion(fws, iws, W_REF).reshape((n, 3))
    ov = _fregion(fws, iws, W_OV).reshape((NO, n, 3))
    osc = _fregion(fws, iws, W_OSC).reshape((NOS, n))
    scalars = _fregion(fws, iws, W_SCAL)
    y = _fregion(fws, iws, W_Y).reshape((n, 3))
    x2 = _fregion(fws, iws, W_X2).reshape((n, 3))
    rows = _iregion(iws, I_ROWS)
    cols = _iregion(iws, I_COLS)
    ptr = _iregion(iws, I_PTR)
    dim = int(fpar[F_DIM])
    t = fpar[F_T]
    substeps = int(fpar[F_SUBSTEPS])
    literal = fpar[F_LITERAL] > 0.5
    hold = fpar[F_HOLD] > 0.5
    use_grid = fpar[F_USE_GRID] > 0.5
    skin = fpar[F_SKIN]
    built = fpar[F_BUILT] > 0.5
    slots = (cols.shape[0] - 2 * dim) // (dim + 2)
    obs_pos = _fregion(fws, iws, W_OPOS).reshape((n, slots, 3))
    obs_rad = _fregion(fws, iws, W_ORAD).reshape((n, slots))
    # ---- observations -> outputs y, velocities x2 and sensed obstacles (absolute)
    obs_mask = np.zeros((n, slots), dtype=np.bool_)
    present = np.zeros(n, dtype=np.bool_)
    o_rel = 2 * dim
    o_rad = o_rel + slots * dim
    o_mask = o_rad + slots
    for k in range(n):
        r = rows[k]
        for i in range(3):
            y[k, i] = 0.0
            x2[k, i] = 0.0
        if r < 0:
            for i in range(3):
                y[k, i] = c[k, i]
            for j in range(slots):
                obs_rad[k, j] = 0.0
                for i in range(3):
                    obs_pos[k, j, i] = 0.0
            continue
        present[k] = True
        for i in range(dim):
            y[k, i] = batch[r, cols[i]]
            x2[k, i] = batch[r, cols[dim + i]]
        for j in range(slots):
            obs_mask[k, j] = batch[r, cols[o_mask + j]] > 0.5
            obs_rad[k, j] = batch[r, cols[o_rad + j]]
            for i in range(dim):
                obs_pos[k, j, i] = y[k, i] + batch[r, cols[o_rel + j * dim + i]]
    # ---- neighbour list
    rebuilds = 0
    stored = idx                     # the caller's list; a rebuilt one may not fit it
    if not list_still_valid(c, ref, skin, built):
        new_ptr, idx = build_neighbour_list(c, dim, P[:, P_RMAX].copy(), skin, use_grid)
        ptr[:] = new_ptr
        ref[:, :] = c
        built = True
        rebuilds += 1
    out_centres = ov[O_CENTRES]
    action = ov[O_ACTION]
    r2 = ov[O_R2]
    scratch = ov[O_SCRATCH]
    radii = osc[OS_RADII]
    ratio = osc[OS_RATIO]
    body = osc[OS_BODY]
    out_centres[:, :] = c
    work = _fregion(fws, iws, W_SCRATCH)
    radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii, work)
    min_radius = INF
    min_obs_gap = INF
    max_ratio = 0.0
    any_sat = False
    any_left = False
    t_ctrl = fpar[F_TCTRL]
    dt = fpar[F_DT]
    delta = fpar[F_DELTA]
    for k in range(n):
        if radii[k] < min_radius:
            min_radius = radii[k]
        for j in range(slots):
            if obs_mask[k, j]:
                dx = c[k, 0] - obs_pos[k, j, 0]
                dy = c[k, 1] - obs_pos[k, j, 1]
                dz = c[k, 2] - obs_pos[k, j, 2]
                g = math.sqrt(dx * dx + dy * dy + dz * dz) - obs_rad[k, j] - radii[k]
                if g < min_obs_gap:
                    min_obs_gap = g
    # min tube-tube gap over the pairs within reach (||c_k - c_l|| <= r_max,k + r_max,l:
    # the only pairs whose tubes can touch, as r <= r_max); +inf if there is none
    min_tube_gap = INF
    for k in range(n):
        for s in range(ptr[k], ptr[k + 1]):
            l = idx[s]
            if l > k:
                dist = _dist(c, k, l)
                if near_agent(dist, P[k, P_RMAX], P[l, P_RMAX]):
                    g = dist - radii[k] - radii[l]
                    if g < min_tube_gap:
                        min_tube_gap = g
    # the tubes move first (eq. cen_dynamic over [t, t + dt]), so the controller can
    # take their velocity over the step as feed-forward (docs/decisions.md #12)
    capped = np.zeros(n, dtype=np.bool_)
    tv = _fregion(fws, iws, W_TV).reshape((n, 3))
    viol, _, _, ptr2, idx, ref2, more, speed_ratio, accel_ratio = advance_tubes(
        c, tv, t, dt, substeps, P, V[V_TARGET], dim, literal, hold, fpar[F_THETA], obs_pos,
        obs_rad, obs_mask, ptr, idx, ref, built, skin, use_grid, False, capped, work)
    if more > 0:
        ptr[:] = ptr2
        ref[:, :] = ref2
    needed = 0
    if rebuilds + more > 0:          # store the list in use at the end for the next step
        if idx.shape[0] <= stored.shape[0]:
            stored[:idx.shape[0]] = idx
        else:
            needed = idx.shape[0]
    ff = ov[O_FF]
    still = _fregion(fws, iws, W_STILL).reshape((2, n))
    still_max = 0.0
    for k in range(n):
        moved2 = 0.0
        left2 = 0.0
        for i in range(3):
            ff[k, i] = (c[k, i] - out_centres[k, i]) / dt
            moved2 += (c[k, i] - out_centres[k, i]) ** 2
            left2 += (c[k, i] - V[V_TARGET][k, i]) ** 2
        # a tube that stood still (moved < 1e-3 r_max in the step) short of its target
        tol = 1e-3 * P[k, P_RMAX]
        if moved2 < tol * tol and left2 > tol * tol:
            still[0, k] += dt
        else:
            still[0, k] = 0.0
        if still[0, k] > still[1, k]:
            still[1, k] = still[0, k]
        if still[1, k] > still_max:
            still_max = still[1, k]
    control_rows(dim, C, y, x2, out_centres, radii, ff, V[V_P], V[V_Q], V[V_MU], t_ctrl, dt,
                 V[V_LOW], V[V_HIGH], delta, action, r2, scratch, ratio, body, flags)
    for k in range(n):
        if present[k]:
            if ratio[k] > max_ratio:
                max_ratio = ratio[k]
            any_sat = any_sat or flags[k, F_SATURATED]
            any_left = any_left or flags[k, F_LEFT_TUBE]
    any_capped = False
    for k in range(n):
        flags[k, 4] = capped[k]
        any_capped = any_capped or capped[k]
    for k in range(n):
        for i in range(dim):
            actions[k, i] = action[k, i]
    scalars[S_VIOL] = viol
    scalars[S_MIN_TUBE_GAP] = min_tube_gap
    scalars[S_MIN_OBS_GAP] = min_obs_gap
    scalars[S_MIN_RADIUS] = min_radius
    scalars[S_MAX_RATIO] = max_ratio
    scalars[S_ANY_SAT] = 1.0 if any_sat else 0.0
    scalars[S_ANY_LEFT] = 1.0 if any_left else 0.0
    scalars[S_ANY_CAPPED] = 1.0 if any_capped else 0.0
    scalars[S_REBUILDS] = rebuilds + more
    scalars[S_STEPS] += 1.0
    scalars[S_SAT_STEPS] += scalars[S_ANY_SAT]
    scalars[S_LEFT_STEPS] += scalars[S_ANY_LEFT]
    scalars[S_VIOL_TOTAL] += viol
    scalars[S_CAPPED_STEPS] += scalars[S_ANY_CAPPED]
    scalars[S_WORST_RATIO] = max(scalars[S_WORST_RATIO], max_ratio)
    scalars[S_WORST_TUBE_GAP] = min(scalars[S_WORST_TUBE_GAP], min_tube_gap)
    scalars[S_WORST_OBS_GAP] = min(scalars[S_WORST_OBS_GAP], min_obs_gap)
    scalars[S_WORST_RADIUS] = min(scalars[S_WORST_RADIUS], min_radius)
    scalars[S_SPEED_RATIO] = speed_ratio
    scalars[S_ACCEL_RATIO] = accel_ratio
    scalars[S_WORST_SPEED_RATIO] = max(scalars[S_WORST_SPEED_RATIO], speed_ratio)
    scalars[S_WORST_ACCEL_RATIO] = max(scalars[S_WORST_ACCEL_RATIO], accel_ratio)
    scalars[S_STILL_MAX] = still_max
    return needed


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
def goal_velocity_kernel(c, t, P, target):
    n = c.shape[0]
    out = np.empty_like(c)
    for k in range(n):
        g = goal_gain(P[k, P_TC], P[k, P_H1], t)
        for i in range(c.shape[1]):
            out[k, i] = g * (target[k, i] - c[k, i])
    return out


@njit(**_JIT)
def cap_speed_kernel(v, cap):
    out = np.empty_like(v)
    for k in range(v.shape[0]):
        s2 = 0.0
        for i in range(v.shape[1]):
            s2 += v[k, i] * v[k, i]
        f = speed_scale(math.sqrt(s2), cap[k])
        for i in range(v.shape[1]):
            out[k, i] = v[k, i] * f
    return out


@njit(**_JIT)
def transformed_kernel(e, delta):
    eps = np.empty_like(e)
    clipped = np.empty_like(e)
    for i in range(e.shape[0]):
        eps[i], clipped[i] = transformed(e[i], delta)
    return eps, clipped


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
