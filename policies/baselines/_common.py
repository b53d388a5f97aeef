"""Shared plumbing of the baseline policies (not a baseline itself).

* :class:`BaselinePolicy` – a :class:`~policies.base.TaskPolicy` that stacks
  all live agents' observations into one ``(B, size)`` batch and unpacks it
  once, keeps per-agent arrays of the task specs, and provides the desired
  input ``û``: the task rule of :meth:`BaselinePolicy.timed_velocity`, or in
  the literal mode the command of :class:`~policies.basic.NominalPolicy`
  (reused, not rewritten).
* :func:`solve_qp` – a thin call of the DAQP active-set solver
  (``pip install daqp``; 5–10 µs for the 2–3 variable, ~20-row QPs here).
* Diagnostics counters: every fallback is counted and reported by
  ``policy.diagnostics()``.
* Issue 18 (baselines as their authors run them): the task rule for the
  desired velocity (:meth:`BaselinePolicy.timed_velocity`: arrive by a fixed
  fraction of ``t_c``, read from the task), the right-hand direction
  (:func:`right_hand`) and a per-episode random stream seeded from the task
  (:func:`task_rng`) that the deadlock resolutions share. With
  ``deadlock_resolution=False`` (``tuned`` left at its default) none of
  them runs: the baseline is the literal method of its card, bit for bit
  (tests/data/baselines_literal_actions.npz).

Nothing here reads env internals: only ``env.unwrapped.obs_layout``,
``possible_agents``, the observations and ``env.unwrapped.task_spec(a)``.
"""

from __future__ import annotations

from collections import Counter

import zlib

import numpy as np

from ..base import TaskPolicy, task_rng  # noqa: F401 - task_rng: part of this module's API
from ..basic import NominalPolicy

try:  # the `baselines` extra
    import daqp as _daqp
except ImportError as err:  # pragma: no cover - exercised only without the extra
    _daqp = None
    _DAQP_ERROR = err

INF = 1e30  # DAQP's "no bound"
EXIT_OPTIMAL = (1, 2)  # DAQP exit flags: 1 optimal, 2 soft-optimal
EXIT_INFEASIBLE = -1


def require_daqp():
    if _daqp is None:
        raise ImportError(f"the QP baselines need the 'daqp' package (pip install daqp): {_DAQP_ERROR}")
    return _daqp


def solve_qp(H, f, A, b_upper, b_lower, lo=None, hi=None):
    """``min ½xᵀHx + fᵀx  s.t.  b_lower ≤ A x ≤ b_upper,  lo ≤ x ≤ hi`` with DAQP.

    Returns ``(x, exitflag)``; ``exitflag in EXIT_OPTIMAL`` means solved,
    ``EXIT_INFEASIBLE`` means the constraints have no common point.
    """
    daqp = require_daqp()
    nvar = H.shape[0]
    A = np.ascontiguousarray(A, dtype=np.float64).reshape(-1, nvar)
    if lo is not None:
        bu = np.concatenate([hi, b_upper])
        bl = np.concatenate([lo, b_lower])
    else:
        bu, bl = np.asarray(b_upper, np.float64), np.asarray(b_lower, np.float64)
    x, _, exitflag, _ = daqp.solve(np.ascontiguousarray(H, dtype=np.float64),
                                   np.ascontiguousarray(f, dtype=np.float64), A,
                                   np.ascontiguousarray(bu, dtype=np.float64),
                                   np.ascontiguousarray(bl, dtype=np.float64))
    return np.asarray(x, dtype=np.float64), int(exitflag)


