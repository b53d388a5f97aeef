"""The STT tube design's budget: how much of an agent's guaranteed authority a
tube may use, and how much time its detours need (docs/feasibility.md,
docs/decisions.md #9 and #13).

A tube may use ``TUBE_SHARE`` of the authority A (``stt_env.timing.
authority``): 0.8 for order 1, 0.75 for order 2; the rest is the controller's
margin to correct errors and to follow the tube's shrinking radius (eq.
rad_agent).  Order 2 keeps a little more (the acceleration beside the tube
cancels a position-layer disturbance that varies in time, feasibility rule 6;
with 0.8 the 3D swap with w_max = u_max / 6 was refused although it held).
Measured at STT's t_c_min on 25 fresh seeds per cell, random_swap n = 5, 10,
20, nominal, disturbance, unknown dynamics and both: 300/300 in 2D and 3D
(docs/feasibility.md).  ``DETOUR`` is the time
allowance for the manoeuvres around other tubes, relative to the free run, per
input order: order 1 (velocity input) 1, which doubles the free-run time; with
less, tubes that meet in the middle of an antipodal swap arrived late.  Order 2
(acceleration input) 1.5: a tube held back by avoidance must rebuild its speed
and then brake onto its target within the acceleration cap, and with 1 the late
tubes of crowded 3D swaps overshot their targets at t_c (Theorem 1 (i);
measured in docs/feasibility.md).

These are the controller's tuning, not facts of the task: the env never reads
them (tests/test_layers.py checks it).
"""

from __future__ import annotations

import numpy as np

from stt_env.timing import authority

TUBE_SHARE = {1: 0.8, 2: 0.75}   # fraction of the authority a tube may use, per input order
# the filter's ball grown to the whole authority when an obstacle needs it (decision 9)
EMERGENCY_GROWTH = {order: 1.0 / share for order, share in TUBE_SHARE.items()}
DETOUR = {1: 1.0, 2: 1.5}   # time allowance for avoidance manoeuvres per order, relative to the free run


def tube_share(order):
    """``TUBE_SHARE`` of each input order (1 or 2)."""
    return np.where(np.asarray(order) == 1, TUBE_SHARE[1], TUBE_SHARE[2])


def tube_limits(order, distance, t_c, u_max, g_min=1.0, f_max=0.0, w_max=0.0, share=None):
    """(max tube speed, max tube acceleration) an agent can follow.

    Order 1 (velocity input): speed share x authority, acceleration unbounded.
    Order 2 (acceleration input): acceleration share x authority; speed 4 L / t_c,
    above the 3 L / t_c peak of a goal flow with h1 t_c = 3 (eq. goal), so the
    cap only binds on detours.  inf where the bound is infinite.  ``share``: the
    tube's share of the authority (default ``tube_share(order)``)."""
    a = (tube_share(order) if share is None else share) * authority(u_max, g_min, f_max, w_max)
    order = np.asarray(order)
    speed = np.where(order == 1, a, 4.0 * np.asarray(distance, float) / np.asarray(t_c, float))
    accel = np.where(order == 1, np.inf, a)
    return speed, accel


def detour(order):
    """The detour allowance ``DETOUR`` of each input order (1 or 2)."""
    return np.where(np.asarray(order) == 1, DETOUR[1], DETOUR[2])


def min_prescribed_time(order, distance, u_max, g_min=1.0, f_max=0.0, w_max=0.0, share=None):
    """The shortest t_c a followable tube needs to cover ``distance``:
    order 1: (1 + detour) L / v with v = share x authority;
    order 2: (1 + detour) sqrt(6 L / a) with a = share x authority (the goal flow
    with h1 t_c = 3 brakes at 6 L / t_c^2 at most), detour = ``DETOUR`` of the
    order, share = ``tube_share(order)`` unless given.  inf when the authority is <= 0."""
    a = (tube_share(order) if share is None else share) * authority(u_max, g_min, f_max, w_max)
    distance = np.asarray(distance, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        free = np.where(np.asarray(order) == 1, distance / a, np.sqrt(6.0 * distance / a))
    return np.where(a > 0.0, (1.0 + detour(order)) * free, np.inf)
