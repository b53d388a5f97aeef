"""Feasibility before running: can the STT controller meet this task's t_c with
its bounded inputs? (docs/feasibility.md; the paper's open limitation, section
"Conclusion": feasibility conditions relating prescribed time, obstacle
velocities and actuator limits.)

``feasibility(task)`` reads only what a task spec publishes: t_c, start s and
target eta (the distance L = ||eta - s||), the action bound u_max, the known
bounds g_min, f_max, w_max of the unknown dynamics (Assumption 2 and the
disturbance) and the obstacles' speed bound.  Conditions (each failing one is a
reason):

1. authority A = g_min u_max - f_max - w_max > 0 (the input can always beat the
   drift and the disturbance, in any direction);
2. t_c >= t_min: the shortest prescribed time a tube the agent can follow needs
   (stt_env.feasibility.min_prescribed_time: order 1 (1 + detour) L / (A/2),
   order 2 (1 + detour) sqrt(6 L / (A/2)));
3. obstacles no faster than the tube: obstacle speed <= the tube speed cap
   (order 1, A/2) or <= sqrt((A/2) r_max) (order 2: the speed from which the
   tube still brakes within r_max).

These are sufficient conditions of our discrete-time design with its margins
(TUBE_SHARE = 1/2 of the authority for the tube, DETOUR = 1 (order 1) or 1.5
(order 2) times the free run again for detours), not necessary ones: a task may still succeed below t_min.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from stt_env.feasibility import TUBE_SHARE, authority, detour, min_prescribed_time, tube_limits

from .config import known_bounds

__all__ = ["Feasibility", "feasibility"]


@dataclasses.dataclass(frozen=True)
class Feasibility:
    """Result of :func:`feasibility`: ``feasible``; ``t_c_min`` the smallest
    feasible prescribed time (inf when no t_c is, per agent for a list of tasks);
    ``reasons`` one sentence per failed condition (empty when feasible)."""

    feasible: bool
    t_c_min: Any
    reasons: tuple[str, ...]

    def __bool__(self) -> bool:
        return self.feasible


def feasibility(task: Mapping[str, Any] | Sequence[Mapping[str, Any]],
                r_max: float | Sequence[float] | None = None) -> Feasibility:
    """Whether the prescribed time of ``task`` (one agent's task spec, or a list of
    them) is achievable with its bounds, the smallest t_c that is, and the reasons.

    ``r_max``: the tube's largest radius (default: the target radius), used by the
    order-2 obstacle-speed condition."""
    single = isinstance(task, Mapping)
    if not single and not (isinstance(task, Sequence) and all(isinstance(t, Mapping) for t in task)):
        raise TypeError(
            f"feasibility takes task specs (dicts), not {type(task).__name__}: a spec also carries "
            "the env's dt and the known bounds of its dynamics (g_min, f_max, w_max), which a "
            f"{type(task).__name__} does not; for an env pass "
            "[env.unwrapped.task_spec(a) for a in env.possible_agents]")
    tasks = [task] if single else list(task)
    if not tasks:
        raise ValueError("feasibility needs at least one task")
    b = known_bounds(tasks)
    a = authority(b["u_max"], b["g_min"], b["f_max"], b["w_max"])
    t_min = min_prescribed_time(b["order"], b["distance"], b["u_max"], b["g_min"], b["f_max"],
                                b["w_max"])
    speed, accel = tube_limits(b["order"], b["distance"], b["t_c"], b["u_max"], b["g_min"],
                               b["f_max"], b["w_max"])
    radius = np.array([float(tk.get("target_radius", np.inf)) for tk in tasks]) \
        if r_max is None else np.broadcast_to(np.asarray(r_max, float), (len(tasks),))
    outrun = np.where(b["order"] == 1, speed, np.sqrt(np.maximum(accel, 0.0) * radius))
    reasons = []
    for k, tk in enumerate(tasks):
        who = "" if single else f"agent {int(tk.get('index', k))}: "
        if not a[k] > 0.0:
            reasons.append(
                f"{who}no authority: g_min u_max = {b['g_min'][k] * b['u_max'][k]:.3g} does not "
                f"exceed f_max + w_max = {b['f_max'][k] + b['w_max'][k]:.3g}; no t_c is feasible")
            continue
        if b["t_c"][k] < t_min[k]:
            what = "speed" if b["order"][k] == 1 else "acceleration"
            reasons.append(
                f"{who}t_c = {b['t_c'][k]:.4g} s is below the minimum feasible t_c = "
                f"{t_min[k]:.4g} s (distance {b['distance'][k]:.3g} m at a tube {what} of "
                f"{TUBE_SHARE:.3g} x authority {a[k]:.3g}, + {float(detour(b['order'][k])):.0%} "
                f"for detours)")
        if b["obstacle_speed"][k] > outrun[k]:
            reasons.append(
                f"{who}obstacles move at up to {b['obstacle_speed'][k]:.3g} m/s, faster than the "
                f"tube can leave them ({outrun[k]:.3g} m/s); no t_c is feasible")
    t_c_min = np.where((a > 0.0) & (b["obstacle_speed"] <= outrun), t_min, np.inf)
    return Feasibility(not reasons, float(t_c_min[0]) if single else t_c_min, tuple(reasons))


def check_feasible(tasks: Sequence[Mapping[str, Any]], on_infeasible: str, r_max=None) -> Feasibility:
    """Apply the policy's ``on_infeasible`` rule: "warn" (default), "raise"
    (ValueError naming t_c and the minimum feasible value) or "ignore"."""
    if on_infeasible not in ("warn", "raise", "ignore"):
        raise ValueError(f"on_infeasible must be 'warn', 'raise' or 'ignore', got {on_infeasible!r}")
    result = feasibility(tasks, r_max)
    if result.feasible or on_infeasible == "ignore":
        return result
    worst = float(np.max(result.t_c_min))
    message = (f"STT task infeasible with its bounded inputs (t_c must be >= {worst:.4g} s"
               + ("" if math.isfinite(worst) else ": no t_c is feasible") + "): "
               + "; ".join(result.reasons))
    if on_infeasible == "raise":
        raise ValueError(message)
    import warnings

    warnings.warn(message, stacklevel=3)
    return result
