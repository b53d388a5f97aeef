"""Closed-form, approximation-free STT controller (eq. Control_ras), vectorised.

Stage 1 (ball-shaped tube, all agents):
    e = ||y - c|| / (r - rho),  eps = ln((1 + e)/(1 - e)),  r2 = -kappa1 eps (y - c)
Stage 2 (order-2 agents, per coordinate i):
    gamma(t) = (p - q) e^{-mu t} + q,  e2 = (x2 - r2)/gamma,
    xi2 = 4 / (gamma (1 - e2^2)),  u = -kappa2 xi2 eps2.

Discrete-time safeguards (DESIGN §3.5, §3.6): the funnel is on r - rho so the
whole body stays inside the tube; normalised errors are clipped to
[0, 1 - delta] (never NaN, never real() of a log); stage 1 is saturated so one
step cannot overshoot the centre (|r2| dt <= ||y - c||); actions are scaled
into the action box (stage 1 keeps its direction); and every step reports
which agents left their tube / funnel or were saturated.  The controller uses
only y, x2, the tube and its own gains: never f, g or w.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["ControlResult", "transformed_error", "stage1_reference", "velocity_funnel",
           "stage2_control", "scale_into_box", "clip_into_box", "stt_control"]


class ControlResult(NamedTuple):
    action: np.ndarray        # (n, d)
    r2: np.ndarray            # (n, d) stage-1 reference velocity (after limits)
    error_ratio: np.ndarray   # (n,) ||y - c|| / r   (output point vs tube)
    body_error: np.ndarray    # (n,) ||y - c|| / (r - rho), unclipped (>= 1: body left tube)
    left_tube: np.ndarray     # (n,) bool: body not strictly inside the tube
    left_funnel: np.ndarray   # (n,) bool: order 2, some |e2| >= 1
    saturated: np.ndarray     # (n,) bool: action-box scaling/clipping was active
    overshoot_limited: np.ndarray  # (n,) bool: one-step overshoot limit was active


def transformed_error(e, delta):
    """eps = ln((1 + e)/(1 - e)) with e clipped to |e| <= 1 - delta (DESIGN §3.6)."""
    e = np.clip(e, -(1.0 - delta), 1.0 - delta)
    return np.log1p(e) - np.log1p(-e), e


def stage1_reference(y, centre, radius, body_radius, kappa1, dt, delta=1e-3):
    """Stage 1 of eq. Control_ras on the body-shrunk tube (DESIGN §3.5).

    Returns (r2 (n, d), raw normalised error (n,), overshoot-limited (n,) bool).
    """
    offset = np.asarray(y, float) - np.asarray(centre, float)
    distance = np.sqrt(np.einsum("kd,kd->k", offset, offset))
    room = np.asarray(radius, float) - np.asarray(body_radius, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_raw = np.where(room > 0.0, distance / room, np.inf)   # r <= rho: body cannot fit
    eps, _ = transformed_error(e_raw, delta)
    gain = np.asarray(kappa1, float) * eps
    # |r2| dt = gain dt ||y - c|| <= ||y - c||: one step never passes the centre.
    limit = 1.0 / dt
    overshoot = gain > limit
    gain = np.minimum(gain, limit)
    return -gain[:, None] * offset, e_raw, overshoot


def velocity_funnel(t, p, q, mu):
    """gamma_z(t) = (p - q) e^{-mu t} + q, p > q > 0 (Stage z of eq. Control_ras)."""
    p, q, mu = (np.asarray(a, float) for a in (p, q, mu))
    return (p - q) * np.exp(-mu * t) + q


def stage2_control(x2, r2, gamma, kappa2, dt, delta=1e-3):
    """Stage 2 (= N for order 2) of eq. Control_ras, per coordinate.

    Returns (u (n, d), raw e2 (n, d), overshoot-limited (n,) bool).  The
    one-step limit |u_i| dt <= |x2_i - r2_i| is the stage-2 analogue of
    DESIGN §3.6 for a unit input gain (it only binds near the funnel edge).
    """
    error = np.asarray(x2, float) - np.asarray(r2, float)
    e_raw = error / gamma
    eps, e = transformed_error(e_raw, delta)
    xi = 4.0 / (gamma * (1.0 - e * e))
    u = -np.asarray(kappa2, float)[:, None] * xi * eps
    bound = np.abs(error) / dt
    overshoot = np.any(np.abs(u) > bound, axis=1)
    return np.clip(u, -bound, bound), e_raw, overshoot


def scale_into_box(u, low, high):
    """Scale each row of u by one factor in (0, 1] into [low, high] (direction kept).

    Assumes low <= 0 <= high per coordinate (a symmetric or zero-containing box).
    """
    u = np.asarray(u, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(u > high, high / u, np.where(u < low, low / u, 1.0))
    scale = np.clip(factor.min(axis=1), 0.0, 1.0)
    return u * scale[:, None], scale < 1.0


def clip_into_box(u, low, high):
    clipped = np.clip(u, low, high)
    return clipped, np.any(clipped != u, axis=1)


def stt_control(order, y, x2, centre, radius, body_radius, t, dt, action_low, action_high,
                kappa1, kappa2, p, q, mu, delta=1e-3, velocity_limit=None) -> ControlResult:
    """Control for all agents at once (eq. Control_ras, DESIGN §3.5-3.6).

    order (n,) in {1, 2}; y, x2, centre (n, d); radius, body_radius (n,);
    action_low/high (n, d); kappa1, kappa2 (n,); p, q (n, d) or (n,);
    mu (n,) or (n, d); t is the time since the funnels started.
    Order 1: action = velocity command r2.  Order 2: action = acceleration u.
    ``velocity_limit`` (n,): order 2 only, the reference r2 is scaled to this
    norm before stage 2. With a bounded acceleration, a stage-1 reference far
    above what the robot can brake from winds the velocity loop up and the
    output overshoots its tube; the paper (unbounded inputs) needs no limit.
    """
    order = np.asarray(order)
    y = np.asarray(y, float)
    n, dim = y.shape
    radius = np.asarray(radius, float)
    offset = y - np.asarray(centre, float)
    distance = np.sqrt(np.einsum("kd,kd->k", offset, offset))
    error_ratio = distance / radius

    r2, body_error, overshoot = stage1_reference(y, centre, radius, body_radius, kappa1, dt, delta)
    velocity_cmd, saturated_vel = scale_into_box(r2, action_low, action_high)

    def per_coord(a):
        a = np.asarray(a, float)
        return a[:, None] * np.ones(dim) if a.ndim == 1 else a

    gamma = velocity_funnel(t, per_coord(p), per_coord(q), per_coord(mu))
    r2_order2 = r2
    if velocity_limit is not None:
        speed = np.sqrt(np.einsum("kd,kd->k", r2, r2))
        with np.errstate(divide="ignore", invalid="ignore"):
            shrink = np.where(speed > velocity_limit, velocity_limit / speed, 1.0)
        r2_order2 = r2 * shrink[:, None]
    accel, e2, overshoot2 = stage2_control(x2, r2_order2, gamma, np.asarray(kappa2, float), dt,
                                           delta)
    accel_cmd, saturated_acc = scale_into_box(accel, action_low, action_high)

    second = order == 2
    action = np.where(second[:, None], accel_cmd, velocity_cmd)
    return ControlResult(
        action=action,
        r2=r2,
        error_ratio=error_ratio,
        body_error=body_error,
        left_tube=body_error >= 1.0,
        left_funnel=second & np.any(np.abs(e2) >= 1.0, axis=1),
        saturated=np.where(second, saturated_acc, saturated_vel),
        overshoot_limited=overshoot | (second & overshoot2),
    )
