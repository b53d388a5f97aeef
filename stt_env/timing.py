"""What bounded actuators allow, and the default prescribed time the env poses
(docs/feasibility.md): physical facts only, no controller's tuning.

Pure functions of the *known* bounds a task publishes (``task_spec``): the
action bound ``u_max`` (||u|| <= u_max, the ball inside the action box),
``g_min`` (Assumption 2), ``f_max`` (sup ||f||) and ``w_max`` (sup ||w_z(t)||).
Along any direction d, an input u = |u| d gives

    d.(f + g u + w) >= g_min |u| - f_max - w_max          (Rayleigh-Ritz, Assumption 2)

so ``authority = g_min u_max - f_max - w_max`` is the speed (order 1) or
acceleration (order 2) an agent can always produce toward where it must go,
whatever the unknown f, g, w are.

``time_optimal`` is the lone agent's time-optimal manoeuvre over a distance L
with that authority: L / A for order 1 (full speed), 2 sqrt(L / A) for order 2
(bang-bang, from rest to rest).  A task is posed ``tightness`` k times that:
t_c = k t_opt(A).  Unless the caller gives t_c, a scenario's own value (the
paper's, where the paper gives one) stands wherever it is at least
``DEFAULT_TIGHTNESS`` t_opt(A), and is raised to that where it is not.  The
default k leaves room for the detours of a crowded swap around other agents
and obstacles; every method is measured along k by ``stt-env compare
--tightness``.  A controller's own shortest time (the STT tube design's
``policies.stt.feasibility``) is the controller's business, asked for there.
"""

from __future__ import annotations

import numpy as np

DEFAULT_TIGHTNESS = {1: 4.0, 2: 4.5}   # default t_c / t_opt(A), per input order


def authority(u_max, g_min=1.0, f_max=0.0, w_max=0.0):
    """g_min u_max - f_max - w_max: the speed (order 1) or acceleration (order 2)
    an agent can always produce in any direction (<= 0: none)."""
    return np.asarray(g_min, float) * np.asarray(u_max, float) - np.asarray(f_max, float) \
        - np.asarray(w_max, float)


def time_optimal(order, distance, authority_):
    """t_opt(A): the lone agent's time-optimal manoeuvre over ``distance`` with the
    guaranteed authority A, from rest to rest: L / A (order 1), 2 sqrt(L / A)
    (order 2).  inf where A <= 0 (no time is enough)."""
    a = np.asarray(authority_, float)
    distance = np.asarray(distance, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.asarray(order) == 1, distance / a, 2.0 * np.sqrt(distance / a))
    return np.where(a > 0.0, t, np.inf)


def lone_time_optimal(order, start, target, u_max, g_min=1.0, f_max=0.0, w_max=0.0):
    """t_opt(A) of each agent of a task: ``time_optimal`` over its distance
    ||target - start|| (rows of ``(n, d)`` arrays) with the authority its action
    bound and the known bounds leave."""
    distance = np.linalg.norm(np.asarray(target, float) - np.asarray(start, float), axis=1)
    return time_optimal(order, distance, authority(u_max, g_min, f_max, w_max))


def default_tightness(order) -> float:
    """``DEFAULT_TIGHTNESS`` of an input order (1 or 2)."""
    return DEFAULT_TIGHTNESS[int(order)]
