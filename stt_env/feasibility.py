"""What bounded actuators allow: the guaranteed authority of an agent and the
shortest prescribed time a tube it can follow needs (docs/feasibility.md).

Pure functions of the *known* bounds a task publishes (``task_spec``): the
action bound ``u_max`` (the controller keeps ||u|| <= u_max, the ball inside
the action box), ``g_min`` (Assumption 2), ``f_max`` (sup ||f||) and ``w_max``
(sup ||w_z(t)||).  Along any direction d, an input u = |u| d gives

    d.(f + g u + w) >= g_min |u| - f_max - w_max          (Rayleigh-Ritz, Assumption 2)

so ``authority = g_min u_max - f_max - w_max`` is the speed (order 1) or
acceleration (order 2) an agent can always produce toward its tube, whatever
the unknown f, g, w are.  A tube may use ``TUBE_SHARE`` = 1/2 of it; the rest
is the controller's margin to correct errors and to follow the tube's shrinking
radius (eq. rad_agent; the braking-aware gap limiter keeps tubes from closing
on each other at full speed).  ``DETOUR`` is the time allowance for the
manoeuvres around other tubes, relative to the free run, per input order:
order 1 (velocity input) 1, which doubles the free-run time; with less, tubes
that meet in the middle of an antipodal swap arrived late.  Order 2
(acceleration input) 1.5: a tube held back by avoidance must rebuild its speed
and then brake onto its target within the acceleration cap, and with 1 the
late tubes of crowded 3D swaps overshot their targets at t_c (Theorem 1 (i);
measured in docs/feasibility.md).

Scenarios use these to give defaults that a bounded controller can meet; the
STT policy's ``feasibility`` check adds its own conditions on top.
"""

from __future__ import annotations

import numpy as np

TUBE_SHARE = 0.5        # fraction of the authority a tube may use (see above)
DETOUR = {1: 1.0, 2: 1.5}   # time allowance for avoidance manoeuvres per order, relative to the free run


def authority(u_max, g_min=1.0, f_max=0.0, w_max=0.0):
    """g_min u_max - f_max - w_max: the speed (order 1) or acceleration (order 2)
    an agent can always produce in any direction (<= 0: none)."""
    return np.asarray(g_min, float) * np.asarray(u_max, float) - np.asarray(f_max, float) \
        - np.asarray(w_max, float)


def tube_limits(order, distance, t_c, u_max, g_min=1.0, f_max=0.0, w_max=0.0,
                share=TUBE_SHARE):
    """(max tube speed, max tube acceleration) an agent can follow.

    Order 1 (velocity input): speed share x authority, acceleration unbounded.
    Order 2 (acceleration input): acceleration share x authority; speed 4 L / t_c,
    above the 3 L / t_c peak of a goal flow with h1 t_c = 3 (eq. goal), so the
    cap only binds on detours.  inf where the bound is infinite."""
    a = share * authority(u_max, g_min, f_max, w_max)
    order = np.asarray(order)
    speed = np.where(order == 1, a, 4.0 * np.asarray(distance, float) / np.asarray(t_c, float))
    accel = np.where(order == 1, np.inf, a)
    return speed, accel


def detour(order):
    """The detour allowance ``DETOUR`` of each input order (1 or 2)."""
    return np.where(np.asarray(order) == 1, DETOUR[1], DETOUR[2])


def min_prescribed_time(order, distance, u_max, g_min=1.0, f_max=0.0, w_max=0.0,
                        share=TUBE_SHARE):
    """The shortest t_c a followable tube needs to cover ``distance``:
    order 1: (1 + detour) L / v with v = share x authority;
    order 2: (1 + detour) sqrt(6 L / a) with a = share x authority (the goal flow
    with h1 t_c = 3 brakes at 6 L / t_c^2 at most), detour = ``DETOUR`` of the
    order.  inf when the authority is <= 0."""
    a = share * authority(u_max, g_min, f_max, w_max)
    distance = np.asarray(distance, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        free = np.where(np.asarray(order) == 1, distance / a, np.sqrt(6.0 * distance / a))
    return np.where(a > 0.0, (1.0 + detour(order)) * free, np.inf)
