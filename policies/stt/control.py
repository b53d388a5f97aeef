"""Closed-form, approximation-free STT controller (eq. Control_ras), all agents.

Stage 1 (ball-shaped tube, all agents):
    e = ||y - c|| / (r - rho),  eps = ln((1 + e)/(1 - e)),  r2 = -kappa1 eps (y - c)
Stage 2 (order-2 agents, per coordinate i):
    gamma(t) = (p - q) e^{-mu t} + q,  e2 = (x2 - r2)/gamma,
    xi2 = 4 / (gamma (1 - e2^2)),  u = -kappa2 xi2 eps2.

Discrete-time safeguards (docs/decisions.md #5, #6): the funnel is on r - rho so the
whole body stays inside the tube; normalised errors are clipped to
[0, 1 - delta] (never NaN, never real() of a log); stage 1 is saturated so one
step cannot overshoot the centre (|r2| dt <= ||y - c||); actions are scaled
into the action box (stage 1 keeps its direction); and every step reports
which agents left their tube / funnel or were saturated.  The controller uses
only y, x2, the tube and its own gains: never f, g or w.

The arithmetic lives once, in ``kernels/control.py`` (``stage1``, ``stage2_coord``,
``box_scale``, ``control_one``); the functions here are array wrappers with the
historical signatures.  ``control_reference.py`` is the per-agent oracle.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import kernels as K

__all__ = ["ControlResult", "stage1_velocity", "velocity_funnel",
           "stage2_control", "scale_into_box", "stt_control"]


class ControlResult(NamedTuple):
    action: np.ndarray        # (n, d)
    r2: np.ndarray            # (n, d) stage-1 reference velocity (after limits)
    error_ratio: np.ndarray   # (n,) ||y - c|| / r   (output point vs tube)
    body_error: np.ndarray    # (n,) ||y - c|| / (r - rho), unclipped (>= 1: body left tube)
    left_tube: np.ndarray     # (n,) bool: body not strictly inside the tube
    left_funnel: np.ndarray   # (n,) bool: order 2, some |e2| >= 1
    saturated: np.ndarray     # (n,) bool: action-box scaling/clipping was active
    overshoot_limited: np.ndarray  # (n,) bool: one-step overshoot limit was active


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _rows(a, n, dim):
    """A per-agent scalar (n,) or per-coordinate (n, d) value as (n, d)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim <= 1:
        a = np.broadcast_to(a.reshape(-1, 1) if a.ndim == 1 else a, (n, dim))
    return np.ascontiguousarray(np.broadcast_to(a, (n, dim)))


def stage1_velocity(y, centre, radius, body_radius, kappa1, dt, delta=1e-3):
    """Stage 1 of eq. Control_ras on the body-shrunk tube (docs/decisions.md #5): the
    compiled kernel's law on arrays (not an oracle; that is control_reference).

    Returns (r2 (n, d), raw normalised error (n,), overshoot-limited (n,) bool).
    """
    y = _f64(y)
    n, dim = y.shape
    vec = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float64), (n,)))
    return K.stage1_kernel(dim, y, _f64(np.broadcast_to(centre, y.shape)), vec(radius),
                           vec(body_radius), vec(kappa1), float(dt), float(delta))


def velocity_funnel(t, p, q, mu):
    """gamma_z(t) = (p - q) e^{-mu t} + q, p > q > 0 (Stage z of eq. Control_ras)."""
    p, q, mu = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (p, q, mu)))
    flat = [np.ascontiguousarray(a).reshape(-1) for a in (p, q, mu)]
    return K.funnel_kernel(float(t), *flat).reshape(p.shape)[()]


def stage2_control(x2, r2, gamma, kappa2, dt, delta=1e-3):
    """Stage 2 (= N for order 2) of eq. Control_ras, per coordinate.

    Returns (u (n, d), raw e2 (n, d), overshoot-limited (n,) bool).  The
    one-step limit |u_i| dt <= |x2_i - r2_i| is the stage-2 analogue of
    docs/decisions.md #6 for a unit input gain (it only binds near the funnel edge).
    """
    x2 = _f64(x2)
    n, _ = x2.shape
    return K.stage2_kernel(x2, _f64(np.broadcast_to(r2, x2.shape)),
                           _f64(np.broadcast_to(gamma, x2.shape)),
                           np.ascontiguousarray(np.broadcast_to(np.asarray(kappa2, np.float64), (n,))),
                           float(dt), float(delta))


def scale_into_box(u, low, high):
    """Scale each row of u by one factor in (0, 1] into [low, high] (direction kept).

    Assumes low <= 0 <= high per coordinate (a symmetric or zero-containing box).
    """
    u = _f64(u)
    return K.box_kernel(u, _f64(np.broadcast_to(low, u.shape)), _f64(np.broadcast_to(high, u.shape)))


