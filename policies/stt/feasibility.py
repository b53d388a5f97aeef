"""Feasibility before running: can the STT controller meet this task's t_c with
its bounded inputs? (docs/feasibility.md; the paper's open limitation, section
"Conclusion": feasibility conditions relating prescribed time, obstacle
velocities and actuator limits.)

``feasibility(task)`` reads only what a task spec publishes: t_c, start s and
target eta (the distance L = ||eta - s||), the action bound u_max, the known
bounds g_min, f_max, w_max, w_rate_max of the unknown dynamics (Assumption 2
and the disturbance), the body radius and the obstacles' published facts
(speed bound, narrowest static gap, coverage). Conditions (each failing one is a
reason, named by its rule):

1. authority A = g_min u_max - f_max - w_max > 0 (the input can always beat the
   drift and the disturbance, in any direction);
2. t_c >= t_min: the shortest prescribed time a tube the agent can follow needs
   (policies.stt.budget.min_prescribed_time: order 1 (1 + detour) L / (0.8 A)
   = 2.5 t_opt(A), order 2 (1 + detour) sqrt(6 L / (0.75 A)) = 3.54 t_opt(A));
3. obstacles slow enough to leave: obstacle speed <= OBSTACLE_SHARE A = A/2
   (order 1) or <= sqrt((A/2) r_max) (order 2: the speed from which the
   tube still brakes within r_max);
4. passages wide enough: the narrowest static gap holds the smallest tube the
   controller builds, PASSAGE_FILL x gap / 2 >= body radius + funnel margin
   (policies.stt.config.smallest_r_min);
5. obstacles no denser than COVERAGE_MAX of the workspace (the densest
   measured layouts, docs/feasibility.md);
6. order 2, a disturbance that varies in time: the position-layer disturbance
   of eq. sysdyn_ind changes at up to w_rate_max, which the acceleration left
   beside the tube, (1 - tube_share) A, cannot always cancel; the body then
   lags its tube by up to (w_max - a_free / Omega) / Omega, Omega =
   w_rate_max / w_max, which must stay within LAG_SHARE of the body radius;
7. order 2, dense swaps: at most ORDER2_CROWD[dim] agents whose straight
   start-target paths pass through one cell of side 2 r_max (``path_crowding``;
   the largest measured that acceleration-limited tubes cross in time and
   disjoint: 5 in 2D, 20 in 3D, docs/feasibility.md). Checked on a list of
   specs (one spec alone does not know the others' paths).

These are sufficient conditions of our discrete-time design with its margins
(TUBE_SHARE = 0.8 (order 1) or 0.75 (order 2) of the authority for the tube, DETOUR = 1 (order 1) or 1.5
(order 2) times the free run again for detours), not necessary ones: a task may
still succeed below t_min.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from stt_env.timing import authority

from .budget import detour, min_prescribed_time, tube_share
from .config import PASSAGE_FILL, auto_r_max_and_margin, known_bounds, smallest_r_min

__all__ = ["Feasibility", "feasibility", "feasible_t_c", "COVERAGE_MAX", "LAG_SHARE", "OBSTACLE_SHARE", "ORDER2_CROWD", "disturbance_lag", "path_crowding"]

COVERAGE_MAX = 0.05   # obstacle area (volume) share of the workspace accepted (rule 5)
LAG_SHARE = 0.5       # order 2: the disturbance lag may use this much of the body radius (rule 6)
OBSTACLE_SHARE = 0.5  # rule 3: obstacles slower than this share of the authority (speed or braking)
ORDER2_CROWD = {2: 5, 3: 20}   # order 2: most paths through one cell accepted, per dimension (rule 7)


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
    radius = np.array([float(tk.get("target_radius", np.inf)) for tk in tasks]) \
        if r_max is None else np.broadcast_to(np.asarray(r_max, float), (len(tasks),))
    # rule 3 keeps the margin of the former half share: with the tube's whole share the
    # body has too little left to correct among moving obstacles (docs/feasibility.md)
    escape = OBSTACLE_SHARE * np.maximum(a, 0.0)
    outrun = np.where(b["order"] == 1, escape, np.sqrt(escape * radius))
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
                f"{float(tube_share(b['order'][k])):.3g} x authority {a[k]:.3g}, + "
                f"{float(detour(b['order'][k])):.0%} "
                f"for detours)")
        if b["obstacle_speed"][k] > outrun[k]:
            reasons.append(
                f"{who}obstacles move at up to {b['obstacle_speed'][k]:.3g} m/s, faster than the "
                f"tube can leave them ({outrun[k]:.3g} m/s); no t_c is feasible")
    lag = disturbance_lag(b["order"], a, b["w_max"], b["w_rate_max"])
    try:
        floor = smallest_r_min(tasks)
    except ValueError:          # a lone spec without start/target radius: no auto tube
        floor = np.asarray(b["rho"], float)
    passable = 0.5 * PASSAGE_FILL * b["static_gap"]
    crowd = path_crowding(tasks) if len(tasks) > 1 else np.ones(1, int)
    crowd_max = np.array([ORDER2_CROWD.get(int(tk.get("dim", len(tk["start"]))), 0) for tk in tasks])
    for k, tk in enumerate(tasks):
        who = "" if single else f"agent {int(tk.get('index', k))}: "
        if not a[k] > 0.0:
            continue
        if passable[k] < floor[k]:
            reasons.append(
                f"{who}passage too narrow: the narrowest static gap {b['static_gap'][k]:.3g} m holds "
                f"a tube of radius {passable[k]:.3g} m at most ({PASSAGE_FILL:.0%} of it), below the "
                f"body and funnel margin {floor[k]:.3g} m; no t_c is feasible")
        if b["obstacle_coverage"][k] > COVERAGE_MAX:
            reasons.append(
                f"{who}obstacles too dense: they cover {b['obstacle_coverage'][k]:.1%} of the "
                f"workspace, above the {COVERAGE_MAX:.0%} this controller is measured on")
        if lag[k] > LAG_SHARE * b["rho"][k]:
            reasons.append(
                f"{who}disturbance too fast for order 2: w changes at up to "
                f"{b['w_rate_max'][k]:.3g} m/s^2, the acceleration left beside the tube is "
                f"{(1.0 - float(tube_share(2))) * a[k]:.3g} m/s^2; the body lags its tube by up to "
                f"{lag[k]:.3g} m, above {LAG_SHARE:.0%} of its radius {b['rho'][k]:.3g} m")
        if b["order"][k] == 2 and crowd[k] > crowd_max[k]:
            reasons.append(
                f"{who}dense order-2 swap: {crowd[k]} agents' paths cross one spot, more than "
                f"the {crowd_max[k]} acceleration-limited tubes are measured to cross in time "
                "in this dimension")
    hopeless = ~(a > 0.0) | (b["obstacle_speed"] > outrun) | (passable < floor) \
        | (b["obstacle_coverage"] > COVERAGE_MAX) | (lag > LAG_SHARE * b["rho"]) \
        | ((b["order"] == 2) & (crowd > crowd_max))
    t_c_min = np.where(hopeless, np.inf, t_min)
    return Feasibility(not reasons, float(t_c_min[0]) if single else t_c_min, tuple(reasons))


def feasible_t_c(tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """STT's own prescribed times for a team: each agent's t_c raised to the
    ``t_c_min`` of :func:`feasibility` (rule 2, the tube's time budget) where it is
    below, one common value where the team's t_c is common, rounded up to 0.1 s.
    For an env that poses STT's minimum instead of the policy-neutral default::

        specs = scenarios.specs("random_swap", 2, seed, known_bounds=bounds)
        env = nav2d_v0.parallel_env(scenario="random_swap", t_c=feasible_t_c(specs), ...)

    ``ValueError`` when some condition other than time fails (no t_c helps)."""
    result = feasibility(list(tasks))
    t_min = np.asarray(result.t_c_min, float)
    if not np.all(np.isfinite(t_min)):
        raise ValueError("no t_c makes this task feasible for STT: " + "; ".join(result.reasons))
    t_c = np.array([float(tk["t_c"]) for tk in tasks])
    need = np.ceil(t_min * 10.0 - 1e-9) / 10.0
    if np.ptp(t_c) == 0.0:
        return np.full(len(t_c), max(float(t_c[0]), float(need.max())))
    return np.maximum(t_c, need)


def path_crowding(tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """Per agent, the most agents whose straight start-target paths (sampled every
    r_max / 2) pass through one cell of side 2 r_max that agent k's path crosses
    (``max r_max`` of the auto rule, the tubes' size). An antipodal swap of n
    agents gives n; linear in the total path length."""
    starts = np.array([np.asarray(tk["start"], float) for tk in tasks])
    targets = np.array([np.asarray(tk["target"], float) for tk in tasks])
    try:
        cell = 2.0 * float(np.max(auto_r_max_and_margin(tasks)[0]))
    except ValueError:
        return np.ones(len(tasks), int)
    length = np.linalg.norm(targets - starts, axis=1)
    samples = np.maximum(np.ceil(2.0 * length / (0.5 * cell)).astype(int), 1) + 1
    owner = np.repeat(np.arange(len(tasks)), samples)
    first = np.cumsum(samples) - samples
    frac = (np.arange(owner.size) - first[owner]) / (samples[owner] - 1).clip(min=1)
    points = starts[owner] + frac[:, None] * (targets - starts)[owner]
    keys = np.floor(points / cell).astype(np.int64)
    _, cell_id = np.unique(keys, axis=0, return_inverse=True)
    pairs = np.unique(np.stack([cell_id.ravel(), owner], axis=1), axis=0)   # (cell, agent) once
    per_cell = np.bincount(pairs[:, 0])
    crowd = np.zeros(len(tasks), int)
    np.maximum.at(crowd, pairs[:, 1], per_cell[pairs[:, 0]])
    return crowd


def disturbance_lag(order, a, w_max, w_rate_max):
    """Order 2: how far the position-layer disturbance of eq. sysdyn_ind can push a
    body from its tube when its rate exceeds the acceleration left beside the tube.

    A wave of amplitude w_max and frequency Omega = w_rate_max / w_max needs an
    acceleration w_max Omega to cancel; with a_free = (1 - tube_share) A the body's
    velocity follows a wave of amplitude a_free / Omega, and the rest moves the body
    by (w_max - a_free / Omega) / Omega. 0 for order 1 (the input acts on the
    position layer itself) and without disturbance."""
    order, a = np.asarray(order), np.asarray(a, float)
    w_max, w_rate_max = np.asarray(w_max, float), np.asarray(w_rate_max, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        omega = np.where(w_max > 0.0, w_rate_max / w_max, 0.0)
        a_free = (1.0 - tube_share(2)) * np.maximum(a, 0.0)
        lag = np.where(omega > 0.0, np.maximum(w_max - a_free / omega, 0.0) / omega, 0.0)
    return np.where(order == 2, lag, 0.0)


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
