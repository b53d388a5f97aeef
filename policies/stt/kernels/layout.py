"""Index constants of the packed parameter and output arrays, jit options, packing."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


# columns of the packed per-agent tube parameters
P_TC, P_S, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_RMIN, P_RMAX, P_NU, P_B, P_FLOOR, \
    P_MAXSTEP, P_VCAP, P_LOGS, P_VTUBE, P_ACAP = range(17)
NP = 17
# columns of the packed per-agent control parameters
C_ORDER, C_RHO, C_K1, C_K2, C_VLIM, C_ULIM, C_FF, C_BRAKE, C_SLACK = range(9)
NC = 9
# Gauss-Seidel sweeps of the tube filter over the agents per sub-step (the first,
# then repairs of the pairs a forced tube could not keep; docs/decisions.md #3)
FILTER_SWEEPS = 3
# a tube's neighbour-list reach counts on its speed growing by at most its acceleration
# cap times this (s) before the list is rebuilt (kernels/advance.py, reach)
REACH_LEAD = 0.2
# the deadlock tie-break (kernels.break_deadlocks): two neighbours both still for this
# long (s) short of their targets; the one that yields gets at least 1 - TIE_SHARE
# of the pair (the paper's narrow passage: s = 0.1 / 0.9)
STALL_TIME = 0.5
TIE_SHARE = 0.1
ESCAPE_TIME = 0.5        # s a tube caught among moving obstacles heads out of them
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
# tube-sub-steps of the episode in which the velocity filter had to break a pair's part
# (soft) or could not meet an obstacle's row within the tube's caps (hard)
S_FILTER_SOFT, S_FILTER_HARD = range(23, 25)
NS = 25
# out_flags columns of the controller
F_LEFT_TUBE, F_LEFT_FUNNEL, F_SATURATED, F_OVERSHOOT = range(4)

SLIDE_TOL = 0.1          # obstacle slide turn: where it starts (tubes.SLIDE_TOL re-exports it)
SLIDE_BAND = 0.02        # ... and the cosine band over which it turns (kernels.slide_sign)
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
