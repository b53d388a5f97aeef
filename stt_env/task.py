"""The TRAS task of a socially aware multi-agent system (paper Def. satras).

A :class:`Task` holds, as arrays over agents, everything a scenario decides:
start and target balls (eq. start_state, targ_state), prescribed times
``t_c``, social awareness indices ``s_a`` (eq. social_mas), body radii,
system order and action bounds, plus the obstacles and the arena. It is
plain data; :func:`validate_task` checks the paper's assumptions that do not
depend on a particular controller.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from .obstacles import ObstacleSet
from .spatial import ball_overlaps


class TaskSpec(TypedDict):
    """What a policy may know of one agent's task besides its observations: the one
    definition the env writes (:meth:`Task.agent_spec`, ``env.unwrapped.task_spec``)
    and every policy reads."""

    index: int                  # the agent's row
    scenario: str               # scenario name (STT picks its preset by it)
    dim: int
    start: np.ndarray           # (dim,) centre s of the start ball
    start_radius: float         # d_S
    target: np.ndarray          # (dim,) centre eta of the target ball
    target_radius: float        # d_T
    t_c: float                  # prescribed time
    social: float               # social awareness index s in (0, 1)
    body_radius: float          # rho
    order: int                  # 1: velocity input, 2: acceleration input
    action_low: np.ndarray      # (dim,) action box
    action_high: np.ndarray
    dt: float                   # env step (s)
    sensing_range: float
    g_min: float                # known bounds (Assumption 2; 1 / 0 / 0 when nominal)
    f_max: float                # sup ||f||
    w_max: float                # sup ||w_z(t)||
    w_rate_max: float           # sup ||dw_z/dt||
    obstacle_speed: float       # bound on every obstacle's speed
    obstacle_radius: float      # the largest obstacle radius (0 without obstacles)
    static_gap: float           # the narrowest passage between static obstacles (inf: none)
    obstacle_coverage: float    # moving obstacles' share of the workspace (area / volume)
    n_agents: int               # agents in the task


@dataclass
class Task:
    """A TRAS task for ``n`` agents in ``dim`` dimensions (arrays over agents)."""

    name: str
    dim: int
    start: np.ndarray  # (n, dim) centres s^(k) of the start balls
    start_radius: np.ndarray  # (n,) d_S^(k)
    target: np.ndarray  # (n, dim) centres eta^(k) of the target balls
    target_radius: np.ndarray  # (n,) d_T^(k)
    t_c: np.ndarray  # (n,) prescribed completion times
    social: np.ndarray  # (n,) social awareness indices in (0, 1)
    body_radius: np.ndarray  # (n,) physical radius rho of each robot
    order: int  # strict-feedback order N (1: velocity input, 2: acceleration input)
    action_bound: np.ndarray  # (n,) symmetric per-coordinate bound |u_i| <= bound
    obstacles: ObstacleSet
    horizon: float  # episode length in seconds
    sensing_range: float  # agents and obstacles within this range are observed
    bounds: np.ndarray | None = None  # (2, dim) arena box [lo, hi] or None
    walls: bool = False  # physical arena walls (2D world only)
    meta: dict = field(default_factory=dict)  # scenario parameters, for reports
    _facts: dict | None = field(default=None, repr=False, compare=False)

    @property
    def n_agents(self) -> int:
        return int(self.start.shape[0])

    def agent_spec(self, k: int, dt: float, *, g_min: float = 1.0, f_max: float = 0.0,
                   w_max: float = 0.0, w_rate_max: float = 0.0) -> TaskSpec:
        """The per-agent spec a policy may read (``env.unwrapped.task_spec(agent)``).

        ``g_min``, ``f_max`` and ``w_max`` are the *known bounds* of the unknown
        dynamics (Assumption 2's lower bound on the symmetric part of g, a bound
        on ||f|| and on ||w_z(t)||; 1, 0, 0 for nominal dynamics without
        disturbance); ``obstacle_speed`` bounds every obstacle's speed. They are
        what a controller may use to check feasibility;
        f, g and w themselves are never published.
        """
        bound = float(self.action_bound[k])
        return {
            "index": k,
            "n_agents": self.n_agents,
            "scenario": self.name,
            "dim": self.dim,
            "start": self.start[k].copy(),
            "start_radius": float(self.start_radius[k]),
            "target": self.target[k].copy(),
            "target_radius": float(self.target_radius[k]),
            "t_c": float(self.t_c[k]),
            "social": float(self.social[k]),
            "body_radius": float(self.body_radius[k]),
            "order": int(self.order),
            "action_low": np.full(self.dim, -bound),
            "action_high": np.full(self.dim, bound),
            "dt": float(dt),
            "sensing_range": float(self.sensing_range),
            "g_min": float(g_min),
            "f_max": float(f_max),
            "w_max": float(w_max),
            "w_rate_max": float(w_rate_max),
            "obstacle_speed": self.obstacles.max_speed,
            **self.obstacle_facts(),
        }

    def obstacle_facts(self) -> dict:
        """What the obstacles are, as numbers a controller may check itself against
        (computed once per task): ``obstacle_radius`` the largest radius;
        ``static_gap`` the narrowest gap between static obstacles that a body could
        pass (wider than the smallest body's diameter, at most twice the widest
        start or target ball; inf when there is none); ``obstacle_coverage`` the
        moving obstacles' share of the workspace, their area (2D) or volume (3D)
        over that of the box around every start and target ball."""
        if self._facts is None:
            obs = self.obstacles
            widest = float(max(self.start_radius.max(), self.target_radius.max()))
            balls = np.concatenate([self.start, self.target])
            box = np.ptp(balls, axis=0) + 2.0 * widest
            moving = obs.radius[obs.kind != ObstacleSet.STATIC]
            unit = np.pi if self.dim == 2 else 4.0 * np.pi / 3.0
            self._facts = {
                "obstacle_radius": obs.max_radius,
                "static_gap": obs.narrowest_static_gap(2.0 * float(self.body_radius.min()),
                                                       4.0 * widest),
                "obstacle_coverage": float(unit * np.sum(moving ** self.dim) / np.prod(box)),
            }
        return dict(self._facts)


def _pairs_closer_than(points: np.ndarray, radii: np.ndarray):
    """Index pairs (k, l), k < l, whose balls B(points, radii) intersect, in
    lexicographic order (through the grid: O(n) memory at any n)."""
    k, l = ball_overlaps(points, radii)
    return list(zip(k.tolist(), l.tolist()))


def validate_task(task: Task) -> None:
    """Raise ``ValueError`` naming the broken rule if ``task`` breaks the paper's
    controller-independent assumptions.

    Rules: eq. social_mas (s_a in (0, 1)); Def. satras (t_c > 0, start and
    target sets disjoint from the unsafe set); pairwise disjoint start balls
    and target balls (the part of Assumption 3 that needs no r_max); bodies fit
    inside their start and target balls. The STT-specific separation with
    r_max (Assumption 3) is checked by the STT policy.
    """
    n, d = task.n_agents, task.dim
    arrays = {
        "start": (task.start, (n, d)),
        "target": (task.target, (n, d)),
        "start_radius": (task.start_radius, (n,)),
        "target_radius": (task.target_radius, (n,)),
        "t_c": (task.t_c, (n,)),
        "social": (task.social, (n,)),
        "body_radius": (task.body_radius, (n,)),
        "action_bound": (task.action_bound, (n,)),
    }
    for name, (arr, shape) in arrays.items():
        if arr.shape != shape:
            raise ValueError(f"task.{name} has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"task.{name} must be finite")
    if n < 1:
        raise ValueError("a task needs at least one agent")
    if task.order not in (1, 2):
        raise ValueError(f"order must be 1 or 2 (strict-feedback order N), got {task.order}")
    bad = np.nonzero((task.social <= 0.0) | (task.social >= 1.0))[0]
    if bad.size:
        raise ValueError(
            f"social awareness index must lie in the open interval (0, 1) (eq. social_mas); "
            f"agent {int(bad[0])} has {task.social[bad[0]]}"
        )
    bad = np.nonzero(task.t_c <= 0.0)[0]
    if bad.size:
        raise ValueError(
            f"prescribed time t_c must be > 0 (Def. satras); agent {int(bad[0])} has {task.t_c[bad[0]]}"
        )
    for name in ("start_radius", "target_radius", "body_radius", "action_bound"):
        arr = getattr(task, name)
        if np.any(arr <= 0.0):
            raise ValueError(f"{name} must be > 0")
    for ball, radius in (("start", task.start_radius), ("target", task.target_radius)):
        bad = np.nonzero(task.body_radius >= radius)[0]
        if bad.size:
            raise ValueError(
                f"body radius must be smaller than the {ball} radius (the body must fit in its "
                f"{ball} ball); agent {int(bad[0])}"
            )
    for ball, centres, radii in (
        ("start", task.start, task.start_radius),
        ("target", task.target, task.target_radius),
    ):
        pairs = _pairs_closer_than(centres, radii)
        if pairs:
            k, l = pairs[0]
            raise ValueError(
                f"{ball} balls of agents {k} and {l} overlap (Assumption 3 requires pairwise "
                f"separated {ball} sets)"
            )
    obs = task.obstacles
    if obs.dim != d:
        raise ValueError(f"obstacles are {obs.dim}D but the task is {d}D")
    static = np.nonzero(obs.kind == ObstacleSet.STATIC)[0]
    for ball, centres, radii in (
        ("start", task.start, task.start_radius),
        ("target", task.target, task.target_radius),
    ):
        if static.size == 0:
            break
        hit_k, hit_j = ball_overlaps(centres, radii, obs.p0[static], obs.radius[static])
        if hit_k.size:
            k, j = hit_k[0], hit_j[0]
            raise ValueError(
                f"static obstacle {int(static[j])} overlaps the {ball} ball of agent {int(k)} "
                f"(Def. satras: {ball} sets lie outside the unsafe set)"
            )
    if task.horizon <= 0:
        raise ValueError("horizon must be > 0")
    if task.sensing_range <= 0:
        raise ValueError("sensing_range must be > 0")
    if task.walls and task.bounds is None:
        raise ValueError("walls=True needs arena bounds")
