"""One definition of each quantity reported about an episode.

The comparison study (``compare.run_job``), training-time validation
(``train.train_ppo.evaluate``) and the side-by-side evaluation
(``train.eval_ppo.evaluate_policy``) all read a recorded episode through
:func:`episode_metrics`; they differ only in how they aggregate and name the
columns of their tables.

=====================  =====================================================
quantity               definition
=====================  =====================================================
success                strict TRAS (the monitor): no contact, and every agent
                       in its target from its t_c to the end of the episode
collision_free         no contact (the paper's success rate)
all_reached_by_tc      every agent in its target from its t_c on (the monitor)
reached_by_tc          the fraction of agents that are
arrived                the fraction of agents that entered their target at all
arrival_over_tc        mean of reach_time / t_c over the arrived agents
reach_minus_tc         mean of reach_time - t_c over the arrived agents (s)
reach_time_mean        mean reach_time over the arrived agents (s)
deadlock               collision-free, but not every agent in its target at the end
min_clearance_agents   smallest surface gap between two bodies (m; < 0: overlap)
min_clearance_obstacles  smallest gap between a body and an obstacle (m)
act_ms_mean, _std      policy time per step for all agents (ms), the first call
                       excluded (it may load compiled kernels or warm up torch)
first_act_ms           that first call, reported apart
lateral_deviation      per agent, the largest distance of its body from the
                       straight segment from its start to its target (m)
yield_share            of a pair (k, l), k's part of their lateral deviations,
                       dev_k / (dev_k + dev_l): who gave way, to compare with
                       the paper's phi_kl = s_k / (s_k + s_l) (eq. SIF)
=====================  =====================================================

Means over arrived agents are ``None`` when no agent arrived.
"""
from __future__ import annotations

import numpy as np


def act_times(result) -> dict:
    """``act_ms_mean``, ``act_ms_std`` (the first call excluded) and ``first_act_ms``
    of a recorded episode (``None`` without any call)."""
    steady = result.steady_act_ms()
    return {
        "act_ms_mean": float(steady.mean()) if steady.size else None,
        "act_ms_std": float(steady.std()) if steady.size else None,
        "first_act_ms": float(1e3 * result.act_seconds[0]) if result.act_seconds.size else None,
    }


def episode_metrics(result, target, target_radius) -> dict:
    """The quantities above for one recorded episode
    (:class:`~stt_apps.evaluation.EpisodeResult`); ``target (n, d)`` and
    ``target_radius (n,)`` are the task's."""
    s = result.summary
    reach = np.asarray(s["reach_time"], float)
    t_c = np.asarray(s["t_c"], float)
    arrived = np.isfinite(reach)

    def over_arrived(values):
        return float(np.mean(values[arrived])) if arrived.any() else None

    final_in = np.linalg.norm(result.positions[-1] - np.asarray(target, float), axis=1) \
        <= np.asarray(target_radius, float)
    return {
        "success": bool(s["success"]),
        "collision_free": bool(s["collision_free"]),
        "all_reached_by_tc": bool(s["all_reached_by_tc"]),
        "reached_by_tc": float(np.mean(s["reached_by_tc"])),
        "arrived": float(arrived.mean()),
        "arrival_over_tc": over_arrived(reach / t_c),
        "reach_minus_tc": over_arrived(reach - t_c),
        "reach_time_mean": over_arrived(reach),
        "deadlock": bool(s["collision_free"] and not final_in.all()),
        "min_clearance_agents": float(s["min_clearance_agents"]),
        "min_clearance_obstacles": float(s["min_clearance_obstacles"]),
        **act_times(result),
    }


def lateral_deviation(positions, start, target) -> np.ndarray:
    """Per agent, the largest distance of its recorded positions ``(T, n, d)`` from the
    segment from ``start (n, d)`` to ``target (n, d)`` (a zero-length segment: from
    the start point)."""
    p = np.asarray(positions, float)
    a, b = np.asarray(start, float), np.asarray(target, float)
    ab = b - a
    length2 = np.einsum("ni,ni->n", ab, ab)
    along = np.einsum("tni,ni->tn", p - a[None], ab) / np.where(length2 > 0.0, length2, 1.0)
    along = np.clip(np.where(length2 > 0.0, along, 0.0), 0.0, 1.0)
    nearest = a[None] + along[..., None] * ab[None]
    return np.linalg.norm(p - nearest, axis=-1).max(axis=0)


def yield_share(deviation, k: int, l: int, min_total: float = 0.0) -> float | None:
    """k's share of the pair's lateral deviation, dev_k / (dev_k + dev_l); ``None`` when
    the two deviated by ``min_total`` or less together (no encounter to share)."""
    dk, dl = float(deviation[k]), float(deviation[l])
    return dk / (dk + dl) if dk + dl > max(min_total, 0.0) else None


def fmt_length(x, unit: str = "") -> str:
    """A length (m) for a table: three decimals, but small non-zero values in two
    significant digits (3.6e-05, not 0.000), round-off below 1e-9 m as 0.000 and
    ``inf`` as itself."""
    if x is None:
        return "–"
    x = float(x)
    if not np.isfinite(x):
        return f"{x}{unit}"
    if abs(x) < 1e-9:
        x = 0.0
    text = f"{x:.3f}" if x == 0.0 or abs(x) >= 0.01 else f"{x:.2g}"
    return text + unit
