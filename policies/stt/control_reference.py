"""Slow, readable per-agent reference of the STT controller (test oracle).

Eq. Control_ras agent by agent and coordinate by coordinate, with the
discrete-time safeguards of docs/decisions.md #5-#6 (body-shrunk funnel, error clip,
one-step overshoot limits, velocity limit for order 2, scaling into the action
box).  Same contract as ``control.stt_control``; never use it on a hot path.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["control_reference"]


def _eps(e, delta):
    e = min(max(e, -(1.0 - delta)), 1.0 - delta)
    return math.log((1.0 + e) / (1.0 - e)), e


def _into_box(u, low, high):
    scale = 1.0
    for ui, lo, hi in zip(u, low, high):
        if ui > hi:
            scale = min(scale, hi / ui)
        elif ui < lo:
            scale = min(scale, lo / ui)
    scale = max(scale, 0.0)
    return [scale * ui for ui in u], scale < 1.0


def _with_feedforward(r2, ff, limit):
    """Feedback first within the norm limit, then as much feed-forward as fits
    (docs/decisions.md #12)."""
    c2 = sum(v * v for v in r2)
    if c2 > limit * limit:
        return [v * limit / math.sqrt(c2) for v in r2]
    if ff is None:
        return r2
    lam = 1.0
    full = [a + b for a, b in zip(r2, ff)]
    if sum(v * v for v in full) > limit * limit:
        # largest lam in [0, 1] with ||r2 + lam ff|| = limit (a quadratic in lam)
        f2 = sum(v * v for v in ff)
        cf = sum(a * b for a, b in zip(r2, ff))
        lam = min(max((-cf + math.sqrt(max(cf * cf + f2 * (limit * limit - c2), 0.0))) / f2, 0.0), 1.0)
    return [a + lam * b for a, b in zip(r2, ff)]


def control_reference(order, y, x2, centre, radius, body_radius, t, dt, action_low, action_high,
                      kappa1, kappa2, p, q, mu, delta=1e-3, velocity_limit=None,
                      feedforward=None, input_limit=None, brake=None, slack=None):
    """Returns a dict of the ControlResult fields (arrays over agents)."""
    n, dim = np.shape(y)
    per = lambda a, k, i: float(np.asarray(a, float)[k] if np.ndim(a) == 1 else np.asarray(a, float)[k, i])
    out = {key: [] for key in ("action", "r2", "error_ratio", "body_error", "left_tube",
                               "left_funnel", "saturated", "overshoot_limited")}
    for k in range(n):
        offset = [float(y[k][i]) - float(centre[k][i]) for i in range(dim)]
        distance = math.sqrt(sum(o * o for o in offset))
        room = float(radius[k]) - float(body_radius[k])
        e = distance / room if room > 0.0 else math.inf          # funnel on r - rho
        eps, _ = _eps(e, delta)
        gain = min(float(kappa1[k]) * eps, 1.0 / dt)              # |r2| dt <= ||y - c||
        overshoot = float(kappa1[k]) * eps > 1.0 / dt
        r2 = [-gain * o for o in offset]
        ff = None if feedforward is None else [float(v) for v in feedforward[k][:dim]]
        left_funnel = False
        if int(order[k]) == 2:
            limit = math.inf if velocity_limit is None else float(velocity_limit[k])
            if brake is not None and math.isfinite(brake[k]):
                # the correction brakes within reach of the centre and can cancel
                # the position-layer disturbance (decision 12)
                cap = math.sqrt(2.0 * float(brake[k]) * distance) + \
                    (0.0 if slack is None else float(slack[k]))
                speed = math.sqrt(sum(v * v for v in r2))
                if speed > cap:
                    r2 = [v * cap / speed for v in r2]
            r2 = _with_feedforward(r2, ff, limit)
            u = []
            for i in range(dim):
                gamma = (per(p, k, i) - per(q, k, i)) * math.exp(-per(mu, k, i) * t) + per(q, k, i)
                e2_raw = (float(x2[k][i]) - r2[i]) / gamma
                eps2, e2 = _eps(e2_raw, delta)
                u.append(-float(kappa2[k]) * 4.0 / (gamma * (1.0 - e2 * e2)) * eps2)
                left_funnel = left_funnel or abs(e2_raw) >= 1.0
            # one-step limit on the vector: ||u|| dt <= ||x2 - r2|| (decision 6)
            bound = math.sqrt(sum((float(x2[k][i]) - r2[i]) ** 2 for i in range(dim))) / dt
            norm = math.sqrt(sum(v * v for v in u))
            if norm > bound:
                overshoot = True
                u = [v * bound / norm if norm > 0.0 else 0.0 for v in u]
            action, saturated = _into_box(u, action_low[k], action_high[k])
        else:
            limit = math.inf if input_limit is None else float(input_limit[k])
            before = math.sqrt(sum(v * v for v in r2))
            r2 = _with_feedforward(r2, ff, limit)
            full = None if ff is None else [a + b for a, b in zip([-gain * o for o in offset], ff)]
            at_limit = before > limit or (full is not None and r2 != full)
            action, saturated = _into_box(r2, action_low[k], action_high[k])
            saturated = saturated or at_limit
        out["action"].append(action)
        out["r2"].append(r2)
        out["error_ratio"].append(distance / float(radius[k]))
        out["body_error"].append(e)
        out["left_tube"].append(e >= 1.0)
        out["left_funnel"].append(left_funnel)
        out["saturated"].append(saturated)
        out["overshoot_limited"].append(overshoot)
    return {key: np.array(value) for key, value in out.items()}
