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
encounters             per pair whose bodies came within ``ENCOUNTER_REACH``
                       body-radius sums of each other: at their closest
                       approach, k's share of the two offsets from the
                       straight paths (lateral share) and of the two lags
                       behind a steady pace to the own arrival (delay share);
                       the same for every policy (:func:`encounters`)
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
    offset, _, _ = _segment_offsets(np.asarray(positions, float), np.asarray(start, float),
                                    np.asarray(target, float))
    return offset.max(axis=0)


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


ENCOUNTER_REACH = 4.0   # a pair meets when its centres come within this many (r_k + r_l)
ISOLATION = 2.0         # ... and no third body is within this many radius sums of either
TIE = 0.02              # a share this close to 1/2 is a tie, not an inversion


def _segment_offsets(points, start, target):
    """Per agent, the distance of ``points (..., n, d)`` from its start-target
    segment and the progress along it (m)."""
    ab = target - start
    length = np.linalg.norm(ab, axis=-1)
    unit = ab / np.where(length > 0.0, length, 1.0)[:, None]
    along = np.clip(np.einsum("...ni,ni->...n", points - start, unit), 0.0, length)
    offset = np.linalg.norm(points - start - along[..., None] * unit, axis=-1)
    return offset, along, length


def encounters(times, positions, start, target, body_radius, social, reach_time=None,
               t_c=None, reach: float = ENCOUNTER_REACH) -> dict:
    """Who gave way in each encounter of an episode, measured on the bodies only.

    A pair (k, l) meets when its centres come within ``reach (r_k + r_l)`` and, at
    its closest approach t*, no third body j is within ``ISOLATION (r_k + r_j)`` of
    either of them (where three touch, no share of one pair can be read off the
    bodies); at t*:

    * lateral share of k: off_k / (off_k + off_l), off the distance of a body from
      its straight start-target segment; undefined (nan) when off_k + off_l is
      below the smaller body radius (neither gave way measurably);
    * delay share of k: lag_k / (lag_k + lag_l), lag the distance a body is behind
      a steady pace that reaches its target at its own arrival (``reach_time``,
      or ``t_c`` for agents that never arrived); nan when both lag less than the
      smaller body radius.

    ``phi`` is the paper's phi_kl = s_k / (s_k + s_l) (eq. SIF) for comparison.
    Returns arrays ``pairs (m, 2)``, ``phi``, ``lateral``, ``delay``, ``t`` (m,)."""
    times = np.asarray(times, float)
    p = np.asarray(positions, float)
    start, target = np.asarray(start, float), np.asarray(target, float)
    rho = np.asarray(body_radius, float)
    s = np.asarray(social, float)
    n = p.shape[1]
    k_idx, l_idx = np.triu_indices(n, 1)
    empty = {"pairs": np.zeros((0, 2), int), "phi": np.zeros(0), "lateral": np.zeros(0),
             "delay": np.zeros(0), "t": np.zeros(0)}
    if k_idx.size == 0 or p.shape[0] == 0:
        return empty
    gap = np.linalg.norm(p[:, k_idx] - p[:, l_idx], axis=-1)            # (T, pairs)
    at = np.argmin(gap, axis=0)
    cols = np.arange(k_idx.size)
    meet = gap[at, cols] < reach * (rho[k_idx] + rho[l_idx])
    k_idx, l_idx, at = k_idx[meet], l_idx[meet], at[meet]
    if k_idx.size == 0:
        return empty
    # a third body near either of the pair at t*: not a two-body encounter
    here = p[at]                                                          # (m, n, d)
    pair_pos = here[np.arange(at.size)[:, None], np.stack([k_idx, l_idx], 1)]   # (m, 2, d)
    near = np.linalg.norm(here[:, None, :, :] - pair_pos[:, :, None, :], axis=-1)  # (m, 2, n)
    limit = ISOLATION * (np.stack([rho[k_idx], rho[l_idx]], 1)[:, :, None] + rho[None, None, :])
    crowd = near < limit
    crowd[np.arange(at.size), :, k_idx] = False
    crowd[np.arange(at.size), :, l_idx] = False
    alone = ~crowd.any(axis=(1, 2))
    k_idx, l_idx, at = k_idx[alone], l_idx[alone], at[alone]
    if k_idx.size == 0:
        return empty
    offset, along, length = _segment_offsets(p[at], start, target)    # (m, n)
    m = np.arange(k_idx.size)
    floor = np.minimum(rho[k_idx], rho[l_idx])
    ok, ol = offset[m, k_idx], offset[m, l_idx]
    lateral = np.where(ok + ol > floor, ok / np.maximum(ok + ol, 1e-300), np.nan)
    end = np.full(n, times[-1]) if t_c is None else np.broadcast_to(np.asarray(t_c, float), (n,))
    if reach_time is not None:
        arrived = np.isfinite(np.asarray(reach_time, float))
        end = np.where(arrived, np.asarray(reach_time, float), end)
    pace = np.clip((times[at][:, None] - times[0]) / np.maximum(end - times[0], 1e-9)[None], 0.0, 1.0)
    lag = np.maximum(pace * length[None] - along, 0.0)
    lk, ll = lag[m, k_idx], lag[m, l_idx]
    delay = np.where(lk + ll > floor, lk / np.maximum(lk + ll, 1e-300), np.nan)
    return {"pairs": np.stack([k_idx, l_idx], axis=1), "phi": s[k_idx] / (s[k_idx] + s[l_idx]),
            "lateral": lateral, "delay": delay, "t": times[at]}


def split_errors(phi, share, rule=None) -> dict:
    """Summary of measured shares against phi and a stated rule (``rule``: the
    expected share of each encounter, or None): ``count`` (defined shares),
    ``from_phi`` / ``from_rule`` mean |share - phi| / |share - rule| (None when
    nothing to average), ``inverted`` the fraction of unequal-index encounters
    in which the more altruistic agent gave way less (beyond ``TIE``)."""
    phi, share = np.asarray(phi, float), np.asarray(share, float)
    ok = np.isfinite(share)
    out = {"count": int(ok.sum()), "from_phi": None, "from_rule": None, "inverted": None}
    if not ok.any():
        return out
    out["from_phi"] = float(np.mean(np.abs(share[ok] - phi[ok])))
    if rule is not None:
        out["from_rule"] = float(np.mean(np.abs(share[ok] - np.asarray(rule, float)[ok])))
    unequal = ok & (np.abs(phi - 0.5) > 1e-9)
    if unequal.any():
        wrong = np.sign(share[unequal] - 0.5) * np.sign(phi[unequal] - 0.5) < 0
        out["inverted"] = float(np.mean(wrong & (np.abs(share[unequal] - 0.5) > TIE)))
    return out
