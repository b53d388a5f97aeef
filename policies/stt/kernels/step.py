"""policy_step: the policy's one compiled call per env step, and its two workspaces."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import (F_LEFT_TUBE, F_SATURATED, INF, NC, NP, NS, P_RMAX, P_TC, S_ACCEL_RATIO, S_ANY_CAPPED, S_ANY_LEFT,
                     S_ANY_SAT, S_CAPPED_STEPS, S_LEFT_STEPS, S_MAX_RATIO, S_MIN_OBS_GAP, S_MIN_RADIUS,
                     S_MIN_TUBE_GAP, S_REBUILDS, S_SAT_STEPS, S_SPEED_RATIO, S_STEPS, S_STILL_MAX, S_VIOL,
                     S_VIOL_TOTAL, S_WORST_ACCEL_RATIO, S_WORST_OBS_GAP, S_WORST_RADIUS, S_WORST_RATIO,
                     S_WORST_SPEED_RATIO, S_WORST_TUBE_GAP, S_FILTER_SOFT, S_FILTER_HARD, _JIT, _JIT_INLINE)
from .scalar import near_agent
from .control import control_rows
from .grid import _dist, build_neighbour_list, list_still_valid
from .advance import advance_tubes, break_deadlocks, list_reach, outgrew_list, radii_from_list, scratch_size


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
    W_SCRATCH, W_TV, W_STILL, W_SREF, W_OVEL, W_YIELD, W_ESCAPE = range(20)
NW = 20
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
                        3 * n, n, n * slots * 3, n, n])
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
    pos (d), vel (d), obs_rel_pos (M d), obs_rel_vel (M d), obs_radius (M), obs_mask (M).  ``idx`` is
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
    slots = (cols.shape[0] - 2 * dim) // (2 * dim + 2)
    obs_pos = _fregion(fws, iws, W_OPOS).reshape((n, slots, 3))
    obs_vel = _fregion(fws, iws, W_OVEL).reshape((n, slots, 3))
    obs_rad = _fregion(fws, iws, W_ORAD).reshape((n, slots))
    # ---- observations -> outputs y, velocities x2 and sensed obstacles (absolute)
    obs_mask = np.zeros((n, slots), dtype=np.bool_)
    present = np.zeros(n, dtype=np.bool_)
    o_rel = 2 * dim
    o_vel = o_rel + slots * dim
    o_rad = o_vel + slots * dim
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
                    obs_vel[k, j, i] = 0.0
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
                obs_vel[k, j, i] = x2[k, i] + batch[r, cols[o_vel + j * dim + i]]
    # ---- neighbour list
    rebuilds = 0
    stored = idx                     # the caller's list; a rebuilt one may not fit it
    tv = _fregion(fws, iws, W_TV).reshape((n, 3))
    sref = _fregion(fws, iws, W_SREF)
    h = fpar[F_DT] / substeps
    if not list_still_valid(c, ref, skin, built) or outgrew_list(P, tv, sref, h):
        reach = np.empty(n)
        list_reach(P, tv, fpar[F_THETA], h, sref, reach)
        new_ptr, idx = build_neighbour_list(c, dim, reach, skin, use_grid)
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
    yield_to = _fregion(fws, iws, W_YIELD)
    radii_from_list(c, t, P, dim, literal, obs_pos, obs_rad, obs_mask, ptr, idx, radii, work,
                    yield_to)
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
    viol, _, _, ptr2, idx, ref2, more, speed_ratio, accel_ratio, soft, hard = advance_tubes(
        c, tv, t, dt, substeps, P, V[V_TARGET], dim, literal, hold, fpar[F_THETA], obs_pos,
        obs_vel, obs_rad, obs_mask, ptr, idx, ref, sref, built, skin, use_grid, False, capped, work,
        yield_to, _fregion(fws, iws, W_ESCAPE))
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
    still = _fregion(fws, iws, W_STILL).reshape((3, n))
    still_max = 0.0
    for k in range(n):
        moved2 = 0.0
        left2 = 0.0
        before2 = 0.0
        for i in range(3):
            ff[k, i] = (c[k, i] - out_centres[k, i]) / dt
            moved2 += (c[k, i] - out_centres[k, i]) ** 2
            left2 += (c[k, i] - V[V_TARGET][k, i]) ** 2
            before2 += (out_centres[k, i] - V[V_TARGET][k, i]) ** 2
        # a tube that stood still (moved < 1e-3 r_max in the step) short of its target;
        # creeping in on schedule is not standing still: before t_c a tube counts only
        # when it moves at less than half the straight-line speed left / (t_c - t)
        # that lands it on its target at t_c (the goal flow of eq. goal lands at 1.1-3 x
        # that speed)
        tol = 1e-3 * P[k, P_RMAX]
        to_go = P[k, P_TC] - (t + dt)
        if moved2 < tol * tol and left2 > tol * tol and \
                (to_go <= 0.0 or 4.0 * moved2 * to_go * to_go < left2 * dt * dt):
            still[0, k] += dt
        else:
            still[0, k] = 0.0
        if still[0, k] > still[1, k]:
            still[1, k] = still[0, k]
        if still[1, k] > still_max:
            still_max = still[1, k]
        # stuck: before t_c and short of its target, it came less than a quarter of the
        # straight-line way that lands it on time closer to its target (kernels.
        # break_deadlocks: creeping past each other in a gap is no progress either)
        left = math.sqrt(left2)
        if to_go > 0.0 and left > tol and \
                4.0 * (math.sqrt(before2) - left) * to_go < left * dt:
            still[2, k] += dt
        else:
            still[2, k] = 0.0
    break_deadlocks(c, t + dt, P, V[V_TARGET], ptr, idx, still[2], yield_to,
                    _fregion(fws, iws, W_ESCAPE), obs_pos, obs_vel, obs_rad, obs_mask)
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
    scalars[S_FILTER_SOFT] += soft
    scalars[S_FILTER_HARD] += hard
    return needed