def scale_into_box(u: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Scale each row of ``u`` (B, d) uniformly (keeping its direction) so that
    ``|u_c| <= bound`` (B,) per coordinate."""
    peak = np.abs(u).max(axis=-1)
    factor = np.minimum(1.0, bound / np.maximum(peak, 1e-300))
    return u * factor[..., None]


def right_hand(e: np.ndarray) -> np.ndarray:
    """Unit vector to the right of the unit vector ``e`` (..., d): ``e × e_z``
    (2D: ``(e_y, −e_x)``, ``e`` turned by −90°); 3D ``e × e_x`` where ``e`` is
    (nearly) parallel to ``e_z``. One sense for every agent, so two agents
    that meet head on both keep right and pass left side to left side."""
    e = np.asarray(e, dtype=np.float64)
    if e.shape[-1] == 2:
        return np.stack([e[..., 1], -e[..., 0]], axis=-1)
    r = np.cross(e, np.array([0.0, 0.0, 1.0]))
    alt = np.cross(e, np.array([1.0, 0.0, 0.0]))
    n = np.linalg.norm(r, axis=-1, keepdims=True)
    r = np.where(n > 1e-6, r, alt)
    return r / np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), 1e-300)


def unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v / ‖v‖, ‖v‖)`` over the last axis (zero rows stay zero)."""
    n = np.linalg.norm(v, axis=-1)
    return v / np.maximum(n, 1e-300)[..., None], n


def random_directions(rng: np.random.Generator, shape) -> np.ndarray:
    """Unit vectors (B, d) uniform on the circle / sphere, scaled by a length
    uniform in [0, 1] (the RVO2 examples' perturbation, any dimension)."""
    v, _ = unit(rng.standard_normal(shape))
    return v * rng.uniform(0.0, 1.0, shape[:-1])[..., None]


class BaselinePolicy(TaskPolicy):
    """Base of the baselines: batching, task arrays, nominal input, counters.

    Keywords common to all baselines:
    ``margin`` – extra clearance (m) added to the sum of body radii in every
    safety distance (default 0.1 m); ``k_v`` – gain (1/s) of the
    velocity-tracking acceleration ``a = k_v (v_des - v)`` used for order-2
    agents by the single-integrator methods; ``nominal`` – keywords of the
    :class:`NominalPolicy` that gives ``û`` (literal mode only);
    ``deadlock_resolution`` – run the method's deadlock resolution (default
    True; False is the literal method of the card, bit for bit);
    ``tuned`` – use the task rule for the desired velocity and gains
    (default: the value of ``deadlock_resolution``); ``arrive_fraction`` κ –
    the tuned desired velocity aims to arrive at ``κ t_c`` (default 0.7).

    Task rule of the tuned desired velocity (:meth:`timed_velocity`), the
    same for every baseline: with ``t`` = ``t_c − time_to_go`` (observed)
    and ``t_c`` from the task, ``v = unit(η − p) · min(v_max, ‖η − p‖,
    ‖η − p‖ / max(κ t_c − t, dt))``: in free space a constant speed that
    arrives at ``κ t_c`` (``dist/(κ t_c)`` at the start, which stays
    constant as long as the agent is not held up), faster after a hold-up
    (up to the action bound ``v_max``, "when the action bound allows"), and
    the nominal policy's ``1 · dist`` approach near the target.
    """

    name = "baseline"
    COUNTERS: tuple[str, ...] = ("steps",)  # always reported, 0 when never hit

    def __init__(self, env, margin: float = 0.1, k_v: float = 4.0, nominal: dict | None = None,
                 deadlock_resolution: bool = True, tuned: bool | None = None,
                 arrive_fraction: float = 0.7):
        super().__init__(env)
        if margin < 0:
            raise ValueError("margin must be >= 0")
        if not isinstance(deadlock_resolution, (bool, np.bool_)):
            raise TypeError(f"deadlock_resolution must be a bool, got {deadlock_resolution!r}")
        if not 0.0 < arrive_fraction <= 1.0:
            raise ValueError(f"arrive_fraction must lie in (0, 1], got {arrive_fraction}")
        self.deadlock_resolution = bool(deadlock_resolution)
        self.tuned = self.deadlock_resolution if tuned is None else bool(tuned)
        self.arrive_fraction = float(arrive_fraction)
        self.dim = int(self.layout.dim)
        self.margin = float(margin)
        self.k_v = float(k_v)
        self._nominal_kw = dict(nominal or {})
        self.nominal = NominalPolicy(env, **self._nominal_kw)
        self._vel_nominal = NominalPolicy(env, **self._nominal_kw)
        self.counts: Counter = Counter()
        self._cache_key = None

    # --- episode ----------------------------------------------------------
    def reset(self, obs: dict, infos: dict) -> None:
        super().reset(obs, infos)
        self.nominal.reset(obs, infos)
        orders = {int(t["order"]) for t in self.tasks.values()}
        if len(orders) != 1:
            raise ValueError(f"agents of mixed order {sorted(orders)} are not supported")
        self.order = orders.pop()
        self.dt = float(next(iter(self.tasks.values()))["dt"])
        # The order-1 twin of the nominal policy gives a desired *velocity*
        # (same rule, bounded by the velocity limit) for single-integrator methods.
        vel_tasks = {}
        for a, spec in self.tasks.items():
            vmax = self.velocity_bound(a)
            vel_tasks[a] = {**spec, "order": 1, "action_low": np.full(self.dim, -vmax),
                            "action_high": np.full(self.dim, vmax)}
        self._vel_nominal.set_tasks(vel_tasks)
        self.counts = Counter()
        self.rng = task_rng(self.tasks, salt=zlib.crc32(self.name.encode()))

    def velocity_bound(self, agent: str) -> float:
        """Speed limit per coordinate: the action bound for order 1 (the action
        *is* the velocity); for order 2 the task has no velocity limit, so the
        acceleration bound's number is used (override with ``v_max=``)."""
        v_max = getattr(self, "v_max", None)
        if self.tasks[agent]["order"] == 2 and v_max is not None:
            return float(v_max)
        return float(np.min(self.tasks[agent]["action_high"]))

    # --- per step helpers -------------------------------------------------
    def batch(self, obs: dict):
        """``(agents, views, arrays)``: views of the stacked float64 batch and
        cached per-agent spec arrays (rho, lo, hi, bound, social, vmax, t_c, and
        ``rows``, each agent's index among ``possible_agents``).

        The agents are taken in the env's order (``possible_agents``) whatever
        the order of the dict, so the actions do not depend on it. The arrays are
        cached per episode and set of agents (key ``(self.episode, agents)``)."""
        agents = list(obs)
        X = self.check(obs)  # checked: finite, (B, size), B agents
        if agents != self.agents:
            rows = np.array([self._rank[a] for a in agents])
            order = np.argsort(rows, kind="stable")
            agents = [agents[k] for k in order]
            X = X[order]
        views = self.layout.unpack(X.astype(np.float64))
        key = (self.episode, tuple(agents))
        if key != self._cache_key:
            spec = [self.tasks[a] for a in agents]
            self._arrays = {
                "rho": np.array([s["body_radius"] for s in spec], float),
                "lo": np.array([s["action_low"] for s in spec], float),
                "hi": np.array([s["action_high"] for s in spec], float),
                "social": np.array([s["social"] for s in spec], float),
                "vmax": np.array([self.velocity_bound(a) for a in agents], float),
                "rows": np.array([self._rank[a] for a in agents], dtype=np.int64),
                "t_c": np.array([s["t_c"] for s in spec], float),
            }
            self._arrays["bound"] = self._arrays["hi"].min(axis=1)
            self._cache_key = key
        return agents, views, self._arrays

    def agent_directions(self, arrays) -> np.ndarray:
        """This step's random directions (:func:`random_directions`) of the batch's
        agents (B, d): one row drawn for every possible agent, in the env's order,
        and picked by agent, so an agent's draw depends on its name, not on where
        it stands in the dict or on who else is alive."""
        return random_directions(self.rng, (len(self.agents), self.dim))[arrays["rows"]]

    def nominal_input(self, obs: dict, agents) -> np.ndarray:
        """``û`` (B, d): NominalPolicy's command (velocity for order 1,
        acceleration ``k_v (v_des - v)`` for order 2)."""
        act = self.nominal.act(obs)
        return np.stack([act[a] for a in agents]).astype(np.float64)

    def nominal_velocity(self, obs: dict, agents) -> np.ndarray:
        """Desired velocity (B, d): NominalPolicy's order-1 command."""
        act = self._vel_nominal.act(obs)
        return np.stack([act[a] for a in agents]).astype(np.float64)

    def timed_velocity(self, views, arrays) -> np.ndarray:
        """The tuned desired velocity (B, d): arrive by ``κ t_c`` (class docstring)."""
        direction, dist = unit(views["target_offset"].astype(np.float64))
        t = arrays["t_c"] - views["time_to_go"][:, 0]
        left = np.maximum(self.arrive_fraction * arrays["t_c"] - t, self.dt)
        speed = np.minimum(np.minimum(arrays["vmax"], dist), dist / left)
        return direction * speed[:, None]

    def desired_velocity(self, obs: dict, agents, views, arrays) -> np.ndarray:
        """Desired velocity (B, d): the tuned rule, or NominalPolicy's (literal)."""
        if self.tuned:
            return self.timed_velocity(views, arrays)
        return self.nominal_velocity(obs, agents)

    def desired_input(self, obs: dict, agents, views, arrays) -> np.ndarray:
        """``û`` (B, d): the desired velocity after the method's deadlock
        resolution (:meth:`resolve_velocity`), as a velocity (order 1) or its
        tracking acceleration ``k_v (v_des − v)`` in the box (order 2).
        Literal and untuned: NominalPolicy's command (:meth:`nominal_input`)."""
        if not (self.tuned or self.deadlock_resolution):
            return self.nominal_input(obs, agents)
        v = self.desired_velocity(obs, agents, views, arrays)
        if self.deadlock_resolution:
            v = self.resolve_velocity(v, views, arrays)
        return v if self.order == 1 else self.velocity_to_action(v, views, arrays)

    def resolve_velocity(self, v: np.ndarray, views, arrays) -> np.ndarray:
        """The method's deadlock resolution acting on the desired velocity
        (B, d); none here (subclasses: see their cards)."""
        return v

    def velocity_to_action(self, v_des: np.ndarray, views, arrays) -> np.ndarray:
        """Order 1: the velocity itself. Order 2: ``a = k_v (v_des - v)``,
        clipped to the acceleration box (the single-integrator methods'
        wrapper; their guarantees then no longer hold exactly)."""
        if self.order == 1:
            return v_des
        return np.clip(self.k_v * (v_des - views["vel"]), arrays["lo"], arrays["hi"])

    def brake(self, views, arrays, rows) -> np.ndarray:
        """Fallback command: stop (order 1: zero velocity; order 2: the
        strongest braking acceleration ``clip(-k v)`` inside the box)."""
        if self.order == 1:
            return np.zeros((len(rows), self.dim))
        k = 1.0 / max(self.dt, 1e-9)
        return np.clip(-k * views["vel"][rows], arrays["lo"][rows], arrays["hi"][rows])

    @staticmethod
    def to_dict(agents, u: np.ndarray, arrays) -> dict:
        u = np.clip(u, arrays["lo"], arrays["hi"]).astype(np.float32)
        return {a: u[k] for k, a in enumerate(agents)}

    def diagnostics(self) -> dict:
        """Episode counters (steps, solves, fallbacks, violations)."""
        return {**{k: 0 for k in self.COUNTERS}, **self.counts}