def pack_control_params(order, body_radius, kappa1, kappa2, velocity_limit, n,
                        input_limit=None, feedforward=True, brake=None, slack=None):
    """(n, NC) matrix of the per-agent controller scalars (kernels.C_*).
    ``input_limit``: norm bound on an order-1 command (inf: none); ``brake``: order 2,
    the deceleration the stage-1 correction may count on (inf: no cap); ``slack``:
    order 2, the position-layer disturbance bound added to that cap (None: 0)."""
    out = np.empty((n, K.NC))
    out[:, K.C_BRAKE] = np.broadcast_to(np.asarray(np.inf if brake is None else brake,
                                                   np.float64), (n,))
    out[:, K.C_SLACK] = np.broadcast_to(np.asarray(0.0 if slack is None else slack, np.float64), (n,))
    ulim = np.inf if input_limit is None else input_limit
    out[:, K.C_ULIM] = np.broadcast_to(np.asarray(ulim, np.float64), (n,))
    out[:, K.C_FF] = 1.0 if feedforward else 0.0
    out[:, K.C_ORDER] = np.broadcast_to(np.asarray(order, np.float64), (n,))
    out[:, K.C_RHO] = np.broadcast_to(np.asarray(body_radius, np.float64), (n,))
    out[:, K.C_K1] = np.broadcast_to(np.asarray(kappa1, np.float64), (n,))
    out[:, K.C_K2] = np.broadcast_to(np.asarray(kappa2, np.float64), (n,))
    vlim = np.inf if velocity_limit is None else velocity_limit
    out[:, K.C_VLIM] = np.broadcast_to(np.asarray(vlim, np.float64), (n,))
    return out


def stt_control(order, y, x2, centre, radius, body_radius, t, dt, action_low, action_high,
                kappa1, kappa2, p, q, mu, delta=1e-3, velocity_limit=None,
                feedforward=None, input_limit=None, brake=None, slack=None) -> ControlResult:
    """Control for all agents at once (eq. Control_ras, docs/decisions.md #5-#6).

    order (n,) in {1, 2}; y, x2, centre (n, d); radius, body_radius (n,);
    action_low/high (n, d); kappa1, kappa2 (n,); p, q (n, d) or (n,);
    mu (n,) or (n, d); t is the time since the funnels started.
    Order 1: action = velocity command r2.  Order 2: action = acceleration u.
    ``velocity_limit`` (n,): order 2 only, the reference r2 is scaled to this
    norm before stage 2. With a bounded acceleration, a stage-1 reference far
    above what the robot can brake from winds the velocity loop up and the
    output overshoots its tube; the paper (unbounded inputs) needs no limit.
    ``feedforward`` (n, d): the tube velocity over the step, added to the stage-1
    reference (docs/decisions.md #12; None: none, the paper's law).
    ``input_limit`` (n,): order 1, the norm bound of the command (feedback first).
    ``brake`` (n,): order 2, the stage-1 correction is capped at
    sqrt(2 brake ||y - c||) + ``slack`` (n,; None: 0), slack the bound of the
    disturbance on the position layer (docs/decisions.md #12).
    """
    y = _f64(y)
    n, dim = y.shape
    params = pack_control_params(order, body_radius, kappa1, kappa2, velocity_limit, n,
                                 input_limit, feedforward is not None, brake, slack)
    ff = K.pad3(np.zeros((n, dim)) if feedforward is None else np.broadcast_to(feedforward, (n, dim)))
    action = np.empty((n, dim))
    r2 = np.empty((n, dim))
    scratch = np.empty((n, dim))
    ratio = np.empty(n)
    body = np.empty(n)
    flags = np.zeros((n, 4), dtype=np.bool_)
    K.control_kernel(dim, params, y, _f64(np.broadcast_to(x2, y.shape)),
                     _f64(np.broadcast_to(centre, y.shape)),
                     np.ascontiguousarray(np.broadcast_to(np.asarray(radius, np.float64), (n,))),
                     ff, _rows(p, n, dim), _rows(q, n, dim), _rows(mu, n, dim), float(t), float(dt),
                     _f64(np.broadcast_to(action_low, (n, dim))),
                     _f64(np.broadcast_to(action_high, (n, dim))), float(delta),
                     action, r2, scratch, ratio, body, flags)
    return ControlResult(action=action, r2=r2, error_ratio=ratio, body_error=body,
                         left_tube=flags[:, K.F_LEFT_TUBE].copy(),
                         left_funnel=flags[:, K.F_LEFT_FUNNEL].copy(),
                         saturated=flags[:, K.F_SATURATED].copy(),
                         overshoot_limited=flags[:, K.F_OVERSHOOT].copy())
